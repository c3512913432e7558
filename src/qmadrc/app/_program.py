"""The ``qmadrc`` program (the console script and ``python -m qmadrc``): its process's
garbage-collection policy, then the command line.

Starting, the program allocates objects that live as long as it does: modules, numba's type and
implementation registries (about 110,000 tracked containers at the end of a warm ``simulate``).
Under Python's default first-generation threshold (700) the collector ran 266 times over them
in such a command, two of the runs full, 85-100 ms of about 0.8 s, and freed 1,885 objects in
all. So the program raises that threshold for its life. Objects freed by reference counting
(nearly all) are freed as before; only cyclic garbage waits for a collection, and a collection
comes once the live containers have grown by ``THRESHOLD``. A long-lived process whose start-up
is over (``qmadrc serve``) calls :func:`settle`.

Only the program's entry sets this: importing or calling the library leaves the collector alone;
``QMADRC_SPEEDUPS=0`` (:mod:`qmadrc.speedups`) leaves it alone in the program too.
"""

from __future__ import annotations

from ._gcpolicy import THRESHOLD, raise_threshold, settle

__all__ = ["main", "settle", "THRESHOLD"]


def main() -> int:
    """Run the command line under the program's collection policy; its exit code."""
    if _policy():
        raise_threshold()
    from .cli import console  # (after the policy: this import is most of the start-up)

    return console()


def _policy() -> bool:
    """Whether the program's collection policy is on (the start-up tricks' switch; a bad value
    of it leaves the defaults, and the command line reports it)."""
    from .. import speedups
    from ..errors import ParameterError

    try:
        return speedups.enabled()
    except ParameterError:
        return False
