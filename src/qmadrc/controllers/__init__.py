"""Controllers, one module per kind behind one small contract (:mod:`.base`).

Registered kinds (``controller.kind``): ``adrc`` (the paper's), ``pd`` and ``pid`` (baselines
on measured states), ``off`` (constant inputs). To add a kind: write its module (see
:mod:`.base` and :mod:`.pid` for a complete example), add it to :data:`REGISTRY` below and give
it its branch in :mod:`._dispatch`.
"""

from __future__ import annotations

from . import adrc, off, pd, pid
from .base import COMMON_KEYS

REGISTRY = {m.NAME: m for m in (off, pd, adrc, pid)}
KINDS = {name: m.CODE for name, m in REGISTRY.items()}
BUILTIN = frozenset(REGISTRY)  # the kinds of the package (their loop is compiled once and cached)


def builtin(name: str) -> bool:
    """Whether kind ``name`` is one of the package's own (not a user's plug-in)."""
    return name in BUILTIN


def name_of(kind) -> str:
    """A kind's name from its name or its CODE."""
    if isinstance(kind, str):
        return kind
    for name, m in REGISTRY.items():
        if m.CODE == int(kind):
            return name
    raise KeyError(f"no controller kind has code {kind}")


def keys() -> list:
    """Every [controller] key: the common ones, then each kind's own (a shared key once)."""
    out, seen = [], set()
    for k in COMMON_KEYS + [k for m in REGISTRY.values() for k in m.KEYS]:
        if k.name not in seen:
            seen.add(k.name)
            out.append(k)
    return out


def columns(kind: str) -> tuple:
    """The extra logged columns of a kind."""
    return REGISTRY[kind].COLUMNS


__all__ = ["REGISTRY", "KINDS", "BUILTIN", "builtin", "name_of", "keys", "columns"]
