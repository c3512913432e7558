"""The paper's figures drawn by a process forked before the runs they show.

``qmadrc simulate`` forks it first thing: while this process simulates, it imports matplotlib
(a quarter of a second) and gets its fonts ready; handed the runs, it draws them with
:func:`qmadrc.plots.paper_figures` (which forks its own workers) while this process writes the
other files. This module imports neither matplotlib nor :mod:`qmadrc.plots`. A start-up trick
(:mod:`qmadrc.speedups`): ``QMADRC_SPEEDUPS=0`` draws in the command's own process instead.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import signal
import tempfile

__all__ = ["FigureProcess"]


class FigureProcess:
    """A process waiting to draw the paper's figures, forked where :func:`qmadrc.speedups.fork`
    allows (elsewhere, switched off, or if forking fails, :meth:`wait` draws them in this
    process). Meanwhile it imports matplotlib and loads the fonts."""

    def __init__(self):
        self._pid = None
        self._go = None
        self._file = None
        self._job = None
        from .. import speedups

        if not (speedups.enabled() and speedups.fork_safe()):
            return
        # The runs go through an unlinked file both processes hold: a pipe (64 kB) would
        # block this process until the other one, still importing, reads them.
        self._file = tempfile.TemporaryFile()
        r, w = os.pipe()
        pid = speedups.fork()
        if pid is None:
            os.close(r)
            os.close(w)
            self._close()
            return
        if pid == 0:
            os.close(w)
            _serve(r, self._file)  # does not return
        os.close(r)
        # Its own process group, so that stop() ends it and the workers it forks, all at once
        # (set on both sides of the fork: whichever runs first).
        with contextlib.suppress(OSError):
            os.setpgid(pid, pid)
        self._pid, self._go = pid, w

    def draw(self, result, bounce_result, outdir) -> None:
        """Hand over the runs (``plots.paper_figures``' arguments); returns at once.

        Call once, then :meth:`wait`. A run that cannot be pickled (or no room for it in the
        temporary file) ends the process: :meth:`wait` then draws in this one.

        Parameters
        ----------
        result : qmadrc.result.Result
            The closed-loop run (Figs. 6-17 and the overview).
        bounce_result : qmadrc.result.Result or None
            The open-loop drop (Fig. 5), or None: no Fig. 5.
        outdir : str or path-like
            The folder the figures go into (:func:`qmadrc.plots.paper_figures` creates it).
        """
        self._job = (result, bounce_result, outdir)
        if self._pid is None:
            return
        try:
            pickle.dump(self._job, self._file, protocol=pickle.HIGHEST_PROTOCOL)
            self._file.flush()
        except Exception:  # a run that cannot be handed over (or no room for it): wait() draws here
            self.stop()
            return
        os.write(self._go, b"1")
        os.close(self._go)
        self._go = None

    def wait(self) -> None:
        """Wait until the figures are written; if the process failed, draw them here (raising
        if that fails too)."""
        ok = False
        if self._pid is not None:
            _, status = os.waitpid(self._pid, 0)
            self._pid = None
            ok = status == 0
        self._close()
        if not ok:
            from ..figures import plots

            plots.paper_figures(*self._job, workers=None)

    def stop(self) -> None:
        """End the process and its workers (if still running)."""
        if self._pid is not None:
            for kill in (os.killpg, os.kill):
                with contextlib.suppress(OSError):
                    kill(self._pid, signal.SIGKILL)
            with contextlib.suppress(ChildProcessError):
                os.waitpid(self._pid, 0)
            self._pid = None
        self._close()

    def _close(self) -> None:
        if self._go is not None:
            os.close(self._go)
            self._go = None
        if self._file is not None:
            self._file.close()
            self._file = None


def _serve(go: int, file) -> None:
    """The forked process: import matplotlib and get its fonts ready, wait for the runs, draw,
    exit (0: every figure written)."""
    code = 1
    try:
        with contextlib.suppress(OSError):
            os.setpgid(0, 0)
        # Ctrl-C reaches the parent only (another process group); the parent ends this one.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        import gc

        gc.freeze()  # what it inherited lives until it exits: no collection need scan it
        from ..figures import figstyle, plots

        figstyle.warm_up()
        if os.read(go, 1):  # nothing (end of file): the parent stopped before the runs
            file.seek(0)
            result, bounce, outdir = pickle.load(file)
            plots.paper_figures(result, bounce, outdir, workers=None)
            code = 0
    finally:
        os._exit(code)
