"""An animation of a logged run: the vehicle (cross frame, rotor discs, the front rotor in red)
and its arm moving along the flight path, with the path flown so far as a trail. The rigid
plant's arm is drawn as its chain of links (hub, joints, tip; :func:`chain_frames`), the paper
plant's as a straight arm below the hub.

matplotlib's :class:`~matplotlib.animation.FuncAnimation` on a Figure with an Agg canvas (no
pyplot, no global backend). GIF through Pillow (a matplotlib dependency) by default, MP4
through ffmpeg when the file name ends in ``.mp4`` and ffmpeg is on the PATH. Frames are
taken from the log at ``fps`` frames per second of the animation, ``speed`` seconds of the run
per second of it: frame k shows the last logged sample at or before ``t0 + k * speed / fps``,
so there are ``floor(duration * fps / speed) + 1`` frames (:func:`frame_count`; each one
carries its number, so no two are alike and a GIF encoder merges none). The drawing
conventions are :mod:`qmadrc.plots_mission`'s (docs/tools.md).
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg

from ..errors import ScenarioError
from . import figstyle
from .plots_mission import (ARM_COLOR, FRAME_COLOR, FRONT_COLOR, PATH_COLOR, REF_COLOR, WAYPOINT_COLOR, has_xy_ref,
                            span_limits, box_3d, d1_of, geometry_of, path_index, rotation, vehicle_points,
                            vehicle_scale, waypoints_of)

__all__ = ["animate", "chain_frames", "frame_count", "frame_times", "FORMATS"]

FORMATS = (".gif", ".mp4")
FIGSIZE = (6.4, 4.8)  # inches
DPI = 80  # 512 x 384 pixels: even sizes, as H.264 needs
MAX_FPS = 60.0


def frame_count(duration: float, fps: float, speed: float) -> int:
    """Frames of an animation of a ``duration`` s log: ``floor(duration * fps / speed) + 1``.

    Parameters
    ----------
    duration : float
        The log's length, s of run time.
    fps : float
        Frames per second of the animation.
    speed : float
        Run seconds per second of animation (2: twice as fast as real time).

    Returns
    -------
    int
    """
    return math.floor(float(duration) * fps / speed + 1e-9) + 1


def frame_times(t0: float, t1: float, fps: float, speed: float) -> np.ndarray:
    """The run times the frames show: ``t0 + k * speed / fps``, up to ``t1``.

    Parameters
    ----------
    t0 : float
        First time, s.
    t1 : float
        Last time, s.
    fps : float
        Frames per second of the animation.
    speed : float
        Run seconds per second of animation.

    Returns
    -------
    numpy.ndarray
        Times, s.
    """
    return t0 + np.arange(frame_count(t1 - t0, fps, speed)) * (speed / fps)


def check_options(fps, speed, suffix, name_fps="fps", name_speed="speed", name_out="out_path") -> None:
    """Refuse an animation's options before anything is drawn, each by the name the caller gave it.

    Parameters
    ----------
    fps, speed : float
        Frames per second (at most :data:`MAX_FPS`) and the replay speed (at most 1000).
    suffix : str
        The output file's suffix, ``".gif"`` or ``".mp4"`` (which needs ffmpeg).
    name_fps, name_speed, name_out : str
        How the messages name the three (the CLI's ``--fps``, ``--speed``, ``--out``).

    Raises
    ------
    ScenarioError
        Naming the option and what is allowed.
    """
    for key, v, hi in ((name_fps, fps, MAX_FPS), (name_speed, speed, 1000.0)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not 0 < v <= hi:
            raise ScenarioError(f"{key} = {v!r} is not allowed: must be a number in (0, {hi:g}]")
    if suffix not in FORMATS:
        raise ScenarioError(f"{name_out}: the file name must end in .gif (Pillow) or .mp4 (ffmpeg), got "
                            f"{suffix or 'no suffix'!r}")
    if suffix == ".mp4" and ffmpeg() is None:
        raise ScenarioError(f"{name_out}: an .mp4 needs ffmpeg, which is not on the PATH "
                            f"({matplotlib.rcParams['animation.ffmpeg_path']!r} not found); install it, or write a "
                            f".gif instead (through Pillow)")


def ffmpeg() -> str | None:
    """The ffmpeg executable matplotlib would use, or None."""
    return shutil.which(matplotlib.rcParams["animation.ffmpeg_path"])


def _writer(suffix, fps):
    from matplotlib.animation import FFMpegWriter, PillowWriter
    from PIL import Image

    if suffix == ".mp4":
        return FFMpegWriter(fps=fps, codec="h264", extra_args=["-pix_fmt", "yuv420p"],
                            metadata={"comment": "qmadrc animate"})

    class _GifWriter(PillowWriter):
        """Each frame reduced to its own 256-colour palette by Pillow's fast octree when grabbed
        (2-3 ms a frame) instead of the median cut the GIF encoder would run at the end (five to
        ten times slower); the drawings have few colours, so nothing visible is lost."""

        def grab_frame(self, **savefig_kwargs):
            super().grab_frame(**savefig_kwargs)
            self._frames[-1] = self._frames[-1].convert("RGB").quantize(256, method=Image.Quantize.FASTOCTREE)

    return _GifWriter(fps=fps)


class _Canvas(FigureCanvasAgg):
    """Agg without the redraw FuncAnimation asks for after each frame: the writer's grab draws
    the frame anyway (this halves the drawing time)."""

    def draw_idle(self, *args, **kwargs):
        pass


def chain_frames(result, times) -> np.ndarray | None:
    """The arm's chain in body axes at ``times``: (len(times), n + 2, 3), m from the hub, or None.

    The hub, the joints of links 1..n and the tip (:func:`qmadrc.multibody.points`), for a run
    whose scenario (``result.scenario``) flies the rigid plant's multibody: ``[[arm.link]]``, or
    the ``[arm]`` keys as one prismatic link. None without a scenario or a chain (the drawing is
    then the paper's straight arm below the hub, from the logged d1).

    Parameters
    ----------
    result : qmadrc.result.Result
        The run.
    times : array_like
        s.

    Returns
    -------
    numpy.ndarray or None
    """
    import warnings

    from ..blocks import _layout as L
    from ..model import multibody

    sc = getattr(result, "scenario", None)
    if sc is None or getattr(sc.plant, "model", None) != "rigid_body":
        return None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the run itself has said what has no effect
            P = sc.compile(log_every=0).P
    except ScenarioError:
        return None
    if len(P) <= L.SIZE or P[L.CH_ON] == 0.0:
        return None
    return np.stack([multibody.points(P, float(ti)) for ti in np.asarray(times, float)])


def _build(result, fps, speed):
    """The figure, the animation, the frame count and the update function (frame i -> artists)."""
    from matplotlib.animation import FuncAnimation

    t = np.asarray(result.t, float)
    if len(t) == 0:
        raise ScenarioError("the run's log is empty: nothing to animate")
    x, y, z = result["x"], result["y"], result["z"]
    ft = frame_times(float(t[0]), float(t[-1]), fps, speed)
    k = np.clip(np.searchsorted(t, ft + 1e-9 * max(1.0, abs(t[-1])), side="right") - 1, 0, len(t) - 1)
    l, r = geometry_of(result)
    tp = path_index(len(t))
    wp = waypoints_of(result)
    parts = [np.stack([x[tp], y[tp], z[tp]], axis=1)]
    if wp is not None:
        parts.append(wp[:, :3])
    allp = np.concatenate(parts)
    lo, hi = np.nanmin(allp, axis=0), np.nanmax(allp, axis=0)
    scale = vehicle_scale(float(np.max(hi - lo)), l)
    pts = vehicle_points(x[k], y[k], z[k], result["phi"][k], result["theta"][k], result["psi"][k],
                         d1_of(result)[k], l, r, scale)
    body = chain_frames(result, t[k])
    if body is not None:
        # The links as a polyline from the hub through the joints to the tip, dots at the joints.
        Rk = rotation(result["phi"][k], result["theta"][k], result["psi"][k])
        world = np.stack([x[k], y[k], z[k]], axis=1)[:, None, :] + scale * np.einsum("nij,nkj->nki", Rk, body)
        pts["arm"] = world
        pts["arm_com"] = world[:, 1:-1]
    vp = np.concatenate([p.reshape(-1, 3) for p in pts.values()])
    lo, hi = np.minimum(lo, np.nanmin(vp, axis=0)), np.maximum(hi, np.nanmax(vp, axis=0))
    lo[2] = min(0.0, lo[2])
    lim = span_limits(lo, hi, 2.0 * (l + r) * scale)
    held = result["payload"][k] > 0 if "payload" in result else np.zeros(len(k), bool)
    cut = np.searchsorted(t[tp], t[k], side="right")

    fig = figstyle.figure(FIGSIZE, DPI)
    _Canvas(fig)
    ax = fig.add_subplot(projection="3d")
    fig.subplots_adjust(left=0.0, right=1.0, top=0.93, bottom=0.02)
    box_3d(ax, lim, 4)
    if has_xy_ref(result) and "z_ref" in result:
        ax.plot(result["x_ref"][tp], result["y_ref"][tp], result["z_ref"][tp], color=REF_COLOR, ls=":", lw=1.0,
                alpha=0.6)
    if wp is not None:
        ax.plot(wp[:, 0], wp[:, 1], wp[:, 2], "D", color=WAYPOINT_COLOR, ms=5, mfc="none", mew=1.3)
    trail, = ax.plot([], [], [], color=PATH_COLOR, lw=1.4)
    ground, = ax.plot([], [], [], color="0.6", lw=0.8, ls=":")
    frame, = ax.plot([], [], [], color=FRAME_COLOR, lw=1.8)
    rotors, = ax.plot([], [], [], color=FRAME_COLOR, lw=1.0)
    front, = ax.plot([], [], [], color=FRONT_COLOR, lw=1.3)
    arm, = ax.plot([], [], [], color=ARM_COLOR, lw=2.6, label="arm")
    com, = ax.plot([], [], [], "o", color=ARM_COLOR, ms=4, label="arm points")  # its CoM, or a chain's joints
    load, = ax.plot([], [], [], "s", color="C4", ms=6, label="payload")
    sc = getattr(result, "scenario", None)
    name = f"'{sc.name}'" if sc is not None else "run"
    head = f"{name}, x{speed:g} speed" + (f", vehicle drawn x{scale:g} its size" if scale > 1 else "")
    fig.text(0.01, 0.985, head, fontsize=9, va="top")
    clock = fig.text(0.99, 0.985, "", fontsize=9, va="top", ha="right", family="monospace")
    zg = lim[2, 0]
    n = len(k)
    w = len(str(n))

    def update(i):
        c = cut[i]
        j = k[i]
        trail.set_data_3d(np.append(x[tp[:c]], x[j]), np.append(y[tp[:c]], y[j]), np.append(z[tp[:c]], z[j]))
        ground.set_data_3d([x[j], x[j]], [y[j], y[j]], [zg, z[j]])
        for art, key in ((frame, "frame"), (rotors, "rotors"), (front, "front"), (arm, "arm"), (com, "arm_com")):
            p = pts[key][i]
            art.set_data_3d(p[:, 0], p[:, 1], p[:, 2])
        tip = pts["arm"][i, -1]
        load.set_data_3d([tip[0]] if held[i] else [], [tip[1]] if held[i] else [], [tip[2]] if held[i] else [])
        clock.set_text(f"t = {t[j]:7.2f} s   frame {i + 1:{w}d}/{n}")
        return ()

    anim = FuncAnimation(fig, update, frames=n, blit=False, repeat=False, cache_frame_data=False)
    return fig, anim, n, update


def animate(result, out_path, fps=20, speed=1.0, progress=None) -> Path:
    """Write an animation of ``result`` (a :class:`qmadrc.result.Result`; its ``scenario``, when
    set, gives the vehicle's geometry, the caption's name and the mission's waypoints) to
    ``out_path`` (.gif or .mp4). ``progress(done, total)`` is called after each frame.

    The file is written under a temporary name beside ``out_path`` and renamed into place at the
    end, so a failure or an interruption leaves nothing (and any earlier file untouched).
    Returns the path. Refusals (:class:`~qmadrc.errors.ScenarioError`): ``fps`` or ``speed``
    not positive, another suffix, .mp4 without ffmpeg.

    Parameters
    ----------
    result : qmadrc.result.Result
        The run (positions, attitude; ``d1`` if logged).
    out_path : str or os.PathLike
        The file, ending in ``.gif`` (Pillow) or ``.mp4`` (ffmpeg).
    fps : float, default 20
        Frames per second, in (0, MAX_FPS].
    speed : float, default 1.0
        Run seconds per second of animation, in (0, 1000].
    progress : callable or None, default None
        ``progress(done, total)`` after each frame.

    Returns
    -------
    pathlib.Path
    """
    out = Path(out_path)
    suffix = out.suffix.lower()
    check_options(fps, speed, suffix)
    with figstyle.style():
        _, anim, _, _ = _build(result, float(fps), float(speed))
        writer = _writer(suffix, fps)
        fd, tmp = tempfile.mkstemp(prefix=f".{out.stem}.qmadrc-tmp-", suffix=suffix, dir=out.parent or ".")
        os.close(fd)
        try:
            cb = None if progress is None else (lambda i, total: progress(i + 1, total))
            anim.save(tmp, writer=writer, dpi=DPI, progress_callback=cb)
            os.chmod(tmp, 0o666 & ~_umask())
            os.replace(tmp, out)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    return out


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask
