"""The sensor block: everything a controller may read, measured.

Role: the one place where the true state becomes measurements. Each period the loop measures
the twelve state quantities (attitude, its rates as a gyro reads them, altitude and vertical
speed, horizontal position and velocity), and controllers, the observer and the position loop
read only these (:class:`SensorBlock`'s output ``ym``), never the true state.

Per quantity, in this order (each zero, i.e. off, by default, so a scenario without ``[sensors]``
is measured exactly):

1. white noise of standard deviation ``noise_<name>``: the four controlled outputs (phi, theta,
   psi, z) from the run's stream of ``seed`` (the draws of earlier releases, bit for bit), the
   others from a second stream of the same seed;
2. a constant ``bias.<name>``;
3. sampling at ``sample_hz.<name>`` (a divisor of the control rate; 0: every control period),
   the value held in between;
4. a transport ``delay.<name>`` (s, a whole number of control periods, at most
   :data:`MAX_DELAY_PERIODS`);
5. the sensor faults of ``[[fault]]`` (freeze, dropout) on phi, theta, psi and z
   (:mod:`qmadrc.faults`).

Rates are the Euler-angle rates of the state (the quantities Eq. 11 integrates), as the paper's
controllers use them; a body-rate gyro reads the same to first order in the tilt.
``log = true`` logs the twelve measurements beside the true state (columns ``<name>_meas``), and
the references' slopes before them (``engine.rate_columns``): what a controller reads, for a replay.

Reads: the scenario's ``[sensors]`` and ``[[fault]]`` tables. Writes: :class:`SensorBlock`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from . import _layout as L
from .channels import MEASURED_COLUMNS, STATE
from ..errors import ScenarioError, show
from ..model.faults import NSF, sensor_rows
from ..config.fields import Key, Table, flag, number, per_channel

SIGNALS = L.STATE_NAMES  # phi, dphi, theta, dtheta, psi, dpsi, z, dz, x, dx, y, dy
NSIG = len(SIGNALS)
CHANNEL_SIGNALS = tuple(SIGNALS[i] for i in STATE)  # phi, theta, psi, z: the controlled outputs
# The others, in state order: their noise comes from the second stream.
OTHER = tuple(i for i in range(NSIG) if i not in STATE)
NOISE_LIMITS = (0.0, 1e3, False)
BIAS_LIMITS = (-1e3, 1e3, False)
SEED_LIMITS = (0, 2**63 - 1)
MAX_DELAY_PERIODS = 10_000
# A second, independent noise stream for the quantities beyond the four controlled outputs (so
# that their noise leaves the first stream's draws, and today's results, untouched).
STREAM2 = 0x2545F4914F6CDD1D
UNITS = {"phi": "rad", "theta": "rad", "psi": "rad", "dphi": "rad/s", "dtheta": "rad/s", "dpsi": "rad/s",
         "z": "m", "x": "m", "y": "m", "dz": "m/s", "dx": "m/s", "dy": "m/s"}


class SensorBlock(NamedTuple):
    """The sensor block as the compiled loop reads it (one per run; stacked field by field in a batch).

    Parameters
    ----------
    noise : ndarray, shape (12,)
        Noise standard deviation per quantity (state order), rad, rad/s, m or m/s.
    bias : ndarray, shape (12,)
        Constant bias per quantity, same units.
    hold : ndarray of int64, shape (12,)
        Control periods between samples (1: every period).
    delay : ndarray of int64, shape (12,)
        Transport delay in control periods.
    faults : ndarray, shape (NSF, 4)
        Sensor faults: (channel index, 1 freeze / 2 dropout, start s, end s) per row.
    nfault : int
        Rows of ``faults`` in use.
    seed : int
        The noise streams' seed.
    log : bool
        Log the measurements (columns ``<name>_meas``).
    """

    noise: np.ndarray
    bias: np.ndarray
    hold: np.ndarray
    delay: np.ndarray
    faults: np.ndarray
    nfault: int
    seed: int
    log: bool

    @property
    def shaped(self) -> bool:
        """Whether any quantity has more than the four outputs' noise (bias, noise on another
        quantity, sampling, delay): the loop then runs :func:`shape`."""
        return bool(np.any(self.bias != 0.0) or np.any(self.noise[list(OTHER)] != 0.0)
                    or np.any(self.hold != 1) or np.any(self.delay != 0))

    @property
    def buffer(self) -> int:
        """Columns of the delay line a run needs (the largest delay, plus one)."""
        return int(self.delay.max()) + 1


def _per_signal(what, lo, hi, unit_word, example):
    def conv(key, v, cur=None):
        if not isinstance(v, dict):
            raise ScenarioError(f"{key} must be a table of quantities ({', '.join(SIGNALS)}), got {show(v)}; "
                                f"e.g. {key} = {{ phi = 0.01 }}")
        base = dict(cur) if isinstance(cur, dict) else {}
        return {**base, **per_channel(key, v, lambda k, x: number(k, x, lo, hi), names=SIGNALS, what="quantities")}

    def check(key, v):  # None (nothing set) or the quantities set, in state order
        if v is None:
            return None
        out = conv(key, v)
        return {k: out[k] for k in SIGNALS if k in out and out[k] != 0.0} or None

    def parse(key, v, cur):
        return check(key, conv(key, v, cur))

    return Key(what, None, parse, check=check, dump=dict, doc=unit_word, example=example)


def _noise_key(name):
    def conv(k, v, cur=None):
        return number(k, v, lo=NOISE_LIMITS[0], hi=NOISE_LIMITS[1])

    return Key(f"noise_{name}", 0, conv, check=conv,
               doc=f"standard deviation of the white noise on the measured {name} ({UNITS[name]})")


def _seed(k, v, cur=None):
    return number(k, v, lo=SEED_LIMITS[0], hi=SEED_LIMITS[1], integer=True)


# Today's keys first (their order in `scenario show`), then the rest of the sensor model.
SENSORS_TABLE = Table("sensors", [_noise_key(s) for s in CHANNEL_SIGNALS] + [
    Key("seed", 0, _seed, check=_seed, doc="noise seed (each run's stream is its own)")] + [
    _noise_key(s) for s in SIGNALS if s not in CHANNEL_SIGNALS] + [
    _per_signal("bias", *BIAS_LIMITS[:2], "constant bias per quantity (rad, rad/s, m, m/s)", {"dphi": 0.01}),
    _per_signal("sample_hz", 0.0, 1e6, "sampling rate per quantity, Hz, a divisor of controller.rate_hz "
                                       "(0 or absent: every control period); the value is held in between", {"x": 50.0}),
    _per_signal("delay", 0.0, 10.0, "transport delay per quantity, s, a whole number of control periods",
                {"z": 0.005}),
    Key("log", False, lambda k, v, cur: flag(k, v), check=flag,
        doc="log what the controller reads: the twelve measurements beside the true state (columns "
            "<name>_meas) and the references' slopes (d<symbol>_ref; vx_ref, vy_ref with a mission)"),
])


def columns(on: bool) -> tuple:
    """The logged measurement columns.

    Parameters
    ----------
    on : bool
        ``[sensors] log``: without it, none.

    Returns
    -------
    tuple of str
    """
    return MEASURED_COLUMNS if on else ()


def _periods(key, value_s_or_hz, rate_hz, kind):
    if kind == "hold":
        if value_s_or_hz == 0.0:
            return 1
        n = rate_hz / value_s_or_hz
        what = f"{key} = {value_s_or_hz:g} Hz"
        allowed = f"a divisor of controller.rate_hz = {rate_hz:g} Hz ({rate_hz:g}, {rate_hz / 2:g}, {rate_hz / 3:.6g}, ...)"
    else:
        n = value_s_or_hz * rate_hz
        what = f"{key} = {value_s_or_hz:g} s"
        allowed = (f"a whole number of control periods (1 / controller.rate_hz = {1.0 / rate_hz:g} s), at most "
                   f"{MAX_DELAY_PERIODS} of them")
    k = round(n)
    if abs(n - k) > 1e-9 * max(1.0, abs(n)) or (kind == "hold" and k < 1) or k > MAX_DELAY_PERIODS:
        raise ScenarioError(f"{what} must be {allowed}")
    return int(k)


def pack(sensors, faults, rate_hz: float) -> SensorBlock:
    """The sensor block of a scenario's ``[sensors]`` section and its sensor faults.

    Parameters
    ----------
    sensors : qmadrc.scenario.Sensors
        The ``[sensors]`` section.
    faults : tuple of qmadrc.faults.Fault
        The scenario's faults (the rotor faults are skipped: they belong to the plant block).
    rate_hz : float
        The control rate, Hz (sampling and delays are whole numbers of its periods).

    Returns
    -------
    SensorBlock
    """
    noise = np.array([float(getattr(sensors, f"noise_{s}")) for s in SIGNALS])
    bias_, hz, dl = sensors.bias or {}, sensors.sample_hz or {}, sensors.delay or {}
    bias = np.array([float(bias_.get(s, 0.0)) for s in SIGNALS])
    hold = np.array([_periods(f"sensors.sample_hz.{s}", float(hz.get(s, 0.0)), rate_hz, "hold")
                     for s in SIGNALS], dtype=np.int64)
    delay = np.array([_periods(f"sensors.delay.{s}", float(dl.get(s, 0.0)), rate_hz, "delay")
                      for s in SIGNALS], dtype=np.int64)
    rows = sensor_rows(faults)
    F = np.zeros((NSF, 4))
    for j, r in enumerate(rows):
        F[j] = r
    return SensorBlock(noise, bias, hold, delay, F, np.int64(len(rows)), np.int64(sensors.seed), bool(sensors.log))


def describe(block: SensorBlock) -> str:
    """One line naming what the sensors do beyond exact measurement.

    Parameters
    ----------
    block : SensorBlock
        A packed sensor block.

    Returns
    -------
    str
        "exact" when nothing is on.
    """
    parts = []
    for i, s in enumerate(SIGNALS):
        bits = []
        if block.noise[i]:
            bits.append(f"noise {block.noise[i]:g}")
        if block.bias[i]:
            bits.append(f"bias {block.bias[i]:g}")
        if block.hold[i] != 1:
            bits.append(f"held {block.hold[i]} periods")
        if block.delay[i]:
            bits.append(f"delayed {block.delay[i]} periods")
        if bits:
            parts.append(f"{s}: {', '.join(bits)}")
    if block.nfault:
        parts.append(f"{int(block.nfault)} sensor fault(s)")
    return "; ".join(parts) if parts else "exact"


# --- compiled ----------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def shape(k, x, y, sens, draw, held, buf, ym):
    """The measurements of control period ``k``, after noise, bias, sampling and delay.

    Parameters
    ----------
    k : int
        The control period.
    x : ndarray, shape (12,)
        The true state.
    y : ndarray, shape (4,)
        The four outputs (phi, theta, psi, z) with their noise already added; overwritten with
        their measured values.
    sens : SensorBlock
        The sensor settings.
    draw : ndarray, shape (12,)
        Standard normals for the other quantities' noise (zero at the four outputs).
    held : ndarray, shape (12,)
        Each quantity's last sample (kept between periods).
    buf : ndarray, shape (12, buffer)
        Each quantity's delay line (kept between periods).
    ym : ndarray, shape (12,)
        Out: the measurements, in state order.
    """
    D = buf.shape[1]
    for i in range(12):
        v = x[i]
        for ch in range(4):
            if STATE[ch] == i:
                v = y[ch]
        v += sens.noise[i] * draw[i] + sens.bias[i]
        h = sens.hold[i]
        if h > 1:
            if k % h == 0:
                held[i] = v
            else:
                v = held[i]
        d = sens.delay[i]
        if d > 0:
            buf[i, k % D] = v
            v = buf[i, (k - d) % D] if k >= d else buf[i, 0]
        ym[i] = v
    for ch in range(4):
        y[ch] = ym[STATE[ch]]
