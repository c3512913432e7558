"""Compile a run's callees in a second process while the first compiles the kernel.

On a cold cache the first run waits for numba to compile the closed-loop kernel, one function
after the other on one core. ``python -m qmadrc._precompile`` compiles the kernel's callees
into the on-disk cache, in the reverse of the order the kernel's compilation reaches them, so
that the two processes meet in the middle: the kernel then loads each callee that is already
on disk instead of compiling it. The CLI starts it (:func:`start`) when the cache lacks them:
forked from the CLI's process where that is safe (one thread, numba's workers not started), so
that it shares the imports and numba's registries, else a new interpreter that imports the
package while the CLI reads its scenario. It compiles the callees of the variant the run needs
once told (:func:`tell`: a plain run's or ``engine.closed_loop``'s). The
signatures are explicit; a test checks that the kernel finds every one of them on disk, so a
stale entry is caught. Nothing here changes a result.
"""

from __future__ import annotations

import contextlib
import gc
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

from numba import types as T

from .._machine import cores

_A1, _A2, _A3 = T.float64[::1], T.float64[:, ::1], T.float64[:, :, ::1]
_I1, _U1 = T.int64[::1], T.uint64[::1]
_F, _I = T.float64, T.int64
_CTL = (_A1, _A2, _A2, _A1, _A1, _A1, _A1, _A1, _A1, _F, _A1)  # a kind's command arguments
_AFTER = (_A1, _A2, _A1, _A1, _A1, _A1, _A1, _A1, _A1, _F)


VARIANTS = ("plain", "kinds", "all", "tune")


def variant_of(features) -> str:
    """The name :func:`callees` knows a kernel variant by (``engine.features_for``'s answer)."""
    from ..sim import engine

    return "all" if features == engine.ALL else "kinds" if features.kinds else "plain"


def callees(variant: str = "plain") -> list:
    """(dispatcher, signature) of a kernel variant's direct callees, the last it needs first
    (each compiles its own callees into the cache as it goes): "plain", a plain run of the
    paper's kinds (``engine.features_for``); "kinds", a plain run of another kind; "all",
    ``engine.closed_loop``'s; "tune", the tuner kernel's on the plain loop
    (``tuning.PLAIN_LOOP``). For a plain run, then the offline metrics that ``simulate``
    computes once the run is done."""
    from ..sim import engine, metrics
    from ..model import faults, plant, rigid, wind
    from ..studies import requirements
    from ..control.adrc import eso_correct, eso_predict
    from ..control.kinds import _dispatch, adrc, off
    from ..control import position

    shared_late = [
        (_dispatch.log, (_I, _A2, _A1)),
        (_dispatch.after, (_I,) + _AFTER),
    ]
    shared_early = [
        (plant.mix, (_A1, _A1, _A1, _A1)),
        (_dispatch.command, (_I,) + _CTL),
    ]
    shared_first = [
        (eso_correct, (_A2, _A3, _I, _F)),
        (engine.reference, (_I, _F, _A2, _A2, _I1, _I1)),
        (engine.noise_draws, (_A1, _U1, _A1)),
        (engine.bhat, (_I, _A1, _A1, _A1)),
    ]
    step = (_F, _A1, _A1, _A1, _F, _A1)
    acc = [(metrics.acc_finish, (_A2, _I, _A1)),
           (metrics.acc_update, (_A2, _I, _I) + (_F,) * 7),
           (metrics.acc_start, (_A2, _I, _F, _F, _F, _F))]
    if variant in ("plain", "kinds", "tune"):
        control = ([(plant.mix, (_A1, _A1, _A1, _A1)), (off.command, _CTL), (adrc.command, _CTL)]
                   if variant != "kinds" else shared_late + shared_early)
        loop = ([(engine.diverged, (_A1, _A1)),
                 (plant.rk4_step_no_arm, step),
                 (eso_predict, (_A2, _A3, _A3, _I, _F, _F))]
                + control + shared_first)
        if variant == "tune":
            # The requirements first: the tuner kernel reads them after the loop, whose callees
            # (the online metrics', then a plain run's) the kernel's compile reaches in turn.
            return ([(requirements.tracking_integrals, (_A1, _A2, _I, _I1, _A2, _A1)),
                     (requirements.constraint_distances, (_A1, _A2, _I, _A2, _A1))]
                    + acc + loop)
        # The offline metrics last: needed only after the run, they compile while the kernel's
        # own compile (a second or more, after its callees) still runs in the other process.
        return loop + [(metrics.series_metrics, (_A1,) + (_A2,) * 7)]
    acc_finish, acc_update, acc_start = acc
    return ([acc_finish,
             (engine.diverged, (_A1, _A1)),
             acc_update,
             (rigid.to_euler, (_A1, _A1)),
             (plant.rk4_step, step),
             (rigid.step, step),
             (eso_predict, (_A2, _A3, _A3, _I, _F, _F))]
            + shared_late
            + [(faults.rotor_inputs, (_F, _A1, _A1, _A1))]
            + shared_early
            + [(position.command, (_A1, _A2, _A3, _A3, _A1) + (_F,) * 6 + (_A1,)),
               (wind.turbulence_advance, (_A1, _A2, _A1)),
               (wind.turbulence_output, (_A1, _A2, _A1)),
               (wind.gust_velocity, (_F, _A1, _A1)),
               (faults.sensors, (_F, _A1, _A1, _A1, _A2)),
               acc_start]
            + shared_first
            + [(plant.derive_inertial, (_A1,)),
               (plant.arm_update, (_F, _A1)),
               (position.load_observer, (_A1, _A3, _A3)),
               (rigid.from_euler, (_A1, _A1)),
               (wind.turbulence_start, (_A1, _A2, _A1)),
               (engine._gauss, (_U1,))])


def needed() -> bool:
    """Whether the cache lacks the kernel's callees (a first run after an install or an update,
    or an empty ``NUMBA_CACHE_DIR``); call after ``_cache.ensure_fresh_cache``."""
    from ..sim import engine

    try:
        return not any(Path(engine.bhat.stats.cache_path).glob("engine.bhat-*.nbi"))
    except (AttributeError, OSError, TypeError):
        return False


class _Forked:
    """The compiling process forked from this one: it shares this process's imports and numba's
    registries instead of loading its own (about 1 s of CPU on a machine busy compiling)."""

    def __init__(self, pid: int, w: int):
        self.pid, self._w = pid, w

    def tell(self, variant: str) -> None:
        if self._w is not None:
            with contextlib.suppress(OSError):
                os.write(self._w, variant.encode() + b"\n")
            os.close(self._w)
            self._w = None

    def stop(self) -> None:
        if self._w is not None:
            os.close(self._w)
            self._w = None
        if self.pid is None:
            return
        with contextlib.suppress(ProcessLookupError, ChildProcessError):  # (ended, or reaped already)
            if os.waitpid(self.pid, os.WNOHANG) == (0, 0):
                os.kill(self.pid, signal.SIGTERM)
                os.waitpid(self.pid, 0)
        self.pid = None


def _forkable() -> bool:
    # Forking is safe while this process runs one thread and numba has started no worker threads
    # (the CLI's state when it starts; a test or a notebook calling it may have more).
    if not (sys.platform.startswith("linux") and hasattr(os, "fork")) or threading.active_count() != 1:
        return False
    try:
        from numba.np.ufunc import parallel
    except ImportError:  # pragma: no cover - an internal of numba's moved: spawn instead
        return False
    return not getattr(parallel, "_is_initialized", True)


def _refresh() -> None:
    try:  # numba loads its typing and lowering registries on a first compile (0.5 s)
        from numba.core.registry import cpu_target

        cpu_target.typing_context.refresh()
        cpu_target.target_context.refresh()
    except Exception:  # noqa: BLE001 - an internal of numba's; the first compile would load them anyway
        pass


def _fork():
    _refresh()  # loaded once, for both processes: this one needs them for its own compile anyway
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: compile the variant's callees, then exit without running this process's exit code
        code = 1
        try:
            os.close(w)
            gc.freeze()  # the inherited heap stays shared: no collection writes to it
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C: this process's parent stops it
            null = os.open(os.devnull, os.O_RDWR)
            for fd in (0, 1, 2):
                os.dup2(null, fd)
            with os.fdopen(r, "rb") as f:
                variant = f.readline().decode().strip()
            for fn, sig in callees(variant) if variant in VARIANTS else ():
                fn.compile(sig)
            code = 0
        finally:
            os._exit(code)
    os.close(r)
    return _Forked(pid, w)


def start():
    """Start the compiling process (None where it cannot help: a single core): forked from this
    one where that is safe, else a new interpreter that imports the package meanwhile. It
    waits for :func:`tell` to name the variant."""
    if cores() < 2:
        return None
    if _forkable():
        with contextlib.suppress(OSError):
            return _fork()
    try:
        return subprocess.Popen([sys.executable, "-m", "qmadrc.app._precompile"], stdin=subprocess.PIPE,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, text=True)
    except OSError:
        return None


def tell(proc, variant: str) -> None:
    """Name the variant the run needs (one of :data:`VARIANTS`)."""
    if isinstance(proc, _Forked):
        proc.tell(variant)
    elif proc is not None and proc.poll() is None and not proc.stdin.closed:  # told once
        try:
            proc.stdin.write(variant + "\n")
            proc.stdin.close()
        except (OSError, ValueError):
            pass


def stop(proc) -> None:
    """End it once the kernel runs: whatever it has not compiled yet, the kernel did."""
    if proc is None:
        return
    if isinstance(proc, _Forked):
        proc.stop()
        return
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    if proc.stdin is not None and not proc.stdin.closed:
        try:
            proc.stdin.close()
        except OSError:
            pass


def main(variant: str | None = None) -> None:
    from .._cache import ensure_fresh_cache

    todo = {v: callees(v) for v in VARIANTS}  # imports what compiling needs, while the CLI loads its scenario
    ensure_fresh_cache()  # a no-op after the CLI's own check; first, when run by hand
    _refresh()  # now, while waiting
    if variant is None:
        variant = sys.stdin.readline().strip()
    for fn, sig in todo.get(variant, ()):
        fn.compile(sig)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)
