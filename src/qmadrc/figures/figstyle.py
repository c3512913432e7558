"""The style every figure of the package shares: its size, fonts and grid, a figure with an Agg
canvas (never pyplot), decimated curves, axes placed from their measured labels and a caption.

The paper's figures (:mod:`qmadrc.plots`) and every other family (``plots_arm``,
``plots_mission``, ``plots_analysis``, ``landing``, ``compare``, ``animate``,
``campaign.plots``) draw with these, so that they look alike; none of them needs another
family's module for it.
"""

from __future__ import annotations

import contextlib
import textwrap

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = ["FIGSIZE", "FIGSIZE_2", "DPI", "MAX_POINTS", "STYLE", "style", "figure", "axes", "decimate", "plot",
           "title", "add_caption", "finish", "arrange", "warm_up"]

FIGSIZE = (7.0, 4.0)  # inches, single figures with one panel
FIGSIZE_2 = (7.0, 4.8)  # single figures with a main panel and a difference panel below it
DPI = 120  # the figures are built at the dpi they are saved at

# Longest curve drawn: longer series are min/max decimated to about this many points, two per
# pixel column of the axes (so the drawing looks the same as from every sample).
MAX_POINTS = 2000

STYLE = {
    "font.size": 10, "axes.titlesize": 11, "axes.labelsize": 10, "legend.fontsize": 8.5,
    "xtick.labelsize": 9, "ytick.labelsize": 9, "axes.grid": True, "grid.alpha": 0.35,
    "lines.linewidth": 1.4, "legend.framealpha": 0.85, "axes.formatter.useoffset": False,
}


@contextlib.contextmanager
def style():
    """The package's figure style (:data:`STYLE`) in force for the ``with`` block only: the
    user's matplotlib settings are left as they were."""
    with matplotlib.rc_context(STYLE):
        yield


def figure(figsize=FIGSIZE, dpi=DPI) -> Figure:
    """A new figure with an Agg canvas (no pyplot, no global backend).

    Parameters
    ----------
    figsize : (float, float)
        Width and height, inches.
    dpi : float
        The resolution it is saved at.

    Returns
    -------
    matplotlib.figure.Figure
    """
    # Built at the dpi it is saved at, so the text measured for the layout is measured once.
    fig = Figure(figsize=figsize, dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def axes(fig, sharex=None):
    """A new axes of ``fig`` (sharing x with ``sharex``, if given); :func:`arrange` places it.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    sharex : matplotlib.axes.Axes or None

    Returns
    -------
    matplotlib.axes.Axes
    """
    return fig.add_axes((0.1, 0.1, 0.8, 0.8), sharex=sharex)


def decimate(t, y, n: int = MAX_POINTS):
    """(t, y) reduced to about ``n`` points: the minimum and maximum of each bucket, in time order.

    Series of at most ``n`` points come back unchanged (the same arrays). Every spike survives,
    since each bucket keeps its extremes; the first and last samples are always kept.

    Parameters
    ----------
    t : array_like
        (m,) sample times, s, non-decreasing.
    y : array_like
        (m,) the samples; NaNs are ignored when picking a bucket's extremes.
    n : int, default MAX_POINTS
        About how many points to keep; below 4, nothing is reduced.

    Returns
    -------
    t, y : numpy.ndarray
        The kept samples, at most about ``n`` of them, in time order.
    """
    t = np.asarray(t)
    y = np.asarray(y, dtype=float)
    m = len(y)
    if m <= n or n < 4:
        return t, y
    k = -(-m // (n // 2))  # samples per bucket
    nb = -(-m // k)
    yy = np.concatenate([y, np.full(nb * k - m, np.nan)]).reshape(nb, k)
    fin = np.isfinite(yy)
    lo = np.where(fin, yy, np.inf).argmin(axis=1)
    hi = np.where(fin, yy, -np.inf).argmax(axis=1)
    base = np.arange(nb) * k
    idx = np.concatenate([[0], lo + base, hi + base, [m - 1]])
    idx = np.unique(idx[idx < m])
    return t[idx], y[idx]


def plot(ax, t, y, *args, npts=MAX_POINTS, **kw):
    """``ax.plot`` of ``(t, y)`` decimated to about ``npts`` points (:func:`decimate`).

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    t, y : array_like
        The curve.
    *args, **kw
        ``ax.plot``'s format and keywords.
    npts : int
        Points kept at most (about).

    Returns
    -------
    list of matplotlib.lines.Line2D
    """
    td, yd = decimate(t, y, npts)
    return ax.plot(td, yd, *args, **kw)


def title(ax, text: str, width: int = 75) -> None:
    """``text`` as the axes' title, wrapped at ``width`` characters.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    text : str
    width : int
        Characters per line.
    """
    # A fixed position (y = 1) skips matplotlib's per-draw search for overlapping tick labels;
    # nothing is drawn above these axes.
    ax.set_title("\n".join(textwrap.wrap(text, width)), y=1.0)


def add_caption(fig: Figure, caption: str, notes=()):
    """The caption and its notes at the foot of ``fig``, wrapped to its width, in small grey type.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    caption : str
    notes : sequence of str
        Further paragraphs, each on its own lines.

    Returns
    -------
    matplotlib.text.Text
        The caption's text (:func:`arrange` keeps the axes above it).
    """
    width_chars = int(fig.get_figwidth() * 18)  # ~7 pt text
    lines = []
    for part in (caption, *notes):
        lines += textwrap.wrap(part, width_chars) or [""]
    return fig.text(0.01, 0.008, "\n".join(lines), fontsize=7, color="0.3", ha="left", va="bottom")


def finish(fig: Figure, caption: str, notes=(), grid=None, suptitle=None, suptitle_size=14) -> Figure:
    """Caption at the bottom (wrapped); the axes of ``grid`` (see :func:`arrange`; default one
    cell per axes, stacked) placed above it.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    caption : str
    notes : sequence of str
        Further paragraphs of the caption.
    grid : list or None
        :func:`arrange`'s rows of cells; None: each visible axes in its own row.
    suptitle : str or None
        A title over the whole figure.
    suptitle_size : float
        Its font size, points.

    Returns
    -------
    matplotlib.figure.Figure
        ``fig``.
    """
    cap = add_caption(fig, caption, notes)
    if grid is None:
        grid = [[[(ax, 1.0)]] for ax in fig.axes if ax.get_visible()]
    if grid:
        arrange(fig, grid, cap, suptitle, suptitle_size)
    elif suptitle is not None:
        fig.suptitle(suptitle, fontsize=suptitle_size)
    return fig


_GAP = 0.03  # inches between stacked panels of one cell, beyond a tick label's height
_EDGE = 0.06  # inches kept clear at the figure's edges


def arrange(fig: Figure, grid, caption=None, suptitle=None, suptitle_size=14) -> None:
    """Place axes from the measured sizes of their tick labels, axis labels and titles.

    ``grid`` is a list of rows, each a list of cells, each a list of ``(axes, weight)`` stacked top
    to bottom (sharing x; the weights split the cell's height). A cell may be None (empty).
    Texts are measured with the figure's own renderer, whose cache the later draw reuses; the
    ticks are made here, inside the style context, at the count the draw will use.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    grid : list
        Rows of cells of ``(axes, weight)`` stacks, as above.
    caption : matplotlib.text.Text or None
        The caption (:func:`add_caption`), kept clear below the axes.
    suptitle : str or None
        A title over the whole figure.
    suptitle_size : float
        Its font size, points.
    """
    r = fig.canvas.get_renderer()
    dpi = fig.dpi
    W, H = fig.get_size_inches()
    rc = matplotlib.rcParams
    pt = 1.0 / 72.0

    def h(t):  # height of a text in inches
        return t.get_window_extent(r).height / dpi if t.get_visible() and t.get_text() else 0.0

    def w(t):
        return t.get_window_extent(r).width / dpi if t.get_visible() and t.get_text() else 0.0

    def left(ax):
        labs = ax.yaxis.get_majorticklabels()  # makes the ticks
        tw = max((w(t) for t in labs), default=0.0)
        need = tw + (rc["ytick.major.size"] + rc["ytick.major.pad"]) * pt if tw else 2 * pt
        lab = w(ax.yaxis.label)
        return need + (lab + ax.yaxis.labelpad * pt if lab else 0.0) + 3 * pt

    def bottom(ax):
        labs = ax.xaxis.get_majorticklabels()
        th = max((h(t) for t in labs), default=0.0)
        need = th + (rc["xtick.major.size"] + rc["xtick.major.pad"]) * pt if th else 2 * pt
        lab = h(ax.xaxis.label)
        return need + (lab + ax.xaxis.labelpad * pt if lab else 0.0) + 3 * pt

    def offset(ax):  # the y axis' offset/multiplier text above the axes, if any
        ax.yaxis.offsetText.set_text(ax.yaxis.get_major_formatter().get_offset())
        return h(ax.yaxis.offsetText) + 2 * pt if ax.yaxis.offsetText.get_text() else 0.0

    def top(ax):
        tt = h(ax.title)
        return max(tt + rc["axes.titlepad"] * pt if tt else 0.0, offset(ax), 0.5 * 9 * pt) + 2 * pt

    nrows, ncols = len(grid), max(len(row) for row in grid)
    cells = [[cell for cell in row] + [None] * (ncols - len(row)) for row in grid]
    L = [max([left(ax) for row in cells if row[c] for ax, _ in row[c]] or [0.1]) for c in range(ncols)]
    T = [max([top(cell[0][0]) for cell in row if cell] or [0.1]) for row in cells]
    B = [max([bottom(cell[-1][0]) for cell in row if cell] or [0.1]) for row in cells]
    # Between stacked panels: room for the upper one's lowest and the lower one's highest tick
    # label, half a label each, should both sit at the shared edge.
    gap = max([h(t) for row in cells for cell in row if cell for ax, _ in cell[1:]
               for t in ax.yaxis.get_majorticklabels()[:1]] or [0.0]) + _GAP
    gaps = [[sum(gap + offset(ax) for ax, _ in cell[1:]) if cell else 0.0 for cell in row] for row in cells]
    R = 0.16  # the last x tick label sticks out to the right
    cap_h = h(caption) + 0.08 if caption is not None else 0.0
    sup_h = 0.0
    if suptitle is not None:
        st = fig.suptitle(suptitle, fontsize=suptitle_size, y=1.0 - _EDGE / H, va="top")
        sup_h = h(st) + 0.08
    for c in range(ncols):  # one x for the y labels of a column
        col = [ax for row in cells if row[c] for ax, _ in row[c]]
        if len(col) > 1:
            fig.align_ylabels(col)
    cw = max((W - _EDGE - sum(L) - ncols * R) / ncols, 0.5)
    rh = max((H - _EDGE - cap_h - sup_h - sum(T) - sum(B)) / nrows, 0.5)
    x = _EDGE
    y_top = H - _EDGE - sup_h
    for i, row in enumerate(cells):
        y_top -= T[i]
        x = _EDGE
        for j, cell in enumerate(row):
            x += L[j]
            if cell:
                tot = sum(wt for _, wt in cell)
                body = max(rh - gaps[i][j], 0.3)
                y = y_top
                for k, (ax, wt) in enumerate(cell):
                    if k:
                        y -= gap + offset(ax)
                    hh = body * wt / tot
                    y -= hh
                    ax.set_position((x / W, y / H, cw / W, hh / H))
            x += cw + R
        y_top -= rh + B[i]


def warm_up() -> None:
    """Load the fonts and build the mathtext parser once, before forking, so that every worker
    inherits them instead of building its own (takes no argument, returns nothing)."""
    with style():
        fig = figure((1.0, 1.0), dpi=10)
        fig.text(0.5, 0.5, r"warm $\hat{\phi} - \phi$ [deg]")
        fig.canvas.draw()
