"""A campaign's outputs: samples.csv, summary.json, sensitivity indices, figures and the worst
members as scenario files (``qmadrc simulate worst/member_42.toml`` reruns one exactly)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from . import CampaignResult, wilson
from .execute import OK, STATUS_NAMES
from .spec import METRICS

PERCENTILES = (5, 50, 95)
N_WORST = 5


def _num(v):
    v = float(v)
    return v if math.isfinite(v) else None


def summary(r: CampaignResult, sens: dict | None = None) -> dict:
    """summary.json's content: the pass rate with its Wilson 95 % interval, the criteria, the
    failures by reason, each metric's percentiles, the worst members and the run's facts.

    Parameters
    ----------
    r : CampaignResult
        The campaign's result.
    sens : dict or None, default None
        Its sensitivity indices (:func:`sensitivity`).

    Returns
    -------
    dict
        JSON-ready (a value that is not finite is None).
    """
    passed = r.passed
    k = int(passed.sum())
    lo, hi = wilson(k, r.n)
    reasons = r.reasons()
    failures = {}
    for i in np.flatnonzero(~passed):
        key = reasons[int(i)].split(":", 1)[0] if r.status[i] != OK else "criteria"
        failures.setdefault(key, []).append(int(i))
    stats = {}
    for name in list(METRICS) + list(r.extra_names or ()):
        v = r.metric(name)
        v = v[np.isfinite(v)]
        if len(v):
            stats[name] = {**{f"p{q}": float(np.percentile(v, q)) for q in PERCENTILES}, "max": float(v.max()),
                           "n": int(len(v))}
    c = r.campaign
    return {
        "campaign": c.name, "source": c.source, "n": r.n,
        "ran": int((r.status == OK).sum()),
        "passed": k,
        "pass_rate": k / r.n,
        "pass_rate_wilson95": [lo, hi],
        "criteria": [cr.describe() for cr in c.criteria]
        + ([f"every requirement of {c.requirements[1]}"] if c.requirements else []),
        "requirements": None if r.constraints is None else {
            "file": c.requirements[1],
            "violated_by": {n: int(np.sum(~(np.nan_to_num(r.constraints[:, j], nan=np.inf) <= r.tolerances[j])))
                            for j, n in enumerate(r.constraint_names)},
            "worst_distance": {n: _num(np.nanmax(r.constraints[:, j])) if np.isfinite(r.constraints[:, j]).any()
                               else None for j, n in enumerate(r.constraint_names)}},
        "failures": {"count": int((~passed).sum()),
                     "by_reason": {key: {"count": len(ix), "members": ix[:20]} for key, ix in failures.items()},
                     "first": [{"member": int(i), "reason": reasons[int(i)]} for i in np.flatnonzero(~passed)[:20]]},
        "parameters": [{"key": p.key, "distribution": p.distribution, **p.args} for p in c.parameters],
        "plan": c.sensitivity.method + " (SALib)" if c.sensitivity else c.plan,
        "seed": c.seed,
        "metrics": stats,
        "worst": [{"member": i, "file": f"worst/member_{i}.toml", "reason": reasons[i] or "passed (smallest margin)"}
                  for i in r.worst(N_WORST)],
        "sensitivity": sens,
        "backend": r.backend,
        "wall_time_s": r.wall_time,
        "resumed_members": r.resumed,
        "steps": r.steps,
    }


def sensitivity(r: CampaignResult) -> dict | None:
    """SALib's indices of the campaign's sensitivity metric (None without [sensitivity]).

    Parameters
    ----------
    r : CampaignResult
        The campaign's result.

    Returns
    -------
    dict or None
        ``method``, ``metric`` and either ``indices`` ({parameter: {index: value}}) or
        ``skipped`` (why: a member without the metric).
    """
    s = r.campaign.sensitivity
    if s is None:
        return None
    from .sampling import salib_problem

    Y = r.metric(s.metric)
    problem = salib_problem(r.campaign.parameters)
    base = {"method": s.method, "metric": s.metric}
    bad = np.flatnonzero(~np.isfinite(Y))
    if len(bad):
        return {**base, "skipped": f"{len(bad)} members have no {s.metric} (diverged, refused or undefined; "
                                   f"first: member {int(bad[0])}): the indices need every member"}
    if s.method == "sobol":
        from SALib.analyze import sobol

        Si = sobol.analyze(problem, Y, calc_second_order=False, seed=r.campaign.seed)
        keys = ("S1", "S1_conf", "ST", "ST_conf")
    else:
        from SALib.analyze import morris

        Si = morris.analyze(problem, r.U, Y, num_levels=s.levels, seed=r.campaign.seed)
        keys = ("mu", "mu_star", "sigma", "mu_star_conf")
    return {**base, "indices": {p.key: {k: _num(Si[k][j]) for k in keys}
                                for j, p in enumerate(r.campaign.parameters)}}


def write_csv(r: CampaignResult, path: Path) -> None:
    """Write samples.csv: one row per member with its parameter values, seed, status, pass,
    reason, metrics, requirement distances and extra metrics (floats as their repr).

    Parameters
    ----------
    r : CampaignResult
        The campaign's result.
    path : pathlib.Path
        The file (replaced).
    """
    passed = r.passed
    reasons = r.reasons()
    keys = [p.key for p in r.campaign.parameters]
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        req = [] if r.constraints is None else [f"requirement: {n}" for n in r.constraint_names]
        extra = list(r.extra_names or ())  # after every other column: their places stay where they were
        w.writerow(["member"] + keys + ["seed", "status", "pass", "reason"] + list(METRICS) + req + extra)
        M = r.metrics.reshape(r.n, -1)
        for i in range(r.n):
            cons = ([] if r.constraints is None else list(r.constraints[i])) + (
                [] if r.extras is None else list(r.extras[i]))
            w.writerow([i] + [_cell(v[i]) for v in r.values]
                       + ["" if r.seeds is None else int(r.seeds[i]), STATUS_NAMES[int(r.status[i])],
                          "true" if passed[i] else "false", reasons[i]]
                       + [repr(float(x)) if math.isfinite(x) else "" for x in list(M[i]) + cons])


def _cell(v):
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    if isinstance(v, (np.integer,)):
        return int(v)
    return v


def write(r: CampaignResult, folder: Path, figures: bool = True) -> dict:
    """Every output into ``folder``; returns the summary.

    Parameters
    ----------
    r : CampaignResult
        The campaign's result.
    folder : pathlib.Path
        The output folder (it must not hold ``worst/`` or ``figures/`` yet).
    figures : bool, default True
        Write ``figures/`` too.

    Returns
    -------
    dict
        The summary (:func:`summary`).
    """
    folder = Path(folder)
    sens = sensitivity(r)
    s = summary(r, sens)
    write_csv(r, folder / "samples.csv")
    (folder / "worst").mkdir()
    for i in r.worst(N_WORST):
        r.member_scenario(i).save(folder / "worst" / f"member_{i}.toml")
    (folder / "campaign.toml").write_text(r.campaign.text or "", encoding="utf-8")
    (folder / "base.toml").write_text(r.campaign.base.to_toml(), encoding="utf-8")
    if figures:
        from . import plots

        (folder / "figures").mkdir()
        for name, fig in plots.figures(r, sens).items():
            fig.savefig(folder / "figures" / f"{name}.png")
    (folder / "summary.json").write_text(json.dumps(s, indent=1, allow_nan=False), encoding="utf-8")
    return s
