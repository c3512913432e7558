"""``qmadrc animate`` and ``qmadrc compare``: tools that read run directories (what
``qmadrc simulate ... --out DIR`` writes) and never run a simulation.

``register(sub)`` adds both subcommands to the CLI's argparse subparsers (``cli.build_parser``
calls it). Each command's ``func`` returns an exit code; a bad input raises
:class:`~qmadrc.errors.ScenarioError` naming the argument, which ``cli.main`` turns into exit 2
with nothing written. ``compare`` writes its folder whole or not at all (``_output.staged``);
``animate`` writes its file under a temporary name and renames it into place at the end.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from .._output import check_out, staged
from ..errors import ScenarioError

__all__ = ["register", "cmd_animate", "cmd_compare"]


def _say(msg: str) -> None:  # as cli._say (not imported: cli imports this module)
    print(msg, file=sys.stderr, flush=True)


class _FrameProgress:
    """Animation progress on stderr: a line every 2 s at most, and one at the end."""

    def __init__(self, every: float = 2.0):
        self.t0 = self.last = time.perf_counter()
        self.every = every

    def __call__(self, done: int, total: int) -> None:
        now = time.perf_counter()
        if done < total and now - self.last < self.every:
            return
        self.last = now
        left = (now - self.t0) * (total - done) / max(done, 1)
        tail = f", about {left:.0f} s left" if done < total else f", {now - self.t0:.1f} s"
        _say(f"  ... frame {done} of {total} ({100.0 * done / total:.0f} %){tail}")


def _animation_out(out: str | None, force: bool) -> Path:
    from ..figures.animate import FORMATS

    if not out or not out.strip():
        raise ScenarioError("--out is empty: give the animation's file name (.gif or .mp4)")
    p = Path(out).expanduser()
    if p.suffix.lower() not in FORMATS:
        raise ScenarioError(f"--out {out!r}: the file name must end in .gif (Pillow) or .mp4 (ffmpeg)")
    if p.is_dir():
        raise ScenarioError(f"--out {out!r} is a folder: give a file name ending in {p.suffix or '.gif'}")
    if p.exists() and not force:
        raise ScenarioError(f"--out {out!r} exists; pass --force to replace it")
    return p


def cmd_animate(args) -> int:
    """``qmadrc animate``: animate a run directory's logged flight into a GIF or an MP4 file.

    The file is written under a temporary name and renamed into place at the end; the folders
    made for it are removed again if it fails. Progress goes to stderr.

    Parameters
    ----------
    args : argparse.Namespace
        Reads ``run_dir`` (a folder ``qmadrc simulate`` wrote), ``out`` (the file, ending in
        ``.gif`` or ``.mp4``; its missing folders are made), ``force`` (replace it), ``fps``
        (float, frames per second) and ``speed`` (float, seconds of the run per second of
        animation).

    Returns
    -------
    int
        0.

    Raises
    ------
    qmadrc.errors.ScenarioError
        Bad input (``--out``, ``--fps``, ``--speed``, the run directory, an ``.mp4`` without
        ffmpeg); nothing is written;
        :func:`qmadrc.cli.main` returns 2.
    KeyboardInterrupt
        Ctrl-C (SIGTERM: its subclass ``Terminated``); :func:`qmadrc.cli.main` returns 130
        (143).
    """
    from ..figures import animate as anim
    from ..figures.compare import load_run

    out = _animation_out(args.out, args.force)
    anim.check_options(args.fps, args.speed, out.suffix.lower(), "--fps", "--speed", f"--out {args.out!r}")
    result, _ = load_run(args.run_dir)
    t = result.t
    duration = float(t[-1] - t[0])
    n = anim.frame_count(duration, args.fps, args.speed)
    _say(f"animating {args.run_dir} ({duration:.3g} s of log at x{args.speed:g}: {n} frames at {args.fps:g} fps) ...")
    created = []
    parent = out.absolute().parent
    while not parent.exists():
        created.append(parent)
        parent = parent.parent
    try:
        for d in reversed(created):
            d.mkdir()
        t0 = time.perf_counter()
        anim.animate(result, out, fps=args.fps, speed=args.speed, progress=_FrameProgress())
    except BaseException:
        for d in created:  # innermost first; only the folders made here, and only if empty
            try:
                d.rmdir()
            except OSError:
                break
        raise
    _say(f"wrote {args.out} ({n} frames, {out.stat().st_size / 1024:.0f} kB, {time.perf_counter() - t0:.1f} s)")
    return 0


def cmd_compare(args) -> int:
    """``qmadrc compare``: overlay run directories' signals and tabulate their metrics.

    ``--out`` gets ``metrics.md``, ``metrics.json`` and ``figures/``, whole or not at all; an
    IAE table per run goes to stdout.

    Parameters
    ----------
    args : argparse.Namespace
        Reads ``run_dirs`` (list of str: folders ``qmadrc simulate`` wrote), ``labels`` (str
        ``"A,B,..."``, one distinct label per run, or None: the folders' names, made unique),
        ``out`` (not one of the runs) and ``force``.

    Returns
    -------
    int
        0.

    Raises
    ------
    qmadrc.errors.ScenarioError
        Bad input (a run directory, ``--labels``, ``--out``); nothing is written;
        :func:`qmadrc.cli.main` returns 2.
    """
    from ..figures.compare import check_out_not_a_run, load_runs, write_comparison

    labels = None if args.labels is None else args.labels.split(",")
    runs = load_runs(args.run_dirs, labels)
    check_out_not_a_run(args.out, args.run_dirs)
    check_out(args.out, args.force)
    _say(f"comparing {len(runs)} runs: {', '.join(r.label for r in runs)} ...")
    with staged(args.out, args.force) as tmp:
        paths = write_comparison(runs, tmp)
    figs = sum(1 for p in paths if p.suffix == ".png")
    _say(f"wrote {args.out}/metrics.md, metrics.json, figures/ ({figs} figures)")
    _print_summary(runs)
    return 0


def _print_summary(runs) -> None:
    from ..blocks.channels import BY_NAME

    def f(v, k):
        return "-" if v is None else f"{v * k:.4g}"

    chans = [c for c in ("roll", "pitch", "yaw", "altitude")]
    w = max(8, *(len(r.label) for r in runs))
    print(f"{'run':<{w}} {'controller':<10} " + " ".join(f"{'IAE ' + c:>13}" for c in chans))
    for r in runs:
        ch = r.metrics.get("channels", {})
        print(f"{r.label:<{w}} {r.controller:<10} " + " ".join(
            f"{f((ch.get(c) or {}).get('iae'), BY_NAME[c].display_scale):>13}" for c in chans))
    print("(IAE in deg s for angles, m s for altitude; every metric in metrics.md and metrics.json)")


def register(sub) -> None:
    """Add ``animate`` and ``compare`` to the CLI's subparsers action ``sub`` (once).

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The CLI's subparsers, what ``parser.add_subparsers()`` returns (as in
        :func:`qmadrc.cli.build_parser`).
    """
    if "animate" in sub.choices:
        return
    a = sub.add_parser("animate", help="animate a run: the vehicle and its arm along the logged path (GIF or MP4)",
                       description="Animate a run directory written by 'qmadrc simulate ... --out DIR'. GIF through "
                                   "Pillow; MP4 through ffmpeg (when installed).")
    a.add_argument("run_dir", metavar="RUN_DIR", help="a run directory (qmadrc simulate ... --out RUN_DIR)")
    a.add_argument("--out", required=True, metavar="FILE", help="the animation: FILE.gif or FILE.mp4")
    a.add_argument("--fps", type=float, default=20.0, help="frames per second of the animation (default 20)")
    a.add_argument("--speed", type=float, default=1.0,
                   help="seconds of the run per second of animation (default 1: real time)")
    a.add_argument("--force", action="store_true", help="replace --out if it exists")
    a.set_defaults(func=cmd_animate)

    c = sub.add_parser("compare", help="overlay runs and tabulate their metrics (markdown and JSON)",
                       description="Compare run directories written by 'qmadrc simulate ... --out DIR': figures with "
                                   "the same signals overlaid, metrics.md and metrics.json.")
    c.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="run directories")
    c.add_argument("--out", required=True, metavar="DIR", help="output folder (written whole or not at all)")
    c.add_argument("--labels", metavar="A,B,...", help="one label per run, comma-separated "
                                                       "(default: the folders' names)")
    c.add_argument("--force", action="store_true", help="replace --out even if it holds files qmadrc did not write")
    c.set_defaults(func=cmd_compare)
