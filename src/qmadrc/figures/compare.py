"""Several runs side by side: the same signals overlaid and their metrics in one table.

A run directory is what ``qmadrc simulate SCENARIO --out DIR`` writes: ``timeseries.csv``
(a header row of column names; ``t`` and the 12 states always, any other column possibly
absent), ``metrics.json`` (``channels``, optionally ``landing`` and ``mission``) and
``scenario.toml``. :func:`compare` reads each one, refuses (naming the path) anything that is
not a run directory, and writes into its output folder:

* ``figures/``: per channel (``roll.png``, ``pitch.png``, ``yaw.png``, ``altitude.png``) the
  state with its reference above and the channel's input below; ``top_view.png`` (x-y paths,
  with their references when logged and the missions' waypoints, each distinct set once);
  ``position_error.png`` (x, y, z against their references where logged, else the positions).
* ``metrics.md``: one table row per run for each channel's main metrics and, when any run has
  them, the landing and mission metrics, and a row per arm or payload event; each run's
  metrics.json values rounded to :data:`SIGNIFICANT` significant digits ('-' for null or absent).
* ``metrics.json``: the same numbers, by label, exactly as in the runs' files.

Labels default to the run directories' names, made unique by a ``-2``, ``-3``, ... suffix.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..blocks import _layout
from ..blocks.channels import BY_NAME, PAPER_ORDER
from ..errors import ScenarioError, show
from . import figstyle
from .figstyle import FIGSIZE
from ..sim.result import Result

__all__ = ["compare", "load_run", "load_runs", "write_comparison", "check_out_not_a_run", "MAIN_METRICS", "Run"]

RUN_FILES = ("timeseries.csv", "metrics.json")
MAIN_METRICS = ("rise_time", "settling_time", "overshoot_pct", "steady_state_error", "iae", "max_error",
                "state_rmse", "disturbance_rmse", "peak_control", "effort")
SECTIONS = ("landing", "mission")
EVENT_METRICS = ("altitude_dip", "attitude_peak_deg", "recovery_time", "peak_control")
SIGNIFICANT = 4  # digits of a metric in metrics.md (metrics.json keeps every digit)


@dataclass
class Run:
    """One run directory, read: its log, its metrics and the label it is shown under.

    Parameters
    ----------
    path : pathlib.Path
        The run directory.
    label : str
        Its label in the figures and tables.
    result : qmadrc.result.Result
        Its ``timeseries.csv``.
    metrics : dict, default {}
        Its ``metrics.json``.
    """
    path: Path
    label: str
    result: Result
    metrics: dict = field(default_factory=dict)

    @property
    def scenario_dict(self) -> dict:
        """The scenario copied into metrics.json (``{}`` when absent)."""
        s = self.metrics.get("scenario")
        return s if isinstance(s, dict) else {}

    @property
    def controller(self) -> str:
        """The run's controller kind from its scenario, ``"?"`` when not recorded."""
        c = self.scenario_dict.get("controller")
        return str(c.get("kind", "?")) if isinstance(c, dict) else "?"

    @property
    def name(self) -> str:
        """The run's scenario name, ``"?"`` when not recorded."""
        return str(self.scenario_dict.get("name", "?"))


def _scenario(path: Path, metrics: dict):
    """The run's Scenario (from scenario.toml, else metrics.json's copy), or None if neither reads."""
    from ..config.scenario import Scenario

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return Scenario.load(path / "scenario.toml")
        except Exception:
            pass
        try:
            return Scenario.from_dict(metrics["scenario"])
        except Exception:
            return None


def load_run(path, with_scenario: bool = True) -> tuple[Result, dict]:
    """(Result, metrics dict) of a run directory; its ``scenario`` attached when it reads.

    Refuses with a :class:`~qmadrc.errors.ScenarioError` naming the path: not a folder, no
    timeseries.csv or metrics.json, an unreadable file, or a log without ``t`` and the states.

    Parameters
    ----------
    path : str or os.PathLike
        The run directory.
    with_scenario : bool, default True
        Read its scenario (scenario.toml, else metrics.json's copy) into ``result.scenario``
        (None when neither reads).

    Returns
    -------
    result : qmadrc.result.Result
        The log (with ``waypoints`` set when the run flew a mission).
    metrics : dict
        metrics.json as read.
    """
    p = Path(path)
    hint = "(a run directory is the folder qmadrc simulate SCENARIO --out DIR writes)"
    if not p.is_dir():
        why = "not a folder" if p.exists() else "no such folder"
        raise ScenarioError(f"{str(path)!r} is not a run directory: {why} {hint}")
    missing = [f for f in RUN_FILES if not (p / f).is_file()]
    if missing:
        raise ScenarioError(f"{str(path)!r} is not a run directory: no {' or '.join(missing)} {hint}")
    try:
        metrics = json.loads((p / "metrics.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise ScenarioError(f"{str(p / 'metrics.json')!r} cannot be read as JSON ({e})") from None
    if not isinstance(metrics, dict) or not isinstance(metrics.get("channels"), dict):
        raise ScenarioError(f"{str(p / 'metrics.json')!r} is not a qmadrc metrics file (no \"channels\" table)")
    try:
        result = Result.read_csv(p / "timeseries.csv")
    except (OSError, ValueError, StopIteration, UnicodeDecodeError) as e:
        raise ScenarioError(f"{str(p / 'timeseries.csv')!r} cannot be read as a qmadrc time series ({e})") from None
    need = ("t",) + _layout.STATE_NAMES
    absent = [c for c in need if c not in result]
    if absent:
        raise ScenarioError(f"{str(p / 'timeseries.csv')!r} lacks the column(s) {', '.join(absent)}")
    if len(result) == 0 or result.data.shape[1] != len(result.columns):
        raise ScenarioError(f"{str(p / 'timeseries.csv')!r} has no rows or a row width unlike its header")
    if with_scenario:
        result.scenario = _scenario(p, metrics)
    mission = (metrics.get("scenario") or {}).get("mission") if isinstance(metrics.get("scenario"), dict) else None
    if isinstance(mission, dict) and isinstance(mission.get("waypoints"), list):
        result.waypoints = mission["waypoints"]  # read by plots_mission.waypoints_of
    return result, metrics


def _default_labels(paths) -> list[str]:
    base = [Path(p).absolute().name or str(p) for p in paths]
    out, seen = [], set()
    for b in base:
        lab, k = b, 1
        while lab in seen:
            k += 1
            lab = f"{b}-{k}"
        seen.add(lab)
        out.append(lab)
    return out


def _check_labels(labels, n) -> list[str]:
    labels = [str(s).strip() for s in labels]
    if len(labels) != n:
        raise ScenarioError(f"--labels: {len(labels)} label{'s' if len(labels) != 1 else ''} for {n} run "
                            f"director{'ies' if n != 1 else 'y'}; give one per run, comma-separated")
    for i, s in enumerate(labels):
        if not s:
            raise ScenarioError(f"--labels: label {i + 1} is empty")
    dup = sorted({s for s in labels if labels.count(s) > 1})
    if dup:
        raise ScenarioError(f"--labels: {show(dup)} given more than once; labels must differ")
    return labels


def load_runs(run_dirs, labels=None) -> list[Run]:
    """The runs, labelled, in the order given (refusals as :func:`load_run`; the labels' count
    and uniqueness checked before anything is read).

    Parameters
    ----------
    run_dirs : iterable of str or os.PathLike
        The run directories, at least one.
    labels : sequence of str or None, default None
        One non-empty, distinct label per run (None: the folders' names, made unique).

    Returns
    -------
    list of Run
    """
    run_dirs = list(run_dirs)
    if not run_dirs:
        raise ScenarioError("RUN_DIR: give at least one run directory")
    labels = _default_labels(run_dirs) if labels is None else _check_labels(labels, len(run_dirs))
    for d in run_dirs:  # every path checked before any log is read
        p = Path(d)
        if not p.is_dir() or any(not (p / f).is_file() for f in RUN_FILES):
            load_run(d)  # raises, naming it
    runs = []
    for d, lab in zip(run_dirs, labels):
        result, metrics = load_run(d)
        runs.append(Run(Path(d), lab, result, metrics))
    return runs


def check_out_not_a_run(out, run_dirs) -> None:
    """Refuse an output folder that is one of the runs or holds one (writing there would replace
    it); a folder inside a run directory is fine.

    Parameters
    ----------
    out : str or os.PathLike
        The output folder.
    run_dirs : iterable of str or os.PathLike
        The run directories.

    Raises
    ------
    qmadrc.errors.ScenarioError
        Naming the run directory at stake.
    """
    o = Path(out).expanduser().absolute().resolve()
    for d in run_dirs:
        r = Path(d).absolute().resolve()
        if o == r or o in r.parents:
            what = "is the run directory" if o == r else "contains the run directory"
            raise ScenarioError(f"--out {str(out)!r} {what} {str(d)!r}, which writing the comparison would "
                                f"replace; choose another folder (one inside a run directory is fine)")


# --- numbers ------------------------------------------------------------------------------


def _number(v: float) -> str:
    """``v`` to :data:`SIGNIFICANT` significant digits, plainly written from 1e-3 to 1e6 (a
    larger number's integer part in full), else in e-notation; no trailing zeros. The logs
    sample at the control period, so times like 39.999 are 40 s less one sample: 40."""
    if v == 0 or not math.isfinite(v):
        return "0" if v == 0 else str(v)
    e = math.floor(math.log10(abs(v)))
    if -3 <= e < 6:
        text = f"{v:.{max(0, SIGNIFICANT - 1 - e)}f}"
        return text.rstrip("0").rstrip(".") if "." in text else text
    mant, exp = f"{v:.{SIGNIFICANT - 1}e}".split("e")
    return (mant.rstrip("0").rstrip(".") if "." in mant else mant) + "e" + exp


def _cell(v) -> str:
    """A metric as text: floats to :data:`SIGNIFICANT` significant digits; '-' for null or absent."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return _number(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_cell(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {_cell(x)}" for k, x in v.items()) + "}"
    return str(v).replace("|", "\\|").replace("\n", " ")


def _keys(dicts, order=None) -> list[str]:
    seen = []
    for d in dicts:
        for k in (d or {}):
            if k not in seen:
                seen.append(k)
    if order is not None:
        return [k for k in order if k in seen]
    return seen


def _numbers(runs) -> dict:
    """Per label: the run's folder, scenario, controller, main channel metrics and the landing
    and mission sections it has (the values exactly as in its metrics.json)."""
    out = {}
    for r in runs:
        ch = r.metrics.get("channels", {})
        entry = {"run_dir": str(r.path), "scenario": r.name, "controller": r.controller,
                 "duration_s": _duration(r),
                 "channels": {c: {m: ch[c][m] for m in MAIN_METRICS if isinstance(ch.get(c), dict) and m in ch[c]}
                              for c in _channels(runs)}}
        for sec in SECTIONS:
            if isinstance(r.metrics.get(sec), dict):
                entry[sec] = r.metrics[sec]
        if isinstance(r.metrics.get("events"), list):
            entry["events"] = r.metrics["events"]
        out[r.label] = entry
    return out


def _duration(r: Run):
    """The run's simulation.duration; without its scenario, the log's span plus one sample (a
    log at the control period ends one period before the duration)."""
    sim = r.scenario_dict.get("simulation")
    if isinstance(sim, dict) and isinstance(sim.get("duration"), (int, float)) and not isinstance(
            sim.get("duration"), bool):
        return float(sim["duration"])
    t = r.result.t
    if len(t) < 2:
        return None
    return float(t[-1] - t[0] + (t[-1] - t[0]) / (len(t) - 1))


def _channels(runs) -> list[str]:
    names = _keys([r.metrics.get("channels", {}) for r in runs])
    return [c for c in ("roll", "pitch", "yaw", "altitude") if c in names] + [c for c in names if c not in BY_NAME]


def _md_label(s: str) -> str:
    return s.replace("|", "\\|")


def _table(head, rows) -> list[str]:
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def _markdown(runs, numbers) -> str:
    lines = [f"# Comparison of {len(runs)} run{'s' if len(runs) != 1 else ''}", "",
             f"Every number is the run's own metrics.json value to {SIGNIFICANT} significant digits (the "
             "metrics.json beside this file has every digit); '-' where it is null (undefined: never settled, "
             "no step, not recovered, ...) or absent. Units as in metrics.json: SI, so angles in rad "
             "(overshoot in %, times in s, altitude in m; the events' attitude peak in deg).", ""]
    lines += _table(["run", "folder", "scenario", "controller", "duration [s]"],
                    [[_md_label(r.label), _md_label(str(r.path)), _md_label(r.name), r.controller,
                      _cell(numbers[r.label]["duration_s"])] for r in runs])
    for ch in _channels(runs):
        cols = _keys([numbers[r.label]["channels"].get(ch) for r in runs], MAIN_METRICS)
        lines += ["", f"## {ch}", ""]
        lines += _table(["run"] + cols, [[_md_label(r.label)] + [_cell(numbers[r.label]["channels"].get(ch, {}).get(m))
                                                                  for m in cols] for r in runs])
    for sec in SECTIONS:
        have = [numbers[r.label].get(sec) for r in runs]
        if not any(h is not None for h in have):
            continue
        cols = _keys(have)
        lines += ["", f"## {sec}", ""]
        lines += _table(["run"] + cols, [[_md_label(r.label)] + ([_cell(h.get(c)) for c in cols] if h is not None
                                                                  else ["-"] * len(cols))
                                         for r, h in zip(runs, have)])
        missing = [r.label for r, h in zip(runs, have) if h is None]
        if missing:
            lines += ["", f"No {sec} metrics in: {', '.join(map(_md_label, missing))}."]
    have = [numbers[r.label].get("events") for r in runs]
    if any(have):
        lines += ["", "## events", ""]
        rows = []
        for r, evs in zip(runs, have):
            for e in evs or ():
                e = e if isinstance(e, dict) else {}
                rows.append([_md_label(r.label), _md_label(f"{e.get('kind', '?')} at {_cell(e.get('time'))} s"),
                             _md_label(str(e.get("what", "")))] + [_cell(e.get(m)) for m in EVENT_METRICS])
        lines += _table(["run", "event", "what"] + list(EVENT_METRICS), rows)
        missing = [r.label for r, evs in zip(runs, have) if not evs]
        if missing:
            lines += ["", f"No arm or payload events in: {', '.join(map(_md_label, missing))}."]
    return "\n".join(lines) + "\n"


# --- figures ------------------------------------------------------------------------------


def _runs_caption(runs) -> str:
    return "Runs: " + "; ".join(f"{r.label} = {r.path} ({r.controller}, scenario '{r.name}')" for r in runs) + "."


def _same_curve(a_t, a, b_t, b) -> bool:
    return len(a) == len(b) and np.array_equal(a_t, b_t) and np.allclose(a, b, rtol=0, atol=1e-12, equal_nan=True)


def _references(runs, col, k):
    """[(t, ref, [labels of the runs sharing it])]: each distinct reference curve once."""
    refs = []
    for r in runs:
        if col not in r.result:
            continue
        t, v = r.result.t, r.result[col] * k
        same = next((e for e in refs if _same_curve(t, v, e[0], e[1])), None)
        if same is None:
            refs.append((t, v, [r.label]))
        else:
            same[2].append(r.label)
    return refs


def fig_channel(runs, ch) -> Figure:
    """The channel's state of every run with its reference (top) and the channel's input (bottom).

    Parameters
    ----------
    runs : list of Run
        The runs (colours in their order).
    ch : str
        The channel's name (``"roll"``, ``"pitch"``, ``"yaw"``, ``"altitude"``).

    Returns
    -------
    matplotlib.figure.Figure
    """
    c = BY_NAME[ch]
    s, u = c.symbol, c.input_name
    k = c.display_scale
    with figstyle.style():
        fig = figstyle.figure((FIGSIZE[0], FIGSIZE[1] * 1.4))
        a1 = figstyle.axes(fig)
        a2 = figstyle.axes(fig, sharex=a1)
        refs = _references(runs, f"{s}_ref", k)
        labels = [r.label for r in runs]
        for t, v, who in refs:
            whose = "all runs" if len(who) == len(runs) else ", ".join(who)
            lab = "reference" + ("" if len(runs) == 1 else f" ({whose})")
            color = "k" if len(refs) == 1 else f"C{labels.index(who[0]) % 10}"
            figstyle.plot(a1, t, v, color=color, ls=":", lw=1.3, label=lab)
        notes = []
        for i, r in enumerate(runs):
            figstyle.plot(a1, r.result.t, r.result[s] * k, color=f"C{i % 10}", label=r.label)
            if u in r.result:
                figstyle.plot(a2, r.result.t, r.result[u], color=f"C{i % 10}", label=r.label)
            else:
                notes.append(f"{r.label} logs no {u}.")
        a1.set_ylabel(f"{c.noun} ${c.tex}$ [{c.display_unit}]")
        a1.legend(loc="best", fontsize=7.5)
        a1.tick_params(labelbottom=False)
        figstyle.title(a1, f"{c.noun.capitalize()} ${c.tex}$ with its reference, and input {u}")
        a2.set_ylabel(f"${u[0]}_{u[1]}$ [{c.input_unit}] (applied)")
        a2.set_xlabel("time t [s]")
        a2.legend(loc="best", fontsize=7.5)
        missing = [r.label for r in runs if f"{s}_ref" not in r.result]
        if missing:
            notes.append(f"No {s}_ref logged in: {', '.join(missing)}.")
        return figstyle.finish(fig, _runs_caption(runs), notes, grid=[[[(a1, 1.4), (a2, 1.0)]]])


def _shared(runs, items, same):
    """[(item, [labels])]: each distinct non-None item once, with the runs that have it."""
    groups = []
    for r, it in zip(runs, items):
        if it is None:
            continue
        g = next((g for g in groups if same(g[0], it)), None)
        if g is None:
            groups.append((it, [r.label]))
        else:
            g[1].append(r.label)
    return groups


def _whose(who, runs) -> str:
    return "" if len(runs) == 1 else " (all runs)" if len(who) == len(runs) else f" ({', '.join(who)})"


def fig_top_views(runs) -> Figure:
    """x-y paths of every run seen from above (equal scales); each distinct x-y reference and set
    of mission waypoints drawn once.

    Parameters
    ----------
    runs : list of Run
        The runs.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from .plots_mission import equal_aspect, path_index, waypoints_of

    labels = [r.label for r in runs]
    with figstyle.style():
        fig = figstyle.figure((FIGSIZE[0], FIGSIZE[0] * 0.8))
        ax = figstyle.axes(fig)
        refs = [(res["x_ref"], res["y_ref"]) if "x_ref" in res and "y_ref" in res else None
                for res in (r.result for r in runs)]
        groups = _shared(runs, refs, lambda a, b: np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]))
        for (xr, yr), who in groups:
            idx = path_index(len(xr))
            color = "k" if len(groups) == 1 else f"C{labels.index(who[0]) % 10}"
            ax.plot(xr[idx], yr[idx], color=color, ls=":", lw=1.2, label="reference" + _whose(who, runs))
        for i, r in enumerate(runs):
            res = r.result
            idx = path_index(len(res))
            color = f"C{i % 10}"
            ax.plot(res["x"][idx], res["y"][idx], color=color, lw=1.5, label=r.label)
            ax.plot([res["x"][0]], [res["y"][0]], "o", color=color, ms=5)
            ax.plot([res["x"][-1]], [res["y"][-1]], "s", color=color, ms=5)
        wgroups = _shared(runs, [waypoints_of(r.result) for r in runs],
                          lambda a, b: a.shape == b.shape and np.array_equal(a, b, equal_nan=True))
        for wp, who in wgroups:
            ax.plot(wp[:, 0], wp[:, 1], "D", color="0.3" if len(wgroups) == 1 else f"C{labels.index(who[0]) % 10}",
                    ms=7, mfc="none", mew=1.4, label="waypoints" + _whose(who, runs))
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.legend(loc="best", fontsize=7.5)
        figstyle.title(ax, "Top view of the flight paths (circle: start, square: end)")
        return equal_aspect(figstyle.finish(fig, _runs_caption(runs)), ax)


def fig_position_errors(runs) -> Figure:
    """x, y, z of every run against its own reference where logged (else the position).

    Parameters
    ----------
    runs : list of Run
        The runs.

    Returns
    -------
    matplotlib.figure.Figure
    """
    with figstyle.style():
        fig = figstyle.figure((FIGSIZE[0], FIGSIZE[1] * 1.6))
        axes = [figstyle.axes(fig)]
        axes += [figstyle.axes(fig, sharex=axes[0]) for _ in range(2)]
        notes = []
        for ax, s in zip(axes, "xyz"):
            plain = []
            for i, r in enumerate(runs):
                res = r.result
                if f"{s}_ref" in res:
                    figstyle.plot(ax, res.t, res[s] - res[f"{s}_ref"], color=f"C{i % 10}",
                                  label=f"{r.label}: {s} - {s}_ref")
                else:
                    figstyle.plot(ax, res.t, res[s], color=f"C{i % 10}", ls="--",
                                  label=f"{r.label}: {s} (no {s}_ref)")
                    plain.append(r.label)
            ax.set_ylabel(f"{s} error [m]" if not plain else f"{s} or its error [m]")
            ax.legend(loc="best", fontsize=7)
            if plain:
                notes.append(f"Dashed: the {s} position itself (no {s}_ref logged) for {', '.join(plain)}.")
        for ax in axes[:-1]:
            ax.tick_params(labelbottom=False)
        axes[-1].set_xlabel("time t [s]")
        figstyle.title(axes[0], "Position error per axis")
        return figstyle.finish(fig, _runs_caption(runs), notes, grid=[[[(ax, 1.0) for ax in axes]]])


def _save(fig, path: Path) -> None:
    with figstyle.style():
        fig.savefig(path, dpi=fig.dpi, format="png", pil_kwargs={"compress_level": 3})


def write_comparison(runs, out_dir) -> list[Path]:
    """Write ``figures/``, ``metrics.md`` and ``metrics.json`` of ``runs`` into ``out_dir``.

    Parameters
    ----------
    runs : list of Run
        The runs, loaded (:func:`load_runs`).
    out_dir : str or os.PathLike
        The output folder (created; files of the same names replaced).

    Returns
    -------
    list of pathlib.Path
        The files written.
    """
    out = Path(out_dir)
    figs = out / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    numbers = _numbers(runs)
    paths = [out / "metrics.md", out / "metrics.json"]
    paths[0].write_text(_markdown(runs, numbers), encoding="utf-8")
    paths[1].write_text(json.dumps({"runs": numbers, "metrics": list(MAIN_METRICS)}, indent=2), encoding="utf-8")
    jobs = [(f"{ch}.png", lambda ch=ch: fig_channel(runs, ch)) for ch in PAPER_ORDER]
    jobs += [("top_view.png", lambda: fig_top_views(runs)), ("position_error.png", lambda: fig_position_errors(runs))]
    for name, make in jobs:
        fig = make()
        _save(fig, figs / name)
        paths.append(figs / name)
        del fig
    return paths


def compare(run_dirs, out_dir, labels=None) -> list[Path]:
    """Read the run directories ``run_dirs`` and write their comparison into ``out_dir``
    (created; files of the same names replaced). ``labels``: one per run (default: the
    folders' names, made unique). Returns the paths written. Every refusal comes before
    anything is written: not a run directory, a label count or duplicate, ``out_dir`` being a
    run directory or holding one.

    Parameters
    ----------
    run_dirs : iterable of str or os.PathLike
        The run directories (what ``qmadrc simulate SCENARIO --out DIR`` writes).
    out_dir : str or os.PathLike
        The output folder.
    labels : sequence of str or None, default None
        One label per run.

    Returns
    -------
    list of pathlib.Path
        The files written (the module's docstring lists them).
    """
    run_dirs = list(run_dirs)
    runs = load_runs(run_dirs, labels)
    check_out_not_a_run(out_dir, run_dirs)
    return write_comparison(runs, out_dir)
