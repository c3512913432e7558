"""Design requirements for tuning, with Simulink Design Optimization semantics.

A requirements file (TOML) holds an objective and constraints:

- ``[objective]``: weights of per-channel metrics (``disturbance_rmse``, ``state_rmse``,
  ``iae``, ``ise``, ``itae``, ``effort``, ``overshoot_pct``, ``settling_time``); a number
  weights every channel alike, a table ``{roll = .., altitude = ..}`` per channel.
- ``[[step]]``: a step-response envelope on a channel (rise time to a % of the step, settling
  time and band, maximum overshoot and undershoot, final value), turned into piecewise-linear
  upper and lower bounds. ``initial``/``final`` (default: the scenario's initial state and
  final reference) are in SI units: radians for roll, pitch and yaw, metres for altitude.
- ``[[bound]]``: piecewise-linear upper and/or lower bounds on any logged signal (``abs = true``
  bounds its magnitude).
- ``[[track]]``: signal tracking, ``weight`` x ISE between a signal and a reference curve
  (added to the objective).
- ``[scenario]``: an overlay applied to the scenario being tuned (e.g. sensor noise).
- ``[robust]``: uncertain parameters; every requirement must hold on each sample.
- ``[[margin]]``: stability margins of a channel's loop as implemented (``channel``,
  ``gain_margin_db`` and ``phase_margin_deg`` at least, ``sensitivity_peak`` at most), from
  :func:`qmadrc.analysis.design_margins` on the nominal vehicle; each is a constraint relative to
  the required value, (need - have) / need, beside the signal bounds.

Each bound segment becomes one constraint: the largest signed distance of the signal above an
upper bound (below a lower bound) over the segment's time span, feasible when <= 0, as SDO does.
Step-envelope distances are in units of the step size; signal-bound distances in the signal's
units divided by the bound's ``scale`` (default: the largest |bound value|).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import engine
from .channels import CHANNELS as CHANNEL_TABLE
from .errors import ScenarioError, show
from .metrics import METRIC_NAMES, STEP_METRICS, _trapezoid
from .scenario import Scenario, _choice, _profile, parse_toml, read_text
from .scenario import _number as _num
from .scenario import _take as _keys

CHANNELS = engine.CHANNELS
CHANNEL_SYMBOL = {c.name: c.symbol for c in CHANNEL_TABLE}
_REF_OF = {c.name: c.reference for c in CHANNEL_TABLE}
OBJECTIVE_METRICS = ("disturbance_rmse", "state_rmse", "iae", "ise", "itae", "effort", "overshoot_pct",
                     "settling_time")
_ANGLE = {c.name for c in CHANNEL_TABLE if c.angle}
DATA = Path(__file__).resolve().parent / "data"
PRESETS = {"paper": DATA / "requirements_paper.toml", "strict": DATA / "requirements_strict.toml"}


# [[margin]] keys: the requirement's range (low, high, low excluded). Gain and phase margins are
# lower limits, the sensitivity peak max |S| an upper one (qmadrc.analysis.design_margins).
MARGIN_LIMITS = {"gain_margin_db": (0.0, 100.0, True), "phase_margin_deg": (0.0, 180.0, True),
                 "sensitivity_peak": (1.0, 100.0, True)}


@dataclass(frozen=True)
class MarginSpec:
    """``[[margin]]``: stability margins of one channel's loop as implemented, at hover."""

    channel: str
    gain_margin_db: float | None = None
    phase_margin_deg: float | None = None
    sensitivity_peak: float | None = None

    def names(self) -> list[str]:
        out = []
        if self.gain_margin_db is not None:
            out.append(f"margin {self.channel}: gain margin >= {self.gain_margin_db:g} dB")
        if self.phase_margin_deg is not None:
            out.append(f"margin {self.channel}: phase margin >= {self.phase_margin_deg:g} deg")
        if self.sensitivity_peak is not None:
            out.append(f"margin {self.channel}: max |S| <= {self.sensitivity_peak:g}")
        return out

    def constraints(self, m: dict) -> list[float]:
        """Signed, feasible <= 0, relative to the required value (an unstable loop: 1e3)."""
        out = []
        for k, sign in (("gain_margin_db", 1.0), ("phase_margin_deg", 1.0), ("sensitivity_peak", -1.0)):
            need = getattr(self, k)
            if need is None:
                continue
            have = m[k]
            if not np.isfinite(have):
                out.append(-1.0 if (have > 0) == (sign > 0) else 1e3)
            else:
                out.append(sign * (need - have) / need)
        return out


@dataclass(frozen=True)
class Segment:
    """One edge of a piecewise-linear bound: signal vs the line (t0, v0)-(t1, v1)."""

    name: str
    signal: str
    kind: str  # "upper" or "lower"
    t0: float
    v0: float
    t1: float
    v1: float
    scale: float = 1.0
    offset: float = 0.0  # the signal is (y - offset) / scale (step envelopes normalise by the step)
    use_abs: bool = False

    def distance(self, t: np.ndarray, Y: np.ndarray, _cache: dict | None = None) -> np.ndarray:
        """Largest signed distance over the segment for each row of Y (N, T); > 0 violates.

        The samples inside [t0, t1] and the signal interpolated at t0 and t1 count. ``_cache``
        (one dict per (t, signals)) shares the normalised signal between the segments of one
        signal, scale and offset.
        """
        inside = np.flatnonzero((t >= self.t0) & (t <= self.t1))
        ends = np.stack([_interp_rows(t, Y, self.t0), _interp_rows(t, Y, self.t1)], axis=1)
        de = self._signed(self._normalise(ends), np.array([self.t0, self.t1]))
        out = np.maximum(de[:, 0], de[:, 1])
        if not inside.size:
            return out
        contiguous = inside[-1] - inside[0] + 1 == inside.size
        if self.v0 == self.v1 and contiguous and self.scale != 0:
            # A level bound. Rounding is monotone, so the largest distance comes from the
            # signal's extreme over the segment, normalised afterwards: max(y - v) = max(y) - v,
            # max(v - y) = v - min(y), and (y - offset) / scale keeps (scale > 0) or reverses
            # the order. The same value as normalising every sample, without the (N, T) passes.
            raw = Y[:, inside[0]:inside[-1] + 1]
            if self.use_abs:
                raw = np.abs(raw)
            e = raw.max(axis=1) if (self.kind == "upper") == (self.scale > 0) else raw.min(axis=1)
            n = (e - self.offset) / self.scale
            v = self.v0 + (self.v1 - self.v0) * 0.0
            return np.maximum(n - v if self.kind == "upper" else v - n, out)
        if contiguous:
            key = (id(Y), self.use_abs, self.offset, self.scale)
            full = _cache.get(key) if _cache is not None else None
            if full is None:
                full = self._normalise(Y)
                if _cache is not None:
                    _cache[key] = full
            mid = full[:, inside[0]:inside[-1] + 1]
            tm = t[inside[0]:inside[-1] + 1]
        else:
            mid = self._normalise(Y[:, inside])
            tm = t[inside]
        return np.maximum(self._signed(mid, tm).max(axis=1), out)

    def _normalise(self, ys: np.ndarray) -> np.ndarray:
        if self.use_abs:
            ys = np.abs(ys)
        return (ys - self.offset) / self.scale

    def _signed(self, ys: np.ndarray, ts: np.ndarray) -> np.ndarray:
        frac = (ts - self.t0) / (self.t1 - self.t0)
        b = self.v0 + (self.v1 - self.v0) * frac
        return ys - b if self.kind == "upper" else b - ys


def _interp_rows(t: np.ndarray, Y: np.ndarray, tq: float) -> np.ndarray:
    """Every row of Y (N, T) linearly interpolated at time tq (held beyond the ends, as np.interp)."""
    if tq <= t[0]:
        return Y[:, 0]
    if tq >= t[-1]:
        return Y[:, -1]
    i = int(np.searchsorted(t, tq, side="right")) - 1
    w = (tq - t[i]) / (t[i + 1] - t[i])
    return Y[:, i] * (1.0 - w) + Y[:, i + 1] * w


def _tables(key, v) -> list:
    """An array of tables ([[step]], [[bound]], [[track]])."""
    if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
        raise ScenarioError(f"{key} must be an array of tables ([[{key}]] in TOML), got {show(v)}")
    return v


def _signal(key, sig) -> str:
    if not isinstance(sig, str) or sig not in engine.COL or sig == "t":
        raise ScenarioError(f"{key} = {show(sig)}: not a logged signal; signals are {', '.join(engine.COLUMNS[1:])}")
    return sig


def _knots(key, v):
    return _profile(key, v, min_len=2)


@dataclass
class StepSpec:
    channel: str
    rise_time: float
    settling_time: float
    rise_pct: float = 80.0
    settling_pct: float = 2.0
    overshoot_pct: float = 10.0
    undershoot_pct: float = 5.0
    initial: float | None = None
    final: float | None = None
    step_time: float = 0.0


@dataclass
class Requirements:
    """Objective weights, constraint segments and tracking terms (see the module docstring)."""

    name: str = "custom"
    description: str = ""
    weights: dict = field(default_factory=dict)  # metric -> {channel: weight}
    steps: list = field(default_factory=list)
    bounds: list = field(default_factory=list)  # (signal, use_abs, upper knots, lower knots, scale)
    tracks: list = field(default_factory=list)  # (signal, times, values, weight)
    margins: list = field(default_factory=list)  # MarginSpec: stability margins of a channel's loop
    scenario_overlay: dict = field(default_factory=dict)
    robust: dict | None = None
    source: str = "<dict>"

    # --- loading --------------------------------------------------------------------------

    @classmethod
    def load(cls, path_or_preset) -> "Requirements":
        p = PRESETS.get(str(path_or_preset), Path(path_or_preset))
        if not Path(p).exists():
            raise ScenarioError(f"requirements file {str(p)!r} does not exist (presets: {', '.join(PRESETS)})")
        data = parse_toml(read_text(p, "requirements file"), str(p))
        try:
            return cls.from_dict(data, str(p))
        except ScenarioError as e:
            raise ScenarioError(f"{p}: {e}") from None

    @classmethod
    def from_dict(cls, d: dict, source: str = "<dict>") -> "Requirements":
        if not isinstance(d, dict):
            raise ScenarioError(f"requirements must be a table, got {show(d)}")
        _keys("requirements", d, {"name", "description", "objective", "step", "bound", "track", "scenario",
                                  "robust", "margin"})
        for k in ("name", "description"):
            if k in d and not isinstance(d[k], str):
                raise ScenarioError(f"{k} must be a string, got {show(d[k])}")
        req = cls(name=d.get("name", "custom"), description=d.get("description", ""), source=source)
        obj = d.get("objective", {})
        _keys("objective", obj, set(OBJECTIVE_METRICS))
        for metric, w in obj.items():
            if isinstance(w, dict):
                _keys(f"objective.{metric}", w, set(CHANNELS))
                req.weights[metric] = {ch: _num(f"objective.{metric}.{ch}", v, 0.0) for ch, v in w.items()}
            else:
                req.weights[metric] = {ch: _num(f"objective.{metric}", w, 0.0) for ch in CHANNELS}
        for i, s in enumerate(_tables("step", d.get("step", []))):
            key = f"step[{i}]"
            _keys(key, s, {"channel", "rise_time", "settling_time", "rise_pct", "settling_pct", "overshoot_pct",
                           "undershoot_pct", "initial", "final", "step_time"})
            _choice(f"{key}.channel", s.get("channel"), CHANNELS)
            for k in ("rise_time", "settling_time"):
                if k not in s:
                    raise ScenarioError(f"{key}.{k} is required")
            spec = StepSpec(
                channel=s["channel"], rise_time=_num(f"{key}.rise_time", s["rise_time"], 0.0, lo_open=True),
                settling_time=_num(f"{key}.settling_time", s["settling_time"], 0.0, lo_open=True),
                rise_pct=_num(f"{key}.rise_pct", s.get("rise_pct", 80.0), 0.0, 100.0, lo_open=True),
                settling_pct=_num(f"{key}.settling_pct", s.get("settling_pct", 2.0), 0.0, 100.0, lo_open=True),
                overshoot_pct=_num(f"{key}.overshoot_pct", s.get("overshoot_pct", 10.0), 0.0),
                undershoot_pct=_num(f"{key}.undershoot_pct", s.get("undershoot_pct", 5.0), 0.0),
                initial=_num(f"{key}.initial", s["initial"]) if "initial" in s else None,
                final=_num(f"{key}.final", s["final"]) if "final" in s else None,
                step_time=_num(f"{key}.step_time", s.get("step_time", 0.0), 0.0))
            if spec.settling_time < spec.rise_time:
                raise ScenarioError(f"{key}.settling_time = {spec.settling_time} must be >= rise_time = "
                                    f"{spec.rise_time}")
            req.steps.append(spec)
        for i, b in enumerate(_tables("bound", d.get("bound", []))):
            key = f"bound[{i}]"
            _keys(key, b, {"signal", "abs", "upper", "lower", "scale"})
            sig = _signal(f"{key}.signal", b.get("signal"))
            if "upper" not in b and "lower" not in b:
                raise ScenarioError(f"{key} needs upper and/or lower knots")
            up = _knots(f"{key}.upper", b["upper"]) if "upper" in b else []
            lo = _knots(f"{key}.lower", b["lower"]) if "lower" in b else []
            use_abs = b.get("abs", False)
            if not isinstance(use_abs, bool):
                raise ScenarioError(f"{key}.abs must be true or false, got {use_abs!r}")
            scale = b.get("scale")
            if scale is not None:
                scale = _num(f"{key}.scale", scale, 0.0, lo_open=True)
            else:
                scale = max(abs(v) for _, v in up + lo)
                if scale == 0.0:
                    raise ScenarioError(f"{key}: every knot is 0, so give a 'scale' (the signal size that "
                                        f"counts as a unit of violation)")
            req.bounds.append((sig, use_abs, up, lo, scale))
        for i, tr in enumerate(_tables("track", d.get("track", []))):
            key = f"track[{i}]"
            _keys(key, tr, {"signal", "times", "values", "weight"})
            sig = _signal(f"{key}.signal", tr.get("signal"))
            ts, vs = tr.get("times"), tr.get("values")
            if not isinstance(ts, list) or not isinstance(vs, list) or len(ts) != len(vs) or len(ts) < 2:
                raise ScenarioError(f"{key}: times and values must be lists of one length >= 2")
            ts = [_num(f"{key}.times[{j}]", v, 0.0) for j, v in enumerate(ts)]
            if any(b < a for a, b in zip(ts, ts[1:])):
                raise ScenarioError(f"{key}.times must be non-decreasing")
            req.tracks.append((sig, np.array(ts), np.array([_num(f"{key}.values[{j}]", v) for j, v in enumerate(vs)]),
                               _num(f"{key}.weight", tr.get("weight", 1.0), 0.0)))
        for i, mg in enumerate(_tables("margin", d.get("margin", []))):
            key = f"margin[{i}]"
            _keys(key, mg, {"channel", *MARGIN_LIMITS})
            _choice(f"{key}.channel", mg.get("channel"), CHANNELS)
            given = {k: _num(f"{key}.{k}", mg[k], *MARGIN_LIMITS[k]) for k in MARGIN_LIMITS if k in mg}
            if not given:
                raise ScenarioError(f"{key} needs at least one of {', '.join(MARGIN_LIMITS)}")
            req.margins.append(MarginSpec(mg["channel"], **given))
        overlay = d.get("scenario", {})
        if not isinstance(overlay, dict):
            raise ScenarioError("[scenario] must be a table (a partial scenario, as in a scenario file)")
        try:
            Scenario.from_dict(overlay)
        except ScenarioError as e:
            raise ScenarioError(f"[scenario]: {e}") from None
        req.scenario_overlay = overlay
        if "robust" in d:
            r = d["robust"]
            _keys("robust", r, {"samples", "seed", "method", "aggregate", "ranges"})
            method = r.get("method", "lhs")
            _choice("robust.method", method, ("lhs", "random", "corners"))
            agg = r.get("aggregate", "mean")
            _choice("robust.aggregate", agg, ("mean", "max"))
            ranges = r.get("ranges", {})
            if not isinstance(ranges, dict) or not ranges:
                raise ScenarioError("robust.ranges must be a table of \"section.key\" = [low, high]")
            rr = {}
            for k, v in ranges.items():
                if not (isinstance(v, list) and len(v) == 2):
                    raise ScenarioError(f"robust.ranges.{k} must be [low, high]")
                lo, hi = _num(f"robust.ranges.{k}[0]", v[0]), _num(f"robust.ranges.{k}[1]", v[1])
                if hi < lo:
                    raise ScenarioError(f"robust.ranges.{k}: low {lo} > high {hi}")
                rr[k] = (lo, hi)
            n = _num("robust.samples", r.get("samples", 8), 1, 1000, integer=True)
            req.robust = {"samples": n,
                          "seed": _num("robust.seed", r.get("seed", 0), 0, 2**32 - 1, integer=True), "method": method,
                          "aggregate": agg, "ranges": rr}
        active = any(w for ws in req.weights.values() for w in ws.values()) or any(t[3] for t in req.tracks)
        if not req.steps and not req.bounds and not active:
            raise ScenarioError("requirements: nothing to optimise (no objective, step, bound or track)")
        return req

    # --- compile against a scenario --------------------------------------------------------

    def segments(self, scenario) -> list[Segment]:
        """Every constraint edge, with step envelopes resolved against the scenario."""
        t_end = scenario.simulation.duration
        for metric in STEP_METRICS:
            for ch, w in self.weights.get(metric, {}).items():
                ref = _REF_OF[ch]
                if w and len(set(scenario.reference.values(ref))) > 1:
                    raise ScenarioError(f"objective.{metric}.{ch}: the {ch} reference follows a profile "
                                        f"(reference.{ref}_profile), so it has no step {metric}; weight a "
                                        f"tracking metric (iae, ise, itae) instead")
        out = []
        for i, s in enumerate(self.steps):
            sym = CHANNEL_SYMBOL[s.channel]
            y0 = s.initial if s.initial is not None else scenario.initial[engine.L.STATE_NAMES.index(sym)]
            if s.final is not None:
                yf = s.final
            else:
                ref = scenario.reference
                key = {"roll": "roll_deg", "pitch": "pitch_deg", "yaw": "yaw_deg", "altitude": "altitude"}[s.channel]
                _, vals = ref.knots(key)
                yf = float(vals[-1])
            step = yf - y0
            if step == 0:
                raise ScenarioError(f"step[{i}] ({s.channel}): the step from {y0} to {yf} has zero size")
            t0 = s.step_time
            tr, ts = t0 + s.rise_time, t0 + s.settling_time
            if ts >= t_end:
                raise ScenarioError(f"step[{i}] ({s.channel}): settling time ends at {ts} s, after the "
                                    f"simulation ({t_end} s)")
            base = f"step {s.channel}"
            # Normalised by the (signed) step, a falling step has the same envelope as a rising one.
            kw = dict(signal=sym, scale=step, offset=y0)
            out += [Segment(f"{base}: overshoot <= {s.overshoot_pct:g}%", kind="upper", t0=t0,
                            v0=1 + s.overshoot_pct / 100, t1=ts, v1=1 + s.overshoot_pct / 100, **kw),
                    Segment(f"{base}: settled within {s.settling_pct:g}% (upper)", kind="upper", t0=ts,
                            v0=1 + s.settling_pct / 100, t1=t_end, v1=1 + s.settling_pct / 100, **kw),
                    Segment(f"{base}: undershoot <= {s.undershoot_pct:g}%", kind="lower", t0=t0,
                            v0=-s.undershoot_pct / 100, t1=tr, v1=-s.undershoot_pct / 100, **kw),
                    Segment(f"{base}: {s.rise_pct:g}% rise by {s.rise_time:g} s", kind="lower", t0=tr,
                            v0=s.rise_pct / 100, t1=ts, v1=s.rise_pct / 100, **kw),
                    Segment(f"{base}: settled within {s.settling_pct:g}% (lower)", kind="lower", t0=ts,
                            v0=1 - s.settling_pct / 100, t1=t_end, v1=1 - s.settling_pct / 100, **kw)]
        for i, (sig, use_abs, up, lo, scale) in enumerate(self.bounds):
            if min(k[0] for k in up + lo) >= t_end:
                raise ScenarioError(f"bound[{i}] ({sig}): every knot lies at or after the end of the "
                                    f"simulation ({t_end} s)")
            for kind, knots in (("upper", up), ("lower", lo)):
                for (ta, va), (tb, vb) in zip(knots, knots[1:]):
                    if tb <= ta or ta >= t_end:
                        continue
                    t1 = min(tb, t_end)
                    v1 = va + (vb - va) * (t1 - ta) / (tb - ta)
                    label = f"|{sig}|" if use_abs else sig
                    out.append(Segment(f"{label} {kind} bound [{ta:g}, {t1:g}] s", signal=sig, kind=kind,
                                       t0=ta, v0=va / scale, t1=t1, v1=v1 / scale, scale=scale, use_abs=use_abs))
        return [s for s in out if s.t1 > s.t0]

    def signals_needed(self, segments) -> set:
        return {s.signal for s in segments} | {t[0] for t in self.tracks}

    def evaluate(self, segments, t, signals: dict, metrics: np.ndarray):
        """(objective (N,), constraints (N, m)) for N runs.

        ``signals[name]`` is (N, T) on times ``t``; ``metrics`` is (N, 4, NMET).
        """
        N = metrics.shape[0]
        obj = np.zeros(N)
        # A response that never rises or settles within the run counts as doing so at its end.
        metrics = metrics.copy()
        for name in ("rise_time", "settling_time"):
            col = metrics[:, :, METRIC_NAMES.index(name)]
            col[np.isnan(col)] = t[-1] - t[0]
        for metric, w in self.weights.items():
            j = METRIC_NAMES.index(metric)
            for ch, wc in w.items():
                if wc:
                    obj += wc * metrics[:, CHANNELS.index(ch), j]
        for sig, ts, vs, wt in self.tracks:
            ref = np.interp(t, ts, vs)
            obj += wt * _trapezoid((signals[sig] - ref) ** 2, t, axis=1)
        cons = np.empty((N, len(segments)))
        shared: dict = {}
        for j, s in enumerate(segments):
            cons[:, j] = s.distance(t, signals[s.signal], shared)
        return obj, cons
