"""``qmadrc serve``: a local web page for interactive tuning (the ``web`` extra).

:func:`qmadrc.web.app.create_app` builds the Starlette application; ``qmadrc serve`` runs it
with uvicorn on 127.0.0.1. See ``docs/web.md``. Importing this package imports nothing of the
web stack; :mod:`qmadrc.web.app` needs ``starlette``, ``qmadrc serve`` also ``uvicorn``. The page
draws with its own canvas plotter (``static/plot.js``).
"""

from __future__ import annotations

from pathlib import Path

STATIC = Path(__file__).resolve().parent / "static"


def missing_dependencies() -> list[str]:
    """The web extra's modules that are not installed (empty when ``qmadrc serve`` can run)."""
    import importlib.util

    return [m for m in ("starlette", "uvicorn") if importlib.util.find_spec(m) is None]


__all__ = ["STATIC", "missing_dependencies"]
