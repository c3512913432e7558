"""Campaigns: Monte Carlo, sensitivity and fault studies over thousands of runs.

>>> from qmadrc.campaign import Campaign, run
>>> c = Campaign.from_toml('''
... [campaign]
... samples = 16
... [base]
... simulation = { duration = 1.0 }
... [[parameter]]
... key = "vehicle.mass"
... distribution = "uniform"
... low = 1.8
... high = 2.4
... [[criterion]]
... metric = "altitude.max_error"
... max = 6.0
... ''')
>>> r = run(c, quiet=True)
>>> r.n, int(r.passed.sum())
(16, 16)

The flow: :mod:`.spec` (the campaign file, validated) -> :mod:`.sampling` (unit points of the
plan, each parameter's inverse CDF, per-member seeds) -> :mod:`.execute` (chunks on this machine
or a Dask cluster, kept as they finish) -> :class:`CampaignResult` -> :mod:`.report`
(samples.csv, summary.json, figures, the worst members as scenario files).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...sim.metrics import METRIC_NAMES
from . import execute, sampling
from .execute import OK, REFUSED, STATUS_NAMES
from .spec import Campaign

__all__ = ["Campaign", "CampaignResult", "run", "wilson"]


def wilson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a pass rate k / n (scipy.stats.binomtest).

    Parameters
    ----------
    k : int
        Members that passed.
    n : int
        Members in all.
    confidence : float, default 0.95
        The interval's confidence level.

    Returns
    -------
    tuple of float
        (low, high), NaN for n = 0.
    """
    from scipy.stats import binomtest

    if n == 0:
        return (math.nan, math.nan)
    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    return (float(ci.low), float(ci.high))


@dataclass
class CampaignResult:
    """Every member's outcome: parameter values, seeds, metrics, status, and the run's facts.

    Parameters
    ----------
    campaign : Campaign
        The campaign that ran.
    U : numpy.ndarray
        (n, d) unit-hypercube points of the plan.
    values : list
        Per parameter, its n values.
    seeds : numpy.ndarray or None
        (n,) per-member seeds (None unless the campaign gives each member its own).
    metrics : numpy.ndarray
        (n, 4, NMET) channel metrics (channels in engine order, :data:`qmadrc.metrics.METRIC_NAMES`).
    status : numpy.ndarray
        (n,) ``execute.OK``, ``DIVERGED`` or ``REFUSED``.
    messages : list of str
        (n,) why a member did not run to the end (``""`` if it did).
    wall_time : float
        Time the members took, s (resumed ones excluded).
    steps : int
        Control periods simulated.
    backend : str
        ``"local"`` or ``"dask (<scheduler>)"``.
    constraints : numpy.ndarray or None, default None
        (n, c) signed distances of ``campaign.requirements`` (> tolerance: violated).
    constraint_names : list of str or None, default None
        Their names.
    tolerances : numpy.ndarray or None, default None
        (c,) their tolerances.
    resumed : int, default 0
        Members taken from ``<out>.partial`` (``--resume``).
    extras : numpy.ndarray or None, default None
        (n, len(extra_names)) mission, landing and arm-event values.
    extra_names : list of str or None, default None
        Their metric names (``"mission.waypoints_reached"``, ...).
    partial : execute.Store or None, default None
        ``<out>.partial``, still locked (``run(..., keep=True)``).
    """
    campaign: Campaign
    U: np.ndarray  # (n, d) unit points
    values: list  # per parameter, its n values
    seeds: np.ndarray | None
    metrics: np.ndarray  # (n, 4, NMET)
    status: np.ndarray  # (n,) execute.OK / DIVERGED / REFUSED
    messages: list  # (n,) why a member did not run to the end ("" if it did)
    wall_time: float
    steps: int
    backend: str
    constraints: np.ndarray | None = None  # (n, constraints) signed distances of campaign.requirements
    constraint_names: list | None = None
    tolerances: np.ndarray | None = None
    resumed: int = 0  # members taken from <out>.partial (--resume): not part of wall_time
    extras: np.ndarray | None = None  # (n, len(extra_names)): mission, landing and arm-event values
    extra_names: list | None = None
    partial: "execute.Store | None" = None  # <out>.partial, still locked (run(..., keep=True))

    @property
    def n(self) -> int:
        """The number of members."""
        return len(self.status)

    def metric(self, name: str) -> np.ndarray:
        """One metric ("altitude.iae", "mission.waypoints_reached") of every member, NaN where it
        did not run or has no such value.

        Parameters
        ----------
        name : str
            ``"<channel>.<metric>"`` or one of ``extra_names``.

        Returns
        -------
        numpy.ndarray
            (n,).
        """
        if self.extra_names and name in self.extra_names:
            return self.extras[:, self.extra_names.index(name)]
        ch, _, m = name.partition(".")
        return self.metrics[:, list(("roll", "pitch", "yaw", "altitude")).index(ch), METRIC_NAMES.index(m)]

    @property
    def passed(self) -> np.ndarray:
        """Ran to the end and met every criterion."""
        ok = self.status == OK
        for c in self.campaign.criteria:
            v = self.metric(c.metric)
            ok &= np.array([c.check(x) for x in v], dtype=bool)
        if self.constraints is not None:
            ok &= np.all(np.nan_to_num(self.constraints, nan=np.inf) <= self.tolerances, axis=1)
        return ok

    def reasons(self) -> list[str]:
        """Why each member failed ("" if it passed)."""
        out = []
        crit = [(c, self.metric(c.metric)) for c in self.campaign.criteria]
        for i in range(self.n):
            if self.status[i] != OK:
                out.append(f"{STATUS_NAMES[int(self.status[i])]}: {self.messages[i]}")
                continue
            bad = [f"{c.metric} = {v[i]:.4g} (needs {c.describe().split(' ', 1)[1]})" if math.isfinite(v[i])
                   else f"{c.metric} undefined (needs {c.describe().split(' ', 1)[1]})" for c, v in crit
                   if not c.check(v[i])]
            if self.constraints is not None:
                over = self.constraints[i] - self.tolerances
                viol = np.flatnonzero(over > 0)
                if len(viol):
                    j = int(viol[np.argmax(over[viol])])
                    bad.append(f"{len(viol)} requirement(s) violated, most '{self.constraint_names[j]}' by "
                               f"{self.constraints[i, j]:+.4g}")
            out.append("; ".join(bad))
        return out

    def margin(self) -> np.ndarray:
        """Each member's smallest criterion slack, relative to its limit (-inf for a member that did
        not run); without criteria, minus the first criterion-less metric (altitude.iae)."""
        if not self.campaign.criteria:
            m = -self.metric(self.campaign.sensitivity.metric if self.campaign.sensitivity else "altitude.iae")
        else:
            m = np.full(self.n, np.inf)
            for c in self.campaign.criteria:
                v = self.metric(c.metric)
                for lim, sign in ((c.max, 1.0), (c.min, -1.0)):
                    if lim is not None:
                        m = np.minimum(m, sign * (lim - v) / max(abs(lim), 1e-12))
        if self.constraints is not None:  # and the requirements' signed distances, in their units
            m = np.minimum(m, -np.max(np.nan_to_num(self.constraints, nan=np.inf) - self.tolerances, axis=1))
        m = np.where(np.isfinite(m), m, -np.inf)
        m[self.status != OK] = -np.inf
        return m

    def worst(self, k: int = 5) -> list[int]:
        """The ``k`` members that ran (to the end or until they diverged) with the smallest margin.
        A refused member is not among them: it has no scenario to rerun (samples.csv and
        summary.json's failures give it with the reason).

        Parameters
        ----------
        k : int, default 5
            How many.

        Returns
        -------
        list of int
            Member indices, worst first.
        """
        order = np.argsort(self.margin(), kind="stable")
        return [int(i) for i in order[self.status[order] != REFUSED][:k]]

    def member_scenario(self, i: int):
        """Member i as a scenario (``simulate`` reruns it exactly).

        Parameters
        ----------
        i : int
            The member's index.

        Returns
        -------
        qmadrc.scenario.Scenario
            Named ``<campaign>-member-<i>``, its description listing the member's values.
        """
        from .spec import member

        c = self.campaign
        s = member(c.base, c.base.to_dict(), c.parameters, [v[i] for v in self.values],
                   None if self.seeds is None else int(self.seeds[i]))
        from dataclasses import replace

        # the file's name only: a scenario that is handed on should not carry this machine's folders
        return replace(s, name=f"{c.name}-member-{i}",
                       description=f"member {i} of campaign {c.name!r} ({Path(c.source).name}): " + ", ".join(
                           f"{p.key} = {_fmt(v[i])}" for p, v in zip(c.parameters, self.values)))


def _fmt(v) -> str:
    return f"{v:.6g}" if isinstance(v, (float, np.floating)) else str(v)


def run(c: Campaign, out: Path | None = None, *, workers: int | None = None, scheduler: str | None = None,
        resume: bool = False, chunk: int | None = None, quiet: bool = False, keep: bool = False) -> CampaignResult:
    """Run every member of ``c``: locally (the batch kernel on ``workers`` threads, default all
    cores) or on Dask (``scheduler`` = "local" for a LocalCluster of ``workers`` processes, or an
    address). The base scenario runs first: if it diverges (SimulationDiverged) or is refused
    (ScenarioError), no member runs. With ``out``, finished chunks are kept in ``<out>.partial``,
    locked against a second campaign into it while this one runs; the caller removes it once
    the outputs are written. ``keep=True`` keeps the lock after the return, in
    :attr:`CampaignResult.partial` (``r.partial.remove()`` removes the folder and releases it).

    Parameters
    ----------
    c : Campaign
        The campaign.
    out : pathlib.Path or None, default None
        The output folder whose ``<out>.partial`` keeps finished chunks (None: nothing kept).
    workers : int or None, default None
        Threads (local) or LocalCluster processes (None: every core).
    scheduler : str or None, default None
        ``"local"`` or a Dask scheduler's address (None: run here, without Dask).
    resume : bool, default False
        Take the chunks already in ``<out>.partial`` instead of running them again.
    chunk : int or None, default None
        Members per chunk (None: the campaign's ``chunk``).
    quiet : bool, default False
        No progress on stderr.
    keep : bool, default False
        Keep ``<out>.partial`` locked after the return.

    Returns
    -------
    CampaignResult
    """
    import time

    U, seeds = execute.plan(c)
    size = chunk or c.chunk
    tasks = execute.chunks(c, U, seeds, size)
    client = cluster = None
    store = None
    try:
        if scheduler:  # before anything is written: an unreachable cluster leaves nothing behind
            client, cluster = execute.connect(scheduler, workers)
        # the folder first: a second campaign into it is refused at once, and one whose base
        # fails leaves it as it was (a new, empty one is removed below)
        store = execute.Store(Path(out), c, U, size, resume) if out is not None else None
        execute.check_base(c, client)
        done = store.done(tasks) if store is not None else {}
        if store is not None and store.damaged and not quiet:
            print(f"campaign: {len(store.damaged)} kept chunk(s) could not be read whole ({', '.join(store.damaged[:3])}"
                  f"{', ...' if len(store.damaged) > 3 else ''}): running them again", file=sys.stderr, flush=True)
        todo = [t for t in tasks if t.index not in done]
        progress = execute.Progress(len(U), sum(len(r["status"]) for r in done.values()), quiet)
        t0 = time.perf_counter()
        if client is not None:
            results = execute.run_dask(todo, store, progress, client)
            backend = f"dask ({scheduler})"
        else:
            results = execute.run_local(todo, store, progress, workers)
            backend = "local"
        wall = time.perf_counter() - t0
    except BaseException:
        if store is not None:
            store.discard_if_empty()
            store.close()
        raise
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    if store is not None and not keep:
        store.close()
    by = {**done, **{r["index"]: r for r in results}}
    parts = [by[t.index] for t in tasks]
    names = tols = cons = None
    if c.requirements is not None:
        names, tols = execute.requirement_names(c.base, c.requirements)
        cons = np.concatenate([p["constraints"] for p in parts])
    extra = c.extra_metrics
    return CampaignResult(
        campaign=c, U=U, values=sampling.values(c.parameters, U), seeds=seeds,
        metrics=np.concatenate([p["metrics"] for p in parts]), status=np.concatenate([p["status"] for p in parts]),
        messages=[m for p in parts for m in p["messages"]], wall_time=wall,
        steps=int(sum(p["steps"] for p in parts)), backend=backend, constraints=cons, constraint_names=names,
        tolerances=tols, resumed=int(sum(len(r["status"]) for r in done.values())),
        extras=np.concatenate([p["extras"] for p in parts]) if extra else None, extra_names=extra or None,
        partial=store if keep else None)
