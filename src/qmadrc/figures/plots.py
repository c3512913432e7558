"""The paper's figures (Figs. 2 and 5-17) from simulation results, as matplotlib Figures.

No pyplot and no global backend: every figure is a :class:`matplotlib.figure.Figure` with an
Agg canvas attached, so importing this module never changes the user's matplotlib setup and
works headless. Figure-by-figure map (paper numbering):

* Fig. 2  :func:`fig_ground_effect` - G versus rotor height, Eq. 3.
* Fig. 5  :func:`fig_bounce` - the open-loop drop (``qmadrc.scenario.fig5``) bouncing on the
  ground cushion.
* Figs. 6-17 :func:`fig_state`, :func:`fig_disturbance`, :func:`fig_control` per channel:
  altitude 6, 7, 8; roll 9, 10, 11; pitch 12, 13, 14; yaw 15, 16, 17. The state figures carry
  a panel of the estimation error (estimate - true) and the control figures one of commanded -
  applied input, with the saturation periods shaded: on the main panels those curves lie on top
  of each other.

:func:`paper_figures` writes all of them (and a 4x3 overview) as PNG files. Every caption is
built from the run's own scenario (name, controller, gains, disturbances, sensors), so it says
"Table 2 gains" only when the gains are the paper's.

Speed: each curve is drawn from at most ``_MAX_POINTS`` points (min/max decimation per bucket,
so spikes stay), and the axes are placed by :func:`qmadrc.figstyle.arrange` from the measured extents of their
labels, which is one text-measuring pass instead of ``tight_layout``'s full extra layout.
``paper_figures(..., workers=N)`` draws the figures in N forked processes (where a fork is
safe: :func:`qmadrc.speedups.fork_safe`), split by their drawing cost; the files are the same
bytes as drawn in one process.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator, SymmetricalLogLocator

from ..control import kinds as controllers
from ..blocks.channels import BY_NAME, PAPER_ORDER
from ..blocks import sensors as sensors_
from ..control.kinds.base import fmt as _g
from ..model.disturbances import G_MAX, GroundEffect, ground_effect_curve, ground_effect_pole
# The shared figure style (figstyle), under the private names this module's code has always used.
from .figstyle import DPI, FIGSIZE, FIGSIZE_2
from .figstyle import MAX_POINTS as _MAX_POINTS
from .figstyle import axes as _axes
from .figstyle import decimate as _decimate  # noqa: F401 (plots._decimate: the tests read it)
from .figstyle import figure as _figure
from .figstyle import finish as _finish
from .figstyle import plot as _plot
from .figstyle import style as _style
from .figstyle import title as _title
from .figstyle import warm_up as _warm_up
from ..config.params import Vehicle

__all__ = ["CHANNELS", "fig_ground_effect", "fig_bounce", "fig_state", "fig_disturbance", "fig_control",
           "fig_overview", "paper_figures", "PendingFigures", "fig_requirements", "fig_convergence",
           "FIGSIZE", "DPI"]

OVERVIEW_DPI = 100
_SUB_RATIO = 2.6  # main panel height : difference panel height

# Channel -> what to plot, from the one channel table; paper order (altitude first, Figs. 6-8).
_CH = {c.name: dict(sym=c.symbol, tex=c.tex, u=c.input_name, u_unit=c.input_unit, figs=c.figs, angle=c.angle,
                    noun=c.noun, state_unit=c.display_unit, f_unit=c.disturbance_unit)
       for c in (BY_NAME[n] for n in PAPER_ORDER)}
CHANNELS = tuple(_CH)

# Robust y-view for signals with spikes: these percentiles of the plotted curves, padded.
_PCT = (0.5, 99.5)
_PAD = 0.08

_MAX_POINTS_OVERVIEW = 1000


_SAT_COLOR = "C1"

# qmadrc.tuning.FEASIBILITY_TOL, a constraint <= this counts as met (not imported from there:
# that module pulls in scipy; tests check the two agree).
_FEASIBILITY_TOL = 1e-4


# --- helpers ----------------------------------------------------------------------------


def _channel(name: str) -> dict:
    key = name.strip().lower() if isinstance(name, str) else name
    if key not in _CH:
        raise ValueError(f"unknown channel {name!r}; channels are: {', '.join(CHANNELS)}")
    return _CH[key]


def _overview_sharing():
    # Per channel, in the order made: state, disturbance, control, then the state's and the
    # control's difference panels (sharing x with the first and the third).
    out = []
    for i in range(len(CHANNELS)):
        out += [None, None, None, 5 * i, 5 * i + 2]
    return tuple(out)


# Frame kind -> (figsize, dpi, per axes in the order made: the index of the axes it shares x
# with, or None). A frame is a figure with its axes, before any data.
_FRAMES = {
    "one": (FIGSIZE, DPI, (None,)),
    "pair": (FIGSIZE_2, DPI, (None, 0)),
    "bounce": ((FIGSIZE[0], FIGSIZE[1] * 1.25), DPI, (None, 0)),
    "overview": ((16.0, 15.0), OVERVIEW_DPI, _overview_sharing()),
}


def _frame(kind: str):
    """A new ``(fig, axes)`` of ``kind``."""
    figsize, dpi, share = _FRAMES[kind]
    with _style():  # the axes take their tick label sizes from the style
        fig = _figure(figsize, dpi)
        axes = []
        for s in share:
            axes.append(_axes(fig, sharex=None if s is None else axes[s]))
    return fig, axes




def _gains(c, chans) -> str:
    """The gains of ``chans`` as run, and whether they are Table 2's: the kind's own text."""
    return controllers.get(c.kind).gains(c, list(chans))


def describe(scenario, channel=None) -> str:
    """The caption every figure family prints: one line with the scenario's name and what was run
    (the controller and the gains of ``channel``, or of all channels, in the kind's own words;
    the disturbances; the sensors). Built from the values, not the description text.

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario or None
        The scenario run (None: a result that carries none, said so).
    channel : str or None, default None
        One channel's gains ("roll", ...), or every channel's.

    Returns
    -------
    str
    """
    if scenario is None:
        return "scenario: unknown (the result carries no scenario, so neither controller nor gains are known)"
    c = scenario.controller
    chans = [channel] if channel else list(CHANNELS)
    ctrl = controllers.get(c.kind).describe(c, chans)
    d = scenario.disturbances
    on = [name for name, flag in (("drag", d.drag.enabled), (f"ground effect (rho {_g(d.ground_effect.rho)})",
                                                              d.ground_effect.enabled),
                                  ("wind", d.wind.enabled), ("CoM coupling", d.com_coupling)) if flag]
    noise = {k: v for k, v in scenario.sensors.noise_std.items() if v > 0}
    sens = ("sensor noise std " + ", ".join(f"{k} {_g(v)}" for k, v in noise.items())) if noise else "ideal sensors"
    sm = scenario.sensors
    if sm.bias or sm.sample_hz or sm.delay or any(getattr(sm, f"noise_{q}") for q in sensors_.SIGNALS
                                                  if q not in sensors_.CHANNEL_SIGNALS):
        sens += "; sensor model: " + sensors_.describe(sensors_.pack(sm, scenario.faults, c.rate_hz))
    model = scenario.controller.model
    if controllers.closed_loop(c.kind) and model is not None and model.vehicle != scenario.vehicle:
        diff = [k for k in ("mass", "Ixx", "Iyy", "Izz", "arm_length", "g") if getattr(model.vehicle, k) !=
                getattr(scenario.vehicle, k)]
        ctrl += "; the controller's model differs: " + ", ".join(
            f"{k} {_g(getattr(model.vehicle, k))} (true {_g(getattr(scenario.vehicle, k))})" for k in diff[:3])
    return f"scenario '{scenario.name}': {ctrl}; disturbances: {', '.join(on) or 'none'}; {sens}."


def _robust_limits(curves, keep=()):
    """y-limits from the 0.5-99.5 percentiles of ``curves`` (padded) and the full range of ``keep``.

    Returns (lo, hi, clipped) where ``clipped[i]`` tells whether curves[i] leaves the view.
    """
    fin = [np.asarray(c, float)[np.isfinite(c)] for c in curves]
    fk = [np.asarray(c, float)[np.isfinite(c)] for c in keep]
    allv = [c for c in fin + fk if c.size]
    if not allv:
        return -1.0, 1.0, [False] * len(curves)
    lo = min(np.percentile(c, _PCT[0]) for c in fin if c.size) if any(c.size for c in fin) else np.inf
    hi = max(np.percentile(c, _PCT[1]) for c in fin if c.size) if any(c.size for c in fin) else -np.inf
    for c in fk:
        if c.size:
            lo, hi = min(lo, c.min()), max(hi, c.max())
    span = hi - lo
    if not span > 0:
        span = max(abs(hi), 1.0) * 0.1
    lo, hi = lo - _PAD * span, hi + _PAD * span
    clipped = [bool(c.size and (c.min() < lo or c.max() > hi)) for c in fin]
    return lo, hi, clipped


def _full_limits(y):
    """Padded full range of ``y`` (a difference signal: every spike in view)."""
    y = np.asarray(y, float)
    y = y[np.isfinite(y)]
    if not y.size:
        return -1.0, 1.0
    lo, hi = min(y.min(), 0.0), max(y.max(), 0.0)
    span = hi - lo
    if not span > 0:
        span = 1.0
    return lo - _PAD * span, hi + _PAD * span


def _clip_note(label: str, x) -> str:
    x = np.asarray(x, float)
    return f"{label} (clipped view; full range {np.nanmin(x):.3g} to {np.nanmax(x):.3g})"


def _scenario_of(result):
    return getattr(result, "scenario", None)


def _vehicle_ge(scenario):
    """(Vehicle, GroundEffect) of a scenario, defaults (Table 1, rho 8.6) without one."""
    if scenario is None:
        return Vehicle(), GroundEffect()
    return scenario.vehicle, scenario.disturbances.ground_effect


def _runs(mask):
    """(start, stop) index pairs of the True runs of a boolean array (stop exclusive)."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.flatnonzero(m[1:] != m[:-1])
    return d[0::2], d[1::2]


def _shade_runs(ax, t, mask, **kw):
    """Shade, over the full height, the time spans where ``mask`` holds (one collection)."""
    a, b = _runs(mask)
    if not len(a):
        return None
    t = np.asarray(t, float)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    x0 = t[a]
    x1 = np.where(b < len(t), t[np.minimum(b, len(t) - 1)], t[-1] + dt)
    verts = [((u, 0.0), (v, 0.0), (v, 1.0), (u, 1.0)) for u, v in zip(x0, x1)]
    col = PolyCollection(verts, transform=ax.get_xaxis_transform(), lw=0, **kw)
    ax.add_collection(col, autolim=False)
    return col


def _sub_axes(ax):
    """Hide the x tick labels and label of the upper panel of a stacked pair."""
    ax.tick_params(labelbottom=False)
    ax.set_xlabel("")


# --- axis-level drawing (shared by single figures and the overview) ---------------------


def _draw_state(ax, ax_err, result, ch, compact=False, legend_fs=None, npts=_MAX_POINTS):
    c = _channel(ch)
    t = result.t
    s = c["sym"]
    k = 180.0 / math.pi if c["angle"] else 1.0
    true, est, ref = result[s] * k, result[f"{s}_hat"] * k, result[f"{s}_ref"] * k
    err = est - true
    emax = float(np.nanmax(np.abs(err))) if len(t) else 0.0
    _plot(ax, t, ref, npts=npts, color="k", ls=":", lw=1.3, label="reference")
    _plot(ax, t, true, npts=npts, color="C0", label="true")
    _plot(ax, t, est, npts=npts, color="C3", ls="--", lw=1.2, label="ESO estimate")
    ax.set_ylabel(f"{c['noun']} ${c['tex']}$ [{c['state_unit']}]")
    ax.legend(loc="best", fontsize=legend_fs)
    _sub_axes(ax)
    fig_no = c["figs"][0]
    what = f"true and estimated {c['noun']} ${c['tex']}$"
    _title(ax, f"Fig. {fig_no}: {what}", 60 if compact else 75)
    scale = max(1.0, float(np.nanmax(np.abs(true))) if len(t) else 0.0)
    _difference_panel(ax_err, t, err, npts, "C3", f"estimate \u2212 true (max |error| {emax:.2g} {c['state_unit']})",
                      f"$\\hat{{{c['tex']}}} - {c['tex']}$ [{c['state_unit']}]", legend_fs, floor=_ROUNDOFF * scale)
    return []


_SAT_REL = 1e-6  # commanded and applied input differ (saturation) beyond this x (1 + |applied|)
_ROUNDOFF = 1e-9  # relative size below which a difference panel's y-range does not shrink


def _difference_panel(ax, t, d, npts, color, label, ylabel, legend_fs, floor=0.0):
    """The small panel under a state or control figure: a difference around zero, all in view.

    ``floor``: the y-range spans at least +-floor, so that round-off (1e-15) is drawn as the
    flat line it is, not autoscaled into a solid block."""
    ax.axhline(0.0, color="k", lw=0.6)
    _plot(ax, t, d, npts=npts, color=color, lw=1.0, label=label)
    lo, hi = _full_limits(d)
    ax.set_ylim(min(lo, -floor), max(hi, floor))
    ax.set_ylabel(ylabel, fontsize=9)
    ax.set_xlabel("time t [s]")
    ax.legend(loc="best", fontsize=legend_fs or 7.5)


def _draw_disturbance(ax, result, ch, compact=False, legend_fs=None, npts=_MAX_POINTS):
    c = _channel(ch)
    t = result.t
    s = c["sym"]
    est, true = result[f"f_{s}_hat"], result[f"f_{s}_true"]
    lo, hi, clipped = _robust_limits([true, est])
    rms = float(np.sqrt(np.nanmean((est - true) ** 2))) if len(t) else 0.0
    lab_true = "true total disturbance"
    lab_est = f"ESO estimate $\\hat f$ (RMS error {rms:.3g})"
    _plot(ax, t, true, npts=npts, color="0.55", lw=1.1, label=_clip_note(lab_true, true) if clipped[0] else lab_true)
    _plot(ax, t, est, npts=npts, color="C3", label=_clip_note(lab_est, est) if clipped[1] else lab_est)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_ylim(lo, hi)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel(f"$f_{{{c['tex']}}}$ [{c['f_unit']}]")
    ax.legend(loc="best", fontsize=legend_fs)
    what = f"estimated total disturbance on {c['noun'].replace(' angle', '')} dynamics"
    if ch == "altitude":
        what += " (includes gravity)"
    _title(ax, f"Fig. {c['figs'][1]}: {what}", 60 if compact else 75)
    notes = []
    if any(clipped):
        notes.append(f"{ch} disturbance: y-view is the {_PCT[0]:g}-{_PCT[1]:g} percentile range of both "
                     f"curves, padded {_PAD:.0%}; spikes beyond it are cut off (full ranges in the legend).")
    return notes


def _draw_control(ax, ax_diff, result, ch, compact=False, legend_fs=None, npts=_MAX_POINTS):
    c = _channel(ch)
    t = result.t
    u = c["u"]
    sc = _scenario_of(result)
    applied, cmd = result[u], result[f"{u}_cmd"]
    raw = cmd - applied
    sat = np.abs(raw) > _SAT_REL * (1.0 + np.abs(applied))
    differs = bool(len(t) and sat.any())
    # Where nothing saturates the difference is round-off (the mixer's inverse, 1e-15): drawn as 0.
    diff = np.where(sat, raw, 0.0)
    limit = sc.vehicle.max_thrust if (sc is not None and u == "U1") else None
    _plot(ax, t, applied, npts=npts, color="C0", label=f"applied {u} (after rotor-speed limits)")
    notes = []
    if limit is not None:
        ax.axhline(limit, color="C3", lw=1.0, ls="-.",
                   label=f"max thrust 4 kf \u03c9max\u00b2 = {limit:.3g} N")
    if differs:
        lab = f"commanded {u} (saturated {100 * sat.mean():.1f}% of the time, shaded)"
        # Show the whole commanded signal unless it dwarfs the applied one (a runaway command).
        a_span = float(np.nanmax(applied) - np.nanmin(applied)) or 1.0
        clipped = [False]
        if np.nanmax(cmd) - np.nanmin(cmd) > 4.0 * a_span:
            lo, hi, clipped = _robust_limits([cmd], keep=[applied] + ([[limit]] if limit is not None else []))
            ax.set_ylim(lo, hi)
        _plot(ax, t, cmd, npts=npts, color="C1", ls="--", lw=1.2, label=_clip_note(lab, cmd) if clipped[0] else lab)
        if clipped[0]:
            notes.append(f"{ch} control: commanded input clipped to its {_PCT[0]:g}-{_PCT[1]:g} percentile "
                         f"range (full range in the legend).")
        for a in (ax, ax_diff):
            _shade_runs(a, t, sat, color=_SAT_COLOR, alpha=0.15)
    else:
        ax.plot([], [], " ", label="commanded = applied (no saturation)")
    ax.set_ylabel(f"${u[0]}_{u[1]}$ [{c['u_unit']}]")
    ax.legend(loc="best", fontsize=legend_fs)
    _sub_axes(ax)
    what = f"{c['noun'].replace(' angle', '')} subsystem control input {u}"
    _title(ax, f"Fig. {c['figs'][2]}: {what}", 60 if compact else 75)
    dmax = float(np.nanmax(np.abs(diff))) if len(t) else 0.0
    noise = float(np.nanmax(np.abs(raw[~sat]))) if len(t) and (~sat).any() else 0.0
    lab = (f"commanded \u2212 applied (max |diff| {dmax:.3g} {c['u_unit']})" if differs else
           "commanded \u2212 applied = 0" + (f" (round-off: at most {noise:.1g} {c['u_unit']})" if noise > 0 else ""))
    scale = 1.0 + (float(np.nanmax(np.abs(applied))) if len(t) else 0.0)
    _difference_panel(ax_diff, t, diff, npts, "C1", lab, f"$\\Delta {u[0]}_{u[1]}$ [{c['u_unit']}]", legend_fs,
                      floor=_SAT_REL * scale)
    if noise > 0:  # one wording for every channel: the overview states it once
        notes.append(f"Commanded \u2212 applied input below round-off ({_SAT_REL:g} x (1 + |U|)) is drawn as 0.")
    return notes


# --- public figures ---------------------------------------------------------------------


def fig_ground_effect(scenario=None) -> Figure:
    """Fig. 2: Eq. 3's G versus rotor height z_r (0-5 m), with the pole and the landed height.

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario or None, default None
        Gives the rotor radius (``vehicle.rotor_radius``, m) and the ground effect's ``rho`` and
        ``skid_height`` (m); None: Table 1's vehicle and the default ground-effect parameters.
        The curve is drawn even where the scenario's ground effect is off (a note says so).

    Returns
    -------
    matplotlib.figure.Figure
        One axes: G [-] against the rotor height z_r [m] from 0 to 5 m, the y-view capped at
        ``min(G_MAX, max(3, 1.6 G(skid height)))``.
    """
    return _ground_effect(scenario)


def _ground_effect(scenario) -> Figure:
    veh, ge = _vehicle_ge(scenario)
    r, rho, h = veh.rotor_radius, ge.rho, ge.skid_height
    with _style():
        fig, (ax,) = _frame("one")
        zp = ground_effect_pole(r, rho)
        zr = np.concatenate([np.linspace(1e-4, 1.0, 4000), np.linspace(1.0, 5.0, 800)[1:]])
        G = ground_effect_curve(zr, r, rho)
        G_skid = float(ground_effect_curve(h, r, rho))
        top = min(G_MAX, max(3.0, 1.6 * G_skid))
        ax.axvspan(0.0, zp, color="0.85", label="below the pole: Eq. 3 negative (no physical meaning)")
        ax.plot(zr, G, color="C0", lw=1.8, label=rf"$G = 1/(1-\rho\,(r/4z_r)^2)$, r = {r:g} m, $\rho$ = {rho:g}")
        ax.axhline(1.0, color="k", lw=0.7, ls=":")
        ax.axvline(zp, color="C3", ls="--", lw=1.2, label=rf"pole $z^* = r\sqrt{{\rho}}/4$ = {zp:.4f} m")
        ax.plot([h], [G_skid], "o", color="C2", ms=7, zorder=5,
                label=f"landed (skid height {h:g} m): G = {G_skid:.3f}")
        ax.annotate(f"on the ground\nG({h:g} m) = {G_skid:.3f}", (h, G_skid), xytext=(0.8, 0.55 * (top - 0.9) + 0.9),
                    fontsize=9, arrowprops=dict(arrowstyle="->", color="C2"), color="C2")
        for z_mark in (1.0,):
            g = float(ground_effect_curve(z_mark, r, rho))
            ax.annotate(f"G({z_mark:g} m) = {g:.4f}", (z_mark, g), xytext=(1.6, 1.0 + 0.25 * (top - 1.0)),
                        fontsize=8.5, arrowprops=dict(arrowstyle="->", color="0.4"), color="0.3")
        ax.set_xlim(0.0, 5.0)
        ax.set_ylim(0.9, top)
        ax.set_xlabel("rotor height above ground $z_r$ [m]")
        ax.set_ylabel("ground-effect thrust gain G [-]")
        ax.legend(loc="upper right")
        _title(ax, "Fig. 2: ground-effect thrust gain G versus rotor height (Eq. 3)")
        notes = [f"View capped at G = {top:.3g} (G -> infinity at the pole)."]
        if scenario is not None and not ge.enabled:
            notes.append("Ground effect is disabled in this scenario; the curve shows its parameters.")
        if scenario is None:
            cap = "scenario: none given; Table 1 rotor radius and the default ground-effect parameters."
        else:
            cap = (f"scenario '{scenario.name}': rotor radius {r:g} m, rho {rho:g}, skid height {h:g} m "
                   f"(ground effect {'on' if ge.enabled else 'off'}).")
        return _finish(fig, cap, notes)


def fig_bounce(result) -> Figure:
    """Fig. 5: altitude of the open-loop drop and the ground-effect gain G(z(t)) along it.

    Parameters
    ----------
    result : qmadrc.result.Result
        The open-loop drop (``qmadrc.scenario.fig5``'s run): its time ``t`` [s], skid height
        ``"z"`` [m] and, if logged, applied thrust ``"U1"`` [N] (the hover equilibrium drawn from
        its mean). Its scenario gives the vehicle and the ground effect (defaults without one;
        G = 1 throughout where the scenario's ground effect is off).

    Returns
    -------
    matplotlib.figure.Figure
        ``fig.axes[0]``: skid height z [m]; ``fig.axes[1]``: G(z(t)) [-], sharing the time axis.
    """
    return _bounce(result)


def _bounce(result) -> Figure:
    sc = _scenario_of(result)
    veh, ge = _vehicle_ge(sc)
    t, z = result.t, result["z"]
    zr = np.maximum(z, 0.0) + ge.skid_height
    G = ground_effect_curve(zr, veh.rotor_radius, ge.rho) if (sc is None or ge.enabled) else np.ones_like(z)
    with _style():
        fig, (ax, ax2) = _frame("bounce")
        ax.axhspan(min(-0.05, z.min() - 0.05), 0.0, color="0.8", label="ground (skids touching, z = 0)")
        ax.axhline(0.0, color="k", lw=1.0)
        _plot(ax, t, z, color="C0", lw=1.6, label="skid height z")
        # Equilibrium: thrust G U1 cos(phi)cos(theta) = m g at the mean applied thrust.
        U1 = float(np.nanmean(result["U1"])) if "U1" in result else float("nan")
        G_eq = veh.mass * veh.g / U1 if U1 > 0 else float("nan")
        notes = []
        if G_eq > 1.0 and (sc is None or ge.enabled):
            zr_eq = veh.rotor_radius / 4.0 * math.sqrt(ge.rho / (1.0 - 1.0 / G_eq))
            z_eq = zr_eq - ge.skid_height
            if z_eq > 0:
                ax.axhline(z_eq, color="C2", ls="--", lw=1.1,
                           label=f"hover equilibrium z = {z_eq:.3f} m (G = m g / U1 = {G_eq:.3f})")
                ax2.axhline(G_eq, color="C2", ls="--", lw=1.1, label=f"G for hover = {G_eq:.3f}")
        ax.set_ylabel("skid height z [m]")
        ax.set_ylim(min(-0.05, z.min() - 0.05), max(z.max() * 1.08, 0.1))
        ax.legend(loc="upper right")
        _sub_axes(ax)
        _title(ax, "Fig. 5: ground effect on altitude dynamics without controller")
        _plot(ax2, t, G, color="C1", lw=1.4, label="G(z(t)), rotor height z + skid height")
        ax2.axhline(1.0, color="k", lw=0.7, ls=":")
        ax2.set_ylabel("G [-]")
        ax2.set_xlabel("time t [s]")
        ax2.legend(loc="upper right")
        contacts = int(np.count_nonzero((z[1:] <= 1e-9) & (z[:-1] > 1e-9)))
        if contacts:
            notes.append(f"The skids touch the ground {contacts} time(s).")
        return _finish(fig, describe(sc), notes, grid=[[[(ax, 2.0), (ax2, 1.0)]]])


def _single(kind, result, channel) -> Figure:
    _channel(channel)
    ch = channel.strip().lower()
    with _style():
        if kind == "disturbance":
            fig, (ax,) = _frame("one")
            notes = _draw_disturbance(ax, result, ch)
            grid = [[[(ax, 1.0)]]]
        else:
            fig, (ax, sub) = _frame("pair")
            notes = (_draw_state if kind == "state" else _draw_control)(ax, sub, result, ch)
            grid = [[[(ax, _SUB_RATIO), (sub, 1.0)]]]
        return _finish(fig, describe(_scenario_of(result), ch), notes, grid=grid)


def fig_state(result, channel: str) -> Figure:
    """True state, ESO estimate and reference of one channel (Figs. 6, 9, 12, 15); angles in degrees.

    ``fig.axes[0]`` is the main panel, ``fig.axes[1]`` the estimation error (estimate - true).

    Parameters
    ----------
    result : qmadrc.result.Result
        A closed-loop run logging the channel's state, its ESO estimate and its reference
        (``"phi"``, ``"phi_hat"``, ``"phi_ref"`` for roll; rad, or m for altitude); its
        ``scenario`` (if it carries one) gives the caption.
    channel : str
        ``"altitude"``, ``"roll"``, ``"pitch"`` or ``"yaw"`` (:data:`CHANNELS`; case and
        surrounding spaces ignored).

    Returns
    -------
    matplotlib.figure.Figure
        Two axes sharing time [s]; the state in degrees (roll, pitch, yaw) or m (altitude).

    Raises
    ------
    ValueError
        ``channel`` is not one of :data:`CHANNELS`.
    """
    return _single("state", result, channel)


def fig_disturbance(result, channel: str) -> Figure:
    """Estimated total disturbance with the true one overlaid (Figs. 7, 10, 13, 16).

    A curve with spikes is viewed over the 0.5-99.5 percentile range of both curves (padded), the
    legend giving the full range.

    Parameters
    ----------
    result : qmadrc.result.Result
        A closed-loop run logging the channel's ``f_<symbol>_hat`` and ``f_<symbol>_true``
        (``"f_phi_hat"``, ``"f_phi_true"`` for roll; rad/s^2, m/s^2 for altitude, which
        includes gravity); its ``scenario`` (if it carries one) gives the caption.
    channel : str
        ``"altitude"``, ``"roll"``, ``"pitch"`` or ``"yaw"`` (:data:`CHANNELS`; case and
        surrounding spaces ignored).

    Returns
    -------
    matplotlib.figure.Figure
        One axes: the total disturbance against time [s].

    Raises
    ------
    ValueError
        ``channel`` is not one of :data:`CHANNELS`.
    """
    return _single("disturbance", result, channel)


def fig_control(result, channel: str) -> Figure:
    """Applied input, and the commanded one dashed where saturation changes it (Figs. 8, 11, 14, 17).

    ``fig.axes[1]`` shows commanded - applied; the saturation periods are shaded on both panels.
    Fig. 8 marks the rotors' thrust limit ``scenario.vehicle.max_thrust``. Commanded and applied
    count as different (saturated) where they differ by more than 1e-6 x (1 + |applied|); below
    that the difference is drawn as 0 (round-off).

    Parameters
    ----------
    result : qmadrc.result.Result
        A closed-loop run logging the channel's applied and commanded input (``"U1"`` and
        ``"U1_cmd"`` for altitude, U2 roll, U3 pitch, U4 yaw; N, N m for yaw); its ``scenario``
        (if it carries one) gives the caption and the thrust limit.
    channel : str
        ``"altitude"``, ``"roll"``, ``"pitch"`` or ``"yaw"`` (:data:`CHANNELS`; case and
        surrounding spaces ignored).

    Returns
    -------
    matplotlib.figure.Figure
        Two axes sharing time [s].

    Raises
    ------
    ValueError
        ``channel`` is not one of :data:`CHANNELS`.
    """
    return _single("control", result, channel)


def fig_overview(result) -> Figure:
    """A 4x3 grid: rows altitude, roll, pitch, yaw; columns state, total disturbance, control.

    Each panel is :func:`fig_state`'s, :func:`fig_disturbance`'s or :func:`fig_control`'s (the
    state and control ones with their difference panels), each curve drawn from at most 1000
    points.

    Parameters
    ----------
    result : qmadrc.result.Result
        A closed-loop run logging every channel's signals (as :func:`fig_state`,
        :func:`fig_disturbance` and :func:`fig_control` read them).

    Returns
    -------
    matplotlib.figure.Figure
        16 x 15 inches at 100 dpi; 20 axes, five per channel in the order state, disturbance,
        control, state error, commanded - applied.
    """
    return _overview(result)


def _overview(result) -> Figure:
    with _style():
        # All axes first, then the drawing: an axes added to a figure full of artists is slow.
        fig, axes = _frame("overview")
        grid = []
        for i in range(len(CHANNELS)):
            a, d, b, sa, sb = axes[5 * i: 5 * i + 5]
            grid.append([[(a, _SUB_RATIO), (sa, 1.0)], [(d, 1.0)], [(b, _SUB_RATIO), (sb, 1.0)]])
        notes = []
        for ch, (st, (dc,), co) in zip(CHANNELS, grid):
            kw = dict(compact=True, legend_fs=7.5, npts=_MAX_POINTS_OVERVIEW)
            notes += _draw_state(st[0][0], st[1][0], result, ch, **kw)
            notes += _draw_disturbance(dc[0], result, ch, **kw)
            notes += _draw_control(co[0][0], co[1][0], result, ch, **kw)
            for x in (st[0][0], dc[0], co[0][0]):
                x.title.set_fontsize(10)
        return _finish(fig, describe(_scenario_of(result)), list(dict.fromkeys(notes)), grid=grid,
                       suptitle="Figs. 6-17: state, total disturbance and control input per channel")


def _paper_specs() -> list:
    """(file name, drawing cost, maker(result, bounce)) of every paper figure, in the order
    written. Costs are relative (1: about 0.12 s here, the best of five draws of each figure)."""
    specs = [("fig02_ground_effect.png", 1.0, lambda r, b: _ground_effect(_scenario_of(r))),
             ("fig05_bounce.png", 0.95, lambda r, b: _bounce(b))]
    for ch in CHANNELS:
        n_s, n_d, n_c = _CH[ch]["figs"]
        specs += [(f"fig{n_s:02d}_{ch}_state.png", 1.0, lambda r, b, ch=ch: _single("state", r, ch)),
                  (f"fig{n_d:02d}_{ch}_disturbance.png", 0.8, lambda r, b, ch=ch: _single("disturbance", r, ch)),
                  (f"fig{n_c:02d}_{ch}_control.png", 1.1, lambda r, b, ch=ch: _single("control", r, ch))]
    specs.append(("overview.png", 9.0, lambda r, b: _overview(r)))
    return specs


PAPER_ONLY = ("fig02_ground_effect.png", "fig05_bounce.png")


def _skipped(scenario, bounce_result=True) -> set:
    """The figures a run does not get: Figs. 2 and 5 (the ground-effect curve and the drop test
    of the paper's experiment) for a run that flies a [mission], which they do not describe;
    Fig. 5 also without a drop run."""
    skip = set(PAPER_ONLY) if getattr(scenario, "mission", None) is not None else set()
    return skip | ({"fig05_bounce.png"} if bounce_result is None else set())


def _paper_jobs(result, bounce_result) -> list:
    """(file name, maker, relative drawing cost) of every figure, in the order written."""
    skip = _skipped(_scenario_of(result), bounce_result)
    return [(name, lambda make=make: make(result, bounce_result), cost)
            for name, cost, make in _paper_specs() if name not in skip]


def _save(fig: Figure, path) -> None:
    with _style():
        # Saved at the dpi the figure was laid out at; zlib level 3 encodes about twice
        # as fast as the default 6 for files a few per cent larger.
        fig.savefig(path, dpi=fig.dpi, format="png", pil_kwargs={"compress_level": 3})


def _draw(jobs, out: Path) -> None:
    # The garbage collector is left alone (switching it off saves about a tenth of the drawing
    # time, but it is process-wide state a library call must not touch).
    for name, make, _ in jobs:
        fig = make()
        _save(fig, out / name)
        del fig


def _draw_in_child(jobs, out: Path) -> None:
    """A worker process's part; any failure is only its exit status (the parent redraws)."""
    import gc
    import os

    # What the worker inherited lives until it exits: collections that skip it are several
    # times shorter (a full one took 0.2 s). The parent's collector is not touched.
    gc.freeze()
    try:
        _draw(jobs, out)
    except BaseException:
        os._exit(1)
    os._exit(0)


def _split(jobs, n: int) -> list:
    """``jobs`` in ``n`` groups of about equal drawing cost (largest first to the lightest group);
    each group keeps the order of ``jobs``."""
    order = sorted(range(len(jobs)), key=lambda i: -jobs[i][2])
    load = [0.0] * n
    member = [[] for _ in range(n)]
    for i in order:
        k = min(range(n), key=load.__getitem__)
        load[k] += jobs[i][2]
        member[k].append(i)
    return [[jobs[i] for i in sorted(m)] for m in member if m]


def _worker_count(workers) -> int:
    """Processes to draw in: 1 unless ``workers`` asks for more and a fork is safe
    (:func:`qmadrc.speedups.fork_safe`: the children inherit matplotlib, its font caches and
    the results) and not switched off (``QMADRC_SPEEDUPS=0``)."""
    from .. import speedups

    if workers is None:
        from .._machine import cores

        workers = min(cores(), 4)
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise ValueError(f"workers must be a positive integer or None, got {workers!r}")
    if workers > 1 and not (speedups.enabled() and speedups.fork_safe()):
        return 1
    return workers


class PendingFigures:
    """Figures being drawn by worker processes; :meth:`wait` returns their paths once written.

    Made by :func:`paper_figures` with ``wait=False``, not by hand.

    Parameters
    ----------
    paths : list of pathlib.Path
        Every figure's file, in the order written; :meth:`wait` returns it. Kept as ``paths``.
    groups : list of list
        Each worker's jobs ((file name, maker, cost) triples), in the order of ``procs``: what
        :meth:`wait` redraws in this process for a worker that failed.
    procs : list of multiprocessing.Process
        The worker processes (started), one per group; empty when nothing is drawn elsewhere.
    out : pathlib.Path
        The folder the figures are written into.
    """

    def __init__(self, paths, groups, procs, out):
        self.paths, self._groups, self._procs, self._out = paths, groups, procs, out

    def wait(self) -> list[Path]:
        """Wait for the workers; a group a worker failed to write is drawn here (raising if
        that fails too). Ctrl-C (or any exception) stops the workers.

        Returns
        -------
        list of pathlib.Path
            Every figure's file, in the order written (:attr:`paths`).

        Raises
        ------
        Exception
            Whatever drawing a failed worker's figures in this process raises.
        """
        try:
            for p in self._procs:
                p.join()
        finally:
            self.stop()
        for p, g in zip(self._procs, self._groups):
            if p.exitcode != 0:
                _draw(g, self._out)
        self._procs = []
        return self.paths

    def stop(self) -> None:
        """End the workers still running (SIGTERM, then wait for each).

        What they had not written is drawn only by a later :meth:`wait` (which redraws a stopped
        worker's group here). Safe to call more than once.
        """
        for p in self._procs:
            if p.is_alive():
                p.terminate()
                p.join()


def paper_figures(result, bounce_result, outdir, workers: int | None = 1, wait: bool = True):
    """Write Figs. 2, 5-17 and ``overview.png`` into ``outdir`` (created); returns the paths in order.

    ``result`` is a closed-loop run (the paper's experiment: ``qmadrc.scenario.paper``);
    ``bounce_result`` the open-loop drop (``qmadrc.scenario.fig5``), or None (no Fig. 5). Fig. 2
    uses the vehicle and ground-effect parameters of ``result``'s scenario. A run that flies a
    ``[mission]`` gets neither Fig. 2 nor Fig. 5 (:data:`PAPER_ONLY`): they show the paper's
    experiment, not the mission.

    ``workers``: processes drawing at once (None: one per available core, at most 4). More
    than one forks worker processes where a fork is safe (Linux, this process's only thread
    running: :func:`qmadrc.speedups.fork_safe`) and ``QMADRC_SPEEDUPS`` is not 0; elsewhere
    the figures are drawn in this process, one after the other. The files are the same
    whatever the count. A group of
    figures a worker fails to write is redrawn here (raising if drawing fails here too).
    ``wait=False`` returns at once a :class:`PendingFigures` (its ``wait()`` gives the paths),
    so that the caller can do other work meanwhile; with one worker the figures are drawn
    before it returns.

    Parameters
    ----------
    result : qmadrc.result.Result
        The closed-loop run (Figs. 6-17 and the overview), logging every channel's signals.
    bounce_result : qmadrc.result.Result or None
        The open-loop drop (Fig. 5), or None: no Fig. 5.
    outdir : str or path-like
        The folder to write into (created with its parents; files of the same names replaced).
    workers : int or None, default 1
        Processes drawing at once (>= 1), or None: one per available core, at most 4.
    wait : bool, default True
        False: return a :class:`PendingFigures` at once instead of the paths.

    Returns
    -------
    list of pathlib.Path or PendingFigures
        The files written, in the order written (``fig02_ground_effect.png``,
        ``fig05_bounce.png``, ``fig06_altitude_state.png`` ... ``fig17_yaw_control.png``,
        ``overview.png``, less those skipped); with ``wait=False`` a :class:`PendingFigures`
        whose ``wait()`` returns them.

    Raises
    ------
    ValueError
        ``workers`` is neither None nor a positive int.
    """
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    jobs = _paper_jobs(result, bounce_result)
    paths = [out / name for name, _, _ in jobs]
    n = _worker_count(workers)
    if n == 1:
        _draw(jobs, out)
        return paths if wait else PendingFigures(paths, [], [], out)
    import multiprocessing

    groups = _split(jobs, n)
    mine = [groups.pop(0)] if wait else []  # waiting anyway: this process draws a share too
    _warm_up()
    ctx = multiprocessing.get_context("fork")
    pending = PendingFigures(paths, groups, [], out)
    try:
        for g in groups:
            p = ctx.Process(target=_draw_in_child, args=(g, out), daemon=True)
            p.start()
            pending._procs.append(p)
        for g in mine:
            _draw(g, out)
    except BaseException:
        pending.stop()
        raise
    return pending.wait() if wait else pending


# --- tuning ------------------------------------------------------------------------------------


def _units() -> dict:
    """Logged signal stem -> (factor, unit), from the channel table (angles in degrees)."""
    out = {"t": (1.0, "s"), "x": (1.0, "m"), "dx": (1.0, "m/s"), "y": (1.0, "m"), "dy": (1.0, "m/s")}
    for c in BY_NAME.values():
        k, unit = c.display_scale, c.display_unit
        out[c.symbol] = (k, unit)
        out[f"d{c.symbol}"] = (k, f"{unit}/s")
        out[f"f_{c.symbol}"] = (1.0, c.disturbance_unit)
        out[c.input_name] = (1.0, c.input_unit)
    return out


_UNITS = _units()


def _signal_unit(sig: str):
    """(factor, unit) a logged signal is plotted in: angles in degrees, the rest in SI units."""
    base = sig
    for suffix in ("_hat", "_ref", "_true", "_cmd"):
        if base.endswith(suffix):
            base = base[: -len(suffix)]
    if base.startswith("omega"):
        return 1.0, "rad/s"
    return _UNITS.get(base, (1.0, "-"))


def _allowed_band(segs, k: float):
    """(t, lo, hi): the band the bounds of one signal allow, in plotted units.

    Sampled per interval between segment ends (the two sides of a junction as separate points);
    ``lo``/``hi`` are -inf/+inf where that side is unbounded and NaN where no bound applies. A
    lower bound on ``|y|`` (two disjoint bands) is left out of the band (its lines are drawn).
    """
    edges = sorted({float(s.t0) for s in segs} | {float(s.t1) for s in segs})
    T, LO, HI = [], [], []
    for a, b in zip(edges[:-1], edges[1:]):
        if not b > a:
            continue
        act = [s for s in segs if s.t0 <= a and s.t1 >= b]
        tt = np.linspace(a, b, 33)
        lo = np.full_like(tt, -np.inf)
        hi = np.full_like(tt, np.inf)
        for s in act:
            frac = (tt - s.t0) / (s.t1 - s.t0)
            B = (s.v0 + (s.v1 - s.v0) * frac) * s.scale + s.offset
            upper = (s.kind == "upper") == (s.scale > 0)
            if s.use_abs:
                if upper:
                    hi = np.minimum(hi, B)
                    lo = np.maximum(lo, -B)
            elif upper:
                hi = np.minimum(hi, B)
            else:
                lo = np.maximum(lo, B)
        if not act:
            lo[:] = np.nan
            hi[:] = np.nan
        T.append(tt)
        LO.append(lo * k)
        HI.append(hi * k)
    if not T:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    return np.concatenate(T), np.concatenate(LO), np.concatenate(HI)


def fig_requirements(before, after, segments, title: str = "Responses against the requirements") -> Figure:
    """Every constrained signal before (grey) and after (blue) tuning, with its bounds (red).

    ``segments`` are :class:`qmadrc.requirements.Segment`; bounds are drawn in the signal's
    units (step envelopes de-normalised by their step) and the band they allow is filled green.
    ``before``/``after`` may be None (a diverged run): that curve is left out. Phase-plane and
    monotonic requirements have no bound against time and are not drawn.

    Parameters
    ----------
    before : qmadrc.result.Result or None
        The start design's run, logging every constrained signal.
    after : qmadrc.result.Result or None
        The tuned design's run, likewise.
    segments : sequence of qmadrc.requirements.Segment
        The bounds (``Requirements.segments(scenario)``): one panel per signal they constrain,
        in the order the signals first appear.
    title : str, default "Responses against the requirements"
        The figure's title.

    Returns
    -------
    matplotlib.figure.Figure
        One axes per constrained signal, two columns (one for a single signal), 12 inches wide
        at 100 dpi; angles in degrees, the rest in SI units.
    """
    segments = [s for s in segments if getattr(s, "time_bound", True)]
    signals = list(dict.fromkeys(s.signal for s in segments))
    n = len(signals)
    cols = 2 if n > 1 else 1
    rows = max(math.ceil(n / cols), 1)
    with _style():
        fig = _figure((12.0, 2.8 * rows + 0.9), dpi=100)
        axes = [_axes(fig) for _ in range(max(n, 1))]
        for ax, sig in zip(axes, signals):
            k, unit = _signal_unit(sig)
            for res, label, style in ((before, "start design", dict(color="0.6", lw=1.2)),
                                      (after, "tuned design", dict(color="C0", lw=1.5))):
                if res is not None:
                    _plot(ax, res.t, res[sig] * k, label=label, **style)
            mine = [s for s in segments if s.signal == sig]
            first = True
            for s in mine:
                tt = np.array([s.t0, s.t1])
                b = (np.array([s.v0, s.v1]) * s.scale + s.offset) * k
                for sign in ((1, -1) if s.use_abs else (1,)):
                    ax.plot(tt, sign * b, color="C3", lw=1.3, label="requirement bound" if first else None)
                    first = False
            lim = ax.get_ylim()
            T, LO, HI = _allowed_band(mine, k)
            ok = np.isfinite(LO) | np.isfinite(HI)
            LO = np.where(np.isneginf(LO), lim[0], LO)
            HI = np.where(np.isposinf(HI), lim[1], HI)
            ok &= np.nan_to_num(HI, nan=-np.inf) > np.nan_to_num(LO, nan=np.inf)
            if ok.any():
                ax.fill_between(T, np.clip(LO, *lim), np.clip(HI, *lim), where=ok, color="C2", alpha=0.2, lw=0,
                                label="allowed band", zorder=0)
            ax.set_ylim(lim)
            ax.set_ylabel(f"{sig} [{unit}]")
            ax.set_xlabel("time t [s]")
            if ax is axes[0]:  # the same four entries on every panel: once is enough
                ax.legend(loc="best", fontsize=7.5)
        if not n:
            axes[0].set_visible(False)
        grid = [[[(ax, 1.0)] for ax in axes[i:i + cols]] for i in range(0, n, cols)] or None
        missing = [name for name, res in (("start", before), ("tuned", after)) if res is None]
        notes = []
        if missing:
            whose = "start and tuned designs' runs" if len(missing) == 2 else f"{missing[0]} design's run"
            notes.append(f"The {whose} diverged: not drawn.")
        return _finish(fig, "Green: the band the requirements allow; red lines: its bounds. Grey: start design. "
                            "Blue: tuned design. Angles in degrees, everything else in SI units.", notes,
                       grid=grid, suptitle=title, suptitle_size=13)


def _returned(history, final):
    """(iteration, objective, largest constraint, feasible or None) of the design a search returned.

    ``final``: ``TuneResult.final`` (or a dict of objective, max_constraint, feasible); without
    it, the history's last ``best_objective``. The returned design is the best one evaluated,
    which can be an earlier iterate, a line-search point or a finite-difference neighbour: it is
    placed at the first iteration whose best it was. None when neither tells.
    """
    if final is not None:
        if isinstance(final, dict):
            obj, mc, feas = final["objective"], final["max_constraint"], final.get("feasible")
        else:
            obj, mc, feas = final.objective, float(np.max(final.constraints)), final.feasible
    elif history and "best_objective" in history[-1]:
        obj, mc, feas = history[-1]["best_objective"], None, None
    else:
        return None
    obj = float(obj)
    found = [h["iteration"] for h in history if h.get("best_objective") == obj]
    if not found:  # a history without best_objective: the iterate itself
        found = [h["iteration"] for h in history if h["objective"] == obj
                 and (mc is None or h["max_constraint"] == mc)]
    if mc is None:
        same = [h["max_constraint"] for h in history if h["objective"] == obj]
        mc = same[0] if same else None
    it = found[0] if found else (history[-1]["iteration"] if history else 0)
    return float(it), obj, (None if mc is None else float(mc)), feas


def fig_convergence(history, final=None, requirements=None) -> Figure:
    """Objective and largest constraint per iteration of a tuning run, and the design returned.

    Iterations whose objective is infinite (a design that could not be simulated) are marked on
    both panels; the constraint axis is symmetric-log, so a final 1e-5 stays distinguishable from 0.
    ``final``: the design the search returned (``TuneResult.final``), marked where it was found
    (the best design, not the last iterate). ``requirements``: the set tuned against; the
    caption then gives its semantics' units and its default tolerance.

    Parameters
    ----------
    history : list of dict
        One row per iteration, with at least ``iteration``, ``objective`` and
        ``max_constraint`` (:attr:`qmadrc.tuning.TuneResult.history`; ``best_objective`` places
        the returned design).
    final : qmadrc.tuning.Evaluation or dict or None, default None
        The design returned (``TuneResult.final``, or a dict with ``objective``,
        ``max_constraint`` and optionally ``feasible``); None: the history's last
        ``best_objective`` if it has one, else no star.
    requirements : qmadrc.requirements.Requirements or None, default None
        The requirements tuned against; None: the caption gives both semantics' units.

    Returns
    -------
    matplotlib.figure.Figure
        ``fig.axes[0]``: objective [-] on a log axis; ``fig.axes[1]``: largest constraint on a
        symmetric-log axis; both against the iteration.
    """
    it = np.array([h["iteration"] for h in history], dtype=float)
    obj = np.array([h["objective"] for h in history], dtype=float)
    mc = np.array([h["max_constraint"] for h in history], dtype=float)
    inf = ~np.isfinite(obj)
    ret = _returned(history, final)
    with _style():
        fig = _figure((8.0, 5.6), dpi=110)
        a1 = _axes(fig)
        a2 = _axes(fig, sharex=a1)
        good = np.isfinite(obj) & (obj > 0)
        a1.plot(it, np.where(good, obj, np.nan), "o-", ms=3, label="objective")
        a1.set_yscale("log")
        if inf.any():
            for a in (a1, a2):  # bands behind, in axes height (no effect on the y-limits)
                segs = [((x, 0.0), (x, 1.0)) for x in it[inf]]
                a.add_collection(LineCollection(segs, transform=a.get_xaxis_transform(), color="C3", alpha=0.25,
                                                lw=4, zorder=0), autolim=False)
            a1.plot(it[inf], np.full(inf.sum(), 0.95), "x", color="C3", ms=7, mew=2,
                    transform=a1.get_xaxis_transform(), label=f"objective infinite ({int(inf.sum())} iterations: "
                                                              "design not simulatable)")
        if ret is not None:
            r_it, r_obj, r_mc, r_feas = ret
            verdict = {True: "feasible", False: "INFEASIBLE", None: ""}[r_feas]
            color = {True: "C2", False: "C3", None: "k"}[r_feas]
            text = (f"returned design (best; found by iteration {r_it:g}): objective {r_obj:.4g}"
                    + (f", largest constraint {r_mc:.3g}" if r_mc is not None else "")
                    + (f", {verdict}" if verdict else ""))
            if math.isfinite(r_obj) and r_obj > 0:
                a1.plot([r_it], [r_obj], "*", ms=13, color=color, mec="k", mew=0.6, zorder=5, label=text)
            if r_mc is not None and math.isfinite(r_mc):
                a2.plot([r_it], [r_mc], "*", ms=13, color=color, mec="k", mew=0.6, zorder=5,
                        label=f"returned design: {r_mc:.3g}" + (f" ({verdict})" if verdict else ""))
        if not good.any():
            a1.set_ylim(0.1, 10.0)
        a1.set_ylabel("objective [-]")
        a1.legend(loc="best", fontsize=7.5)
        _sub_axes(a1)
        _title(a1, "Tuning convergence")
        fin = mc[np.isfinite(mc)]
        if ret is not None and ret[2] is not None and math.isfinite(ret[2]):
            fin = np.append(fin, ret[2])
        nz = np.abs(fin[fin != 0])
        lt = 10.0 ** math.floor(math.log10(nz.min())) if nz.size else 1e-6
        lt = min(max(lt, 1e-8), _FEASIBILITY_TOL / 10)
        a2.axhspan(-1e12, 0.0, color="C2", alpha=0.12, lw=0, label="every bound met (<= 0)", zorder=0)
        sdo = requirements is not None and getattr(requirements, "semantics", "sdo") == "sdo"
        # No single "met" line: each requirement has its own tolerance in its own units, so only
        # the returned design's own verdict says whether it is feasible.
        a2.plot(it, mc, "o-", ms=3, color="C3", label="largest constraint of the iterate")
        a2.axhline(0, color="k", lw=0.8)
        a2.set_yscale("symlog", linthresh=lt)
        lo = min(float(fin.min()) if fin.size else -1.0, -lt) * 1.5
        hi = max(float(fin.max()) if fin.size else 1.0, 10 * lt) * 1.5
        # 1.5 times is a fifth of a decade: with many decades drawn, less than the star's half
        # height, which then sits half outside. Pad by a share of the axis as drawn instead.
        tr = a2.yaxis.get_transform()
        tlo, thi = tr.transform([lo, hi])
        pad = 0.08 * (thi - tlo)
        lo, hi = (float(v) for v in tr.inverted().transform([tlo - pad, thi + pad]))
        a2.set_ylim(lo, hi)
        loc = SymmetricalLogLocator(linthresh=lt, base=10)
        loc.set_params(numticks=8)
        a2.yaxis.set_major_locator(loc)
        a2.set_ylabel("max constraint\n(symlog axis)")
        a2.set_xlabel("iteration")
        a2.xaxis.set_major_locator(MaxNLocator(integer=True))
        a2.legend(loc="best", fontsize=8)
        if requirements is None:
            units = ("in each requirement's own units (semantics 'sdo': the signal's SI units, rad for angles; "
                     "'normalised': units of the step or the bound's scale)")
            tols = "each met within its own tolerance"
        elif sdo:
            units = "in each signal's own SI units (rad for angles; SDO's semantics)"
            tols = (f"each met within its own tolerance (default {requirements.tolerance:g}; observer stability "
                    f"and margins {_FEASIBILITY_TOL:g}, relative)")
        else:
            units = "in units of the step or of the bound's scale (normalised semantics)"
            tols = f"each met within {_FEASIBILITY_TOL:g}"
        return _finish(fig, f"Largest constraint: the largest signed distance to a bound, {units}, {tols}; so a "
                            "design can be feasible a little above 0. Unstable or diverged designs count as 1000. "
                            "Star: the design returned, the best one evaluated (it can be an earlier iterate or a "
                            "point between iterates). Symmetric-log axis: linear "
                            f"within \u00b1{lt:g}, logarithmic beyond.",
                       grid=[[[(a1, 1.0), (a2, 1.0)]]])
