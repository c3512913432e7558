"""The arm moves and grasps: the ``[arm]`` extension profile and ``[[payload]]`` events.

The scenario side of the moving arm: the keys, their validation over the whole run, and the
program packed after the plant's parameters (``qmadrc._layout``: ``ARM_*`` and ``ARM_PROGRAM``).
The equations themselves are compiled in :func:`qmadrc.plant.arm_update` (mass, CoM shift and
inertias at every RK4 stage) and written out in docs/model.md, section 3a.

The arm's constants come from ``[vehicle.geometry]`` when it is given. Without it (Table 1's
vehicle given directly) they come from the default geometry (m_r = 0.4 kg, L_r = 0.4 m,
D_r = 0, d1 = 0.4 m, which give Table 1's z_G = 0.08 m) and the arm's and payloads' changes are
applied to Table 1's stated mass, z_G and inertias, so that an arm held at 0.4 m without payload
is exactly today's vehicle.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from ..blocks import _layout as L
from ..control import kinds as controllers
from ..errors import InertSetting, ScenarioError, ScenarioWarning, show
from ..config.fields import Key, Table, choice, flag_key, number, optional, required, section_class
from ..config.params import MIN_COM_DETERMINANT, Geometry, Vehicle

SHAPES = ("linear", "minimum_jerk")
INERTIA_MODES = ("printed", "parallel_axis")
EXTENSION_LIMITS = (-100.0, 100.0, False)  # m
TIME_LIMITS = (0.0, 1e6, False)  # s
MIN_SEGMENT = 1e-6  # s, between two knots of the extension profile
# Peak rate and acceleration of a minimum-jerk segment of length T covering delta:
# 1.875 delta / T and (10 / sqrt 3) delta / T^2.
MJ_PEAK_SPEED = 1.875
MJ_PEAK_ACC = 10.0 / math.sqrt(3.0)


def _extension(key, v, cur=None):
    """[[t, d1], ...]: at least one knot, times strictly increasing."""
    if isinstance(v, tuple):
        v = list(v)
    if not isinstance(v, list) or not v:
        raise ScenarioError(f"{key} must be a list of [t, d1] pairs (s, m), at least one, got {show(v)}")
    out = []
    for i, p in enumerate(v):
        if isinstance(p, tuple):
            p = list(p)
        if not isinstance(p, list) or len(p) != 2:
            raise ScenarioError(f"{key}[{i}] must be a pair [t, d1] (s, m), got {show(p)}")
        out.append((number(f"{key}[{i}][0]", p[0], *TIME_LIMITS), number(f"{key}[{i}][1]", p[1], *EXTENSION_LIMITS)))
    for i in range(1, len(out)):
        if out[i][0] < out[i - 1][0] + MIN_SEGMENT:
            raise ScenarioError(
                f"{key}[{i}][0] = {out[i][0]:g} s: knot times must increase by at least {MIN_SEGMENT:g} s "
                f"(after {out[i - 1][0]:g} s); the arm cannot jump")
    return tuple(out)


def _positive(key, v, cur=None):
    return number(key, v, 0.0, 1e6, lo_open=True)


def _travel(key, v, cur=None):
    if isinstance(v, tuple):
        v = list(v)
    if not isinstance(v, list) or len(v) != 2:
        raise ScenarioError(f"{key} must be a pair [lowest, highest] d1 (m), got {show(v)}")
    lo = number(f"{key}[0]", v[0], 0.0, 100.0)
    hi = number(f"{key}[1]", v[1], 0.0, 100.0)
    if hi <= lo:
        raise ScenarioError(f"{key} = [{lo:g}, {hi:g}]: the highest d1 must exceed the lowest")
    return (lo, hi)


ARM_TABLE = Table("arm", [
    Key("extension", None, _extension, check=optional(_extension), dump=lambda p: None if p is None else [list(x) for x in p],
        doc="[t, d1] knots (s, m): the arm's CoM distance below the quadrotor's CoM, held before the first "
            "and after the last knot (default: held at the geometry's d1)"),
    Key("shape", "linear", lambda k, v, cur: choice(k, v, SHAPES), check=lambda k, v: choice(k, v, SHAPES),
        doc="between knots: linear, or minimum_jerk (rest to rest, smooth)"),
    Key("max_speed", None, _positive, check=optional(_positive),
        doc="the arm's speed limit, m/s: a profile that needs more is refused"),
    Key("max_acceleration", None, _positive, check=optional(_positive),
        doc="the arm's acceleration limit, m/s^2 (needs shape = minimum_jerk)"),
    Key("travel", None, _travel, check=optional(_travel), dump=lambda v: None if v is None else list(v),
        doc="[lowest, highest] d1 the arm can reach, m (default [0, 2 L_r])"),
    Key("inertia", "printed", lambda k, v, cur: choice(k, v, INERTIA_MODES),
        check=lambda k, v: choice(k, v, INERTIA_MODES),
        doc="the arm's inertia: Eq. 8 as printed (no d1), or with the parallel-axis term m_r d1^2"),
    flag_key("reaction", False, "the arm's and payload's acceleration pushes the body back (momentum)"),
    flag_key("inertia_rate", False, "the rate-of-inertia term (d/dt J) omega in roll and pitch"),
    flag_key("feedforward", False, "the controller's model follows the changes of mass, CoM and inertia"),
])
Arm = section_class("Arm", ARM_TABLE, __name__, (
    "The arm's extension profile d1(t) and how its effects are modelled: the keys of ARM_TABLE."))


def _release(key, v, cur=None):
    return number(key, v, *TIME_LIMITS)


def _mass(key, v, cur=None):
    return required(key, v, "a number > 0, kg", lo=0.0, hi=1e4, lo_open=True)


def _time(key, v, cur=None):
    return required(key, v, "a time, s", lo=TIME_LIMITS[0], hi=TIME_LIMITS[1])


PAYLOAD_TABLE = Table("payload", [
    Key("mass", None, _mass, check=_mass, doc="kg, a point mass at the arm's tip"),
    Key("grasp_time", None, _time, check=_time, doc="s"),
    Key("release_time", None, _release, check=optional(_release), doc="s (default: carried to the end)"),
])
Payload = section_class("Payload", PAYLOAD_TABLE, __name__, (
    "A payload grasped at ``grasp_time`` and released at ``release_time`` (None: kept), a point mass "
    "at the arm's tip, L_r / 2 below the arm's CoM."))


def parse_payloads(data, current=()) -> tuple:
    """``[[payload]]`` tables (a TOML array of tables) -> a tuple of Payload; replaces ``current``.

    Parameters
    ----------
    data : list of dict
        The TOML array of ``[[payload]]`` tables, each with ``mass`` (kg), ``grasp_time`` (s)
        and optionally ``release_time`` (s).
    current : tuple of Payload, default ()
        The payloads so far; unused, as the array replaces them whole.

    Returns
    -------
    tuple of Payload

    Raises
    ------
    qmadrc.errors.ScenarioError
        Naming ``payload[i].<key>`` for a malformed entry.
    """
    if not isinstance(data, list):
        raise ScenarioError(f"payload must be an array of tables ([[payload]] in TOML), got {show(data)}")
    out = []
    for i, d in enumerate(data):
        table = Table(f"payload[{i}]", PAYLOAD_TABLE.keys)
        values = table.parse(d, PAYLOAD_TABLE.defaults())
        _mass(f"payload[{i}].mass", values["mass"])
        _time(f"payload[{i}].grasp_time", values["grasp_time"])
        out.append(Payload(**values))
    return tuple(out)


def dump_payloads(payloads) -> list:
    """The payloads as a TOML array of tables (the inverse of :func:`parse_payloads`).

    Parameters
    ----------
    payloads : iterable of Payload
        The scenario's payloads.

    Returns
    -------
    list of dict
        One table per payload; a ``release_time`` of None is left out.
    """
    from dataclasses import asdict

    return [PAYLOAD_TABLE.dump(asdict(p)) for p in payloads]


# --- what a scenario's arm is -------------------------------------------------------------


def active(scenario) -> bool:
    """Whether the scenario has a moving arm or payloads (an ``[arm]`` or a ``[[payload]]``).

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario
        The scenario.

    Returns
    -------
    bool
    """
    return scenario.arm is not None or bool(scenario.payloads)


def constants(scenario) -> dict:
    """The arm's mass, tip offset, lateral offset, reference extension and travel.

    From ``[vehicle.geometry]`` when given, else from the default :class:`~qmadrc.params.Geometry`.

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario
        The scenario.

    Returns
    -------
    dict
        ``m_r`` (kg), ``tip`` (m, L_r / 2 from the arm's CoM to its tip), ``D_r`` (m),
        ``d_ref`` (m, the geometry's d1), ``d_ref2`` (m^2, the d1^2 the stated inertias already
        hold: 0 with a geometry), ``kpa`` (1 for the parallel-axis inertia, else 0) and ``travel``
        ((lowest, highest) d1, m).
    """
    geo = scenario.geometry
    g = geo or Geometry()
    arm = scenario.arm or Arm()
    travel = arm.travel if arm.travel is not None else (0.0, 2.0 * g.L_r)
    kpa = 1.0 if arm.inertia == "parallel_axis" else 0.0
    # With a geometry, its Eq. 9 is the printed inertia (no d1), so the parallel-axis term is
    # measured from d1 = 0; Table 1's stated inertias already hold the arm at its d1.
    dref2 = 0.0 if geo is not None else g.d1 * g.d1
    return dict(m_r=g.m_r, tip=0.5 * g.L_r, D_r=g.D_r, d_ref=g.d1, d_ref2=dref2, kpa=kpa, travel=travel)


def knots(scenario) -> tuple:
    """The arm's extension profile as (t, d1) knots: s, m.

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario
        The scenario; without ``arm.extension``, one knot holds the geometry's d1 from t = 0.

    Returns
    -------
    tuple of tuple
        ((t, d1), ...), times increasing.
    """
    arm = scenario.arm or Arm()
    if arm.extension is not None:
        return arm.extension
    return ((0.0, constants(scenario)["d_ref"]),)


def pack(P: np.ndarray, scenario) -> np.ndarray:
    """``P`` (the true vehicle, packed) with the arm's slots set and its program appended.

    Parameters
    ----------
    P : numpy.ndarray
        The packed plant vector (:func:`qmadrc.plant.pack`), of ``_layout.SIZE``.
    scenario : qmadrc.scenario.Scenario
        Gives the arm and payloads.

    Returns
    -------
    numpy.ndarray
        ``P`` itself when the scenario has no arm or payloads; otherwise a new, longer vector:
        the ``ARM_*`` slots set and, from ``ARM_PROGRAM``, the knot times (s), the knot
        extensions (m) and per payload (mass kg, grasp time s, release time s or inf).
    """
    from .plant import derive

    if not active(scenario):
        return P
    arm = scenario.arm or Arm()
    c = constants(scenario)
    kn = knots(scenario)
    pl = scenario.payloads
    out = np.zeros(L.SIZE + 2 * len(kn) + 3 * len(pl))
    out[:L.SIZE] = P
    out[L.ARM_ON] = 1.0
    out[L.ARM_M0] = P[L.M]
    out[L.ARM_ZG0] = P[L.ZG_TRUE]
    out[L.ARM_I0:L.ARM_I0 + 3] = P[L.IXX], P[L.IYY], P[L.IZZ]
    out[L.ARM_MR] = c["m_r"]
    out[L.ARM_DREF] = c["d_ref"]
    out[L.ARM_DREF2] = c["d_ref2"]
    out[L.ARM_TIP] = c["tip"]
    out[L.ARM_DR2] = c["D_r"] ** 2
    out[L.ARM_KPA] = c["kpa"]
    out[L.ARM_REACT] = 1.0 if arm.reaction else 0.0
    out[L.ARM_JDOT] = 1.0 if arm.inertia_rate else 0.0
    out[L.ARM_FF] = 1.0 if arm.feedforward else 0.0
    out[L.ARM_SHAPE] = float(SHAPES.index(arm.shape))
    out[L.ARM_NK] = len(kn)
    out[L.ARM_NPL] = len(pl)
    out[L.ARM_T] = math.nan
    a = L.ARM_PROGRAM
    out[a:a + len(kn)] = [t for t, _ in kn]
    out[a + len(kn):a + 2 * len(kn)] = [d for _, d in kn]
    b = a + 2 * len(kn)
    for j, p in enumerate(pl):
        out[b + 3 * j:b + 3 * j + 3] = p.mass, p.grasp_time, math.inf if p.release_time is None else p.release_time
    derive(out)
    return out


def state_at(P: np.ndarray, t: float) -> dict:
    """Mass properties of a packed vehicle ``P`` (with its arm program) at time t, by the kernel.

    Parameters
    ----------
    P : numpy.ndarray
        A vector from :func:`pack` (not modified: the kernel runs on a copy).
    t : float
        Time, s.

    Returns
    -------
    dict
        ``d1`` (m), ``mass`` (kg), ``z_G`` (m), ``Ixx``, ``Iyy``, ``Izz`` (kg m^2) and
        ``payload`` (kg held at the tip).
    """
    from .plant import arm_update

    Q = P.copy()
    Q[L.ARM_T] = math.nan
    arm_update(float(t), Q)
    return {"d1": Q[L.ARM_D1], "mass": Q[L.M], "z_G": Q[L.ZG_TRUE], "Ixx": Q[L.IXX], "Iyy": Q[L.IYY],
            "Izz": Q[L.IZZ], "payload": Q[L.ARM_MP]}


def vehicle_at(scenario, P: np.ndarray, t: float) -> Vehicle:
    """The scenario's vehicle with its mass, z_G and inertias at time t.

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario
        Gives the other vehicle parameters.
    P : numpy.ndarray
        The vehicle packed with its arm program (:func:`pack`).
    t : float
        Time, s.

    Returns
    -------
    qmadrc.params.Vehicle
    """
    s = state_at(P, t)
    return scenario.vehicle.replace(mass=s["mass"], z_G=s["z_G"], Ixx=s["Ixx"], Iyy=s["Iyy"], Izz=s["Izz"])


# --- events ------------------------------------------------------------------------------


def events(scenario) -> list[dict]:
    """The run's events in time order: {"time", "kind", "what"} with kind grasp, release, extend
    or retract (the start of each arm movement); those after the end of the run never happen and
    are left out.

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario
        Gives the arm's knots, the payloads and the run's duration.

    Returns
    -------
    list of dict
        ``time`` (s), ``kind`` and ``what`` (a short description, e.g. ``"payload[0] 0.2 kg"``).
    """
    out = []
    kn = knots(scenario)
    for (t0, d0), (t1, d1) in zip(kn, kn[1:]):
        if d1 != d0:
            out.append({"time": t0, "kind": "extend" if d1 > d0 else "retract",
                        "what": f"arm {d0:g} -> {d1:g} m by {t1:g} s"})
    for i, p in enumerate(scenario.payloads):
        out.append({"time": p.grasp_time, "kind": "grasp", "what": f"payload[{i}] {p.mass:g} kg"})
        if p.release_time is not None:
            out.append({"time": p.release_time, "kind": "release", "what": f"payload[{i}] {p.mass:g} kg"})
    T = scenario.simulation.duration
    return sorted((e for e in out if e["time"] <= T), key=lambda e: e["time"])


# --- validation over the whole run ---------------------------------------------------------


def check(scenario, P: np.ndarray) -> None:
    """Refuse an arm or payload programme that cannot run, naming the key (and the time); ``P``
    is the vehicle packed with :func:`pack`.

    Checked: the arm's mass against the vehicle's, each knot within ``arm.travel``, each move's
    peak speed and acceleration against the limits, payloads one at a time, and at the instants
    where they peak over the run the mass properties within :attr:`Vehicle.LIMITS
    <qmadrc.params.Vehicle.LIMITS>`, the CoM coupling solvable and (closed loop) the vehicle able
    to hover. Settings past the end of the run are warned of.

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario
        The scenario.
    P : numpy.ndarray
        The vehicle packed with its arm program.

    Raises
    ------
    qmadrc.errors.ScenarioError
        Naming the key (and the time) that cannot run.
    """
    if not active(scenario):
        return
    arm = scenario.arm or Arm()
    c = constants(scenario)
    T = scenario.simulation.duration
    v = scenario.vehicle
    if scenario.geometry is None and v.mass <= c["m_r"]:
        raise ScenarioError(
            f"vehicle.mass = {v.mass:g} kg must exceed the arm's mass m_r = {c['m_r']:g} kg (taken from the "
            f"default geometry; give [vehicle.geometry] for another arm)")
    kn = knots(scenario)
    lo, hi = c["travel"]
    for i, (t, d) in enumerate(kn):
        key = f"arm.extension[{i}][1]" if arm.extension is not None else "vehicle.geometry.d1"
        if not lo <= d <= hi:
            raise ScenarioError(f"{key} = {d:g} m is outside the arm's travel [{lo:g}, {hi:g}] m (arm.travel)")
    if arm.extension is not None and kn[-1][0] > T:
        warnings.warn(f"arm.extension runs to {kn[-1][0]:g} s, past simulation.duration = {T:g} s: the rest "
                      f"of it is never used", ScenarioWarning, stacklevel=4)
    moves = [(i, t0, t1, abs(d1 - d0)) for i, ((t0, d0), (t1, d1)) in enumerate(zip(kn, kn[1:])) if d1 != d0]
    mj = arm.shape == "minimum_jerk"
    for i, t0, t1, dd in moves:
        dt = t1 - t0
        speed = (MJ_PEAK_SPEED if mj else 1.0) * dd / dt
        if arm.max_speed is not None and speed > arm.max_speed * (1 + 1e-12):
            raise ScenarioError(
                f"arm.extension[{i}]..[{i + 1}] moves {dd:g} m in {dt:g} s: peak speed {speed:.4g} m/s is "
                f"above arm.max_speed = {arm.max_speed:g} m/s; allow at least "
                f"{(MJ_PEAK_SPEED if mj else 1.0) * dd / arm.max_speed:.4g} s")
        if arm.max_acceleration is not None or arm.reaction:
            if not mj:
                why = "arm.max_acceleration" if arm.max_acceleration is not None else "arm.reaction = true"
                raise ScenarioError(
                    f"{why} needs arm.shape = \"minimum_jerk\": a linear profile's acceleration is unbounded at "
                    f"its knots (arm.extension[{i}] at {t0:g} s)")
            acc = MJ_PEAK_ACC * dd / dt**2
            if arm.max_acceleration is not None and acc > arm.max_acceleration * (1 + 1e-12):
                raise ScenarioError(
                    f"arm.extension[{i}]..[{i + 1}] moves {dd:g} m in {dt:g} s: peak acceleration {acc:.4g} m/s^2 "
                    f"is above arm.max_acceleration = {arm.max_acceleration:g} m/s^2; allow at least "
                    f"{math.sqrt(MJ_PEAK_ACC * dd / arm.max_acceleration):.4g} s")
    spans = []
    for i, p in enumerate(scenario.payloads):
        if p.release_time is not None and p.release_time <= p.grasp_time:
            raise ScenarioError(f"payload[{i}].release_time = {p.release_time:g} s must be after its "
                                f"grasp_time = {p.grasp_time:g} s")
        # An event after the end is a setting with no effect, warned of like every other one
        # (arm.extension, faults, gusts): valid, and never happens.
        if p.grasp_time > T:
            warnings.warn(InertSetting(f"payload[{i}].grasp_time = {p.grasp_time:g} s is after the end of the run "
                                       f"(simulation.duration = {T:g} s): the payload is never grasped",
                                       f"payload[{i}]"), stacklevel=4)
            continue
        if p.release_time is not None and p.release_time > T:
            warnings.warn(f"payload[{i}].release_time = {p.release_time:g} s is after the end of the run "
                          f"(simulation.duration = {T:g} s): the payload is carried to the end, never released",
                          ScenarioWarning, stacklevel=4)
        spans.append((p.grasp_time, math.inf if p.release_time is None else p.release_time, i))
    spans.sort()
    for (a0, a1, i), (b0, b1, j) in zip(spans, spans[1:]):
        if b0 < a1:
            raise ScenarioError(
                f"payload[{j}].grasp_time = {b0:g} s: the tip still holds payload[{i}] (until "
                f"{'the end' if a1 == math.inf else f'{a1:g} s'}); one payload at a time on one tip")
    _check_over_run(scenario, P, T)


def _sample_times(scenario, T: float) -> list[float]:
    """Times at which the mass properties reach their extremes: between breakpoints (knots,
    events) d1 is monotone and the payload fixed, so both ends of every interval (just inside)."""
    br = {0.0, T}
    br.update(t for t, _ in knots(scenario) if 0.0 <= t <= T)
    for p in scenario.payloads:
        br.add(p.grasp_time)
        if p.release_time is not None:
            br.add(p.release_time)
    br = sorted(b for b in br if 0.0 <= b <= T)
    out = []
    for a, b in zip(br, br[1:]):
        eps = min(1e-9, (b - a) / 4)
        out += [a, a + eps, 0.5 * (a + b), b - eps]
    return out + [T]


def _check_over_run(scenario, P: np.ndarray, T: float) -> None:
    v = scenario.vehicle
    com = scenario.disturbances.com_coupling
    closed = controllers.closed_loop(scenario.controller.kind)
    for t in _sample_times(scenario, T):
        s = state_at(P, t)
        where = f"at t = {t:.6g} s (arm at d1 = {s['d1']:.4g} m, payload {s['payload']:g} kg)"
        for k in ("mass", "z_G", "Ixx", "Iyy", "Izz"):
            lo, hi, _ = Vehicle.LIMITS[k]
            if not lo <= s[k] <= hi:
                raise ScenarioError(f"the arm and payloads make vehicle.{k} = {s[k]:.6g} {where}, outside "
                                    f"[{lo:g}, {hi:g}] (vehicle.{k}'s range)")
        if com:
            det = 1.0 - s["mass"] * s["z_G"] ** 2
            if det < MIN_COM_DETERMINANT:
                raise ScenarioError(
                    f"the arm and payloads make 1 - m z_G^2 = {det:.4g} {where} (m = {s['mass']:.4g} kg, "
                    f"z_G = {s['z_G']:.4g} m); it must stay >= {MIN_COM_DETERMINANT} for the Eq. 6 CoM coupling "
                    f"(arm.extension, payload[].mass)")
        if closed and s["mass"] * v.g >= v.max_thrust:
            raise ScenarioError(
                f"the vehicle cannot hover {where}: it weighs m g = {s['mass'] * v.g:.4g} N and the rotors give at "
                f"most 4 kf omega_max^2 = {v.max_thrust:.4g} N (payload[].mass, vehicle.kf, vehicle.omega_max)")
