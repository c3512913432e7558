"""What the command modules share (``cli``, ``cli_campaign``, ``cli_tools``, ``cli_web``): the
scenario a command names, with its ``--set`` options, the compiling process of a cold cache and
the SIGTERM exception.

Each command module imports this one and none imports another command module (``cli`` builds
the parser from theirs), so they form no import cycle (tests/test_architecture.py).
"""

from __future__ import annotations

from ..errors import ScenarioError, show
from ..config.scenario import PRESETS, Scenario


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled as Ctrl-C is: the work stops and nothing half-done is kept (``cli.main``
    raises it from its handler; a command that keeps partial work catches it)."""


def load_scenario(path: str | None, preset: str | None, sets=()) -> Scenario:
    """The scenario a command names: a file or a preset (the paper's by default), with the
    ``--set`` options applied.

    Parameters
    ----------
    path : str or None
        A scenario file.
    preset : str or None
        A preset's name (``qmadrc.scenario.PRESETS``); not with ``path``.
    sets : sequence of str
        ``KEY=VALUE`` options (:func:`overrides`).

    Returns
    -------
    Scenario
        The validated scenario.
    """
    if path and preset:
        raise ScenarioError("give a scenario file or --preset, not both (a file names its preset itself: "
                            "base = \"paper-corrected\" at its top)")
    s = Scenario.load(path) if path else PRESETS[preset or "paper"]()
    if sets:
        s = s.updated(overrides(sets, s))
    return s


SET_EXAMPLES = ("e.g. --set controller.kind=pd, --set vehicle.mass=2.4, --set disturbances.wind_beta[3]=0.1 "
                 "or --set payload[0].mass=0.5")


def overrides(sets, base: Scenario) -> dict:
    """``--set KEY=VALUE`` options as a partial scenario over ``base``: VALUE is a TOML value (a
    bare word is taken as a string), KEY a dotted scenario key with list indexes, as a
    campaign's parameters take them (``payload[0].mass``: the list is copied from ``base``, then
    the element changed).

    Parameters
    ----------
    sets : sequence of str
        The options' ``KEY=VALUE`` texts.
    base : Scenario
        The scenario they change (lists are copied from it).

    Returns
    -------
    dict
        A partial scenario, for :meth:`Scenario.updated`.
    """
    import copy
    import tomllib

    from ..config.fields import key_tokens
    from ..config.scenario import long_integer

    out: dict = {}
    full = None
    for item in sets:
        if "\n" in item or "\r" in item:
            raise ScenarioError(f"--set {show(item)}: holds a line break; give one KEY=VALUE per --set")
        key, eq, text = item.partition("=")
        key = key.strip()
        try:
            tokens = key_tokens(key) if eq else None
        except ScenarioError:
            tokens = None
        if tokens is None:
            raise ScenarioError(f"--set {item!r}: expected KEY=VALUE with a dotted scenario key, {SET_EXAMPLES}")
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()
        except ValueError:  # an integer past what Python reads from text
            raise ScenarioError(f"--set {long_integer(f'v = {text}', key)}") from None
        if full is None and any(isinstance(t, int) for t in tokens):
            full = base.to_dict()
        d, f, at = out, full or {}, ""
        for head, nxt in zip(tokens, tokens[1:]):
            at = f"{at}[{head}]" if isinstance(head, int) else f"{at}.{head}" if at else head
            if isinstance(head, int):
                if head >= len(d):
                    raise ScenarioError(f"--set {item!r}: index {head} is past the end of {at[:at.rindex('[')]} "
                                        f"({len(d)} items)")
                if isinstance(nxt, int) and not isinstance(d[head], list) or (
                        isinstance(nxt, str) and not isinstance(d[head], dict)):
                    raise ScenarioError(f"--set {item!r}: {at} is not a {'list' if isinstance(nxt, int) else 'table'}")
                d = f = d[head]
            elif isinstance(nxt, int):
                if head not in d:
                    if not isinstance(f.get(head), list):
                        raise ScenarioError(f"--set {item!r}: the scenario has no list at {at} to index "
                                            f"(give the whole list: --set {at}=[...])")
                    d[head] = copy.deepcopy(f[head])
                if not isinstance(d[head], list):
                    raise ScenarioError(f"--set {item!r}: {at} is set twice, as a value and as a list")
                d = f = d[head]
            else:
                d = d.setdefault(head, {})
                if not isinstance(d, dict):
                    raise ScenarioError(f"--set {item!r}: {at} is set twice, as a value and as a table")
                f = f.get(head) if isinstance(f.get(head), dict) else {}
        last = tokens[-1]
        if isinstance(last, int):
            if last >= len(d):
                raise ScenarioError(f"--set {item!r}: index {last} is past the end of {at} ({len(d)} items)")
        d[last] = value
    return out


cold = []  # [whether the cache lacked the kernels when the command began], once known
helper = []  # the process compiling the kernel's callees on a cold cache (qmadrc._precompile)


def start_precompiling(variant: str | None = None) -> None:
    """On a cold cache a second process compiles the kernel's callees meanwhile (on 2 cores:
    a first run's compile in half the time); the first run ends it. ``variant``: the kernel
    variant, if known now ("all" for the batch and tuner kernels); else ``cli._run`` names it.

    Parameters
    ----------
    variant : str or None
        ``"plain"``, ``"kinds"``, ``"all"`` or ``"tune"`` (:func:`qmadrc._precompile.variant_of`).
    """
    from .. import _cache
    from . import _precompile

    _cache.ensure_fresh_cache()
    needed = _precompile.needed()
    if not cold:
        cold.append(needed)
    if not helper and needed:
        proc = _precompile.start()  # (None: one core, or QMADRC_SPEEDUPS=0)
        if proc is not None:
            helper.append(proc)
            if variant is not None:
                _precompile.tell(proc, variant)


def stop_precompiling() -> None:
    """Once the kernel ran (what the process has not compiled yet, the kernel did), or the
    command ended before it (bad input): ends the compiling process, if one runs."""
    if helper:
        from . import _precompile

        _precompile.stop(helper.pop())
