"""The fixed-step closed loop, compiled end to end.

Every control period Tc: measure (the sensor block, :mod:`qmadrc.sensors`: the twelve state
quantities with their noise, bias, sampling, delay and faults), compute the four channel inputs
from the measurements (the controller kind's, :mod:`qmadrc.controllers`; no controller reads the
true state), mix them into clipped rotor speeds, log, feed the applied inputs to the observers,
and advance the plant by ``n_sub`` RK4 steps with the inputs held. Python objects stay outside:
:func:`run` takes a :class:`Compiled` problem (its blocks, built by
:meth:`qmadrc.scenario.Scenario.compile`) and returns a :class:`qmadrc.result.Result`.
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np
from numba import njit

from ..blocks import _layout as L
from .._cache import njit_variant
from ..control import kinds as controllers
from ..control.adrc import eso_correct, eso_predict
from ..blocks.channels import INPUT as _CH_U
from ..blocks.channels import ARM_COLUMNS, LOG_COLUMNS, MISSION_COLUMNS, NAMES, ROTOR_COLUMNS, SYMBOLS  # noqa: F401
from ..blocks.channels import STATE as _CH_STATE
from ..control.kinds import _dispatch as ctl
from ..control.kinds import adrc as _adrc_kind
from ..control.kinds import off as _off_kind
from ..control.kinds.base import (C_BSCALE, C_K, C_KIND, C_MIS_EVERY, C_MIS_ON, C_SIZE, C_USE_G, NEXTRA,  # noqa: F401
                                  NXC)  # (C_K, C_SIZE: the layout, re-exported)
from ..control import position
from ..model import actuators as _act, faults, wind
from ..blocks import sensors as sensors_
from ..blocks.streams import gauss
from ..blocks.sensors import OTHER as _OTHER_SIGNALS, STREAM2 as _STREAM2, SensorBlock
from ..blocks.sensors import I_ON as _IMU_ON, NIMU_STATE as _NIMU_STATE, STREAM3 as _STREAM3
from ..model.disturbances import ground_effect_gain
from ..errors import SimulationDiverged
from .metrics import NACC, NMET, acc_finish, acc_start, acc_update
from ..model.plant import arm_update, derive_inertial, mix, rk4_step, rk4_step_no_arm
from ..model import rigid as _rigid

# The controller vector's common layout is qmadrc.controllers.base's; each kind has its block.
KINDS = controllers.KINDS
CHANNELS = NAMES

# Logged columns, in order (qmadrc.channels); a kind with extra columns (qmadrc.controllers) appends them.
COLUMNS = LOG_COLUMNS
COL = {name: i for i, name in enumerate(COLUMNS)}
NCOL = len(COLUMNS)
NARM = len(ARM_COLUMNS)
NMIS = len(MISSION_COLUMNS)
NROT = len(ROTOR_COLUMNS)
_OTHER = np.array(_OTHER_SIGNALS, dtype=np.int64)  # the quantities measured from the second noise stream
# Rows of the reference knots: the four channels', then the mission's x, y and leg index.
NREF = 7
_COL_EST = 13
_COL_REF = _COL_EST + 16
_COL_U = _COL_REF + 4




def chain_links(P) -> int:
    """The links of a plant block's chain (0: none; the chain's columns follow the arm's).

    Parameters
    ----------
    P : numpy.ndarray
        The plant block.

    Returns
    -------
    int
    """
    return int(P[L.CH_N]) if P[L.CH_ON] != 0.0 else 0


def columns(kind, arm: bool = False, mission: bool = False, measured: bool = False, chain: int = 0,
            rotors: bool = False) -> tuple:
    """The logged columns of a run.

    Parameters
    ----------
    kind : str or int
        The controller kind (its name or its code); its own columns come last.
    arm : bool
        The run has an arm or payloads (the arm's columns).
    mission : bool
        The run flies a mission (the mission's columns).
    measured : bool
        ``[sensors] log = true``: what the controller reads, the references' slopes
        (:func:`rate_columns`) and the twelve ``<name>_meas`` columns.
    chain : int
        The arm's links on the rigid plant (:func:`chain_links`): their columns after the arm's
        (:func:`qmadrc.rigid.chain_columns`).
    rotors : bool
        The run has rotor dynamics (``[actuators]``): the rotors' true speeds after the mission's.

    Returns
    -------
    tuple of str
    """
    arm_cols = (ARM_COLUMNS + (_rigid.chain_columns(chain) if chain else ())) if arm else ()
    return (COLUMNS + arm_cols + (MISSION_COLUMNS if mission else ()) + (ROTOR_COLUMNS if rotors else ())
            + (rate_columns(mission) if measured else ()) + sensors_.columns(measured)
            + controllers.columns(controllers.name_of(kind)))


def block_columns(P, C, measured: bool) -> tuple:
    """The logged columns of a run of the packed blocks ``P``, ``C`` (:func:`columns`).

    Parameters
    ----------
    P : numpy.ndarray
        The plant block.
    C : numpy.ndarray
        The controller vector.
    measured : bool
        ``[sensors] log``.

    Returns
    -------
    tuple of str
    """
    return columns(int(C[C_KIND]), bool(P[L.ARM_ON] != 0.0), bool(C[C_MIS_ON] != 0.0), bool(measured),
                   chain_links(P), bool(P[L.ACT_ON] != 0.0))


def rate_columns(mission: bool = False) -> tuple:
    """The references' slopes a run logs with ``[sensors] log = true``, before the measurements:
    ``d<symbol>_ref`` per channel (rad/s, m/s; for a mission roll's and pitch's are 0, as the
    attitude loop gets them), then for a mission ``vx_ref``, ``vy_ref`` (m/s). With the
    ``<name>_ref`` and ``<name>_meas`` columns they are all a controller reads each period, so
    that a log can be replayed through an exported controller (:mod:`qmadrc.control.export_c`);
    a slope cannot be recovered exactly from the logged references.

    Parameters
    ----------
    mission : bool
        The run flies a mission.

    Returns
    -------
    tuple of str
    """
    return tuple(f"d{s}_ref" for s in SYMBOLS) + (("vx_ref", "vy_ref") if mission else ())


# Status codes returned by the kernel.
OK, DIVERGED, INTERRUPTED = 0, 1, 2
# The kernel's info vector: periods done (updated every POLL periods while running), index of
# the offending state (12 + i for a non-finite command U{i+1}_cmd; -1 if none), stop time,
# and a stop request the caller may set from another thread.
INFO_DONE, INFO_BAD, INFO_TIME, INFO_STOP, INFO_VALUE = 0, 1, 2, 3, 4  # INFO_VALUE: what diverged, its value
INFO_SIZE = 5
POLL = 4096


@dataclass
class Compiled:
    """A simulation problem as the kernel takes it (built by Scenario.compile).

    Parameters
    ----------
    P : ndarray
        The true plant's packed parameters (layout: :mod:`qmadrc._layout`).
    Pn : ndarray
        The controller's model of the vehicle (``[controller.model]``), same layout.
    C : ndarray, shape (C_SIZE,)
        The controller vector (layout: :data:`qmadrc.controllers.base.CONTROL`).
    Phi, Gam : ndarray, shape (4, 3, 3)
        The four channels' discrete observers (:func:`qmadrc.adrc.discretise`).
    x0 : ndarray, shape (12,)
        The initial state, state order (rad, rad/s, m, m/s).
    ref_t, ref_v : ndarray, shape (NREF, K)
        Piecewise-linear reference knots (:class:`ReferenceBlock`): times (s) and values (rad,
        m, the leg index), a row per channel, then the mission's x, y and leg; padded to ``K``.
    ref_n : ndarray of int64, shape (NREF,)
        Knots used per row.
    n_steps : int
        Control periods.
    n_sub : int
        RK4 steps per control period.
    Tc : float
        The control period, s.
    sensors : qmadrc.sensors.SensorBlock
        What the controller measures.
    limits : ndarray, shape (4,)
        Divergence limits: |phi|, |theta| (rad), rates (rad/s), speeds (m/s), distances (m).
    log_every : int, default 1
        A log row every ``log_every`` control periods (0: no log).
    kind : str, default "adrc"
        The ``controller.kind`` (its code is ``C[C_KIND]``).
    """

    P: np.ndarray  # true plant parameters (layout: qmadrc._layout)
    Pn: np.ndarray  # the controller's model of the vehicle (same layout; [controller.model])
    C: np.ndarray  # controller vector (layout: qmadrc.controllers.base)
    Phi: np.ndarray  # (4, 3, 3) discrete observers (see qmadrc.adrc.discretise)
    Gam: np.ndarray  # (4, 3, 3)
    x0: np.ndarray  # (12,)
    ref_t: np.ndarray  # (NREF, K) piecewise-linear reference knots, padded
    ref_v: np.ndarray  # (NREF, K)
    ref_n: np.ndarray  # (NREF,) int64 knots used per row
    n_steps: int  # control periods
    n_sub: int  # RK4 steps per control period
    Tc: float  # control period, s
    sensors: SensorBlock  # what the controller measures (qmadrc.sensors)
    limits: np.ndarray  # divergence limits (|phi|, |theta| rad; rates rad/s; speeds m/s; distances m)
    log_every: int = 1
    kind: str = "adrc"

    @property
    def seed(self) -> int:
        """The sensor noise's seed."""
        return int(self.sensors.seed)

    @property
    def arm(self) -> bool:
        """Whether the run has a moving arm or payloads."""
        return bool(self.P[L.ARM_ON])

    @property
    def mission(self) -> bool:
        """Whether the run flies a mission."""
        return bool(self.C[C_MIS_ON])

    @property
    def columns(self) -> tuple:
        """The logged columns."""
        return columns(self.kind, self.arm, self.mission, bool(self.sensors.log), chain_links(self.P),
                       bool(self.P[L.ACT_ON] != 0.0))

    def features(self, metrics: bool = True) -> "Features":
        """The kernel variant a run of this problem gets (:func:`features_for`).

        Parameters
        ----------
        metrics : bool, default True
            The run accumulates its metrics online.

        Returns
        -------
        Features
        """
        return features_for(self.P, self.C, metrics, self.sensors)

    def blocks(self, log, met, info, want_metrics: bool, G=None) -> tuple:
        """The loop's arguments but the scratch: (plant, control, sensors, reference, run, output).

        Parameters
        ----------
        log : ndarray
            The log to fill, (rows, columns).
        met : ndarray
            (4, NMET) online metrics.
        info : ndarray
            (INFO_SIZE,) the run's report.
        want_metrics : bool
            Accumulate the metrics online.
        G : ndarray, optional
            The noise draws (:func:`noise_table`); default: drawn in the loop.

        Returns
        -------
        tuple
        """
        return (PlantBlock(self.P, self.Pn), ControlBlock(self.C, self.Phi, self.Gam), self.sensors,
                ReferenceBlock(self.ref_t, self.ref_v, self.ref_n),
                RunBlock(self.x0, int(self.n_steps), int(self.n_sub), float(self.Tc), int(self.log_every),
                         self.limits, NO_TABLE if G is None else G),
                Output(log, bool(want_metrics), met, info))

    def describe(self) -> str:
        """The wiring of this problem, in the manner of python-control's ``connection_table()``:
        the blocks and what is on in each, the kernel variant that will run, and the logged columns.

        Returns
        -------
        str
        """
        P, C = self.P, self.C
        on = lambda b: "on" if b else "off"  # noqa: E731
        f = self.features(self.log_every != 1)
        cols = self.columns
        lines = [
            f"plant      : {'rigid body (quaternion)' if P[L.RIGID_ON] else 'the paper' + chr(39) + 's Eqs. 6, 11'}; "
            f"arm/payloads {on(P[L.ARM_ON])}, rotor faults {on(P[L.FAULT_ON])}, gusts {int(P[L.GUST_N])}, "
            f"turbulence {on(P[L.TURB_ON])}, ground effect {on(P[L.GE_ON])}, ground contact {on(P[L.CONTACT_ON])}",
            f"sensors    : {sensors_.describe(self.sensors)}; seed {self.seed}",
            f"controller : kind {self.kind!r} at {1.0 / self.Tc:g} Hz, observer on every channel, "
            f"mission position loop {on(C[C_MIS_ON])}",
            f"reference  : {int(self.ref_n.max())} knots at most per row ({NREF} rows)",
            f"run        : {self.n_steps} periods x {self.n_sub} RK4 steps, Tc = {self.Tc:g} s, "
            f"log every {self.log_every} period(s)",
            f"kernel     : closed_loop_{f.tag}" + ("" if controllers.builtin(self.kind) else f" with plug-in {self.kind!r}"),
            f"columns    : {len(cols)}: {', '.join(cols)}",
        ]
        return "\n".join(lines)


# --- small compiled helpers -------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def noise_draws(noise, rng, g):
    """One period's standard normals into ``g`` (4): one for each noisy output (the sensor block's
    ``noise`` (12) at phi, theta, psi, z), in channel order.

    Parameters
    ----------
    noise : ndarray, shape (12,)
        Noise standard deviations in state order; a channel whose output's is 0 draws nothing.
    rng : ndarray of uint64, shape (1,)
        The splitmix64 stream's state, advanced in place.
    g : ndarray, shape (4,)
        Written at the noisy channels (the others keep their value).
    """
    for ch in range(4):
        if noise[_CH_STATE[ch]] != 0.0:
            g[ch] = gauss(rng)


@njit(cache=True, error_model="numpy")
def noise_table(noise, seed, n_steps):
    """The draws a run with sensor noise ``noise`` (12) and ``seed`` makes, period by period
    (n_steps, 4; zeros for a channel without noise). Members of a batch that share seed, noisy
    channels and length (a tuner's designs, a gain sweep) read it instead of drawing: 4
    normals per period are a quarter of a noisy closed-loop step. Bit for bit the same.

    Parameters
    ----------
    noise : ndarray, shape (12,)
        Noise standard deviations in state order (only their being 0 or not matters here).
    seed : int
        The sensor noise's seed (``SensorBlock.seed``).
    n_steps : int
        Control periods.

    Returns
    -------
    ndarray, shape (n_steps, 4)
        Standard normals, channel order.
    """
    rng = np.empty(1, dtype=np.uint64)
    rng[0] = np.uint64(seed)
    G = np.zeros((n_steps, 4))
    for k in range(n_steps):
        noise_draws(noise, rng, G[k])
    return G


NO_TABLE = np.zeros((0, 4))  # closed_loop's G when the run draws its own noise


@njit(cache=True, error_model="numpy")
def reference(ch, t, ref_t, ref_v, ref_n, ptr):
    """Piecewise-linear reference value and slope of channel ch at t; ptr[ch] only moves forward.

    Before the first knot the value is the first knot's, after the last the last's, with slope 0.

    Parameters
    ----------
    ch : int
        The row of the knots (0-3 the channels, 4-6 the mission's x, y and leg index).
    t : float
        Time, s; non-decreasing between calls with the same ``ptr``.
    ref_t, ref_v : ndarray, shape (NREF, K)
        The knots' times (s) and values.
    ref_n : ndarray of int64, shape (NREF,)
        Knots used per row.
    ptr : ndarray of int64
        Each row's current segment, advanced in place.

    Returns
    -------
    value : float
        The reference at ``t`` (rad, m, or the leg index).
    slope : float
        Its slope, per s.
    """
    n = ref_n[ch]
    i = ptr[ch]
    while i + 1 < n and ref_t[ch, i + 1] <= t:
        i += 1
    ptr[ch] = i
    if t < ref_t[ch, 0]:
        return ref_v[ch, 0], 0.0
    if i + 1 >= n:
        return ref_v[ch, n - 1], 0.0
    t0 = ref_t[ch, i]
    t1 = ref_t[ch, i + 1]
    slope = (ref_v[ch, i + 1] - ref_v[ch, i]) / (t1 - t0)
    return ref_v[ch, i] + slope * (t - t0), slope


@njit(cache=True, error_model="numpy")
def bhat(ch, y, Pn, C):
    """The controller's input gain for channel ch from the measurements y (phi, theta, psi, z) and
    its model of the vehicle ``Pn``: the gain rules of the channel table (qmadrc.channels).

    Parameters
    ----------
    ch : int
        The channel, 0-3 (roll, pitch, yaw, altitude).
    y : ndarray, shape (4,)
        The measured phi, theta, psi (rad) and z (m).
    Pn : ndarray
        The model's packed parameters (:mod:`qmadrc._layout`).
    C : ndarray, shape (C_SIZE,)
        The controller vector (its ``BSCALE`` and ``USE_G`` slots).

    Returns
    -------
    float
        b, the channel's acceleration per unit input (altitude: BSCALE G(z) cos(phi) cos(theta)
        / m).
    """
    if ch == 3:
        G = 1.0
        if C[C_USE_G] != 0.0:
            G = ground_effect_gain(y[3], Pn)
        return C[C_BSCALE + 3] * G * math.cos(y[0]) * math.cos(y[1]) * Pn[L.INV_M]
    return C[C_BSCALE + ch] * Pn[L.A1 + 5 + ch]


@njit(cache=True, error_model="numpy")
def diverged(x, lim):
    """Index of the first state outside its limits ``lim`` (|phi|, |theta|; rates; speeds;
    distances) or non-finite, -1 if none.

    Parameters
    ----------
    x : ndarray, shape (12,)
        The state, state order.
    lim : ndarray, shape (4,)
        |phi| and |theta| (rad), rates (rad/s), speeds (m/s), distances (m); |psi| is bounded
        by 1e6 rad only.

    Returns
    -------
    int
        The state's index (:data:`qmadrc._layout.STATE_NAMES`), or -1.
    """
    amax = lim[0]
    wmax = lim[1]
    vmax = lim[2]
    dmax = lim[3]
    # One branch in the common case; NaN fails every comparison and so lands in the slow path.
    if (abs(x[L.PHI]) <= amax and abs(x[L.THETA]) <= amax and abs(x[L.PSI]) <= 1e6
            and abs(x[L.DPHI]) <= wmax and abs(x[L.DTHETA]) <= wmax and abs(x[L.DPSI]) <= wmax
            and abs(x[L.DZ]) <= vmax and abs(x[L.DX]) <= vmax and abs(x[L.DY]) <= vmax
            and abs(x[L.Z]) <= dmax and abs(x[L.X]) <= dmax and abs(x[L.Y]) <= dmax):
        return -1
    for i in range(12):
        if i == L.PHI or i == L.THETA:
            lim = amax
        elif i == L.PSI:
            lim = 1e6
        elif i == L.DPHI or i == L.DTHETA or i == L.DPSI:
            lim = wmax
        elif i == L.DZ or i == L.DX or i == L.DY:
            lim = vmax
        else:
            lim = dmax
        if not abs(x[i]) <= lim:
            return i
    return -1


Scratch = namedtuple("Scratch", "TS wv nrm trng y_last S XP Pxy Gxy pos K xh y ytr r dr b fh yh ft Ucmd Ua omega u5 "
                                 "XC extra ptr rng A g ib ptr_end row keep ym held dbuf draw srng abuf wc eff imu irng xs Upr Wpr Uapr")
Scratch.__doc__ = """The closed loop's scratch arrays (:func:`scratch`): its working memory.

Channel order is roll, pitch, yaw, altitude; state order phi, dphi, theta, dtheta, psi, dpsi, z,
dz, x, dx, y, dy (rad, rad/s, m, m/s).

Parameters
----------
TS : ndarray, shape (3, 2)
    The Dryden turbulence filters' states, one row per axis (:mod:`qmadrc.wind`).
wv : ndarray, shape (3,)
    The wind velocity of the period (gusts and turbulence), m/s.
nrm : ndarray, shape (6,)
    Standard normals for the turbulence filters.
trng : ndarray of uint64, shape (1,)
    The turbulence's random stream.
y_last : ndarray, shape (4,)
    Each channel's last healthy measurement (a frozen sensor reads it).
S : ndarray, shape (qmadrc.rigid.NS,)
    The rigid-body plant's state (quaternion attitude).
XP : ndarray, shape (2, 3)
    The mission's x and y observers' estimates (m, m/s, m/s^2).
Pxy, Gxy : ndarray, shape (2, 3, 3)
    The x and y observers' discrete matrices.
pos : ndarray, shape (4,)
    The position loop's output: roll and pitch set-points (rad), a_x and a_y (m/s^2).
K : ndarray, shape (12,)
    An RK4 stage's state derivative (the first stage's gives the true total disturbance).
xh : ndarray, shape (4, 3)
    The channels' observer estimates (output, rate, total disturbance).
y : ndarray, shape (4,)
    The four measured outputs (phi, theta, psi rad; z m).
ytr : ndarray, shape (4,)
    The four true outputs, for the metrics.
r, dr : ndarray, shape (4,)
    The references (rad, m) and their slopes (rad/s, m/s).
b : ndarray, shape (4,)
    The controller's input gains (:func:`bhat`).
fh : ndarray, shape (4,)
    The estimated total disturbances before the prediction, for the metrics.
yh : ndarray, shape (4,)
    The estimated outputs before the prediction, for the metrics.
ft : ndarray, shape (4,)
    The true total disturbances (rad/s^2, m/s^2).
Ucmd : ndarray, shape (4,)
    The commanded U1..U4 (N, N, N, N m).
Ua : ndarray, shape (4,)
    The applied (saturated) U1..U4 (N, N, N, N m).
omega : ndarray, shape (4,)
    The rotor speeds, rad/s.
u5 : ndarray, shape (5,)
    The plant's input: the applied U1..U4 (after rotor faults) and Omega_r (rad/s); with rotor
    dynamics, those of the RK4 step's mean rotor speeds (:func:`qmadrc.model.actuators.advance`).
XC : ndarray, shape (4, NXC)
    The controller kind's state.
extra : ndarray, shape (NEXTRA,)
    The kind's extra logged columns.
ptr : ndarray of int64, shape (NREF,)
    Each reference row's current segment.
rng : ndarray of uint64, shape (1,)
    The outputs' noise stream.
A : ndarray, shape (4, NACC)
    The online metrics' accumulators.
g : ndarray, shape (4,)
    The period's standard normals for the outputs' noise.
ib : ndarray, shape (4,)
    The inverse input gains, 1 / b.
ptr_end : ndarray of int64, shape (4,)
    Reference segments for the final reference values (the metrics').
row : ndarray, shape (1, width)
    A lean log's row, assembled before its ``keep`` columns are copied.
keep : ndarray of int64
    The lean log's columns of the full log (empty: the full log).
ym : ndarray, shape (12,)
    The measurements, state order: what the controller reads.
held : ndarray, shape (12,)
    The sampled measurements held between samples.
dbuf : ndarray, shape (12, delay)
    The measurements' delay line.
draw : ndarray, shape (12,)
    Standard normals of the second noise stream (the quantities beyond the four outputs).
srng : ndarray of uint64, shape (1,)
    The second noise stream.
abuf : ndarray, shape (MAX_DELAY_PERIODS + 1, 4)
    The rotor commands' delay line (:mod:`qmadrc.model.actuators`).
wc : ndarray, shape (4,)
    The rotor speeds commanded to the motors this period, rad/s (quantised, delayed).
eff : ndarray, shape (4,)
    The rotors' efficiencies under a rotor fault (the actuators' scratch).
imu : ndarray, shape (qmadrc.sensors.NIMU_STATE,)
    The inertial unit's state (gyro bias walk, attitude estimate, the period's normals).
irng : ndarray of uint64, shape (1,)
    The third noise stream (the inertial unit's).
xs : ndarray, shape (12,)
    The state as the inertial unit senses it (gyro rates, estimated attitude).
Upr, Wpr, Uapr : ndarray, shape (4,)
    With the plant-input probe on (:func:`qmadrc.analysis.sine_injection`): the inputs asked of
    the rotors, their speeds and the inputs they give.
"""


def scratch(width: int = 0, keep=None, delay: int = 1):
    """The closed loop's scratch arrays (:class:`Scratch`, zeros), fresh for each run: allocated by
    the caller, so that a kernel's compile does not type numba's allocation overloads, which
    numba compiles anew in every process (0.7 s of compile, 0.4-0.5 s of a first run's wall
    time). Called by :func:`run`; the batch and tuner kernels call :data:`scratch_compiled`
    once per member, with all three arguments.

    Parameters
    ----------
    width : int
        Columns of the full log (only read with ``keep``).
    keep : ndarray of int64, optional
        A lean log, of only these columns of the full log (``width`` wide), in this order; each
        row is assembled in ``row`` first. The tuner's (its requirements read a few columns): a
        10 s run's log is then 0.7 MB instead of 3.6 MB (the paper set's 9 of 45 columns), which
        stays in the core's cache.
    delay : int
        Columns of the sensors' delay line (:attr:`qmadrc.sensors.SensorBlock.buffer`).

    Returns
    -------
    Scratch
    """
    return _scratch(width, np.zeros(0, dtype=np.int64) if keep is None else keep, delay)


def _scratch(width, keep, delay):
    """The closed loop's scratch arrays, zeros; compiled as :data:`scratch_compiled`.

    Parameters
    ----------
    width : int
        Columns of the full log (the lean log's ``row``).
    keep : ndarray of int64
        The lean log's columns (empty: the full log).
    delay : int
        Columns of the sensors' delay line (at least 1 are allocated).

    Returns
    -------
    Scratch
    """
    return Scratch(TS=np.zeros((3, 2)), wv=np.zeros(3), nrm=np.zeros(6), trng=np.zeros(1, dtype=np.uint64),
                   y_last=np.zeros(4), S=np.zeros(_rigid.NS), XP=np.zeros((2, 3)), Pxy=np.zeros((2, 3, 3)),
                   Gxy=np.zeros((2, 3, 3)), pos=np.zeros(4), K=np.zeros(12), xh=np.zeros((4, 3)), y=np.zeros(4),
                   ytr=np.zeros(4), r=np.zeros(4), dr=np.zeros(4), b=np.zeros(4), fh=np.zeros(4), yh=np.zeros(4),
                   ft=np.zeros(4), Ucmd=np.zeros(4), Ua=np.zeros(4), omega=np.zeros(4), u5=np.zeros(5),
                   XC=np.zeros((4, NXC)), extra=np.zeros(NEXTRA), ptr=np.zeros(NREF, dtype=np.int64),
                   rng=np.zeros(1, dtype=np.uint64), A=np.zeros((4, NACC)), g=np.zeros(4), ib=np.zeros(4),
                   ptr_end=np.zeros(4, dtype=np.int64), row=np.zeros((1, width)), keep=keep, ym=np.zeros(12),
                   held=np.zeros(12), dbuf=np.zeros((12, max(delay, 1))), draw=np.zeros(12),
                   srng=np.zeros(1, dtype=np.uint64), abuf=np.zeros((_act.MAX_DELAY_PERIODS + 1, 4)),
                   wc=np.zeros(4), eff=np.zeros(4), imu=np.zeros(_NIMU_STATE), irng=np.zeros(1, dtype=np.uint64),
                   xs=np.zeros(12), Upr=np.zeros(4), Wpr=np.zeros(4), Uapr=np.zeros(4))


scratch_compiled = njit(cache=True, error_model="numpy")(_scratch)


# --- the loop's blocks ------------------------------------------------------------------
#
# The compiled loop takes a handful of typed blocks rather than twenty positional arrays; each is
# packed by the feature it belongs to (Scenario.compile) and a batch stacks them field by field.


class PlantBlock(NamedTuple):
    """The vehicle: the true plant's parameters ``P`` and the controller's model of it ``Pn``
    (both in the layout of :mod:`qmadrc._layout`).

    Parameters
    ----------
    P : ndarray
        The true plant's packed parameters.
    Pn : ndarray
        The controller's model of the vehicle, packed alike (its input gains and gravity).
    """

    P: np.ndarray
    Pn: np.ndarray


class ControlBlock(NamedTuple):
    """The controller: its vector ``C`` (:data:`qmadrc.controllers.base.CONTROL`) and the four
    discrete observers ``Phi``, ``Gam`` (4, 3, 3) (:func:`qmadrc.adrc.discretise`).

    Parameters
    ----------
    C : ndarray, shape (C_SIZE,)
        The controller vector.
    Phi, Gam : ndarray, shape (4, 3, 3)
        The channels' discrete observers, channel order roll, pitch, yaw, altitude.
    """

    C: np.ndarray
    Phi: np.ndarray
    Gam: np.ndarray


class ReferenceBlock(NamedTuple):
    """Piecewise-linear reference knots, one row per channel (roll, pitch, yaw, altitude), then the
    mission's x, y and leg index: times ``t`` and values ``v`` (NREF, K), knots used ``n`` (NREF,).

    Parameters
    ----------
    t : ndarray, shape (NREF, K)
        The knots' times, s (non-decreasing along a row; padded after ``n``).
    v : ndarray, shape (NREF, K)
        The knots' values: rad (roll, pitch, yaw), m (altitude, x, y), the leg index.
    n : ndarray of int64, shape (NREF,)
        Knots used per row.
    """

    t: np.ndarray
    v: np.ndarray
    n: np.ndarray


class RunBlock(NamedTuple):
    """How the loop runs: the initial state ``x0`` (12), control periods ``n_steps``, RK4 steps per
    period ``n_sub``, period ``Tc`` (s), a log row every ``log_every`` periods (0: none), the
    divergence ``limits`` (|phi|, |theta| rad; rates rad/s; speeds m/s; distances m) and the noise
    draws ``G`` (:func:`noise_table`, or fewer than ``n_steps`` rows: drawn in the loop).

    Parameters
    ----------
    x0 : ndarray, shape (12,)
        The initial state, state order (rad, rad/s, m, m/s); not modified.
    n_steps : int
        Control periods.
    n_sub : int
        RK4 steps per control period.
    Tc : float
        The control period, s.
    log_every : int
        A log row every ``log_every`` periods (0: none).
    limits : ndarray, shape (4,)
        Divergence limits: |phi|, |theta| (rad), rates (rad/s), speeds (m/s), distances (m).
    G : ndarray, shape (n_steps, 4) or (0, 4)
        The outputs' standard normals per period, channel order (:data:`NO_TABLE`: drawn in the
        loop).
    """

    x0: np.ndarray
    n_steps: int
    n_sub: int
    Tc: float
    log_every: int
    limits: np.ndarray
    G: np.ndarray


class Output(NamedTuple):
    """What the loop writes: ``log`` (rows, columns), the online metrics ``met`` (4, NMET) when
    ``want_metrics``, and ``info`` (INFO_SIZE).

    Parameters
    ----------
    log : ndarray, shape (rows, columns)
        The log, written row by row (:func:`log_rows` rows; a lean log: the ``keep`` columns).
    want_metrics : bool
        Accumulate the channel metrics online, at every period.
    met : ndarray, shape (4, NMET)
        The channel metrics (:data:`qmadrc.metrics.METRIC_NAMES`), written at the end of a run
        that finishes, with ``want_metrics``.
    info : ndarray, shape (INFO_SIZE,)
        The run's report: periods done, the offending state's index (12 + i: a non-finite
        U{i+1}_cmd; -1: none), the stop time (s), the stop request (set by another thread) and
        the offending value.
    """

    log: np.ndarray
    want_metrics: bool
    met: np.ndarray
    info: np.ndarray


@dataclass(frozen=True)
class Features:
    """What a closed-loop kernel is compiled with: each flag a compile-time constant.

    A flag that is off removes its code before numba types it (its callees are never
    compiled); a flag that is on still reads the run's own switch, so the kernel with
    everything on (:data:`closed_loop`, used by the batch and tuner kernels) runs any problem.

    Parameters
    ----------
    arm : bool, default True
        The moving arm and payloads (:mod:`qmadrc.plant`'s arm terms).
    wind : bool, default True
        Gusts and turbulence (:mod:`qmadrc.wind`); the paper's Eq. 12 wind is always in.
    faults : bool, default True
        Rotor and sensor faults (:mod:`qmadrc.faults`).
    rigid : bool, default True
        The rigid-body plant (:mod:`qmadrc.rigid`).
    mission : bool, default True
        The mission's position loop (:mod:`qmadrc.controllers.position`).
    metrics : bool, default True
        The online channel metrics.
    kinds : bool, default True
        Every controller kind (:mod:`qmadrc.controllers._dispatch`); off: only the paper's
        ``adrc`` and ``off``.
    sensors : bool, default True
        The sensor model beyond the outputs' noise (bias, noise on the other quantities,
        sampling, delay, the measurements' log).
    actuators : bool, default True
        Rotor dynamics (:mod:`qmadrc.model.actuators`: motor lag, slew limit, command delay,
        quantisation) and the plant-input probe of :func:`qmadrc.analysis.sine_injection`.
    """

    arm: bool = True
    wind: bool = True  # gusts and turbulence (qmadrc.wind); the paper's Eq. 12 wind is always in
    faults: bool = True
    rigid: bool = True
    mission: bool = True
    metrics: bool = True
    kinds: bool = True  # every controller kind (controllers._dispatch); off: only the paper's adrc and off
    sensors: bool = True  # the sensor model beyond the outputs' noise (bias, more noise, sampling, delay, log)
    actuators: bool = True  # rotor dynamics ([actuators])

    @property
    def tag(self) -> str:
        """The variant's name: "all", or a 0/1 per flag in field order ("00000000": plain)."""
        if self == Features():
            return "all"
        return "".join("1" if getattr(self, f.name) else "0" for f in fields(self))

    @classmethod
    def of(cls, P, C, metrics: bool, sens=None) -> "Features":
        """The least a run of packed arrays ``P``, ``C`` and sensor block ``sens`` needs.

        Parameters
        ----------
        P : ndarray
            The true plant's packed parameters.
        C : ndarray, shape (C_SIZE,)
            The controller vector.
        metrics : bool
            The run accumulates its metrics online.
        sens : qmadrc.sensors.SensorBlock, optional
            The sensor block (None: no sensor faults, no sensor model).

        Returns
        -------
        Features
        """
        return cls(arm=bool(P[L.ARM_ON] != 0.0), wind=bool(P[L.GUST_N] > 0.0 or P[L.TURB_ON] != 0.0),
                   faults=bool(P[L.FAULT_ON] != 0.0 or (sens is not None and sens.nfault > 0)),
                   rigid=bool(P[L.RIGID_ON] != 0.0), mission=bool(C[C_MIS_ON] != 0.0), metrics=bool(metrics),
                   kinds=int(C[C_KIND]) not in (_adrc_kind.CODE, _off_kind.CODE),
                   sensors=sens is not None and (sens.shaped or bool(sens.log)),
                   actuators=bool(P[L.ACT_ON] != 0.0 or P[L.PROBE_ON] != 0.0))


ALL = Features()
_kernels: dict = {}


def features_for(P, C, metrics: bool, sens=None) -> Features:
    """The kernel a run of ``P``, ``C`` and sensor block ``sens`` gets: a run without an arm, gusts,
    turbulence, faults, rigid body or mission (the paper's experiment and its open-loop drop, and
    the vehicle-level studies of a sensor model or rotor dynamics on it) one with only the code it
    needs (:meth:`Features.of`), any other :data:`ALL`. Every variant is a compile of its own on a
    cold cache (about 5 s plain, 11 s all), so the extras share one rather than one per
    combination. A plain run of the paper's two kinds (adrc, and off
    for its open-loop drop) compiles only those two (PD and PID are a second of the plain compile);
    of any other kind, all of them.

    Parameters
    ----------
    P : ndarray
        The true plant's packed parameters.
    C : ndarray, shape (C_SIZE,)
        The controller vector.
    metrics : bool
        The run accumulates its metrics online.
    sens : qmadrc.sensors.SensorBlock, optional
        The sensor block.

    Returns
    -------
    Features
        :data:`ALL`, or the lean variant's flags (:meth:`Features.of`).
    """
    f = Features.of(P, C, metrics, sens)
    if f.arm or f.wind or f.faults or f.rigid or f.mission:
        return ALL
    return f


def kernel(features: Features = ALL, kind=None):
    """The closed-loop kernel compiled with ``features``, built once per process, compiled on its
    first call and cached on disk per variant.

    Parameters
    ----------
    features : Features
        The code compiled in.
    kind : module, optional
        A controller kind registered from outside the package (``qmadrc.controllers.register``):
        the loop is compiled with that kind's functions in place of the built-in dispatch, in
        this process (not cached on disk: numba cannot tell when the user's file changes).

    Returns
    -------
    numba dispatcher
        ``closed_loop(plant, control, sensors, reference, run, out, W) -> status``.
    """
    key = (features, None if kind is None else kind.NAME)
    if key not in _kernels:
        if kind is None:
            _kernels[key] = _build(features)
        else:
            _kernels[key] = rebind(kernel(features), f"closed_loop_{features.tag}_{kind.NAME}",
                                   ctl=dispatch_module(kind))
    return _kernels[key]


def kernel_for(kind):
    """The loop with everything on (:data:`ALL`) for a registered controller kind (its module, or
    its NAME): the built-in kinds share :data:`closed_loop`, a plug-in gets its own (see
    :func:`kernel`).

    Parameters
    ----------
    kind : module or str
        The kind's module or its ``NAME``.

    Returns
    -------
    numba dispatcher
    """
    mod = controllers.REGISTRY[kind] if isinstance(kind, str) else kind
    return kernel(ALL) if controllers.builtin(mod.NAME) else kernel(ALL, mod)


def dispatch_module(kind):
    """A module standing in for :mod:`qmadrc.controllers._dispatch` in a plug-in kind's loop: its
    ``command``, ``after`` and ``log`` call the kind's own (the missing ones do nothing).

    Parameters
    ----------
    kind : module
        A registered plug-in kind (:func:`qmadrc.controllers.register`).

    Returns
    -------
    module
        ``command``, ``after`` and ``log``, compiled in this process (their first argument, the
        kind's code, is ignored).
    """
    import types

    cmd = kind.command
    aft = getattr(kind, "after", None)
    lg = getattr(kind, "log", None)
    mod = types.ModuleType(f"qmadrc_dispatch_{kind.NAME}")

    @njit(error_model="numpy")
    def command(k, C, XC, xh, ym, r, dr, ib, Pn, Tc, U):
        cmd(C, XC, xh, ym, r, dr, ib, Pn, Tc, U)

    if aft is None:
        @njit(error_model="numpy")
        def after(k, C, XC, ym, r, dr, U, Ua, b, Tc):
            pass
    else:
        @njit(error_model="numpy")
        def after(k, C, XC, ym, r, dr, U, Ua, b, Tc):
            aft(C, XC, ym, r, dr, U, Ua, b, Tc)

    if lg is None:
        @njit(error_model="numpy")
        def log(k, XC, out):
            pass
    else:
        @njit(error_model="numpy")
        def log(k, XC, out):
            lg(XC, out)

    mod.command, mod.after, mod.log = command, after, log
    return mod


def rebind(dispatcher, name: str, **names):
    """A copy of a compiled function with some of its global names bound to other objects,
    compiled in this process only (numba's cache cannot follow objects made at run time).

    Parameters
    ----------
    dispatcher : numba dispatcher
        The function to copy (its Python function and compile options are reused).
    name : str
        The copy's name.
    **names
        Global name -> the object the copy sees under it.

    Returns
    -------
    numba dispatcher
    """
    import types

    fn = dispatcher.py_func
    g = dict(fn.__globals__)
    g.update(names)
    copy = types.FunctionType(fn.__code__, g, name, fn.__defaults__, fn.__closure__)
    copy.__qualname__ = name
    opts = {k: v for k, v in dispatcher.targetoptions.items() if k in ("parallel", "nogil", "error_model", "fastmath")}
    return njit(cache=False, **opts)(copy)


def _build(F: Features):
    # Closure constants: numba reads them at compile time and prunes the branches they close.
    # Plain values only: the cache keys a closure on its pickled constants, and a captured
    # dispatcher pickles differently in every process (the variant would never load).
    ARM, WIND, FAULTS, RIGID, MISSION, METRICS, KINDS, SENSING, ACT = (
        bool(F.arm), bool(F.wind), bool(F.faults), bool(F.rigid), bool(F.mission), bool(F.metrics), bool(F.kinds),
        bool(F.sensors), bool(F.actuators))
    ADRC = _adrc_kind.CODE

    @njit_variant(f"closed_loop_{F.tag}", error_model="numpy", nogil=True)
    def closed_loop(plant, control, sens, ref, run, output, W):
        """Run the loop on its blocks (:class:`PlantBlock`, :class:`ControlBlock`,
        :class:`qmadrc.sensors.SensorBlock`, :class:`ReferenceBlock`, :class:`RunBlock`,
        :class:`Output`) and its scratch arrays ``W`` (fresh, from :func:`scratch`; from
        :data:`scratch_compiled` in a kernel); rows of the log every ``run.log_every`` periods.

        The controller, the observer and the position loop read the sensor block's measurements
        only. With ``output.want_metrics`` the channel metrics are accumulated online at every
        period. The log's columns beyond the common ones hold the arm's, the mission's, the
        measurements (``sens.log``) and then the kind's own columns. Returns the status;
        ``output.info`` (INFO_SIZE) receives the periods done, the offending state index and the
        time at which the run stopped; a non-zero ``info[INFO_STOP]`` (set from another thread)
        stops the run within POLL periods.

        Parameters
        ----------
        plant : PlantBlock
            The true plant ``P`` and the controller's model ``Pn`` (copied before the arm or
            the wind changes them: the caller's arrays are not modified).
        control : ControlBlock
            The controller vector and the channels' discrete observers.
        sens : qmadrc.sensors.SensorBlock
            What the controller measures.
        ref : ReferenceBlock
            The reference knots.
        run : RunBlock
            The initial state, the periods, the period Tc (s), the log's rate, the divergence
            limits and the noise draws.
        output : Output
            The log, the metrics and ``info``, written.
        W : Scratch
            The scratch arrays (zeros; ``W.dbuf`` at least ``sens.buffer`` columns wide).

        Returns
        -------
        int
            :data:`OK`, :data:`DIVERGED` (a state beyond its limit or non-finite, or a
            non-finite command: ``info`` says which) or :data:`INTERRUPTED` (``info[INFO_STOP]``).
        """
        P, Pn = plant.P, plant.Pn
        C, Phi, Gam = control.C, control.Phi, control.Gam
        ref_t, ref_v, ref_n = ref.t, ref.v, ref.n
        n_steps, n_sub, Tc, log_every, lim, G = run.n_steps, run.n_sub, run.Tc, run.log_every, run.limits, run.G
        log, want_metrics, met, info = output.log, output.want_metrics, output.met, output.info
        noise = sens.noise
        x = run.x0.copy()
        arm = P[L.ARM_ON] != 0.0
        ff = ARM and arm and P[L.ARM_FF] != 0.0
        gusts = P[L.GUST_N] > 0.0
        turb = P[L.TURB_ON] != 0.0
        rotor_fault = P[L.FAULT_ON] != 0.0
        sensor_fault = sens.nfault > 0
        act = P[L.ACT_ON] != 0.0
        if (ARM and arm) or (WIND and (gusts or turb)) or (RIGID and P[L.SPIN_ON] != 0.0) or (ACT and act):
            P = P.copy()  # the arm updates its mass terms in place, the wind its velocity, the rotors their speed
        if ARM and arm:
            P[L.ARM_T] = math.nan
            arm_update(0.0, P)
        TS, wv, nrm, trng = W.TS, W.wv, W.nrm, W.trng
        y_last, S, XP, Pxy = W.y_last, W.S, W.XP, W.Pxy
        Gxy, pos, K, xh = W.Gxy, W.pos, W.K, W.xh
        y, ytr, r, dr = W.y, W.ytr, W.r, W.dr
        b, fh, yh, ft = W.b, W.fh, W.yh, W.ft
        Ucmd, Ua, omega, u5 = W.Ucmd, W.Ua, W.omega, W.u5
        XC, extra, ptr, rng = W.XC, W.extra, W.ptr, W.rng
        A, g, ib, ptr_end = W.A, W.g, W.ib, W.ptr_end
        ym, held, dbuf, draw, srng = W.ym, W.held, W.dbuf, W.draw, W.srng
        abuf, wc, eff = W.abuf, W.wc, W.eff
        Upr, Wpr, Uapr = W.Upr, W.Wpr, W.Uapr
        probe = P[L.PROBE_ON] != 0.0
        probe_in = int(P[L.PROBE_IN])
        imu_on = SENSING and sens.imu[_IMU_ON] != 0.0
        if WIND and turb:
            # a stream of its own, apart from the sensor noise's even when the two seeds are equal
            trng[0] = np.uint64(int(P[L.TURB_SEED])) ^ np.uint64(0x5851F42D4C957F2D)
            for i in range(6):
                nrm[i] = gauss(trng)
            wind.turbulence_start(P, TS, nrm)
        for ch in range(4):
            y_last[ch] = x[_CH_STATE[ch]]
        # Feed-forward: the controller's model follows the true changes since t = 0.
        m0 = P[L.M]
        zg0 = P[L.ZG_TRUE]
        ix0 = P[L.IXX]
        iy0 = P[L.IYY]
        iz0 = P[L.IZZ]
        if ARM and ff:
            Pn = Pn.copy()
        pm0 = Pn[L.M]
        pzg0 = Pn[L.ZG_TRUE]
        pix0 = Pn[L.IXX]
        piy0 = Pn[L.IYY]
        piz0 = Pn[L.IZZ]
        chain = RIGID and P[L.CH_ON] != 0.0
        n_arm = (NARM + (int(P[L.CH_N]) + 9 if chain else 0)) if arm else 0
        # The rigid-body plant (qmadrc.rigid) keeps its own state beside x and writes x back.
        rigid = P[L.RIGID_ON] != 0.0
        if RIGID and rigid:
            _rigid.from_euler(x, S)
        mission = C[C_MIS_ON] != 0.0
        n_mis = NMIS if mission else 0
        n_rot = NROT if (ACT and act) else 0
        pos_every = 1
        if MISSION and mission:
            pos_every = max(1, int(C[C_MIS_EVERY]))
            position.load_observer(C, Pxy, Gxy)
            XP[0, 0] = x[L.X]
            XP[1, 0] = x[L.Y]
        shaped = False
        n_meas = 0  # the log's columns of what the controller reads: the references' slopes, the measurements
        n_rate = 0
        if SENSING:
            shaped = sens.log or sens.delay.max() > 0 or sens.hold.max() > 1
            for i in range(12):
                if sens.bias[i] != 0.0:
                    shaped = True
            for i in _OTHER:
                if noise[i] != 0.0:
                    shaped = True
            if sens.log:
                n_rate = 6 if mission else 4
                n_meas = 12 + n_rate
            srng[0] = np.uint64(sens.seed) ^ np.uint64(_STREAM2)
            if imu_on:
                shaped = True
                W.irng[0] = np.uint64(sens.seed) ^ np.uint64(_STREAM3)
        xr = 0.0
        yr = 0.0
        vxr = 0.0
        vyr = 0.0
        leg = 0.0
        keep = W.keep
        lean = keep.shape[0] > 0
        out = W.row if lean else log  # where a row is written: the log itself, or a lean log's row
        n_extra = (W.row.shape[1] if lean else log.shape[1]) - NCOL - n_arm - n_mis - n_rot - n_meas
        if n_extra > NEXTRA:
            n_extra = NEXTRA
        rng[0] = np.uint64(sens.seed)
        kind = int(C[C_KIND])
        h = Tc / n_sub
        noisy = (noise[_CH_STATE[0]] != 0.0 or noise[_CH_STATE[1]] != 0.0 or noise[_CH_STATE[2]] != 0.0
                 or noise[_CH_STATE[3]] != 0.0)
        drawn = G.shape[0] >= n_steps  # the noise drawn beforehand (noise_table), else here
        t_last = (n_steps - 1) * Tc
        # Channel and row numbers as int64 values, not literals: a literal argument compiles a callee
        # once more per value (4 copies of reference, 2 of bhat), seconds of the first run's compile.
        ALT = np.int64(3)
        ROW_X = np.int64(4)
        ROW0 = np.int64(0)  # a lean log's one row (chain_row took a Literal 0 from it: a compile of its own)
        for ch in range(4):
            y[ch] = x[_CH_STATE[ch]]
        for ch in range(3):  # constant gains; altitude's is recomputed every period
            b[ch] = bhat(ch, y, Pn, C)
            ib[ch] = 1.0 / b[ch]
        for ch in range(4):
            xh[ch, 0] = x[_CH_STATE[ch]]
            if METRICS and want_metrics:
                for i in range(4):
                    ptr_end[i] = 0
                r_final, _ = reference(ch, t_last, ref_t, ref_v, ref_n, ptr_end)
                acc_start(A, ch, x[_CH_STATE[ch]], r_final, 0.0, t_last)
        row = 0
        for k in range(n_steps):
            t = k * Tc
            if k % POLL == 0:
                info[INFO_DONE] = k
                if info[INFO_STOP] != 0.0:
                    info[INFO_BAD] = -1
                    info[INFO_TIME] = t
                    return INTERRUPTED
            # --- measure: the controller reads ym (12) and y (its four outputs) only ---
            for ch in range(4):
                y[ch] = x[_CH_STATE[ch]]
            if noisy:
                if drawn:
                    for ch in range(4):
                        g[ch] = G[k, ch]
                else:
                    noise_draws(noise, rng, g)
                for ch in range(4):
                    if noise[_CH_STATE[ch]] != 0.0:
                        y[ch] += noise[_CH_STATE[ch]] * g[ch]
            if SENSING and shaped:
                for i in _OTHER:
                    if noise[i] != 0.0:
                        draw[i] = gauss(srng)
                if imu_on:  # the gyro and the attitude filter take the true rates' and attitude's place
                    sensors_.imu(k, x, K, P[L.GRAV], y, sens, W.imu, W.irng, W.xs)
                    sensors_.shape(k, W.xs, y, sens, draw, held, dbuf, ym)
                else:
                    sensors_.shape(k, x, y, sens, draw, held, dbuf, ym)
            else:  # the quantities beyond the four outputs, exact (the outputs are written from y below)
                for i in _OTHER:
                    ym[i] = x[i]
            if FAULTS and sensor_fault:
                faults.sensors(t, sens, y, y_last, xh)
            for ch in range(4):
                ym[_CH_STATE[ch]] = y[ch]
            if WIND and (gusts or turb):
                wv[0] = 0.0
                wv[1] = 0.0
                wv[2] = 0.0
                if gusts:
                    wind.gust_velocity(t, P, wv)
                if turb:
                    wind.turbulence_output(P, TS, wv)
                    for i in range(6):
                        nrm[i] = gauss(trng)
                    wind.turbulence_advance(P, TS, nrm)
                P[L.WV_X] = wv[0]
                P[L.WV_Y] = wv[1]
                P[L.WV_Z] = wv[2]
            if ARM and ff:
                Pn[L.M] = pm0 + (P[L.M] - m0)
                Pn[L.ZG_TRUE] = pzg0 + (P[L.ZG_TRUE] - zg0)
                Pn[L.IXX] = pix0 + (P[L.IXX] - ix0)
                Pn[L.IYY] = piy0 + (P[L.IYY] - iy0)
                Pn[L.IZZ] = piz0 + (P[L.IZZ] - iz0)
                derive_inertial(Pn)
                for ch in range(3):
                    b[ch] = bhat(ch, y, Pn, C)
                    ib[ch] = 1.0 / b[ch]
            # Roll, pitch and yaw have constant input gains (set before the loop, or just above
            # with feed-forward); altitude's depends on G(z) and the tilt.
            b[3] = bhat(ALT, y, Pn, C)
            ib[3] = 1.0 / b[3]
            for ch in range(4):
                r[ch], dr[ch] = reference(ch, t, ref_t, ref_v, ref_n, ptr)
            if MISSION and mission:
                # The position loop sets the roll and pitch references (their slopes taken as 0).
                xr, vxr = reference(ROW_X, t, ref_t, ref_v, ref_n, ptr)
                yr, vyr = reference(ROW_X + 1, t, ref_t, ref_v, ref_n, ptr)
                leg, _ = reference(ROW_X + 2, t, ref_t, ref_v, ref_n, ptr)
                if k % pos_every == 0:  # the outer loop at its own rate, its set-points held between
                    position.command(C, XP, Pxy, Gxy, ym, xr, vxr, yr, vyr, y[2], Pn[L.GRAV], pos)
                r[0] = pos[0]
                r[1] = pos[1]
                dr[0] = 0.0
                dr[1] = 0.0
            for ch in range(4):
                eso_correct(xh, Gam, ch, y[ch])
            if KINDS:
                ctl.command(kind, C, XC, xh, ym, r, dr, ib, Pn, Tc, Ucmd)
            elif kind == ADRC:  # the paper's two kinds, called directly: neither has after() or log()
                _adrc_kind.command(C, XC, xh, ym, r, dr, ib, Pn, Tc, Ucmd)
            else:
                _off_kind.command(C, XC, xh, ym, r, dr, ib, Pn, Tc, Ucmd)
            # A non-finite command (an estimate gone to inf) would be clipped into a finite-looking
            # rotor speed: stop here and report it.
            if not (abs(Ucmd[0]) < math.inf and abs(Ucmd[1]) < math.inf and abs(Ucmd[2]) < math.inf
                    and abs(Ucmd[3]) < math.inf):
                for i in range(4):
                    if not abs(Ucmd[i]) < math.inf:
                        info[INFO_BAD] = 12 + i
                        info[INFO_VALUE] = Ucmd[i]
                info[INFO_DONE] = k
                info[INFO_TIME] = t
                return DIVERGED
            wr = mix(Ucmd, P, omega, Ua)
            wp, up = omega, Ua  # the rotor speeds and inputs the plant is given
            if ACT and probe:  # a sine at the plant's input that the controller does not know of (Ua stays its own)
                for i in range(4):
                    Upr[i] = Ua[i]
                Upr[probe_in] += P[L.PROBE_AMP] * math.sin(P[L.PROBE_W] * t)
                wr = mix(Upr, P, Wpr, Uapr)
                wp, up = Wpr, Uapr
            if ACT and act:  # the rotors follow their command (the plant's input is set per RK4 step below)
                _act.command(k, P, wp, abuf, wc)
            else:
                for i in range(4):
                    u5[i] = up[i]
                u5[4] = wr
                if FAULTS and rotor_fault:  # the plant gets what the rotors give; the controller keeps its belief Ua
                    faults.rotor_inputs(t, wp, P, u5)
            if KINDS:
                ctl.after(kind, C, XC, ym, r, dr, Ucmd, Ua, b, Tc)
            logging = log_every > 0 and k % log_every == 0
            o = ROW0 if lean else row
            if logging:
                # Indexed writes, not a row view: a view costs a reference-count update per row.
                out[o, 0] = t
                for i in range(12):
                    out[o, 1 + i] = x[i]
                for ch in range(4):
                    j = _COL_EST + 4 * ch
                    out[o, j] = xh[ch, 0]
                    out[o, j + 1] = xh[ch, 1]
                    out[o, j + 2] = xh[ch, 2]
                    out[o, _COL_REF + ch] = r[ch]
                for i in range(4):
                    out[o, _COL_U + i] = Ua[i]
                    out[o, _COL_U + 4 + i] = Ucmd[i]
                    out[o, _COL_U + 8 + i] = omega[i]
                if ARM and arm:
                    out[o, NCOL] = P[L.ARM_D1]
                    out[o, NCOL + 1] = P[L.M]
                    out[o, NCOL + 2] = P[L.ZG_TRUE]
                    out[o, NCOL + 3] = P[L.IXX]
                    out[o, NCOL + 4] = P[L.IYY]
                    out[o, NCOL + 5] = P[L.IZZ]
                    out[o, NCOL + 6] = P[L.ARM_MP]
                    if chain:
                        _rigid.chain_row(S, P, out, o, NCOL + NARM)
                if MISSION and mission:
                    out[o, NCOL + n_arm] = xr
                    out[o, NCOL + n_arm + 1] = yr
                    out[o, NCOL + n_arm + 2] = leg
                if ACT and act:
                    for i in range(4):
                        out[o, NCOL + n_arm + n_mis + i] = P[L.ACT_W + i]
                if SENSING and n_meas > 0:
                    j = NCOL + n_arm + n_mis + n_rot
                    for ch in range(4):
                        out[o, j + ch] = dr[ch]
                    if n_rate > 4:
                        out[o, j + 4] = vxr
                        out[o, j + 5] = vyr
                    for i in range(12):
                        out[o, j + n_rate + i] = ym[i]
                if KINDS and n_extra > 0:
                    ctl.log(kind, XC, extra)
                    for i in range(n_extra):
                        out[o, NCOL + n_arm + n_mis + n_rot + n_meas + i] = extra[i]
            for ch in range(4):
                fh[ch] = xh[ch, 2]
                yh[ch] = xh[ch, 0]
                ytr[ch] = x[_CH_STATE[ch]]
                eso_predict(xh, Phi, Gam, ch, b[ch] * Ua[_CH_U[ch]], y[ch])
            for j in range(n_sub):
                if ACT and act:
                    _act.advance(t + j * h, P, wc, h, u5, eff)
                if RIGID and rigid:
                    _rigid.step(t + j * h, S, u5, P, h, K)
                elif ARM:
                    rk4_step(t + j * h, x, u5, P, h, K)
                else:
                    rk4_step_no_arm(t + j * h, x, u5, P, h, K)
                if j == 0:
                    # The first RK4 stage is the acceleration at the tick with the applied input:
                    # the true total disturbance is that minus bhat * u.
                    for ch in range(4):
                        ft[ch] = K[_CH_STATE[ch] + 1] - b[ch] * Ua[_CH_U[ch]]
            if RIGID and rigid:
                _rigid.to_euler(S, x)
            if logging:
                for ch in range(4):
                    out[o, _COL_EST + 4 * ch + 3] = ft[ch]
                if lean:
                    for c in range(keep.shape[0]):
                        log[row, c] = out[0, keep[c]]
                row += 1
            if METRICS and want_metrics:
                for ch in range(4):
                    acc_update(A, ch, k, t, ytr[ch], r[ch], yh[ch], fh[ch], ft[ch], Ua[_CH_U[ch]])
            bad = diverged(x, lim)
            if bad >= 0:
                info[INFO_DONE] = k + 1
                info[INFO_BAD] = bad
                info[INFO_VALUE] = x[bad]
                info[INFO_TIME] = (k + 1) * Tc
                return DIVERGED
        if METRICS and want_metrics:
            for ch in range(4):
                acc_finish(A, ch, met[ch])
        info[INFO_DONE] = n_steps
        info[INFO_BAD] = -1
        info[INFO_TIME] = n_steps * Tc
        return OK

    return closed_loop


closed_loop = kernel(ALL)


def any_loaded() -> bool:
    """Whether this process has compiled or loaded a closed-loop kernel yet."""
    return any(k.signatures for k in _kernels.values())


def log_rows(n_steps: int, log_every: int) -> int:
    """The rows of the log of a run of ``n_steps`` periods, logging every ``log_every``.

    Parameters
    ----------
    n_steps : int
        Control periods (done, or in all).
    log_every : int
        A row every ``log_every`` periods, the first at t = 0 (0 or less: no log).

    Returns
    -------
    int
    """
    return 0 if log_every <= 0 else (n_steps + log_every - 1) // log_every


# Runs longer than this many plant steps (about 0.2 s) run in a worker thread, so that Ctrl-C
# and SIGTERM are handled while the compiled loop runs, and progress can be shown.
_THREAD_STEPS = 500_000


def run(problem: Compiled, scenario=None, progress=None, online_metrics: bool | None = None):
    """Run a compiled problem; raise :class:`SimulationDiverged` rather than return bad numbers.

    A run that does not log every period gets its channel metrics online, at full rate
    (``online_metrics=True`` asks for them with a full log too: ``Result.online_metrics``).
    ``progress``: a callable ``progress(periods_done, periods_total)`` called about every
    0.5 s during a long run. A long run stops on KeyboardInterrupt (Ctrl-C) within
    milliseconds, re-raising it.

    Parameters
    ----------
    problem : Compiled
        The problem (:meth:`qmadrc.scenario.Scenario.compile`).
    scenario : qmadrc.scenario.Scenario, optional
        The scenario it was compiled from: kept in the result, and checked for the validity
        warning (:func:`validity_message`); None: neither.
    progress : callable, optional
        ``progress(periods_done, periods_total)``, called about every 0.5 s by a run of
        500,000 plant steps or more (the others run in the calling thread and call nothing).
    online_metrics : bool, optional
        Accumulate the channel metrics online; default: when the log is not every period.

    Returns
    -------
    qmadrc.result.Result
        The log (columns :attr:`Compiled.columns`), with the online metrics if accumulated.

    Raises
    ------
    SimulationDiverged
        If a state leaves its limit or a command is non-finite; it carries the log up to the
        divergence and the likely causes (:func:`diverged_error`).
    KeyboardInterrupt
        If interrupted during a long run (the kernel is stopped first).

    Warns
    -----
    ScenarioWarning
        If the attitude left ``simulation.validity_angle_deg`` (:func:`validity_message`).
    """
    from .result import Result

    cp = problem
    nrow = log_rows(cp.n_steps, cp.log_every)
    cols = cp.columns
    log = np.empty((nrow, len(cols)))
    met = np.full((4, NMET), np.nan)
    online = cp.log_every != 1 if online_metrics is None else bool(online_metrics)
    info = np.zeros(INFO_SIZE)
    args = cp.blocks(log, met, info, online) + (scratch(delay=cp.sensors.buffer),)
    loop = kernel(cp.features(online), None if controllers.builtin(cp.kind) else controllers.REGISTRY[cp.kind])
    if cp.n_steps * cp.n_sub < _THREAD_STEPS:
        status = loop(*args)
    else:
        status = _run_in_thread(loop, args, info, cp.n_steps, progress)
    if status == DIVERGED:  # with the log up to it (the rows the kernel wrote: every period it finished)
        raise diverged_error(info, cp.P, cp.sensors, Result(log[:log_rows(int(info[INFO_DONE]), cp.log_every)], cols,
                                                      scenario=scenario))
    msg = validity_message(log, scenario) if scenario is not None else None
    if msg:
        import warnings

        from ..errors import ScenarioWarning

        warnings.warn(msg, ScenarioWarning, stacklevel=2)
    return Result(log, cols, scenario=scenario, metrics=met if online else None, warnings=[msg] if msg else ())


def validity_message(log, scenario) -> str | None:
    """The warning for a run whose attitude left the range where the paper's Euler-rate model
    holds (``simulation.validity_angle_deg``), with the largest angle reached (at the log's rate),
    or None.

    Parameters
    ----------
    log : ndarray, shape (rows, columns)
        The run's log (its phi and theta columns are read).
    scenario : qmadrc.scenario.Scenario
        The run's scenario (its ``simulation.validity_angle_deg``; a rigid-body plant has no
        such limit).

    Returns
    -------
    str or None
    """
    if len(log) == 0 or getattr(scenario, "plant", None) is not None and scenario.plant.model == "rigid_body":
        return None  # the rigid body has no Euler-rate approximation to leave
    lim = scenario.simulation.validity_angle_deg
    peak = float(np.max(np.abs(log[:, 1 + L.PHI]))), float(np.max(np.abs(log[:, 1 + L.THETA])))
    worst = max(peak)
    if not math.degrees(worst) > lim:
        return None
    which = "phi" if peak[0] >= peak[1] else "theta"
    k = int(np.argmax(np.abs(log[:, 1 + (L.PHI if which == "phi" else L.THETA)])))
    return (f"|{which}| reached {math.degrees(worst):.3g} deg at t = {log[k, 0]:.4g} s, beyond "
            f"simulation.validity_angle_deg = {lim:g}: the paper's Euler-rate model (Eq. 11) drifts "
            f"from a rigid body there (about 2 deg of attitude error at 15 deg, 8 deg at 30)")


def _run_in_thread(loop, args, info, n_steps, progress):
    import threading

    box = []

    def work():
        try:
            box.append(loop(*args))
        except BaseException as e:  # noqa: BLE001 - handed to the caller's thread
            box.append(e)

    th = threading.Thread(target=work, name="qmadrc-run", daemon=True)
    th.start()
    try:
        while th.is_alive():
            th.join(0.5)
            if progress is not None and th.is_alive():
                progress(int(info[INFO_DONE]), n_steps)
    except BaseException:
        info[INFO_STOP] = 1.0
        th.join()
        raise
    if isinstance(box[0], BaseException):
        raise box[0]
    if box[0] == INTERRUPTED:
        raise KeyboardInterrupt
    return box[0]


def likely_causes(t: float, P=None, sens=None) -> list[str]:
    """Faults, wind additions and payload events at work before ``t`` in the packed arrays: what a
    divergence report names first (a run with none of them points at the gains and the model).

    Sensor faults under way before ``t`` are named too.

    Parameters
    ----------
    t : float
        The time the run stopped, s.
    P : ndarray, optional
        The true plant's packed parameters (rotor faults, gusts, turbulence, payloads).
    sens : qmadrc.sensors.SensorBlock, optional
        The sensor block (sensor faults).

    Returns
    -------
    list of str
        One phrase per cause, empty if none.
    """
    out = []
    if P is not None:
        for i in range(4):
            if P[L.FAULT_ON] and P[L.ROTOR_T0 + i] <= t:
                out.append(f"rotor {i + 1} at {100 * P[L.ROTOR_EFF + i]:.3g} % efficiency from "
                           f"{P[L.ROTOR_T0 + i]:g} s")
        for i in range(int(P[L.GUST_N])):
            j = L.GUST + 4 * i
            if P[j + 2] <= t:
                out.append(f"a {P[j + 1]:g} m/s gust along {'xyz'[int(P[j]) % 3]} from {P[j + 2]:g} s")
        if P[L.TURB_ON]:
            out.append("Dryden turbulence")
        if P[L.ARM_ON]:  # payloads grasped (and released) before t: a mass the controller may not know of
            k0 = int(P[L.CH_PL0]) if P[L.CH_ON] else L.ARM_PROGRAM + 2 * int(P[L.ARM_NK])
            for j in range(int(P[L.ARM_NPL])):
                m, grasp, release = P[k0 + 3 * j:k0 + 3 * j + 3]
                if grasp <= t:
                    out.append(f"the {m:g} kg payload[{j}] grasped at {grasp:g} s"
                               + (f" and released at {release:g} s" if release <= t else ""))
    if sens is not None:
        for j in range(int(sens.nfault)):
            ch, code, start, _ = sens.faults[j]
            if start <= t:
                kind = "frozen" if code == 1.0 else "dropped"
                out.append(f"the {NAMES[int(ch)]} measurement {kind} from {start:g} s")
    return out


def diverged_error(info, P=None, sens=None, result=None) -> SimulationDiverged:
    """The :class:`SimulationDiverged` of a run that stopped with ``info`` (INFO_SIZE), with the
    likely causes found in the packed ``P`` and the sensor block ``sens`` and the log up to the
    divergence (``result``), if given.

    Parameters
    ----------
    info : ndarray, shape (INFO_SIZE,)
        The kernel's report of the run (:class:`Output`).
    P : ndarray, optional
        The true plant's packed parameters, for :func:`likely_causes`.
    sens : qmadrc.sensors.SensorBlock, optional
        The sensor block, for :func:`likely_causes`.
    result : qmadrc.result.Result, optional
        The log up to the divergence, carried by the error.

    Returns
    -------
    SimulationDiverged
        Not raised: the caller raises it (its message names the state or command, the time and
        the likely causes).
    """
    i = int(info[INFO_BAD])
    t = float(info[INFO_TIME])
    value = float(info[INFO_VALUE])
    causes = likely_causes(t, P, sens)
    cause = f"; likely cause: {', '.join(causes)}" if causes else ""
    if i >= 12:
        return SimulationDiverged(
            f"simulation diverged at t = {t:.4g} s: the command U{i - 11}_cmd is non-finite (the controller's "
            f"estimate or gain blew up: check the controller gains and the vehicle's model){cause}",
            t, f"U{i - 11}_cmd", value=value, causes=causes, result=result)
    return SimulationDiverged(
        f"simulation diverged at t = {t:.4g} s: state '{L.STATE_NAMES[i]}' is non-finite "
        f"or beyond its limit (see [simulation] divergence limits){cause}",
        t, L.STATE_NAMES[i], value=value, causes=causes, result=result)
