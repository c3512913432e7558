"""Batch simulation: many scenarios in one compiled call, in parallel across cores.

>>> import numpy as np
>>> from qmadrc.scenario import paper
>>> from qmadrc.batch import simulate_batch, sweep
>>> base = paper().updated({"simulation": {"duration": 2.0}})
>>> runs = sweep(base, {"vehicle.mass": np.linspace(1.6, 2.4, 20)})
>>> out = simulate_batch(runs, log="metrics")
>>> out.metrics.shape                  # (members, 4 channels, NMET = 12 metrics)
(20, 4, 12)
>>> bool(out.ok.all())
True

Members are independent: each runs the same kernel as :func:`qmadrc.engine.run` on its own
arrays, so a batch member equals the single run bit for bit, whatever the thread count. A
member that diverges is reported as failed and the others keep their results. A member that
cannot be compiled (a bad parameter) is bad input, not a run-time outcome: the whole batch is
refused with a :class:`~qmadrc.errors.ScenarioError` naming it (``members[i]: ...``) before
anything runs, rather than silently dropping it and returning a batch whose indices no
longer match what was asked for.
"""

from __future__ import annotations

import math
import numbers
import sys
import time
from collections import Counter
from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence

import numba
import numpy as np
from numba import njit, prange

from ..blocks import _layout as L
from . import engine
from ..control import kinds as controllers
from ..blocks.channels import STATE
from .engine import ControlBlock, Output, PlantBlock, ReferenceBlock, RunBlock, scratch_compiled
from .engine import closed_loop as _loop
from ..blocks.sensors import SensorBlock
from ..errors import ParameterError, ScenarioError, SimulationDiverged
from .metrics import METRIC_NAMES, NMET, metrics_dict
from .result import Result
from ..config.scenario import Scenario

LOG_MODES = ("metrics", "decimated", "full")
DEFAULT_MAX_LOG_BYTES = 2 * 1024**3


@njit(cache=True, parallel=True, nogil=True)  # nogil: a campaign builds its next chunk meanwhile
def _batch_kernel(P, Pn, C, Phi, Gam, X0, RT, RV, RN, NS, NSUB, TC, LE, LIM, SENS, NT, TI, LOG, want_metrics, MET,
                  INFO, STATUS):
    """Every member i of the stacked blocks through the closed loop (each on its own arrays, so a
    member's numbers do not depend on the batch, the thread count or the order)."""
    noise, bias, hold, delay, faults, nfault, seed, slog, imu = SENS
    for i in prange(P.shape[0]):
        G = NT[TI[i]] if TI[i] >= 0 else NT[0, :0]
        sens = SensorBlock(noise[i], bias[i], hold[i], delay[i], faults[i], nfault[i], seed[i], slog[i], imu[i])
        STATUS[i] = _loop(PlantBlock(P[i], Pn[i]), ControlBlock(C[i], Phi[i], Gam[i]), sens,
                          ReferenceBlock(RT[i], RV[i], RN[i]), RunBlock(X0[i], NS[i], NSUB[i], TC[i], LE[i], LIM[i], G),
                          Output(LOG[i], want_metrics, MET[i], INFO[i]),
                          scratch_compiled(0, TI[:0], delay[i].max() + 1))  # (no columns kept: the full log)


_batch_kernels: dict = {}


def batch_kernel(kind=None):
    """The batch kernel for members of the built-in kinds (None), or of a plug-in kind's module
    (compiled in this process, with that kind's loop: :func:`qmadrc.engine.kernel`).

    Parameters
    ----------
    kind : module, optional
        A plug-in kind's module (:func:`qmadrc.controllers.register`); None: the built-in kinds'
        kernel (cached on disk).

    Returns
    -------
    numba dispatcher
        Built once per kind and process.
    """
    if kind is None:
        return _batch_kernel
    if kind.NAME not in _batch_kernels:
        _batch_kernels[kind.NAME] = engine.rebind(_batch_kernel, f"batch_kernel_{kind.NAME}",
                                                  _loop=engine.kernel_for(kind))
    return _batch_kernels[kind.NAME]


def kernel_groups(st: "Stacked") -> list:
    """Members of ``st`` by the kernel they need: [(kind module or None, member indices)], the
    built-in kinds sharing one group.

    Parameters
    ----------
    st : Stacked
        The members.

    Returns
    -------
    list of (module or None, ndarray of int64)
        A plug-in kind's module (None: the built-in kinds) and its members' indices, in the
        order the groups first appear.
    """
    kinds = st.C[:, engine.C_KIND].astype(np.int64)
    groups: dict = {}
    for i, k in enumerate(kinds.tolist()):
        name = controllers.name_of(k)
        key = None if controllers.builtin(name) else name
        groups.setdefault(key, []).append(i)
    return [(None if k is None else controllers.REGISTRY[k], np.array(ix, dtype=np.int64)) for k, ix in groups.items()]


@lru_cache(maxsize=32)  # 320 kB each at 10,000 periods
def _noise_table(seed: int, mask: tuple, n_steps: int) -> np.ndarray:
    noise = np.zeros(12)
    noise[list(STATE)] = mask
    G = engine.noise_table(noise, seed, n_steps)
    G.flags.writeable = False
    return G


def _pad(rows) -> np.ndarray:
    """Parameter vectors stacked; an arm's program makes some longer (zeros after a shorter one)."""
    n = max(len(r) for r in rows)
    out = np.zeros((len(rows), n))
    for i, r in enumerate(rows):
        out[i, :len(r)] = r
    return out


@dataclass
class Stacked:
    """Compiled problems stacked member-wise (the batch kernel's input).

    Row ``i`` of every field is member ``i``'s (:class:`qmadrc.engine.Compiled`'s field of the
    same meaning; ``n`` members).

    Parameters
    ----------
    P, Pn : ndarray, shape (n, p)
        The true plants' and the controllers' models' packed parameters (zeros after a shorter
        vector: an arm's program makes some longer).
    C : ndarray, shape (n, C_SIZE)
        The controller vectors.
    Phi, Gam : ndarray, shape (n, 4, 3, 3)
        The channels' discrete observers.
    X0 : ndarray, shape (n, 12)
        The initial states (rad, rad/s, m, m/s).
    RT, RV : ndarray, shape (n, NREF, K)
        The reference knots' times (s) and values, padded with each row's last knot.
    RN : ndarray of int64, shape (n, NREF)
        Knots used per row.
    NS : ndarray of int64, shape (n,)
        Control periods.
    NSUB : ndarray of int64, shape (n,)
        RK4 steps per control period.
    TC : ndarray, shape (n,)
        Control periods, s.
    LIM : ndarray, shape (n, 4)
        Divergence limits: |phi|, |theta| (rad), rates (rad/s), speeds (m/s), distances (m).
    SN : ndarray, shape (n, 12)
        Sensor noise standard deviations, state order.
    SB : ndarray, shape (n, 12)
        Sensor biases, state order.
    SH : ndarray of int64, shape (n, 12)
        Sampling: control periods between samples.
    SD : ndarray of int64, shape (n, 12)
        Transport delays, control periods.
    SF : ndarray, shape (n, NSF, 4)
        Sensor faults (:attr:`qmadrc.sensors.SensorBlock.faults`).
    SNF : ndarray of int64, shape (n,)
        Sensor fault rows in use.
    SEED : ndarray of int64, shape (n,)
        The noise seeds.
    SLOG : ndarray of bool, shape (n,)
        Log the measurements.
    SIMU : ndarray, shape (n, qmadrc.sensors.NIMU)
        The inertial unit's and the position sensor's settings.
    """

    P: np.ndarray
    Pn: np.ndarray
    C: np.ndarray
    Phi: np.ndarray
    Gam: np.ndarray
    X0: np.ndarray
    RT: np.ndarray
    RV: np.ndarray
    RN: np.ndarray
    NS: np.ndarray
    NSUB: np.ndarray
    TC: np.ndarray
    LIM: np.ndarray  # (n, 4) divergence limits
    # The sensor blocks, field by field (qmadrc.sensors.SensorBlock)
    SN: np.ndarray  # (n, 12) noise
    SB: np.ndarray  # (n, 12) bias
    SH: np.ndarray  # (n, 12) int64 hold periods
    SD: np.ndarray  # (n, 12) int64 delay periods
    SF: np.ndarray  # (n, NSF, 4) sensor faults
    SNF: np.ndarray  # (n,) int64 sensor faults in use
    SEED: np.ndarray  # (n,) int64 noise seeds
    SLOG: np.ndarray  # (n,) bool log the measurements
    SIMU: np.ndarray  # (n, NIMU) the inertial unit and the position sensor

    def __len__(self) -> int:
        return self.P.shape[0]

    @classmethod
    def of(cls, problems: Sequence[engine.Compiled]) -> "Stacked":
        """The problems stacked, in their order.

        Parameters
        ----------
        problems : sequence of qmadrc.engine.Compiled
            At least one; all with the same number of reference rows.

        Returns
        -------
        Stacked
        """
        n = len(problems)
        K = max(p.ref_t.shape[1] for p in problems)
        nr = problems[0].ref_t.shape[0]
        RT = np.empty((n, nr, K))
        RV = np.empty((n, nr, K))
        for i, p in enumerate(problems):
            k = p.ref_t.shape[1]
            RT[i, :, :k], RT[i, :, k:] = p.ref_t, p.ref_t[:, -1:]
            RV[i, :, :k], RV[i, :, k:] = p.ref_v, p.ref_v[:, -1:]
        return cls(
            P=_pad([p.P for p in problems]), Pn=_pad([p.Pn for p in problems]),
            C=np.stack([p.C for p in problems]), Phi=np.stack([p.Phi for p in problems]),
            Gam=np.stack([p.Gam for p in problems]), X0=np.stack([p.x0 for p in problems]),
            RT=RT, RV=RV, RN=np.stack([p.ref_n for p in problems]),
            NS=np.array([p.n_steps for p in problems], dtype=np.int64),
            NSUB=np.array([p.n_sub for p in problems], dtype=np.int64),
            TC=np.array([p.Tc for p in problems]), LIM=np.stack([p.limits for p in problems]),
            SN=np.stack([p.sensors.noise for p in problems]), SB=np.stack([p.sensors.bias for p in problems]),
            SH=np.stack([p.sensors.hold for p in problems]), SD=np.stack([p.sensors.delay for p in problems]),
            SF=np.stack([p.sensors.faults for p in problems]),
            SNF=np.array([p.sensors.nfault for p in problems], dtype=np.int64),
            SEED=np.array([p.seed for p in problems], dtype=np.int64),
            SLOG=np.array([bool(p.sensors.log) for p in problems], dtype=np.bool_),
            SIMU=np.stack([p.sensors.imu for p in problems]))

    @property
    def sensors(self) -> tuple:
        """The sensor blocks as the kernels take them (a tuple of the stacked fields)."""
        return (self.SN, self.SB, self.SH, self.SD, self.SF, self.SNF, self.SEED, self.SLOG, self.SIMU)

    def sensor(self, i: int) -> SensorBlock:
        """Member ``i``'s sensor block.

        Parameters
        ----------
        i : int
            The member's index.

        Returns
        -------
        qmadrc.sensors.SensorBlock
        """
        return SensorBlock(self.SN[i], self.SB[i], self.SH[i], self.SD[i], self.SF[i], np.int64(self.SNF[i]),
                           np.int64(self.SEED[i]), bool(self.SLOG[i]), self.SIMU[i])

    def take(self, sl) -> "Stacked":
        """The members ``sl`` (a slice or an index array).

        Parameters
        ----------
        sl : slice or ndarray of int
            The members to take.

        Returns
        -------
        Stacked
            Views for a slice, copies for an index array.
        """
        return Stacked(**{k: getattr(self, k)[sl] for k in self.__dataclass_fields__})

    def noise_tables(self) -> tuple:
        """Sensor noise drawn once for the members that share it: ``(NT, TI)``, the tables
        (k, periods, 4) and each member's row of them (-1: it draws its own in the kernel).

        Members share their draws when they have the same seed, noisy channels and length (a
        tuner's designs, a gain sweep); a campaign's members, each with its own seed, share
        none. Tables stay cached for the next call with the same members (a tuner's next
        iteration).
        """
        mask = self.SN[:, list(STATE)] != 0.0
        keys = [(int(s), tuple(m), int(k)) for s, m, k in zip(self.SEED, mask.tolist(), self.NS)]
        count = Counter(keys)
        shared = {key: j for j, key in enumerate(k for k, c in count.items() if c > 1 and any(k[1]))}
        TI = np.array([shared.get(key, -1) for key in keys], dtype=np.int64)
        if not shared:
            return np.zeros((1, 0, 4)), TI
        NT = np.zeros((len(shared), max(key[2] for key in shared), 4))
        for key, j in shared.items():
            NT[j, :key[2]] = _noise_table(*key)
        return NT, TI


@dataclass
class BatchResult:
    """Outcome of a batch: per-member status, metrics and (if logged) time series.

    Parameters
    ----------
    status : ndarray of int64, shape (N,)
        :data:`qmadrc.engine.OK` or :data:`qmadrc.engine.DIVERGED` per member.
    info : ndarray, shape (N, INFO_SIZE)
        The kernel's report per member (:class:`qmadrc.engine.Output`): periods done, the
        offending state (-1: none), the stop time (s), the stop flag, the offending value.
    metrics : ndarray, shape (N, 4, NMET)
        The channel metrics (:data:`qmadrc.metrics.METRIC_NAMES`); NaN rows for failed members.
    logs : ndarray, shape (N, rows, columns), or None
        The time series, as wide as the widest member's columns (None: ``log="metrics"``).
    kinds : ndarray of int64, shape (N,)
        Controller kind codes (a kind's own columns follow the common ones).
    arms : ndarray of bool, shape (N,)
        A member with an arm or payloads logs the arm's columns.
    missions : ndarray of bool, shape (N,)
        A member flying a mission logs the mission's columns.
    measured : ndarray of bool, shape (N,)
        A member with ``[sensors] log = true`` logs its measurements.
    chains : ndarray of int64, shape (N,)
        The links of each member's arm chain on the rigid plant (0: none); their columns follow
        the arm's.
    rotors : ndarray of bool, shape (N,)
        A member with rotor dynamics (``[actuators]``) logs its rotors' true speeds.
    rows : ndarray of int64, shape (N,)
        Valid log rows per member.
    scenarios : list of qmadrc.scenario.Scenario, or None
        The members' scenarios (None: the batch was given a :class:`Stacked`).
    wall_time : float
        The compiled calls' wall time, s.
    steps : int
        Closed-loop periods simulated in all.
    """

    status: np.ndarray  # (N,) engine.OK or engine.DIVERGED
    info: np.ndarray  # (N, engine.INFO_SIZE): periods done, offending state (-1), stop time, stop flag
    metrics: np.ndarray  # (N, 4, NMET); NaN rows for failed members
    logs: np.ndarray | None  # (N, rows, columns) or None: the widest member's columns
    kinds: np.ndarray  # (N,) controller kind codes (a kind's own columns follow the common ones)
    arms: np.ndarray  # (N,) bool: a member with an arm or payloads logs the arm's columns
    missions: np.ndarray  # (N,) bool: a member flying a mission logs the mission's columns
    measured: np.ndarray  # (N,) bool: a member with [sensors] log = true logs its measurements
    chains: np.ndarray  # (N,) int: the links of a member's chain (rigid plant), whose columns follow the arm's
    rotors: np.ndarray  # (N,) bool: a member with rotor dynamics logs its rotors' speeds
    rows: np.ndarray  # (N,) valid log rows per member
    scenarios: list | None
    wall_time: float
    steps: int  # closed-loop periods simulated in all

    @property
    def ok(self) -> np.ndarray:
        """Per member, whether it ran to the end: ``status == OK``, shape (N,)."""
        return self.status == engine.OK

    def failures(self) -> list[tuple[int, str]]:
        """(member index, message) for every member that diverged."""
        return [(int(i), str(engine.diverged_error(self.info[i]))) for i in np.flatnonzero(~self.ok)]

    def metrics_of(self, i: int) -> dict:
        """Member ``i``'s metrics as ``{channel: {metric: value}}`` (None where undefined).

        Parameters
        ----------
        i : int
            The member's index.

        Returns
        -------
        dict
        """
        return metrics_dict(self.metrics[i])

    def metric(self, channel: str, name: str) -> np.ndarray:
        """One metric of one channel across the batch, shape (N,).

        Parameters
        ----------
        channel : str
            ``"roll"``, ``"pitch"``, ``"yaw"`` or ``"altitude"``.
        name : str
            One of :data:`qmadrc.metrics.METRIC_NAMES`.

        Returns
        -------
        ndarray, shape (N,)
            A view of :attr:`metrics` (NaN for failed members).

        Raises
        ------
        ValueError
            If ``channel`` or ``name`` is unknown.
        """
        return self.metrics[:, list(engine.CHANNELS).index(channel), METRIC_NAMES.index(name)]

    def result(self, i: int) -> Result:
        """Member i's time series; raises SimulationDiverged for a failed member.

        Parameters
        ----------
        i : int
            The member's index.

        Returns
        -------
        qmadrc.result.Result
            Its valid rows and its own columns, copied.

        Raises
        ------
        SimulationDiverged
            If the member diverged.
        ValueError
            If the batch logged metrics only (``log="metrics"``).
        """
        if self.status[i] != engine.OK:
            raise engine.diverged_error(self.info[i])
        if self.logs is None:
            raise ValueError("this batch logged metrics only (log='metrics'): no time series")
        sc = self.scenarios[i] if self.scenarios is not None else None
        cols = self.columns(i)
        return Result(self.logs[i, : self.rows[i], : len(cols)].copy(), cols, scenario=sc)

    def columns(self, i: int) -> tuple:
        """Member i's logged columns (its kind's, arm's, chain's, mission's and measurements').

        Parameters
        ----------
        i : int
            The member's index.

        Returns
        -------
        tuple of str
        """
        return engine.columns(int(self.kinds[i]), bool(self.arms[i]), bool(self.missions[i]), bool(self.measured[i]),
                              int(self.chains[i]), bool(self.rotors[i]))


def run_kernel(s: Stacked, LE, LOG, MET, INFO, STATUS) -> None:
    """The members of ``s`` through their batch kernel(s), into ``LOG``, ``MET``, ``INFO``, ``STATUS``
    (one call for the built-in kinds; a plug-in kind's members in a call of their own).

    Parameters
    ----------
    s : Stacked
        The members.
    LE : ndarray of int64
        Log every LE[i] periods (0: no log).
    LOG, MET, INFO, STATUS : ndarray
        The outputs, (n, rows, columns), (n, 4, NMET), (n, INFO_SIZE), (n,).
    """
    groups = kernel_groups(s)
    for kind, ix in groups:
        whole = len(groups) == 1
        part = s if whole else s.take(ix)
        NT, TI = part.noise_tables()
        out = (LOG, MET, INFO, STATUS) if whole else (LOG[ix], MET[ix], INFO[ix], STATUS[ix])
        batch_kernel(kind)(part.P, part.Pn, part.C, part.Phi, part.Gam, part.X0, part.RT, part.RV, part.RN, part.NS,
                           part.NSUB, part.TC, LE if whole else LE[ix], part.LIM, part.sensors, NT, TI,
                           out[0], True, out[1], out[2], out[3])
        if not whole:
            LOG[ix], MET[ix], INFO[ix], STATUS[ix] = out


def sweep(base: Scenario, columns: dict) -> list[Scenario]:
    """Scenarios from ``base``, member i taking ``values[i]`` for each dotted key.

    The controller's model of the vehicle is pinned to ``base``'s first (:meth:`Scenario.pinned`):
    a sweep over ``vehicle.*`` changes the true vehicle only, and the controller keeps believing
    the base vehicle, unless the sweep names ``controller.model.*`` keys.

    Parameters
    ----------
    base : qmadrc.scenario.Scenario
        The scenario the members start from.
    columns : dict of str to sequence
        ``{dotted key: values}``, all of one length N (``"vehicle.mass"``,
        ``"controller.kp.roll"``); a NumPy scalar is taken as its Python value.

    Returns
    -------
    list of qmadrc.scenario.Scenario
        N scenarios (empty for an empty ``columns``), each validated as
        :meth:`Scenario.updated` validates.

    Raises
    ------
    ParameterError
        If the sequences' lengths differ.
    ScenarioError
        If a key or a value is refused (:meth:`Scenario.updated`).

    >>> from qmadrc.scenario import paper
    >>> ms = sweep(paper(), {"vehicle.mass": [1.8, 2.0], "controller.kp.roll": [80, 90]})
    >>> [(m.vehicle.mass, m.controller.kp["roll"]) for m in ms]
    [(1.8, 80.0), (2.0, 90.0)]
    """
    lengths = {k: len(v) for k, v in columns.items()}
    if len(set(lengths.values())) > 1:
        raise ParameterError("columns", lengths, "sequences of one common length")
    n = next(iter(lengths.values()), 0)
    base = base.pinned()
    out = []
    for i in range(n):
        upd: dict = {}
        for key, values in columns.items():
            parts = key.split(".")
            d = upd
            for part in parts[:-1]:
                d = d.setdefault(part, {})
            v = values[i]
            d[parts[-1]] = v.item() if hasattr(v, "item") else v
        out.append(base.updated(upd))
    return out


def _progress(done: int, total: int, t0: float) -> None:
    el = time.perf_counter() - t0
    rate = done / el if el > 0 else math.inf
    eta = (total - done) / rate if rate > 0 else math.inf
    print(f"\rbatch: {done}/{total} runs, {el:.1f} s, eta {eta:.1f} s", end="" if done < total else "\n",
          file=sys.stderr, flush=True)


def _check_int(field: str, value, lo: int, hi: int | None = None, *, optional: bool = False) -> int | None:
    """An integer in [lo, hi] (or None if ``optional``); bools and floats are refused."""
    if optional and value is None:
        return None
    allowed = (f"an integer >= {lo}" if hi is None else f"an integer in {lo}..{hi}") + (" or None" if optional else "")
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise ParameterError(field, value, allowed)
    v = int(value)
    if v < lo or (hi is not None and v > hi):
        raise ParameterError(field, value, allowed)
    return v


def simulate_batch(members: Sequence[Scenario] | Stacked, *, log: str = "metrics", decimate: int = 10,
                   threads: int | None = None, progress: bool = False, chunk: int | None = None,
                   max_log_bytes: int = DEFAULT_MAX_LOG_BYTES) -> BatchResult:
    """Simulate every member in one compiled, parallel call.

    Metrics are always accumulated online at every period. ``log``: "metrics" (no time
    series), "decimated" (every ``decimate``-th period) or "full" (every period). The log buffer is allocated up front:
    more than ``max_log_bytes`` (a positive integer) is refused with the size it would need. ``threads``: numba
    threads, 1..NUMBA_NUM_THREADS (default: the calling thread's current setting, all cores
    unless changed); numba's setting is restored on return, whatever the outcome. ``chunk``:
    members per compiled call (an integer >= 1; default: all at once, or small slices with
    ``progress``). ``progress`` prints runs done and time left to stderr.

    A member whose :meth:`Scenario.compile` fails refuses the whole batch with a
    :class:`ScenarioError` whose message starts ``members[i]: `` (the cause is chained); a member
    that diverges at run time is reported in :attr:`BatchResult.status` and the others kept.

    Parameters
    ----------
    members : sequence of qmadrc.scenario.Scenario, or Stacked
        At least one member: scenarios (compiled here) or problems already stacked.
    log : {"metrics", "decimated", "full"}, default "metrics"
        The time series kept.
    decimate : int, default 10
        With ``log="decimated"``, a row every ``decimate`` control periods (an integer >= 1).
    threads : int, optional
        numba threads, 1..NUMBA_NUM_THREADS; default: the calling thread's current setting.
    progress : bool, default False
        Print runs done and time left to stderr.
    chunk : int, optional
        Members per compiled call (an integer >= 1).
    max_log_bytes : int, default 2 GiB
        The largest log buffer allowed, bytes (a positive integer).

    Returns
    -------
    BatchResult
        Member ``i`` at index ``i``.

    Raises
    ------
    ParameterError
        If ``log``, ``decimate``, ``threads``, ``chunk`` or ``max_log_bytes`` is out of range,
        ``members`` is empty or not a sequence of scenarios, or the log would exceed
        ``max_log_bytes`` (the message gives the size it needs).
    ScenarioError
        If a member is not a Scenario or fails to compile (``members[i]: ...``).
    """
    if log not in LOG_MODES:
        raise ParameterError("log", log, f"one of {LOG_MODES}")
    decimate = _check_int("decimate", decimate, 1)
    threads = _check_int("threads", threads, 1, numba.config.NUMBA_NUM_THREADS, optional=True)
    chunk = _check_int("chunk", chunk, 1, optional=True)
    max_log_bytes = _check_int("max_log_bytes", max_log_bytes, 1)
    scenarios = None
    if isinstance(members, Stacked):
        st = members
        if len(st) == 0:
            raise ParameterError("members", "Stacked of length 0", "at least one member")
    else:
        if isinstance(members, (str, bytes, Scenario)):
            raise ParameterError("members", members, "a sequence of Scenario objects or a Stacked")
        try:
            scenarios = list(members)
        except TypeError:
            raise ParameterError("members", members, "a sequence of Scenario objects or a Stacked") from None
        if not scenarios:
            raise ParameterError("members", scenarios, "at least one scenario")
        problems = []
        for i, s in enumerate(scenarios):
            if not isinstance(s, Scenario):
                raise ScenarioError(f"members[{i}]: expected a qmadrc Scenario, got {type(s).__name__}")
            try:
                problems.append(s.compile())
            except (ScenarioError, ParameterError) as e:
                raise ScenarioError(f"members[{i}]: {e}") from e
        st = Stacked.of(problems)
    n = len(st)
    every = {"metrics": 0, "decimated": decimate, "full": 1}[log]
    rows = np.array([engine.log_rows(int(k), every) for k in st.NS], dtype=np.int64)
    R = int(rows.max()) if every else 0
    kinds = st.C[:, engine.C_KIND].astype(np.int64)
    arms = st.P[:, L.ARM_ON] != 0.0
    missions = st.C[:, engine.C_MIS_ON] != 0.0
    measured = st.SLOG.copy()
    chains = np.where(st.P[:, L.CH_ON] != 0.0, st.P[:, L.CH_N], 0.0).astype(np.int64)
    rotors = st.P[:, L.ACT_ON] != 0.0
    ncol = max(len(engine.block_columns(P, C, g)) for P, C, g in zip(st.P, st.C, measured))
    need = n * R * ncol * 8
    if need > max_log_bytes:
        raise ParameterError("log", log, f"a log that fits in max_log_bytes = {max_log_bytes:,} B: this batch "
                             f"needs {need:,} B ({n} runs x {R} rows x {ncol} columns); use "
                             f"log='metrics', a larger decimate, or fewer runs per call")
    LOG = np.empty((n, R, ncol))
    MET = np.full((n, 4, NMET), np.nan)
    INFO = np.zeros((n, engine.INFO_SIZE))
    STATUS = np.zeros(n, dtype=np.int64)
    LE = np.full(n, every, dtype=np.int64)
    # numba's thread count is a setting of the calling thread that outlives this call: change it
    # only inside the try, so that every exit (an error, an interrupt) restores it. (numba has
    # no per-call thread argument; set_num_threads is its masking mechanism.)
    old = numba.get_num_threads()
    try:
        if threads is not None:
            numba.set_num_threads(threads)
        nth = numba.get_num_threads()
        if chunk is None:
            chunk = n if not progress else max(nth, min(n, max(nth * 8, n // 20)))
        t0 = time.perf_counter()
        for a in range(0, n, chunk):
            sl = slice(a, min(n, a + chunk))
            run_kernel(st.take(sl), LE[sl], LOG[sl], MET[sl], INFO[sl], STATUS[sl])
            if progress:
                _progress(sl.stop, n, t0)
    finally:
        numba.set_num_threads(old)
    wall = time.perf_counter() - t0
    MET[STATUS != engine.OK] = np.nan
    return BatchResult(status=STATUS, info=INFO, metrics=MET, logs=LOG if every else None, rows=rows,
                       kinds=kinds, arms=arms, missions=missions, measured=measured, chains=chains, rotors=rotors, scenarios=scenarios,
                       wall_time=wall, steps=int(INFO[:, 0].sum()))


__all__ = ["simulate_batch", "sweep", "BatchResult", "Stacked", "SimulationDiverged"]
