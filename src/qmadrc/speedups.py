"""The ``qmadrc`` program's start-up tricks, in one place, behind one switch.

``QMADRC_SPEEDUPS=0`` in the environment gives the plain path: no fork, no helper process, the
collector's defaults; ``QMADRC_SPEEDUPS=1`` (or unset) the tricks below. The results and the
files written are the same bytes either way (tests/test_program.py); only the waits differ
(docs/performance.md).

The tricks, each only in the ``qmadrc`` program (a library call gets none of them unless it
asks, as ``plots.paper_figures(workers=2)`` does):

* the collector's policy of the program's entry (:mod:`qmadrc._program`);
* the compiling process of a first run on a cold cache (:mod:`qmadrc._precompile`);
* the figure process of ``simulate`` and ``figures``, forked before the run, which imports
  matplotlib meanwhile and draws while this process writes the other files
  (:mod:`qmadrc._figproc`), and the processes ``plots.paper_figures`` draws in.

Every fork is made only where :func:`fork_safe` holds: the compiling and figure processes fork
through :func:`fork`, which otherwise returns None, and ``paper_figures`` checks it before it
starts its workers; where it does not hold, the caller does the work itself, in this process.
What each trick was measured to be worth, and the tricks measured and deleted: docs/performance.md.
"""

from __future__ import annotations

import os
import sys
import threading

__all__ = ["ENV", "enabled", "fork_safe", "fork"]

ENV = "QMADRC_SPEEDUPS"


def enabled() -> bool:
    """Whether the start-up tricks are on: :data:`ENV` unset, empty or "1" (the default), not "0".

    Returns
    -------
    bool
        False for ``QMADRC_SPEEDUPS=0``, True for 1, empty or unset.

    Raises
    ------
    qmadrc.errors.ParameterError
        For any other value (the command line reports it as bad input, exit code 2).
    """
    value = os.environ.get(ENV, "").strip()
    if value in ("", "1"):
        return True
    if value == "0":
        return False
    from .errors import ParameterError

    raise ParameterError(f"environment variable {ENV}", value, "0 (the plain path: no forks, no helper "
                         "processes) or 1 (the start-up tricks, the default)")


def fork_safe() -> bool:
    """Whether this process may fork: Linux (where ``fork`` is what the tricks are built on),
    one thread alive, and numba's threading layer not started.

    A fork copies only the calling thread: a lock another thread holds (the allocator's, the
    import system's, numba's thread pool's) stays locked in the child for ever. Python 3.14
    stopped forking by default on Linux for that reason; here a fork is made only where no
    other thread exists to hold one.

    Returns
    -------
    bool
        True where a fork is safe; False elsewhere (the caller takes the plain path).
    """
    if not (sys.platform.startswith("linux") and hasattr(os, "fork")) or threading.active_count() != 1:
        return False
    try:
        from numba.np.ufunc import parallel
    except ImportError:  # pragma: no cover - an internal of numba's moved: take no risk
        return False
    return not getattr(parallel, "_is_initialized", True)


def fork() -> int | None:
    """``os.fork()`` where the tricks are on and a fork is safe (:func:`fork_safe`), else None.

    Returns
    -------
    int or None
        As ``os.fork``: 0 in the child, the child's pid in the parent; None where no process
        was forked (switched off, unsafe, or the fork failed), for the caller's plain path.
    """
    if not (enabled() and fork_safe()):
        return None
    try:
        return os.fork()
    except OSError:
        return None
