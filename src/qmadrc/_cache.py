"""Keep numba's on-disk cache consistent across the whole package.

numba invalidates a cached kernel only when its own source file changes, not when a kernel it
calls (in another module) changes: after editing ``plant.py`` the cached ``batch`` kernel would
still run the old plant. So the cache is tagged with a hash of every module's source, and
dropped as a whole when that hash changes.

The check runs once per process, at the first use of a kernel (packing a vehicle, the
standalone ADRC block, offline metrics), not at import: importing the package touches no
file. It only ever removes this package's own numba cache files.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

_PKG = Path(__file__).resolve().parent


def _source_hash() -> str:
    h = hashlib.sha256()
    for p in sorted(_PKG.rglob("*.py")):
        h.update(p.relative_to(_PKG).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()


_checked = False


def _cache_dirs() -> list[Path]:
    dirs = [d for d in _PKG.rglob("__pycache__") if d.is_dir()]
    env = os.environ.get("NUMBA_CACHE_DIR")
    if env:
        dirs += [p for p in Path(env).rglob("*") if p.is_dir() and "qmadrc" in p.as_posix()]
    return dirs


def ensure_fresh_cache() -> None:
    """Delete the package's cached kernels if any module changed since they were written (the
    check runs once per process)."""
    global _checked
    if not _checked:
        _checked = True
        refresh()


def refresh() -> None:
    """The check itself: compare the source hash with the stamp, drop the cache if they differ."""
    try:
        digest = _source_hash()
        stamp = _PKG / "__pycache__" / "qmadrc-kernels.sha256"
        if stamp.is_file() and stamp.read_text() == digest:
            return
        for d in _cache_dirs():
            for f in list(d.glob("*.nbi")) + list(d.glob("*.nbc")):
                f.unlink(missing_ok=True)
        stamp.parent.mkdir(exist_ok=True)
        stamp.write_text(digest)
    except OSError:
        # A read-only install: numba then caches elsewhere or not at all; nothing to keep in step.
        pass


def njit_variant(name: str, **options):
    """``numba.njit(cache=True, **options)`` for one of the variants a factory builds of a
    function, under a qualified name of its own (``name``, one per variant).

    numba names a compiled function by its qualified name and a per-process counter, not by
    its closure's constants: two variants compiled in two processes can get the same symbol,
    and a process that then loads both from the cache runs one body for both (numba issue
    #10486; a plain run's loop served a batch with everything, online metrics included).

    Parameters
    ----------
    name : str
        The variant's own qualified name (its cache entry's key); unique per variant.
    **options
        Further ``numba.njit`` options (``error_model``, ``fastmath``, ...).

    Returns
    -------
    callable
        A decorator: the Python function in, its numba dispatcher out.
    """
    from numba import njit

    def wrap(fn):
        fn.__qualname__ = name
        fn.__name__ = name
        return njit(cache=True, **options)(fn)

    return wrap
