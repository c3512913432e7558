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
from dataclasses import asdict

import numpy as np

from ..blocks import _layout as L
from ..control import kinds as controllers
from ..errors import InertSetting, ScenarioError, ScenarioWarning, show
from ..config.fields import Key, Table, choice, flag_key, number, numbers, optional, required, section_class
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


def _extension(key, v, cur=None, what="[t, d1] pairs (s, m)", limits=EXTENSION_LIMITS):
    """[[t, d1], ...]: at least one knot, times strictly increasing."""
    if isinstance(v, tuple):
        v = list(v)
    if not isinstance(v, list) or not v:
        raise ScenarioError(f"{key} must be a list of {what}, at least one, got {show(v)}")
    out = []
    for i, p in enumerate(v):
        if isinstance(p, tuple):
            p = list(p)
        if not isinstance(p, list) or len(p) != 2:
            raise ScenarioError(f"{key}[{i}] must be a pair: {what}, got {show(p)}")
        out.append((number(f"{key}[{i}][0]", p[0], *TIME_LIMITS), number(f"{key}[{i}][1]", p[1], *limits)))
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


def _vec3(key, v, cur=None):
    return tuple(numbers(key, v, 3, -100.0, 100.0)) if isinstance(v, (list, tuple)) else _bad_vec3(key, v)


def _bad_vec3(key, v):
    raise ScenarioError(f"{key} must be a list of 3 numbers [x, y, z], got {show(v)}")


def _axis(key, v, cur=None):
    a = _vec3(key, v)
    if not math.hypot(*a) > 1e-9:
        raise ScenarioError(f"{key} = {list(a)}: a joint's axis must not be zero")
    return a


def _link_inertia(key, v, cur=None):
    if not isinstance(v, (list, tuple)) or len(v) not in (3, 6):
        raise ScenarioError(f"{key} must be [Ixx, Iyy, Izz] or [Ixx, Iyy, Izz, Ixy, Ixz, Iyz] (kg m^2, about the "
                            f"link's CoM), got {show(v)}")
    out = tuple(number(f"{key}[{i}]", x, -1e3, 1e3) for i, x in enumerate(v))
    ev = np.linalg.eigvalsh(link_inertia(out))
    tol = 1e-12 * max(1.0, float(np.abs(ev).max()))
    if ev.min() < -tol or (ev.sum() - 2.0 * ev.max()) < -tol:
        raise ScenarioError(f"{key} = {list(out)} is not a rigid body's inertia: its principal moments "
                            f"{', '.join(f'{e:.4g}' for e in ev)} kg m^2 must be >= 0 and each at most the sum of "
                            f"the other two")
    return out


def _profile(key, v, cur=None):
    return _extension(key, v, what="[t, q] pairs (s; m, or deg for a revolute joint)", limits=(-1e4, 1e4, False))


def _limits(key, v, cur=None):
    if isinstance(v, tuple):
        v = list(v)
    if not isinstance(v, list) or len(v) != 2:
        raise ScenarioError(f"{key} must be a pair [lowest, highest] (m, or deg for a revolute joint), got {show(v)}")
    lo = number(f"{key}[0]", v[0], -1e4, 1e4)
    hi = number(f"{key}[1]", v[1], -1e4, 1e4)
    if hi <= lo:
        raise ScenarioError(f"{key} = [{lo:g}, {hi:g}]: the highest must exceed the lowest")
    return (lo, hi)


JOINTS = ("prismatic", "revolute")
LINK_TABLE = Table("arm.link", [
    Key("joint", "revolute", lambda k, v, cur: choice(k, v, JOINTS), check=lambda k, v: choice(k, v, JOINTS),
        doc="prismatic or revolute"),
    Key("axis", (0.0, 1.0, 0.0), _axis, check=_axis, dump=list, doc="[x, y, z], the joint's axis in the parent's frame "
        "(normalised)"),
    Key("origin", (0.0, 0.0, 0.0), _vec3, check=_vec3, dump=list,
        doc="[x, y, z], m: the joint's position in the parent's frame (the first link's parent is the frame, "
            "origin at the rotor hub, z up)"),
    Key("mass", None, lambda k, v, cur: required(k, v, "a number > 0, kg", lo=0.0, hi=1e3, lo_open=True),
        check=lambda k, v: required(k, v, "a number > 0, kg", lo=0.0, hi=1e3, lo_open=True), doc="kg",
        required="the link's mass, kg"),
    Key("com", (0.0, 0.0, 0.0), _vec3, check=_vec3, dump=list, doc="[x, y, z], m: the link's CoM in its frame"),
    Key("inertia", (0.0, 0.0, 0.0), _link_inertia, check=_link_inertia, dump=list,
        doc="[Ixx, Iyy, Izz] or with [Ixy, Ixz, Iyz], kg m^2: about the link's CoM, link frame"),
    Key("tip", (0.0, 0.0, 0.0), _vec3, check=_vec3, dump=list,
        doc="[x, y, z], m: the tip in the link's frame, where payloads attach (the last link's)"),
    Key("limits", None, _limits, check=optional(_limits), dump=lambda v: None if v is None else list(v),
        doc="[lowest, highest] joint position, m or deg: a profile outside is refused"),
    Key("profile", ((0.0, 0.0),), _profile, check=_profile, dump=lambda p: [list(x) for x in p],
        doc="[t, q] knots (s; m, or deg for a revolute joint), held before the first and after the last; "
            "shaped by arm.shape"),
    Key("max_speed", None, _positive, check=optional(_positive), doc="m/s or deg/s: a profile that needs more is refused"),
    Key("max_acceleration", None, _positive, check=optional(_positive),
        doc="m/s^2 or deg/s^2: a profile that needs more is refused"),
])
Link = section_class("Link", LINK_TABLE, __name__, (
    "One link of the arm's chain (``[[arm.link]]``, plant.model = \"rigid_body\"): its joint, its "
    "mass properties and its profile."))


def _links(key, v, cur=None):
    if isinstance(v, tuple) and all(isinstance(x, Link) for x in v):
        out = v
    else:
        if not isinstance(v, (list, tuple)) or not all(isinstance(x, dict) for x in v):
            raise ScenarioError(f"{key} must be an array of tables ([[arm.link]] in TOML), got {show(v)}")
        out = []
        for i, d in enumerate(v):
            table = Table(f"{key}[{i}]", LINK_TABLE.keys)
            out.append(Link(**table.parse(d, LINK_TABLE.defaults())))
        out = tuple(out)
    if len(out) > L.NLINK:
        raise ScenarioError(f"{key} has {len(out)} links: at most {L.NLINK}")
    return out


# The links reach "link"'s dump as dicts when the Arm is dumped through asdict (which recurses into
# the tuple of Link), as Links when dumped on their own.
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
    Key("link", (), _links, check=_links, dump=lambda ls: [LINK_TABLE.dump(x if isinstance(x, dict) else asdict(x)) for x in ls],
        doc="[[arm.link]] tables: the arm as a chain of up to 4 links on plant.model = 'rigid_body' "
            "(docs/model.md, section 3b); none: the [arm] keys above as one prismatic link"),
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
    if P[L.RIGID_ON] != 0.0:
        return _pack_chain(P, scenario)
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


def _pa(v) -> np.ndarray:
    """The parallel-axis tensor |v|^2 1 - v v^T (times a mass: a point mass's inertia about 0)."""
    v = np.asarray(v, dtype=float)
    return v @ v * np.eye(3) - np.outer(v, v)


def chain(scenario, P: np.ndarray) -> tuple:
    """The rigid plant's arm as a chain: (base, links, tip, profiles, shapes), SI units.

    ``[[arm.link]]`` gives the links; the frame is ``[vehicle]`` (mass, CoM z_G below the hub,
    inertias about that CoM) without them. Without links, today's ``[arm]`` is one prismatic link
    along -z body at D_r from the axis, its CoM d1 below the hub, its mass m_r, the payloads
    L_r / 2 below its CoM; the frame is what remains of ``[vehicle]`` (which holds the arm at the
    geometry's d1) when that link is taken out (docs/model.md, section 3b).

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario
        The scenario.
    P : numpy.ndarray
        The packed plant block (mass, z_G and inertias read from it).

    Returns
    -------
    tuple
        For :func:`qmadrc.multibody.pack`.

    Raises
    ------
    qmadrc.errors.ScenarioError
        When the frame left after taking out the arm has no physical inertia.
    """
    arm = scenario.arm or Arm()
    M, zG = float(P[L.M]), float(P[L.ZG_TRUE])
    J = np.diag([P[L.IXX], P[L.IYY], P[L.IZZ]])
    G0 = np.array([0.0, 0.0, -zG])
    shape = SHAPES.index(arm.shape)
    if arm.link:
        links, profiles = [], []
        for lk in arm.link:
            rev = lk.joint == "revolute"
            f = math.pi / 180.0 if rev else 1.0
            links.append(dict(joint=lk.joint, axis=lk.axis, origin=lk.origin, mass=lk.mass, com=lk.com,
                              inertia=link_inertia(lk.inertia)))
            profiles.append([(t, f * q) for t, q in lk.profile])
        return (M, G0, J), links, arm.link[-1].tip, profiles, [shape] * len(links)
    c = constants(scenario)
    mr, D, dref = c["m_r"], c["D_r"], c["d_ref"]
    gr = np.array([D, 0.0, -dref])
    mb = M - mr
    cb = (M * G0 - mr * gr) / mb
    if arm.inertia == "parallel_axis":
        # The stated inertias are the whole vehicle's about its CoM with the arm at d1: the frame's
        # own is what remains when the arm's point mass is taken out.
        Jb = J - mr * _pa(gr - G0) - mb * _pa(cb - G0)
        ev = np.linalg.eigvalsh(Jb)
        if not ev.min() > 0.0:
            raise ScenarioError(
                f"arm.inertia = \"parallel_axis\" reads vehicle.Ixx, Iyy, Izz as the whole vehicle's about its CoM "
                f"with the arm (m_r = {mr:g} kg) at d1 = {dref:g} m; taking the arm out leaves the frame an inertia "
                f"with principal moment {ev.min():.4g} kg m^2 < 0, so the stated inertias cannot hold that arm "
                f"(raise them, or use arm.inertia = \"printed\": the stated inertias as the bodies' own, Eqs. 8-9)")
    else:
        # "printed": Eqs. 8-9 as printed have no d1 term, and Table 1's Ixx = 0.018 kg m^2 could not
        # hold a 0.4 kg arm 0.32 m from the CoM (0.041 kg m^2 alone): the stated inertias are the
        # frame's and the arm's own, about their CoMs, and the chain adds every parallel-axis term.
        Jb = J
    link = dict(joint="prismatic", axis=(0.0, 0.0, -1.0), origin=(D, 0.0, 0.0), mass=mr, com=(0.0, 0.0, 0.0),
                inertia=np.zeros((3, 3)))
    return (mb, cb, Jb), [link], (0.0, 0.0, -c["tip"]), [list(knots(scenario))], [shape]


def link_inertia(v) -> np.ndarray:
    """``[Ixx, Iyy, Izz]`` or ``[Ixx, Iyy, Izz, Ixy, Ixz, Iyz]`` -> the (3, 3) tensor.

    Parameters
    ----------
    v : sequence of float
        Three or six entries, kg m^2.

    Returns
    -------
    numpy.ndarray
    """
    v = list(v) + [0.0] * (6 - len(v))
    return np.array([[v[0], v[3], v[4]], [v[3], v[1], v[5]], [v[4], v[5], v[2]]])


def _pack_chain(P: np.ndarray, scenario) -> np.ndarray:
    from . import multibody
    from .plant import derive

    arm = scenario.arm or Arm()
    base, links, tip, profiles, shapes = chain(scenario, P)
    pl = [(p.mass, p.grasp_time, math.inf if p.release_time is None else p.release_time) for p in scenario.payloads]
    out = multibody.pack(P, base, links, tip, profiles, pl, shapes)
    out[L.ARM_ON] = 1.0
    # The stated vehicle's inertias: the rotational drag and wind act as torques of these (rigid._chain_accelerations).
    out[L.ARM_I0:L.ARM_I0 + 3] = P[L.IXX], P[L.IYY], P[L.IZZ]
    out[L.ARM_FF] = 1.0 if arm.feedforward else 0.0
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
    for i, lk in enumerate(scenario.arm.link if scenario.arm is not None else ()):
        unit = "deg" if lk.joint == "revolute" else "m"
        for (t0, q0), (t1, q1) in zip(lk.profile, lk.profile[1:]):
            if q1 != q0:
                out.append({"time": t0, "kind": "move", "what": f"link {i + 1} {q0:g} -> {q1:g} {unit} by {t1:g} s"})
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
    _check_chain(scenario, arm)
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
        _move_limits(f"arm.extension[{i}]..[{i + 1}]", dd, t1 - t0, "m", mj, "arm.max_speed", arm.max_speed)
        if arm.max_acceleration is not None or arm.reaction:
            if not mj:
                why = "arm.max_acceleration" if arm.max_acceleration is not None else "arm.reaction = true"
                raise ScenarioError(
                    f"{why} needs arm.shape = \"minimum_jerk\": a linear profile's acceleration is unbounded at "
                    f"its knots (arm.extension[{i}] at {t0:g} s)")
            _move_limits(f"arm.extension[{i}]..[{i + 1}]", dd, t1 - t0, "m", mj, "arm.max_acceleration",
                         arm.max_acceleration, acceleration=True)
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


def _move_limits(where: str, dd: float, dt: float, unit: str, mj: bool, key: str, limit, acceleration=False):
    """Refuse a move of ``dd`` (m or deg) in ``dt`` s whose peak speed (or acceleration) is above
    ``limit`` (the key ``key``; None: no limit), naming the time the move needs."""
    if limit is None:
        return
    if acceleration:
        peak, what, need = MJ_PEAK_ACC * dd / dt**2, "acceleration", math.sqrt(MJ_PEAK_ACC * dd / limit)
    else:
        k = MJ_PEAK_SPEED if mj else 1.0
        peak, what, need = k * dd / dt, "speed", k * dd / limit
    if peak > limit * (1 + 1e-12):
        per = f"{unit}/s^2" if acceleration else f"{unit}/s"
        raise ScenarioError(f"{where} moves {dd:g} {unit} in {dt:g} s: peak {what} {peak:.4g} {per} is above "
                            f"{key} = {limit:g} {per}; allow at least {need:.4g} s")


def _check_chain(scenario, arm) -> None:
    """The chain's own rules: links only on the rigid plant, the [arm] keys each model reads,
    profiles within their limits and a rigid plant's moves smooth (a linear profile's velocity
    jumps at its knots: an impulse that kinematic joints cannot apply)."""
    rigid = scenario.plant.model == "rigid_body"
    if arm.link and not rigid:
        raise ScenarioError(
            "arm.link (a chain of links) needs plant.model = \"rigid_body\": the paper plant's Eqs. 6, 11 "
            "know only a CoM shift along body z (its quasi-static arm is the [arm] keys without links)")
    if not rigid:
        return
    default = Arm()
    if arm.link and arm.extension is not None:
        raise ScenarioError("arm.extension is the one-link arm's profile; with [[arm.link]] each link has its own "
                            "(arm.link[i].profile)")
    for k in ("inertia", "reaction", "inertia_rate") if arm.link else ("reaction", "inertia_rate"):
        if getattr(arm, k) != getattr(default, k):
            warnings.warn(InertSetting(
                f"arm.{k} = {getattr(arm, k)!r} has no effect on plant.model = 'rigid_body'"
                + (" with [[arm.link]]: [vehicle] is then the frame without the links" if k == "inertia" else
                   f": its arm is a multibody whose reactions and rates of inertia follow from the links (arm.{k} "
                   f"selects a paper-plant correction)"), f"arm.{k}"), stacklevel=5)
    if not scenario.disturbances.com_coupling:
        warnings.warn(InertSetting(
            "disturbances.com_coupling = false has no effect with an arm on plant.model = 'rigid_body': the "
            "system's CoM follows from the frame and the links", "disturbances.com_coupling"), stacklevel=5)
    mj = arm.shape == "minimum_jerk"
    profiles = ([(f"arm.link[{i}].profile", lk.profile) for i, lk in enumerate(arm.link)] if arm.link
                else [("arm.extension", knots(scenario))])
    for key, kn in profiles:
        if not mj and any(b != a for (_, a), (_, b) in zip(kn, kn[1:])):
            raise ScenarioError(
                f"{key} moves with arm.shape = \"linear\": on plant.model = 'rigid_body' the arm is a multibody and a "
                f"linear profile's velocity jumps at its knots (an impulse the joints cannot apply); use "
                f"arm.shape = \"minimum_jerk\"")
    for i, lk in enumerate(arm.link):
        unit = "deg" if lk.joint == "revolute" else "m"
        if lk.limits is not None:
            lo, hi = lk.limits
            for j, (t, q) in enumerate(lk.profile):
                if not lo <= q <= hi:
                    raise ScenarioError(f"arm.link[{i}].profile[{j}][1] = {q:g} {unit} is outside the joint's limits "
                                        f"[{lo:g}, {hi:g}] {unit} (arm.link[{i}].limits)")
        for j, ((t0, q0), (t1, q1)) in enumerate(zip(lk.profile, lk.profile[1:])):
            dq, where = abs(q1 - q0), f"arm.link[{i}].profile[{j}]..[{j + 1}]"
            if dq == 0.0:
                continue
            _move_limits(where, dq, t1 - t0, unit, True, f"arm.link[{i}].max_speed", lk.max_speed)
            _move_limits(where, dq, t1 - t0, unit, True, f"arm.link[{i}].max_acceleration", lk.max_acceleration,
                         acceleration=True)
    for i, lk in enumerate(arm.link[:-1]):
        if lk.tip != (0.0, 0.0, 0.0):
            warnings.warn(InertSetting(f"arm.link[{i}].tip has no effect: payloads attach at the last link's tip "
                                       f"(arm.link[{len(arm.link) - 1}].tip)", f"arm.link[{i}].tip"), stacklevel=5)


def _sample_times(scenario, T: float) -> list[float]:
    """Times at which the mass properties reach their extremes: between breakpoints (knots,
    events) d1 is monotone and the payload fixed, so both ends of every interval (just inside)."""
    br = {0.0, T}
    br.update(t for t, _ in knots(scenario) if 0.0 <= t <= T)
    for lk in (scenario.arm.link if scenario.arm is not None else ()):
        br.update(t for t, _ in lk.profile if 0.0 <= t <= T)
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
