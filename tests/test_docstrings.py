"""The public API's docstrings: present, numpydoc, every parameter documented.

In the manner of python-control's ``control/tests/docstrings_test.py``: walk every module of the
package, take each public function, class and method *defined* there (re-exports are checked
where they are defined), and parse its docstring with numpydoc's own parser
(``numpydoc.docscrape``). A callable with parameters must have a ``Parameters`` (or ``Other
Parameters``) section naming each of them as ``name : type`` (``*args`` and ``**kwargs`` by
those names), and must not document a parameter it does not have. A callable without parameters
needs only a docstring. A class's constructor parameters are documented in the class docstring
or in ``__init__``'s. The test lists every offender at once, so one run says all that is left.
"""

from __future__ import annotations

import dataclasses
import enum
import importlib
import inspect
import pkgutil
import warnings

import pytest
from numpydoc.docscrape import NumpyDocString

import qmadrc

# Empty by design: every module of the package is checked (a module is documented, not excluded).
EXCLUDE = {}

# Not an API: importing it runs the program (``python -m qmadrc``).
NOT_IMPORTED = {"qmadrc.__main__"}


def _excluded(module_name):
    return any(module_name == name or module_name.startswith(name + ".") for name in EXCLUDE)


def _modules():
    names = [qmadrc.__name__]
    names += [info.name for info in pkgutil.walk_packages(qmadrc.__path__, qmadrc.__name__ + ".")]
    return sorted(n for n in names if n not in NOT_IMPORTED)


def _unwrap(obj):
    """The Python function behind a numba dispatcher (its docstring and signature live there)."""
    return getattr(obj, "py_func", obj)


def _own_init(cls):
    """The class's constructor if qmadrc defines it (a class's own or a generated one), else None.

    A constructor inherited from outside the package (``Exception``, ``Enum``, ``object``) is
    not qmadrc's API to document.
    """
    if issubclass(cls, enum.Enum):
        return None
    for klass in cls.__mro__:
        for name in ("__init__", "__new__"):
            if name in vars(klass):
                if not klass.__module__.startswith(qmadrc.__name__ + "."):
                    return None
                return getattr(cls, name)
    return None


def _public(module):
    """(qualified name, object, kind) of each public callable defined in ``module``."""
    for name, obj in sorted(vars(module).items()):
        if name.startswith("_"):
            continue
        target = _unwrap(obj)
        if not (inspect.isfunction(target) or inspect.isclass(target)):
            continue
        if getattr(target, "__module__", None) != module.__name__:
            continue  # a re-export: checked where it is defined
        if inspect.isclass(target):
            yield name, target, "class"
            # A dataclass field's default (``dump: Callable = lambda v: v``) is a value, documented
            # with the field in the class's Parameters, not a method.
            dataclass_fields = {f.name for f in dataclasses.fields(target)} if dataclasses.is_dataclass(target) else set()
            for attr, member in sorted(vars(target).items()):
                if attr.startswith("_") or attr in dataclass_fields:
                    continue
                if isinstance(member, (staticmethod, classmethod)):
                    member = member.__func__
                if isinstance(member, property):
                    yield f"{name}.{attr}", member, "property"
                elif inspect.isfunction(_unwrap(member)):
                    yield f"{name}.{attr}", _unwrap(member), "method"
        else:
            yield name, target, "function"


def _parameters(fn, *, bound):
    """The names a caller passes, as the docstring must list them (``*args``, ``**kwargs``)."""
    try:
        signature = inspect.signature(fn)
    except (TypeError, ValueError):
        return []
    names = []
    for i, p in enumerate(signature.parameters.values()):
        if bound and i == 0 and p.name in ("self", "cls", "_cls"):
            continue
        if p.kind is p.VAR_POSITIONAL:
            names.append("*" + p.name)
        elif p.kind is p.VAR_KEYWORD:
            names.append("**" + p.name)
        else:
            names.append(p.name)
    return names


def _documented(doc):
    """{name: type} of a numpydoc docstring's Parameters and Other Parameters entries."""
    parsed = NumpyDocString(doc)
    out = {}
    for entry in list(parsed["Parameters"]) + list(parsed["Other Parameters"]):
        # "x, y : float" documents both x and y (numpydoc's convention for alike parameters).
        for name in entry.name.split(","):
            out[name.strip()] = entry.type.strip()
    return out


def _problems(doc, params):
    """What is wrong with ``doc`` as the documentation of ``params`` (empty list: nothing)."""
    if not doc or not doc.strip():
        return ["no docstring"]
    if not params:
        return []
    try:
        documented = _documented(doc)
    except Exception as exc:  # numpydoc raises on a malformed docstring (a repeated section...)
        return [f"numpydoc cannot parse it ({exc})"]
    problems = []
    missing = [p for p in params if p not in documented]
    if missing:
        problems.append("parameters not documented: " + ", ".join(missing))
    extra = [p for p in documented if p not in params]
    if extra:
        problems.append("documents parameters it does not have: " + ", ".join(extra))
    untyped = [p for p in params if p in documented and not documented[p]
               and not p.startswith("*")]
    if untyped:
        problems.append("parameters without a type (`name : type`): " + ", ".join(untyped))
    return problems


def _offenders(module):
    """'module.name: problem' for each public callable of ``module`` whose docstring is wanting."""
    out = []
    for qualname, obj, kind in _public(module):
        where = f"{module.__name__}.{qualname}"
        if kind == "class":
            init = _own_init(obj)
            params = _parameters(init, bound=True) if init is not None else []
            if init is not None and inspect.isfunction(init) and init.__name__ == "__new__":
                params = params[1:] if params[:1] == ["cls"] else params
            docs = [obj.__doc__, getattr(init, "__doc__", None) if init is not None else None]
            # The constructor's parameters go in the class docstring or in __init__'s.
            if not obj.__doc__ or not obj.__doc__.strip():
                problems = ["no docstring"]
            elif not params:
                problems = []
            else:
                tries = [_problems(d, params) for d in docs if d and d.strip()]
                problems = min(tries, key=len) if tries else ["no docstring"]
        elif kind == "property":
            problems = _problems(obj.__doc__, [])
        else:
            # A method may inherit its documentation from the method it overrides.
            doc = inspect.getdoc(obj) if kind == "method" else obj.__doc__
            problems = _problems(doc, _parameters(obj, bound=kind == "method"))
        out += [f"{where}: {p}" for p in problems]
    return out


def _checked_modules():
    return [name for name in _modules() if not _excluded(name)]


def test_exclusions_name_real_modules():
    """Every EXCLUDE entry is a module that exists, so a renamed module cannot hide in it."""
    modules = set(_modules())
    assert sorted(name for name in EXCLUDE if name not in modules) == []
    assert all(reason == "pending: being rewritten (issue 27)" for reason in EXCLUDE.values())


def test_public_api_is_documented():
    """Every public function, class and method of every checked module: numpydoc, complete."""
    offenders = []
    covered = 0
    unimportable = []
    for name in _checked_modules():
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as e:
            # An extra that is not installed (qmadrc.web.app needs starlette): said, not hidden.
            if (e.name or "").split(".")[0] == qmadrc.__name__:
                raise
            unimportable.append(f"{name} (needs {e.name})")
            continue
        covered += sum(1 for _ in _public(module))
        offenders += _offenders(module)
    if unimportable:
        warnings.warn("docstrings not checked, an optional dependency is missing: " + ", ".join(unimportable))
    assert covered > 0
    assert offenders == [], f"{len(offenders)} docstring problems:\n" + "\n".join(offenders)


# --- the checker itself can fail ---------------------------------------------------------------

def _planted(a, b, *args, c=1, **kwargs):
    """Do nothing.

    Parameters
    ----------
    a : int
        One.
    b, c : float
        Two and three.
    *args
        More.
    **kwargs
        Even more.
    """


@pytest.mark.parametrize("doc, expected", [
    (_planted.__doc__, []),
    (None, ["no docstring"]),
    ("Do nothing.", ["parameters not documented: a, b, *args, c, **kwargs"]),
    (_planted.__doc__.replace("    b, c : float\n", "    b : float\n"),
     ["parameters not documented: c"]),
    (_planted.__doc__.replace("    a : int\n", "    a : int\n        x\n    d : int\n"),
     ["documents parameters it does not have: d"]),
    (_planted.__doc__.replace("    a : int\n", "    a\n"),
     ["parameters without a type (`name : type`): a"]),
])
def test_checker_finds_each_kind_of_problem(doc, expected):
    """The checker flags a missing docstring, an undocumented, an extra and an untyped parameter."""
    assert _problems(doc, _parameters(_planted, bound=False)) == expected


@dataclasses.dataclass
class _PlantedDataclass:
    """A dataclass whose field defaults to a function.

    Parameters
    ----------
    convert : callable
        A value, not a method.
    """

    convert: object = lambda v: v

    def method(self, x):
        return x


def test_checker_takes_a_dataclass_fields_function_default_for_a_value_not_a_method():
    """A field's function default is not listed as a method; a real method still is."""
    members = [qualname for qualname, _, kind in _public(_planted_module()) if kind == "method"]
    assert members == ["PlantedDataclass.method"]


def _planted_module():
    import types

    module = types.ModuleType(__name__)
    module.PlantedDataclass = _PlantedDataclass  # a public name, as the checker takes
    return module


def test_checker_accepts_a_one_line_docstring_without_parameters():
    """A function with no parameters needs a docstring and nothing more."""
    assert _problems("Return nothing.", []) == []
