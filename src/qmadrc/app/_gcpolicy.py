"""The program's garbage-collection policy (why: :mod:`qmadrc._program`): ``_program.main``
raises the first-generation threshold, ``qmadrc serve`` settles it once started.

Its own module so that ``cli_web`` reaches :func:`settle` without importing ``_program``, which
imports the command line (an import cycle otherwise).
"""

from __future__ import annotations

import gc

THRESHOLD = 200_000
_default: tuple | None = None  # the thresholds raise_threshold() replaced, while its policy is in force


def raise_threshold() -> None:
    """Put the program's policy in force: the first-generation threshold becomes
    :data:`THRESHOLD` (the others are kept) until :func:`settle`."""
    global _default
    _default = gc.get_threshold()
    gc.set_threshold(THRESHOLD, *_default[1:])


def settle() -> None:
    """Start-up over: freeze what it made (never examined again) and bring back the default
    thresholds, so that later collections are short and frequent, as a server's latency wants.
    Does nothing outside the program's entry (a library call changes no process-wide state)."""
    global _default
    if _default is not None:
        gc.freeze()
        gc.set_threshold(*_default)
        _default = None
