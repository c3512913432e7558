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

Before these, an optional inertial unit (:func:`imu`, off by default) replaces the true values the
steps above start from: a gyro (``gyro_noise_density`` N, white, and ``gyro_bias_walk`` K, a
random-walk bias, the IEEE/Allan parameters) on the three rates, and with ``attitude =
"complementary"`` a complementary filter (crossover ``attitude_crossover_hz``) on that gyro and an
accelerometer (``accel_noise_density``) for phi and theta; its noise comes from a third stream of
the seed. ``position_rate_hz`` and ``position_delay`` are the sampling and delay of x, y, dx, dy
together (a GPS-like position sensor). docs/model.md section 9a has the equations.

Rates are the Euler-angle rates of the state (the quantities Eq. 11 integrates), as the paper's
controllers use them; a body-rate gyro reads the same to first order in the tilt.
``log = true`` logs the twelve measurements beside the true state (columns ``<name>_meas``), and
the references' slopes before them (``engine.rate_columns``): what a controller reads, for a replay.

Reads: the scenario's ``[sensors]`` and ``[[fault]]`` tables. Writes: :class:`SensorBlock`.
"""

from __future__ import annotations

import math
import warnings
from typing import NamedTuple

import numpy as np
from numba import njit

from . import _layout as L
from .channels import MEASURED_COLUMNS, STATE
from .streams import normals
from ..errors import InertSetting, ScenarioError, show
from ..model.faults import NSF, sensor_rows
from ..config.fields import Key, Table, choice_key, flag, number, number_key, per_channel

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
# A third stream, for the inertial unit's noise (gyro, bias walk, accelerometer): switching it on
# leaves the other two streams' draws, and so every other measurement, as they were.
STREAM3 = 0x9FB21C651E98DF25
ATTITUDE = ("ideal", "complementary")
# The inertial unit's slots in SensorBlock.imu, declared once (index constants I_ON, ... and NIMU
# follow from the order): the settings as given (describe) and as the loop uses them.
IMU_SLOTS: tuple = (
    L.Slot("ON", type="switch", doc="the inertial unit replaces the true rates (and attitude)"),
    L.Slot("GYRO_N", unit="rad/s/sqrt(Hz)", doc="gyro white-noise density N, as given"),
    L.Slot("GYRO_K", unit="rad/s^2/sqrt(Hz)", doc="gyro bias random walk K, as given"),
    L.Slot("ATT", type="switch", doc="1: phi and theta from the complementary filter"),
    L.Slot("FC", unit="Hz", doc="the filter's crossover"),
    L.Slot("ACC_N", unit="m/s^2/sqrt(Hz)", doc="accelerometer white-noise density, as given"),
    L.Slot("GYRO_SD", unit="rad/s", doc="the gyro's white noise per sample, N sqrt(rate)"),
    L.Slot("WALK_SD", unit="rad/s", doc="the bias walk's increment per period, K sqrt(Tc)"),
    L.Slot("ACC_SD", unit="m/s^2", doc="the accelerometer's noise per sample"),
    L.Slot("ALPHA", doc="the filter's weight of the integrated gyro, tau / (tau + Tc)"),
    L.Slot("TC", unit="s", doc="the control period"),
    L.Slot("POS_HZ", unit="Hz", doc="the position sensor's rate, as given"),
    L.Slot("POS_DELAY", unit="s", doc="the position sensor's latency, as given"),
)
globals().update({f"I_{name}": i for name, i in L.indices(IMU_SLOTS).items()})  # I_ON = 0, ..., I_SIZE
NIMU = I_SIZE  # noqa: F821
# Its state in the loop's scratch (engine.Scratch.imu): the gyro's bias walk (3), the attitude
# estimate (phi, theta), then room for one period's standard normals (9, drawn in pairs: 10).
S_BIAS, S_PHI, S_THETA, S_DRAW = 0, 3, 4, 5
NIMU_STATE = S_DRAW + 10
POSITION = ("x", "dx", "y", "dy")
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
    imu : ndarray, shape (NIMU,)
        The inertial unit (gyro, attitude filter) and the position sensor's settings, at the
        ``I_*`` slots; all zero: off.
    """

    noise: np.ndarray
    bias: np.ndarray
    hold: np.ndarray
    delay: np.ndarray
    faults: np.ndarray
    nfault: int
    seed: int
    log: bool
    imu: np.ndarray

    @property
    def shaped(self) -> bool:
        """Whether any quantity has more than the four outputs' noise (bias, noise on another
        quantity, sampling, delay, the inertial unit): the loop then runs :func:`shape`."""
        return bool(np.any(self.bias != 0.0) or np.any(self.noise[list(OTHER)] != 0.0)
                    or np.any(self.hold != 1) or np.any(self.delay != 0) or self.imu[I_ON] != 0.0)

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
    # The inertial unit and the position sensor (docs/model.md section 9a).
    number_key("gyro_noise_density", 0.0, lo=0.0, hi=1.0,
               doc="gyro angle random walk N on dphi, dtheta, dpsi, rad/s/sqrt(Hz) (white; per sample std "
                   "N sqrt(controller.rate_hz)); 0: off"),
    number_key("gyro_bias_walk", 0.0, lo=0.0, hi=1.0,
               doc="gyro rate random walk K, rad/s^2/sqrt(Hz) = rad/s/sqrt(s) (the bias a random walk); 0: off"),
    choice_key("attitude", "ideal", ATTITUDE,
               doc="phi and theta measured: ideal (the true attitude, with today's noise and delay keys) or "
                   "complementary (a complementary filter on the gyro and the accelerometer)"),
    number_key("attitude_crossover_hz", 0.03, lo=0.0, lo_open=True, hi=100.0,
               doc="the complementary filter's crossover, Hz (below half of controller.rate_hz)"),
    number_key("accel_noise_density", 0.0, lo=0.0, hi=10.0,
               doc="accelerometer white noise, m/s^2/sqrt(Hz), per body axis (attitude = complementary)"),
    number_key("position_rate_hz", 0.0, lo=0.0, hi=1e6,
               doc="position sensor's rate (x, y, dx, dy), Hz, a divisor of controller.rate_hz (0: every "
                   "control period); not with sample_hz of these"),
    number_key("position_delay", 0.0, lo=0.0, hi=10.0,
               doc="position sensor's latency (x, y, dx, dy), s, a whole number of control periods; not with "
                   "delay of these"),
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
    bias_, hz, dl = sensors.bias or {}, dict(sensors.sample_hz or {}), dict(sensors.delay or {})
    hz_key = {s: f"sensors.sample_hz.{s}" for s in SIGNALS}
    dl_key = {s: f"sensors.delay.{s}" for s in SIGNALS}
    # The position sensor is the sampling and the delay of x, dx, y, dy together.
    for key, value, table, keys, what in (("position_rate_hz", sensors.position_rate_hz, hz, hz_key, "sample_hz"),
                                          ("position_delay", sensors.position_delay, dl, dl_key, "delay")):
        if value:
            both = [s for s in POSITION if table.get(s)]
            if both:
                raise ScenarioError(f"sensors.{key} and sensors.{what}.{both[0]} both set; give one (sensors.{key} "
                                    f"is the {what} of x, dx, y and dy together)")
            for s in POSITION:
                table[s], keys[s] = value, f"sensors.{key}"
    bias = np.array([float(bias_.get(s, 0.0)) for s in SIGNALS])
    hold = np.array([_periods(hz_key[s], float(hz.get(s, 0.0)), rate_hz, "hold")
                     for s in SIGNALS], dtype=np.int64)
    delay = np.array([_periods(dl_key[s], float(dl.get(s, 0.0)), rate_hz, "delay")
                      for s in SIGNALS], dtype=np.int64)
    rows = sensor_rows(faults)
    F = np.zeros((NSF, 4))
    for j, r in enumerate(rows):
        F[j] = r
    return SensorBlock(noise, bias, hold, delay, F, np.int64(len(rows)), np.int64(sensors.seed), bool(sensors.log),
                       imu_settings(sensors, rate_hz))


def imu_settings(sensors, rate_hz: float) -> np.ndarray:
    """The inertial unit's and the position sensor's slots of :attr:`SensorBlock.imu`.

    Parameters
    ----------
    sensors : qmadrc.scenario.Sensors
        The ``[sensors]`` section.
    rate_hz : float
        The control rate, Hz: the IMU samples once per control period.

    Returns
    -------
    ndarray, shape (NIMU,)

    Raises
    ------
    qmadrc.errors.ScenarioError
        If the filter's crossover is not below half the control rate.
    """
    v = np.zeros(NIMU)
    Tc = 1.0 / rate_hz
    comp = sensors.attitude == "complementary"
    if not comp:  # the filter's own keys, set for a filter that is not there
        defaults = SENSORS_TABLE.defaults()
        for key in ("attitude_crossover_hz", "accel_noise_density"):
            value = getattr(sensors, key)
            if value != defaults[key]:
                warnings.warn(InertSetting(f"sensors.{key} = {value:g} has no effect with sensors.attitude = "
                                           f"{sensors.attitude!r} (it is the complementary filter's: set "
                                           f"sensors.attitude = \"complementary\")", f"sensors.{key}"), stacklevel=4)
    fc = float(sensors.attitude_crossover_hz)
    if comp and not fc < 0.5 * rate_hz:
        raise ScenarioError(f"sensors.attitude_crossover_hz = {fc:g} Hz must be below half of controller.rate_hz "
                            f"(< {0.5 * rate_hz:g} Hz)")
    v[I_GYRO_N], v[I_GYRO_K], v[I_ACC_N] = sensors.gyro_noise_density, sensors.gyro_bias_walk, sensors.accel_noise_density
    v[I_ATT], v[I_FC] = float(comp), fc
    # White noise of density N sampled at fs has variance N^2 fs; the walk's increments over Tc have K^2 Tc.
    v[I_GYRO_SD] = v[I_GYRO_N] * math.sqrt(rate_hz)
    v[I_WALK_SD] = v[I_GYRO_K] * math.sqrt(Tc)
    v[I_ACC_SD] = v[I_ACC_N] * math.sqrt(rate_hz) if comp else 0.0
    tau = 1.0 / (2.0 * math.pi * fc)
    v[I_ALPHA] = tau / (tau + Tc)
    v[I_TC] = Tc
    v[I_POS_HZ], v[I_POS_DELAY] = sensors.position_rate_hz, sensors.position_delay
    v[I_ON] = float(comp or v[I_GYRO_SD] != 0.0 or v[I_WALK_SD] != 0.0)
    return v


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
    u = block.imu
    if u[I_GYRO_N] or u[I_GYRO_K]:
        parts.append(f"gyro: noise density {u[I_GYRO_N]:g} rad/s/sqrt(Hz), bias walk {u[I_GYRO_K]:g} rad/s^2/sqrt(Hz)")
    if u[I_ATT]:
        parts.append(f"attitude: complementary filter, crossover {u[I_FC]:g} Hz, accelerometer noise density "
                     f"{u[I_ACC_N]:g} m/s^2/sqrt(Hz)")
    if u[I_POS_HZ] or u[I_POS_DELAY]:
        parts.append(f"position sensor: {u[I_POS_HZ]:g} Hz, latency {u[I_POS_DELAY]:g} s")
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


@njit(cache=True, error_model="numpy")
def imu(k, x, acc, grav, y, sens, st, rng, xs):
    """The inertial unit of control period ``k``: the gyro on the rates and, with ``attitude =
    "complementary"``, the complementary filter's phi and theta, in place of the true values
    that :func:`shape` starts from.

    Parameters
    ----------
    k : int
        The control period (at 0 the filter starts at the true attitude: aligned at rest).
    x : ndarray, shape (12,)
        The true state.
    acc : ndarray, shape (12,)
        A state derivative whose dx, dy, dz slots are the world acceleration the accelerometer
        sees, m/s^2 (the loop's: the first RK4 stage of the last plant step; zeros at k = 0,
        i.e. the vehicle at rest).
    grav : float
        Gravity, m/s^2 (the specific force is the acceleration minus gravity).
    y : ndarray, shape (4,)
        The four outputs with their noise; phi's and theta's shifted by the estimate's error.
    sens : SensorBlock
        The settings (``sens.imu``).
    st : ndarray, shape (NIMU_STATE,)
        The unit's state (the bias walk, the estimate), kept between periods.
    rng : ndarray of uint64, shape (1,)
        The unit's noise stream (the third), advanced in place.
    xs : ndarray, shape (12,)
        Out: the true state with the gyro's rates and the estimate in place of the true ones.
    """
    u = sens.imu
    for i in range(12):
        xs[i] = x[i]
    nd = 0  # this period's normals, in order: bias walk, gyro white, accelerometer (3 each, if on)
    walk, white, accn = u[I_WALK_SD], u[I_GYRO_SD], u[I_ACC_SD]
    if walk != 0.0:
        nd += 3
    if white != 0.0:
        nd += 3
    if accn != 0.0:
        nd += 3
    if nd > 0:
        normals(rng, st, S_DRAW, nd)
    j = S_DRAW
    if walk != 0.0:
        for a in range(3):
            st[S_BIAS + a] += walk * st[j + a]
        j += 3
    for a in range(3):
        r = 2 * a + 1  # dphi, dtheta, dpsi
        xs[r] = x[r] + st[S_BIAS + a]
        if white != 0.0:
            xs[r] += white * st[j + a]
    if white != 0.0:
        j += 3
    if u[I_ATT] == 0.0:
        return
    if k == 0:
        st[S_PHI] = x[0]
        st[S_THETA] = x[2]
    else:
        # Specific force f = a + g e_z (z up) in body axes: f_b = R^T f, R = Rz(psi) Ry(theta) Rx(phi).
        fx, fy, fz = acc[9], acc[11], acc[7] + grav
        sf, cf = math.sin(x[0]), math.cos(x[0])
        st_, ct = math.sin(x[2]), math.cos(x[2])
        sp, cp = math.sin(x[4]), math.cos(x[4])
        p = cp * fx + sp * fy
        q = -sp * fx + cp * fy
        bx = ct * p - st_ * fz
        w = st_ * p + ct * fz
        by = cf * q + sf * w
        bz = -sf * q + cf * w
        if accn != 0.0:
            bx += accn * st[j]
            by += accn * st[j + 1]
            bz += accn * st[j + 2]
        phi_a = math.atan2(by, bz)
        theta_a = math.atan2(-bx, math.sqrt(by * by + bz * bz))
        al = u[I_ALPHA]
        Tc = u[I_TC]
        st[S_PHI] = al * (st[S_PHI] + Tc * xs[1]) + (1.0 - al) * phi_a
        st[S_THETA] = al * (st[S_THETA] + Tc * xs[3]) + (1.0 - al) * theta_a
    y[0] += st[S_PHI] - x[0]
    y[1] += st[S_THETA] - x[2]
    xs[0] = st[S_PHI]
    xs[2] = st[S_THETA]
