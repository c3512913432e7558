"""The paper's figures drawn by a process forked before the runs they show.

``qmadrc simulate`` forks it first thing: while this process simulates, it imports matplotlib
(a quarter of a second), gets its fonts ready and does the figures' work that needs no run
(:class:`qmadrc.plots.PreparedFigures`: every frame, and Fig. 2); handed the runs, it draws them with
:func:`qmadrc.plots.paper_figures` (which forks its own workers) while this process writes the
other files. This module imports neither matplotlib nor :mod:`qmadrc.plots`.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import select
import signal
import sys
import tempfile

__all__ = ["FigureProcess"]


class FigureProcess:
    """A process waiting to draw the paper's figures (Linux; elsewhere, or if forking fails,
    :meth:`wait` draws them in this process).

    ``prepare``: meanwhile do the figures' work that needs no run (Fig. 2 from ``scenario``),
    at the idle scheduling priority (Linux's SCHED_IDLE: only on a core nothing else wants)
    where this process may return from it. ``busy``: this process compiles the kernel on both
    cores meanwhile; without the idle priority the work is then left for later, since it would
    slow the compile by more than it saves.
    """

    def __init__(self, scenario=None, prepare: bool = True, busy: bool = False):
        self._pid = None
        self._go = None
        self._file = None
        self._job = None
        if not (hasattr(os, "fork") and sys.platform.startswith("linux")):
            return
        # The runs go through an unlinked file both processes hold: a pipe (64 kB) would
        # block this process until the other one, still importing, reads them.
        self._file = tempfile.TemporaryFile()
        r, w = os.pipe()
        try:
            pid = os.fork()
        except OSError:
            os.close(r)
            os.close(w)
            self._close()
            return
        if pid == 0:
            os.close(w)
            _serve(r, self._file, scenario, prepare, busy)  # does not return
        os.close(r)
        # Its own process group, so that stop() ends it and the workers it forks, all at once
        # (set on both sides of the fork: whichever runs first).
        with contextlib.suppress(OSError):
            os.setpgid(pid, pid)
        self._pid, self._go = pid, w

    def draw(self, result, bounce_result, outdir) -> None:
        """Hand over the runs (``plots.paper_figures``' arguments); returns at once."""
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


def _idle(on: bool) -> bool:
    """The calling thread to the idle scheduling priority (or back): whether it could."""
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE if on else os.SCHED_OTHER, os.sched_param(0))
    except (AttributeError, OSError):
        return False
    return True


def _can_idle() -> bool:
    """Whether this process may go to the idle priority and come back: coming back takes root,
    CAP_SYS_NICE or a RLIMIT_NICE that allows it. Tried on a thread of its own (a thread's
    policy is its own), which ends either way."""
    import threading

    ok = []
    probe = threading.Thread(target=lambda: ok.append(_idle(True) and _idle(False)))
    probe.start()
    probe.join()
    return bool(ok and ok[0])


def _serve(go: int, file, scenario=None, prepare: bool = True, busy: bool = False) -> None:
    """The forked process: get ready (with ``prepare``, the figures' work that needs no run,
    ``scenario``'s Fig. 2 included), wait for the runs, draw, exit (0: every figure written)."""
    code = 1
    try:
        with contextlib.suppress(OSError):
            os.setpgid(0, 0)
        # Ctrl-C reaches the parent only (another process group); the parent ends this one.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        import gc

        gc.freeze()  # what it inherited lives until it exits: no collection need scan it
        from ..figures import figstyle, plots  # matplotlib: only the figure process imports it

        figstyle.warm_up()
        idle = prepare and _can_idle() and _idle(True)
        prepared = plots.PreparedFigures(scenario) if prepare and (idle or not busy) else None
        while prepared is not None and not select.select([go], [], [], 0)[0] and prepared.step():
            pass
        if idle:  # the drawing itself at the usual priority (the runs arrived, or all is done)
            _idle(False)
        if os.read(go, 1):  # nothing (end of file): the parent stopped before the runs
            file.seek(0)
            result, bounce, outdir = pickle.load(file)
            plots.paper_figures(result, bounce, outdir, workers=None, prepared=prepared)
            code = 0
    finally:
        os._exit(code)
