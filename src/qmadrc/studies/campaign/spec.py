"""The campaign file: a base scenario, uncertain parameters, a sampling plan, pass criteria.

```toml
[campaign]
name = "payload_wind"
preset = "paper"              # or scenario = "my.toml" (relative to this file)
samples = 1000
seed = 1
plan = "sobol"                # random | lhs | sobol (scipy.stats.qmc)
chunk = 250                   # members per chunk: memory, progress and --resume granularity

[base]                        # optional: changes to the base scenario, as in a scenario file
simulation = { duration = 10.0 }

[[parameter]]
key = "vehicle.mass"          # any scenario key; list elements and [[fault]]/[[gust]] items by index:
distribution = "uniform"      #   "disturbances.wind_beta[3]", "fault[0].efficiency"
low = 1.8
high = 2.6

[[criterion]]
metric = "altitude.overshoot_pct"   # <channel>.<metric> (qmadrc.metrics.METRIC_NAMES), or one of
max = 20.0                          #   metrics.json's mission.*, landing.*, events[i].* values

[sensitivity]                 # optional (SALib): replaces the plan with SALib's own design
method = "sobol"              # sobol | morris
metric = "altitude.iae"
```

Distributions: ``uniform`` (low, high), ``normal`` (mean, std), ``truncnormal`` (mean, std,
low, high), ``loguniform`` (low, high > 0), ``choice`` (values, optional weights). Every refusal
names the field (``parameter[2].high``) and what is allowed.
"""

from __future__ import annotations

import copy
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...blocks.channels import NAMES as CHANNELS
from ...errors import InertSetting, ParameterError, ScenarioError, ScenarioWarning, show
from ...config.fields import (Table, array_of_tables, choice, choice_key, flag_key, key_tokens, number, number_key, string_key,
                              take, value_key)
from ...sim.metrics import METRIC_NAMES
from ...config import DATA
from ...config.scenario import PRESETS as SCENARIO_PRESETS, Scenario, parse_toml, read_text

PLANS = ("random", "lhs", "sobol")
DISTRIBUTIONS = {
    "uniform": ("low", "high"),
    "normal": ("mean", "std"),
    "truncnormal": ("mean", "std", "low", "high"),
    "loguniform": ("low", "high"),
    "choice": ("values",),
}
OPTIONAL = {"choice": ("weights",)}
METHODS = ("sobol", "morris")
METRICS = tuple(f"{ch}.{m}" for ch in CHANNELS for m in METRIC_NAMES)
# metrics.json's other numbers (``qmadrc simulate``): read off a logged run of each member.
MISSION_METRICS = ("waypoints_reached", "waypoints", "max_cross_track_error", "rms_position_error")
LANDING_METRICS = ("touchdown_time", "contact", "touchdown_speed", "bounce_count", "max_bounce_height",
                   "time_to_rest", "landing_error")
EVENT_METRICS = ("altitude_dip", "attitude_peak_deg", "recovery_time", "peak_control")
MAX_SAMPLES = 10_000_000
SEED_MAX = 2**53 - 1


# Campaign files shipped with the package (``qmadrc campaign --preset NAME``).
PRESETS = {"payload_wind": "campaign_payload_wind.toml"}


def preset_path(name: str) -> Path:
    """The file of a shipped campaign (``qmadrc campaign --preset NAME``).

    Parameters
    ----------
    name : str
        One of :data:`PRESETS`.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    qmadrc.errors.ScenarioError
        If ``name`` is not a shipped campaign (the message lists them).
    """
    if name not in PRESETS:
        raise ScenarioError(f"--preset {name!r}: the shipped campaigns are {', '.join(sorted(PRESETS))}")
    return DATA / PRESETS[name]


@dataclass(frozen=True)
class Parameter:
    """``[[parameter]]``: one uncertain scenario key and its distribution.

    Parameters
    ----------
    key : str
        A dotted scenario key, list items by index (``disturbances.wind_beta[3]``).
    distribution : str
        uniform, normal, truncnormal, loguniform or choice (:data:`DISTRIBUTIONS`).
    args : dict
        The distribution's arguments by name (``low``, ``high``; ``mean``, ``std``; ``values``
        and optionally ``weights``), in the key's units.
    """

    key: str
    distribution: str
    args: dict

    def ppf(self, u: np.ndarray) -> np.ndarray | list:
        """Values at the quantiles ``u`` (in (0, 1)): the inverse CDF, so a plan's uniform points
        become this distribution's (choice: the value whose weight interval holds u).

        Parameters
        ----------
        u : array_like
            Quantiles in (0, 1), any shape.

        Returns
        -------
        numpy.ndarray or list
            The values, ``u``'s shape; a list for ``choice`` (its values as given).
        """
        from scipy import stats

        a, d = self.args, self.distribution
        u = np.asarray(u, dtype=float)
        if d == "uniform":
            return a["low"] + u * (a["high"] - a["low"])
        if d == "loguniform":
            lo, hi = math.log(a["low"]), math.log(a["high"])
            return np.exp(lo + u * (hi - lo))
        if d == "normal":
            return stats.norm.ppf(u, loc=a["mean"], scale=a["std"])
        if d == "truncnormal":
            lo = (a["low"] - a["mean"]) / a["std"]
            hi = (a["high"] - a["mean"]) / a["std"]
            return stats.truncnorm.ppf(u, lo, hi, loc=a["mean"], scale=a["std"])
        values = a["values"]
        w = np.asarray(a.get("weights") or [1.0] * len(values), dtype=float)
        edges = np.cumsum(w) / w.sum()
        idx = np.minimum(np.searchsorted(edges, u, side="right"), len(values) - 1)
        return [values[i] for i in idx]

    @property
    def numeric(self) -> bool:
        """Whether the parameter takes numbers only (a choice of strings or booleans does not)."""
        return self.distribution != "choice" or all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in self.args["values"])

    def bounds(self) -> tuple[float, float]:
        """The range a figure's axis spans (the 0.1 % and 99.9 % points of an unbounded one)."""
        if self.distribution == "choice":
            vals = self.args["values"]
            return (min(vals), max(vals)) if self.numeric else (0, len(vals) - 1)
        v = self.ppf(np.array([0.001, 0.999]))
        if "low" in self.args:
            return (self.args["low"], self.args["high"])
        return (float(v[0]), float(v[1]))


@dataclass(frozen=True)
class Criterion:
    """``[[criterion]]``: a metric's pass limits.

    Parameters
    ----------
    metric : str
        ``<channel>.<metric>`` or a ``mission.*``, ``landing.*`` or ``events[i].*`` value of
        metrics.json.
    max : float or None, default None
        The largest value that passes; None for no upper limit.
    min : float or None, default None
        The smallest value that passes; None for no lower limit.
    """

    metric: str
    max: float | None = None
    min: float | None = None

    def check(self, value: float) -> bool:
        """Whether ``value`` passes (a NaN or infinite value never does).

        Parameters
        ----------
        value : float
            The member's metric.

        Returns
        -------
        bool
        """
        if not math.isfinite(value):
            return False
        return (self.max is None or value <= self.max) and (self.min is None or value >= self.min)

    def describe(self) -> str:
        """The criterion in words, e.g. ``"altitude.overshoot_pct <= 20"``.

        Returns
        -------
        str
        """
        parts = ([f">= {self.min:g}"] if self.min is not None else []) + (
            [f"<= {self.max:g}"] if self.max is not None else [])
        return f"{self.metric} {' and '.join(parts)}"


@dataclass(frozen=True)
class Sensitivity:
    """``[sensitivity]``: a SALib analysis that replaces the sampling plan.

    Parameters
    ----------
    method : str
        "sobol" (Saltelli's design, Sobol indices) or "morris" (elementary effects).
    metric : str
        The metric analysed, as a criterion's.
    levels : int, default 4
        Morris grid levels.
    """

    method: str
    metric: str
    levels: int = 4  # Morris grid levels


@dataclass
class Campaign:
    """A validated campaign (see the module docstring).

    Read one with :meth:`load`, :meth:`from_toml` or :meth:`from_dict`, which validate it.

    Parameters
    ----------
    name : str
        The campaign's name (default in a file: the file's name).
    base : qmadrc.scenario.Scenario
        The base scenario, its controller model pinned.
    parameters : list of Parameter
        The uncertain keys.
    samples : int
        Members (the plan's points; with a sensitivity analysis its base samples).
    seed : int
        The plan's seed; the members' seeds come from it.
    plan : str, default "sobol"
        random, lhs or sobol (:data:`PLANS`).
    chunk : int, default 250
        Members per chunk: memory, progress and ``--resume`` granularity.
    per_member_seeds : bool, default True
        Give each member its own noise and turbulence seed.
    criteria : list of Criterion, default []
    sensitivity : Sensitivity or None, default None
    requirements : tuple or None, default None
        ``(requirements file's dict, its path)``: every bound a criterion; None for none.
    source : str, default "<campaign>"
        Where the campaign comes from, for messages.
    text : str, default ""
        The campaign file as read (kept with a resumable run).
    """

    name: str
    base: Scenario
    parameters: list
    samples: int
    seed: int
    plan: str = "sobol"
    chunk: int = 250
    per_member_seeds: bool = True
    criteria: list = field(default_factory=list)
    sensitivity: Sensitivity | None = None
    requirements: tuple | None = None  # (parsed requirements file, its name): every bound a criterion
    source: str = "<campaign>"
    text: str = ""  # the campaign file as read (kept with a resumable run)

    @property
    def dimension(self) -> int:
        """The number of uncertain parameters."""
        return len(self.parameters)

    @property
    def extra_metrics(self) -> list[str]:
        """The criteria's (and the sensitivity's) metrics that are not channel metrics: mission,
        landing and arm-event values, each member run with a log to get them."""
        names = [c.metric for c in self.criteria] + ([self.sensitivity.metric] if self.sensitivity else [])
        return list(dict.fromkeys(n for n in names if n not in METRICS))

    @classmethod
    def load(cls, path) -> "Campaign":
        """Read a campaign file (its ``scenario`` and ``requirements`` files are relative to it).

        Parameters
        ----------
        path : str or os.PathLike
            The campaign file (UTF-8 TOML).

        Returns
        -------
        Campaign

        Raises
        ------
        qmadrc.errors.ScenarioError
            If the file cannot be read or a key is refused (the message names the file and the
            field, e.g. ``parameter[2].high``).
        """
        text = read_text(path, "campaign file")
        return cls.from_dict(parse_toml(text, str(path)), source=str(path), root=Path(path).parent, text=text)

    @classmethod
    def from_toml(cls, text: str, source: str = "<string>", root=".") -> "Campaign":
        """A campaign from TOML text.

        Parameters
        ----------
        text : str
            The campaign file's text.
        source : str, default "<string>"
            Where it comes from, for messages (and the default name).
        root : str or os.PathLike, default "."
            The folder its ``scenario`` and ``requirements`` files are relative to.

        Returns
        -------
        Campaign
        """
        return cls.from_dict(parse_toml(text, source), source=source, root=Path(root), text=text)

    @classmethod
    def from_dict(cls, d: dict, source: str = "<campaign>", root=Path("."), text: str = "") -> "Campaign":
        """A campaign from a dict in the form of a campaign file, validated.

        Every parameter is probed on the base scenario (the ends of its support and points
        inside), so that a key or range the scenario would refuse is refused here.

        Parameters
        ----------
        d : dict
            The tables ``campaign``, ``base``, ``parameter``, ``criterion``, ``sensitivity``.
        source : str, default "<campaign>"
            Where it comes from, at the head of every error message.
        root : str or os.PathLike, default "."
            The folder its ``scenario`` and ``requirements`` files are relative to.
        text : str, default ""
            The file's text, kept in :attr:`text`.

        Returns
        -------
        Campaign

        Raises
        ------
        qmadrc.errors.ScenarioError
            Naming the field refused and what is allowed.
        """
        try:
            return _from_dict(d, source, Path(root), text)
        except (ParameterError, ScenarioError) as e:
            raise ScenarioError(f"{source}: {e}") from None


# --- keys of a scenario, with list indexes ---------------------------------------------------

def assign(update: dict, full: dict, tokens: list, value, key: str) -> None:
    """Put ``value`` at ``tokens`` in the partial scenario ``update``; a list (or a list of
    tables) is copied whole from ``full`` (the base's complete dict) before an element changes.

    Parameters
    ----------
    update : dict
        The partial scenario, changed in place.
    full : dict
        The base scenario's complete dict (:meth:`~qmadrc.scenario.Scenario.to_dict`) at the
        same level as ``update``.
    tokens : list of str and int
        The key's names and indexes (:func:`qmadrc.fields.key_tokens`).
    value : object
        The value to put there.
    key : str
        The dotted key, for the messages.

    Raises
    ------
    qmadrc.errors.ScenarioError
        If an index has no list in the base to index, or is past its end.
    """
    head, rest = tokens[0], tokens[1:]
    if not rest:
        update[head] = value
        return
    if isinstance(rest[0], int):
        if head not in update:
            base = full.get(head)
            if not isinstance(base, list):
                raise ScenarioError(f"{key}: the base scenario has no list at {head!r} to index "
                                    f"(give the whole list in [base] first)")
            update[head] = copy.deepcopy(base)
        lst, i = update[head], rest[0]
        if i >= len(lst):
            raise ScenarioError(f"{key}: index {i} is past the end of the base's {head} ({len(lst)} items)")
        if len(rest) == 1:
            lst[i] = value
        else:
            if not isinstance(lst[i], dict):
                raise ScenarioError(f"{key}: {head}[{i}] is not a table")
            assign(lst[i], lst[i], rest[1:], value, key)
        return
    sub = update.setdefault(head, {})
    assign(sub, full.get(head, {}) if isinstance(full.get(head), dict) else {}, rest, value, key)


def member(base: Scenario, full: dict, params, values, seed: int | None) -> Scenario:
    """The base with each parameter's value (and the member's own noise and turbulence seeds).

    Parameters
    ----------
    base : qmadrc.scenario.Scenario
        The campaign's base.
    full : dict
        ``base.to_dict()`` (computed once per campaign).
    params : sequence of Parameter
    values : sequence
        One value per parameter, in the key's units.
    seed : int or None
        The member's ``sensors.seed`` (and ``turbulence.seed`` if the base has turbulence),
        unless a parameter sets them; None to keep the base's.

    Returns
    -------
    qmadrc.scenario.Scenario
    """
    update: dict = {}
    for p, v in zip(params, values):
        assign(update, full, key_tokens(p.key), _plain(v), p.key)
    if seed is not None:
        update.setdefault("sensors", {}).setdefault("seed", seed)
        if base.turbulence is not None:
            update.setdefault("turbulence", {}).setdefault("seed", seed)
    return base.updated(update)


def _plain(v):
    if isinstance(v, np.generic):
        return v.item()
    return v


def extra_values(scenario: Scenario, result, names) -> np.ndarray:
    """The values ``names`` (``mission.waypoints_reached``, ``landing.contact``,
    ``events[0].altitude_dip``, ...) of one logged run, as ``qmadrc simulate`` writes them to
    metrics.json; NaN where metrics.json has none (null, or no landing), 1/0 for true/false.

    Parameters
    ----------
    scenario : Scenario
        The member that ran.
    result : Result
        Its log (at its own ``simulation.log_every``).
    names : sequence of str
        Validated extra metric names (:func:`_metric`).

    Returns
    -------
    numpy.ndarray
        One float per name.
    """
    from ...model import arm
    from ...sim.metrics import event_metrics, landing_and_mission_metrics  # what simulate writes

    d = landing_and_mission_metrics(scenario, result)
    if any(n.startswith("events[") for n in names):
        d["events"] = event_metrics(result, arm.events(scenario))
    out = np.full(len(names), np.nan)
    for j, n in enumerate(names):
        v = d
        for t in key_tokens(n):
            if isinstance(v, dict) and t in v:
                v = v[t]
            elif isinstance(v, list) and isinstance(t, int) and t < len(v):
                v = v[t]
            else:
                v = None
                break
        if isinstance(v, (bool, int, float)):
            out[j] = float(v)
    return out


def _where(base: Scenario, full: dict, key: str) -> None:
    """Refuse a key under a table the base does not have (setting it would add the table, with
    its defaults, to every member) or under a feature the base has switched off (it would change
    nothing: every member alike): ``turbulence.w20`` with ``turbulence.enabled = false``,
    ``disturbances.wind_beta[3]`` with ``disturbances.wind = false``."""
    tokens = key_tokens(key)
    d, here = full, ""
    for j, t in enumerate(tokens):
        last = j == len(tokens) - 1
        if isinstance(d, dict) and isinstance(t, str):
            for name, on in d.items():
                if on is False and t.startswith(name + "_"):
                    f = f"{here}.{name}" if here else name
                    raise ScenarioError(f"{key!r}: {f} = false in the base scenario, so this key would change nothing "
                                        f"(every member alike); set {f} = true in [base], or vary {f} itself")
            if not last and t not in d:
                f = f"{here}.{t}" if here else t
                raise ScenarioError(f"{key!r}: the base scenario has no [{f}], so this key would give every member a "
                                    f"default [{f}]; give [{f}] in [base] (or in the scenario file) first")
        if last:
            return
        if isinstance(t, str):
            d = d.get(t) if isinstance(d, dict) else None
            here = f"{here}.{t}" if here else t
        else:
            d = d[t] if isinstance(d, list) and t < len(d) else None
            here = f"{here}[{t}]"
        if isinstance(d, dict) and d.get("enabled") is False and tokens[j + 1] != "enabled":
            raise ScenarioError(f"{key!r}: {here}.enabled = false in the base scenario, so this key would change "
                                f"nothing (every member alike); set {here}.enabled = true in [base], or vary "
                                f"{here}.enabled itself")


# --- parsing -----------------------------------------------------------------------------------

_TOP = {"campaign", "base", "parameter", "criterion", "sensitivity"}


def _raw(key, v):  # a value read further where more is known (the base scenario, the root folder)
    return v


def _file_name(key, v) -> str:
    if not isinstance(v, str):
        raise ScenarioError(f"{key} must be a file name, got {show(v)}")
    return v


# The keys of a campaign file, table by table: each key's default, range and meaning.
CAMPAIGN_TABLE = Table("campaign", [
    string_key("name", None, "the campaign's name (default: the file's name)"),
    choice_key("preset", "paper", sorted(SCENARIO_PRESETS), "the base scenario: a preset (not with scenario)"),
    value_key("scenario", _file_name, doc="the base scenario: a file, relative to the campaign file"),
    number_key("samples", None, "members (the plan's points; sensitivity: its base samples)",
               required=f"an integer from 1 to {MAX_SAMPLES:,}", lo=1, hi=MAX_SAMPLES, integer=True),
    number_key("seed", 0, "the plan's and the members' seeds come from it", lo=0, hi=SEED_MAX, integer=True),
    choice_key("plan", "sobol", PLANS, "how the unit points are drawn (scipy.stats.qmc)"),
    number_key("chunk", 250, "members per chunk: memory, progress and --resume granularity", lo=1, hi=1_000_000,
               integer=True),
    flag_key("per_member_seeds", True, "each member its own noise and turbulence seed"),
    value_key("requirements", _raw, doc="a requirements preset or file: its bounds become criteria"),
])
CRITERION_TABLE = Table("criterion", [
    value_key("metric", _raw, doc="<channel>.<metric>, or a mission.*, landing.* or events[i].* value",
              required="<channel>.<metric>, e.g. altitude.iae"),
    number_key("max", None, "the largest value that passes"),
    number_key("min", None, "the smallest value that passes"),
])
SENSITIVITY_TABLE = Table("sensitivity", [
    choice_key("method", "sobol", METHODS, "SALib's analysis"),
    value_key("metric", _raw, doc="the metric analysed", required="<channel>.<metric>, e.g. altitude.iae"),
    number_key("levels", 4, "Morris grid levels", lo=2, hi=100, integer=True),
])
_ARG_DOC = {"low": "the support's low end", "high": "its high end (> low)", "mean": "the mean",
            "std": "the standard deviation (> 0)"}
# [[parameter]]: one table per distribution (its arguments only). std > 0 and low < high are
# checked across keys, after the table.
PARAMETER_TABLES = {d: Table("parameter", [
    value_key("key", _raw, doc="a dotted scenario key, e.g. vehicle.mass"),
    choice_key("distribution", None, tuple(DISTRIBUTIONS), "the parameter's distribution"),
    *([value_key("values", _raw, doc="the values drawn (a non-empty list)"),
       value_key("weights", _raw, doc="one weight >= 0 per value (default: equal)")] if d == "choice" else
      [number_key(a, None, _ARG_DOC[a]) for a in args])]) for d, args in DISTRIBUTIONS.items()}


def _from_dict(d: dict, source: str, root: Path, text: str) -> Campaign:
    take("campaign file", d, _TOP)
    c = CAMPAIGN_TABLE.parse(d.get("campaign", {}))
    given = d.get("campaign", {})
    if "preset" in given and "scenario" in given:
        raise ScenarioError("campaign.preset and campaign.scenario both given: give one")
    if c["scenario"] is not None:
        base = Scenario.load(root / c["scenario"])
    else:
        base = SCENARIO_PRESETS[c["preset"]]()
    if "base" in d:
        try:
            # (a [controller] plugin path in [base] is read relative to the campaign file)
            base = Scenario.from_dict(take("base", d["base"], set(d["base"]) if isinstance(d["base"], dict) else set()),
                                      base, folder=root)
        except ScenarioError as e:
            raise ScenarioError(f"[base]: {e}") from None
    # A campaign over the true vehicle must leave the controller's model alone.
    base = base.pinned()
    name = c["name"] if c["name"] is not None else Path(source).stem if source != "<string>" else "campaign"
    samples, seed, plan, chunk, per_member = (c[k] for k in ("samples", "seed", "plan", "chunk", "per_member_seeds"))

    raw = array_of_tables("parameter", d.get("parameter", []))
    if not raw:
        raise ScenarioError("a campaign needs at least one [[parameter]] (key, distribution and its arguments)")
    full = base.to_dict()
    params, seen = [], {}
    for i, p in enumerate(raw):
        prm = _parameter(p, f"parameter[{i}]")
        if prm.key in seen:
            raise ScenarioError(f"parameter[{i}].key = {prm.key!r} is already parameter[{seen[prm.key]}]")
        seen[prm.key] = i
        try:
            _where(base, full, prm.key)
        except ScenarioError as e:
            raise ScenarioError(f"parameter[{i}].key = {e}") from None
        _probe(base, full, prm, f"parameter[{i}]")
        params.append(prm)

    criteria = []
    for i, cr in enumerate(array_of_tables("criterion", d.get("criterion", []))):
        k = f"criterion[{i}]"
        v = CRITERION_TABLE.parse(cr, at=k)
        metric = _metric(f"{k}.metric", v["metric"], base)
        lo, hi = v["min"], v["max"]
        if lo is None and hi is None:
            raise ScenarioError(f"{k}: give max, min or both")
        if lo is not None and hi is not None and lo > hi:
            raise ScenarioError(f"{k}.min = {lo:g} is above {k}.max = {hi:g}")
        criteria.append(Criterion(metric, hi, lo))

    reqs = None
    if c["requirements"] is not None:
        reqs = _requirements(c["requirements"], root, base, params)
    sens = None
    if "sensitivity" in d:
        v = SENSITIVITY_TABLE.parse(d["sensitivity"])
        method, levels = v["method"], v["levels"]
        metric = _metric("sensitivity.metric", v["metric"], base)
        if method == "sobol" and samples & (samples - 1):
            raise ScenarioError(f"campaign.samples = {samples} with sensitivity.method = 'sobol': Saltelli's "
                                f"design needs a power of 2 (e.g. {1 << max(samples.bit_length() - 1, 0)} or "
                                f"{1 << samples.bit_length()})")
        bad = [p.key for p in params if not p.numeric]
        if bad:
            raise ScenarioError(f"sensitivity: parameter {bad[0]!r} takes non-numeric values; sensitivity "
                                f"indices need numbers")
        sens = Sensitivity(method, metric, levels)
    return Campaign(name=name, base=base, parameters=params, samples=samples, seed=seed, plan=plan, chunk=chunk,
                    per_member_seeds=per_member, criteria=criteria, sensitivity=sens, requirements=reqs,
                    source=source, text=text)


def _requirements(v, root: Path, base: Scenario, params) -> tuple:
    """campaign.requirements: a requirements preset or file (relative to the campaign file); its
    bounds, envelopes and tracking limits become criteria on every control sample, read off the
    base's references (so no parameter may move those)."""
    from ..requirements import PRESETS as REQ_PRESETS
    from ..requirements import Requirements

    if not isinstance(v, str):
        raise ScenarioError(f"campaign.requirements must be a preset ({', '.join(REQ_PRESETS)}) or a file name, "
                            f"got {show(v)}")
    path = Path(REQ_PRESETS[v]) if v in REQ_PRESETS else root / v
    if not path.exists():
        raise ScenarioError(f"campaign.requirements = {v!r}: no such file (presets: {', '.join(REQ_PRESETS)})")
    data = parse_toml(read_text(path, "requirements file"), str(path))
    req = Requirements.from_dict(data, str(path))
    req.segments(base)  # refuses bounds the base cannot have (past its end, on unknown signals)
    moved = [p.key for p in params if p.key.split(".")[0].split("[")[0] in ("reference", "simulation", "controller")
             and not p.key.startswith("controller.model")]
    if moved:
        raise ScenarioError(f"campaign.requirements: the bounds are read off the base's references and timing, so "
                            f"parameter {moved[0]!r} cannot vary with them (vary it in another campaign, or give "
                            f"[[criterion]] limits instead)")
    return (data, str(path))


def _metric(key, v, base: Scenario | None = None) -> str:
    """A criterion's or the sensitivity's metric: a channel metric, or one of metrics.json's
    mission, landing and arm-event values that the base scenario has."""
    if v is None:
        raise ScenarioError(f"{key} is required: <channel>.<metric>, e.g. altitude.iae")
    if isinstance(v, str) and v in METRICS:
        return v
    what = (f"<channel>.<metric> (the channels are {', '.join(CHANNELS)}), mission.<{'|'.join(MISSION_METRICS)}> "
            f"or mission.leg_times[i], landing.<{'|'.join(LANDING_METRICS)}>, events[i].<{'|'.join(EVENT_METRICS)}>")
    try:
        tokens = key_tokens(v) if isinstance(v, str) else None
    except ScenarioError:
        tokens = None
    head = tokens[0] if tokens else None
    if head in CHANNELS:
        raise ScenarioError(f"{key} = {show(v)} is not a metric: the metrics of a channel are {', '.join(METRIC_NAMES)}")
    ok = False
    if head == "mission" and len(tokens) in (2, 3):
        ok = (len(tokens) == 2 and tokens[1] in MISSION_METRICS) or (
            tokens[1] == "leg_times" and len(tokens) == 3 and isinstance(tokens[2], int))
    elif head == "landing":
        ok = len(tokens) == 2 and tokens[1] in LANDING_METRICS
    elif head == "events":
        ok = len(tokens) == 3 and isinstance(tokens[1], int) and tokens[2] in EVENT_METRICS
    if not ok:
        raise ScenarioError(f"{key} = {show(v)} is not a metric: give {what}")
    if base is not None and head == "mission":
        if base.mission is None:
            raise ScenarioError(f"{key} = {v!r}: the base scenario flies no [mission]")
        if len(tokens) == 3:
            n = len(base.mission.waypoints)
            if tokens[2] >= n:
                raise ScenarioError(f"{key} = {v!r}: the base's mission has {n} waypoints (leg_times[0] to "
                                    f"leg_times[{n - 1}])")
    if base is not None and head == "events":
        from ...model import arm

        evs = arm.events(base) if arm.active(base) else []
        if tokens[1] >= len(evs):
            raise ScenarioError(f"{key} = {v!r}: the base scenario has {len(evs)} arm events"
                                + (f" (events[0] to events[{len(evs) - 1}]: "
                                   + ", ".join(f"{e['kind']} at {e['time']:g} s" for e in evs) + ")" if evs else
                                   " (no [arm] profile or [[payload]])"))
    return v


def _parameter(p: dict, k: str) -> Parameter:
    if "key" not in p:
        raise ScenarioError(f"{k}.key is required (a dotted scenario key, e.g. vehicle.mass)")
    key = p["key"]
    key_tokens(key)
    dist = choice(f"{k}.distribution", p.get("distribution"), tuple(DISTRIBUTIONS))
    need = DISTRIBUTIONS[dist]
    take(k, p, set(PARAMETER_TABLES[dist].by_name))
    for a in need:
        if a not in p:
            raise ScenarioError(f"{k}.{a} is required for distribution = {dist!r} (it takes {', '.join(need)})")
    v = PARAMETER_TABLES[dist].parse(p, at=k)
    args = {}
    if dist == "choice":
        vals = v["values"]
        if not isinstance(vals, list) or not vals:
            raise ScenarioError(f"{k}.values must be a non-empty list, got {show(vals)}")
        args["values"] = vals
        if v["weights"] is not None:
            w = v["weights"]
            if not isinstance(w, list) or len(w) != len(vals):
                raise ScenarioError(f"{k}.weights must list one weight per value ({len(vals)}), got {show(w)}")
            w = [number(f"{k}.weights[{i}]", x, 0.0, 1e12) for i, x in enumerate(w)]
            if sum(w) <= 0:
                raise ScenarioError(f"{k}.weights must not all be 0")
            args["weights"] = w
        return Parameter(key, dist, args)
    for a in need:
        args[a] = v[a]
    if "std" in args and not args["std"] > 0:
        raise ScenarioError(f"{k}.std = {args['std']:g}: must be > 0")
    if "low" in args and not args["low"] < args["high"]:
        raise ScenarioError(f"{k}.low = {args['low']:g} must be below {k}.high = {args['high']:g}")
    if dist == "loguniform" and not args["low"] > 0:
        raise ScenarioError(f"{k}.low = {args['low']:g}: a loguniform distribution needs low > 0")
    return Parameter(key, dist, args)


# Interior quantiles tried besides the ends: a key that takes whole numbers only (sensors.seed)
# accepts a uniform's integer ends and refuses every draw in between.
PROBE_QUANTILES = (0.25, 0.3819660112501051, 0.5, 0.75)


def _probe(base: Scenario, full: dict, p: Parameter, k: str) -> None:
    """Refuse a parameter whose key or range the scenario would refuse, before anything runs:
    the ends of its support (or its 0.1 % and 99.9 % points) and points inside it, each applied
    to the base. A member beyond the probed ends (a normal's far tail) can still be refused at
    run time: it is reported as refused, and the campaign goes on."""
    if p.distribution == "choice":
        probes = p.args["values"]
    else:
        ends = [p.args["low"], p.args["high"]] if "low" in p.args else list(p.ppf(np.array([0.001, 0.999])))
        probes = ends + list(p.ppf(np.array(PROBE_QUANTILES)))
    inert = []  # per probe: the settings without effect that p.key lies under
    for v in probes:
        try:
            with warnings.catch_warnings(record=True) as seen:
                warnings.simplefilter("always", ScenarioWarning)
                member(base, full, [p], [v], None).compile(log_every=0)
        except (ScenarioError, ParameterError) as e:
            hint = ""
            x = _plain(v)
            if p.distribution != "choice" and isinstance(x, float) and x != round(x) and "integer" in str(e):
                hint = (f"; a {p.distribution} distribution draws every value in between, and this key takes whole "
                        f"numbers only: give distribution = \"choice\" with the integers to draw")
            raise ScenarioError(f"{k} ({p.key} = {show(x)}): {e}{hint}") from None
        inert.append([w.message for w in seen if isinstance(w.message, InertSetting)
                      and (p.key == w.message.setting or p.key.startswith((w.message.setting + ".",
                                                                            w.message.setting + "[")))])
    if all(inert):  # at every probe: whatever the value, every member alike
        raise ScenarioError(f"{k} ({p.key}): {inert[0][0]}, so varying {p.key} would change nothing (every member "
                            f"alike); vary a key that acts, or change [base] so that the setting does")
