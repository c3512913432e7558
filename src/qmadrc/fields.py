"""Scenario keys as a table: each key's default, its parser (TOML value -> Python value, with the
full dotted key and the allowed range in every refusal), its writer and its documentation.

A section of the scenario lists its :class:`Key` objects once; the TOML reader, the writer,
``scenario show`` and the dataclasses' own validation (Python construction validates exactly
like TOML) all walk that list. The helpers below are the only number/flag/choice validators
of the scenario layer.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, make_dataclass
from typing import Any, Callable

from .channels import NAMES as CHANNELS
from .errors import ParameterError, ScenarioError, show
from .params import check_number


def number(key, v, lo=-math.inf, hi=math.inf, lo_open=False, integer=False):
    """A number within range, or a ScenarioError naming ``key`` and the allowed range."""
    try:
        return check_number(key, v, lo, hi, lo_open, integer)
    except ParameterError as e:
        raise ScenarioError(str(e)) from None


_TOKEN = re.compile(r"([A-Za-z_]\w*)|\[(\d+)\]")


def key_tokens(key: str) -> list:
    """"fault[0].efficiency" -> ["fault", 0, "efficiency"]; refuses a malformed key."""
    if not isinstance(key, str) or not key:
        raise ScenarioError(f"a parameter key must be a dotted scenario key, got {show(key)}")
    out, pos = [], 0
    while pos < len(key):
        if key[pos] == "." and out and pos + 1 < len(key):
            pos += 1
        m = _TOKEN.match(key, pos)
        if not m:
            raise ScenarioError(f"{key!r} is not a dotted scenario key (e.g. vehicle.mass, "
                                f"disturbances.wind_beta[3], fault[0].efficiency)")
        out.append(m.group(1) if m.group(1) else int(m.group(2)))
        pos = m.end()
    if not isinstance(out[0], str):
        raise ScenarioError(f"{key!r} must start with a section name")
    return out


def required(key, v, what: str, **limits):
    """A number a table must give, within range; refused by name with ``what`` (its kind and
    unit) when it is missing."""
    if v is None:
        raise ScenarioError(f"{key} is required ({what})")
    return number(key, v, **limits)


def optional(parse):
    """The Python-side check of an optional key: None (its default) or what ``parse(key, v)``
    accepts. From TOML (and dicts read like it) a key that is given must have a value."""
    return lambda k, v, cur=None: None if v is None else parse(k, v)


def flag(key, v):
    if not isinstance(v, bool):
        raise ScenarioError(f"{key} must be true or false, got {show(v)}")
    return v


def numbers(key, v, n, lo=-math.inf, hi=math.inf, lo_open=False):
    """A number (repeated n times) or a list of n numbers."""
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return [number(key, v, lo, hi, lo_open)] * n
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise ScenarioError(f"{key} must be a number or a list of {n} numbers, got {show(v)}")
    return [number(f"{key}[{i}]", x, lo, hi, lo_open) for i, x in enumerate(v)]


def choice(key, v, allowed):
    if not isinstance(v, str) or v not in allowed:
        raise ScenarioError(f"{key} = {show(v)}: must be one of {list(allowed)}")
    return v


def per_channel(key: str, value, conv) -> dict:
    """A number (all channels) or a table {roll, pitch, yaw, altitude} -> dict of the channels given."""
    if isinstance(value, dict):
        unknown = [k for k in value if k not in CHANNELS]
        if unknown:
            raise ScenarioError(f"unknown key(s) {', '.join(f'{key}.{show(k)[1:-1]}' for k in unknown[:5])}; "
                                f"the channels of {key} are {list(CHANNELS)}")
        return {ch: conv(f"{key}.{ch}", value[ch]) for ch in CHANNELS if ch in value}
    return {ch: conv(key, value) for ch in CHANNELS}


def channel_table(key, d, check) -> None:
    """A complete {channel: value} dict (Python construction), each value checked."""
    if not isinstance(d, dict) or set(d) != set(CHANNELS):
        raise ScenarioError(f"{key} needs exactly the channels {list(CHANNELS)}, got {show(d)}")
    for ch in CHANNELS:
        check(f"{key}.{ch}", d[ch])


def take(section: str, data, allowed) -> dict:
    """``data`` as a table whose keys are all in ``allowed``."""
    if not isinstance(data, dict):
        raise ScenarioError(f"[{section}] must be a table, got {show(data)}")
    unknown = [k for k in data if k not in allowed]
    if unknown:
        raise ScenarioError(f"unknown key(s) {', '.join(f'{section}.{show(k)[1:-1]}' for k in unknown[:5])}; "
                            f"allowed in [{section}]: {', '.join(sorted(allowed))}")
    return data


@dataclass(frozen=True)
class Key:
    """One scenario key of a section.

    ``parse(dotted_key, toml_value, current)`` returns the new value (``current`` lets a partial
    per-channel table keep the channels it does not name); ``check(dotted_key, value)`` validates a
    value given from Python; ``dump(value)`` gives the TOML value. An alternative key (such as
    ``eso_bandwidth`` for ``eso_gains``) has ``writes`` set to the key it replaces, is parsed into
    that key's value and is never written.
    """

    name: str
    default: Any
    parse: Callable
    check: Callable | None = None
    dump: Callable = lambda v: v
    doc: str = ""
    writes: str | tuple | None = None
    excludes: tuple = ()  # keys that cannot be given with this one in the same table
    example: Any = None  # for an alternative key: the value ``scenario show`` prints commented

    def default_value(self):
        return self.default() if callable(self.default) else self.default


def per_channel_numbers(lo, hi, lo_open=False) -> dict:
    """parse/check/dump of a per-channel number key (a number for all, or a table)."""
    conv = lambda k, v: number(k, v, lo, hi, lo_open)  # noqa: E731
    return dict(parse=lambda key, v, cur: {**cur, **per_channel(key, v, conv)},
                check=lambda key, d: channel_table(key, d, conv), dump=dict)


@dataclass
class Table:
    """The keys of one section, in the order they are written."""

    section: str
    keys: list = field(default_factory=list)

    def __post_init__(self):
        self.by_name = {k.name: k for k in self.keys}

    def defaults(self) -> dict:
        return {k.name: k.default_value() for k in self.keys if k.writes is None}

    def parse(self, data, current: dict) -> dict:
        """The section's values after applying the TOML table ``data`` to ``current``."""
        take(self.section, data, set(self.by_name))
        out = dict(current)
        for name, raw in data.items():
            k = self.by_name[name]
            clash = [x for x in k.excludes if x in data]
            if clash:
                raise ScenarioError(f"{self.section}.{name} and {self.section}.{clash[0]} both given; give one")
            if isinstance(k.writes, tuple):  # an alternative that sets several keys
                out.update(k.parse(f"{self.section}.{name}", raw, {t: out[t] for t in k.writes}))
            else:
                target = k.writes or name
                out[target] = k.parse(f"{self.section}.{name}", raw, out[target])
        return out

    def check(self, values: dict) -> None:
        for k in self.keys:
            if k.writes is None and k.check is not None:
                k.check(f"{self.section}.{k.name}", values[k.name])

    def dump(self, values: dict) -> dict:
        """The TOML table of ``values`` (a key whose value is None is left out)."""
        return {k.name: k.dump(values[k.name]) for k in self.keys if k.writes is None and values[k.name] is not None}


def number_key(name, default, doc="", **limits) -> Key:
    """A scalar number key with its range (``lo``, ``hi``, ``lo_open``, ``integer``)."""
    def conv(k, v, cur=None):
        return number(k, v, **limits)

    return Key(name, default, conv, check=conv, doc=doc)


def flag_key(name, default, doc="") -> Key:
    return Key(name, default, lambda k, v, cur: flag(k, v), check=flag, doc=doc)


def section_class(name: str, table: Table, module: str, doc: str, bases: tuple = ()):
    """A frozen dataclass whose fields are the table's keys (defaults included) and whose
    construction validates each value as the TOML reader does (a check that returns a value
    stores it normalised: an int given for a float key is kept as a float). A new key is one
    line in the table; ``bases`` may add methods."""
    def post_init(self):
        for k in table.keys:
            if k.writes is None and k.check is not None:
                v = k.check(f"{table.section}.{k.name}", getattr(self, k.name))
                if v is not None:
                    object.__setattr__(self, k.name, v)

    return make_dataclass(name, [(k.name, object, field(default_factory=k.default_value))
                                 for k in table.keys if k.writes is None], bases=bases,
                          frozen=True, namespace={"__post_init__": post_init, "__module__": module,
                                                     "__doc__": _with_parameters(doc, table)})


def _with_parameters(doc: str, table: Table) -> str:
    """``doc`` and a numpydoc Parameters section made from the table, the keys' one declaration
    (each key's documentation is written once, in its Key)."""
    lines = [doc.rstrip(), "", "Parameters", "----------"]
    for k in table.keys:
        if k.writes is None:
            d = k.default_value()
            kind = "object, default None" if d is None else f"{type(d).__name__}, default {d!r}"
            lines += [f"{k.name} : {kind}", f"    {k.doc or 'The [' + table.section + '] key ' + k.name + '.'}"]
    return "\n".join(lines)
