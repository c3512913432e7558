"""Hypothesis strategies for qmadrc scenarios and requirements.

``valid_scenario_dicts()`` draws partial scenarios (the form of a TOML file) over every key of
``qmadrc scenario show`` and their alternative forms (a number or a per-channel table, a number
or a list, gains or bandwidths, a geometry instead of mass and inertias), each value inside its
key's allowed range. Such a scenario may still be refused as a combination (a vehicle that
cannot hover, a skid height under the ground-effect pole, an unstable Euler observer) -- with a
named error -- or diverge; the properties accept that.

``invalid_scenario_dicts()`` takes a valid one and breaks exactly one key (wrong type,
non-finite, out of range, a number too large for a float, wrong length, an unknown key, a
section that is not a table) and returns it with the full dotted key the refusal must name.

``toml_text()`` is an independent TOML writer (inline tables only) so that files for the CLI
and the parser are not written by the code under test.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from hypothesis import strategies as st

CHANNELS = ("roll", "pitch", "yaw", "altitude")
STATE_NAMES = ("phi", "dphi", "theta", "dtheta", "psi", "dpsi", "z", "dz", "x", "dx", "y", "dy")
SECTIONS = ("vehicle", "disturbances", "controller", "reference", "initial", "sensors", "simulation", "arm",
            "mission", "turbulence", "plant", "actuators")
# [[payload]] is an array of tables: its keys are named as payload[i].mass (not broken one by one
# by the generic machinery below, which breaks tables).
PAYLOAD_KEYS = ("mass", "grasp_time", "release_time")
# [[fault]] and [[gust]] likewise (qmadrc.faults, qmadrc.wind).
FAULT_KEYS = ("kind", "rotor", "efficiency", "channel", "start", "end")
GUST_KEYS = ("axis", "amplitude", "start", "duration", "shape")
ARRAY_KEYS = {"payload": PAYLOAD_KEYS, "fault": FAULT_KEYS, "gust": GUST_KEYS}
# [[arm.link]] is an array of tables inside [arm]: known by name here; its values are tested by
# tests/test_multibody.py (every key refused by name), not generated.
NESTED_ARRAY_KEYS = {"arm.link": ("joint", "axis", "origin", "mass", "com", "inertia", "tip", "limits", "profile",
                                  "max_speed", "max_acceleration")}
INF = math.inf

# ---------------------------------------------------------------------------------------------
# Key schema: every key a scenario file may hold, with its type and allowed range (scenario.py,
# params.py, disturbances.py, adrc.py).
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Num:
    lo: float = -INF
    hi: float = INF
    lo_open: bool = False
    integer: bool = False


@dataclass(frozen=True)
class Bool:
    pass


@dataclass(frozen=True)
class Str:
    pass


@dataclass(frozen=True)
class Enum:
    choices: tuple


@dataclass(frozen=True)
class Vec:
    """A number (broadcast) or a list of exactly n numbers."""

    n: int
    elem: Num


@dataclass(frozen=True)
class Chan:
    """A value for every channel or a table {roll, pitch, yaw, altitude} of values."""

    elem: object  # Num or Gains


@dataclass(frozen=True)
class Gains:
    """Three ESO gains [p1, p2, p3], s^3 + p1 s^2 + p2 s + p3 Hurwitz."""


@dataclass(frozen=True)
class Waypoints:
    """A list of at least one [x, y, z, yaw_deg] with z >= 0 (the ground)."""


@dataclass(frozen=True)
class Profile:
    """A list of at least one [t, value] pair, t >= 0 non-decreasing."""

    value: Num = Num()


POS = Num(0.0, lo_open=True)
NONNEG = Num(0.0)
ANY = Num()

# Ranges as the package declares them (the vehicle's and geometry's from its tables, the others
# copied from its key tables); test_the_strategies_know_every_key keeps this list complete.
_VEHICLE = {"mass": (1e-3, 1e4, False), "g": (0.0, 100.0, False), "Ixx": (1e-7, 1e4, False),
            "Iyy": (1e-7, 1e4, False), "Izz": (1e-7, 1e4, False), "arm_length": (1e-3, 100.0, False),
            "rotor_radius": (1e-3, 10.0, False), "Jr": (0.0, 10.0, False), "z_G": (-10.0, 10.0, False),
            "kf": (1e-9, 1.0, False), "km": (1e-12, 1.0, False), "omega_max": (1.0, 1e5, False)}
_GEOMETRY = {"m_q": (1e-3, 1e4, False), "R_q": (1e-4, 10.0, False), "L_q": (1e-3, 100.0, False),
             "m_r": (1e-4, 1e4, False), "W_r": (1e-4, 10.0, False), "H_r": (1e-4, 10.0, False),
             "L_r": (1e-3, 100.0, False), "D_r": (0.0, 100.0, False), "d1": (-100.0, 100.0, False)}
KINDS = ("off", "pd", "adrc", "pid")
try:
    from qmadrc.params import Geometry as _G
    from qmadrc.params import Vehicle as _V

    _VEHICLE = dict(getattr(_V, "LIMITS", _VEHICLE))
    _GEOMETRY = dict(getattr(_G, "LIMITS", _GEOMETRY))
except ImportError:  # pragma: no cover
    pass
# Each kind's own [controller] keys (a scenario of one kind refuses another kind's keys).
KIND_KEYS = {"off": ("open_loop_U",), "pd": ("kp", "kd", "controller_bandwidth"),
             "adrc": ("kp", "kd", "controller_bandwidth"), "pid": ("kp", "kd", "controller_bandwidth", "ki",
                                                                   "anti_windup_time")}
try:
    from qmadrc.controllers import BUILTIN as _BUILTIN

    KINDS = tuple(m.NAME for m in _BUILTIN)
    KIND_KEYS = {m.NAME: tuple(k.name for k in m.KEYS) for m in _BUILTIN}
except ImportError:  # pragma: no cover
    pass
_OWN_KEYS = {k for ks in KIND_KEYS.values() for k in ks}


def own_kind(ctrl: dict, key: str | None = None) -> None:
    """Make the [controller] table ``ctrl`` one kind's: the kind of ``key`` (a kind's own key) if
    given, and without the keys of other kinds."""
    kind = ctrl.get("kind", "adrc")
    if key is not None and key in _OWN_KEYS and key not in KIND_KEYS.get(kind, ()):
        kind = ctrl["kind"] = next(k for k in KINDS if key in KIND_KEYS[k])
    for k in [k for k in ctrl if k in _OWN_KEYS and k not in KIND_KEYS.get(kind, ())]:
        del ctrl[k]


def _num(t, integer=False):
    lo, hi, lo_open = t
    return Num(lo, hi, lo_open, integer)


GAIN = Num(0.0, 1e8, lo_open=True)
BANDWIDTH = Num(1e-6, 1e4)
PROFILE_TIME = Num(0.0, 1e6)
REFERENCE_LIMITS = {"roll_deg": Num(-90.0, 90.0), "pitch_deg": Num(-90.0, 90.0), "yaw_deg": Num(-3600.0, 3600.0),
                    "altitude": Num(-1e4, 1e4)}
RHO = Num(0.0, 1e3)
SKID = Num(1e-3, 100.0)  # skids at least a millimetre (below, G = 0/0 with rho = 0)
SCHEMA: dict[str, object] = {
    "name": Str(),
    "description": Str(),
    **{f"vehicle.{k}": _num(v) for k, v in _VEHICLE.items()},
    **{f"vehicle.geometry.{k}": _num(v) for k, v in _GEOMETRY.items()},
    "disturbances.drag": Bool(),
    "disturbances.drag_k": Vec(6, Num(0.0, 1e3)),
    "disturbances.ground_effect": Bool(),
    "disturbances.ground_effect_rho": RHO,
    "disturbances.skid_height": SKID,
    "disturbances.wind": Bool(),
    "disturbances.wind_alpha": Vec(6, Num(-1e3, 1e3)),
    "disturbances.wind_beta": Vec(6, Num(-1e3, 1e3)),
    "disturbances.wind_frequency": Num(0.0, 1e4),
    "disturbances.wind_phase": Vec(6, Num(-1e3, 1e3)),
    "disturbances.com_coupling": Bool(),
    "disturbances.ground_contact": Bool(),
    "controller.kind": Enum(KINDS),
    "controller.rate_hz": Num(1.0, 1e6),
    "controller.discretisation": Enum(("zoh", "euler")),
    "controller.eso_gains": Chan(Gains()),
    "controller.eso_bandwidth": Chan(BANDWIDTH),
    "controller.kp": Chan(GAIN),
    "controller.kd": Chan(GAIN),
    "controller.ki": Chan(Num(0.0, 1e8)),
    "controller.anti_windup_time": Chan(Num(1e-4, 1e4)),
    "controller.controller_bandwidth": Chan(BANDWIDTH),
    "controller.bhat_ground_effect": Bool(),
    "controller.bhat_scale": Chan(Num(1e-3, 1e3)),
    "controller.open_loop_U": Vec(4, Num(-1e4, 1e4)),
    **{f"controller.model.{k}": _num(v) for k, v in _VEHICLE.items()},
    "controller.model.ground_effect": Bool(),
    "controller.model.ground_effect_rho": RHO,
    "controller.model.skid_height": SKID,
    **{f"reference.{k}": v for k, v in REFERENCE_LIMITS.items()},
    **{f"reference.{k}_profile": Profile(v) for k, v in REFERENCE_LIMITS.items()},
    **{f"initial.{k}": Num(-1e4, 1e4) for k in STATE_NAMES},
    **{f"sensors.noise_{k}": Num(0.0, 1e3) for k in STATE_NAMES},
    "sensors.seed": Num(0, 2**63 - 1, integer=True),
    "sensors.log": Bool(),
    "arm.extension": Profile(Num(-100.0, 100.0)),
    "arm.shape": Enum(("linear", "minimum_jerk")),
    "arm.max_speed": Num(0.0, 1e6, lo_open=True),
    "arm.max_acceleration": Num(0.0, 1e6, lo_open=True),
    "arm.travel": Vec(2, Num(0.0, 100.0)),
    "arm.inertia": Enum(("printed", "parallel_axis")),
    "arm.reaction": Bool(),
    "arm.inertia_rate": Bool(),
    "arm.feedforward": Bool(),
    "mission.waypoints": Waypoints(),
    "mission.speed": Num(0.0, 100.0, lo_open=True),
    "mission.max_acceleration": Num(0.0, 100.0, lo_open=True),
    "mission.yaw_rate_deg": Num(0.0, 3600.0, lo_open=True),
    "mission.acceptance_radius": Num(0.0, 1e3, lo_open=True),
    "mission.hold": Num(0.0, 1e5),
    "mission.takeoff": Bool(),
    "mission.land": Bool(),
    "mission.landing_speed": Num(0.0, 100.0, lo_open=True),
    "mission.profile": Enum(("trapezoidal", "minimum_jerk")),
    "mission.max_tilt_deg": Num(0.0, 60.0, lo_open=True),
    "mission.position_controller": Enum(("pd", "adrc")),
    "mission.position_kp": Num(0.0, 1e4, lo_open=True),
    "mission.position_kd": Num(0.0, 1e4),
    "mission.position_eso_bandwidth": Num(0.01, 1e3),
    "mission.position_rate_hz": Num(0.0, 1e6),
    "sensors.gyro_noise_density": Num(0.0, 1.0),
    "sensors.gyro_bias_walk": Num(0.0, 1.0),
    "sensors.attitude": Enum(("ideal", "complementary")),
    "sensors.attitude_crossover_hz": Num(0.0, 100.0, lo_open=True),
    "sensors.accel_noise_density": Num(0.0, 10.0),
    "sensors.position_rate_hz": Num(0.0, 1e6),
    "sensors.position_delay": Num(0.0, 10.0),
    "simulation.validity_angle_deg": Num(0.0, 180.0, lo_open=True),
    "simulation.duration": Num(0.0, 1e6, lo_open=True),
    "simulation.substeps": Num(1, 1000, integer=True),
    "simulation.log_every": Num(1, 10**9, integer=True),
    "simulation.max_angle_deg": Num(0.0, 180.0, lo_open=True),
    "simulation.max_rate": Num(0.0, 1e6, lo_open=True),
    "simulation.max_speed": Num(0.0, 1e6, lo_open=True),
    "simulation.max_distance": Num(0.0, 1e6, lo_open=True),
    "simulation.max_steps": Num(1, 10**13, integer=True),
    "turbulence.enabled": Bool(),
    "turbulence.w20": Num(0.0, 50.0),
    "turbulence.altitude": Num(3.0, 304.8),
    "turbulence.airspeed": Num(0.1, 100.0),
    "turbulence.seed": Num(0, 2**53 - 1, integer=True),
    "plant.model": Enum(("paper", "rigid_body")),
    "plant.com_form": Enum(("model", "printed")),
    "plant.aero_at": Enum(("com", "hub")),
    "plant.rotor_reaction": Bool(),
    "actuators.motor_time_constant": Num(0.0, 1.0),
    "actuators.slew_rate": Num(0.0, 1e7),
    "actuators.delay_periods": Num(0, 100, integer=True),
    "actuators.resolution": Num(0, 2**24, integer=True),
}
TABLES = ("",) + SECTIONS + ("vehicle.geometry", "controller.model")
GEOMETRY_DERIVED = ("mass", "z_G", "Ixx", "Iyy", "Izz")

_KEY_RE = re.compile(r"(?<![\w.])((?:" + "|".join(("name", "description") + tuple(ARRAY_KEYS) + SECTIONS) + r")(?:\.[A-Za-z_]\w*"
                     r"|\[\d+\])*)")


def known_key(dotted: str) -> bool:
    """Whether ``dotted`` (e.g. "controller.eso_gains.roll[1]") is a scenario key or an element of one."""
    k = re.sub(r"\[\d*\]", "", dotted)
    if k in SCHEMA or k in {f"{a}.{p}" for a, keys in ARRAY_KEYS.items() for p in keys}:
        return True
    if k in NESTED_ARRAY_KEYS or k in {f"{a}.{p}" for a, keys in NESTED_ARRAY_KEYS.items() for p in keys}:
        return True
    head, _, last = k.rpartition(".")
    return last in CHANNELS and isinstance(SCHEMA.get(head), Chan)


def keys_named(message: str) -> list[str]:
    """The scenario keys a message names."""
    return [m for m in _KEY_RE.findall(message) if known_key(m)]


def names_key(message: str, key: str) -> bool:
    """``key`` appears in ``message`` as a whole dotted key (or the head of a longer one)."""
    return re.search(r"(?<![\w])" + re.escape(key) + r"(?![A-Za-z0-9_])", message) is not None


# ---------------------------------------------------------------------------------------------
# Valid values
# ---------------------------------------------------------------------------------------------


def floats(lo, hi):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def around(default, lo=0.5, hi=2.0):
    """A positive value near ``default`` (a factor lo..hi), sometimes an int, sometimes the default."""
    return st.one_of(st.just(default), floats(default * lo, default * hi))


def vec(n, elem):
    return st.one_of(elem, st.lists(elem, min_size=n, max_size=n))


def chan(elem):
    return st.one_of(elem, st.fixed_dictionaries({}, optional={ch: elem for ch in CHANNELS}))


@st.composite
def hurwitz_gains(draw, lo=1.0, hi=300.0):
    """ESO gains from observer poles: three real ones, or one real and a stable complex pair."""
    if draw(st.booleans()):
        a, b, c = (draw(floats(lo, hi)) for _ in range(3))
        return [a + b + c, a * b + b * c + c * a, a * b * c]
    a = draw(floats(lo, hi))
    sig = draw(floats(lo, hi))
    w = draw(floats(0.0, hi))
    m2 = sig * sig + w * w
    return [a + 2 * sig, 2 * a * sig + m2, a * m2]


def profile(vals, t_max=0.6):
    @st.composite
    def _p(draw):
        n = draw(st.integers(1, 5))
        if t_max > 1.0:  # wild: any times
            ts = sorted(draw(st.lists(floats(0.0, t_max), min_size=n, max_size=n)))
        else:  # on a millisecond grid
            ts = sorted(draw(st.lists(st.integers(0, int(t_max * 1000)), min_size=n, max_size=n)))
            ts = [k / 1000 for k in ts]
        if draw(st.booleans()) and n > 1:  # repeated knot times (a jump) are allowed
            ts[1] = ts[0]
        return [[t, draw(vals)] for t in ts]

    return _p()


INITIAL_RANGES = {"phi": 0.3, "dphi": 1.0, "theta": 0.3, "dtheta": 1.0, "psi": 1.0, "dpsi": 1.0, "z": 3.0,
                  "dz": 1.0, "x": 5.0, "dx": 1.0, "y": 5.0, "dy": 1.0}


def in_range(spec: Num):
    """Any value the key ``spec`` allows (its whole declared range)."""
    if spec.integer:
        return st.integers(int(math.ceil(spec.lo)), int(spec.hi))
    return st.floats(spec.lo, spec.hi, exclude_min=spec.lo_open, allow_nan=False)


# Keys that set the size of a run: kept cheap even in wild examples (the budget has its own test).
RUN_SIZE = ("controller.rate_hz", "simulation.duration", "simulation.substeps", "simulation.log_every")


@st.composite
def valid_scenario_dicts(draw, short=True, wild=None):
    """A partial scenario, every present key valid on its own.

    Two times in three the values are realistic (near the paper's); otherwise ("wild") any
    key may take any value of its declared range. ``short`` keeps runs short (duration
    0.02-0.5 s; rate 100-2000 Hz always) so examples are cheap.
    """
    if wild is None:
        wild = draw(st.integers(0, 2)) == 0

    def val(key, realistic):
        spec = SCHEMA[key]
        if isinstance(spec, (Vec, Chan)):
            spec = spec.elem
        if not wild or key in RUN_SIZE:
            return realistic
        return st.one_of(realistic, in_range(spec))

    def veq(key, n, realistic):
        return vec(n, val(key, realistic))

    def ch(key, realistic):
        return chan(val(key, realistic))

    d: dict = {}
    if draw(st.booleans()):
        d["name"] = draw(st.text(max_size=30))
    if draw(st.booleans()):
        d["description"] = draw(st.text(max_size=60))

    # disturbances first: ground contact decides whether negative heights are valid.
    D = "disturbances."
    dist = draw(st.fixed_dictionaries({}, optional={
        "drag": st.booleans(),
        "drag_k": veq(D + "drag_k", 6, floats(0.0, 1.0)),
        "ground_effect": st.booleans(),
        "ground_effect_rho": val(D + "ground_effect_rho", st.one_of(st.just(8.6), floats(0.0, 10.0))),
        "skid_height": val(D + "skid_height", st.one_of(st.just(0.25), floats(0.05, 1.0))),
        "wind": st.booleans(),
        "wind_alpha": veq(D + "wind_alpha", 6, floats(-1.0, 1.0)),
        "wind_beta": veq(D + "wind_beta", 6, floats(-2.0, 2.0)),
        "wind_frequency": val(D + "wind_frequency", floats(0.0, 10.0)),
        "wind_phase": veq(D + "wind_phase", 6, floats(-math.pi, math.pi)),
        "com_coupling": st.booleans(),
        "ground_contact": st.booleans(),
    }))
    contact = dist.get("ground_contact", True)
    if draw(st.booleans()):
        d["disturbances"] = dist
    else:
        contact = True

    V = "vehicle."
    veh_real = {
        "mass": around(2.0), "g": around(9.81), "Ixx": around(0.018), "Iyy": around(0.018),
        "Izz": around(0.035), "arm_length": around(0.45), "rotor_radius": around(0.1905),
        "Jr": st.one_of(st.just(0.0), floats(0.0, 0.01)), "z_G": floats(-0.2, 0.2),
        "kf": around(2.5e-5), "km": around(4e-7), "omega_max": around(700.0),
    }
    veh_opt = {k: val(V + k, v) for k, v in veh_real.items()}
    if draw(st.booleans()):
        if draw(st.integers(0, 3)) == 0:
            geo_opt = {"m_q": around(1.6), "R_q": around(0.02), "L_q": around(0.45), "m_r": around(0.4),
                       "W_r": around(0.04), "H_r": around(0.04), "L_r": around(0.4), "D_r": floats(0.0, 0.1),
                       "d1": floats(-0.5, 0.5)}
            geo = draw(st.fixed_dictionaries({}, optional={k: val(V + "geometry." + k, v)
                                                           for k, v in geo_opt.items()}))
            veh = draw(st.fixed_dictionaries({}, optional={k: v for k, v in veh_opt.items()
                                                           if k not in GEOMETRY_DERIVED}))
            veh["geometry"] = geo
        else:
            veh = draw(st.fixed_dictionaries({}, optional=veh_opt))
        d["vehicle"] = veh

    C = "controller."
    if draw(st.booleans()):
        ctrl = draw(st.fixed_dictionaries({}, optional={
            "kind": st.sampled_from(KINDS),
            "rate_hz": st.one_of(st.sampled_from((100, 500.0, 1000.0, 2000)), floats(100.0, 2000.0)),
            "discretisation": st.sampled_from(("zoh", "euler")),
            "bhat_ground_effect": st.booleans(),
            "bhat_scale": ch(C + "bhat_scale", floats(0.3, 3.0)),
            "open_loop_U": veq(C + "open_loop_U", 4, floats(-5.0, 40.0)),
        }))
        gains = hurwitz_gains(1e-3, 4e3) if wild else hurwitz_gains()
        obs = draw(st.sampled_from(("none", "gains", "bandwidth")))
        if obs == "gains":
            ctrl["eso_gains"] = draw(st.one_of(gains, chan(gains)))
        elif obs == "bandwidth":
            ctrl["eso_bandwidth"] = draw(ch(C + "eso_bandwidth", floats(1.0, 300.0)))
        pd = draw(st.sampled_from(("none", "gains", "bandwidth")))
        if pd == "gains":
            ctrl.update(draw(st.fixed_dictionaries({}, optional={"kp": ch(C + "kp", floats(0.1, 200.0)),
                                                                 "kd": ch(C + "kd", floats(0.1, 50.0))})))
        elif pd == "bandwidth":
            ctrl["controller_bandwidth"] = draw(ch(C + "controller_bandwidth", floats(0.5, 20.0)))
        ctrl.update(draw(st.fixed_dictionaries({}, optional={
            "ki": ch(C + "ki", st.one_of(st.just(0.0), floats(0.0, 200.0))),
            "anti_windup_time": ch(C + "anti_windup_time", floats(0.01, 2.0))})))
        if draw(st.integers(0, 3)) == 0:  # the controller's own model of the vehicle
            M = C + "model."
            ctrl["model"] = draw(st.fixed_dictionaries({}, optional={
                **{k: val(M + k, v) for k, v in veh_real.items()},
                "ground_effect": st.booleans(),
                "ground_effect_rho": val(M + "ground_effect_rho", floats(0.0, 10.0)),
                "skid_height": val(M + "skid_height", floats(0.15, 1.0))}))
        own_kind(ctrl)
        d["controller"] = ctrl

    if draw(st.booleans()):
        R = "reference."
        ang = floats(-20.0, 20.0)
        alt = floats(0.0, 8.0) if contact else floats(-3.0, 8.0)
        alt_wild = val(R + "altitude", alt)
        if contact:
            alt_wild = alt_wild.filter(lambda v: v >= 0)
        t_max = 1e6 if wild else 0.6
        d["reference"] = draw(st.fixed_dictionaries({}, optional={
            "roll_deg": val(R + "roll_deg", ang), "pitch_deg": val(R + "pitch_deg", ang),
            "yaw_deg": val(R + "yaw_deg", ang), "altitude": alt_wild,
            "roll_deg_profile": profile(val(R + "roll_deg", ang), t_max),
            "pitch_deg_profile": profile(val(R + "pitch_deg", ang), t_max),
            "yaw_deg_profile": profile(val(R + "yaw_deg", ang), t_max),
            "altitude_profile": profile(alt_wild, t_max)}))

    if draw(st.booleans()):
        ini = {k: val(f"initial.{k}", floats(-r, r)) for k, r in INITIAL_RANGES.items()}
        if contact:
            ini["z"] = val("initial.z", floats(0.0, 3.0)).filter(lambda v: v >= 0)
        d["initial"] = draw(st.fixed_dictionaries({}, optional=ini))

    if draw(st.booleans()):
        noise = st.one_of(st.just(0.0), floats(0.0, 0.01))
        d["sensors"] = draw(st.fixed_dictionaries({}, optional={
            **{f"noise_{k}": val(f"sensors.noise_{k}", noise) for k in STATE_NAMES},
            "log": st.booleans(),
            "seed": st.one_of(st.integers(0, 2**63 - 1), st.sampled_from((0, 1, 2**53 + 1, 2**63 - 1)))}))

    S_ = "simulation."
    sim_opt = {
        "substeps": st.one_of(st.just(1), st.integers(1, 4)),
        "log_every": st.one_of(st.just(1), st.integers(1, 50), st.just(10**9)),
        "max_angle_deg": val(S_ + "max_angle_deg", floats(30.0, 180.0)),
        "max_rate": val(S_ + "max_rate", floats(10.0, 1000.0)),
        "max_speed": val(S_ + "max_speed", floats(10.0, 1000.0)),
        "max_distance": val(S_ + "max_distance", floats(10.0, 1e4)),
        "validity_angle_deg": val(S_ + "validity_angle_deg", floats(5.0, 90.0)),
    }
    if S_ + "max_steps" in SCHEMA:
        sim_opt["max_steps"] = val(S_ + "max_steps", st.integers(10**6, 10**9))
    sim = draw(st.fixed_dictionaries({}, optional=sim_opt))
    if short:
        sim["duration"] = draw(st.one_of(st.sampled_from((0.05, 0.1, 0.25)), floats(0.02, 0.5)))
    elif draw(st.booleans()):
        sim["duration"] = draw(floats(0.02, 0.5))
    if sim:
        d["simulation"] = sim

    # The arm and payloads: times within the longest run drawn (0.5 s short, else up to 1 s); an
    # event after the end warns, and a combination that cannot run (a knot outside the travel,
    # reaction with a linear profile) is refused by name, which the properties accept.
    if draw(st.integers(0, 3)) == 0:
        n = draw(st.integers(1, 4))
        ts = sorted(set(draw(st.lists(st.integers(0, 600), min_size=n, max_size=n))))
        d["arm"] = draw(st.fixed_dictionaries({}, optional={
            "shape": st.sampled_from(("linear", "minimum_jerk")),
            "max_speed": floats(0.05, 20.0), "max_acceleration": floats(0.5, 500.0),
            "travel": st.sampled_from(([0.0, 0.8], [0.1, 1.2])),
            "inertia": st.sampled_from(("printed", "parallel_axis")),
            "reaction": st.booleans(), "inertia_rate": st.booleans(), "feedforward": st.booleans()}))
        if draw(st.booleans()):
            d["arm"]["extension"] = [[k / 1000, draw(floats(0.0, 0.8))] for k in ts]
    if draw(st.integers(0, 3)) == 0:
        pls = []
        for _ in range(draw(st.integers(1, 2))):
            p = {"mass": draw(floats(0.01, 1.0)), "grasp_time": draw(floats(0.0, 0.5))}
            if draw(st.booleans()):
                p["release_time"] = p["grasp_time"] + draw(floats(0.01, 0.3))
            pls.append(p)
        d["payload"] = pls
    # A mission: waypoints near the start, a run long enough for it (or refused by name when not).
    if draw(st.integers(0, 4)) == 0:
        wps = draw(st.lists(st.tuples(floats(-2.0, 2.0), floats(-2.0, 2.0), floats(0.0, 3.0), floats(-90.0, 90.0)),
                            min_size=1, max_size=3))
        ms = draw(st.fixed_dictionaries({}, optional={
            "speed": val("mission.speed", floats(0.3, 3.0)),
            "max_acceleration": val("mission.max_acceleration", floats(0.3, 5.0)),
            "hold": floats(0.0, 1.0), "takeoff": st.booleans(), "land": st.booleans(),
            "landing_speed": floats(0.2, 1.0), "profile": st.sampled_from(("trapezoidal", "minimum_jerk")),
            "max_tilt_deg": floats(1.0, 60.0), "position_controller": st.sampled_from(("pd", "adrc")),
            "position_kp": floats(0.1, 5.0), "position_kd": floats(0.0, 5.0)}))
        ms["waypoints"] = [list(w) for w in wps]
        d["mission"] = ms
        if not short and draw(st.booleans()):
            d.setdefault("simulation", {})["duration"] = draw(floats(5.0, 30.0))
    # Faults, gusts and turbulence (a gust or turbulence with the drag off is refused by name).
    if draw(st.integers(0, 4)) == 0:
        fs = []
        for rotor in draw(st.lists(st.integers(1, 4), max_size=2, unique=True)):
            fs.append({"kind": "rotor_efficiency", "rotor": rotor, "efficiency": draw(floats(0.7, 1.0)),
                       "start": draw(floats(0.0, 0.5))})
        for _ in range(draw(st.integers(0, 2))):
            f = {"kind": draw(st.sampled_from(("sensor_freeze", "sensor_dropout"))),
                 "channel": draw(st.sampled_from(CHANNELS)), "start": draw(floats(0.0, 0.5))}
            if draw(st.booleans()):
                f["end"] = f["start"] + draw(floats(0.01, 0.3))
            fs.append(f)
        if fs:
            d["fault"] = fs
    if draw(st.integers(0, 4)) == 0:
        d["gust"] = [{"axis": draw(st.sampled_from(("x", "y", "z"))), "amplitude": draw(floats(-10.0, 10.0)),
                      "start": draw(floats(0.0, 0.5)), "duration": draw(floats(0.05, 2.0)),
                      **({"shape": draw(st.sampled_from(("1-cosine", "mil-f-8785c")))} if draw(st.booleans()) else {})}
                     for _ in range(draw(st.integers(1, 2)))]
    if draw(st.integers(0, 4)) == 0:
        d["turbulence"] = draw(st.fixed_dictionaries({"enabled": st.booleans()}, optional={
            "w20": floats(0.0, 20.0), "altitude": floats(3.0, 300.0), "airspeed": floats(0.5, 30.0),
            "seed": st.integers(0, 2**53 - 1)}))
    if draw(st.integers(0, 3)) == 0:
        d["plant"] = draw(st.fixed_dictionaries({}, optional={
            "model": st.sampled_from(("paper", "rigid_body")), "com_form": st.sampled_from(("model", "printed")),
            "aero_at": st.sampled_from(("com", "hub"))}))
    return d


# ---------------------------------------------------------------------------------------------
# Invalid values, one key at a time
# ---------------------------------------------------------------------------------------------

BIG_TEXT = "x" * 20_000
TEXT = st.one_of(st.text(max_size=8), st.just(BIG_TEXT))
TABLE_VALUE = st.one_of(st.builds(dict), st.dictionaries(st.from_regex(r"[a-z]{1,5}", fullmatch=True),
                                                     st.integers(-3, 3), min_size=1, max_size=3))
NONFINITE = st.sampled_from((math.nan, math.inf, -math.inf))
GIANT_INT = st.builds(lambda k, s: s * 10**k, st.integers(309, 400), st.sampled_from((1, -1)))


def _deep_list(depth):
    v: list = []
    for _ in range(depth):
        v = [v]
    return v


def bad_number(spec: Num, in_list: bool = False):
    """A value that is not an allowed value of the number key ``spec``."""
    opts = [st.booleans(), TEXT, st.none(), TABLE_VALUE, NONFINITE, GIANT_INT]
    if not in_list:
        opts.append(st.lists(st.floats(0.1, 1.0), min_size=1, max_size=3))
        opts.append(st.just([0.5] * 5000))
        opts.append(st.integers(1, 600).map(_deep_list))
    if spec.lo > -INF:
        below = st.floats(max_value=spec.lo, exclude_max=not spec.lo_open, allow_nan=False, allow_infinity=False,
                          min_value=-1e300)
        opts.append(below.filter(lambda v: v < spec.lo or (spec.lo_open and v == spec.lo)))
        if spec.integer:
            opts.append(st.integers(max_value=int(spec.lo) - 1, min_value=-(2**70)))
    if spec.hi < INF:
        hi_int = int(spec.hi)
        opts.append(st.floats(min_value=float(spec.hi), max_value=1e300, allow_nan=False).filter(lambda v: v > spec.hi))
        opts.append(st.integers(min_value=hi_int + 1, max_value=hi_int + 2**70))
    if spec.integer:
        lo = max(spec.lo, -1e9)
        hi = min(spec.hi, 1e9)
        opts.append(st.floats(lo, hi).filter(lambda v: v != int(v)))
    return st.one_of(*opts)


def bad_bool():
    return st.one_of(st.integers(-2, 2), st.floats(0, 1), st.sampled_from(("true", "false", "yes")), st.none(),
                     st.lists(st.booleans(), min_size=1, max_size=2), TABLE_VALUE)


def bad_str():
    return st.one_of(st.integers(), st.floats(), st.booleans(), st.none(), st.lists(st.text(max_size=3), max_size=2),
                     TABLE_VALUE)


def bad_enum(spec: Enum):
    return st.one_of(st.text(max_size=8).filter(lambda s: s not in spec.choices),
                     st.sampled_from(spec.choices).map(str.upper).filter(lambda s: s not in spec.choices),
                     st.sampled_from(spec.choices).map(lambda c: [c]),
                     st.sampled_from(spec.choices).map(lambda c: {c: 1}),
                     st.integers(), st.floats(), st.booleans(), st.none())


@st.composite
def non_hurwitz(draw):
    """Three finite numbers whose cubic is not Hurwitz."""
    p1 = draw(floats(1e-3, 1e3))
    p2 = draw(floats(1e-3, 1e3))
    kind = draw(st.integers(0, 3))
    if kind == 0:  # p1 p2 <= p3
        return [p1, p2, p1 * p2 * draw(floats(1.0, 10.0))]
    p3 = draw(floats(1e-3, 1e3))
    p = [p1, p2, p3]
    p[kind - 1] = -draw(floats(0.0, 1e3))  # one gain <= 0
    return p


@dataclass
class Broken:
    """A partial scenario with exactly one thing wrong, and the keys the refusal may name."""

    data: dict
    keys: tuple  # the refusal must name one of these full dotted keys
    what: str

    def __repr__(self):  # short, for Hypothesis' falsifying-example output
        return f"Broken(keys={self.keys!r}, what={self.what!r}, data={_short(self.data)})"


def _short(v, n=300):
    r = repr(v)
    return r if len(r) <= n else r[:n] + f"...<{len(r)} chars>"


def _set(d: dict, dotted: str, value) -> None:
    parts = dotted.split(".")
    for p in parts[:-1]:
        if not isinstance(d.get(p), dict):
            d[p] = {}
        d = d[p]
    d[parts[-1]] = value


def _drop(d: dict, dotted: str) -> None:
    parts = dotted.split(".")
    for p in parts[:-1]:
        d = d.get(p)
        if not isinstance(d, dict):
            return
    d.pop(parts[-1], None)


# Keys that cannot be given together: breaking one of them must not also create a clash.
_EXCLUSIVE = {
    "controller.eso_gains": ("controller.eso_bandwidth",),
    "controller.eso_bandwidth": ("controller.eso_gains",),
    "controller.kp": ("controller.controller_bandwidth",),
    "controller.kd": ("controller.controller_bandwidth",),
    "controller.controller_bandwidth": ("controller.kp", "controller.kd"),
    **{f"vehicle.{k}": ("vehicle.geometry",) for k in GEOMETRY_DERIVED},
    **{k: tuple(f"vehicle.{g}" for g in GEOMETRY_DERIVED) for k in SCHEMA if k.startswith("vehicle.geometry.")},
    "vehicle.geometry": tuple(f"vehicle.{g}" for g in GEOMETRY_DERIVED),
}

_UNKNOWN = st.from_regex(r"[a-z][a-z0-9_]{0,8}", fullmatch=True)


def _accepted(d: dict) -> bool:
    from qmadrc.errors import ScenarioError
    from qmadrc.scenario import Scenario

    try:
        Scenario.from_dict(d)
    except ScenarioError:
        return False
    return True


def accepted_scenario_dicts():
    """Realistic valid partial scenarios that ``Scenario.from_dict`` accepts (bases to break)."""
    return valid_scenario_dicts(wild=False).filter(_accepted)


CHAN_TABLES = tuple(k for k, s in SCHEMA.items() if isinstance(s, Chan))


@st.composite
def invalid_scenario_dicts(draw, base=None, key=None, table=None, section=None):
    """A valid partial scenario with one key broken; see :class:`Broken`.

    ``key`` breaks that key's value, ``table`` adds an unknown key to that table ("" the top
    level), ``section`` makes that section something other than a table; none of them: any.
    """
    d = draw(base if base is not None else accepted_scenario_dicts())
    if key is not None:
        how = "value"
    elif table is not None:
        how = "unknown"
    elif section is not None:
        how = "section"
    else:
        how = draw(st.sampled_from(("value", "value", "value", "unknown", "section")))
    if how == "unknown":
        if table is None:
            table = draw(st.sampled_from(TABLES + CHAN_TABLES))
        allowed = ({k.split(".")[0] for k in SCHEMA} if table == "" else
                   set(CHANNELS) if isinstance(SCHEMA.get(table), Chan) else
                   {k[len(table) + 1:].split(".")[0] for k in SCHEMA if k.startswith(table + ".")})
        name = draw(_UNKNOWN.filter(lambda n: n not in allowed))
        full = f"{table}.{name}" if table else name
        parent = d
        if table:
            for k in _EXCLUSIVE.get(table, ()):
                _drop(d, k)
            cur = d
            for p in table.split("."):
                if not isinstance(cur.get(p), dict):
                    cur[p] = {}
                cur = cur[p]
            parent = cur
        parent[name] = draw(st.one_of(st.integers(0, 5), st.floats(0.1, 1.0), st.text(max_size=4)))
        if table.startswith("controller.") and isinstance(d.get("controller"), dict):
            own_kind(d["controller"], table.split(".")[1])  # a table of the kind it belongs to
        return Broken(d, (full,), "unknown key")
    if how == "section":
        sec = section if section is not None else draw(st.sampled_from(SECTIONS + ("vehicle.geometry",)))
        if sec == "vehicle.geometry":
            for k in GEOMETRY_DERIVED:
                _drop(d, f"vehicle.{k}")
        _set(d, sec, draw(st.one_of(st.integers(), st.floats(), st.text(max_size=5), st.booleans(),
                                    st.lists(st.integers(), max_size=2))))
        return Broken(d, (sec,), "section is not a table")

    if key is None:
        key = draw(st.sampled_from(sorted(SCHEMA)))
    spec = SCHEMA[key]
    for k in _EXCLUSIVE.get(key, ()):
        _drop(d, k)
    value, full, what = draw(_bad_value(key, spec))
    _set(d, key, value)
    if key.startswith("controller.") and isinstance(d.get("controller"), dict):
        own_kind(d["controller"], key.split(".")[1])  # a key of the kind it belongs to
    return Broken(d, full, what)


@st.composite
def _bad_value(draw, key, spec):
    """(value for ``key``, acceptable full keys, description)."""
    if isinstance(spec, Num):
        return draw(bad_number(spec)), (key,), "bad number"
    if isinstance(spec, Bool):
        return draw(bad_bool()), (key,), "bad bool"
    if isinstance(spec, Str):
        return draw(bad_str()), (key,), "bad string"
    if isinstance(spec, Enum):
        return draw(bad_enum(spec)), (key,), "bad choice"
    if isinstance(spec, Vec):
        form = draw(st.sampled_from(("scalar", "element", "length", "type")))
        if form == "scalar":
            return draw(bad_number(spec.elem, in_list=True)), (key,), "bad scalar for a list key"
        if form == "element":
            i = draw(st.integers(0, spec.n - 1))
            v = [0.5] * spec.n
            v[i] = draw(bad_number(spec.elem, in_list=True))
            return v, (f"{key}[{i}]",), "bad list element"
        if form == "length":
            n = draw(st.integers(0, spec.n + 3).filter(lambda m: m != spec.n))
            return [0.5] * n, (key,), "wrong list length"
        return draw(st.one_of(TEXT, st.none(), TABLE_VALUE)), (key,), "not a number or list"
    if isinstance(spec, Chan):
        form = draw(st.sampled_from(("all", "channel", "unknown_channel")))
        if form == "unknown_channel":
            name = draw(_UNKNOWN.filter(lambda n: n not in CHANNELS))
            good = [30.0, 300.0, 1000.0] if isinstance(spec.elem, Gains) else 1.0
            return {"roll": good, name: good}, (f"{key}.{name}",), "unknown channel"
        ch = draw(st.sampled_from(CHANNELS))
        sub = f"{key}.{ch}" if form == "channel" else key
        if isinstance(spec.elem, Gains):
            g = draw(st.sampled_from(("hurwitz", "huge", "element", "length", "type")))
            if g == "huge":  # Hurwitz, finite, but beyond any arithmetic the observer can do
                v = draw(st.sampled_from(([1e200, 1e300, 1e300], [1e13, 1e13, 1e13], [3e4, 3e8, 1e13])))
                keys = (sub,) if form == "channel" else (key,)
                return ({ch: v} if form == "channel" else v), keys, "gains too large"
            if g == "hurwitz":
                v = draw(non_hurwitz())
                # A flat list applies to every channel: naming any channel's key names the key.
                keys = (sub,) if form == "channel" else (key,)
                return ({ch: v} if form == "channel" else v), keys, "gains not Hurwitz"
            if g == "element":
                i = draw(st.integers(0, 2))
                v = [30.0, 300.0, 1000.0]
                v[i] = draw(st.one_of(st.booleans(), TEXT, st.none(), NONFINITE, GIANT_INT, TABLE_VALUE))
                return ({ch: v} if form == "channel" else v), (f"{sub}[{i}]",), "bad gain"
            if g == "length":
                v = [30.0, 300.0, 1000.0, 1.0][:draw(st.sampled_from((0, 1, 2, 4)))]
                return ({ch: v} if form == "channel" else v), (sub,), "wrong number of gains"
            v = draw(st.one_of(TEXT, st.none(), st.booleans()))
            return ({ch: v} if form == "channel" else v), (sub,), "gains not a list"
        v = draw(bad_number(spec.elem))
        if form == "channel":
            return {ch: v}, (sub,), "bad channel value"
        if isinstance(v, dict):  # a table is the per-channel form: make its key an unknown channel
            return {"zz": 1}, (f"{key}.zz",), "table of unknown channels"
        return v, (key,), "bad value for all channels"
    if isinstance(spec, Waypoints):
        form = draw(st.sampled_from(("type", "empty", "length", "element", "ground")))
        good = [[0.0, 0.0, 2.0, 0.0], [1.0, 0.0, 2.0, 90.0]]
        if form == "type":
            return draw(st.one_of(st.floats(), TEXT, st.none(), TABLE_VALUE)), (key,), "waypoints not a list"
        if form == "empty":
            return [], (key,), "no waypoint"
        i = draw(st.integers(0, 1))
        if form == "length":
            good[i] = good[i][:draw(st.sampled_from((0, 2, 3)))] + ([1.0] if draw(st.booleans()) else [])
            if len(good[i]) == 4:
                good[i].append(0.0)
            return good, (f"{key}[{i}]",), "waypoint not four numbers"
        if form == "element":
            j = draw(st.integers(0, 3))
            good[i][j] = draw(bad_number(Num(-1e4, 1e4) if j < 3 else Num(-3600.0, 3600.0), in_list=True))
            return good, (f"{key}[{i}][{j}]", f"{key}[{i}]"), "bad waypoint coordinate"
        good[i][2] = -draw(floats(1e-6, 1e4))
        return good, (f"{key}[{i}][2]",), "waypoint below the ground"
    if isinstance(spec, Profile):
        form = draw(st.sampled_from(("type", "empty", "pair", "time", "value", "order")))
        good = [[0.0, 1.0], [0.1, 2.0], [0.2, 2.0]]
        if form == "type":
            return draw(st.one_of(st.floats(), TEXT, st.none(), TABLE_VALUE)), (key,), "profile not a list"
        if form == "empty":
            return [], (key,), "empty profile"
        i = draw(st.integers(0, 2))
        if form == "pair":
            good[i] = draw(st.one_of(st.floats(0, 1), st.lists(st.floats(0, 1), max_size=1),
                                     st.lists(st.floats(0, 1), min_size=3, max_size=4), TABLE_VALUE, TEXT))
            return good, (f"{key}[{i}]",), "knot not a pair"
        if form == "time":
            good[i] = [draw(bad_number(PROFILE_TIME, in_list=True)), 1.0]
            return good, (f"{key}[{i}][0]", ), "bad knot time"
        if form == "value":
            good[i] = [good[i][0], draw(bad_number(spec.value, in_list=True))]
            return good, (f"{key}[{i}][1]",), "bad knot value"
        return [[0.2, 1.0], [0.1, 1.0]], (key, f"{key}[1][0]"), "decreasing knot times"
    raise AssertionError(spec)


# ---------------------------------------------------------------------------------------------
# An independent TOML writer (inline tables), for files fed to the parser and the CLI
# ---------------------------------------------------------------------------------------------

_ESC = {"\\": "\\\\", '"': '\\"', "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}


def toml_string(s: str) -> str:
    out = []
    for c in s:
        if c in _ESC:
            out.append(_ESC[c])
        elif ord(c) < 0x20 or ord(c) == 0x7F:
            out.append(f"\\u{ord(c):04x}")
        else:
            out.append(c)
    return '"' + "".join(out) + '"'


def toml_key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else toml_string(k)


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return toml_string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"no TOML for {type(v).__name__}")


def toml_text(d: dict) -> str:
    return "".join(f"{toml_key(k)} = {toml_value(v)}\n" for k, v in d.items())


def has_none(v) -> bool:
    if v is None:
        return True
    if isinstance(v, dict):
        return any(has_none(x) for x in v.values())
    if isinstance(v, (list, tuple)):
        return any(has_none(x) for x in v)
    return False


# ---------------------------------------------------------------------------------------------
# Requirements
# ---------------------------------------------------------------------------------------------

try:
    from qmadrc.engine import COLUMNS as _COLUMNS
except ImportError:  # pragma: no cover
    _COLUMNS = ()
METRICS = ("disturbance_rmse", "state_rmse", "iae", "ise", "itae", "effort", "overshoot_pct", "settling_time")
SIGNALS = ("phi", "theta", "psi", "z", "U1", "U2", "U1_cmd", "omega1", "f_z_hat")


def knots(min_len=2):
    @st.composite
    def _k(draw):
        n = draw(st.integers(min_len, 4))
        ts = sorted(draw(st.lists(st.integers(0, 1000), min_size=n, max_size=n)))
        return [[k / 100, draw(floats(0.5, 50.0))] for k in ts]

    return _k()


@st.composite
def valid_requirements_dicts(draw):
    d: dict = {"objective": {"iae": draw(floats(0.1, 10.0))}}
    if draw(st.booleans()):
        d["objective"][draw(st.sampled_from(METRICS[:2] + METRICS[3:6]))] = draw(st.fixed_dictionaries(
            {"altitude": floats(0.1, 5.0)}, optional={ch: floats(0.0, 5.0) for ch in CHANNELS[:3]}))
    if draw(st.booleans()):
        rise = draw(floats(0.1, 2.0))
        settle = draw(floats(0.5, 20.0))
        # SDO's envelope checks: settling after rise, rise level below the band, overshoot above it.
        d["step"] = [{"channel": draw(st.sampled_from(CHANNELS)), "rise_time": rise,
                      "settling_time": rise + draw(floats(0.05, 3.0)), "settling_pct": settle,
                      "rise_pct": draw(floats(50.0, 99.0 - settle)),
                      "overshoot_pct": settle + draw(floats(0.5, 50.0))}]
    if draw(st.booleans()):
        b = {"signal": draw(st.sampled_from(SIGNALS)), "upper": draw(knots())}
        if draw(st.booleans()):
            b["abs"] = draw(st.booleans())
        if draw(st.booleans()):
            b["scale"] = draw(floats(0.1, 10.0))
            d["semantics"] = "normalised"  # a scale is the normalised semantics' key
        d["bound"] = [b]
    if draw(st.booleans()):
        d["track"] = [{"signal": draw(st.sampled_from(SIGNALS)), "times": [0.0, 1.0], "values": [0.0, 1.0],
                       "weight": draw(floats(0.0, 2.0))}]
    if draw(st.booleans()):
        d["scenario"] = {"sensors": {"noise_z": draw(floats(0.0, 0.01))}}
    if draw(st.booleans()):
        d["robust"] = {"samples": draw(st.integers(1, 20)), "method": draw(st.sampled_from(("lhs", "random",
                                                                                             "corners"))),
                       "ranges": {"vehicle.mass": [1.8, 2.2]}}
    return d


@st.composite
def invalid_requirements_dicts(draw):
    """(requirements dict with one thing wrong, acceptable keys the refusal may name)."""
    d = draw(valid_requirements_dicts())
    target = draw(st.sampled_from(("top", "objective", "objective_channel", "objective_unknown", "step_section",
                                   "step", "step_envelope", "bound_signal", "bound", "track", "robust", "scenario")))
    if target == "top":
        name = draw(_UNKNOWN.filter(lambda n: n not in {"name", "description", "objective", "step", "bound",
                                                          "track", "scenario", "robust", "margin", "semantics",
                                                          "tolerance", "phase_plane", "monotonic"}))
        d[name] = 1
        return d, (name,)
    if target == "objective":
        m = draw(st.sampled_from(METRICS))
        d["objective"][m] = draw(bad_number(NONNEG))
        if isinstance(d["objective"][m], dict):
            d["objective"][m] = {"zz": 1}
            return d, (f"objective.{m}.zz",)
        return d, (f"objective.{m}",)
    if target == "objective_channel":
        m = draw(st.sampled_from(METRICS))
        ch = draw(st.sampled_from(CHANNELS))
        d["objective"][m] = {ch: draw(bad_number(NONNEG))}
        return d, (f"objective.{m}.{ch}",)
    if target == "objective_unknown":
        name = draw(_UNKNOWN.filter(lambda n: n not in METRICS))
        d["objective"][name] = 1.0
        return d, (f"objective.{name}",)
    if target == "step_section":
        d["step"] = draw(st.one_of(st.integers(), st.floats(), st.booleans(), TEXT.filter(bool), st.just({"a": 1})))
        return d, ("step",)
    if target == "step":
        s = {"channel": "altitude", "rise_time": 1.0, "settling_time": 2.0}
        field = draw(st.sampled_from(("channel", "rise_time", "settling_time", "rise_pct", "settling_pct",
                                      "overshoot_pct", "undershoot_pct", "initial", "final", "step_time",
                                      "order")))
        if field == "channel":
            s["channel"] = draw(bad_enum(Enum(CHANNELS)))
        elif field == "order":
            s["settling_time"] = 0.5
            field = "settling_time"
        elif field in ("rise_pct", "settling_pct"):
            s[field] = draw(bad_number(Num(0.0, 100.0, lo_open=True)))
        elif field in ("rise_time", "settling_time"):
            s[field] = draw(bad_number(POS))
        elif field in ("initial", "final"):
            s[field] = draw(bad_number(ANY))
        else:
            s[field] = draw(bad_number(NONNEG))
        d["step"] = [s]
        return d, (f"step[0].{field}",)
    if target == "step_envelope":
        # In range key by key, but an envelope SDO's StepResponseEnvelope refuses.
        settle = draw(floats(1.0, 40.0))
        s = {"channel": "altitude", "rise_time": 1.0, "settling_time": 2.0, "settling_pct": settle}
        if draw(st.booleans()):
            s["rise_pct"] = draw(floats(100.0 - settle, 100.0))
            field = "rise_pct"
        else:
            s["rise_pct"], s["overshoot_pct"] = 50.0, draw(floats(0.0, settle))
            field = "overshoot_pct"
        d["step"] = [s]
        return d, (f"step[0].{field}",)
    if target == "bound_signal":
        d["bound"] = [{"signal": draw(st.one_of(st.sampled_from(SIGNALS).map(lambda s: [s]),
                                                st.text(max_size=5).filter(lambda s: s not in _COLUMNS),
                                                st.integers(), st.none(), st.just({"z": 1}))),
                       "upper": [[0, 1.0], [1, 1.0]]}]
        return d, ("bound[0].signal",)
    if target == "bound":
        b = {"signal": "z", "upper": [[0, 1.0], [1, 1.0]]}
        field = draw(st.sampled_from(("upper", "upper_element", "abs", "scale")))
        if field == "upper":
            b["upper"] = draw(st.one_of(st.just([]), st.just([[0, 1.0]]), st.floats(), TEXT))
            keys = ("bound[0].upper",)
        elif field == "upper_element":
            b["upper"][1] = [1.0, draw(bad_number(ANY, in_list=True))]
            keys = ("bound[0].upper[1][1]",)
        elif field == "abs":
            b["abs"] = draw(bad_bool())
            keys = ("bound[0].abs",)
        else:
            b["scale"] = draw(bad_number(POS).filter(lambda v: v is not None))  # None: the default scale
            keys = ("bound[0].scale",)
        d["bound"] = [b]
        return d, keys
    if target == "track":
        t = {"signal": "z", "times": [0.0, 1.0], "values": [0.0, 1.0]}
        field = draw(st.sampled_from(("signal", "times", "values", "weight")))
        if field == "signal":
            t["signal"] = draw(st.one_of(st.just(["z"]), st.just("nope"), st.integers()))
            keys = ("track[0].signal",)
        elif field == "times":
            t["times"][1] = draw(bad_number(NONNEG, in_list=True))
            keys = ("track[0].times[1]",)
        elif field == "values":
            t["values"][0] = draw(bad_number(ANY, in_list=True))
            keys = ("track[0].values[0]",)
        else:
            t["weight"] = draw(bad_number(NONNEG))
            keys = ("track[0].weight",)
        d["track"] = [t]
        return d, keys
    if target == "robust":
        r = {"samples": 4, "ranges": {"vehicle.mass": [1.8, 2.2]}}
        field = draw(st.sampled_from(("samples", "seed", "method", "aggregate", "ranges", "range")))
        if field == "samples":
            r["samples"] = draw(st.one_of(st.integers(max_value=0), st.integers(min_value=1001), st.just(True),
                                          st.floats(1.1, 5.5), st.just("8"), NONFINITE))
            keys = ("robust.samples",)
        elif field == "seed":
            r["seed"] = draw(bad_number(Num(0)))
            keys = ("robust.seed",)
        elif field in ("method", "aggregate"):
            r[field] = draw(st.one_of(st.just(["lhs"]), st.just("nope"), st.integers()))
            keys = (f"robust.{field}",)
        elif field == "ranges":
            r["ranges"] = draw(st.one_of(st.just({}), st.integers(), TEXT))
            keys = ("robust.ranges",)
        else:
            r["ranges"]["vehicle.mass"] = draw(st.one_of(st.just([1.0]), st.just([2.0, 1.0]), st.floats(),
                                                         st.just([1.0, math.nan])))
            keys = ("robust.ranges.vehicle.mass",)
        d["robust"] = r
        return d, keys
    broken = draw(invalid_scenario_dicts(base=st.builds(dict)))
    d["scenario"] = broken.data
    return d, broken.keys
