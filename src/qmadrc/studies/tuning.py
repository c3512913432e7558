"""Response optimisation: tune the ADRC gains against requirements, as the paper did in SDO.

The decision variables (:class:`DesignSpace`) live in log10 space within box bounds. Every
design is first checked for observer stability (Routh-Hurwitz, and the discrete spectral
radius): an unstable design is never handed to the engine. Stable designs are simulated in
parallel batches (all finite-difference perturbations of an SLSQP iterate, or a whole
differential-evolution population, in one compiled call), and, in robust mode, on every
uncertain-parameter sample, with the controller keeping its nominal model. Every requirement
is read on every control sample inside the batch kernel (:func:`_tune_kernel`). SLSQP's
gradients (SDO's finite-difference step by default) are taken only where it asks for them (a
line-search point is one design), and a design is compiled once, its controller arrays
combined with each sample's compiled plant.

Solvers: ``slsqp`` (SDO's gradient descent / SQP, constraints kept apart), ``nelder-mead``
(SDO's simplex, exact penalty) and ``de`` (differential evolution, exact penalty) for starts far
from a solution.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, fields, replace

import numba
import numpy as np
from numba import prange
from scipy import optimize

from ..sim import engine
from .._cache import njit_variant
from ..control import kinds as controllers
from ..control.adrc import PAPER_ESO_GAINS, check_eso_gains, discretise, discretise_unchecked
from ..sim.batch import Stacked
from ..sim.engine import ControlBlock, Output, PlantBlock, ReferenceBlock, RunBlock, scratch_compiled
from ..blocks.sensors import SensorBlock
from ..errors import ParameterError, ScenarioError
from ..sim.metrics import NMET
from .requirements import NORMALISED_TOLERANCE, Requirements, constraint_distances, tracking_integrals
from ..config.scenario import Scenario, control_block

CHANNELS = engine.CHANNELS
SPACES = ("paper", "per_channel", "bandwidth")
SOLVERS = ("slsqp", "nelder-mead", "de")
FD_SCHEMES = ("forward", "central")
# Box bounds, natural units.
_BOUNDS = {"p1": (1.0, 3.0e3), "p2": (1.0, 3.0e6), "p3": (1.0, 1.0e9), "kp": (0.1, 1.0e4), "kd": (0.1, 500.0),
           "wo": (1.0, 1000.0), "wc": (0.3, 100.0)}
_FAIL = 1.0e3  # constraint value given to a diverged or unstable design
FEASIBILITY_TOL = NORMALISED_TOLERANCE  # stability and margin constraints (relative); requirements carry their own
FD_SDO = "sdo"  # SDO's finite-difference step: eps^(1/3) max(|x|, |x_typical| / 10), natural units
_ROUTH_MARGIN = math.log10(1.02)  # p1 p2 >= 1.02 p3


@dataclass
class DesignSpace:
    """Named decision variables with box bounds; the optimiser sees z = log10(value).

    ``free`` names the variables the optimiser moves (default: all); the others stay at the
    values of the scenario given to :meth:`bind`. Build one with :meth:`make`.

    Parameters
    ----------
    kind : str
        The space: "paper", "per_channel" or "bandwidth" (:data:`SPACES`; see :func:`tune`).
    all_names : list of str
        Every variable of the space (``"p1"``, ``"kp_roll"``, ``"wo_yaw"``, ...).
    lower_all, upper_all : numpy.ndarray
        Each variable's box bounds, natural units, in ``all_names`` order.
    free : list of str
        The variables the optimiser moves, a subset of ``all_names``.
    z_all : numpy.ndarray or None, default None
        log10 of every variable, set by :meth:`bind`.
    """

    kind: str
    all_names: list
    lower_all: np.ndarray
    upper_all: np.ndarray
    free: list
    z_all: np.ndarray | None = None

    @classmethod
    def make(cls, kind: str = "paper", bounds: dict | None = None, free=None) -> "DesignSpace":
        """The design space of ``kind``, with box bounds and the free variables checked.

        Parameters
        ----------
        kind : str, default "paper"
            "paper", "per_channel" or "bandwidth" (see :func:`tune`'s ``variables``).
        bounds : dict or None, default None
            ``{name: (low, high)}``, natural units, ``0 < low < high``, by variable
            (``"kp_roll"``) or by kind (``"kp"``); the others keep the default bounds.
        free : list of str or None, default None
            The variables the optimiser moves; None for all.

        Returns
        -------
        DesignSpace

        Raises
        ------
        qmadrc.errors.ParameterError
            For an unknown kind, bound name or free variable, or bounds not ``0 < low < high``.
        """
        if kind not in SPACES:
            raise ParameterError("variables", kind, f"one of {SPACES}")
        if kind == "paper":
            names = ["p1", "p2", "p3"] + [f"{g}_{ch}" for ch in CHANNELS for g in ("kp", "kd")]
        elif kind == "per_channel":
            names = [f"{g}_{ch}" for ch in CHANNELS for g in ("p1", "p2", "p3", "kp", "kd")]
        else:
            names = [f"{g}_{ch}" for ch in CHANNELS for g in ("wo", "wc")]
        bounds = bounds or {}
        unknown = [k for k in bounds if k not in names and k not in _BOUNDS]
        if unknown:
            raise ParameterError("bounds", unknown, f"names among {names} or {list(_BOUNDS)}")
        lo, hi = [], []
        for n in names:
            base = n.split("_")[0]
            a, b = bounds.get(n, bounds.get(base, _BOUNDS[base]))
            if not 0 < a < b:
                raise ParameterError(f"bounds.{n}", (a, b), "0 < low < high")
            lo.append(a)
            hi.append(b)
        free = list(names) if free is None else list(free)
        bad = [f for f in free if f not in names]
        if bad or not free:
            raise ParameterError("free", free, f"a non-empty subset of {names}")
        return cls(kind, names, np.array(lo, dtype=float), np.array(hi, dtype=float), free)

    @property
    def _idx(self):
        return [self.all_names.index(n) for n in self.free]

    @property
    def names(self):
        """The free variables' names, in the order of z."""
        return self.free

    @property
    def lower(self):
        """The free variables' lower bounds, natural units (an ndarray in the order of z)."""
        return self.lower_all[self._idx]

    @property
    def upper(self):
        """The free variables' upper bounds, natural units (an ndarray in the order of z)."""
        return self.upper_all[self._idx]

    @property
    def zbounds(self):
        """The box in the optimiser's coordinates: a (log10 low, log10 high) pair per free variable."""
        return list(zip(np.log10(self.lower), np.log10(self.upper)))

    def bind(self, scenario: Scenario) -> np.ndarray:
        """Take the fixed variables from ``scenario``; returns its free variables as z.

        Sets :attr:`z_all`, log10 of every variable's value in the scenario's ``[controller]``
        (for "bandwidth": wo = p1 / 3 and wc = sqrt(kp)).

        Parameters
        ----------
        scenario : qmadrc.scenario.Scenario
            The scenario whose controller gives the start design.

        Returns
        -------
        numpy.ndarray
            The free variables' log10 values, clipped to the box.
        """
        c = scenario.controller
        v = []
        for n in self.all_names:
            g, ch = (n.split("_", 1) + [None])[:2]
            if g in ("p1", "p2", "p3"):
                v.append(c.eso_gains[ch or "roll"][("p1", "p2", "p3").index(g)])
            elif g == "kp":
                v.append(c.kp[ch])
            elif g == "kd":
                v.append(c.kd[ch])
            elif g == "wo":
                v.append(c.eso_gains[ch][0] / 3.0)
            else:
                v.append(math.sqrt(c.kp[ch]))
        self.z_all = np.log10(v)
        z = self.z_all[self._idx]
        return np.clip(z, np.log10(self.lower), np.log10(self.upper))

    def full(self, z) -> np.ndarray:
        """Every variable's log10 value: the free ones from ``z``, the others from :meth:`bind`.

        Parameters
        ----------
        z : numpy.ndarray
            log10 of the free variables, in :attr:`names` order.

        Returns
        -------
        numpy.ndarray
            In ``all_names`` order.
        """
        za = self.z_all.copy()
        za[self._idx] = z
        return za

    def values(self, z) -> dict:
        """All variables (free from z, fixed from the bound scenario), natural units.

        Parameters
        ----------
        z : array_like
            log10 of the free variables.

        Returns
        -------
        dict
            {variable name: value}.
        """
        return dict(zip(self.all_names, 10.0 ** self.full(np.asarray(z, dtype=float))))

    def overlay(self, z) -> dict:
        """The [controller] changes that apply design z.

        Parameters
        ----------
        z : array_like
            log10 of the free variables.

        Returns
        -------
        dict
            A ``[controller]`` overlay: ``eso_gains``, ``kp``, ``kd`` (or, for "bandwidth",
            ``eso_bandwidth`` and ``controller_bandwidth``) per channel.
        """
        v = self.values(z)
        if self.kind == "paper":
            return {"eso_gains": [v["p1"], v["p2"], v["p3"]],
                    "kp": {ch: v[f"kp_{ch}"] for ch in CHANNELS}, "kd": {ch: v[f"kd_{ch}"] for ch in CHANNELS}}
        if self.kind == "per_channel":
            return {"eso_gains": {ch: [v[f"p1_{ch}"], v[f"p2_{ch}"], v[f"p3_{ch}"]] for ch in CHANNELS},
                    "kp": {ch: v[f"kp_{ch}"] for ch in CHANNELS}, "kd": {ch: v[f"kd_{ch}"] for ch in CHANNELS}}
        return {"eso_bandwidth": {ch: v[f"wo_{ch}"] for ch in CHANNELS},
                "controller_bandwidth": {ch: v[f"wc_{ch}"] for ch in CHANNELS}}

    def stability(self, z, rate_hz: float, method: str) -> np.ndarray:
        """Observer stability margins (<= 0: stable): Routh p3 <= p1 p2 / 1.02, discrete radius < 1.

        Parameters
        ----------
        z : array_like
            log10 of the free variables.
        rate_hz : float
            The control rate, Hz, at which the observer is discretised.
        method : str
            The discretisation (``controller.discretisation``).

        Returns
        -------
        numpy.ndarray
            (Routh margin in log10 units, spectral radius - 1) per observer: one pair for
            "paper", one per channel for "per_channel"; (-1, -1) for "bandwidth", stable by
            construction.
        """
        if self.kind == "bandwidth":
            return np.array([-1.0, -1.0])
        v = self.values(z)
        chans = [None] if self.kind == "paper" else list(CHANNELS)
        out = []
        for ch in chans:
            p = tuple(v[f"{g}_{ch}" if ch else g] for g in ("p1", "p2", "p3"))
            routh = math.log10(p[2]) - math.log10(p[0]) - math.log10(p[1]) + _ROUTH_MARGIN
            radius = discretise_unchecked(p, 1.0 / rate_hz, method)[2] - (1.0 - 1e-9) if routh <= 0 else 1.0
            out += [routh, radius]
        return np.array(out)


# The loop of a batch whose members are all plain (no arm, wind additions, faults, rigid body,
# mission or sensor model; the paper's kinds), with online metrics: about 4 % faster a run than
# the loop with everything, with the same numbers, and half its compile on a first tune.
PLAIN_LOOP = engine.Features(False, False, False, False, False, True, False, False, False)
_plain_loop = engine.kernel(PLAIN_LOOP)


def takes_plain_loop(P, C, sens=None) -> bool:
    """Whether a member of packed arrays ``P``, ``C`` and sensor block ``sens`` can run on the plain
    loop (:data:`PLAIN_LOOP`).

    Parameters
    ----------
    P : numpy.ndarray
        The member's plant vector.
    C : numpy.ndarray
        Its controller vector.
    sens : qmadrc.sensors.SensorBlock or None, default None
        Its sensor block.

    Returns
    -------
    bool
    """
    return engine.features_for(P, C, True, sens) == PLAIN_LOOP


def _make_tune_kernel(plain: bool):
    PLAIN = bool(plain)  # a closure constant: numba compiles only the loop it picks

    @njit_variant("tune_kernel_plain" if PLAIN else "tune_kernel", parallel=True)
    def tune_kernel(P, Pn, C, Phi, Gam, X0, RT, RV, RN, NS, NSUB, TC, LE, LIM, SENS, NT, TI, want_metrics, MET,
                    INFO, STATUS, BUF, SIG, WIDTH, KEEP, TAB, TCOL, TREF, CONS, ISE):
        """Simulate every member and evaluate its requirements on its own log, in one parallel call.

        Each thread slot w runs members w, w + slots, ... into its own log buffer BUF[w], a lean
        log of the time and the signals the requirements read (KEEP: 0, then their columns of
        the full log, WIDTH wide), copies those into SIG[w], one signal per row, and reads the
        constraints and tracking integrals off them at once (requirements.constraint_distances, tracking_integrals):
        a batch keeps one run's log per thread, not every run's.

        ``want_metrics`` comes in as an argument, not the literal True: numba types a literal
        argument as a type of its own, and the loop would be a second compile beside the one
        ``engine.run`` calls with online metrics (as ``qmadrc tune`` does for its figures).
        """
        nth = BUF.shape[0]
        n = P.shape[0]
        noise, bias, hold, delay, faults, nfault, seed, slog, imu = SENS
        for w in prange(nth):
            log = BUF[w]
            sig = SIG[w]
            t = np.empty(log.shape[0])
            for i in range(w, n, nth):
                G = NT[TI[i]] if TI[i] >= 0 else NT[0, :0]
                sens = SensorBlock(noise[i], bias[i], hold[i], delay[i], faults[i], nfault[i], seed[i], slog[i], imu[i])
                W = scratch_compiled(WIDTH, KEEP, delay[i].max() + 1)
                pb = PlantBlock(P[i], Pn[i])
                cb = ControlBlock(C[i], Phi[i], Gam[i])
                rb = ReferenceBlock(RT[i], RV[i], RN[i])
                ru = RunBlock(X0[i], NS[i], NSUB[i], TC[i], LE[i], LIM[i], G)
                ob = Output(log, want_metrics, MET[i], INFO[i])
                if PLAIN:
                    STATUS[i] = _plain_loop(pb, cb, sens, rb, ru, ob, W)
                else:
                    STATUS[i] = _all_loop(pb, cb, sens, rb, ru, ob, W)
                if STATUS[i] == engine.OK:
                    rows = (NS[i] + LE[i] - 1) // LE[i]
                    for r in range(rows):
                        t[r] = log[r, 0]
                        for c in range(KEEP.shape[0] - 1):
                            sig[c, r] = log[r, 1 + c]
                    constraint_distances(t, sig, rows, TAB, CONS[i])
                    tracking_integrals(t, sig, rows, TCOL, TREF, ISE[i])

    return tune_kernel


_all_loop = engine.closed_loop
_tune_kernel = _make_tune_kernel(False)
_tune_kernel_plain = _make_tune_kernel(True)


def kernels_loaded() -> bool:
    """Whether this process has compiled or loaded a tuner kernel yet (a first tune waits for it)."""
    return bool(_tune_kernel_plain.signatures or _tune_kernel.signatures)


def log_width(st: Stacked) -> int:
    """Columns of the widest full log among the members of ``st`` (the kinds' own columns).

    Parameters
    ----------
    st : qmadrc.batch.Stacked
        The members.

    Returns
    -------
    int
    """
    return max(len(engine.block_columns(P, C, g)) for P, C, g in zip(st.P, st.C, st.SLOG))


def run_stacked(st: Stacked, every: int, tables: tuple, BUF=None, SIG=None) -> tuple:
    """Members of ``st`` through :func:`_tune_kernel`: (MET, INFO, STATUS, CONS, ISE).

    ``tables`` = (log columns read, constraint table, tracking columns, tracking references,
    constraints, tracking terms) of a :class:`Problem`. Without ``BUF``/``SIG`` it allocates one
    log per thread (a Dask worker's call); a member's numbers do not depend on the call.

    Parameters
    ----------
    st : qmadrc.batch.Stacked
        The members (designs x robust samples), compiled and stacked.
    every : int
        Read the requirements on every ``every``-th control period.
    tables : tuple
        ``(cols, tab, tcol, tref, ncons, ntrack)``: the full log's columns read (int64), the
        constraint table (m, NTAB), the tracking terms' rows of the signal array (int64), their
        references (k, rows), and the counts m and k.
    BUF : numpy.ndarray or None, default None
        (threads, rows, 1 + len(cols)) log buffers to reuse.
    SIG : numpy.ndarray or None, default None
        (threads, max(1, len(cols)), rows) signal buffers to reuse (given with ``BUF``).

    Returns
    -------
    tuple of numpy.ndarray
        ``MET`` (n, 4, NMET) metrics, ``INFO`` (n, INFO_SIZE), ``STATUS`` (n,) int64
        (``engine.OK`` ...), ``CONS`` (n, m) constraint distances, ``ISE`` (n, k) tracking
        integrals.
    """
    cols, tab, tcol, tref, ncons, ntrack = tables
    n = len(st)
    if BUF is None:
        nth = min(numba.get_num_threads(), n)
        BUF = np.empty((nth, engine.log_rows(int(st.NS.max()), every), 1 + len(cols)))
        SIG = np.empty((nth, max(1, len(cols)), BUF.shape[1]))
    MET = np.full((n, 4, NMET), np.nan)
    INFO = np.zeros((n, engine.INFO_SIZE))
    STATUS = np.zeros(n, dtype=np.int64)
    CONS = np.full((n, ncons), np.nan)
    ISE = np.zeros((n, ntrack))
    NT, TI = st.noise_tables()
    keep = np.concatenate([[0], cols]).astype(np.int64)
    plain = all(takes_plain_loop(st.P[i], st.C[i], st.sensor(i)) for i in range(n))
    kernel = _tune_kernel_plain if plain else _tune_kernel
    kernel(st.P, st.Pn, st.C, st.Phi, st.Gam, st.X0, st.RT, st.RV, st.RN, st.NS, st.NSUB, st.TC,
           np.full(n, every, dtype=np.int64), st.LIM, st.sensors, NT, TI, True, MET, INFO, STATUS, BUF, SIG,
           log_width(st), keep, tab, tcol, tref, CONS, ISE)
    return MET, INFO, STATUS, CONS, ISE


@dataclass
class Evaluation:
    """One design's numbers.

    Parameters
    ----------
    objective : float
        The objective (the mean, or with ``aggregate = "max"`` the largest, over the robust
        samples); ``inf`` if a run diverged or the design was not simulated.
    constraints : numpy.ndarray
        Every constraint (<= its tolerance: met), in :attr:`TuneResult.names` order: the
        observer stability margins first, then the requirements' segments, then the margins.
    feasible : bool
        Every constraint met and the objective finite.
    simulated : bool
        False for a design refused before simulation (an unstable observer).
    """

    objective: float
    constraints: np.ndarray  # all constraints, stability first
    feasible: bool
    simulated: bool


@dataclass
class TuneResult:
    """What :func:`tune` returns.

    Parameters
    ----------
    z : numpy.ndarray
        The best design: log10 of the free variables.
    scenario : Scenario
        The tuned scenario (with the requirements' ``[scenario]`` overlay).
    start_scenario : Scenario
        The start design's scenario, likewise.
    start : Evaluation
        The start design's numbers.
    final : Evaluation
        The best design's numbers.
    names : list of str
        The constraints' names, in the order of ``Evaluation.constraints``.
    history : list of dict
        One row per iteration (0: the start design): ``iteration``, ``evaluations``
        (simulations so far), the iterate's ``objective``, ``max_constraint`` and ``step``
        (log10 units from the last iterate), ``best_objective`` (so far), ``time_s``; the
        columns of ``qmadrc tune``'s ``log.csv``.
    simulations : int
        Simulations run (designs x robust samples).
    designs : int
        Designs simulated (a design refused as unstable is not).
    wall_time : float
        Seconds the search took (the problem's set-up excluded).
    solver : str
        The solver used.
    message : str
        Why the search ended (the solver's message, "interrupted (Ctrl-C): ...", or
        "stopped by the callback: ...").
    interrupted : bool
        True if Ctrl-C or the callback stopped the search before the solver ended.
    """

    z: np.ndarray
    scenario: Scenario  # the tuned design (with the requirements' [scenario] overlay)
    start_scenario: Scenario  # the start design, likewise
    start: Evaluation
    final: Evaluation
    names: list
    history: list
    simulations: int
    designs: int
    wall_time: float
    solver: str
    message: str
    interrupted: bool = False

    def margins(self, which: str = "final") -> list:
        """(constraint name, value) pairs of the ``"final"`` or ``"start"`` design.

        Parameters
        ----------
        which : {"final", "start"}, default "final"

        Returns
        -------
        list of (str, float)
            In :attr:`names` order; a value <= its tolerance is met.
        """
        ev = getattr(self, which)
        return [(n, float(c)) for n, c in zip(self.names, ev.constraints)]

    def worst(self, which: str = "final", k: int = 5) -> list:
        """The ``k`` largest (worst) of :meth:`margins`, largest first.

        Parameters
        ----------
        which : {"final", "start"}, default "final"
        k : int, default 5
            How many.

        Returns
        -------
        list of (str, float)
        """
        return sorted(self.margins(which), key=lambda nc: -nc[1])[:k]


class Problem:
    """Objective and constraints of designs z, evaluated by batch simulation.

    Parameters
    ----------
    base : qmadrc.scenario.Scenario
        The scenario tuned (``controller.kind = "adrc"``); the requirements' ``[scenario]``
        overlay is applied to it, and with ``[robust]`` its controller model is pinned.
    requirements : qmadrc.requirements.Requirements
        The objective, constraints, margins and robust samples.
    space : DesignSpace
        The decision variables (bound here to ``base``).
    decimate : int, default 1
        Read the requirements on every ``decimate``-th control sample.
    threads : int or None, default None
        numba threads for the batches; None for numba's setting.
    backend : qmadrc.campaign.execute.TuneBackend or None, default None
        A Dask cluster to run the batches on; None for this machine.

    Raises
    ------
    qmadrc.errors.ScenarioError
        If the controller is not ADRC or a robust sample does not compile.
    """

    def __init__(self, base: Scenario, requirements: Requirements, space: DesignSpace, decimate: int = 1,
                 threads: int | None = None, backend=None):
        self.req = requirements
        self.backend = backend
        self.space = space
        self.base = base.updated(requirements.scenario_overlay) if requirements.scenario_overlay else base
        if requirements.robust:
            # Pinned: robust samples change the true vehicle, the controller keeps its model of it.
            self.base = self.base.pinned()
        controllers.require(self.base.controller.kind, "tuning", "tuning")
        self.segments = requirements.segments(self.base)
        self.decimate = decimate
        # The constraints as a compiled table over the log's columns, and the tracking terms.
        names = requirements.columns(self.segments)
        col = {n: j for j, n in enumerate(names)}
        self._cols = np.array([engine.COL[n] for n in names], dtype=np.int64)
        self._tab = requirements.table(self.segments, col)
        self._tcol = np.array([col[tr[0]] for tr in requirements.tracks], dtype=np.int64)
        self._twt = requirements.track_weights().reshape(-1)
        self._tref = None
        self._buf = None
        self.threads = threads
        self.samples = self._samples()
        self.z0 = space.bind(self.base)
        n_stab = len(space.stability(self.z0, self.base.controller.rate_hz, self.base.controller.discretisation))
        self.names = ([f"observer stability {i // 2} ({'Routh' if i % 2 == 0 else 'discrete radius'})"
                       for i in range(n_stab)] + [s.name for s in self.segments]
                      + [n for mg in requirements.margins for n in mg.names()])
        self.n_margins = sum(len(mg.names()) for mg in requirements.margins)
        # What counts as met, per constraint: the requirement's own tolerance (its units).
        self.tols = np.array([FEASIBILITY_TOL] * n_stab + [s.tol for s in self.segments]
                             + [FEASIBILITY_TOL] * self.n_margins)
        # The loops' input gains and rate come from the nominal design, compiled once.
        self._margin_cp = self.base.compile(log_every=0) if requirements.margins else None
        self.n_stab = n_stab
        self.simulations = 0
        self.designs = 0
        self.best_z = None
        self.best = None
        self._cache: dict = {}
        self._tpl = None  # per-sample compiled templates (see _templates), False: not applicable
        self.failures: dict = {}  # design key -> [(sample index, message)] for diverged runs
        # Called after each evaluate that met new designs: tune's callback, between two compiled
        # batches, the only place a search can be stopped without landing in numba's compiler.
        self.observer = None

    def _samples(self) -> list[dict]:
        rb = self.req.robust
        if not rb:
            return [{}]
        keys = list(rb["ranges"])
        lo = np.array([rb["ranges"][k][0] for k in keys])
        hi = np.array([rb["ranges"][k][1] for k in keys])
        n = rb["samples"]
        if rb["method"] == "corners":
            grid = np.array(np.meshgrid(*[[0.0, 1.0]] * len(keys))).reshape(len(keys), -1).T
            u = grid[:n] if n < len(grid) else grid
        elif rb["method"] == "lhs":
            from scipy.stats import qmc  # here: scipy.stats costs 0.1-0.3 s a search without LHS samples need not pay

            u = qmc.LatinHypercube(d=len(keys), seed=rb["seed"]).random(n)
        else:
            u = np.random.default_rng(rb["seed"]).random((n, len(keys)))
        out = []
        for row in u:
            d: dict = {}
            for k, val in zip(keys, lo + row * (hi - lo)):
                sec, key = k.split(".", 1)
                d.setdefault(sec, {})[key] = float(val)
            out.append(d)
        # Check each sample once, so that a bad range fails here with its key, not mid-run.
        for d in out:
            self.base.updated(d).compile()
        return out

    def scenario(self, z) -> Scenario:
        """The base scenario with design ``z`` applied to its controller.

        Parameters
        ----------
        z : array_like
            log10 of the free variables.

        Returns
        -------
        qmadrc.scenario.Scenario
        """
        return self.base.updated({"controller": self.space.overlay(z)})

    def evaluate(self, Z) -> list[Evaluation]:
        """Evaluate designs (rows of Z); cached, batched, unstable designs not simulated.

        Parameters
        ----------
        Z : array_like
            (n, free variables), or one design (free variables,): log10 values.

        Returns
        -------
        list of Evaluation
            One per row of ``Z``; an unstable design has objective inf and its other
            constraints at 1e3.
        """
        Z = np.atleast_2d(np.asarray(Z, dtype=float))
        todo, stab = [], {}
        c = self.base.controller
        for z in Z:
            key = z.tobytes()
            if key in self._cache or key in stab:
                continue
            s = self.space.stability(z, c.rate_hz, c.discretisation)
            stab[key] = s
            if np.all(s <= 0):
                todo.append(z)
        if todo:
            self._simulate(todo, stab)
        for key, s in stab.items():
            if key not in self._cache:
                cons = np.concatenate([s, np.full(len(self.segments) + self.n_margins, _FAIL)])
                self._cache[key] = Evaluation(math.inf, cons, False, False)
        out = [self._cache[z.tobytes()] for z in Z]
        for z, ev in zip(Z, out):
            self._track(z, ev)
        if stab and self.observer is not None:
            self.observer()
        return out

    # --- compiling designs ---------------------------------------------------------------
    #
    # A design changes only the controller block (C, Phi, Gam) of a compiled problem, and a robust
    # sample (of vehicle or disturbance keys) only the others. So each sample is compiled once (its
    # "template"), and a design's controller block is packed once, by the same function compile()
    # packs it with (scenario.control_block), and combined with every template. A sample that
    # touches the controller, the sensors or the simulation is compiled whole with each design.

    def _templates(self) -> list | None:
        if any(set(d) & {"controller", "sensors", "simulation"} for d in self.samples):
            return None
        return [(self.base.updated(d) if d else self.base).compile() for d in self.samples]

    def _combine(self, z, templates) -> list:
        C, Phi, Gam = control_block(self.scenario(z).controller, self.base.mission)
        return [replace(t, C=C, Phi=Phi, Gam=Gam) for t in templates]

    def _problems(self, designs) -> list:
        if self._tpl is None:
            self._tpl = self._templates() or False
        problems = []
        for z in designs:
            if self._tpl:
                problems += self._combine(z, self._tpl)
            else:
                sc = self.scenario(z)
                problems += [(sc.updated(d) if d else sc).compile() for d in self.samples]
        return problems

    def _simulate(self, designs, stab):
        problems = self._problems(designs)
        st = Stacked.of(problems)
        n, S = len(problems), len(self.samples)
        every = self.decimate
        rows = engine.log_rows(int(st.NS.max()), every)
        ncol = 1 + len(self._cols)  # the lean log: the time and the columns the requirements read
        if self._tref is None or self._tref.shape[1] != rows:
            tl = np.arange(rows) * (every * float(st.TC[0]))
            self._tref = np.array([np.interp(tl, ts, vs) for _, ts, vs, _, _ in self.req.tracks]).reshape(-1, rows)
        tables = (self._cols, self._tab, self._tcol, self._tref, len(self.segments), len(self.req.tracks))
        if self.backend is not None:  # a Dask cluster (qmadrc.campaign.execute.TuneBackend)
            MET, INFO, STATUS, CONS, ISE = self.backend.run(st, every, rows, ncol, tables)
        else:
            old = numba.get_num_threads()
            try:  # numba's thread count is the calling thread's setting: restored on every exit
                if self.threads is not None:
                    numba.set_num_threads(self.threads)
                nth = min(numba.get_num_threads(), n)
                BUF, SIG = self._buffers(nth, rows, ncol)
                MET, INFO, STATUS, CONS, ISE = run_stacked(st, every, tables, BUF, SIG)
            finally:
                numba.set_num_threads(old)
        self.simulations += n
        self.designs += len(designs)
        failed = STATUS != engine.OK
        MET[failed] = np.nan
        for j in np.flatnonzero(failed):
            key = designs[j // S].tobytes()
            self.failures.setdefault(key, []).append((int(j % S), str(engine.diverged_error(INFO[j]))))
        obj = self.req.metric_objective(MET, self.base.simulation.duration) + ISE @ self._twt
        obj[failed] = math.inf
        CONS[failed] = _FAIL
        cons = np.nan_to_num(CONS, nan=_FAIL)
        agg = np.max if self.req.robust and self.req.robust["aggregate"] == "max" else np.mean
        for i, z in enumerate(designs):
            o = obj[i * S:(i + 1) * S]
            f = float(agg(o)) if np.all(np.isfinite(o)) else math.inf
            cc = np.concatenate([stab[z.tobytes()], cons[i * S:(i + 1) * S].max(axis=0), self._margins(z)])
            self._cache[z.tobytes()] = Evaluation(f, cc, bool(np.all(cc <= self.tols) and math.isfinite(f)), True)

    def _buffers(self, nth, rows, ncol):
        """One log and one signal array per thread slot, kept between batches (a 10 s run at
        1 kHz logs 3.6 MB)."""
        if self._buf is None or self._buf.shape[0] < nth or self._buf.shape[1:] != (rows, ncol):
            self._buf = np.empty((nth, rows, ncol))
            self._sig = np.empty((nth, max(1, len(self._cols)), rows))
        return self._buf[:nth], self._sig[:nth]

    def _margins(self, z) -> np.ndarray:
        """The [[margin]] constraints of design z (analysis.design_margins on the nominal vehicle)."""
        if not self.req.margins:
            return np.zeros(0)
        from . import analysis

        sc = self.scenario(z)
        out = []
        for mg in self.req.margins:
            out += mg.constraints(analysis.design_margins(sc, mg.channel, self._margin_cp))
        return np.array(out)

    def _track(self, z, ev: Evaluation):
        if self.best is None or _better(ev, self.best):
            self.best, self.best_z = ev, z.copy()


def _better(a: Evaluation, b: Evaluation) -> bool:
    if a.feasible != b.feasible:
        return a.feasible
    if a.feasible:
        return a.objective < b.objective
    return float(np.max(a.constraints)) < float(np.max(b.constraints))


# --- solvers ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class TuneProgress:
    """The state of a search, passed to :func:`tune`'s ``callback`` (scipy's ``intermediate_result``).

    Parameters
    ----------
    event : str
        ``"iteration"``: a solver iteration has ended (``row`` is its row of
        :attr:`TuneResult.history`); ``"batch"``: a batch of new designs has been evaluated
        within an iteration (DE's population goes in several, an SLSQP gradient is one, a
        line-search or simplex point is one design), so that progress and a stop come between
        two compiled batches, not only once an iteration ends.
    iteration : int
        The number of the last iteration ended: 0 for the start design (and until the
        solver's first iteration ends), then 1, 2, ... (an SLSQP, Nelder-Mead iteration or a
        DE generation). Over the ``"iteration"`` events it increases by one each time.
    z : numpy.ndarray
        The best design so far (feasible first, then the lowest objective; else the smallest
        violation): log10 of the free variables, in :attr:`DesignSpace.names` order. A copy.
    values : dict
        That design, every variable of the design space by name, natural units (the held ones
        too).
    controller : dict
        That design as a ``[controller]`` overlay (``base.updated({"controller": controller})``
        applies it).
    objective : float
        Its objective (``inf`` if it could not be simulated).
    feasible : bool
        Whether it meets every constraint (each within its tolerance).
    max_constraint : float
        Its largest constraint (<= 0: met; in the requirement's units).
    simulations : int
        Simulations run so far (designs x robust samples).
    designs : int
        Designs simulated so far.
    wall_time : float
        Seconds since the search began.
    row : dict or None
        For an ``"iteration"`` event, its history row (``iteration``, ``evaluations``, the
        iterate's ``objective``, ``max_constraint`` and ``step``, ``best_objective``,
        ``time_s``); None for a ``"batch"`` event.
    """

    event: str
    iteration: int
    z: np.ndarray
    values: dict
    controller: dict
    objective: float
    feasible: bool
    max_constraint: float
    simulations: int
    designs: int
    wall_time: float
    row: dict | None = None

    @property
    def x(self) -> np.ndarray:
        """scipy's name for :attr:`z`."""
        return self.z

    @property
    def fun(self) -> float:
        """scipy's name for :attr:`objective`."""
        return self.objective

    @property
    def nit(self) -> int:
        """scipy's name for :attr:`iteration`."""
        return self.iteration


class ProgressPrinter:
    """A :func:`tune` callback that prints one line per iteration, as ``qmadrc tune`` does.

    The columns: iteration, simulations so far, the iterate's objective, its largest
    constraint, the step from the last iterate (log10 units) and the seconds since the start.

    Parameters
    ----------
    file : file-like, optional
        Where the lines go (default: ``sys.stderr`` at the time of each line).
    """

    def __init__(self, file=None):
        self.file = file

    def __call__(self, progress: TuneProgress) -> None:
        """Print ``progress``'s line if it is an iteration's (a batch's prints nothing)."""
        row = progress.row
        if progress.event != "iteration" or row is None:
            return
        out = self.file if self.file is not None else sys.stderr
        if row["iteration"] == 0:
            print(f"{'iter':>5} {'sims':>7} {'objective':>12} {'max constr':>11} {'step':>9} {'time s':>7}",
                  file=out)
        print(f"{row['iteration']:>5} {row['evaluations']:>7} {row['objective']:>12.5g} "
              f"{row['max_constraint']:>11.4g} {row['step']:>9.3g} {row['time_s']:>7.1f}", file=out, flush=True)


class _Stopped(Exception):
    """The callback asked the search to stop (returned a true value or raised StopIteration)."""


def _floats(x):
    """Nested dicts and lists of numbers as Python floats (a callback's copy, plainly printed)."""
    if isinstance(x, dict):
        return {k: _floats(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_floats(v) for v in x]
    return float(x)


class _Log:
    """The solvers' per-iteration callback: records the history row and calls the user's callback."""

    def __init__(self, problem: Problem, callbacks=()):
        self.problem = problem
        self.callbacks = [c for c in callbacks if c is not None]
        self.rows = []
        self.last_z = None
        self.t0 = time.perf_counter()
        if self.callbacks:
            problem.observer = lambda: self.notify("batch")

    def __call__(self, z):
        ev = self.problem.evaluate(z)[0]
        step = float(np.linalg.norm(z - self.last_z)) if self.last_z is not None else 0.0
        self.last_z = np.array(z, dtype=float)
        row = {"iteration": len(self.rows), "evaluations": self.problem.simulations, "objective": ev.objective,
               "max_constraint": float(np.max(ev.constraints)), "step": step,
               "best_objective": self.problem.best.objective, "time_s": time.perf_counter() - self.t0}
        self.rows.append(row)
        self.notify("iteration", row)

    def notify(self, event: str, row: dict | None = None) -> None:
        p = self.problem
        if not self.callbacks or p.best_z is None:
            return
        zb = p.best_z.copy()
        state = TuneProgress(
            event=event, iteration=max(0, len(self.rows) - 1), z=zb, values=_floats(p.space.values(zb)),
            controller=_floats(p.space.overlay(zb)), objective=float(p.best.objective), feasible=bool(p.best.feasible),
            max_constraint=float(np.max(p.best.constraints)), simulations=p.simulations, designs=p.designs,
            wall_time=time.perf_counter() - self.t0, row=dict(row) if row is not None else None)
        for cb in self.callbacks:
            try:
                stop = cb(state)
            except StopIteration:
                stop = True
            if stop:
                raise _Stopped


_EPS3 = np.finfo(float).eps ** (1.0 / 3.0)


def _perturbations(z, lo, hi, fd_step, fd, x_typical):
    """(up, down) points of each variable's finite difference, log10 units, within the box [lo, hi].

    ``fd_step = "sdo"``: SDO's perturbation of the natural value x = 10^z,
    dx = eps^(1/3) max(|x|, |x_typical| / 10), clipped to the bounds (MathWorks, "Gradient
    Computations"); a number: that step in log10 units. ``fd``: central (up and down) or forward
    (up and z itself; backward at an upper bound).
    """
    if isinstance(fd_step, str):
        x, xl, xh = 10.0 ** z, 10.0 ** lo, 10.0 ** hi
        dx = _EPS3 * np.maximum(np.abs(x), np.abs(x_typical) / 10.0)
        room = x + dx <= xh
        zu, zd = np.log10(np.minimum(x + dx, xh)), np.log10(np.maximum(x - dx, xl))
    else:
        room = z + fd_step <= hi
        zu, zd = np.minimum(z + fd_step, hi), np.maximum(z - fd_step, lo)
    if fd == "central":
        return zu, zd
    return np.where(room, zu, z), np.where(room, z, zd)


def _slsqp(problem: Problem, z0, log: _Log, maxiter: int, fd_step, ftol: float, fd: str = "central"):
    d = len(z0)
    lo = np.array([b[0] for b in problem.space.zbounds])
    hi = np.array([b[1] for b in problem.space.zbounds])
    x_typical = 10.0 ** np.asarray(z0, dtype=float)  # SDO's typical value: the start design
    grads = {}

    def value(z):
        """(objective, constraints) of z alone: a line-search point needs no gradient."""
        ev = problem.evaluate(z)[0]
        return ev.objective, ev.constraints

    def gradient(z):
        key = z.tobytes()
        if key not in grads:
            # Finite differences, all perturbations of z in one parallel batch (z itself is cached).
            E = np.eye(d)
            up, dn = _perturbations(z, lo, hi, fd_step, fd, x_typical)
            Zu = [z + (up[i] - z[i]) * E[i] for i in range(d)]
            Zd = [z + (dn[i] - z[i]) * E[i] for i in range(d)]
            evs = problem.evaluate(np.vstack([z] + Zu + Zd))
            f = np.array([e.objective for e in evs])
            f = np.where(np.isfinite(f), f, np.nan)
            C = np.array([e.constraints for e in evs])
            h = up - dn
            g = (f[1:d + 1] - f[d + 1:]) / h
            J = (C[1:d + 1] - C[d + 1:]) / h[:, None]
            grads.clear()
            grads[key] = (np.nan_to_num(g), np.nan_to_num(J.T))
        return grads[key]

    # SLSQP's first steps follow the raw gradient and can leap decades across the log box into
    # designs that diverge, after which its quasi-Newton model is lost. So it runs inside a trust
    # region around the best design so far: the box z_best +- delta (log10 units), grown when a
    # round improves at its edge, shrunk when a round does not improve.
    f0 = value(z0)[0]
    scale = 1.0 / max(1.0, abs(f0)) if np.isfinite(f0) else 1.0
    delta, used, z, msg = 0.5, 0, np.array(z0, dtype=float), "trust region converged"
    while used < maxiter:
        before = problem.best
        lo_k, hi_k = np.maximum(lo, z - delta), np.minimum(hi, z + delta)
        res = optimize.minimize(
            lambda q: value(q)[0] * scale if np.isfinite(value(q)[0]) else 1e12, z,
            jac=lambda q: gradient(q)[0] * scale, method="SLSQP", bounds=list(zip(lo_k, hi_k)),
            constraints=[{"type": "ineq", "fun": lambda q: -value(q)[1], "jac": lambda q: -gradient(q)[1]}],
            options={"maxiter": min(15, maxiter - used), "ftol": ftol * scale}, callback=log)
        used += max(1, res.nit)
        improved = problem.best is not before and _better(problem.best, before)
        zb = problem.best_z
        # At the edge of the region (the best point may be a finite-difference neighbour just outside it).
        near = 2.0 * (float(np.max(_perturbations(zb, lo, hi, fd_step, "central", x_typical)[0] - zb))
                      if isinstance(fd_step, str) else fd_step)
        edge = np.any((zb <= lo_k + near) & (lo_k > lo)) or np.any((zb >= hi_k - near) & (hi_k < hi))
        if improved:
            z = zb.copy()
            if edge:
                delta = min(2.0 * delta, 4.0)
            elif res.success:
                msg = f"converged inside the trust region ({res.message})"
                break
        else:
            delta /= 4.0
            if delta < 1e-3:
                msg = f"trust region shrank below 1e-3 ({res.message})"
                break
    else:
        msg = f"iteration limit reached ({used} SLSQP iterations)"
    return msg


def _penalised(problem: Problem, mu: float):
    def f(z):
        ev = problem.evaluate(z)[0]
        if not math.isfinite(ev.objective):
            return 1e12
        return ev.objective + mu * float(np.sum(np.maximum(ev.constraints, 0.0)))
    return f


def _nelder_mead(problem: Problem, z0, log: _Log, maxiter: int, mu: float):
    res = optimize.minimize(_penalised(problem, mu), z0, method="Nelder-Mead", bounds=problem.space.zbounds,
                            callback=log, options={"maxiter": maxiter, "xatol": 1e-4, "fatol": 1e-8,
                                                   "initial_simplex": None})
    return res.message


DE_BATCH_PER_THREAD = 8  # simulations per numba thread in one batch of a DE population


def _de(problem: Problem, z0, log: _Log, maxiter: int, mu: float, seed: int, popsize: int):
    pen = _penalised(problem, mu)
    if problem.backend is not None:  # a Dask cluster: one round trip per population
        step = None
    else:
        # A compiled batch cannot be interrupted, so Ctrl-C (or the page's stop) waits for the one
        # running: the population goes in batches of a few simulations per thread instead of one
        # batch of popsize x variables x samples (several seconds with robust samples). Each
        # member's numbers do not depend on its batch, and the designs are evaluated in the same
        # order, so the search is the same bit for bit.
        nth = problem.threads or numba.get_num_threads()
        step = max(1, (DE_BATCH_PER_THREAD * nth) // len(problem.samples))

    def vec(Zt):
        Z = np.asarray(Zt).T
        for i in range(0, len(Z), step or len(Z)):
            problem.evaluate(Z[i:i + (step or len(Z))])
        return np.array([pen(z) for z in Z])

    res = optimize.differential_evolution(
        vec, problem.space.zbounds, x0=z0, vectorized=True, updating="deferred", polish=False, seed=seed,
        maxiter=maxiter, popsize=popsize, tol=1e-6, callback=lambda xk, convergence=None: log(xk))
    return res.message


def tune(base: Scenario, requirements: Requirements, *, variables: str = "paper", bounds: dict | None = None,
         free=None, start: dict | None = None, solver: str = "slsqp", maxiter: int = 60, decimate: int = 1,
         threads: int | None = None, progress: bool = False, seed: int = 0, popsize: int = 8,
         fd_step="sdo", ftol: float = 1e-9, fd: str = "central", backend=None, callback=None) -> TuneResult:
    """Tune the controller of ``base`` against ``requirements``; returns the best design found.

    Parameters
    ----------
    base : Scenario
        The scenario whose ``controller`` (``kind = "adrc"``) is tuned; the requirements'
        ``[scenario]`` overlay is applied to it first.
    requirements : Requirements
        The objective, constraints, margins and robust samples (docs/tuning.md).
    variables : {"paper", "per_channel", "bandwidth"}
        The design space: ``"paper"``, one set of observer gains p1, p2, p3 shared by the
        channels and kp, kd per channel (Table 2's 11 numbers); ``"per_channel"``, p1, p2, p3,
        kp, kd per channel; ``"bandwidth"``, the observer and controller bandwidths wo, wc per
        channel. The optimiser moves log10 of each.
    bounds : dict, optional
        Box bounds ``{name: (low, high)}`` (natural units, ``0 < low < high``), by variable
        (``"kp_roll"``) or by kind (``"kp"``, for every channel); the others keep the defaults.
    free : list of str, optional
        The variables to move (default: all of ``variables``); the others are held at the
        start design's values.
    start : dict, optional
        A ``[controller]`` overlay for the start design (default: the base's gains), e.g.
        :data:`GENERIC_START`.
    solver : {"slsqp", "nelder-mead", "de"}
        SLSQP in a trust region (SDO's gradient descent, constraints kept apart), Nelder-Mead
        (SDO's simplex) or differential evolution (for starts far from a solution); the last
        two minimise an exact penalty.
    maxiter : int
        The solver's iteration limit (SLSQP iterations over its rounds, simplex iterations, or
        DE generations).
    decimate : int
        Read the requirements on every ``decimate``-th control sample (1, every sample, as
        SDO).
    threads : int, optional
        numba threads for the batches (default: numba's setting, all cores).
    progress : bool
        Print one line per iteration to stderr (:class:`ProgressPrinter`), before
        ``callback`` is called.
    seed : int
        DE's random seed (the same seed gives the same search).
    popsize : int
        DE's population, per free variable.
    fd_step : "sdo" or float
        SLSQP's finite-difference step: ``"sdo"``, SDO's relative step (the default), or a
        step in log10 units in (0, 0.1] (earlier releases: 1e-3).
    ftol : float
        SLSQP's ``ftol``, on the objective divided by max(1, |the start design's objective|).
    fd : {"central", "forward"}
        Central (SDO's) or forward finite differences.
    backend : TuneBackend, optional
        Where the batches run: None, this machine; a
        :class:`qmadrc.campaign.execute.TuneBackend`, a Dask cluster (each batch's members in
        chunks on its workers, the same numbers bit for bit).
    callback : callable, optional
        ``callback(progress)``, with a :class:`TuneProgress` (the best design so far, its
        objective, feasibility and largest constraint, the iteration, simulations and wall
        time), called after each solver iteration (``progress.event == "iteration"``) and after
        each batch of new designs within one (``"batch"``), in the tuner's thread. If it returns
        a true value or raises StopIteration, the search stops before the next batch and the
        best design so far is returned, with ``interrupted=True`` (as scipy's
        ``differential_evolution`` takes it). Any other exception propagates. It does not change
        the search: the same design, bit for bit, as without it.

    Returns
    -------
    TuneResult
        The best design found (feasible first, then the lowest objective; else the smallest
        violation), its start, history and costs.

    Raises
    ------
    ParameterError
        An argument out of its range, named.
    ScenarioError
        The base or a robust sample does not compile, or the controller is not ADRC.

    Notes
    -----
    Ctrl-C (KeyboardInterrupt) once a design has been evaluated stops the search likewise, with
    ``interrupted=True``. A compiled batch is never interrupted: a stop takes effect when the
    running batch returns (DE's population goes in batches of about
    :data:`DE_BATCH_PER_THREAD` simulations per thread for that reason).
    """
    if solver not in SOLVERS:
        raise ParameterError("solver", solver, f"one of {SOLVERS}")
    if fd not in FD_SCHEMES:
        raise ParameterError("fd", fd, f"one of {FD_SCHEMES}")
    if not (fd_step == FD_SDO or (isinstance(fd_step, (int, float)) and not isinstance(fd_step, bool)
                                  and 0 < fd_step <= 0.1)):
        raise ParameterError("fd_step", fd_step, f"{FD_SDO!r} (SDO's relative step) or a log10 step in (0, 0.1]")
    if isinstance(decimate, bool) or not isinstance(decimate, int) or decimate < 1:
        raise ParameterError("decimate", decimate, "an integer >= 1 (1: every control sample, as SDO)")
    if callback is not None and not callable(callback):
        raise ParameterError("callback", callback, "None or a callable taking a TuneProgress")
    space = DesignSpace.make(variables, bounds, free)
    if start:
        base = base.updated({"controller": start})
    problem = Problem(base, requirements, space, decimate=decimate, threads=threads, backend=backend)
    z0 = problem.z0
    log = _Log(problem, (ProgressPrinter() if progress else None, callback))
    t0 = time.perf_counter()
    interrupted = False
    try:
        ev0 = problem.evaluate(z0)[0]
        log(z0)
        scale = max(1.0, abs(ev0.objective) if math.isfinite(ev0.objective) else 1.0)
        if solver == "slsqp":
            msg = _slsqp(problem, z0, log, maxiter, fd_step, ftol * scale, fd)
        elif solver == "nelder-mead":
            msg = _nelder_mead(problem, z0, log, maxiter, 100.0 * scale)
        else:
            msg = _de(problem, z0, log, maxiter, 100.0 * scale, seed, popsize)
    except KeyboardInterrupt:
        if problem.best_z is None:  # nothing evaluated yet: nothing to return
            raise
        msg, interrupted = "interrupted (Ctrl-C): best design so far kept", True
    except _Stopped:
        msg, interrupted = "stopped by the callback: best design so far kept", True
    finally:
        problem.observer = None
    wall = time.perf_counter() - t0
    ev0 = problem.evaluate(z0)[0]  # (cached: both were evaluated)
    zb = problem.best_z
    final = problem.evaluate(zb)[0]
    return TuneResult(z=zb, scenario=problem.scenario(zb), start_scenario=problem.base, start=ev0, final=final, names=problem.names,
                      history=log.rows, simulations=problem.simulations, designs=problem.designs,
                      wall_time=wall, solver=solver, message=str(msg), interrupted=interrupted)


def evaluate_design(base: Scenario, requirements: Requirements, variables: str = "paper") -> tuple:
    """(Evaluation, constraint names, failures) of the base scenario's own gains (e.g. Table 2).

    ``failures`` lists (robust sample, its parameters, message) for every run that diverged.

    Parameters
    ----------
    base : qmadrc.scenario.Scenario
        The scenario, with its controller's gains as the design evaluated.
    requirements : qmadrc.requirements.Requirements
    variables : str, default "paper"
        The design space whose stability constraints are reported (see :func:`tune`).

    Returns
    -------
    tuple
        ``(Evaluation, list of str, list of (int, dict, str))``.
    """
    problem = Problem(base, requirements, DesignSpace.make(variables))
    ev = problem.evaluate(problem.z0)[0]
    fails = [(i, problem.samples[i], msg) for i, msg in problem.failures.get(problem.z0.tobytes(), [])]
    return ev, problem.names, fails


GENERIC_START = {"eso_gains": [30.0, 300.0, 1000.0],
                 "kp": {ch: 10.0 for ch in CHANNELS}, "kd": {ch: 5.0 for ch in CHANNELS}}
"""A deliberately generic first guess (not Table 2) for demonstrations and tests."""

__all__ = ["DesignSpace", "Problem", "TuneResult", "TuneProgress", "ProgressPrinter", "tune", "evaluate_design",
           "GENERIC_START", "PAPER_ESO_GAINS", "check_eso_gains"]
