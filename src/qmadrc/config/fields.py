"""The package's one validation family: keys as tables, each key's default, its parser (TOML
value -> Python value, with the full dotted key and the allowed range in every refusal), its
writer and its documentation, and the number/flag/choice checks under them.

A section of a scenario lists its :class:`Key` objects once; the TOML reader, the writer,
``scenario show`` and the dataclasses' own validation (Python construction validates exactly
like TOML) all walk that list. Requirements files (``qmadrc.requirements``) and campaign files
(``qmadrc.campaign.spec``) are read through tables of the same kind. The checks come in two
forms: :func:`check_number`, :func:`check_bool`, :func:`check_vector` raise
:class:`~qmadrc.errors.ParameterError` (the config dataclasses', through ``qmadrc.params``);
:func:`number`, :func:`flag`, :func:`choice` and the rest raise
:class:`~qmadrc.errors.ScenarioError` (files and dictionaries).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, make_dataclass
from typing import Any, Callable

from ..blocks.channels import NAMES as CHANNELS
from ..errors import ParameterError, ScenarioError, show


# --- the checks in their two forms: ParameterError (the config dataclasses, via qmadrc.params) and
# ScenarioError (files: scenarios, requirements, campaigns) ---------------------------------------

def _fmt(x) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


def describe_range(lo=-math.inf, hi=math.inf, lo_open=False, integer=False) -> str:
    """The allowed range in words, as every refusal states it: "a finite number > 0 and <= 100".

    Parameters
    ----------
    lo, hi : float, default -inf, inf
        The bounds (an infinite one is not stated).
    lo_open : bool, default False
        Whether ``lo`` itself is excluded ("> lo" rather than ">= lo").
    integer : bool, default False
        Whether the value must be an integer ("an integer" rather than "a finite number").

    Returns
    -------
    str
    """
    parts = []
    if lo > -math.inf:
        parts.append(("> " if lo_open else ">= ") + _fmt(lo))
    if hi < math.inf:
        parts.append("<= " + _fmt(hi))
    what = "an integer" if integer else "a finite number"
    return what + (" " + " and ".join(parts) if parts else "")


def check_number(field: str, value, lo=-math.inf, hi=math.inf, lo_open=False, integer=False):
    """``value`` as a float (an int if ``integer``) within [lo, hi] (lo excluded if ``lo_open``).

    Integers are compared exactly (a seed of 2**63 - 1 is not rounded); strings, booleans and
    non-finite values are refused, and so is an integer too large for a float.

    Parameters
    ----------
    field : str
        The dotted name of the value, for the message (``vehicle.mass``).
    value : object
        The value (a numpy scalar is taken like a Python number).
    lo, hi : float, default -inf, inf
        The allowed range.
    lo_open : bool, default False
        Whether ``lo`` itself is refused.
    integer : bool, default False
        Whether the value must be an integer (a float with an integral value up to 2**53 is
        taken).

    Returns
    -------
    float or int

    Raises
    ------
    qmadrc.errors.ParameterError
        Naming ``field``, the value and :func:`describe_range`'s range.
    """
    def refuse(extra=""):  # the description only when refusing (a campaign checks millions of values)
        return ParameterError(field, value, describe_range(lo, hi, lo_open, integer) + extra)

    if isinstance(value, bool) or not isinstance(value, (int, float)):
        if not (hasattr(value, "dtype") and getattr(value, "ndim", 1) == 0 and value.dtype.kind in "iuf"):
            raise refuse()
        value = value.item()
    if integer:
        if isinstance(value, float):
            if not (math.isfinite(value) and value.is_integer() and abs(value) <= 2**53):
                raise refuse(" (a float is taken only up to 2**53)")
            value = int(value)
        v = value
    else:
        try:
            v = float(value)
        except OverflowError:
            raise refuse() from None
        if not math.isfinite(v):
            raise refuse()
    if v < lo or v > hi or (lo_open and v == lo):
        raise refuse()
    return v


def check_bool(field: str, value) -> bool:
    """``value`` if it is a boolean, else a ParameterError naming ``field``.

    Parameters
    ----------
    field : str
        The dotted name of the value, for the message.
    value : object

    Returns
    -------
    bool
    """
    if not isinstance(value, bool):
        raise ParameterError(field, value, "true or false")
    return value


def check_vector(field: str, value, n: int, *, nonnegative: bool = False, lo=None, hi=math.inf
                 ) -> tuple[float, ...]:
    """A scalar (broadcast) or a sequence of exactly ``n`` finite numbers within [lo, hi].

    Parameters
    ----------
    field : str
        The dotted name of the value; an item is named ``field[i]``.
    value : float or sequence of float
    n : int
        The length required.
    nonnegative : bool, default False
        Shorthand for ``lo = 0`` when ``lo`` is not given.
    lo : float or None, default None
        The lower bound (None: 0 if ``nonnegative``, else -inf).
    hi : float, default inf
        The upper bound.

    Returns
    -------
    tuple of float
        ``n`` floats.

    Raises
    ------
    qmadrc.errors.ParameterError
    """
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        items = [value] * n
    else:
        if isinstance(value, (str, bytes, dict)):
            raise ParameterError(field, value, f"a number or a list of {n} numbers")
        try:
            items = list(value)
        except TypeError:
            raise ParameterError(field, value, f"a number or a list of {n} numbers") from None
        if len(items) != n:
            raise ParameterError(field, value, f"a number or a list of exactly {n} numbers")
    lo = (0.0 if nonnegative else -math.inf) if lo is None else lo
    return tuple(float(check_number(f"{field}[{i}]", v, lo, hi)) for i, v in enumerate(items))


def number(key, v, lo=-math.inf, hi=math.inf, lo_open=False, integer=False):
    """A number within range, or a ScenarioError naming ``key`` and the allowed range.

    Parameters
    ----------
    key : str
        The dotted key, for the message.
    v : object
        The value.
    lo, hi : float, default -inf, inf
        The allowed range.
    lo_open : bool, default False
        Whether ``lo`` itself is refused.
    integer : bool, default False
        Whether the value must be an integer.

    Returns
    -------
    float or int
        As :func:`check_number`.
    """
    try:
        return check_number(key, v, lo, hi, lo_open, integer)
    except ParameterError as e:
        raise ScenarioError(str(e)) from None


_TOKEN = re.compile(r"([A-Za-z_]\w*)|\[(\d+)\]")


def key_tokens(key: str) -> list:
    """"fault[0].efficiency" -> ["fault", 0, "efficiency"]; refuses a malformed key.

    Parameters
    ----------
    key : str
        A dotted scenario key, with ``[i]`` list indexes.

    Returns
    -------
    list of str and int
        The names and indexes in order; the first is a section name.

    Raises
    ------
    qmadrc.errors.ScenarioError
        If ``key`` is not a non-empty string of that form.
    """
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
    unit) when it is missing.

    Parameters
    ----------
    key : str
        The dotted key, for the messages.
    v : object or None
        The value; None when the table does not give it.
    what : str
        What the key is, with its unit, for the refusal of a missing value.
    **limits
        :func:`number`'s range (``lo``, ``hi``, ``lo_open``, ``integer``).

    Returns
    -------
    float or int
    """
    if v is None:
        raise ScenarioError(f"{key} is required ({what})")
    return number(key, v, **limits)


def optional(parse):
    """The Python-side check of an optional key: None (its default) or what ``parse(key, v)``
    accepts. From TOML (and dicts read like it) a key that is given must have a value.

    Parameters
    ----------
    parse : callable
        ``parse(dotted_key, value)``, the check of a value that is given.

    Returns
    -------
    callable
        ``check(dotted_key, value, cur=None)``: None for None, else ``parse``'s result.
    """
    return lambda k, v, cur=None: None if v is None else parse(k, v)


def flag(key, v):
    """``v`` if it is a boolean, else a ScenarioError naming ``key``.

    Parameters
    ----------
    key : str
        The dotted key, for the message.
    v : object

    Returns
    -------
    bool
    """
    if not isinstance(v, bool):
        raise ScenarioError(f"{key} must be true or false, got {show(v)}")
    return v


def numbers(key, v, n, lo=-math.inf, hi=math.inf, lo_open=False):
    """A number (repeated n times) or a list of n numbers.

    Parameters
    ----------
    key : str
        The dotted key; an item is named ``key[i]``.
    v : float or list of float
    n : int
        The length required.
    lo, hi : float, default -inf, inf
        The allowed range of each number.
    lo_open : bool, default False
        Whether ``lo`` itself is refused.

    Returns
    -------
    list of float
        ``n`` numbers.

    Raises
    ------
    qmadrc.errors.ScenarioError
    """
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return [number(key, v, lo, hi, lo_open)] * n
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise ScenarioError(f"{key} must be a number or a list of {n} numbers, got {show(v)}")
    return [number(f"{key}[{i}]", x, lo, hi, lo_open) for i, x in enumerate(v)]


def choice(key, v, allowed):
    """``v`` if it is one of the strings ``allowed``, else a ScenarioError listing them.

    Parameters
    ----------
    key : str
        The dotted key, for the message.
    v : object
    allowed : collection of str

    Returns
    -------
    str
    """
    if not isinstance(v, str) or v not in allowed:
        raise ScenarioError(f"{key} = {show(v)}: must be one of {list(allowed)}")
    return v


def string(key, v) -> str:
    """``v`` if it is a string, else a ScenarioError naming ``key``.

    Parameters
    ----------
    key : str
        The dotted key, for the message.
    v : object

    Returns
    -------
    str
    """
    if not isinstance(v, str):
        raise ScenarioError(f"{key} must be a string, got {show(v)}")
    return v


PROFILE_TIME_LIMITS = (0.0, 1e6, False)  # s: a knot's time (low, high, low excluded)
MIN_KNOT_GAP = 1e-9  # s, between knots at different times


def knots(key, v, min_len: int = 1, value_limits=(-math.inf, math.inf, False)):
    """A list of at least ``min_len`` [t, value] pairs, t >= 0 and non-decreasing (a jump: two
    knots at one time); each value within ``value_limits`` (low, high, low excluded).

    Parameters
    ----------
    key : str
        The dotted key, for the messages.
    v : list
        The TOML value.
    min_len : int
        Knots needed at least.
    value_limits : tuple
        (low, high, low excluded) of the values.

    Returns
    -------
    list of (float, float)
    """
    if not isinstance(v, list) or len(v) < min_len:
        raise ScenarioError(f"{key} must be a list of at least {min_len} [t, value] pair(s), got {show(v)}")
    out = []
    for i, p in enumerate(v):
        if not isinstance(p, list) or len(p) != 2:
            raise ScenarioError(f"{key}[{i}] must be a pair [t, value], got {show(p)}")
        out.append((number(f"{key}[{i}][0]", p[0], *PROFILE_TIME_LIMITS),
                    number(f"{key}[{i}][1]", p[1], *value_limits)))
    ts = [p[0] for p in out]
    for i, (a, b) in enumerate(zip(ts, ts[1:])):
        if b < a:
            raise ScenarioError(f"{key}[{i + 1}][0] = {b:g}: times must be non-decreasing (after {a:g})")
        if 0.0 < b - a < MIN_KNOT_GAP:
            # The slope between them would overflow: a jump is two knots at one time.
            raise ScenarioError(f"{key}[{i + 1}][0] = {b!r}: knots less than {MIN_KNOT_GAP:g} s apart must be at "
                                f"the same time (a jump), here {a!r}")
    return out


def array_of_tables(key, v) -> list:
    """``v`` as an array of tables (``[[key]]`` in TOML).

    Parameters
    ----------
    key : str
        The array's name, for the message.
    v : object
        The value: it must be a list of dicts.

    Returns
    -------
    list of dict
        ``v`` itself.

    Raises
    ------
    qmadrc.errors.ScenarioError
    """
    if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
        raise ScenarioError(f"{key} must be an array of tables ([[{key}]] in TOML), got {show(v)}")
    return v


def per_channel(key: str, value, conv, names=CHANNELS, what: str = "channels") -> dict:
    """A number (all channels) or a table {roll, pitch, yaw, altitude} -> dict of the channels given.

    Parameters
    ----------
    key : str
        The dotted key; a channel's value is named ``key.channel``.
    value : object
        A value for all four channels, or a table of some of them.
    conv : callable
        ``conv(dotted_key, value)``: the check of one channel's value.
    names : sequence of str, default qmadrc.channels.NAMES
        The names a table may hold (the sensors' table: the twelve states).
    what : str, default "channels"
        What the names are, for the refusal of an unknown one.

    Returns
    -------
    dict
        {name: value} of the names given, in the order of ``names`` (all of them for a single
        value).

    Raises
    ------
    qmadrc.errors.ScenarioError
        For a name not in ``names``, or what ``conv`` raises.
    """
    if isinstance(value, dict):
        unknown = [k for k in value if k not in names]
        if unknown:
            raise ScenarioError(f"unknown key(s) {', '.join(f'{key}.{show(k)[1:-1]}' for k in unknown[:5])}; "
                                f"the {what} of {key} are {list(names)}")
        return {ch: conv(f"{key}.{ch}", value[ch]) for ch in names if ch in value}
    return {ch: conv(key, value) for ch in names}


def channel_table(key, d, check) -> None:
    """A complete {channel: value} dict (Python construction), each value checked.

    Parameters
    ----------
    key : str
        The dotted key; a channel's value is named ``key.channel``.
    d : object
        The value: a dict with exactly the four channels.
    check : callable
        ``check(dotted_key, value)``, raising for a bad value.

    Raises
    ------
    qmadrc.errors.ScenarioError
        If ``d`` is not a dict of exactly the four channels, or what ``check`` raises.
    """
    if not isinstance(d, dict) or set(d) != set(CHANNELS):
        raise ScenarioError(f"{key} needs exactly the channels {list(CHANNELS)}, got {show(d)}")
    for ch in CHANNELS:
        check(f"{key}.{ch}", d[ch])


def take(section: str, data, allowed) -> dict:
    """``data`` as a table whose keys are all in ``allowed``.

    Parameters
    ----------
    section : str
        The table's name, for the message (``controller.model``).
    data : object
        The value: it must be a dict.
    allowed : collection of str
        The keys the table may have.

    Returns
    -------
    dict
        ``data`` itself.

    Raises
    ------
    qmadrc.errors.ScenarioError
        If ``data`` is not a dict, or names the first five unknown keys and the allowed ones.
    """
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

    Parameters
    ----------
    name : str
        The key's name in its table.
    default : object or callable
        The value when not given; a callable is called for each new default (a mutable value).
    parse : callable
        ``parse(dotted_key, toml_value, current) -> value``, raising ScenarioError naming the key.
    check : callable or None, default None
        ``check(dotted_key, value)``: the validation of a value given from Python (a
        :func:`section_class` stores a value it returns in its place, normalised); None for
        none.
    dump : callable, default identity
        ``dump(value) -> toml_value``.
    doc : str, default ""
        What the key is, with its unit (``scenario show`` and the docs tables print it).
    writes : str or tuple of str or None, default None
        For an alternative key: the key (or keys) it sets in place of its own.
    excludes : tuple of str, default ()
        Keys that cannot be given with this one in the same table.
    example : object, default None
        For an alternative key: the value ``scenario show`` prints commented.
    required : str or None, default None
        For a key the table must give: what it is, for the refusal of its absence.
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
    required: str | None = None  # a key the table must give: what it is (the refusal says it)

    def default_value(self):
        """The key's default: ``default()`` if it is callable, else ``default``.

        Returns
        -------
        object
        """
        return self.default() if callable(self.default) else self.default


def per_channel_numbers(lo, hi, lo_open=False) -> dict:
    """parse/check/dump of a per-channel number key (a number for all, or a table).

    Parameters
    ----------
    lo, hi : float
        The allowed range of each channel's number.
    lo_open : bool, default False
        Whether ``lo`` itself is refused.

    Returns
    -------
    dict
        ``parse``, ``check`` and ``dump`` for :class:`Key` (``Key(name, default, **it)``); a
        partial table keeps the current values of the channels it omits.
    """
    conv = lambda k, v: number(k, v, lo, hi, lo_open)  # noqa: E731
    return dict(parse=lambda key, v, cur: {**cur, **per_channel(key, v, conv)},
                check=lambda key, d: channel_table(key, d, conv), dump=dict)


@dataclass
class Table:
    """The keys of one section, in the order they are written.

    Parameters
    ----------
    section : str
        The section's dotted name (``controller``, ``fault[0]``), at the head of each key's
        name in the messages.
    keys : list of Key, default []
        The keys, in the order they are written.
    """

    section: str
    keys: list = field(default_factory=list)

    def __post_init__(self):
        self.by_name = {k.name: k for k in self.keys}

    def defaults(self) -> dict:
        """Each key's default (alternatives left out)."""
        return {k.name: k.default_value() for k in self.keys if k.writes is None}

    def parse(self, data, current: dict | None = None, at: str | None = None) -> dict:
        """The section's values after applying the TOML table ``data`` to ``current``.

        Parameters
        ----------
        data : dict
            The TOML table; a key not in the table, or a required key missing, is refused.
        current : dict or None
            The values before (default: the table's defaults).
        at : str or None
            The table's name in the messages, if not ``section`` (an array's item: ``step[2]``;
            ``""``: the file's top level, whose keys are named bare).

        Returns
        -------
        dict
            Every key's value (the alternatives' targets set).
        """
        section = self.section if at is None else at

        def full(name):
            return f"{section}.{name}" if section else name

        take(section or self.section, data, set(self.by_name))
        for k in self.keys:
            if k.required is not None and k.name not in data:
                raise ScenarioError(f"{full(k.name)} is required ({k.required})")
        out = self.defaults() if current is None else dict(current)
        for name, raw in data.items():
            k = self.by_name[name]
            clash = [x for x in k.excludes if x in data]
            if clash:
                raise ScenarioError(f"{full(name)} and {full(clash[0])} both given; give one")
            if isinstance(k.writes, tuple):  # an alternative that sets several keys
                out.update(k.parse(full(name), raw, {t: out[t] for t in k.writes}))
            else:
                target = k.writes or name
                out[target] = k.parse(full(name), raw, out[target])
        return out

    def check(self, values: dict) -> None:
        """Validate values given from Python, key by key (as the TOML reader would).

        Parameters
        ----------
        values : dict
            {key name: value} with a value for every key that is not an alternative.

        Raises
        ------
        qmadrc.errors.ScenarioError
            Naming ``section.key`` of the first value refused.
        """
        for k in self.keys:
            if k.writes is None and k.check is not None:
                k.check(f"{self.section}.{k.name}", values[k.name])

    def dump(self, values: dict) -> dict:
        """The TOML table of ``values`` (a key whose value is None is left out).

        Parameters
        ----------
        values : dict
            {key name: value} with a value for every key that is not an alternative.

        Returns
        -------
        dict
            {key name: TOML value}, in the table's order.
        """
        return {k.name: k.dump(values[k.name]) for k in self.keys if k.writes is None and values[k.name] is not None}


def number_key(name, default, doc="", required=None, **limits) -> Key:
    """A scalar number key with its range (``lo``, ``hi``, ``lo_open``, ``integer``).

    Parameters
    ----------
    name : str
    default : float, int or None
        None: an optional key (given, it must be a number).
    doc : str
        What it is, with its unit.
    required : str or None
        For a key that must be given: what it is, for the refusal.
    **limits
        :func:`number`'s range.

    Returns
    -------
    Key
    """
    def conv(k, v, cur=None):
        return number(k, v, **limits)

    return Key(name, default, conv, check=optional(conv) if default is None else conv, doc=doc,
               required=required)


def flag_key(name, default, doc="") -> Key:
    """A true/false key.

    Parameters
    ----------
    name : str
    default : bool
    doc : str, default ""
        What it switches.

    Returns
    -------
    Key
    """
    return Key(name, default, lambda k, v, cur: flag(k, v), check=flag, doc=doc)


def choice_key(name, default, allowed, doc="", required=None) -> Key:
    """A key that takes one of the strings ``allowed``.

    Parameters
    ----------
    name : str
    default : str or None
    allowed : sequence of str
    doc : str
    required : str or None
        For a key that must be given: what it is, for the refusal.

    Returns
    -------
    Key
    """
    def conv(k, v, cur=None):
        return choice(k, v, allowed)

    return Key(name, default, conv, check=optional(conv) if default is None else conv,
               doc=doc or f"one of {', '.join(allowed)}", required=required)


def string_key(name, default, doc="") -> Key:
    """A key that takes a string.

    Parameters
    ----------
    name : str
    default : str or None
    doc : str, default ""
        What it is.

    Returns
    -------
    Key
    """
    return Key(name, default, lambda k, v, cur: string(k, v), check=string, doc=doc)


def value_key(name, parse, default=None, doc="", required=None) -> Key:
    """A key whose value ``parse(dotted_key, value)`` validates and returns (a signal's name, a
    list of knots ...).

    Parameters
    ----------
    name : str
    parse : callable
        ``parse(dotted_key, toml_value) -> value``, raising ScenarioError naming the key.
    default : object
    doc : str
    required : str or None
        For a key that must be given: what it is, for the refusal.

    Returns
    -------
    Key
    """
    return Key(name, default, lambda k, v, cur: parse(k, v), check=optional(parse), doc=doc, required=required)


def section_class(name: str, table: Table, module: str, doc: str, bases: tuple = ()):
    """A frozen dataclass whose fields are the table's keys (defaults included) and whose
    construction validates each value as the TOML reader does (a check that returns a value
    stores it normalised: an int given for a float key is kept as a float). A new key is one
    line in the table; ``bases`` may add methods.

    The class's docstring is ``doc`` followed by a numpydoc Parameters section made from the
    keys (each key's ``doc`` and default), so a key is documented once, in its table.

    Parameters
    ----------
    name : str
        The class's name.
    table : Table
        The keys; the alternatives (``writes`` set) are not fields.
    module : str
        The ``__module__`` of the class (the caller's ``__name__``).
    doc : str
        What the section is: the docstring's first paragraph.
    bases : tuple of type, default ()
        Classes the dataclass derives from (methods and properties of the section).

    Returns
    -------
    type
        The frozen dataclass.
    """
    def post_init(self):
        for k in table.keys:
            if k.writes is None and k.check is not None:
                v = k.check(f"{table.section}.{k.name}", getattr(self, k.name))
                if v is not None:
                    object.__setattr__(self, k.name, v)

    return make_dataclass(name, [(k.name, object, field(default_factory=k.default_value))
                                 for k in table.keys if k.writes is None], bases=bases,
                          frozen=True, namespace={"__post_init__": post_init, "__module__": module,
                                                     "__doc__": with_parameters(doc, table)})


def with_parameters(doc: str, table: Table, extra=()) -> str:
    """``doc`` and a numpydoc Parameters section made from the table, the keys' one declaration
    (each key's documentation is written once, in its Key).

    Parameters
    ----------
    doc : str
        The docstring's text before the section.
    table : Table
        The keys, one entry each (the alternatives, which are not fields, left out): its name,
        the type and repr of its default, its ``doc``.
    extra : sequence of (str, str, str), default ()
        ``(name, type, description)`` of fields that are not keys of the table, after them (a
        class built beside :func:`section_class`, with fields of its own).

    Returns
    -------
    str
    """
    lines = [doc.rstrip(), "", "Parameters", "----------"]
    for k in table.keys:
        if k.writes is None:
            d = k.default_value()
            kind = "object, default None" if d is None else f"{type(d).__name__}, default {d!r}"
            lines += [f"{k.name} : {kind}", f"    {k.doc or 'The [' + table.section + '] key ' + k.name + '.'}"]
    for name, kind, text in extra:
        lines += [f"{name} : {kind}", f"    {text}"]
    return "\n".join(lines)
