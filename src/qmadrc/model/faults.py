"""Faults: ``[[fault]]`` tables, usable in any run (a campaign draws them like any key).

- ``rotor_efficiency``: rotor ``rotor`` (1-4, Eq. 13's numbering) delivers ``efficiency`` of its
  thrust and of its drag torque from ``start`` to ``end`` (a damaged or loose propeller). Its
  speed is what the mixer commanded, so the gyroscopic term is unchanged. The controller is
  not told: its observers see the applied inputs it believes in, and the lost thrust becomes
  part of the total disturbance.
- ``sensor_freeze``: the measured ``channel`` (roll, pitch, yaw, altitude) holds the last value
  read before ``start`` until ``end`` (a stuck sensor the controller trusts).
- ``sensor_dropout``: the measurement is missing from ``start`` to ``end``; the observer runs on
  its own prediction (no correction), and every controller reads that prediction instead.

``end`` may be left out: the fault lasts to the end of the run. The rates (gyros and the
vertical speed) are not affected.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict

import numpy as np
from numba import njit

from ..blocks import _layout as L
from ..blocks.channels import NAMES as CHANNELS
from ..errors import InertSetting, ScenarioError, ScenarioWarning, show
from ..config.fields import Key, Table, choice, number, optional, section_class
from .plant import forward

NSF = 8  # sensor faults a scenario may have (rows of the sensor block's fault table)

KINDS = ("rotor_efficiency", "sensor_freeze", "sensor_dropout")
SENSOR_CODE = {"sensor_freeze": 1, "sensor_dropout": 2}
_TIME = dict(lo=0.0, hi=1e6)
_ROTOR_ONLY = ("rotor", "efficiency")
_SENSOR_ONLY = ("channel",)


FAULT_TABLE = Table("fault", [
    Key("kind", None, lambda k, v, cur: choice(k, v, KINDS), check=optional(lambda k, v: choice(k, v, KINDS)),
        doc="rotor_efficiency, sensor_freeze or sensor_dropout"),
    Key("rotor", None, lambda k, v, cur: number(k, v, 1, 4, integer=True),
        check=optional(lambda k, v: number(k, v, 1, 4, integer=True)), doc="rotor 1-4 (rotor_efficiency)"),
    Key("efficiency", None, lambda k, v, cur: number(k, v, 0.0, 1.0),
        check=optional(lambda k, v: number(k, v, 0.0, 1.0)),
        doc="fraction of its thrust and drag torque the rotor delivers, 0-1 (rotor_efficiency)"),
    Key("channel", None, lambda k, v, cur: choice(k, v, CHANNELS), check=optional(lambda k, v: choice(k, v, CHANNELS)),
        doc="measured channel: roll, pitch, yaw or altitude (sensor faults)"),
    Key("start", None, lambda k, v, cur: number(k, v, **_TIME), check=optional(lambda k, v: number(k, v, **_TIME)),
        doc="s"),
    Key("end", None, lambda k, v, cur: number(k, v, **_TIME), check=optional(lambda k, v: number(k, v, **_TIME)),
        doc="s (default: to the end of the run)"),
])
Fault = section_class("Fault", FAULT_TABLE, __name__, "One fault: its kind, what it hits, and its window.")


def validate(f, key: str) -> None:
    """Refuse a fault whose keys do not fit its kind (each key alone is already in range).

    Parameters
    ----------
    f : Fault
        The fault.
    key : str
        Its name in the messages (``fault[2]``).

    Raises
    ------
    qmadrc.errors.ScenarioError
        If ``kind`` or ``start`` is missing, ``end`` is not after ``start``, or a key the kind
        needs is missing or one it does not take is given.
    """
    if f.kind is None:
        raise ScenarioError(f"{key}.kind is required: one of {list(KINDS)}")
    if f.start is None:
        raise ScenarioError(f"{key}.start is required (s)")
    if f.end is not None and f.end <= f.start:
        raise ScenarioError(f"{key}.end = {f.end:g} s must come after {key}.start = {f.start:g} s")
    need, other = (_ROTOR_ONLY, _SENSOR_ONLY) if f.kind == "rotor_efficiency" else (_SENSOR_ONLY, _ROTOR_ONLY)
    for k in need:
        if getattr(f, k) is None:
            raise ScenarioError(f"{key}.{k} is required for kind = {f.kind!r}")
    for k in other:
        if getattr(f, k) is not None:
            raise ScenarioError(f"{key}.{k} does not apply to kind = {f.kind!r}")


def parse_faults(data) -> tuple:
    """``[[fault]]`` tables -> a tuple of Fault (replaces the current ones).

    Parameters
    ----------
    data : list of dict
        The TOML array of tables.

    Returns
    -------
    tuple of Fault

    Raises
    ------
    qmadrc.errors.ScenarioError
        For a value that is not an array of tables, an invalid fault (named ``fault[i].key``),
        or a set of faults :func:`check_all` refuses.
    """
    if not isinstance(data, list):
        raise ScenarioError(f"fault must be an array of tables ([[fault]] in TOML), got {show(data)}")
    out = []
    for i, d in enumerate(data):
        values = Table(f"fault[{i}]", FAULT_TABLE.keys).parse(d, FAULT_TABLE.defaults())
        f = Fault(**values)
        validate(f, f"fault[{i}]")
        out.append(f)
    check_all(out)
    return tuple(out)


def check_all(faults) -> None:
    """One fault per rotor, at most NSF sensor faults.

    Parameters
    ----------
    faults : sequence of Fault
        Every fault of a scenario, each also checked by :func:`validate`.

    Raises
    ------
    qmadrc.errors.ScenarioError
    """
    seen = {}
    for i, f in enumerate(faults):
        validate(f, f"fault[{i}]")
        if f.kind == "rotor_efficiency":
            if f.rotor in seen:
                raise ScenarioError(f"fault[{i}].rotor = {f.rotor}: rotor {f.rotor} already has a fault "
                                    f"(fault[{seen[f.rotor]}]); give one fault per rotor")
            seen[f.rotor] = i
    n = sum(f.kind != "rotor_efficiency" for f in faults)
    if n > NSF:
        raise ScenarioError(f"fault: {n} sensor faults given, at most {NSF}")


def check(scenario) -> None:
    """Warn (:class:`~qmadrc.errors.ScenarioWarning`) of a fault that starts at or after the end of
    the run: it is valid, and does nothing.

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario
        The scenario whose ``faults`` and ``simulation.duration`` are compared.
    """
    T = scenario.simulation.duration
    for i, f in enumerate(scenario.faults):
        if f.start >= T:
            what = f"rotor {f.rotor}" if f.kind == "rotor_efficiency" else f"the {f.channel} sensor"
            warnings.warn(InertSetting(f"fault[{i}].start = {f.start:g} s is at or after the end of the run "
                                       f"(simulation.duration = {T:g} s): the {f.kind} fault of {what} never acts",
                                       f"fault[{i}]"), stacklevel=3)


def dump_faults(faults) -> list:
    """The ``[[fault]]`` tables of ``faults`` (keys left unset are left out).

    Parameters
    ----------
    faults : sequence of Fault

    Returns
    -------
    list of dict
    """
    return [FAULT_TABLE.dump(asdict(f)) for f in faults]


def pack_plant(P: np.ndarray, faults) -> None:
    """Rotor faults into ``P`` (efficiency and window per rotor).

    Parameters
    ----------
    P : numpy.ndarray
        The plant vector, written in place: ``ROTOR_EFF``, ``ROTOR_T0``, ``ROTOR_T1`` (s; inf
        for a fault without ``end``) of each faulty rotor, and ``FAULT_ON``.
    faults : sequence of Fault
        The scenario's faults (the sensor faults are skipped).
    """
    for f in faults:
        if f.kind == "rotor_efficiency":
            i = f.rotor - 1
            P[L.ROTOR_EFF + i] = f.efficiency
            P[L.ROTOR_T0 + i] = f.start
            P[L.ROTOR_T1 + i] = math.inf if f.end is None else f.end
            P[L.FAULT_ON] = 1.0


def sensor_rows(faults) -> list:
    """The sensor faults as the sensor block's rows: (channel index, 1 freeze / 2 dropout, start, end).

    Parameters
    ----------
    faults : sequence of Fault
        The scenario's faults (the rotor faults are skipped).

    Returns
    -------
    list of tuple
        One ``(int, int, float, float)`` per sensor fault; times in s, ``end`` inf if not given.
    """
    return [(CHANNELS.index(f.channel), SENSOR_CODE[f.kind], f.start, math.inf if f.end is None else f.end)
            for f in faults if f.kind != "rotor_efficiency"]


# --- compiled ----------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def efficiencies(t, P, e):
    """Each rotor's efficiency at t into ``e`` (4); whether any is below 1 (a fault acting).

    Parameters
    ----------
    t : float
        Time, s.
    P : numpy.ndarray
        The plant vector (the ``ROTOR_*`` slots are read).
    e : numpy.ndarray
        (4,) written: the efficiencies (1 for a healthy rotor).

    Returns
    -------
    bool
    """
    hit = False
    for i in range(4):
        e[i] = 1.0
        if P[L.ROTOR_T0 + i] <= t < P[L.ROTOR_T1 + i] and P[L.ROTOR_EFF + i] != 1.0:
            e[i] = P[L.ROTOR_EFF + i]
            hit = True
    return hit


@njit(cache=True, error_model="numpy")
def rotor_inputs(t, omega, P, U):
    """Eq. 13 with each rotor's efficiency at t: the inputs the rotors really produce (``U`` is
    left as the mixer gave it while every rotor is healthy).

    Parameters
    ----------
    t : float
        Time, s.
    omega : numpy.ndarray
        The four rotor speeds the mixer commanded, rad/s.
    P : numpy.ndarray
        The plant vector (``KF``, ``KM`` and the ``ROTOR_*`` slots are read).
    U : numpy.ndarray
        The inputs (U1 N, U2..U4 N m), overwritten in place when a rotor is faulty.
    """
    e = np.ones(4)
    if not efficiencies(t, P, e):
        return
    forward(P[L.KF], P[L.KM], e[0] * omega[0] * omega[0], e[1] * omega[1] * omega[1], e[2] * omega[2] * omega[2],
            e[3] * omega[3] * omega[3], U)


@njit(cache=True, error_model="numpy")
def sensors(t, sens, y, last, xh):
    """Apply the sensor faults of the sensor block ``sens`` at t to the measurements ``y`` (4) in place.

    ``last`` holds each channel's last healthy reading (updated here); a frozen channel reads
    it, a dropped one reads the observer's prediction ``xh[ch, 0]`` (so the correction is zero).

    Parameters
    ----------
    t : float
        Time, s.
    sens : qmadrc.sensors.SensorBlock
        The sensor block; its ``faults`` rows (:func:`sensor_rows`) and ``nfault`` are read.
    y : numpy.ndarray
        The measurements of roll, pitch, yaw (rad) and altitude (m), changed in place.
    last : numpy.ndarray
        (4,) each channel's last healthy reading, updated in place.
    xh : numpy.ndarray
        (4, 3) the observers' states; column 0 is each channel's estimated output.
    """
    hit = np.zeros(4, dtype=np.bool_)
    F = sens.faults
    for j in range(sens.nfault):
        if F[j, 2] <= t < F[j, 3]:
            ch = int(F[j, 0])
            hit[ch] = True
            y[ch] = last[ch] if F[j, 1] == 1.0 else xh[ch, 0]
    for ch in range(4):
        if not hit[ch]:
            last[ch] = y[ch]
