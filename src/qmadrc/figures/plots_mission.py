"""Figures of a run's flight path: a 3D view with the vehicle and its arm drawn at a few instants,
a top view, and the position error per axis. Same rules as :mod:`qmadrc.plots`: no pyplot, an
Agg canvas per figure, captions built from the run's scenario when it is known.

Drawing conventions (shared with :mod:`qmadrc.animate`, see docs/tools.md): world z up;
``R = Rz(psi) Ry(theta) Rx(phi)`` turns body into world coordinates; the cross frame's arms
run along body +-x and +-y to the rotors at ``arm_length`` (0.45 m by default), the front rotor
(+x body) drawn in red; the manipulator hangs from the body centre along the body's -z axis,
its CoM at ``d1`` (the logged column, 0.4 m without one) and its tip ``ARM_TIP_BEYOND_COM``
beyond that. When the path is large next to the vehicle, the vehicle is drawn enlarged (the
factor is said in the caption) so that it stays visible; its position is exact.
"""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from . import figstyle
from .figstyle import FIGSIZE
from .plots import describe

__all__ = ["fig_trajectory_3d", "fig_top_view", "fig_position_error", "mission_figures", "vehicle_points",
           "rotation", "ARM_TIP_BEYOND_COM"]

ARM_TIP_BEYOND_COM = 0.2  # m, the arm's tip beyond its CoM along the body's -z axis
_D1 = 0.4  # m, the arm's CoM below the body centre when the log has no d1 column
_ARM_LENGTH = 0.45  # m, centre to rotor (Table 1 "length of cross-axis")
_ROTOR_RADIUS = 0.1905  # m
_CIRCLE = 16  # segments per rotor disc
_MAX_PATH = 4000  # path points drawn at most (an even stride of the log; the last sample kept)
_MIN_SIZE = 0.08  # the vehicle's width drawn at least this fraction of the view's largest span

FRAME_COLOR = "0.15"
FRONT_COLOR = "C3"
ARM_COLOR = "C1"
PATH_COLOR = "C0"
REF_COLOR = "k"
WAYPOINT_COLOR = "C2"


# --- geometry -----------------------------------------------------------------------------


def rotation(phi, theta, psi) -> np.ndarray:
    """Body-to-world rotation ``Rz(psi) Ry(theta) Rx(phi)``, shape ``(..., 3, 3)``.

    Parameters
    ----------
    phi, theta, psi : array_like
        Roll, pitch and yaw, rad (broadcast together).

    Returns
    -------
    numpy.ndarray
    """
    phi, theta, psi = np.broadcast_arrays(*(np.asarray(a, float) for a in (phi, theta, psi)))
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    R = np.empty(phi.shape + (3, 3))
    R[..., 0, 0] = ct * cp
    R[..., 0, 1] = sf * st * cp - cf * sp
    R[..., 0, 2] = cf * st * cp + sf * sp
    R[..., 1, 0] = ct * sp
    R[..., 1, 1] = sf * st * sp + cf * cp
    R[..., 1, 2] = cf * st * sp - sf * cp
    R[..., 2, 0] = -st
    R[..., 2, 1] = sf * ct
    R[..., 2, 2] = cf * ct
    return R


def _body_shapes(d1, arm_length, rotor_radius):
    """Body-frame polylines (NaN rows separate pieces) for ``n`` instants: frame, rear rotors,
    front rotor, arm, arm CoM. ``d1`` has shape (n,)."""
    n = len(d1)
    l, r = arm_length, rotor_radius
    nan = [np.nan] * 3
    frame = np.array([[-l, 0, 0], [l, 0, 0], nan, [0, -l, 0], [0, l, 0]], float)
    a = np.linspace(0.0, 2.0 * math.pi, _CIRCLE + 1)
    disc = np.stack([r * np.cos(a), r * np.sin(a), np.zeros_like(a)], axis=1)
    rear = np.concatenate([np.vstack([disc + c, [nan]]) for c in ([0, l, 0], [-l, 0, 0], [0, -l, 0])])[:-1]
    front = disc + [l, 0, 0]
    arm = np.zeros((n, 2, 3))
    arm[:, 1, 2] = -(np.asarray(d1, float) + ARM_TIP_BEYOND_COM)
    com = np.zeros((n, 1, 3))
    com[:, 0, 2] = -np.asarray(d1, float)

    def tile(s):
        return np.broadcast_to(s, (n,) + s.shape)

    return {"frame": tile(frame), "rotors": tile(rear), "front": tile(front), "arm": arm, "arm_com": com}


def vehicle_points(x, y, z, phi, theta, psi, d1=None, arm_length=_ARM_LENGTH, rotor_radius=_ROTOR_RADIUS,
                   scale=1.0) -> dict:
    """World coordinates of the vehicle drawing at ``n`` instants (arrays of shape (n,)).

    Returns ``{"frame", "rotors", "front", "arm", "arm_com"}``, each of shape (n, k, 3): the
    cross frame, the three other rotor discs, the front (+x body) rotor disc, the arm (centre
    to tip) and the arm's CoM. NaN rows separate the pieces of one polyline. ``scale`` enlarges
    the drawing about the body centre.

    Parameters
    ----------
    x, y, z : array_like
        Body centre, m, world frame (z up).
    phi, theta, psi : array_like
        Attitude, rad.
    d1 : array_like or None, default None
        The arm's CoM below the body centre, m (None: 0.4 m).
    arm_length : float, default 0.45
        Centre to rotor, m.
    rotor_radius : float, default 0.1905
        Rotor disc radius, m.
    scale : float, default 1.0
        Enlargement of the drawing about the body centre.

    Returns
    -------
    dict
        Name to (n, k, 3) array of world coordinates, m.
    """
    x, y, z, phi, theta, psi = (np.atleast_1d(np.asarray(v, float)) for v in (x, y, z, phi, theta, psi))
    n = len(x)
    d1 = np.full(n, _D1) if d1 is None else np.broadcast_to(np.asarray(d1, float), (n,))
    R = rotation(phi, theta, psi)
    p = np.stack([x, y, z], axis=1)[:, None, :]
    shapes = _body_shapes(d1, arm_length, rotor_radius)
    return {k: p + scale * np.einsum("nij,nkj->nki", R, b) for k, b in shapes.items()}


def geometry_of(result) -> tuple[float, float]:
    """(arm_length, rotor_radius) of the run's vehicle, Table 1's without a scenario.

    Parameters
    ----------
    result : qmadrc.result.Result
        The run (its ``scenario`` attribute, if any).

    Returns
    -------
    tuple of float
        m, m.
    """
    v = getattr(getattr(result, "scenario", None), "vehicle", None)
    return (float(getattr(v, "arm_length", _ARM_LENGTH)), float(getattr(v, "rotor_radius", _ROTOR_RADIUS)))


def d1_of(result) -> np.ndarray:
    """The arm's CoM distance ``d1`` per sample, m: the logged column, or 0.4 m throughout.

    Parameters
    ----------
    result : qmadrc.result.Result
        The run.

    Returns
    -------
    numpy.ndarray
        (len(result),).
    """
    return result["d1"] if "d1" in result else np.full(len(result), _D1)


def vehicle_scale(span: float, arm_length: float) -> float:
    """How much the vehicle is enlarged in a view whose largest span is ``span`` (1 if not at all).

    Parameters
    ----------
    span : float
        The view's largest span, m.
    arm_length : float
        Centre to rotor, m.

    Returns
    -------
    float
        The factor, to two significant digits, so the vehicle is at least 8 % of the span wide.
    """
    s = _MIN_SIZE * span / (2.0 * arm_length)
    return 1.0 if s <= 1.0 else float(f"{s:.2g}")


def waypoints_of(result, waypoints=None):
    """``waypoints`` as an (n, 4) array [x, y, z, yaw_deg] (yaw NaN when not given); when None,
    the result's scenario's ``mission.waypoints``, else its ``waypoints`` attribute, else None.

    Parameters
    ----------
    result : qmadrc.result.Result
        The run.
    waypoints : sequence of sequence of float or None, default None
        [x, y, z] or [x, y, z, yaw_deg] lists: m, m, m, deg.

    Returns
    -------
    numpy.ndarray or None

    Raises
    ------
    ValueError
        If a waypoint has neither 3 nor 4 entries.
    """
    if waypoints is None:
        waypoints = getattr(getattr(getattr(result, "scenario", None), "mission", None), "waypoints", None)
    if waypoints is None:
        waypoints = getattr(result, "waypoints", None)  # compare.load_run: metrics.json's [mission] copy
    if waypoints is None:
        return None
    w = [list(map(float, p)) for p in waypoints]
    if not w:
        return None
    if any(len(p) not in (3, 4) for p in w):
        raise ValueError("waypoints must be [x, y, z] or [x, y, z, yaw_deg] lists")
    return np.array([p + [math.nan] * (4 - len(p)) for p in w])


def path_index(n: int, m: int = _MAX_PATH) -> np.ndarray:
    """Indices of at most about ``m`` samples out of ``n``, evenly strided, first and last kept.

    Parameters
    ----------
    n : int
        Number of samples.
    m : int, default 4000
        Most indices wanted.

    Returns
    -------
    numpy.ndarray
    """
    if n <= m:
        return np.arange(n)
    k = -(-n // m)
    idx = np.arange(0, n, k)
    return idx if idx[-1] == n - 1 else np.append(idx, n - 1)


def instants(n: int, k: int) -> np.ndarray:
    """``k`` sample indices spread evenly over ``n`` samples, the first and the last included.

    Parameters
    ----------
    n : int
        Number of samples.
    k : int
        Number of instants (fewer when ``n`` is small; none for ``k <= 0``).

    Returns
    -------
    numpy.ndarray
        Distinct indices, increasing.
    """
    if n == 0 or k <= 0:
        return np.zeros(0, int)
    return np.unique(np.round(np.linspace(0, n - 1, max(k, 1) if k > 1 else 1)).astype(int))


def has_xy_ref(result) -> bool:
    """Whether ``result`` logs an x, y reference (a mission's): ``x_ref`` and ``y_ref``.

    Parameters
    ----------
    result : Result
        A run's log.

    Returns
    -------
    bool
    """
    return "x_ref" in result and "y_ref" in result


def span_limits(lo, hi, min_span):
    """Per-axis (lo, hi) widened about their centres to at least ``min_span`` and to at least a
    fifth of the largest span (so no axis collapses), padded 5 %.

    Parameters
    ----------
    lo, hi : array_like
        Each axis's lowest and highest value.
    min_span : float
        The least span of an axis.

    Returns
    -------
    numpy.ndarray
        (n axes, 2): each axis's limits.
    """
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    span = np.maximum(hi - lo, min_span)
    span = np.maximum(span, 0.2 * span.max()) * 1.1
    mid = 0.5 * (lo + hi)
    return np.stack([mid - 0.5 * span, mid + 0.5 * span], axis=1)


def box_zoom(lim) -> float:
    """The 3D box's zoom: a flat box (the usual flight) fills the axes better enlarged; a tall
    one (a mostly vertical flight) has to stay inside them.

    Parameters
    ----------
    lim : numpy.ndarray
        (3, 2) limits of x, y, z, m.

    Returns
    -------
    float
        1.2, 1.0 or 0.85.
    """
    span = lim[:, 1] - lim[:, 0]
    return 1.2 if span[2] <= 0.6 * max(span[0], span[1]) else 0.85 if span[2] > 1.5 * max(span[0], span[1]) else 1.0


def _nanminmax(*arrays):
    a = np.concatenate([np.asarray(v, float).reshape(-1, 3) for v in arrays])
    return np.nanmin(a, axis=0), np.nanmax(a, axis=0)


# --- figures ------------------------------------------------------------------------------


def _caption_scale(scale):
    return ([f"Vehicle and arm drawn x{scale:g} their size so they stay visible at this scale (positions "
             "exact)."] if scale > 1.0 else [])


def box_3d(ax, lim, ticks: int) -> None:
    """A 3D axes' limits (lim: 3 x 2), true-shape box, labels and tick count.

    Parameters
    ----------
    ax : mpl_toolkits.mplot3d.axes3d.Axes3D
        The axes.
    lim : numpy.ndarray
        (3, 2) limits of x, y, z, m.
    ticks : int
        Most ticks per axis.
    """
    ax.set_xlim(*lim[0])
    ax.set_ylim(*lim[1])
    ax.set_zlim(*lim[2])
    ax.set_box_aspect(tuple(lim[:, 1] - lim[:, 0]), zoom=box_zoom(lim))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(ticks))


def _draw_vehicle_3d(ax, pts, i, alpha=1.0, label=False):
    def line(key, **kw):
        p = pts[key][i]
        ax.plot(p[:, 0], p[:, 1], p[:, 2], alpha=alpha, **kw)

    line("frame", color=FRAME_COLOR, lw=1.6, label="frame and rotors" if label else None)
    line("rotors", color=FRAME_COLOR, lw=0.9)
    line("front", color=FRONT_COLOR, lw=1.2, label="front rotor (+x body)" if label else None)
    line("arm", color=ARM_COLOR, lw=2.4, label="arm (CoM dot)" if label else None)
    c = pts["arm_com"][i, 0]
    ax.plot([c[0]], [c[1]], [c[2]], "o", color=ARM_COLOR, ms=3.5, alpha=alpha)


def _draw_waypoints_3d(ax, wp):
    ax.plot(wp[:, 0], wp[:, 1], wp[:, 2], "D", color=WAYPOINT_COLOR, ms=6, mfc="none", mew=1.5,
            label="waypoints")
    for k, p in enumerate(wp):
        ax.text(p[0], p[1], p[2], f" {k + 1}", color=WAYPOINT_COLOR, fontsize=8)


def fig_trajectory_3d(result, waypoints=None, arm_instants=6) -> Figure:
    """3D flight path (with the x, y, z references when logged, and its shadow on the ground),
    the waypoints numbered, and the vehicle and its arm drawn at ``arm_instants`` instants spread
    over the run (the first and last included).

    Parameters
    ----------
    result : qmadrc.result.Result
        The run (x, y, z and the attitude logged).
    waypoints : sequence or None, default None
        As :func:`waypoints_of` takes them (None: from the run).
    arm_instants : int, default 6
        Instants at which the vehicle is drawn.

    Returns
    -------
    matplotlib.figure.Figure
    """
    t = result.t
    x, y, z = result["x"], result["y"], result["z"]
    wp = waypoints_of(result, waypoints)
    l, r = geometry_of(result)
    idx = path_index(len(t))
    inst = instants(len(t), int(arm_instants))
    lo, hi = _nanminmax(np.stack([x[idx], y[idx], z[idx]], axis=1), *(() if wp is None else (wp[:, :3],)))
    scale = vehicle_scale(float(np.max(hi - lo)), l)
    pts = vehicle_points(x[inst], y[inst], z[inst], result["phi"][inst], result["theta"][inst], result["psi"][inst],
                         d1_of(result)[inst], l, r, scale)
    vlo, vhi = _nanminmax(*pts.values())
    lo, hi = np.minimum(lo, vlo), np.maximum(hi, vhi)
    ground = min(0.0, float(lo[2]))
    lo[2] = ground
    lim = span_limits(lo, hi, 2.0 * (l + r) * scale)
    with figstyle.style():
        fig = figstyle.figure((FIGSIZE[0], FIGSIZE[0] * 0.85))
        ax = fig.add_subplot(projection="3d")
        ax.plot(x[idx], y[idx], np.full(len(idx), lim[2, 0]), color="0.7", lw=1.0, label="ground track")
        if has_xy_ref(result) and "z_ref" in result:
            ax.plot(result["x_ref"][idx], result["y_ref"][idx], result["z_ref"][idx], color=REF_COLOR, ls=":",
                    lw=1.2, label="reference")
        ax.plot(x[idx], y[idx], z[idx], color=PATH_COLOR, lw=1.5, label="path")
        ax.plot([x[0]], [y[0]], [z[0]], "o", color=PATH_COLOR, ms=6, label=f"start (t = {t[0]:g} s)")
        ax.plot([x[-1]], [y[-1]], [z[-1]], "s", color=PATH_COLOR, ms=6, label=f"end (t = {t[-1]:.3g} s)")
        if wp is not None:
            _draw_waypoints_3d(ax, wp)
        for j in range(len(inst)):
            _draw_vehicle_3d(ax, pts, j, alpha=0.45 + 0.55 * (j + 1) / len(inst), label=j == 0)
        box_3d(ax, lim, 5)
        title = "Flight path, with the vehicle and its arm at t = " + ", ".join(f"{t[i]:.3g}" for i in inst) + " s"
        fig.text(0.5, 0.99, "\n".join(textwrap.wrap(title, 80)), ha="center", va="top", fontsize=10)
        fig.legend(*ax.get_legend_handles_labels(), loc="upper center", bbox_to_anchor=(0.5, 0.95), ncol=4,
                   fontsize=7, framealpha=0.85)
        fig.subplots_adjust(left=0.0, right=0.93, top=0.86, bottom=0.08)
        notes = _caption_scale(scale)
        if len(inst) != int(arm_instants) and arm_instants > 0:
            notes.append(f"{len(inst)} instants drawn (the log has only {len(t)} samples).")
        return figstyle.finish(fig, describe(getattr(result, "scenario", None)), notes, grid=[])


def _draw_vehicle_2d(ax, pts, i, alpha=1.0, label=False):
    for key, kw in (("frame", dict(color=FRAME_COLOR, lw=1.4, label="vehicle (front rotor red)")),
                    ("rotors", dict(color=FRAME_COLOR, lw=0.8)), ("front", dict(color=FRONT_COLOR, lw=1.1)),
                    ("arm", dict(color=ARM_COLOR, lw=2.0, label="arm"))):
        p = pts[key][i]
        if not label:
            kw.pop("label", None)
        ax.plot(p[:, 0], p[:, 1], alpha=alpha, **kw)


def fig_top_view(result, waypoints=None, arm_instants=6) -> Figure:
    """The x-y path seen from above (x to the right, y up, equal scales), the x, y references when
    logged, the waypoints numbered with their yaw, and the vehicle's footprint at a few instants.

    Parameters
    ----------
    result : qmadrc.result.Result
        The run.
    waypoints : sequence or None, default None
        As :func:`waypoints_of` takes them (None: from the run).
    arm_instants : int, default 6
        Instants at which the vehicle is drawn.

    Returns
    -------
    matplotlib.figure.Figure
    """
    t = result.t
    x, y = result["x"], result["y"]
    wp = waypoints_of(result, waypoints)
    l, r = geometry_of(result)
    idx = path_index(len(t))
    inst = instants(len(t), int(arm_instants))
    xs = [x[idx]] + ([wp[:, 0]] if wp is not None else [])
    ys = [y[idx]] + ([wp[:, 1]] if wp is not None else [])
    span = max(float(np.ptp(np.concatenate(xs))), float(np.ptp(np.concatenate(ys))))
    scale = vehicle_scale(span, l)
    pts = vehicle_points(x[inst], y[inst], result["z"][inst], result["phi"][inst], result["theta"][inst],
                         result["psi"][inst], d1_of(result)[inst], l, r, scale)
    with figstyle.style():
        fig = figstyle.figure((FIGSIZE[0], FIGSIZE[0] * 0.8))
        ax = figstyle.axes(fig)
        if has_xy_ref(result):
            ax.plot(result["x_ref"][idx], result["y_ref"][idx], color=REF_COLOR, ls=":", lw=1.3,
                    label="reference x_ref, y_ref")
        ax.plot(x[idx], y[idx], color=PATH_COLOR, lw=1.5, label="path", gid="path")
        ax.plot([x[0]], [y[0]], "o", color=PATH_COLOR, ms=6, label="start")
        ax.plot([x[-1]], [y[-1]], "s", color=PATH_COLOR, ms=6, label="end")
        for j in range(len(inst)):
            _draw_vehicle_2d(ax, pts, j, alpha=0.45 + 0.55 * (j + 1) / len(inst), label=j == 0)
        if wp is not None:
            ax.plot(wp[:, 0], wp[:, 1], "D", color=WAYPOINT_COLOR, ms=7, mfc="none", mew=1.5, label="waypoints")
            tick = 0.06 * max(span, 1.0)
            for k, p in enumerate(wp):
                ax.annotate(f"{k + 1}", (p[0], p[1]), xytext=(5, 5), textcoords="offset points",
                            color=WAYPOINT_COLOR, fontsize=8)
                if math.isfinite(p[3]):
                    a = math.radians(p[3])
                    ax.plot([p[0], p[0] + tick * math.cos(a)], [p[1], p[1] + tick * math.sin(a)],
                            color=WAYPOINT_COLOR, lw=1.2)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.legend(loc="best", fontsize=7.5)
        figstyle.title(ax, "Top view of the flight path" + (" and its reference" if has_xy_ref(result) else ""))
        notes = _caption_scale(scale)
        if wp is not None and np.isfinite(wp[:, 3]).any():
            notes.append("Green ticks at the waypoints: their yaw.")
        return equal_aspect(figstyle.finish(fig, describe(getattr(result, "scenario", None)), notes), ax)


def equal_aspect(fig, ax):
    """Place a one-axes figure again after its equal aspect has set the limits (the tick labels
    measured before may have been narrower than the final ones).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure (its last text, if any, is the caption).
    ax : matplotlib.axes.Axes
        Its one axes.

    Returns
    -------
    matplotlib.figure.Figure
        ``fig``.
    """
    ax.apply_aspect()
    figstyle.arrange(fig, [[[(ax, 1.0)]]], fig.texts[-1] if fig.texts else None)
    return fig


def _leg_changes(result):
    if "mission_leg" not in result:
        return np.zeros(0)
    leg = result["mission_leg"]
    return result.t[1:][np.diff(leg) != 0]


def fig_position_error(result) -> Figure:
    """x, y and z errors against their references (``x_ref``, ``y_ref``, ``z_ref``) where those
    columns exist, else the positions themselves, against time; leg changes marked.

    Parameters
    ----------
    result : qmadrc.result.Result
        The run.

    Returns
    -------
    matplotlib.figure.Figure
    """
    t = result.t
    changes = _leg_changes(result)
    with figstyle.style():
        fig = figstyle.figure((FIGSIZE[0], FIGSIZE[1] * 1.6))
        axes = [figstyle.axes(fig)]
        axes += [figstyle.axes(fig, sharex=axes[0]) for _ in range(2)]
        notes = []
        for ax, (s, color) in zip(axes, (("x", "C0"), ("y", "C2"), ("z", "C3"))):
            if f"{s}_ref" in result:
                e = result[s] - result[f"{s}_ref"]
                fin = e[np.isfinite(e)]
                rms = float(np.sqrt(np.mean(fin ** 2))) if fin.size else math.nan
                emax = float(np.max(np.abs(fin))) if fin.size else math.nan
                figstyle.plot(ax, t, e, color=color, label=f"{s} - {s}_ref (RMS {rms:.3g} m, max |error| {emax:.3g} m)")
                ax.axhline(0.0, color="k", lw=0.6)
                ax.set_ylabel(f"{s} error [m]")
            else:
                figstyle.plot(ax, t, result[s], color=color, label=f"{s} (no {s}_ref logged: the position itself)")
                ax.set_ylabel(f"{s} [m]")
                notes.append(f"No {s}_ref in the log: the {s} panel shows the position, not an error.")
            for tc in changes:
                ax.axvline(tc, color="0.5", lw=0.7, ls="--")
            ax.legend(loc="best", fontsize=7.5)
        for ax in axes[:-1]:
            ax.tick_params(labelbottom=False)
        axes[-1].set_xlabel("time t [s]")
        figstyle.title(axes[0], "Position error per axis" if all(f"{s}_ref" in result for s in "xyz") else
               "Position error per axis (positions where no reference is logged)")
        if len(changes):
            notes.append(f"Dashed lines: the mission's {len(changes)} leg changes.")
        return figstyle.finish(fig, describe(getattr(result, "scenario", None)), notes,
                       grid=[[[(ax, 1.0) for ax in axes]]])


def _save(fig: Figure, path: Path) -> None:
    with figstyle.style():
        fig.savefig(path, dpi=fig.dpi, format="png", pil_kwargs={"compress_level": 3})


def mission_figures(result, waypoints, outdir) -> list[Path]:
    """Write ``trajectory_3d.png``, ``top_view.png`` and ``position_error.png`` into ``outdir``
    (created); returns the paths. ``waypoints``: [[x, y, z, yaw_deg], ...] or None.

    Parameters
    ----------
    result : qmadrc.result.Result
        The run.
    waypoints : sequence or None
        The mission's waypoints (None: from the run, if it knows them).
    outdir : str or os.PathLike
        The folder.

    Returns
    -------
    list of pathlib.Path
    """
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, make in (("trajectory_3d.png", lambda: fig_trajectory_3d(result, waypoints)),
                       ("top_view.png", lambda: fig_top_view(result, waypoints)),
                       ("position_error.png", lambda: fig_position_error(result))):
        fig = make()
        p = out / name
        _save(fig, p)
        paths.append(p)
        del fig
    return paths
