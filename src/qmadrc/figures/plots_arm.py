"""Figures of a run with a moving arm or payloads (qmadrc.arm): the arm and the vehicle's mass
properties over time, and the closed loop around each event. Same rules as :mod:`qmadrc.plots`:
no pyplot, an Agg canvas per figure, captions built from the run's scenario."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from . import figstyle
from .figstyle import FIGSIZE
from .plots import describe

__all__ = ["fig_arm", "fig_chain", "chain_joints", "fig_events", "fig_event_comparison", "arm_figures"]

_KIND_COLOR = {"grasp": "C2", "release": "C3", "extend": "C4", "retract": "C5", "move": "C6"}
_BEFORE = 0.5  # s shown before each event
_AFTER = 3.0  # s after (the event metrics' window)


def _mark(ax, events, label=False):
    for e in events:
        ax.axvline(e["time"], color=_KIND_COLOR.get(e["kind"], "0.5"), lw=0.9, ls="--",
                   label=e["kind"] if label else None)


def _shade_payload(ax, t, held):
    on = held > 0
    if not on.any():
        return
    # Runs of consecutive samples holding a payload.
    idx = np.flatnonzero(on)
    breaks = np.flatnonzero(np.diff(idx) > 1)
    for a, b in zip(np.r_[idx[0], idx[breaks + 1]], np.r_[idx[breaks], idx[-1]]):
        ax.axvspan(t[a], t[b], color="C1", alpha=0.12, lw=0)


def fig_arm(result, events=()) -> Figure:
    """Arm extension d1, total mass, CoM shift z_G and the roll/pitch inertias against time,
    with the events marked and the time a payload is held shaded.

    Parameters
    ----------
    result : qmadrc.result.Result
        A run with an arm or payloads (its ``d1``, ``payload`` and mass-property columns).
    events : iterable of dict, default ()
        The run's events (:func:`qmadrc.arm.events`).

    Returns
    -------
    matplotlib.figure.Figure
    """
    t = result.t
    held = result["payload"]
    with figstyle.style():
        fig = figstyle.figure((FIGSIZE[0], FIGSIZE[1] * 2.1))
        axes = [figstyle.axes(fig)]
        axes += [figstyle.axes(fig, sharex=axes[0]) for _ in range(3)]
        a1, a2, a3, a4 = axes
        figstyle.plot(a1, t, result["d1"], color="C0", label="arm extension d1")
        a1.set_ylabel("d1 [m]")
        figstyle.title(a1, "The arm and the vehicle's mass properties")
        figstyle.plot(a2, t, result["mass"], color="C2", label="total mass m")
        a2.set_ylabel("m [kg]")
        figstyle.plot(a3, t, result["z_G"], color="C3", label="CoM shift z_G")
        a3.set_ylabel("z_G [m]")
        figstyle.plot(a4, t, result["Ixx"], color="C4", label="Ixx")
        figstyle.plot(a4, t, result["Iyy"], color="C5", ls=":", label="Iyy")
        a4.set_ylabel("inertia [kg m^2]")
        a4.set_xlabel("time t [s]")
        for i, ax in enumerate(axes):
            _shade_payload(ax, t, held)
            _mark(ax, events)
            ax.legend(loc="upper left")
            if i < 3:
                ax.tick_params(labelbottom=False)
        notes = []
        if events:
            notes.append(f"Dashed lines: events ({', '.join(sorted({e['kind'] for e in events}))}).")
        if (held > 0).any():
            notes.append(f"Shaded: a payload is held (largest {held.max():g} kg).")
        return figstyle.finish(fig, describe(getattr(result, "scenario", None)), notes,
                       grid=[[[(ax, 1.0) for ax in axes]]])


def chain_joints(result) -> list[str] | None:
    """The joint type of each link the run logs (``q1..qn``), or None for a run without a chain.

    Parameters
    ----------
    result : qmadrc.result.Result
        The run; its scenario's ``arm.link`` gives the types (an ``[arm]`` without links is one
        prismatic link). Without a scenario the types are unknown: ``"unknown"`` each.

    Returns
    -------
    list of str or None
        ``"prismatic"``, ``"revolute"`` or ``"unknown"`` per logged joint.
    """
    n = 0
    while f"q{n + 1}" in result:
        n += 1
    if n == 0:
        return None
    sc = getattr(result, "scenario", None)
    links = getattr(getattr(sc, "arm", None), "link", None) or ()
    if len(links) == n:
        return [lk.joint for lk in links]
    if sc is not None and not links and n == 1:
        return ["prismatic"]  # the [arm] keys: one prismatic link (the extension d1)
    return ["unknown"] * n


def fig_chain(result, events=()) -> Figure:
    """A run whose arm is a chain (the rigid plant's multibody): the joint positions, where the
    tip and the system's CoM are relative to the rotor hub, and the inertias about the CoM,
    against time, with the events marked and the time a payload is held shaded.

    Parameters
    ----------
    result : qmadrc.result.Result
        A run that logs the chain's columns (``q1..qn``, ``tip_*``, ``com_*``: m or rad, world
        frame; :func:`qmadrc.rigid.chain_columns`).
    events : iterable of dict, default ()
        The run's events (:func:`qmadrc.arm.events`).

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ValueError
        For a run without the chain's columns (:func:`fig_arm` draws those).
    """
    joints = chain_joints(result)
    if joints is None:
        raise ValueError("fig_chain needs a run that logs the chain's columns q1..qn (plant.model = 'rigid_body' "
                         "with an arm); fig_arm draws the others")
    t = result.t
    held = result["payload"] if "payload" in result else np.zeros(len(t))
    hub = np.stack([result["x"], result["y"], result["z"]])
    tip = np.stack([result["tip_x"], result["tip_y"], result["tip_z"]]) - hub
    com = np.stack([result["com_x"], result["com_y"], result["com_z"]]) - hub
    groups = [(kind, [i for i, j in enumerate(joints) if j == kind]) for kind in ("revolute", "prismatic", "unknown")]
    groups = [(k, idx) for k, idx in groups if idx]
    unit = {"revolute": "deg", "prismatic": "m", "unknown": "m or rad, as logged"}
    with figstyle.style():
        rows = len(groups) + 3
        fig = figstyle.figure((FIGSIZE[0], FIGSIZE[1] * (0.6 * rows + 0.3)))
        axes = [figstyle.axes(fig)]
        axes += [figstyle.axes(fig, sharex=axes[0]) for _ in range(rows - 1)]
        for ax, (kind, idx) in zip(axes, groups):
            for i in idx:
                q = result[f"q{i + 1}"]
                figstyle.plot(ax, t, np.degrees(q) if kind == "revolute" else q, color=f"C{i}",
                              label=f"q{i + 1} ({kind})" if kind != "unknown" else f"q{i + 1}")
            ax.set_ylabel(f"joint [{unit[kind]}]")
        figstyle.title(axes[0], "The arm's joints, its tip and the system's CoM")
        a_tip, a_com, a_J = axes[len(groups):]
        for k, name in enumerate("xyz"):
            figstyle.plot(a_tip, t, tip[k], color=f"C{k}", label=f"tip {name} - {name}_O")
            figstyle.plot(a_com, t, com[k] * 100.0, color=f"C{k}", label=f"CoM {name} - {name}_O")
        a_tip.set_ylabel("tip from hub [m]")
        a_com.set_ylabel("CoM from hub [cm]")
        figstyle.plot(a_J, t, result["Ixx"], color="C4", label="Ixx")
        figstyle.plot(a_J, t, result["Iyy"], color="C5", ls=":", label="Iyy")
        figstyle.plot(a_J, t, result["Izz"], color="C6", ls="--", label="Izz")
        a_J.set_ylabel("inertia about CoM [kg m^2]")
        a_J.set_xlabel("time t [s]")
        for i, ax in enumerate(axes):
            _shade_payload(ax, t, held)
            _mark(ax, events)
            ax.legend(loc="upper left", fontsize=7)
            if i < rows - 1:
                ax.tick_params(labelbottom=False)
        notes = ["Tip and CoM: world axes, from the rotor hub O (the logged positions minus the vehicle's x, y, z); "
                 "the inertias are the composite ones about the system's CoM, body axes."]
        if "unknown" in joints:
            notes.append("The joint types are not known without the run's scenario: q as logged (m or rad).")
        if events:
            notes.append(f"Dashed lines: events ({', '.join(sorted({e['kind'] for e in events}))}).")
        if (held > 0).any():
            notes.append(f"Shaded: a payload is held (largest {held.max():g} kg).")
        return figstyle.finish(fig, describe(getattr(result, "scenario", None)), notes,
                               grid=[[[(ax, 1.0) for ax in axes]]])


_FLAT_DEG = 1e-9  # deg: an attitude error below this around every event is round-off (a symmetric run)


def _after(m) -> float:
    """Seconds shown after an event: the metrics' window, or longer to show the recovery stated."""
    rec = None if m is None else m.get("recovery_time")
    return _AFTER if rec is None else max(_AFTER, rec + 0.5)


def fig_events(result, events, metrics=None) -> Figure:
    """One column per event: altitude error z - z_ref (top) and roll and pitch errors (bottom)
    from 0.5 s before to 3 s after it (longer when the recovery takes longer: to 0.5 s past it),
    with the event metrics in the titles. When the attitude errors stay 0 around every event (a
    run symmetric in roll and pitch), the bottom row is left out and the caption says so.

    Parameters
    ----------
    result : qmadrc.result.Result
        The run.
    events : iterable of dict
        The run's events (:func:`qmadrc.arm.events`).
    metrics : list of dict or None, default None
        Their metrics (:func:`qmadrc.metrics.event_metrics`), in the same order.

    Returns
    -------
    matplotlib.figure.Figure
    """
    events = list(events)
    n = max(1, len(events))
    t = result.t
    ez = result["z"] - result["z_ref"]
    ephi = np.degrees(result["phi"] - result["phi_ref"])
    eth = np.degrees(result["theta"] - result["theta_ref"])
    mets = list(metrics) if metrics is not None else [None] * len(events)
    windows = [(t >= e["time"] - _BEFORE) & (t <= e["time"] + _after(m)) for e, m in zip(events, mets)]
    att = np.maximum(np.abs(ephi), np.abs(eth))
    flat = [not (att[w] >= _FLAT_DEG).any() for w in windows]
    draw_att = not all(flat)
    with figstyle.style():
        fig = figstyle.figure((min(3.4 * n, 17.0) + 0.6, FIGSIZE[1] * (1.35 if draw_att else 0.8)))
        cells = []
        for i, e in enumerate(events):
            te = e["time"]
            top = figstyle.axes(fig)
            sel = windows[i]
            ts = t[sel] - te
            figstyle.plot(top, ts, ez[sel] * 100.0, color="C0", label="z - z_ref")
            top.axhspan(-2.0, 2.0, color="C2", alpha=0.12, label="recovery band 2 cm")
            top.axvline(0.0, color=_KIND_COLOR.get(e["kind"], "0.5"), ls="--", lw=0.9)
            m = mets[i]
            head = f"{e['kind']} at {te:g} s"
            if m is not None and m.get("altitude_dip") is not None:
                rec = "not recovered" if m["recovery_time"] is None else f"back in {m['recovery_time']:.2f} s"
                head += f"\ndip {m['altitude_dip'] * 100:.1f} cm, {rec}"
                if m["recovery_time"]:
                    top.axvline(m["recovery_time"], color="C2", ls=":", lw=1.2, label="back in the band")
            top.set_title(head, fontsize=9)
            cell = [(top, 1.0)]
            if draw_att:
                bot = figstyle.axes(fig, sharex=top)
                top.tick_params(labelbottom=False)
                if flat[i]:
                    bot.text(0.5, 0.5, "attitude errors stay 0", ha="center", va="center", transform=bot.transAxes,
                             fontsize=8, color="0.3")
                else:
                    figstyle.plot(bot, ts, ephi[sel], color="C1", label="phi - phi_ref")
                    figstyle.plot(bot, ts, eth[sel], color="C3", label="theta - theta_ref")
                bot.axvline(0.0, color=_KIND_COLOR.get(e["kind"], "0.5"), ls="--", lw=0.9)
                bot.set_xlabel("time after event [s]")
                cell.append((bot, 1.0))
            else:
                top.set_xlabel("time after event [s]")
            if i == 0:
                top.set_ylabel("altitude error [cm]")
                top.legend(loc="lower right", fontsize=7)
                if draw_att:
                    bot.set_ylabel("attitude error [deg]")
                    if not flat[i]:
                        bot.legend(loc="lower right", fontsize=7)
            cells.append(cell)
        if not events:
            ax = figstyle.axes(fig)
            ax.text(0.5, 0.5, "no events in this run", ha="center", va="center", transform=ax.transAxes)
            cells.append([(ax, 1.0)])
        notes = []
        if events and not draw_att:
            notes.append(f"Roll and pitch errors stay 0 around every event (below {_FLAT_DEG:g} deg: the run is "
                         f"symmetric in roll and pitch), so they are not drawn.")
        if any(_after(m) > _AFTER for m in mets):
            notes.append(f"Each column runs from {_BEFORE:g} s before its event to {_AFTER:g} s after it, or to "
                         f"0.5 s past the recovery where that takes longer (dotted: back in the band).")
        return figstyle.finish(fig, describe(getattr(result, "scenario", None)), notes, grid=[cells],
                       suptitle="Altitude and attitude around each event" if draw_att or not events
                       else "Altitude around each event", suptitle_size=11)


def fig_event_comparison(runs: dict, events, metrics: dict | None = None) -> Figure:
    """Altitude error around each event for several runs of one programme (``runs``: label ->
    Result), one column per event; ``metrics`` (label -> event_metrics list) goes in the legends.

    Parameters
    ----------
    runs : dict
        {label: qmadrc.result.Result}.
    events : iterable of dict
        The programme's events (:func:`qmadrc.arm.events`).
    metrics : dict or None, default None
        {label: list of dict} as :func:`qmadrc.metrics.event_metrics` returns.

    Returns
    -------
    matplotlib.figure.Figure
    """
    events = list(events)
    n = max(1, len(events))
    with figstyle.style():
        fig = figstyle.figure((min(3.4 * n, 17.0) + 0.6, FIGSIZE[1]))
        cells = []
        for i, e in enumerate(events):
            te = e["time"]
            ax = figstyle.axes(fig)
            ax.axhspan(-2.0, 2.0, color="0.85", alpha=0.5, lw=0)
            ax.axvline(0.0, color=_KIND_COLOR.get(e["kind"], "0.5"), ls="--", lw=0.9)
            for j, (label, r) in enumerate(runs.items()):
                t = r.t
                sel = (t >= te - _BEFORE) & (t <= te + _AFTER)
                m = (metrics or {}).get(label)
                lab = label
                if m is not None and m[i].get("altitude_dip") is not None:
                    rec = "not back" if m[i]["recovery_time"] is None else f"{m[i]['recovery_time']:.1f} s"
                    lab += f": {m[i]['altitude_dip'] * 100:.1f} cm, {rec}"
                figstyle.plot(ax, t[sel] - te, (r["z"][sel] - r["z_ref"][sel]) * 100.0, color=f"C{j}", label=lab)
            ax.set_title(f"{e['kind']} at {te:g} s ({e.get('what', '')})", fontsize=9)
            ax.set_xlabel("time after event [s]")
            if i == 0:
                ax.set_ylabel("z - z_ref [cm]")
            ax.legend(loc="best", fontsize=7)
            cells.append([(ax, 1.0)])
        return figstyle.finish(fig, describe(getattr(next(iter(runs.values())), "scenario", None)),
                       ["Grey band: 2 cm, the recovery band. Legend: largest |z - z_ref| in the 3 s after the "
                        "event, and the time to stay back inside the band."], grid=[cells],
                       suptitle="Altitude error around each event", suptitle_size=11)


def arm_figures(result, events, metrics, outdir) -> list[Path]:
    """Write ``arm.png`` (:func:`fig_chain` for a run that logs a chain, else :func:`fig_arm`)
    and ``events.png`` into ``outdir``; returns the paths.

    Parameters
    ----------
    result : qmadrc.result.Result
        The run.
    events : iterable of dict
        Its events.
    metrics : list of dict or None
        Their metrics.
    outdir : str or os.PathLike
        The folder (created).

    Returns
    -------
    list of pathlib.Path
    """
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    # A chain's run (the rigid plant logs q1..qn) gets the chain's figure; the paper plant's
    # quasi-static arm keeps its own.
    arm_fig = fig_chain if chain_joints(result) is not None else fig_arm
    for name, make in (("arm.png", lambda: arm_fig(result, events)),
                       ("events.png", lambda: fig_events(result, events, metrics))):
        fig = make()
        p = out / name
        with figstyle.style():
            fig.savefig(p, dpi=fig.dpi, format="png", pil_kwargs={"compress_level": 3})
        paths.append(p)
    return paths
