"""Controllers, one module per kind behind one contract (:mod:`.base`, numbered 1-10).

Built-in kinds (``controller.kind``): ``adrc`` (the paper's), ``pd`` and ``pid`` (baselines
on measured states), ``off`` (constant inputs). A kind of your own is a module that follows the
contract: :func:`register` it from Python, or name its file in a scenario (``[controller]
plugin = "my_controller.py"``, read by :func:`load_plugin`). ``examples/controllers/my_pd.py``
is a template to copy. A kind in this package is its module plus one line in :data:`BUILTIN`
(and its branch in :mod:`._dispatch`).
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import sys
from pathlib import Path

from . import adrc, off, pd, pid
from .base import COMMON_KEYS, GAIN_KEYS, NEXTRA
from ...blocks.channels import ARM_COLUMNS, LOG_COLUMNS, MEASURED_COLUMNS, MISSION_COLUMNS
from ...errors import ScenarioError
from ...config.fields import Key

BUILTIN = (off, pd, adrc, pid)
# Every registered kind by name, and its code (engine.KINDS is this dict): register() adds to both.
REGISTRY = {m.NAME: m for m in BUILTIN}
KINDS = {name: m.CODE for name, m in REGISTRY.items()}
STUDIES = frozenset({"tuning", "analysis"})
FIRST_PLUGIN_CODE = 100
# Names a kind's KEYS may not take: the scenario layer's own and the common keys.
RESERVED_KEYS = frozenset({"kind", "model", "plugin"} | {k.name for k in COMMON_KEYS})
_PLUGINS: dict = {}  # resolved path -> module loaded by load_plugin
# Compiled functions and their arguments (the contract's items 5-7).
_SIGNATURES = {"command": ("C", "XC", "xh", "ym", "r", "dr", "ib", "Pn", "Tc", "U"),
               "after": ("C", "XC", "ym", "r", "dr", "U", "Ua", "b", "Tc"),
               "log": ("XC", "out")}



def builtin(name: str) -> bool:
    """Whether kind ``name`` is one of the package's own (:data:`BUILTIN`), whose loop is compiled
    once and cached on disk; a plug-in's is compiled in each process (:func:`qmadrc.engine.kernel`).

    Parameters
    ----------
    name : str
        A ``controller.kind``.

    Returns
    -------
    bool
        False for a plug-in and for a name no kind has.
    """
    return REGISTRY.get(name) in BUILTIN


def name_of(kind) -> str:
    """A kind's name from its name or its CODE.

    Parameters
    ----------
    kind : str or int
        The kind's name (returned as it is, unchecked) or its ``CODE`` (a batch keeps codes).

    Returns
    -------
    str

    Raises
    ------
    KeyError
        If no registered kind has that code.
    """
    if isinstance(kind, str):
        return kind
    for name, code in KINDS.items():
        if code == int(kind):
            return name
    raise KeyError(f"no controller kind has code {kind}")


def keys() -> list:
    """Every built-in kind's [controller] keys: the common ones, then each kind's own (a key
    shared by several kinds once). A scenario reads only its kind's: :func:`kind_keys`.

    Returns
    -------
    list of qmadrc.fields.Key
    """
    out, seen = [], set()
    for k in COMMON_KEYS + [k for m in BUILTIN for k in m.KEYS]:
        if k.name not in seen:
            seen.add(k.name)
            out.append(k)
    return out


def kind_keys(kind: str) -> list:
    """The [controller] keys of a scenario of ``kind``: the common ones, then the kind's own.

    Parameters
    ----------
    kind : str
        A registered ``controller.kind``.

    Returns
    -------
    list of qmadrc.fields.Key
    """
    return COMMON_KEYS + list(get(kind).KEYS)


def owners(key: str) -> list:
    """The registered kinds that have their own key named ``key``.

    Parameters
    ----------
    key : str
        A ``[controller]`` key name (``"ki"``).

    Returns
    -------
    list of str
        Their names, in registration order (empty for a key no kind has).
    """
    return [name for name, m in REGISTRY.items() if any(k.name == key for k in m.KEYS)]


def get(kind: str):
    """The module of a registered kind.

    Parameters
    ----------
    kind : str
        A ``controller.kind``.

    Returns
    -------
    module

    Raises
    ------
    ScenarioError
        If no kind of that name is registered (the message lists those that are).
    """
    try:
        return REGISTRY[kind]
    except (KeyError, TypeError):
        raise ScenarioError(f"controller.kind = {kind!r}: must be one of {list(REGISTRY)} (a kind of your own: "
                            f"[controller] plugin = \"file.py\", or qmadrc.controllers.register)") from None


def columns(kind) -> tuple:
    """The extra logged columns of a kind.

    Parameters
    ----------
    kind : str or int
        Its name, or its code (a batch keeps codes).

    Returns
    -------
    tuple of str
    """
    return tuple(REGISTRY[name_of(kind)].COLUMNS)


def closed_loop(kind: str) -> bool:
    """Whether the kind flies its references (every kind but ``off``; contract item 10).

    Parameters
    ----------
    kind : str
        A registered ``controller.kind``.

    Returns
    -------
    bool
    """
    return bool(getattr(get(kind), "CLOSED_LOOP", True))


def is_plugin(kind: str) -> bool:
    """Whether the kind was registered by :func:`register` (not one of :data:`BUILTIN`).

    Parameters
    ----------
    kind : str
        A registered ``controller.kind``.

    Returns
    -------
    bool
    """
    return get(kind) not in BUILTIN


def require(kind: str, study: str, what: str) -> None:
    """Refuse a study the kind does not support (contract item 9), naming both.

    Parameters
    ----------
    kind : str
        The ``controller.kind`` of the scenario.
    study : str
        One of :data:`STUDIES`.
    what : str
        The study as the message names it ("tuning", "the frequency analysis").

    Raises
    ------
    ScenarioError
        If ``study`` is not in the kind's ``SUPPORTS``.
    """
    sup = get(kind).SUPPORTS
    if study not in sup:
        able = [n for n, m in REGISTRY.items() if study in m.SUPPORTS]
        raise ScenarioError(f"{what} does not support controller.kind = {kind!r} (it supports "
                            f"{sorted(sup) or 'no study'}); the kinds it supports: {able}")


def _is_njit(f) -> bool:
    from numba.core.registry import CPUDispatcher

    return isinstance(f, CPUDispatcher)


def _check(module) -> None:
    """Refuse a module that does not follow the contract of :mod:`.base`, naming what is wrong."""
    where = getattr(module, "__file__", None) or getattr(module, "__name__", repr(module))
    bad = lambda msg: ScenarioError(f"controller plug-in {where}: {msg}")  # noqa: E731
    missing = [a for a in ("NAME", "KEYS", "pack", "command", "describe", "gains", "SUPPORTS")
               if not hasattr(module, a)]
    if missing:
        raise bad(f"misses {', '.join(missing)} (the contract of qmadrc.controllers.base: NAME, KEYS, pack, "
                  f"command, describe, gains, SUPPORTS; optional after, COLUMNS with log)")
    name = module.NAME
    if not isinstance(name, str) or not name.isidentifier():
        raise bad(f"NAME = {name!r}: must be a str, a Python identifier (it is the controller.kind)")
    if name in REGISTRY and REGISTRY[name] is not module:
        other = REGISTRY[name]
        what = "a built-in kind" if other in BUILTIN else f"the plug-in {getattr(other, '__file__', other.__name__)}"
        raise bad(f"NAME = {name!r} is already {what}; give yours another NAME")
    for f in ("pack", "describe", "gains"):
        if not callable(getattr(module, f)):
            raise bad(f"{f} must be a function")
    for f, args in _SIGNATURES.items():
        fn = getattr(module, f, None)
        if fn is None:
            continue
        if not _is_njit(fn):
            raise bad(f"{f} must be compiled with numba.njit (the loop calls it compiled), got {fn!r}")
        got = tuple(inspect.signature(fn.py_func).parameters)
        if len(got) != len(args):
            raise bad(f"{f}{tuple(got)} takes {len(got)} arguments; the contract's is {f}({', '.join(args)})")
    keys_ = module.KEYS
    if not isinstance(keys_, (list, tuple)) or not all(isinstance(k, Key) for k in keys_):
        raise bad("KEYS must be a list of qmadrc.fields.Key")
    clash = [k.name for k in keys_ if k.name in RESERVED_KEYS]
    if clash:
        raise bad(f"KEYS has {clash}: common to every kind (or the scenario's own), not a kind's to declare")
    names = [k.name for k in keys_]
    if len(set(names)) != len(names):
        raise bad(f"KEYS names a key twice: {sorted({n for n in names if names.count(n) > 1})}")
    cols = getattr(module, "COLUMNS", ())
    if not isinstance(cols, (list, tuple)) or not all(isinstance(c, str) and c for c in cols):
        raise bad(f"COLUMNS must be a tuple of column names, got {cols!r}")
    if len(cols) > NEXTRA:
        raise bad(f"COLUMNS has {len(cols)} names; a kind logs at most NEXTRA = {NEXTRA}")
    taken = [c for c in cols if c in LOG_COLUMNS + ARM_COLUMNS + MISSION_COLUMNS + MEASURED_COLUMNS]
    if taken or len(set(cols)) != len(cols):
        raise bad(f"COLUMNS {list(cols)}: names must be new and distinct, {taken or 'a repeated one'} is taken")
    if cols and getattr(module, "log", None) is None:
        raise bad("has COLUMNS but no log(XC, out) to write them")
    sup = module.SUPPORTS
    if not isinstance(sup, (set, frozenset)) or not sup <= STUDIES:
        raise bad(f"SUPPORTS = {sup!r}: must be a frozenset of {sorted(STUDIES)}")
    if "tuning" in sup and not {k.name for k in GAIN_KEYS} <= set(names):
        raise bad("SUPPORTS tuning, which tunes kp and kd: KEYS must include base.GAIN_KEYS")
    if "analysis" in sup and not callable(getattr(module, "law", None)):
        raise bad("SUPPORTS analysis, which needs law(config, channel) (contract item 9)")


def register(module):
    """Register a controller kind of your own, so that ``controller.kind = module.NAME`` selects it.

    The module follows the contract of :mod:`qmadrc.controllers.base` (items 1-10);
    ``examples/controllers/my_pd.py`` is a complete one to copy. Registering the same module
    again does nothing.

    Parameters
    ----------
    module : module
        The kind: ``NAME``, ``KEYS``, ``pack``, ``command`` (njit), ``describe``, ``gains``,
        ``SUPPORTS``, optionally ``after`` and ``COLUMNS`` with ``log`` (njit).

    Returns
    -------
    module
        The same module, with ``CODE`` set to its kind number (unique, from 100 up).

    Raises
    ------
    ScenarioError
        If the module does not follow the contract (a missing attribute, a function not compiled
        with ``numba.njit`` or with the wrong arguments, a ``NAME`` already taken by a built-in or
        another plug-in, a key common to every kind in ``KEYS``, more than ``NEXTRA`` columns),
        naming what is wrong.
    """
    name = getattr(module, "NAME", None)
    if module in BUILTIN or (isinstance(name, str) and REGISTRY.get(name) is module):
        return module
    _check(module)
    module.CODE = max([FIRST_PLUGIN_CODE - 1] + list(KINDS.values())) + 1
    if not hasattr(module, "COLUMNS"):
        module.COLUMNS = ()
    REGISTRY[module.NAME] = module
    KINDS[module.NAME] = module.CODE
    return module


def load_plugin(path, key: str = "controller.plugin", given: str | None = None):
    """Import a controller kind from a Python file and :func:`register` it.

    Parameters
    ----------
    path : str or os.PathLike
        The file (``my_controller.py``); a relative path is taken from the current directory.
    key : str, optional
        The scenario key that named it, for the errors.
    given : str, optional
        The path as the scenario wrote it (relative to its file), for the errors, which then
        show both.

    Returns
    -------
    module
        The registered module; loading the same file (by its resolved path) again returns the
        module loaded the first time.

    Raises
    ------
    ScenarioError
        If the file does not exist, fails to import (the error it raised is quoted) or does not
        follow the contract, naming ``key``.
    """
    shown = f"{key} = {str(path)!r}" if given is None or given == str(path) else f"{key} = {given!r} ({path})"
    return _load(path, shown)


def _load(path, label: str):
    p = Path(path).expanduser()
    try:
        p = p.resolve(strict=True)
    except (OSError, RuntimeError):
        raise ScenarioError(f"{label}: no such file") from None
    if not p.is_file():
        raise ScenarioError(f"{label}: not a file")
    if p not in _PLUGINS:  # a module registered from Python, imported from this file
        for m in REGISTRY.values():
            f = getattr(m, "__file__", None)
            if m not in BUILTIN and f and Path(f).resolve() == p:
                _PLUGINS[p] = m
    if p in _PLUGINS:
        return register(_PLUGINS[p])
    # One module name per resolved path: two plug-ins with one file name do not replace each other.
    name = f"qmadrc_plugin_{p.stem}_{hashlib.sha1(str(p).encode()).hexdigest()[:10]}"
    spec = importlib.util.spec_from_file_location(name, p)
    if spec is None or spec.loader is None:
        raise ScenarioError(f"{label}: not a Python file")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # numba's cache and pickling find the module by its name
    try:
        spec.loader.exec_module(module)
        register(module)
    except ScenarioError as e:
        sys.modules.pop(name, None)
        raise ScenarioError(f"{label}: {e}") from None
    except Exception as e:  # noqa: BLE001 - the user's file: whatever it raises is reported
        sys.modules.pop(name, None)
        raise ScenarioError(f"{label}: the file fails to import: {type(e).__name__}: {e}") from None
    _PLUGINS[p] = module
    return module


__all__ = ["BUILTIN", "REGISTRY", "KINDS", "STUDIES", "builtin", "name_of", "register", "load_plugin", "get", "keys", "kind_keys",
           "owners", "columns", "closed_loop", "is_plugin", "require"]
