"""Missions: ``[mission]`` waypoints turned into smooth, feasible x, y, z and yaw references.

A mission is flown by the position outer loop (:mod:`qmadrc.controllers.position`) above the
attitude and altitude controllers of any kind. The reference generator here plans, leg by leg:

- an optional take-off: a vertical climb from the initial position to the first waypoint's height;
- a straight leg to each waypoint in turn, then ``hold`` seconds there;
- an optional landing: a vertical descent at ``landing_speed`` from the last waypoint to the ground
  (z = 0, the skids touching), then on the ground to the end of the run.

Each leg starts and ends at rest with one of two velocity profiles along its straight line:
``trapezoidal`` (accelerate at ``max_acceleration`` to ``speed``, cruise, brake) or
``minimum_jerk`` (s = 10 tau^3 - 15 tau^4 + 6 tau^5, its length chosen so that neither the
peak speed 1.875 L/T nor the peak acceleration 5.77 L/T^2 exceeds the limits). The yaw turns to
the arriving waypoint's yaw along the same profile, stretched if it would exceed
``yaw_rate_deg``; yaw is not wrapped (350 to 10 deg turns 340 deg back; give 370 to turn 20). The plan is sampled into piecewise-linear knots (every ``KNOT_DT`` while
moving, two knots per rest), which the compiled loop reads like any reference profile: their
slopes are the velocity feed-forward.

The schedule is in time, and the references do not wait for the vehicle. ``acceptance_radius``
says when a waypoint counts as reached in the mission metrics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import kinds as controllers
from ..errors import ScenarioError, show
from ..config.fields import Key, Table, choice, flag_key, number, number_key, section_class

PROFILES = ("trapezoidal", "minimum_jerk")
POSITION_CONTROLLERS = ("pd", "adrc")
COORD_LIMITS = (-1e4, 1e4)  # m
YAW_LIMITS = (-3600.0, 3600.0)  # deg
KNOT_DT = 0.05  # s between reference knots while moving
MJ_SPEED = 1.875
MJ_ACC = 10.0 / math.sqrt(3.0)


def _waypoints(key, v, cur=None):
    if isinstance(v, tuple):
        v = list(v)
    if not isinstance(v, list) or not v:
        raise ScenarioError(f"{key} must be a list of at least one [x, y, z, yaw_deg] waypoint, got {show(v)}")
    out = []
    for i, w in enumerate(v):
        if isinstance(w, tuple):
            w = list(w)
        if not isinstance(w, list) or len(w) != 4:
            raise ScenarioError(f"{key}[{i}] must be [x, y, z, yaw_deg] (m, m, m, deg), got {show(w)}")
        x, y = (number(f"{key}[{i}][{j}]", w[j], *COORD_LIMITS) for j in (0, 1))
        z = number(f"{key}[{i}][2]", w[2], *COORD_LIMITS)
        if z < 0.0:
            raise ScenarioError(f"{key}[{i}][2] = {z:g} m is below the skids (z = 0 is the ground; must be >= 0)")
        out.append((x, y, z, number(f"{key}[{i}][3]", w[3], *YAW_LIMITS)))
    return tuple(out)


MISSION_TABLE = Table("mission", [
    Key("waypoints", ((0.0, 0.0, 2.0, 0.0),), _waypoints, check=_waypoints, dump=lambda w: [list(p) for p in w],
        doc="[x, y, z, yaw_deg] waypoints, m and deg, flown in order"),
    number_key("speed", 1.0, "cruise speed along a leg, m/s", lo=0.0, hi=100.0, lo_open=True),
    number_key("max_acceleration", 1.0, "acceleration limit along a leg, m/s^2", lo=0.0, hi=100.0, lo_open=True),
    number_key("yaw_rate_deg", 45.0, "yaw rate limit, deg/s", lo=0.0, hi=3600.0, lo_open=True),
    number_key("acceptance_radius", 0.2, "a waypoint is reached within this distance, m", lo=0.0, hi=1e3,
               lo_open=True),
    number_key("hold", 1.0, "time at rest at each waypoint, s", lo=0.0, hi=1e5),
    flag_key("takeoff", True, "climb vertically from the initial position to the first waypoint's height"),
    flag_key("land", False, "after the last waypoint, descend vertically to the ground"),
    number_key("landing_speed", 0.5, "descent speed when landing, m/s", lo=0.0, hi=100.0, lo_open=True),
    Key("profile", "trapezoidal", lambda k, v, cur: choice(k, v, PROFILES), check=lambda k, v: choice(k, v, PROFILES),
        doc="velocity profile of each leg: trapezoidal or minimum_jerk (both rest to rest)"),
    number_key("max_tilt_deg", 15.0, "largest roll/pitch set-point the position loop asks for, deg", lo=0.0,
               hi=60.0, lo_open=True),
    Key("position_controller", "pd", lambda k, v, cur: choice(k, v, POSITION_CONTROLLERS),
        check=lambda k, v: choice(k, v, POSITION_CONTROLLERS),
        doc="outer loop on x, y: pd, or adrc (an extended state observer per axis)"),
    number_key("position_kp", 1.2, "outer-loop proportional gain, 1/s^2", lo=0.0, hi=1e4, lo_open=True),
    number_key("position_kd", 2.0, "outer-loop derivative gain, 1/s", lo=0.0, hi=1e4),
    number_key("position_eso_bandwidth", 4.0, "x/y observer bandwidth (adrc), rad/s", lo=0.01, hi=1e3),
    number_key("position_rate_hz", 0.0, "the position loop's rate, Hz, a divisor of controller.rate_hz (0: every "
               "control period); its set-points are held in between, as autopilots run a slower outer loop",
               lo=0.0, hi=1e6),
])
Mission = section_class("Mission", MISSION_TABLE, __name__, (
    "Waypoints and how to fly them: the keys of MISSION_TABLE."))


@dataclass(frozen=True)
class Leg:
    """One leg of a mission's plan: rest to rest along a straight line.

    Parameters
    ----------
    kind : {"takeoff", "waypoint", "land"}
        What the leg does.
    t0 : float
        Departure time, s from the start of the run.
    t1 : float
        Arrival time (rest begins), s.
    start : tuple of float
        (x, y, z, yaw) at departure: m, m, m, rad.
    end : tuple of float
        (x, y, z, yaw) at arrival: m, m, m, rad.
    hold_end : float
        Departure of the next leg (``t1`` plus the hold at a waypoint), s.
    """
    kind: str  # "takeoff", "waypoint", "land"
    t0: float
    t1: float  # arrival (rest begins)
    start: tuple  # (x, y, z, yaw_rad)
    end: tuple
    hold_end: float  # departure of the next leg


@dataclass(frozen=True)
class Plan:
    """A mission's legs and the reference knots the compiled loop reads.

    Parameters
    ----------
    legs : tuple of Leg
        In the order flown.
    end_time : float
        The last leg's arrival (+ hold): when the mission is done, s.
    knots : tuple
        Five (times, values) pairs of arrays: x (m), y (m), z (m), yaw (rad) and the leg index,
        each read by linear interpolation (times in s).
    """
    legs: tuple
    end_time: float  # the last leg's arrival (+ hold): when the mission is done
    knots: tuple  # 5 (times, values) pairs: x, y, z, yaw (rad), leg index

    @property
    def landing_target(self):
        """(x, y) the vehicle lands at, or None without a landing."""
        last = self.legs[-1]
        return (last.end[0], last.end[1]) if last.kind == "land" else None


def _duration(L: float, m, rate_limit_time: float = 0.0) -> float:
    v, a = m.speed, m.max_acceleration
    if L <= 0.0:
        T = 0.0
    elif m.profile == "trapezoidal":
        T = L / v + v / a if L >= v * v / a else 2.0 * math.sqrt(L / a)
    else:
        T = max(MJ_SPEED * L / v, math.sqrt(MJ_ACC * L / a))
    return max(T, rate_limit_time)


def _s(tau: np.ndarray, T: float, L: float, m) -> np.ndarray:
    """Fraction of the leg covered at tau in [0, 1] (rest to rest)."""
    if m.profile == "minimum_jerk" or L <= 0.0:
        return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
    v, a = m.speed, m.max_acceleration
    t = tau * T
    if L >= v * v / a:
        ta = v / a
        vp = v
    else:
        ta = T / 2.0
        vp = a * ta
    d_acc = 0.5 * a * ta * ta
    pos = np.where(t < ta, 0.5 * a * t * t,
                   np.where(t <= T - ta, d_acc + vp * (t - ta), L - 0.5 * a * (T - t) ** 2))
    return np.clip(pos / L, 0.0, 1.0)


def plan(m, start, duration: float | None = None) -> Plan:
    """The legs and reference knots of mission ``m`` from ``start`` = (x, y, z, yaw_rad).

    With ``duration`` (the run's), a mission that takes longer is refused before it is sampled.

    Parameters
    ----------
    m : Mission
        The ``[mission]`` section.
    start : tuple of float
        The initial (x, y, z, yaw): m, m, m, rad.
    duration : float or None, default None
        The run's length, s (None: not checked).

    Returns
    -------
    Plan

    Raises
    ------
    qmadrc.errors.ScenarioError
        If the mission takes longer than ``duration`` (the message gives the duration needed).
    """
    legs = []
    t = 0.0
    here = tuple(float(v) for v in start)
    targets = []
    if m.takeoff:
        w = m.waypoints[0]
        targets.append(("takeoff", (here[0], here[1], w[2], here[3])))
    for w in m.waypoints:
        targets.append(("waypoint", (w[0], w[1], w[2], math.radians(w[3]))))
    if m.land:
        last = targets[-1][1]
        targets.append(("land", (last[0], last[1], 0.0, last[3])))
    for kind, goal in targets:
        L = math.dist(here[:3], goal[:3])
        dpsi = abs(goal[3] - here[3])
        yaw_T = MJ_SPEED * dpsi / math.radians(m.yaw_rate_deg) if dpsi > 0 else 0.0
        if kind == "land":
            # The landing speed, not the cruise speed, limits the descent.
            T = _duration(L, _Limits(m, m.landing_speed), yaw_T)
        else:
            T = _duration(L, m, yaw_T)
        hold = m.hold if kind == "waypoint" else 0.0
        legs.append(Leg(kind, t, t + T, here, goal, t + T + hold))
        t += T + hold
        here = goal
    end = legs[-1].hold_end
    if duration is not None and not end <= duration + 1e-9:
        if not math.isfinite(end) or end > 1e12:
            raise ScenarioError(
                f"the mission would take {end:.4g} s at mission.speed = {m.speed:g} m/s and "
                f"mission.max_acceleration = {m.max_acceleration:g} m/s^2: raise them")
        raise ScenarioError(
            f"the mission takes {end:.4g} s (legs at mission.speed = {m.speed:g} m/s, "
            f"mission.max_acceleration = {m.max_acceleration:g} m/s^2, holds of {m.hold:g} s), longer than "
            f"simulation.duration = {duration:g} s: set simulation.duration >= {math.ceil(end * 10) / 10:g}")
    # Knots: two per rest, every KNOT_DT while moving.
    ts, vals, leg_t, leg_v = [0.0], [legs[0].start], [0.0], [0.0]
    for j, leg in enumerate(legs):
        T = leg.t1 - leg.t0
        L = math.dist(leg.start[:3], leg.end[:3])
        leg_t += [leg.t0, leg.t0]
        leg_v += [leg_v[-1], float(j)]
        if T > 0:
            n = max(2, int(math.ceil(T / KNOT_DT)))
            tau = np.linspace(0.0, 1.0, n + 1)[1:]
            prof = _Limits(m, m.landing_speed) if leg.kind == "land" else m
            # The yaw turns by the same fraction (minimum jerk on a leg of no length: a turn in place).
            s = _s(tau, T, L, prof)
            for k in range(len(tau)):
                p = tuple(leg.start[i] + (leg.end[i] - leg.start[i]) * s[k] for i in range(4))
                ts.append(leg.t0 + tau[k] * T)
                vals.append(p)
        if leg.hold_end > leg.t1:
            ts.append(leg.hold_end)
            vals.append(leg.end)
    arr = np.array(vals)
    tt = np.array(ts)
    knots = tuple((tt.copy(), arr[:, i].copy()) for i in range(4)) + ((np.array(leg_t), np.array(leg_v)),)
    return Plan(tuple(legs), legs[-1].hold_end, knots)


class _Limits:
    """The mission's limits with another speed (the landing descent)."""

    def __init__(self, m, speed):
        self.speed = speed
        self.max_acceleration = m.max_acceleration
        self.profile = m.profile


def start_of(scenario) -> tuple:
    """The scenario's initial (x, y, z, yaw): m, m, m, rad, where a mission starts.

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario
        Its ``initial`` state gives the start.

    Returns
    -------
    tuple of float
    """
    from ..blocks import _layout as L

    x0 = scenario.initial
    return (x0[L.X], x0[L.Y], x0[L.Z], x0[L.PSI])


def check(scenario) -> Plan:
    """The mission's plan, or a ScenarioError naming what cannot be flown.

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario
        A scenario with a ``[mission]``; refused with reference profiles, with controller kind
        ``off``, with ``mission.land`` but no ground contact, or with the start and every waypoint
        on the ground.

    Returns
    -------
    Plan
        Planned over the scenario's ``simulation.duration``.
    """
    m = scenario.mission
    r = scenario.reference
    if r.profiles:
        k = next(iter(r.profiles))
        raise ScenarioError(f"reference.{k}_profile and [mission] both given: with a mission, the references come "
                            f"from its waypoints; remove one")
    if not controllers.closed_loop(scenario.controller.kind):
        raise ScenarioError(f"[mission] needs a controller: controller.kind = \"{scenario.controller.kind}\" "
                            f"flies no references")
    ground = scenario.disturbances.ground_contact
    if m.land and not ground:
        # Without the ground nothing stops the descent at z = 0: no touchdown to fly or measure.
        raise ScenarioError("mission.land = true needs disturbances.ground_contact = true: without the ground the "
                            "landing is a descent to z = 0 and a hover there (no touchdown); set "
                            "disturbances.ground_contact = true or mission.land = false")
    z0 = start_of(scenario)[2]
    if ground and z0 <= 0.0 and all(w[2] <= 0.0 for w in m.waypoints):
        # The skids then stay on a ground without friction: the position loop can only slide it.
        which = "the only waypoint is" if len(m.waypoints) == 1 else "every waypoint is"
        raise ScenarioError(
            f"mission.waypoints: {which} on the ground (z = 0) and so is the start (initial.z = {z0:g}): the mission "
            f"never leaves the ground, where the vehicle can only slide (the ground has no friction); give a "
            f"waypoint a height above 0 (mission.takeoff climbs to the first waypoint's)")
    return plan(m, start_of(scenario), scenario.simulation.duration)
