"""Scenarios: everything one simulation needs, read from and written to TOML, validated.

A scenario file lists only what differs from the default (the paper's experiment, printed
by ``qmadrc scenario show``). Unknown keys, wrong types and out-of-range values are refused
with a :class:`~qmadrc.errors.ScenarioError` that names the key. ``Scenario.compile()`` turns
a scenario into the flat arrays the engine runs (:class:`qmadrc.engine.Compiled`).
"""

from __future__ import annotations

import math
import re
import sys
import textwrap
import tomllib
import warnings
from dataclasses import asdict, dataclass, field, fields, make_dataclass, replace
from pathlib import Path

import numpy as np
import tomli_w

from ..blocks import _layout as L
from ..model import arm as arm_
from ..sim import engine
from ..model import faults as faults_, wind as wind_
from ..control import missions
from ..control.adrc import discretise
from ..blocks import channels
from ..control import kinds as controllers
from ..model.disturbances import Disturbances, Drag, GroundEffect, Wind
from .fields import (Key, Table, channel_table, choice, flag, flag_key, knots, number, number_key, numbers, per_channel,
                     section_class, take)
from ..errors import ParameterError, ScenarioError, ScenarioWarning, show
from .params import Geometry, Vehicle
from ..model.plant import pack
from ..model import rigid
from ..blocks import sensors as sensors_
from ..blocks.sensors import SENSORS_TABLE
from ..blocks import actuators as actuators_
from ..blocks.actuators import ACTUATORS_TABLE, Actuators
from ..control import position

CHANNELS = channels.NAMES
_REF_KEYS = channels.REFERENCES
_SENSED = channels.SYMBOLS


# The scenario layer's validators (one copy, in qmadrc.fields).
_number, _bool, _list, _choice, _per_channel, _channel_table, _take, _profile = (
    number, flag, numbers, choice, per_channel, channel_table, take, knots)


# Ranges of the scenario's numbers (low, high, low excluded), SI units. One table per section,
# used by the TOML parser and by the dataclasses alike (Python construction validates the same).
REFERENCE_LIMITS = {"roll_deg": (-90.0, 90.0, False), "pitch_deg": (-90.0, 90.0, False),
                    "yaw_deg": (-3600.0, 3600.0, False), "altitude": (-1e4, 1e4, False)}
INITIAL_LIMITS = (-1e4, 1e4, False)
NOISE_LIMITS = (0.0, 1e3, False)
SEED_LIMITS = (0, 2**63 - 1)
# Largest log a single run may allocate (the log of every control period is kept in memory).
MAX_LOG_BYTES = 2 * 1024**3


@dataclass(frozen=True)
class ControllerModel:
    """The vehicle the controller believes it flies (``[controller.model]``): its input gains and
    gravity feed-forward come from this, never from the true ``[vehicle]``.

    Parameters
    ----------
    vehicle : qmadrc.params.Vehicle, default Vehicle()
        The believed vehicle (mass, inertias, rotor constants, ...: the ``[vehicle]`` keys).
    ground_effect : bool, default True
        Whether the controller's input gain includes the ground effect (Eqs. 2-3).
    ground_effect_rho : float, default 8.6
        The believed rho of Eq. 3.
    skid_height : float, default 0.25
        The believed rotor-plane height above the skids' bottom, m.

    Raises
    ------
    qmadrc.errors.ScenarioError
        If a value is out of range; the message names the ``controller.model.*`` key.
    """

    vehicle: Vehicle = Vehicle()
    ground_effect: bool = True
    ground_effect_rho: float = 8.6
    skid_height: float = 0.25

    def __post_init__(self):
        if not isinstance(self.vehicle, Vehicle):
            raise ScenarioError(f"controller.model.vehicle must be a Vehicle, got {show(self.vehicle)}")
        _bool("controller.model.ground_effect", self.ground_effect)
        try:
            GroundEffect(self.ground_effect, self.ground_effect_rho, self.skid_height)
        except ParameterError as e:
            raise ScenarioError(str(e).replace("disturbances.", "controller.model.")) from None

    @classmethod
    def of(cls, vehicle: Vehicle, disturbances: Disturbances) -> "ControllerModel":
        """The model that is the given vehicle and ground effect exactly.

        Parameters
        ----------
        vehicle : qmadrc.params.Vehicle
            The vehicle believed.
        disturbances : qmadrc.disturbances.Disturbances
            Whose ground-effect settings (switch, rho, skid height) the model takes.

        Returns
        -------
        ControllerModel
        """
        ge = disturbances.ground_effect
        return cls(vehicle, ge.enabled, ge.rho, ge.skid_height)

    def pack(self) -> np.ndarray:
        """The model's parameter vector ``Pn``, packed like the true plant's (no drag, no wind).

        Returns
        -------
        numpy.ndarray
            ``_layout.SIZE`` floats (:func:`qmadrc.plant.pack`), read by the controllers.

        Raises
        ------
        qmadrc.errors.ScenarioError
            If the combination cannot be packed; the message names the ``controller.model.*`` key.
        """
        ge = GroundEffect(self.ground_effect, self.ground_effect_rho, self.skid_height)
        try:
            return pack(self.vehicle, Disturbances(Drag(False), ge, Wind(False), False, True))
        except ParameterError as e:
            raise ScenarioError(str(e).replace("vehicle.", "controller.model.").replace(
                "disturbances.", "controller.model.")) from None

    def to_dict(self) -> dict:
        """The ``[controller.model]`` table: every vehicle key, then the ground-effect keys.

        Returns
        -------
        dict
            {key: value}, as written to TOML.
        """
        return {**{k: getattr(self.vehicle, k) for k in Vehicle.LIMITS}, "ground_effect": self.ground_effect,
                "ground_effect_rho": self.ground_effect_rho, "skid_height": self.skid_height}

    def updated(self, data: dict) -> "ControllerModel":
        """A copy with the ``[controller.model]`` table ``data`` applied (keys it omits unchanged).

        Parameters
        ----------
        data : dict
            Vehicle keys (``mass``, ``Ixx``, ...) and ``ground_effect``, ``ground_effect_rho``,
            ``skid_height``, as in TOML.

        Returns
        -------
        ControllerModel

        Raises
        ------
        qmadrc.errors.ScenarioError
            For an unknown key or a value out of range, naming ``controller.model.<key>``.
        """
        _take("controller.model", data, _MODEL_KEYS)
        v = {k: _number(f"controller.model.{k}", x, *Vehicle.LIMITS[k]) for k, x in data.items()
             if k in Vehicle.LIMITS}
        ge = {}
        if "ground_effect" in data:
            ge["ground_effect"] = _bool("controller.model.ground_effect", data["ground_effect"])
        for k in ("ground_effect_rho", "skid_height"):
            if k in data:
                ge[k] = _number(f"controller.model.{k}", data[k])
        return replace(self, vehicle=replace(self.vehicle, **v), **ge)


_MODEL_KEYS = set(Vehicle.LIMITS) | {"ground_effect", "ground_effect_rho", "skid_height"}

# [controller]: the kind, the model, the plug-in file and the keys of the kind (qmadrc.controllers):
# the common ones and the kind's own, one table per kind.
def _kind(k, v, cur=None):
    controllers.get(v)
    return v


KIND_KEY = Key("kind", "adrc", _kind, check=_kind,
               doc=f"controller kind: one of {', '.join(controllers.REGISTRY)}, or a plug-in's NAME")
_TABLES: dict = {}  # kind -> (its module, its Table)


def controller_table(kind: str) -> Table:
    """The [controller] keys of a scenario of ``kind`` (``kind``, the common keys, the kind's own).

    Parameters
    ----------
    kind : str
        A registered ``controller.kind``.

    Returns
    -------
    Table
        The table the TOML reader, the writer and ``Controller``'s validation walk.
    """
    mod = controllers.get(kind)
    got = _TABLES.get(kind)
    if got is None or got[0] is not mod:
        got = _TABLES[kind] = (mod, Table("controller", [KIND_KEY] + controllers.kind_keys(kind)))
    return got[1]


# Every built-in kind's keys, for the documentation (a scenario reads controller_table(kind)).
CONTROLLER_TABLE = Table("controller", [KIND_KEY] + controllers.keys())


def _foreign(key: str, kind: str) -> ScenarioError | None:
    """The refusal of a [controller] key another kind has, naming the kinds that have it."""
    have = controllers.owners(key)
    if not have:
        return None
    return ScenarioError(f"controller.{key} is a key of kind{'s' if len(have) > 1 else ''} "
                         f"{', '.join(repr(k) for k in have)}, not of {kind!r}")


def _controller_values(c) -> dict:
    """The [controller] keys' values of a Controller (everything but its model)."""
    return {f.name: getattr(c, f.name) for f in fields(c) if f.name != "model"}


class Controller:
    """Controller settings: ``kind`` and the keys of that kind's table (:func:`controller_table`:
    the common keys and the kind's own; per-channel values as {roll, pitch, yaw, altitude}
    dicts); ``model`` is the ControllerModel, or None for the scenario's own vehicle (the
    nominal one).

    ``Controller(kind="pid", ki=...)`` builds the configuration of that kind, an instance of a
    frozen dataclass made from its keys (a subclass of this class, one per kind); a key of
    another kind is refused by name. ``dataclasses.replace(c, kind="pd")`` changes the kind,
    keeping the keys the new kind has.

    Parameters
    ----------
    *args
        Positional fields in the kind's order (``kind`` first); by name is clearer.
    **kw
        ``kind`` (default "adrc"), ``model`` (a ControllerModel or None) and the kind's keys
        (:func:`controller_table`, each with its range; ``qmadrc scenario show`` lists them).
    """

    def __new__(cls, *args, **kw):
        kind = args[0] if args else kw.get("kind", getattr(cls, "_kind", "adrc"))
        target = _config_class(kind)
        extra = [k for k in kw if k not in target._names]
        if extra and cls is not Controller and cls is not target:
            # dataclasses.replace of another kind's configuration: its own keys stay behind.
            return target(*args, **{k: v for k, v in kw.items() if k not in extra})
        if extra:
            raise _foreign(extra[0], kind) or ScenarioError(
                f"unknown key controller.{extra[0]}; allowed in [controller] for kind {kind!r}: "
                f"{', '.join(sorted(target._names))}")
        if issubclass(target, cls):
            return object.__new__(target)  # its __init__ follows, with these arguments
        return target(*args, **kw)

    def __reduce__(self):
        # By value, with where the kind comes from: a worker process may not have the plug-in yet.
        mod = controllers.get(self.kind)
        src = (mod.__name__, getattr(mod, "__file__", None)) if controllers.is_plugin(self.kind) else None
        return _rebuild_controller, (src, {f.name: getattr(self, f.name) for f in fields(self)})


def _rebuild_controller(src, values):
    if src is not None and values["kind"] not in controllers.REGISTRY:
        name, path = src
        mod = sys.modules.get(name)
        controllers.register(mod) if mod is not None else controllers.load_plugin(path)
    return Controller(**values)


_CONFIGS: dict = {}  # kind -> (its module, its configuration class)


def _config_class(kind) -> type:
    """The frozen dataclass of a kind's configuration (made once per registered module)."""
    KIND_KEY.check("controller.kind", kind)
    mod = controllers.get(kind)
    got = _CONFIGS.get(kind)
    if got is not None and got[0] is mod:
        return got[1]
    table = controller_table(kind)

    def post_init(self):
        table.check(_controller_values(self))  # as given (a tuple stays a tuple: equality)
        if self.kind != kind:
            raise ScenarioError(f"controller.kind = {self.kind!r} in the configuration of kind {kind!r}")
        if self.model is not None and not isinstance(self.model, ControllerModel):
            raise ScenarioError(f"controller.model must be a ControllerModel or None, got {show(self.model)}")

    specs = ([("kind", object, field(default=kind))]
             + [(k.name, object, field(default_factory=k.default_value)) for k in table.keys[1:] if k.writes is None]
             + [("model", object, field(default=None))])
    cls = make_dataclass(f"Controller_{kind}", specs, bases=(Controller,), frozen=True, namespace={
        "__post_init__": post_init, "__module__": __name__, "__qualname__": "Controller", "_kind": kind,
        "_names": frozenset(n for n, _, _ in specs), "__doc__": (
            f"The configuration of controller kind {kind!r}: the common [controller] keys and its own "
            f"({', '.join(k.name for k in mod.KEYS) or 'none'}); see Controller.")})
    _CONFIGS[kind] = (mod, cls)
    return cls


def _reference_key(ref):
    lim = REFERENCE_LIMITS[ref]
    conv = lambda k, v, cur=None: _number(k, v, *lim)  # noqa: E731
    return Key(ref, 5.0, conv, check=conv, doc="constant set-point (deg for angles, m)")


def _profile_key(ref):
    lim = REFERENCE_LIMITS[ref]

    def check(k, v):
        if v is None:
            return None
        return _profile(k, [list(p) if isinstance(p, tuple) else p for p in v] if isinstance(v, (list, tuple)) else v,
                        value_limits=lim)

    return Key(f"{ref}_profile", None, lambda k, v, cur: _profile(k, v, value_limits=lim), check=check,
               dump=lambda p: None if p is None else [list(map(float, x)) for x in p],
               doc=f"instead of {ref}: piecewise-linear [t, value] knots")


REFERENCE_TABLE = Table("reference", [_reference_key(ref) for ref in _REF_KEYS]
                        + [_profile_key(ref) for ref in _REF_KEYS])


class _ReferenceMethods:
    @property
    def profiles(self) -> dict:
        """{reference key: [(t, value), ...]} of the references that follow a profile."""
        return {k: getattr(self, f"{k}_profile") for k in _REF_KEYS if getattr(self, f"{k}_profile") is not None}

    def values(self, key: str) -> list[float]:
        """Every value the reference ``key`` takes (in its own units: deg or m).

        Parameters
        ----------
        key : str
            A reference key: ``roll_deg``, ``pitch_deg``, ``yaw_deg`` or ``altitude``.

        Returns
        -------
        list of float
            The profile's knot values, or the constant alone.
        """
        prof = getattr(self, f"{key}_profile")
        return [v for _, v in prof] if prof is not None else [getattr(self, key)]

    def end_time(self, key: str) -> float:
        """Time of the last knot of the profile of ``key`` (0 for a constant).

        Parameters
        ----------
        key : str
            A reference key, as for :meth:`values`.

        Returns
        -------
        float
            s.
        """
        prof = getattr(self, f"{key}_profile")
        return prof[-1][0] if prof is not None else 0.0

    def knots(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        """(times, values) in SI units (rad, m).

        Parameters
        ----------
        key : str
            A reference key, as for :meth:`values`.

        Returns
        -------
        times, values : numpy.ndarray
            The profile's knots (times in s), or one knot at t = 0 for a constant.
        """
        scale = math.pi / 180.0 if key.endswith("_deg") else 1.0
        prof = getattr(self, f"{key}_profile")
        if prof is not None:
            arr = np.asarray(prof, dtype=float)
            return arr[:, 0].copy(), arr[:, 1] * scale
        return np.array([0.0]), np.array([getattr(self, key) * scale])


Reference = section_class("Reference", REFERENCE_TABLE, __name__, (
    "Set-points: a constant per channel (``roll_deg``, ...) or a piecewise-linear profile of "
    "(t, value) knots (``roll_deg_profile``, ...), which then replaces the constant."), bases=(_ReferenceMethods,))


class _SensorMethods:
    @property
    def noise_std(self) -> dict:
        """The white noise on the four controlled outputs (phi, theta, psi, z)."""
        return {s: getattr(self, f"noise_{s}") for s in _SENSED}


Sensors = section_class("Sensors", SENSORS_TABLE, __name__, "What the controller measures: the keys of "
                        "qmadrc.sensors.SENSORS_TABLE (noise, bias, sampling and delay per quantity).",
                        bases=(_SensorMethods,))


SIMULATION_TABLE = Table("simulation", [
    number_key("duration", 10.0, "length of the run, s", lo=0.0, hi=1e6, lo_open=True),
    number_key("substeps", 1, "RK4 steps of the plant per control period", lo=1, hi=1000, integer=True),
    number_key("log_every", 1, "log every n-th control period (metrics are always taken at every period)",
               lo=1, hi=10**9, integer=True),
    number_key("max_angle_deg", 90.0, "divergence limit on |phi| and |theta|, deg", lo=0.0, hi=180.0, lo_open=True),
    number_key("max_rate", 200.0, "divergence limit on the angular rates, rad/s", lo=0.0, hi=1e6, lo_open=True),
    number_key("max_speed", 200.0, "divergence limit on the linear speeds, m/s", lo=0.0, hi=1e6, lo_open=True),
    number_key("max_distance", 1.0e4, "divergence limit on |x|, |y|, |z|, m", lo=0.0, hi=1e6, lo_open=True),
    number_key("max_steps", 100_000_000, "plant RK4 steps a run may take (about 0.3 us each here)",
               lo=1, hi=10**13, integer=True),
    number_key("validity_angle_deg", 15.0, "a run whose |phi| or |theta| passes this draws a warning: the "
               "Euler-rate model of Eq. 11 is off a rigid body by about 2 deg at 15 deg, 8 deg at 30", lo=0.0,
               hi=180.0, lo_open=True),
])
Simulation = section_class("Simulation", SIMULATION_TABLE, __name__,
                           "Run length, logging and divergence limits: the keys of SIMULATION_TABLE.")


PLANT_TABLE = Table("plant", [
    Key("model", "paper", lambda k, v, cur: _choice(k, v, rigid.MODELS), check=lambda k, v: _choice(k, v, rigid.MODELS),
        doc="the true plant: the paper's Eqs. 6, 11 (\"paper\") or Newton-Euler with a quaternion "
            "(\"rigid_body\", docs/fidelity.md)"),
    Key("com_form", "model", lambda k, v, cur: _choice(k, v, rigid.COM_FORMS),
        check=lambda k, v: _choice(k, v, rigid.COM_FORMS),
        doc="the paper plant's Eq. 6 coupling: \"model\" (as implemented, restoring) or \"printed\" "
            "(transcribed from the printed z-down axes, destabilising; docs/fidelity.md)"),
    Key("aero_at", "com", lambda k, v, cur: _choice(k, v, rigid.AERO_POINTS),
        check=lambda k, v: _choice(k, v, rigid.AERO_POINTS),
        doc="the rigid body's translational drag and wind act at the CoM (\"com\") or at the rotor hub, "
            "z_G above it (\"hub\"), where they also torque the body"),
    flag_key("rotor_reaction", False,
             "the rigid body: a change of the rotors' net speed Omega_r turns the body back about z (the rotors' "
             "angular momentum Jr Omega_r is exchanged with the body's); off by default because the rotor speeds "
             "step every period (docs/model.md section 3b)"),
])
Plant = section_class("Plant", PLANT_TABLE, __name__, "Which plant model runs: the keys of PLANT_TABLE.")


@dataclass(frozen=True)
class Scenario:
    """One closed-loop experiment. ``Scenario()`` is the paper's Section V experiment.

    Each field is one section of a scenario file; construction validates every field as the TOML
    reader does (:meth:`from_dict`, :meth:`load`), and :meth:`compile` checks the combination.

    Parameters
    ----------
    name : str, default "paper"
        A short name (in figure captions and the CLI's messages).
    description : str
        One line on what the experiment is.
    vehicle : qmadrc.params.Vehicle, default Vehicle()
        The true vehicle (``[vehicle]``, SI units; Table 1 of the paper by default).
    geometry : qmadrc.params.Geometry or None, default None
        ``[vehicle.geometry]``: the frame and arm from which mass, z_G and the inertias come
        (Eqs. 5, 7-10); then ``vehicle`` must be ``Vehicle.from_geometry(geometry, ...)``.
    disturbances : qmadrc.disturbances.Disturbances, default Disturbances()
        ``[disturbances]``: drag, ground effect, the sinusoidal wind, CoM coupling, ground contact.
    controller : Controller, default Controller()
        ``[controller]``: the kind, its rate, gains and observers, and its model of the vehicle.
    reference : Reference, default Reference()
        ``[reference]``: the set-points (deg for angles, m for altitude), constant or profiles.
    initial : tuple of float, default (0.0,) * 12
        ``[initial]``: the 12 initial states in Eq. 11's order (``_layout.STATE_NAMES``: phi,
        dphi, theta, dtheta, psi, dpsi, z, dz, x, dx, y, dy; rad, rad/s, m, m/s).
    sensors : Sensors, default Sensors()
        ``[sensors]``: what the controller measures (noise, bias, sampling, delay per quantity).
    simulation : Simulation, default Simulation()
        ``[simulation]``: duration, substeps, logging and the divergence limits.
    arm : qmadrc.arm.Arm or None, default None
        ``[arm]``: the moving arm's programme; None for an arm held still.
    payloads : tuple of qmadrc.arm.Payload, default ()
        ``[[payload]]``: payloads grasped and released at the arm's tip.
    mission : qmadrc.missions.Mission or None, default None
        ``[mission]``: waypoints flown by the position loop; None for attitude/altitude set-points.
    plant : Plant, default Plant()
        ``[plant]``: which model of the vehicle runs.
    actuators : qmadrc.blocks.actuators.Actuators, default Actuators()
        ``[actuators]``: rotor dynamics between the mixer and the plant (motor lag, slew limit,
        command delay, quantisation); all off by default.
    faults : tuple of qmadrc.faults.Fault, default ()
        ``[[fault]]``: rotor and sensor faults.
    gusts : tuple of qmadrc.wind.Gust, default ()
        ``[[gust]]``: discrete gusts, through the translational drag.
    turbulence : qmadrc.wind.Turbulence or None, default None
        ``[turbulence]``: Dryden turbulence; None for none.

    Raises
    ------
    qmadrc.errors.ScenarioError
        If a field has the wrong type, an initial state is out of range, ``vehicle`` disagrees
        with ``geometry`` or the faults clash (the message names the key); each section's own
        values are validated by its own class.
    """

    name: str = "paper"
    description: str = "The paper's experiment: Table 1 vehicle, Table 2 gains, 5 m / 5 deg set-points"
    vehicle: Vehicle = Vehicle()
    geometry: Geometry | None = None
    disturbances: Disturbances = Disturbances()
    controller: Controller = Controller()
    reference: Reference = Reference()
    initial: tuple = (0.0,) * 12
    sensors: Sensors = Sensors()
    simulation: Simulation = Simulation()
    arm: arm_.Arm | None = None  # [arm]: None for an arm held still
    payloads: tuple = ()  # [[payload]]: arm_.Payload events
    mission: missions.Mission | None = None  # [mission]: waypoints flown by the position loop
    plant: Plant = Plant()  # [plant]: which model of the vehicle runs
    actuators: Actuators = Actuators()  # [actuators]: rotor dynamics
    faults: tuple = ()  # [[fault]]: faults_.Fault
    gusts: tuple = ()  # [[gust]]: wind_.Gust
    turbulence: wind_.Turbulence | None = None  # [turbulence]: Dryden turbulence

    def __post_init__(self):
        for k in ("name", "description"):
            if not isinstance(getattr(self, k), str):
                raise ScenarioError(f"{k} must be a string, got {show(getattr(self, k))}")
        for k, cls in (("vehicle", Vehicle), ("disturbances", Disturbances), ("controller", Controller),
                       ("reference", Reference), ("sensors", Sensors), ("simulation", Simulation),
                       ("plant", Plant), ("actuators", Actuators)):
            if not isinstance(getattr(self, k), cls):
                raise ScenarioError(f"{k} must be a {cls.__name__}, got {show(getattr(self, k))}")
        if self.geometry is not None:
            if not isinstance(self.geometry, Geometry):
                raise ScenarioError(f"geometry must be a Geometry or None, got {show(self.geometry)}")
            derived = Vehicle.from_geometry(self.geometry, **{k: getattr(self.vehicle, k) for k in _FREE_VEHICLE})
            if derived != self.vehicle:
                raise ScenarioError("vehicle and geometry disagree: with a geometry, mass, z_G and the inertias "
                                    "come from it (Eqs. 5, 7-10); build the vehicle with Vehicle.from_geometry")
        if self.arm is not None and not isinstance(self.arm, arm_.Arm):
            raise ScenarioError(f"arm must be an Arm or None, got {show(self.arm)}")
        if self.mission is not None and not isinstance(self.mission, missions.Mission):
            raise ScenarioError(f"mission must be a Mission or None, got {show(self.mission)}")
        if not isinstance(self.payloads, tuple) or not all(isinstance(p, arm_.Payload) for p in self.payloads):
            raise ScenarioError(f"payloads must be a tuple of Payload, got {show(self.payloads)}")
        if not isinstance(self.faults, tuple) or not all(isinstance(f, faults_.Fault) for f in self.faults):
            raise ScenarioError(f"faults must be a tuple of Fault, got {show(self.faults)}")
        faults_.check_all(self.faults)
        if not isinstance(self.gusts, tuple) or not all(isinstance(g, wind_.Gust) for g in self.gusts):
            raise ScenarioError(f"gusts must be a tuple of Gust, got {show(self.gusts)}")
        if self.turbulence is not None and not isinstance(self.turbulence, wind_.Turbulence):
            raise ScenarioError(f"turbulence must be a Turbulence or None, got {show(self.turbulence)}")
        if not isinstance(self.initial, (tuple, list)) or len(self.initial) != 12:
            raise ScenarioError(f"initial must list the 12 states {list(L.STATE_NAMES)}, got {show(self.initial)}")
        for name, v in zip(L.STATE_NAMES, self.initial):
            _number(f"initial.{name}", v, *INITIAL_LIMITS)

    # --- TOML -------------------------------------------------------------------------

    def to_dict(self) -> dict:
        """The complete scenario as nested dicts, in the form of a TOML file.

        Returns
        -------
        dict
            {section: table}; ``Scenario.from_dict(s.to_dict()) == s``.
        """
        v = self.vehicle
        c = self.controller
        out = {"name": self.name, "description": self.description}
        veh = {f.name: getattr(v, f.name) for f in fields(Vehicle)}
        if self.geometry is not None:
            for k in ("mass", "z_G", "Ixx", "Iyy", "Izz"):
                veh.pop(k)
            veh["geometry"] = {f.name: getattr(self.geometry, f.name) for f in fields(Geometry)}
        out["vehicle"] = veh
        out["controller"] = controller_table(c.kind).dump(_controller_values(c))
        if controllers.is_plugin(c.kind):
            # The absolute path: the saved file finds the plug-in wherever it is saved.
            f = getattr(controllers.get(c.kind), "__file__", None)
            if f:
                out["controller"] = {"kind": c.kind, "plugin": str(Path(f).resolve()),
                                     **{k: v for k, v in out["controller"].items() if k != "kind"}}
        if c.model is not None:
            out["controller"]["model"] = c.model.to_dict()
        for name, (table, flat, _) in _SECTIONS.items():
            out[name] = table.dump(flat(getattr(self, name)))
        if self.arm is not None:
            out["arm"] = arm_.ARM_TABLE.dump(asdict(self.arm))
        if self.payloads:
            out["payload"] = arm_.dump_payloads(self.payloads)
        if self.mission is not None:
            out["mission"] = missions.MISSION_TABLE.dump(asdict(self.mission))
        if self.faults:
            out["fault"] = faults_.dump_faults(self.faults)
        if self.gusts:
            out["gust"] = wind_.dump_gusts(self.gusts)
        if self.turbulence is not None:
            out["turbulence"] = wind_.TURBULENCE_TABLE.dump(asdict(self.turbulence))
        out = {k: out[k] for k in _TOP_KEYS_ORDER if k in out}
        return out

    def to_toml(self) -> str:
        """The complete scenario as TOML; ``Scenario.from_toml(s.to_toml()) == s``."""
        return dumps_toml(self.to_dict())

    def save(self, path) -> None:
        """Write the complete scenario (:meth:`to_toml`) to a UTF-8 TOML file.

        Parameters
        ----------
        path : str or os.PathLike
            The file, overwritten if it exists.
        """
        Path(path).write_text(self.to_toml(), encoding="utf-8")

    @classmethod
    def from_toml(cls, text: str, source: str = "<string>", folder=None) -> "Scenario":
        """Read a scenario from TOML text listing what differs from the default.

        Parameters
        ----------
        text : str
            The TOML text (a top-level ``base`` key names the preset it changes).
        source : str, default "<string>"
            Where the text comes from, at the head of every error message.
        folder : str or os.PathLike, optional
            The folder a relative ``controller.plugin`` path is read from; default: the current
            directory.

        Returns
        -------
        Scenario

        Raises
        ------
        qmadrc.errors.ScenarioError
            For invalid TOML, an unknown key or a value out of range (named with its dotted key).
        """
        return cls.from_dict(parse_toml(text, source), source=source, folder=folder)

    @classmethod
    def load(cls, path) -> "Scenario":
        """Read a scenario file (UTF-8 TOML listing what differs from the default).

        A relative ``controller.plugin`` is read from the file's folder.

        Parameters
        ----------
        path : str or os.PathLike
            The scenario file.

        Returns
        -------
        Scenario

        Raises
        ------
        qmadrc.errors.ScenarioError
            If the file cannot be read or is not a valid scenario (the message names the file
            and the key).
        """
        return cls.from_toml(read_text(path, "scenario file"), str(path), folder=Path(path).parent)

    @classmethod
    def from_dict(cls, data: dict, base: "Scenario | None" = None, source: str | None = None,
                  folder=None) -> "Scenario":
        """Overlay ``data`` (a partial scenario) on ``base`` (default: the paper's experiment).

        Without ``base``, a top-level ``base`` key names the preset ``data`` changes (``base =
        "paper-corrected"``, one of :data:`PRESETS`); with one it is refused, since the scenario
        it would replace was given.

        Parameters
        ----------
        data : dict
            A partial scenario in the form of a TOML file ({section: {key: value}}).
        base : Scenario or None, default None
            The scenario ``data`` changes; None for the paper's experiment (or ``data['base']``).
        source : str or None, default None
            Where ``data`` comes from, put at the head of every error message.
        folder : str or os.PathLike, optional
            The folder a relative ``controller.plugin`` path is read from (the scenario file's);
            default: the current directory.

        Returns
        -------
        Scenario

        Raises
        ------
        qmadrc.errors.ScenarioError
            For an unknown key, a wrong type or a value out of range, naming the dotted key.
        """
        try:
            if isinstance(data, dict) and "base" in data:
                data = dict(data)
                name = data.pop("base")
                if base is not None:
                    raise ScenarioError(f"base = {show(name)}: a scenario names its preset only at the top of a file "
                                        f"(or of a dict read as one), not in a change to another scenario")
                base = PRESETS[_choice("base", name, sorted(PRESETS))]()
            return _from_dict(data, base or cls(), folder)
        except (ParameterError, ScenarioError) as e:
            raise ScenarioError(f"{source}: {e}" if source else str(e)) from None

    def updated(self, data: dict) -> "Scenario":
        """A copy with the partial scenario ``data`` (same form as a TOML file) applied.

        Parameters
        ----------
        data : dict
            {section: {key: value}}; keys it omits keep this scenario's values.

        Returns
        -------
        Scenario
        """
        return Scenario.from_dict(data, self)

    # --- compile ----------------------------------------------------------------------

    def compile(self, log_every: int | None = None) -> engine.Compiled:
        """Validate the combination and build the kernel's flat arrays.

        ``log_every`` overrides ``simulation.log_every`` (0: no log, metrics only). Refused here,
        before anything runs: a run shorter than one control period or beyond
        ``simulation.max_steps``, a log larger than 2 GiB, a closed-loop vehicle whose rotors
        cannot lift it, a set-point below the ground. A setting that has no effect draws a
        :class:`~qmadrc.errors.ScenarioWarning` instead: a reference profile, arm profile or
        payload event past the end of the run, a fault or gust starting after it, a ``[plant]``
        switch the chosen plant does not read.

        Parameters
        ----------
        log_every : int or None, default None
            Log every n-th control period; None for ``simulation.log_every``, 0 for no log.

        Returns
        -------
        qmadrc.engine.Compiled
            The blocks the kernel runs (plant, controller model, controller, observers, sensors,
            reference knots, limits).

        Raises
        ------
        qmadrc.errors.ScenarioError
            For a combination that cannot run (see above), naming the keys involved.
        """
        self.check()
        c, s = self.controller, self.simulation
        # One block per feature group, each packed by its own function from its own sections.
        P = plant_block(self)
        plan = missions.check(self) if self.mission is not None else None
        C, Phi, Gam = control_block(c, self.mission)
        sens = sensors_.pack(self.sensors, self.faults, c.rate_hz)
        ref_t, ref_v, ref_n = reference_block(self.reference, plan)
        limits = np.array([math.radians(s.max_angle_deg), s.max_rate, s.max_speed, s.max_distance])
        Tc = 1.0 / c.rate_hz
        n_steps = self.n_steps
        log_every = s.log_every if log_every is None else log_every
        rows = engine.log_rows(n_steps, log_every)
        ncol = len(engine.columns(c.kind, arm_.active(self), self.mission is not None, sens.log, engine.chain_links(P),
                                  actuators_.on(self.actuators)))
        need = rows * ncol * 8
        if need > MAX_LOG_BYTES:
            fit = -(-n_steps * ncol * 8 // MAX_LOG_BYTES)
            raise ScenarioError(
                f"simulation.duration = {s.duration:g} s at {c.rate_hz:g} Hz logs {rows:,} rows, "
                f"{need / 1024**3:.1f} GiB in memory (the limit is {MAX_LOG_BYTES / 1024**3:g} GiB): set "
                f"simulation.log_every >= {fit} to keep every {fit}-th period, or run metrics only "
                f"(Scenario.compile(log_every=0), or qmadrc.batch with log='metrics')")
        x0 = np.array(self.initial, dtype=float)
        return engine.Compiled(P=P, Pn=self._model(P).pack(), C=C, Phi=Phi, Gam=Gam, x0=x0, ref_t=ref_t,
                               ref_v=ref_v, ref_n=ref_n, n_steps=n_steps, n_sub=s.substeps, Tc=Tc,
                               sensors=sens, limits=limits, log_every=log_every, kind=c.kind)

    def _packed(self) -> np.ndarray:
        """The true vehicle's parameter vector, with the arm's programme."""
        try:
            pl = self.plant
            P = rigid.apply(pack(self.vehicle, self.disturbances), pl.model, pl.com_form, pl.aero_at,
                            pl.rotor_reaction)
            return arm_.pack(P, self)
        except ParameterError as e:
            raise ScenarioError(str(e)) from None

    @property
    def model(self) -> ControllerModel:
        """The controller's model of the vehicle: ``[controller.model]``, or the vehicle itself
        (with an arm or payloads: as it is at t = 0)."""
        return self._model()

    def _model(self, P: np.ndarray | None = None) -> ControllerModel:
        """:attr:`model`, from the packed vehicle ``P`` if the caller has it already."""
        if self.controller.model is not None:
            return self.controller.model
        vehicle = self.vehicle
        if arm_.active(self):
            vehicle = arm_.vehicle_at(self, self._packed() if P is None else P, 0.0)
        return ControllerModel.of(vehicle, self.disturbances)

    def pinned(self) -> "Scenario":
        """This scenario with its controller model fixed to what it is now, so that later changes
        of the true ``[vehicle]`` (a sweep, a campaign, robust samples) leave the controller's
        model alone."""
        if self.controller.model is not None:
            return self
        return replace(self, controller=replace(self.controller, model=self.model))

    @property
    def n_steps(self) -> int:
        """Control periods in the run."""
        return int(round(self.simulation.duration * self.controller.rate_hz))

    def check(self) -> None:
        """Refuse a combination of keys that cannot run (each key alone is already valid)."""
        s, c, v = self.simulation, self.controller, self.vehicle
        n = self.n_steps
        if s.duration * c.rate_hz < 1.0 - 1e-9:
            raise ScenarioError(f"simulation.duration = {s.duration:g} s is shorter than one control period "
                                f"(1 / controller.rate_hz = {1.0 / c.rate_hz:g} s)")
        if n * s.substeps > s.max_steps:
            raise ScenarioError(
                f"simulation.duration = {s.duration:g} s at controller.rate_hz = {c.rate_hz:g} with "
                f"simulation.substeps = {s.substeps} takes {n * s.substeps:.3g} plant steps, beyond "
                f"simulation.max_steps = {s.max_steps:.3g} (about 0.3 us each); shorten the run, lower "
                f"the rate, or raise simulation.max_steps")
        if controllers.closed_loop(c.kind) and v.hover_thrust >= v.max_thrust:
            raise ScenarioError(
                f"vehicle.mass = {v.mass:g} kg cannot hover: it needs U1 = m g = {v.hover_thrust:.4g} N and "
                f"the rotors give at most 4 kf omega_max^2 = {v.max_thrust:.4g} N (vehicle.kf, "
                f"vehicle.omega_max)")
        ground = self.disturbances.ground_contact
        if ground and self.initial[L.Z] < 0:
            raise ScenarioError(f"initial.z = {self.initial[L.Z]:g} is below the ground (must be >= 0)")
        r = self.reference
        values = r.values("altitude")
        if ground and min(values) < 0:
            i = int(np.argmin(values))
            key = f"reference.altitude_profile[{i}][1]" if "altitude" in r.profiles else "reference.altitude"
            raise ScenarioError(f"{key} = {values[i]:g} m is below the ground "
                                f"(z = 0 is the ground; must be >= 0 with disturbances.ground_contact)")
        for k in _REF_KEYS:
            if r.end_time(k) > s.duration:
                warnings.warn(f"reference.{k}_profile runs to {r.end_time(k):g} s, past simulation.duration = "
                              f"{s.duration:g} s: the rest of it is never used", ScenarioWarning, stacklevel=3)


# --- TOML in and out -------------------------------------------------------------------------


def plant_block(scenario: "Scenario") -> np.ndarray:
    """The true plant's parameter vector ``P`` of a scenario: the vehicle and the paper's
    disturbances (:func:`qmadrc.plant.pack`), the plant model's switches (:func:`qmadrc.rigid.apply`),
    the arm's programme (:func:`qmadrc.arm.pack`), the rotor faults and the wind additions, each
    writing its own slots of :data:`qmadrc._layout.PLANT`; then checked (:meth:`Scenario.check`
    is the caller's).

    Parameters
    ----------
    scenario : Scenario
        The scenario.

    Returns
    -------
    ndarray
        ``P`` (``_layout.SIZE`` floats, then the arm's programme).
    """
    P = scenario._packed()
    arm_.check(scenario, P)
    wind_.check(scenario)
    faults_.check(scenario)
    rigid.check(scenario)
    faults_.pack_plant(P, scenario.faults)
    wind_.pack(P, scenario, 1.0 / scenario.controller.rate_hz)
    actuators_.pack(P, scenario.actuators, 1.0 / scenario.controller.rate_hz / scenario.simulation.substeps)
    L.check_types(P, L.PLANT, "P")
    return P


def reference_block(reference, plan=None) -> tuple:
    """The reference knots ``(t, v, n)``: one row per channel (roll, pitch, yaw, altitude), then a
    mission's x, y and leg index; with a mission plan, roll and pitch come from the position loop
    and yaw, altitude, x, y and the leg from the plan.

    Parameters
    ----------
    reference : Reference
        The ``[reference]`` section.
    plan : qmadrc.missions.Plan, optional
        The mission's plan (:func:`qmadrc.missions.check`).

    Returns
    -------
    tuple of ndarray
        ``t``, ``v`` (NREF, K), padded with each row's last knot, and ``n`` (NREF,) int64.
    """
    knots = [reference.knots(k) for k in _REF_KEYS]
    if plan is None:
        knots += [(np.zeros(1), np.zeros(1))] * 3
    else:
        px, py, pz, ppsi, pleg = plan.knots
        knots = [(np.zeros(1), np.zeros(1))] * 2 + [ppsi, pz, px, py, pleg]
    K = max(len(t) for t, _ in knots)
    ref_t = np.empty((engine.NREF, K))
    ref_v = np.empty((engine.NREF, K))
    ref_n = np.empty(engine.NREF, dtype=np.int64)
    for i, (t, v) in enumerate(knots):
        ref_t[i, :len(t)], ref_t[i, len(t):] = t, t[-1]
        ref_v[i, :len(v)], ref_v[i, len(v):] = v, v[-1]
        ref_n[i] = len(t)
    return ref_t, ref_v, ref_n


def control_block(c, mission=None) -> tuple:
    """The controller block of a ``[controller]`` section (and the mission's position loop, which
    shares it): ``(C, Phi, Gam)``, the vector laid out as :data:`qmadrc.controllers.base.CONTROL`
    and the four discrete observers. :meth:`Scenario.compile` and the tuner (which re-packs only
    this block for each design) both build it here.

    Parameters
    ----------
    c : Controller
        The ``[controller]`` section.
    mission : qmadrc.missions.Mission, optional
        The mission, whose position loop is packed into the same vector.

    Returns
    -------
    tuple of ndarray
        ``C`` (C_SIZE,), ``Phi`` and ``Gam`` (4, 3, 3).
    """
    Tc = 1.0 / c.rate_hz
    Phi = np.empty((4, 3, 3))
    Gam = np.empty((4, 3, 3))
    for i, ch in enumerate(CHANNELS):
        try:  # (adrc.discretise_unchecked caches: a triple shared by channels or designs is computed once)
            Phi[i], Gam[i] = discretise(tuple(c.eso_gains[ch]), Tc, c.discretisation, f"controller.eso_gains.{ch}")
        except ParameterError as e:
            raise ScenarioError(str(e)) from None
    C = np.zeros(engine.C_SIZE)
    C[engine.C_KIND] = controllers.REGISTRY[c.kind].CODE
    C[engine.C_USE_G] = 1.0 if c.bhat_ground_effect else 0.0
    for i, ch in enumerate(CHANNELS):
        C[engine.C_BSCALE + i] = c.bhat_scale[ch]
    controllers.REGISTRY[c.kind].pack(c, C)
    if mission is not None:
        try:
            position.pack(mission, Tc, C)
        except ParameterError as e:
            raise ScenarioError(str(e)) from None
    L.check_types(C, controllers.base.CONTROL, "C", "C_")
    return C, Phi, Gam


def read_text(path, what: str = "file") -> str:
    """The UTF-8 text of ``path``, or a ScenarioError that says why it cannot be read.

    Parameters
    ----------
    path : str or os.PathLike
        The file (a UTF-8 byte-order mark is dropped).
    what : str, default "file"
        What the file is, for the messages ("scenario file", "requirements file").

    Returns
    -------
    str

    Raises
    ------
    qmadrc.errors.ScenarioError
        If ``path`` is a directory, does not exist, cannot be read or is not UTF-8.
    """
    p = Path(path)
    if p.is_dir():
        raise ScenarioError(f"{what} {str(p)!r} is a directory, not a file")
    if not p.is_file():
        raise ScenarioError(f"{what} {str(p)!r} does not exist")
    try:
        data = p.read_bytes()
    except OSError as e:
        raise ScenarioError(f"{what} {str(p)!r} cannot be read: {e.strerror}") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise ScenarioError(f"{what} {str(p)!r} is not UTF-8 text (byte {e.start}: {data[e.start:e.start + 1]!r}); "
                            f"a scenario is a TOML text file") from None


def parse_toml(text: str, source: str = "<string>") -> dict:
    """TOML text to a dict; every failure (syntax, absurd nesting, an integer too long for
    Python to read) is a ScenarioError.

    Parameters
    ----------
    text : str
        The TOML text.
    source : str, default "<string>"
        Where the text comes from, at the head of the messages.

    Returns
    -------
    dict

    Raises
    ------
    qmadrc.errors.ScenarioError
    """
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{source}: not valid TOML: {e}") from None
    except RecursionError:
        raise ScenarioError(f"{source}: not valid TOML for a scenario: nested too deeply") from None
    except ValueError:  # tomllib's int() past sys.get_int_max_str_digits(), not a TOMLDecodeError
        raise ScenarioError(f"{source}: {long_integer(text)}") from None


# A decimal TOML integer (not part of a float, a date or a bare key); hex, octal and binary
# ones have no length limit in Python.
_DECIMAL = re.compile(r"(?<![\w.+-])[+-]?\d(?:_?\d)*(?![\w.:])")
_MARK = "\0qmadrc-long-integer"


def long_integer(text: str, key: str | None = None) -> str:
    """The refusal of the first integer in the TOML ``text`` longer than Python reads from text:
    naming its key, dotted with list indexes (``payload[0].mass``; ``key`` in place of a
    top-level ``v``), else its line.

    Parameters
    ----------
    text : str
        TOML text that ``tomllib`` refused with a ValueError for an integer's length.
    key : str or None, default None
        The dotted key to name when the text is a single ``v = VALUE`` (a ``--set`` option).

    Returns
    -------
    str
        The message, e.g. ``"vehicle.mass = <an integer of 5,000 digits> is beyond any allowed
        value (...)"``.
    """
    limit = sys.get_int_max_str_digits()
    found = [m for m in _DECIMAL.finditer(text) if len(m.group().lstrip("+-").replace("_", "")) > limit]

    def refusal(n):
        return (f"<an integer of {n:,} digits> is beyond any allowed value (integers are read up to "
                f"{limit:,} digits)")

    if not found:
        return refusal(limit + 1)

    def where(v, at):
        if v == _MARK:
            return at
        items = v.items() if isinstance(v, dict) else enumerate(v) if isinstance(v, list) else ()
        for k, x in items:
            hit = where(x, f"{at}[{k}]" if isinstance(k, int) else f"{at}.{k}" if at else k)
            if hit is not None:
                return hit
        return None

    # Each candidate in turn is the mark, the others 0: one inside a string leaves the string
    # a string with 0 and breaks it with the mark, so the one that parses is the integer.
    for m in found[:20]:
        out, pos = [], 0
        for o in found:
            out += [text[pos:o.start()], '"\\u0000qmadrc-long-integer"' if o is m else "0"]
            pos = o.end()
        try:
            at = where(tomllib.loads("".join(out) + text[pos:]), "")
        except (ValueError, RecursionError):
            continue
        if at is not None:
            if key is not None and (at == "v" or at[1] in "[."):  # the value of ``v = VALUE``
                at = key + at[1:]
            return f"{at} = {refusal(len(m.group().lstrip('+-').replace('_', '')))}"
    m = found[0]
    return f"line {text.count(chr(10), 0, m.start()) + 1}: {refusal(len(m.group().lstrip('+-').replace('_', '')))}"


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if v != v else ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        # tomli-w escapes what TOML needs (control characters; no JSON surrogate pairs).
        return tomli_w.dumps({"v": v})[4:].rstrip("\n")
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dumps_toml(data: dict, prefix: str = "") -> str:
    """Compact TOML text of nested dicts of scalars and lists (each table after its scalars),
    read back exactly by ``tomllib`` (floats by repr, strings escaped by tomli-w).

    Parameters
    ----------
    data : dict
        Nested dicts of bools, ints, floats, strings and lists; a list of dicts is an array of
        tables (``[[name]]``).
    prefix : str, default ""
        The dotted name of the table ``data`` is (with its trailing dot), for the headers of
        its sub-tables.

    Returns
    -------
    str
        The text, ending with a newline.
    """
    def tables(v):
        return isinstance(v, list) and v and all(isinstance(x, dict) for x in v)

    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict) and not tables(v)]
    for k, v in data.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            lines.append("")
            lines.append(f"[{name}]")
            lines.append(dumps_toml(v, name + ".").strip("\n"))
        elif tables(v):
            for item in v:
                lines.append("")
                lines.append(f"[[{name}]]")
                lines.append(dumps_toml(item, name + ".").strip("\n"))
    return "\n".join(lines).strip("\n") + "\n"


# Commented alternatives that ``scenario show`` prints at the end of a section's keys: keys that
# replace others. The controller's come from its key table (qmadrc.controllers).
_ALTERNATIVES = {
    "reference": [
        "# altitude_profile = [[0.0, 0.0], [4.0, 2.0], [10.0, 2.0]]  # instead of altitude: [t, value] knots,",
        "#     linear in between, held after the last; roll_deg_profile, pitch_deg_profile and yaw_deg_profile",
        "#     likewise"],
}


def _commented(key: Key) -> list[str]:
    doc = textwrap.wrap(key.doc, 64)
    return [f"# {key.name} = {key.example!r}  # {doc[0]}"] + [f"#     {line}" for line in doc[1:]]


def show_toml(scenario: Scenario) -> str:
    """The complete scenario as TOML, with the keys that replace others shown as comments.

    What ``qmadrc scenario show`` prints: every key with its value, then, commented, the
    alternatives (profiles, ``[vehicle.geometry]``, ``[controller.model]``, ``[arm]``,
    ``[mission]``, ``[[fault]]``, ``[[gust]]``, ``[turbulence]``) the scenario does not use.

    Parameters
    ----------
    scenario : Scenario

    Returns
    -------
    str
    """
    geo = scenario.geometry or Geometry()
    kind = scenario.controller.kind
    others = [f"{n} ({', '.join(k.name for k in m.KEYS if k.writes is None) or 'no keys of its own'})"
              for n, m in controllers.REGISTRY.items() if n != kind]
    alternatives = {**_ALTERNATIVES, "controller": [
        line for k in controller_table(kind).keys if k.writes is not None for line in _commented(k)] + [
        line for line in textwrap.wrap(f"other kinds, each with its own keys: {'; '.join(others)}; a kind of your own: "
                                       f"plugin = \"my_controller.py\" (examples/controllers/my_pd.py)", 94,
                                       initial_indent="# ", subsequent_indent="#     ")]}
    if scenario.reference.profiles:
        alternatives.pop("reference")
    alternatives["sensors"] = [  # the per-quantity tables that are not set, commented with an example
        f"# {k.name} = {{ {', '.join(f'{q} = {_toml_value(v)}' for q, v in k.example.items())} }}  # {k.doc}"
        for k in SENSORS_TABLE.keys
        if k.example is not None and not getattr(scenario.sensors, k.name)]
    if scenario.geometry is None:
        alternatives["vehicle"] = [
            "", "# [vehicle.geometry]  # instead of mass, z_G, Ixx, Iyy, Izz: Eqs. 5, 7-10 from the frame (two",
            "#     cylinders) and the prismatic arm (a cuboid), SI units"] + [
            f"# {f.name} = {getattr(geo, f.name)!r}" for f in fields(Geometry)]
    tail = []
    if not arm_.active(scenario):
        tail = ["", "# [arm]  # the arm moves (qmadrc.arm, docs/model.md section 3a); defaults shown",
                "# extension = [[0.0, 0.4], [2.0, 0.6]]  # [t, d1] knots, s and m; held outside them"] + [
            f"# {k.name} = {_toml_value(k.dump(k.default_value()))}  # {k.doc}" for k in arm_.ARM_TABLE.keys
            if k.name != "extension" and k.default_value() is not None] + [
            "# max_speed = 0.5  # optional, m/s", "# max_acceleration = 1.0  # optional, m/s^2",
            "# travel = [0.0, 0.8]  # optional, m (default [0, 2 L_r])"] + [
            "", "# [[payload]]  # one table per payload, a point mass at the arm's tip",
            "# mass = 0.4  # kg", "# grasp_time = 4.0  # s", "# release_time = 6.0  # s (omit: carried to the end)"]
    if scenario.mission is None:
        tail += ["", "# [mission]  # waypoints flown by a position loop (qmadrc.missions); defaults shown"] + [
            f"# {k.name} = {_toml_value(k.dump(k.default_value()))}  # {k.doc}" for k in missions.MISSION_TABLE.keys]
    if not scenario.faults:
        tail += ["", "# [[fault]]  # one table per fault (qmadrc.faults, docs/model.md section 12a)"] + [
            f"# {k.name} = ...  # {k.doc}" for k in faults_.FAULT_TABLE.keys] + [
            "#   e.g. kind = \"rotor_efficiency\", rotor = 1, efficiency = 0.8, start = 5.0"]
    if not scenario.gusts:
        tail += ["", "# [[gust]]  # one table per gust (qmadrc.wind: a 1-cosine pulse or MIL-F-8785C's "
                     "rise-and-hold), through the drag"] + [
            f"# {k.name} = ...  # {k.doc}" for k in wind_.GUST_TABLE.keys]
    if scenario.turbulence is None:
        tail += ["", "# [turbulence]  # Dryden turbulence (qmadrc.wind); defaults shown"] + [
            f"# {k.name} = {_toml_value(k.dump(k.default_value()))}  # {k.doc}" for k in wind_.TURBULENCE_TABLE.keys]
    model = []
    if scenario.controller.model is None:
        model = [
            "# [controller.model]  # the vehicle the controller believes it flies (its input gains, gravity",
            "#     feed-forward and ground effect); by default the [vehicle] itself (with an arm: as it is at",
            "#     t = 0), the values shown"] + [
            f"# {k} = {_toml_value(v)}" for k, v in scenario.model.to_dict().items()] + [""]
    out, section = [], ""
    for line in scenario.to_toml().split("\n"):
        if line.startswith("["):
            if model and section.startswith("controller") and not line.startswith("[controller"):
                out.extend(model)  # after the controller's own tables
                model = []
            section = line.strip("[]")
        elif not line and section in alternatives:  # the end of the section's own keys
            out.extend(alternatives.pop(section))
        out.append(line)
    out.extend([""] + model[:-1] if model else [])
    return "# qmadrc scenario: every key with its value; a file needs only what differs from this.\n" + \
        "\n".join(out).rstrip("\n") + "\n" + "\n".join(tail) + ("\n" if tail else "")


# --- the other sections' key tables: TOML keys over a flat view of their objects ---------------
# (Their defaults are the objects' own, so the keys here carry none.)


def _vec6(lo, hi):
    conv = lambda k, v, cur=None: tuple(_list(k, v, 6, lo, hi))  # noqa: E731
    return dict(parse=conv, dump=list)


DISTURBANCES_TABLE = Table("disturbances", [
    Key("drag", None, lambda k, v, cur: _bool(k, v), doc="Eq. 1 linear drag"),
    Key("drag_k", None, **_vec6(0.0, 1e3), doc="drag coefficients (roll, pitch, yaw, z, x, y), 1/s"),
    Key("ground_effect", None, lambda k, v, cur: _bool(k, v), doc="Eqs. 2-3 ground effect"),
    Key("ground_effect_rho", None, lambda k, v, cur: _number(k, v), doc="rho of Eq. 3"),
    Key("skid_height", None, lambda k, v, cur: _number(k, v), doc="rotor plane above the skids' bottom, m"),
    Key("wind", None, lambda k, v, cur: _bool(k, v), doc="Eq. 4 wind"),
    Key("wind_alpha", None, **_vec6(-1e3, 1e3), doc="constant part per channel"),
    Key("wind_beta", None, **_vec6(-1e3, 1e3), doc="sinusoid amplitude per channel"),
    Key("wind_frequency", None, lambda k, v, cur: _number(k, v), doc="n of Eq. 4, rad/s"),
    Key("wind_phase", None, **_vec6(-1e3, 1e3), doc="sinusoid phase per channel, rad"),
    Key("com_coupling", None, lambda k, v, cur: _bool(k, v), doc="Eq. 6 CoM coupling"),
    Key("ground_contact", None, lambda k, v, cur: _bool(k, v), doc="the skids stop at z = 0"),
])


def _disturbances_flat(d: Disturbances) -> dict:
    return {"drag": d.drag.enabled, "drag_k": d.drag.k, "ground_effect": d.ground_effect.enabled,
            "ground_effect_rho": d.ground_effect.rho, "skid_height": d.ground_effect.skid_height,
            "wind": d.wind.enabled, "wind_alpha": d.wind.alpha, "wind_beta": d.wind.beta,
            "wind_frequency": d.wind.frequency, "wind_phase": d.wind.phase,
            "com_coupling": d.com_coupling, "ground_contact": d.ground_contact}


def _disturbances_of(f: dict) -> Disturbances:
    return Disturbances(drag=Drag(f["drag"], f["drag_k"]),
                        ground_effect=GroundEffect(f["ground_effect"], f["ground_effect_rho"], f["skid_height"]),
                        wind=Wind(f["wind"], f["wind_alpha"], f["wind_beta"], f["wind_frequency"], f["wind_phase"]),
                        com_coupling=f["com_coupling"], ground_contact=f["ground_contact"])


INITIAL_TABLE = Table("initial", [Key(n, None, (lambda k, v, cur: _number(k, v, *INITIAL_LIMITS)),
                                      doc="initial state (SI: rad, rad/s, m, m/s)") for n in L.STATE_NAMES])

# section -> (table, object -> flat dict, flat dict -> object); vehicle and controller are read
# on their own (the geometry, the controller model).
_SECTIONS = {
    "disturbances": (DISTURBANCES_TABLE, _disturbances_flat, _disturbances_of),
    "reference": (REFERENCE_TABLE, asdict, lambda f: Reference(**f)),
    "initial": (INITIAL_TABLE, lambda x0: dict(zip(L.STATE_NAMES, x0)), lambda f: tuple(f[n] for n in L.STATE_NAMES)),
    "sensors": (SENSORS_TABLE, asdict, lambda f: Sensors(**f)),
    "simulation": (SIMULATION_TABLE, asdict, lambda f: Simulation(**f)),
    "plant": (PLANT_TABLE, asdict, lambda f: Plant(**f)),
    "actuators": (ACTUATORS_TABLE, asdict, lambda f: Actuators(**f)),
}


# --- parsing --------------------------------------------------------------------------------


_DERIVED_VEHICLE = ("mass", "z_G", "Ixx", "Iyy", "Izz")  # given by [vehicle.geometry] when it exists
_FREE_VEHICLE = tuple(k for k in Vehicle.LIMITS if k not in _DERIVED_VEHICLE)
_VEHICLE_KEYS = {f.name for f in fields(Vehicle)} | {"geometry"}
_GEOMETRY_KEYS = {f.name for f in fields(Geometry)}
_TOP_KEYS_ORDER = ("name", "description", "vehicle", "disturbances", "controller", "reference", "initial",
                   "sensors", "simulation", "plant", "actuators", "arm", "payload", "mission", "fault", "gust", "turbulence")
_TOP_KEYS = set(_TOP_KEYS_ORDER) | {"base"}  # base: the preset a file changes (Scenario.from_dict)


def _from_dict(data: dict, base: Scenario, folder=None) -> Scenario:
    _take("scenario", data, _TOP_KEYS)
    changes = {}
    for k in ("name", "description"):
        if k in data:
            if not isinstance(data[k], str):
                raise ScenarioError(f"{k} must be a string, got {show(data[k])}")
            changes[k] = data[k]

    if "vehicle" in data:
        vd = dict(_take("vehicle", data["vehicle"], _VEHICLE_KEYS))
        geo = vd.pop("geometry", None)
        vals = {k: _number(f"vehicle.{k}", v, *Vehicle.LIMITS[k]) for k, v in vd.items()}
        geometry = base.geometry
        clash = [k for k in _DERIVED_VEHICLE if k in vd]
        if clash and (geo is not None or geometry is not None):
            raise ScenarioError(
                f"vehicle.{clash[0]} cannot be set on a vehicle given by [vehicle.geometry]: the geometry "
                f"determines mass, z_G and the inertias (Eqs. 5, 7-10); change vehicle.geometry.* instead "
                f"(m_q, m_r, d1, ...)")
        if geo is not None:
            _take("vehicle.geometry", geo, _GEOMETRY_KEYS)
            geometry = replace(base.geometry or Geometry(), **{
                k: _number(f"vehicle.geometry.{k}", v, *Geometry.LIMITS[k]) for k, v in geo.items()})
        vehicle = replace(base.vehicle, **vals)
        if geometry is not None:
            vehicle = Vehicle.from_geometry(geometry, **{k: getattr(vehicle, k) for k in _FREE_VEHICLE})
        changes["vehicle"], changes["geometry"] = vehicle, geometry

    if "disturbances" in data:
        table, flat, build = _SECTIONS["disturbances"]
        changes["disturbances"] = build(table.parse(data["disturbances"], flat(base.disturbances)))

    if "controller" in data:
        b = base.controller
        cd = data["controller"]
        if not isinstance(cd, dict):
            raise ScenarioError(f"[controller] must be a table, got {show(cd)}")
        cd = dict(cd)
        md = cd.pop("model", None)
        plugin = cd.pop("plugin", None)
        if plugin is not None:
            if not isinstance(plugin, str) or not plugin:
                raise ScenarioError(f"controller.plugin must be the path of a Python file, got {show(plugin)}")
            path = Path(plugin).expanduser()
            path = path if path.is_absolute() else Path(folder or ".") / path
            mod = controllers.load_plugin(path, given=plugin)
            if cd.setdefault("kind", mod.NAME) != mod.NAME:
                raise ScenarioError(f"controller.plugin = {plugin!r} defines kind {mod.NAME!r}, but controller.kind = "
                                    f"{show(cd['kind'])}: set controller.kind = {mod.NAME!r}")
        kind = _kind("controller.kind", cd.get("kind", b.kind))
        table = controller_table(kind)
        for k in cd:
            if k not in table.by_name:
                e = _foreign(k, kind)
                if e is not None:
                    raise e
        _take("controller", cd, set(table.by_name) | {"model", "plugin"})
        # The base's values of the keys this kind has; the others (a kind changed) start at their defaults.
        values = table.parse(cd, {**table.defaults(), **{k: v for k, v in _controller_values(b).items()
                                                         if k in table.by_name}})
        model = b.model
        if md is not None:
            vehicle = changes.get("vehicle", base.vehicle)
            model = (model or ControllerModel.of(vehicle, changes.get("disturbances", base.disturbances))).updated(md)
        changes["controller"] = Controller(**values, model=model)

    for name in ("reference", "initial", "sensors", "simulation", "plant", "actuators"):
        if name in data:
            table, flat, build = _SECTIONS[name]
            changes[name] = build(table.parse(data[name], flat(getattr(base, name))))

    if "arm" in data:
        changes["arm"] = arm_.Arm(**arm_.ARM_TABLE.parse(data["arm"], asdict(base.arm or arm_.Arm())))
    if "payload" in data:
        changes["payloads"] = arm_.parse_payloads(data["payload"])
    if "mission" in data:
        changes["mission"] = missions.Mission(**missions.MISSION_TABLE.parse(
            data["mission"], asdict(base.mission or missions.Mission())))
    if "fault" in data:
        changes["faults"] = faults_.parse_faults(data["fault"])
    if "gust" in data:
        changes["gusts"] = wind_.parse_gusts(data["gust"])
    if "turbulence" in data:
        changes["turbulence"] = wind_.Turbulence(**wind_.TURBULENCE_TABLE.parse(
            data["turbulence"], asdict(base.turbulence or wind_.Turbulence())))

    return replace(base, **changes)


def paper() -> Scenario:
    """The paper's Section V experiment."""
    return Scenario()


def fig5() -> Scenario:
    """Fig. 5: no controller, constant thrust 5 % below hover, released at 1 m: the ground cushion bounces it."""
    s = Scenario()
    return s.updated({
        "name": "fig5",
        "description": "No controller: constant U1 = 0.95 m g released at z = 1 m; the ground effect bounces the vehicle",
        "controller": {"kind": "off", "open_loop_U": [0.95 * s.vehicle.mass * s.vehicle.g, 0.0, 0.0, 0.0]},
        "disturbances": {"wind": False, "com_coupling": False},
        "initial": {"z": 1.0},
    })


def _shipped(name: str) -> Scenario:
    path = Path(__file__).resolve().parent / "data" / f"{name}.toml"
    return Scenario.from_toml(path.read_text(encoding="utf-8"), name)


def pick_and_place() -> Scenario:
    """Take off, extend the arm, grasp 0.4 kg, carry it, release it, retract, land
    (``examples/pick_and_place.toml``, shipped as package data)."""
    return _shipped("pick_and_place")


def revolute_arm_grasp() -> Scenario:
    """Hover at 2 m in the paper's wind on the rigid plant; a two-joint revolute arm grasps 0.3 kg
    below the frame and swings it to the side (``examples/revolute_arm_grasp.toml``)."""
    return _shipped("revolute_arm_grasp")


def mission_square() -> Scenario:
    """Take off, a 4 m square at 3 m with yaw turns, land (``examples/mission_square.toml``)."""
    return _shipped("mission_square")


def paper_corrected() -> Scenario:
    """The paper's experiment with Jr = 6e-5 and rotor constants from a named 15-inch propeller
    (``examples/paper-corrected.toml``; docs/fidelity.md)."""
    return _shipped("paper-corrected")


PRESETS = {"paper": paper, "paper-corrected": paper_corrected, "fig5": fig5, "pick_and_place": pick_and_place,
           "mission_square": mission_square, "revolute_arm_grasp": revolute_arm_grasp}
