"""Compile a plain run's callees in a second process while the first compiles the kernel.

On a cold cache the first run waits for numba to compile the closed-loop kernel, one function
after the other on one core. ``python -m qmadrc._precompile`` compiles the kernel's callees
into the on-disk cache, in the reverse of the order the kernel's compilation reaches them, so
that the two processes meet in the middle: the kernel then loads each callee that is already
on disk instead of compiling it. The signatures are the plain variant's
(``engine.features_for``); a test checks that the kernel finds every one of them on disk, so
a stale entry is caught. The CLI starts it (:func:`start`) when the cache was empty; nothing
here changes a result.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from numba import types as T

_A1, _A2, _A3 = T.float64[::1], T.float64[:, ::1], T.float64[:, :, ::1]
_I1, _U1 = T.int64[::1], T.uint64[::1]
_F, _I = T.float64, T.int64
_CTL = (_A1, _A2, _A2, _A1, _A1, _A1, _A1, _A1, _A1, _F, _A1)  # a kind's command arguments
_AFTER = (_A1, _A2, _A1, _A1, _A1, _A1, _A1, _A1, _A1, _F)


def callees() -> list:
    """(dispatcher, signature) of the plain kernel's direct callees, the last it needs first
    (each compiles its own callees into the cache as it goes), after the offline metrics that
    ``simulate`` computes once the run is done."""
    from . import engine, metrics, plant
    from .adrc import eso_correct, eso_predict
    from .controllers import _dispatch

    return [
        (metrics._series_metrics, (_A1,) + (_A2,) * 7),  # the offline metrics, after the run
        (engine.diverged, (_A1, _A1)),
        (plant.rk4_step_no_arm, (_F, _A1, _A1, _A1, _F, _A1)),
        (eso_predict, (_A2, _A3, _A3, _I, _F, _F)),
        (_dispatch.log, (_I, _A2, _A1)),
        (_dispatch.after, (_I,) + _AFTER),
        (plant.mix, (_A1, _A1, _A1, _A1)),
        (_dispatch.command, (_I,) + _CTL),
        (eso_correct, (_A2, _A3, _I, _F)),
        (engine.reference, (_I, _F, _A2, _A2, _I1, _I1)),
        (engine.noise_draws, (_A1, _U1, _A1)),
        (engine.bhat, (_I, _A1, _A1, _A1)),
    ]


def needed() -> bool:
    """Whether the cache lacks the kernel's callees (a first run after an install or an update,
    or an empty ``NUMBA_CACHE_DIR``); call after ``_cache.ensure_fresh_cache``."""
    from . import engine

    try:
        return not any(Path(engine.bhat.stats.cache_path).glob("engine.bhat-*.nbi"))
    except (AttributeError, OSError, TypeError):
        return False


def start():
    """Start the compiling process (None where it cannot help: a single core)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    if cores < 2:
        return None
    try:
        return subprocess.Popen([sys.executable, "-m", "qmadrc._precompile"], stdin=subprocess.DEVNULL,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:
        return None


def stop(proc) -> None:
    """End it once the kernel runs: whatever it has not compiled yet, the kernel did."""
    if proc is not None and proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()


def main() -> None:
    from ._cache import ensure_fresh_cache

    ensure_fresh_cache()  # a no-op after the CLI's own check; first, when run by hand
    for fn, sig in callees():
        fn.compile(sig)


if __name__ == "__main__":
    main()
