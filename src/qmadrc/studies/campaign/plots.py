"""A campaign's figures: metric histograms, each metric against each parameter (pass / fail),
the worst members' responses beside the nominal run, and the sensitivity indices."""

from __future__ import annotations

import textwrap

import numpy as np
from matplotlib.figure import Figure

from ...figures import figstyle
from . import CampaignResult
from .execute import DIVERGED, OK

PASS, FAIL, GONE = "#1f77b4", "#d62728", "#7f007f"
MAX_METRICS, MAX_PARAMS = 3, 6


def _metrics(r: CampaignResult) -> list[str]:
    names = [c.metric for c in r.campaign.criteria]
    if r.campaign.sensitivity:
        names.append(r.campaign.sensitivity.metric)
    names += ["altitude.iae", "roll.overshoot_pct", "altitude.max_error"]
    out = []
    for n in names:
        if n not in out and np.isfinite(r.metric(n)).any():
            out.append(n)
    return out[:MAX_METRICS]


def _limits(r, name):
    return [(c.min, c.max) for c in r.campaign.criteria if c.metric == name]


def histograms(r: CampaignResult) -> Figure:
    """One histogram per shown metric (the criteria's, the sensitivity metric, then a few
    defaults; at most MAX_METRICS), passing and failing members stacked, the limits dashed.

    Parameters
    ----------
    r : CampaignResult
        The campaign's result.

    Returns
    -------
    matplotlib.figure.Figure
    """
    names = _metrics(r)
    fig = figstyle.figure((3.3 * max(len(names), 1), 3.2))
    passed = r.passed
    for j, name in enumerate(names):
        ax = fig.add_subplot(1, len(names), j + 1)
        v = r.metric(name)
        ok = np.isfinite(v)
        bins = np.histogram_bin_edges(v[ok], bins=min(40, max(5, int(np.sqrt(ok.sum())))))
        ax.hist([v[ok & passed], v[ok & ~passed]], bins=bins, stacked=True, color=[PASS, FAIL],
                label=["pass", "fail"])
        for lo, hi in _limits(r, name):
            for lim in (lo, hi):
                if lim is not None:
                    ax.axvline(lim, color="k", ls="--", lw=1)
        ax.set_xlabel(name)
        ax.set_ylabel("members" if j == 0 else "")
        if j == 0:
            ax.legend(fontsize=7)
    fig.suptitle(f"{r.campaign.name}: {int(passed.sum())} of {r.n} pass", fontsize=10)
    fig.tight_layout()
    return fig


def scatter(r: CampaignResult) -> Figure:
    """Each shown metric against each varied parameter (at most MAX_PARAMS), passing members
    blue, failing red, diverged ones as crosses along the top; the limits dashed.

    Parameters
    ----------
    r : CampaignResult
        The campaign's result.

    Returns
    -------
    matplotlib.figure.Figure
    """
    names = _metrics(r)
    params = r.campaign.parameters[:MAX_PARAMS]
    fig = figstyle.figure((2.6 * max(len(params), 1), 2.3 * max(len(names), 1)))
    passed = r.passed
    for a, name in enumerate(names):
        y = r.metric(name)
        for b, p in enumerate(params):
            ax = fig.add_subplot(len(names), len(params), a * len(params) + b + 1)
            x = r.values[r.campaign.parameters.index(p)]
            if not p.numeric:
                labels = [str(v) for v in p.args["values"]]
                x = np.array([labels.index(str(v)) for v in x], dtype=float)
                ax.set_xticks(range(len(labels)), labels, fontsize=6)
            x = np.asarray(x, dtype=float)
            for mask, col, lab in ((passed, PASS, "pass"), (~passed, FAIL, "fail")):
                ax.scatter(x[mask], y[mask], s=4, color=col, alpha=0.6, lw=0, label=lab)
            gone = r.status == DIVERGED
            if gone.any():  # no metric to place them by: a row of crosses along the top, at their values
                # above every member and every limit drawn, so that no cross reads as a value
                fin = np.concatenate([y[np.isfinite(y)], [v for lims in _limits(r, name) for v in lims
                                                          if v is not None]])
                top = (fin.max() + 0.08 * (np.ptp(fin) or abs(fin.max()) or 1.0)) if len(fin) else 0.0
                ax.scatter(x[gone], np.full(int(gone.sum()), top), s=14, marker="x", color=GONE, lw=0.8,
                           label=f"diverged ({int(gone.sum())})", clip_on=False)
                if a == 0 and b == 0:
                    ax.legend(fontsize=6, loc="lower right")
            for lo, hi in _limits(r, name):
                for lim in (lo, hi):
                    if lim is not None:
                        ax.axhline(lim, color="k", ls="--", lw=0.8)
            if a == len(names) - 1:
                ax.set_xlabel(p.key, fontsize=7)
            if b == 0:
                ax.set_ylabel(name, fontsize=7)
            ax.tick_params(labelsize=6)
    gone = int((r.status == DIVERGED).sum())
    lines = ["each metric against each parameter (red: fails)"]
    if gone:
        lines.append(f"purple crosses along the top: the {gone} diverged members (no metric)")
    # One column of panels is narrower than the title: wrap it to the figure's width (about
    # 6.5 points per character at 10 points), or it is clipped on both sides.
    width = int(fig.get_figwidth() * 72 / 6.5)
    fig.suptitle("\n".join(textwrap.fill(ln, width) for ln in lines), fontsize=10)
    fig.tight_layout()
    return fig


def _logged_run(s):
    """A scenario's log and, if it diverged, its stop time: a diverged run is kept up to the
    last logged period before it stopped."""
    from ...sim import engine
    from ...sim.batch import simulate_batch
    from .execute import member_result

    every = max(1, s.n_steps // 2000)
    out = simulate_batch([s], log="decimated", decimate=every, threads=1)
    res = member_result(out, 0, s)
    if out.status[0] == engine.OK:
        return res, None
    rows = int(np.ceil(out.info[0, engine.INFO_DONE] / every))
    kept = res.data[:rows]
    kept = kept[np.all(np.isfinite(kept), axis=1)]
    from ...sim.result import Result

    return Result(kept, res.columns, scenario=s), float(out.info[0, engine.INFO_TIME])


def worst(r: CampaignResult, k: int = 4) -> Figure:
    """The worst members' altitude, roll and pitch, rerun with a log, beside the base scenario; a
    diverged member is drawn up to where it stopped (marked there).

    Parameters
    ----------
    r : CampaignResult
        The campaign's result.
    k : int, default 4
        How many of the worst members (:meth:`CampaignResult.worst`) to draw.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = figstyle.figure((9.0, 6.0))
    axes = [fig.add_subplot(3, 1, i + 1) for i in range(3)]
    runs = [("base scenario", r.campaign.base, "k")]
    colours = ["#d62728", "#ff7f0e", "#9467bd", "#8c564b"]
    for j, i in enumerate(r.worst(k)):
        runs.append((f"member {i}", r.member_scenario(i), colours[j % len(colours)]))
    for label, s, col in runs:
        res, stop = _logged_run(s)
        if stop is not None:
            label += f" (diverged at {stop:.2f} s)"
        for ax, (sig, ref, scale) in zip(axes, (("z", "z_ref", 1.0), ("phi", "phi_ref", 57.29577951308232),
                                                ("theta", "theta_ref", 57.29577951308232))):
            y = res[sig] * scale
            ax.plot(res.t, y, color=col, lw=1.0 if col != "k" else 1.5, label=label)
            if stop is not None and len(y):
                ax.plot(res.t[-1], y[-1], marker="x", color=col, ms=7, mew=1.5)
            if col == "k":
                ax.plot(res.t, res[ref] * scale, color="0.6", ls=":", lw=1)
    for ax, lab in zip(axes, ("z, m", "roll, deg", "pitch, deg")):
        ax.set_ylabel(lab)
    axes[-1].set_xlabel("t, s")
    axes[0].legend(fontsize=7, ncol=3)
    axes[0].set_title("the worst members (smallest criterion margin) and the base scenario; x: where a diverged "
                      "run stopped", fontsize=10)
    fig.tight_layout()
    return fig


def sensitivity_bars(sens: dict) -> Figure | None:
    """The sensitivity indices as bars per parameter (Sobol: first order and total; Morris: mu*
    and sigma) with their 95 % intervals, or None without indices.

    Parameters
    ----------
    sens : dict or None
        What :func:`qmadrc.campaign.report.sensitivity` returned.

    Returns
    -------
    matplotlib.figure.Figure or None
    """
    if not sens or "indices" not in sens:
        return None
    keys = list(sens["indices"])
    ix = sens["indices"]
    fig = figstyle.figure((max(4.0, 1.2 * len(keys) + 2), 3.4))
    ax = fig.add_subplot(1, 1, 1)
    x = np.arange(len(keys))
    if sens["method"] == "sobol":
        pairs = (("S1", "S1_conf", "first order"), ("ST", "ST_conf", "total"))
    else:
        pairs = (("mu_star", "mu_star_conf", "mu* (mean |elementary effect|)"), ("sigma", None, "sigma"))
    for j, (k, conf, lab) in enumerate(pairs):
        vals = [ix[p][k] or 0.0 for p in keys]
        err = [ix[p][conf] or 0.0 for p in keys] if conf else None
        ax.bar(x + (j - 0.5) * 0.38, vals, 0.38, yerr=err, capsize=3, label=lab)
    ax.set_xticks(x, keys, rotation=20, ha="right", fontsize=7)
    ax.set_ylabel(sens["metric"])
    ax.set_title(f"{sens['method']} sensitivity of {sens['metric']} (95 % intervals)", fontsize=10)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def figures(r: CampaignResult, sens: dict | None) -> dict:
    """The campaign's figures by name: ``histograms``, ``scatter``, ``worst`` and, with indices,
    ``sensitivity``.

    Parameters
    ----------
    r : CampaignResult
        The campaign's result.
    sens : dict or None
        Its sensitivity indices.

    Returns
    -------
    dict
        {name: matplotlib.figure.Figure}.
    """
    with figstyle.style():
        out = {"histograms": histograms(r), "scatter": scatter(r), "worst": worst(r)}
        bars = sensitivity_bars(sens)
        if bars is not None:
            out["sensitivity"] = bars
    return out
