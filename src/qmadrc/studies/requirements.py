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
  bounds its magnitude: two bounds, y <= b and y >= -b).
- ``[[phase_plane]]``: piecewise-linear bounds on one signal as a function of another (e.g. the
  descent rate dz against the height z of a landing).
- ``[[monotonic]]``: a signal that must not fall (or rise) over a time window.
- ``[[track]]``: signal tracking, ``weight`` x the integral of the squared error between a signal
  and a reference curve, divided by the reference's largest magnitude squared (added to the objective).
- ``[scenario]``: an overlay applied to the scenario being tuned (e.g. sensor noise).
- ``[robust]``: uncertain parameters; every requirement must hold on each sample.
- ``[[margin]]``: stability margins of a channel's loop as implemented (``channel``,
  ``gain_margin_db`` and ``phase_margin_deg`` at least, ``sensitivity_peak`` at most), from
  :func:`qmadrc.analysis.design_margins` on the nominal vehicle; each is a constraint relative to
  the required value, (need - have) / need, beside the signal bounds.

Each bound edge becomes one constraint: the largest signed distance of the signal above an
upper bound (below a lower bound) over the edge's time span, feasible when <= its tolerance,
as SDO does. ``semantics = "sdo"`` (the default): in the signal's own units, with a raw
``tolerance`` per requirement (default :data:`SDO_TOLERANCE`). ``semantics = "normalised"``
(ours, the form before SDO's): step-envelope distances in units of the step, signal bounds in
units of their ``scale``, one tolerance of 1e-4, the settling edges to the end of the run and an
``abs`` bound as one constraint on the magnitude.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit

from ..sim import engine
from ..blocks.channels import CHANNELS as CHANNEL_TABLE
from ..errors import ScenarioError, ScenarioWarning, show
from ..config.fields import (Key, Table, array_of_tables, choice_key, flag_key, knots, number, number_key, string_key, take,
                             value_key)
from ..sim.metrics import METRIC_NAMES, STEP_METRICS, trapezoid
from ..config import DATA
from ..config.scenario import Scenario, parse_toml, read_text

CHANNELS = engine.CHANNELS
CHANNEL_SYMBOL = {c.name: c.symbol for c in CHANNEL_TABLE}
_REF_OF = {c.name: c.reference for c in CHANNEL_TABLE}
OBJECTIVE_METRICS = ("disturbance_rmse", "state_rmse", "iae", "ise", "itae", "effort", "overshoot_pct",
                     "settling_time")
_ANGLE = {c.name for c in CHANNEL_TABLE if c.angle}
PRESETS = {"paper": DATA / "requirements_paper.toml", "strict": DATA / "requirements_strict.toml"}


# [[margin]] keys: the requirement's range (low, high, low excluded). Gain and phase margins are
# lower limits, the sensitivity peak max |S| an upper one (qmadrc.analysis.design_margins).
MARGIN_LIMITS = {"gain_margin_db": (0.0, 100.0, True), "phase_margin_deg": (0.0, 180.0, True),
                 "sensitivity_peak": (1.0, 100.0, True)}


@dataclass(frozen=True)
class MarginSpec:
    """``[[margin]]``: stability margins of one channel's loop as implemented, at hover.

    Parameters
    ----------
    channel : str
        roll, pitch, yaw or altitude.
    gain_margin_db : float or None, default None
        The least gain margin, dB (None: not required).
    phase_margin_deg : float or None, default None
        The least phase margin, deg.
    sensitivity_peak : float or None, default None
        The largest sensitivity peak max |S| (> 1).
    """

    channel: str
    gain_margin_db: float | None = None
    phase_margin_deg: float | None = None
    sensitivity_peak: float | None = None

    def names(self) -> list[str]:
        """The constraints' names, one per margin required, in :meth:`constraints`' order.

        Returns
        -------
        list of str
            e.g. ``"margin roll: gain margin >= 6 dB"``.
        """
        out = []
        if self.gain_margin_db is not None:
            out.append(f"margin {self.channel}: gain margin >= {self.gain_margin_db:g} dB")
        if self.phase_margin_deg is not None:
            out.append(f"margin {self.channel}: phase margin >= {self.phase_margin_deg:g} deg")
        if self.sensitivity_peak is not None:
            out.append(f"margin {self.channel}: max |S| <= {self.sensitivity_peak:g}")
        return out

    def constraints(self, m: dict) -> list[float]:
        """Signed, feasible <= 0, relative to the required value (an unstable loop: 1e3).

        Parameters
        ----------
        m : dict
            The channel's margins (:func:`qmadrc.analysis.design_margins`): ``gain_margin_db``,
            ``phase_margin_deg``, ``sensitivity_peak``. A non-finite value gives -1.0 (met) for
            an infinite gain or phase margin and 1e3 otherwise (an infinite peak, a NaN).

        Returns
        -------
        list of float
            (need - have) / need per margin required (the opposite sign for the sensitivity
            peak, an upper limit), in :meth:`names`' order.
        """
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


# Rows of the compiled constraint table (see constraint_distances): one row per constraint.
EDGE, PHASE, MONOTONIC = 0, 1, 2
NTAB = 11  # type, y column, x column, sign, abs, offset, scale, t0 (x0), v0, t1 (x1), v1
NO_SAMPLE = -1.0e3  # a phase-plane edge whose x span the trajectory never enters: met


@dataclass(frozen=True)
class Segment:
    """One constraint: an edge of a bound, a phase-plane edge or a monotonic window.

    ``kind`` "upper" / "lower": the signal (with ``use_abs`` its magnitude, then
    ``(y - offset) / scale``) against the line (t0, v0)-(t1, v1); with ``xsignal`` the line is
    in the phase plane, over x = xsignal in [t0, t1]. ``kind`` "increasing" / "decreasing": the
    signal must not fall (rise) over [t0, t1]. ``tol``: the largest value that counts as met,
    in the constraint's units.

    Parameters
    ----------
    name : str
        The constraint's name, in reports and figures.
    signal : str
        The constrained logged signal (a column of ``qmadrc.engine.COLUMNS``).
    kind : str
        "upper", "lower", "increasing" or "decreasing".
    t0, v0, t1, v1 : float
        The line's ends: times in s (x values for a phase-plane edge) and values in the
        constraint's units; for a monotonic window only ``t0``, ``t1`` count.
    scale : float, default 1.0
        Normalised semantics: the signal is divided by it.
    offset : float, default 0.0
        Normalised semantics: subtracted from the signal before the scaling.
    use_abs : bool, default False
        Normalised semantics: bound the signal's magnitude.
    tol : float, default 1e-3
        The largest distance that counts as met.
    xsignal : str or None, default None
        A phase-plane edge's x signal; None for a bound against time.
    """

    name: str
    signal: str
    kind: str
    t0: float
    v0: float
    t1: float
    v1: float
    scale: float = 1.0
    offset: float = 0.0  # normalised semantics: the signal is (y - offset) / scale
    use_abs: bool = False  # normalised semantics only: |y| (SDO semantics mirror the bound instead)
    tol: float = 1e-3
    xsignal: str | None = None

    @property
    def time_bound(self) -> bool:
        """A bound on a signal against time (drawn on its time plot)."""
        return self.xsignal is None and self.kind in ("upper", "lower")

    def row(self, col) -> list:
        """This constraint's row of the compiled table; ``col`` maps a signal to its column.

        Parameters
        ----------
        col : dict
            {signal name: row index in the signal array :func:`constraint_distances` reads}.

        Returns
        -------
        list of float
            ``NTAB`` numbers: type, y column, x column, sign, abs, offset, scale, t0, v0, t1, v1.
        """
        typ = PHASE if self.xsignal is not None else MONOTONIC if self.kind in ("increasing", "decreasing") else EDGE
        sign = 1.0 if self.kind in ("upper", "increasing") else -1.0
        return [typ, col[self.signal], col[self.xsignal] if self.xsignal else 0, sign, float(self.use_abs),
                self.offset, self.scale, self.t0, self.v0, self.t1, self.v1]

    def distance(self, t: np.ndarray, Y: np.ndarray) -> np.ndarray:
        """Largest signed distance over the segment for each row of Y (N, T); > 0 violates.

        Every sample inside [t0, t1] counts, and the signal linearly interpolated at t0 and t1
        (held beyond the samples): the largest distance of the piecewise-linear signal from the
        line, wherever it falls between samples. For a phase-plane edge Y is (N, 2, T): y, x.

        Parameters
        ----------
        t : array_like
            (T,) sample times, s.
        Y : array_like
            (N, T) the signal of N runs; (N, 2, T) for a phase-plane edge.

        Returns
        -------
        numpy.ndarray
            (N,) the largest signed distance of each run, in the constraint's units.
        """
        t = np.ascontiguousarray(t, dtype=float)
        Y = np.asarray(Y, dtype=float)
        tab = np.array([self.row({self.signal: 0, self.xsignal: 1})], dtype=float)
        out = np.empty(Y.shape[0])
        one = np.empty(1)
        for i in range(Y.shape[0]):
            y = np.ascontiguousarray(Y[i].reshape(-1, len(t)))
            constraint_distances(t, y, len(t), tab, one)
            out[i] = one[0]
        return out


@njit(cache=True, error_model="numpy")
def _interp(t, Y, col, n, tq):
    """Y[col] linearly interpolated at tq over the first n samples, held beyond them."""
    if tq <= t[0]:
        return Y[col, 0]
    if tq >= t[n - 1]:
        return Y[col, n - 1]
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if t[mid] <= tq:
            lo = mid
        else:
            hi = mid
    w = (tq - t[lo]) / (t[hi] - t[lo])
    return Y[col, lo] * (1.0 - w) + Y[col, hi] * w


@njit(cache=True, error_model="numpy")
def _first(t, n, tq):
    """Index of the first of the n samples at or after tq (n if none)."""
    lo, hi = 0, n
    while lo < hi:
        mid = (lo + hi) // 2
        if t[mid] < tq:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, error_model="numpy")
def _value(y, use_abs, offset, scale):
    if use_abs != 0.0:
        y = abs(y)
    return (y - offset) / scale


@njit(cache=True, error_model="numpy")
def constraint_distances(t, Y, n, tab, out):
    """Every constraint of ``tab`` (rows of ``Segment.row``) on the first n samples of Y (signals, T).

    Compiled, so that a 1 kHz run's requirements cost a fraction of its simulation; one signal
    per row of Y, so that an edge reads its samples contiguously.

    Parameters
    ----------
    t : numpy.ndarray
        (T,) sample times.
    Y : numpy.ndarray
        (signals, T): the columns ``tab`` names.
    n : int
        Samples to read (the first ``n``).
    tab : numpy.ndarray
        (m, NTAB) constraint table.
    out : numpy.ndarray
        (m,), written: each constraint's largest signed distance (> 0 violates).
    """
    m = tab.shape[0]
    hi = np.empty(m)
    lo = np.empty(m)
    for j in range(m):
        typ = int(tab[j, 0])
        cy = int(tab[j, 1])
        sg = tab[j, 3]
        ua, off, sc = tab[j, 4], tab[j, 5], tab[j, 6]
        a0, v0, a1, v1 = tab[j, 7], tab[j, 8], tab[j, 9], tab[j, 10]
        if typ == EDGE:
            best = sg * (_value(_interp(t, Y, cy, n, a0), ua, off, sc) - v0)
            d = sg * (_value(_interp(t, Y, cy, n, a1), ua, off, sc) - v1)
            if d > best:
                best = d
            i = _first(t, n, a0)
            if v0 == v1:
                # A level edge: the signal's extremes over the edge decide, and the upper and lower
                # edges of one window (an envelope's band, a mirrored abs bound) share one pass.
                # (y - offset) / scale keeps (scale > 0) or reverses (< 0) the order of y.
                mx, mn = -np.inf, np.inf
                shared = False
                for q in range(j):
                    if (tab[q, 0] == EDGE and tab[q, 1] == tab[j, 1] and tab[q, 4] == ua and tab[q, 7] == a0
                            and tab[q, 9] == a1 and tab[q, 8] == tab[q, 10]):
                        mx, mn = hi[q], lo[q]
                        shared = True
                        break
                if not shared:
                    while i < n and t[i] <= a1:
                        y = Y[cy, i]
                        if ua != 0.0:
                            y = abs(y)
                        if y > mx:
                            mx = y
                        if y < mn:
                            mn = y
                        i += 1
                hi[j], lo[j] = mx, mn
                if mx >= mn:  # some sample inside
                    e = mx if (sg > 0) == (sc > 0) else mn
                    d = sg * ((e - off) / sc - v0)
                    if d > best:
                        best = d
            else:
                hi[j], lo[j] = np.nan, np.nan
                k = (v1 - v0) / (a1 - a0)
                while i < n and t[i] <= a1:
                    d = sg * (_value(Y[cy, i], ua, off, sc) - (v0 + k * (t[i] - a0)))
                    if d > best:
                        best = d
                    i += 1
        elif typ == PHASE:
            hi[j], lo[j] = np.nan, np.nan
            cx = int(tab[j, 2])
            k = (v1 - v0) / (a1 - a0)
            best = NO_SAMPLE
            for i in range(n):
                x = Y[cx, i]
                if a0 <= x <= a1:
                    d = sg * (Y[cy, i] - (v0 + k * (x - a0)))
                    if d > best:
                        best = d
        else:
            # The largest fall below an earlier value (increasing) or rise above it (decreasing).
            hi[j], lo[j] = np.nan, np.nan
            best = 0.0
            i = _first(t, n, a0)
            ext = Y[cy, i] if i < n else 0.0
            while i < n and t[i] <= a1:
                y = Y[cy, i]
                if sg > 0:
                    ext = max(ext, y)
                    d = ext - y
                else:
                    ext = min(ext, y)
                    d = y - ext
                if d > best:
                    best = d
                i += 1
        out[j] = best


@njit(cache=True, error_model="numpy")
def tracking_integrals(t, Y, n, cols, ref, out):
    """Integral (trapezoid) of (Y[cols[j]] - ref[j])^2 over the first n samples, for each j.

    Parameters
    ----------
    t : numpy.ndarray
        (T,) sample times.
    Y : numpy.ndarray
        (signals, T).
    n : int
        Samples to read.
    cols : numpy.ndarray
        (k,) integer rows of ``Y``, one per tracking term.
    ref : numpy.ndarray
        (k, T): each term's reference at the sample times.
    out : numpy.ndarray
        (k,), written: the integrals.
    """
    for j in range(cols.shape[0]):
        c = cols[j]
        acc = 0.0
        e0 = Y[c, 0] - ref[j, 0]
        for i in range(1, n):
            e1 = Y[c, i] - ref[j, i]
            acc += 0.5 * (t[i] - t[i - 1]) * (e0 * e0 + e1 * e1)
            e0 = e1
        out[j] = acc


def _signal(key, sig) -> str:
    if not isinstance(sig, str) or sig not in engine.COL or sig == "t":
        raise ScenarioError(f"{key} = {show(sig)}: not a logged signal; signals are {', '.join(engine.COLUMNS[1:])}")
    return sig


def _knots(key, v):
    return knots(key, v, min_len=2)


SEMANTICS = ("sdo", "normalised")
SDO_TOLERANCE = 1e-3  # default raw tolerance of a requirement (see docs/tuning.md: not confirmed as SDO's)
NORMALISED_TOLERANCE = 1e-4  # the normalised semantics' tolerance, in units of the step or the bound's scale
SETTLING_EDGE = 1.5  # the last settling edge ends 1.5 x settling_time after the step (MathWorks' stepspec)


@dataclass
class StepSpec:
    """``[[step]]``: a step-response envelope on one channel (the keys of STEP_TABLE).

    Parameters
    ----------
    channel : str
        roll, pitch, yaw or altitude.
    rise_time : float
        Time after ``step_time`` to reach ``rise_pct`` of the step, s.
    settling_time : float
        Time after ``step_time`` to settle within ``settling_pct``, s.
    rise_pct : float, default 80.0
        The rise level, % of the step.
    settling_pct : float, default 2.0
        The settling band, +- % of the step.
    overshoot_pct : float, default 10.0
        The largest overshoot, % of the step.
    undershoot_pct : float, default 5.0
        The largest undershoot, % of the step.
    initial : float or None, default None
        The value before the step, SI units (rad, m); None: the scenario's initial state.
    final : float or None, default None
        The value after it, SI units; None: the final reference.
    step_time : float, default 0.0
        When the step starts, s.
    tolerance : float or None, default None
        The largest distance that counts as met (semantics "sdo"); None: the file's.
    """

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
    tolerance: float | None = None


@dataclass
class BoundSpec:
    """``[[bound]]``: piecewise-linear bounds on a logged signal against time.

    Parameters
    ----------
    signal : str
        The bounded logged signal.
    use_abs : bool
        Bound the signal's magnitude.
    upper, lower : list of (float, float)
        The bounds' [t, value] knots (t in s, values in the signal's units); empty for none.
    scale : float
        Normalised semantics: the signal size that counts as one unit (1.0 with "sdo").
    tolerance : float or None, default None
        The largest distance that counts as met (semantics "sdo"); None: the file's.
    """

    signal: str
    use_abs: bool
    upper: list
    lower: list
    scale: float
    tolerance: float | None = None


@dataclass
class PhasePlaneSpec:
    """``[[phase_plane]]``: piecewise-linear bounds on one signal as a function of another.

    Parameters
    ----------
    x : str
        The signal along the plane's x axis.
    y : str
        The bounded signal.
    upper, lower : list of (float, float)
        The bounds' [x, y] knots, x increasing; empty for none.
    tolerance : float or None, default None
        The largest distance that counts as met (semantics "sdo"); None: the file's.
    """

    x: str
    y: str
    upper: list
    lower: list
    tolerance: float | None = None


@dataclass
class MonotonicSpec:
    """``[[monotonic]]``: a signal that must not fall (or rise) over a time window.

    Parameters
    ----------
    signal : str
        The logged signal.
    direction : str
        "increasing" (must not fall) or "decreasing" (must not rise).
    start : float
        The window's start, s.
    end : float or None
        The window's end, s; None: the run's end.
    tolerance : float or None, default None
        The largest distance that counts as met (semantics "sdo"); None: the file's.
    """

    signal: str
    direction: str
    start: float
    end: float | None
    tolerance: float | None = None


def _xy_knots(key, v):
    """[x, y] knots of a phase-plane bound: at least two, x strictly increasing."""
    if not isinstance(v, list) or len(v) < 2:
        raise ScenarioError(f"{key} must be a list of at least 2 [x, y] pairs, got {show(v)}")
    out = []
    for i, p in enumerate(v):
        if not isinstance(p, list) or len(p) != 2:
            raise ScenarioError(f"{key}[{i}] must be a pair [x, y], got {show(p)}")
        out.append((number(f"{key}[{i}][0]", p[0]), number(f"{key}[{i}][1]", p[1])))
    for i, (a, b) in enumerate(zip(out, out[1:])):
        if b[0] <= a[0]:
            raise ScenarioError(f"{key}[{i + 1}][0] = {b[0]:g}: x must increase (previous {a[0]:g})")
    return out


def _band(key, x, upper, lower) -> None:
    """Refuse a band that is empty somewhere (every design would be infeasible). Both bounds are
    piecewise linear in ``x`` (a time bound may jump: two knots at one time), so comparing each
    pair of overlapping edges at the ends of their common span decides."""
    def edges(knots):
        return [(a, b) for a, b in zip(knots, knots[1:]) if b[0] > a[0]]

    def at(e, xq):
        (x0, y0), (x1, y1) = e
        return y0 + (y1 - y0) * (xq - x0) / (x1 - x0)

    for eu in edges(upper):
        for el in edges(lower):
            a, b = max(eu[0][0], el[0][0]), min(eu[1][0], el[1][0])
            for xq in (a, b) if a <= b else ():
                up, lo = at(eu, xq), at(el, xq)
                if lo > up:
                    raise ScenarioError(
                        f"{key}: the band is empty at {x} = {xq:g}, where the lower bound ({lo:g}) is above the "
                        f"upper bound ({up:g}); the lower bound must be <= the upper bound wherever both are given")


def _weights(key, v) -> dict:
    """An objective weight: a number (every channel) or a table of channels, each >= 0, in the
    order given (the objective adds them in that order)."""
    if isinstance(v, dict):
        take(key, v, set(CHANNELS))
        return {ch: number(f"{key}.{ch}", w, 0.0) for ch, w in v.items()}
    return {ch: number(key, v, 0.0) for ch in CHANNELS}


def _times(key, v) -> list:
    if not isinstance(v, list):
        raise ScenarioError(f"{key} must be a list of numbers, got {show(v)}")
    return [number(f"{key}[{j}]", x, 0.0) for j, x in enumerate(v)]


def _values(key, v) -> list:
    if not isinstance(v, list):
        raise ScenarioError(f"{key} must be a list of numbers, got {show(v)}")
    return [number(f"{key}[{j}]", x) for j, x in enumerate(v)]


def _ranges(key, v) -> dict:
    """robust.ranges: "section.key" = [low, high], low <= high."""
    if not isinstance(v, dict) or not v:
        raise ScenarioError(f"{key} must be a table of \"section.key\" = [low, high]")
    out = {}
    for k, r in v.items():
        if not (isinstance(r, list) and len(r) == 2):
            raise ScenarioError(f"{key}.{k} must be [low, high]")
        lo, hi = number(f"{key}.{k}[0]", r[0]), number(f"{key}.{k}[1]", r[1])
        if hi < lo:
            raise ScenarioError(f"{key}.{k}: low {lo} > high {hi}")
        out[k] = (lo, hi)
    return out


_SIGNAL = "a logged signal (qmadrc.engine.COLUMNS)"
_TOL_DOC = "the largest distance that counts as met, in the signal's units (semantics = 'sdo' only)"


def _tolerance_key() -> Key:
    return number_key("tolerance", None, _TOL_DOC, lo=0.0)


# The keys of a requirements file, table by table: each key's default, range and meaning. The
# sub-tables ([objective], [[step]], ...) are read by their own tables below.
TOP_TABLE = Table("requirements", [
    string_key("name", "custom", "the requirements' name (reports and figures)"),
    string_key("description", "", "free text"),
    choice_key("semantics", "sdo", SEMANTICS, "sdo: Simulink Design Optimization's constraints in signal units; "
               "normalised: in units of the step or the bound's scale"),
    number_key("tolerance", None, f"the default tolerance of every requirement (semantics = 'sdo'; default "
               f"{SDO_TOLERANCE:g})", lo=0.0),
])
SUBTABLES = ("objective", "step", "bound", "track", "scenario", "robust", "margin", "phase_plane", "monotonic")
OBJECTIVE_TABLE = Table("objective", [
    Key(m, None, lambda k, v, cur: _weights(k, v), doc="weight, >= 0: a number for every channel or a table "
        "{roll, pitch, yaw, altitude}") for m in OBJECTIVE_METRICS])
STEP_TABLE = Table("step", [
    choice_key("channel", None, CHANNELS, "the channel whose step response is bounded",
               required=f"one of {', '.join(CHANNELS)}"),
    number_key("rise_time", None, "time after step_time to reach rise_pct of the step, s", required="a time > 0 s",
               lo=0.0, lo_open=True),
    number_key("settling_time", None, "time after step_time to settle within settling_pct, s (> rise_time)",
               required="a time > 0 s", lo=0.0, lo_open=True),
    number_key("rise_pct", 80.0, "the rise level, % of the step (< 100 - settling_pct)", lo=0.0, hi=100.0,
               lo_open=True),
    number_key("settling_pct", 2.0, "the settling band, +- % of the step", lo=0.0, hi=100.0, lo_open=True),
    number_key("overshoot_pct", 10.0, "the largest overshoot, % of the step (> settling_pct)", lo=0.0),
    number_key("undershoot_pct", 5.0, "the largest undershoot, % of the step", lo=0.0),
    number_key("initial", None, "the value before the step, SI units (default: the scenario's initial state)"),
    number_key("final", None, "the value after it, SI units (default: the final reference)"),
    number_key("step_time", 0.0, "when the step starts, s", lo=0.0),
    _tolerance_key(),
])
BOUND_TABLE = Table("bound", [
    value_key("signal", lambda k, v: _signal(k, v), doc="the bounded signal", required=_SIGNAL),
    flag_key("abs", False, "bound the signal's magnitude (semantics = 'sdo': upper knots only)"),
    value_key("upper", _knots, doc="[t, value] knots of the upper bound (at least 2)"),
    value_key("lower", _knots, doc="[t, value] knots of the lower bound (at least 2)"),
    number_key("scale", None, "semantics = 'normalised': the signal size that counts as one unit of violation "
               "(default: the knots' largest magnitude)", lo=0.0, lo_open=True),
    _tolerance_key(),
])
TRACK_TABLE = Table("track", [
    value_key("signal", lambda k, v: _signal(k, v), doc="the tracking signal", required=_SIGNAL),
    value_key("times", _times, doc="the reference's knot times, s, non-decreasing", required="a list of times >= 0"),
    value_key("values", _values, doc="the reference's values at those times", required="a list of numbers"),
    number_key("weight", 1.0, "the term's weight in the objective", lo=0.0),
    flag_key("normalize", None, "divide by the reference's largest magnitude squared (default: with semantics = "
             "'sdo')"),
])
PHASE_PLANE_TABLE = Table("phase_plane", [
    value_key("x", lambda k, v: _signal(k, v), doc="the signal along the plane's x axis", required=_SIGNAL),
    value_key("y", lambda k, v: _signal(k, v), doc="the bounded signal", required=_SIGNAL),
    value_key("upper", lambda k, v: _xy_knots(k, v), doc="[x, y] knots of the upper bound, x increasing"),
    value_key("lower", lambda k, v: _xy_knots(k, v), doc="[x, y] knots of the lower bound, x increasing"),
    _tolerance_key(),
])
MONOTONIC_TABLE = Table("monotonic", [
    value_key("signal", lambda k, v: _signal(k, v), doc="the signal", required=_SIGNAL),
    choice_key("direction", "increasing", ("increasing", "decreasing"), "must not fall (increasing) or rise"),
    number_key("start", 0.0, "the window's start, s", lo=0.0),
    number_key("end", None, "the window's end, s (> start; default: the run's end)", lo=0.0),
    _tolerance_key(),
])
MARGIN_TABLE = Table("margin", [
    choice_key("channel", None, CHANNELS, "the channel whose loop is analysed", required=f"one of {', '.join(CHANNELS)}"),
    *(number_key(k, None, doc, lo=lo, hi=hi, lo_open=open_) for (k, (lo, hi, open_)), doc in zip(
        MARGIN_LIMITS.items(), ("the least gain margin, dB", "the least phase margin, deg",
                                "the largest sensitivity peak max |S|"))),
])
ROBUST_TABLE = Table("robust", [
    number_key("samples", 8, "samples of the uncertain parameters", lo=1, hi=1000, integer=True),
    number_key("seed", 0, "the sampling's seed", lo=0, hi=2**32 - 1, integer=True),
    choice_key("method", "lhs", ("lhs", "random", "corners"), "how the samples are drawn"),
    choice_key("aggregate", "mean", ("mean", "max"), "how the samples' objectives combine"),
    value_key("ranges", _ranges, doc="\"section.key\" = [low, high] of each uncertain scenario key",
              required="a table of \"section.key\" = [low, high]"),
])


@dataclass
class Requirements:
    """Objective weights, constraint specs and tracking terms (see the module docstring).

    Usually read from a file (:meth:`load`) or a dict (:meth:`from_dict`), which validate it.

    Parameters
    ----------
    name : str, default "custom"
        The requirements' name (reports and figures).
    description : str, default ""
        Free text.
    weights : dict, default {}
        {metric: {channel: weight}} of the objective, in the file's order.
    steps : list of StepSpec, default []
    bounds : list of BoundSpec, default []
    tracks : list of tuple, default []
        ``(signal, times, values, weight, normalise)`` per tracking term: the reference's knot
        times (s) and values as arrays, its weight and whether it is normalised.
    phase_planes : list of PhasePlaneSpec, default []
    monotonic : list of MonotonicSpec, default []
    margins : list of MarginSpec, default []
    scenario_overlay : dict, default {}
        A partial scenario applied to the scenario being tuned.
    robust : dict or None, default None
        The ``[robust]`` keys (samples, seed, method, aggregate, ranges); None for none.
    semantics : str, default "sdo"
        "sdo" or "normalised" (see the module docstring).
    tolerance : float, default SDO_TOLERANCE
        The default tolerance of every requirement (semantics "sdo").
    source : str, default "<dict>"
        Where the requirements come from, for messages.
    """

    name: str = "custom"
    description: str = ""
    weights: dict = field(default_factory=dict)  # metric -> {channel: weight}
    steps: list = field(default_factory=list)  # StepSpec
    bounds: list = field(default_factory=list)  # BoundSpec
    tracks: list = field(default_factory=list)  # (signal, times, values, weight, normalise)
    phase_planes: list = field(default_factory=list)  # PhasePlaneSpec
    monotonic: list = field(default_factory=list)  # MonotonicSpec
    margins: list = field(default_factory=list)  # MarginSpec: stability margins of a channel's loop
    scenario_overlay: dict = field(default_factory=dict)
    robust: dict | None = None
    semantics: str = "sdo"
    tolerance: float = SDO_TOLERANCE
    source: str = "<dict>"

    # --- loading --------------------------------------------------------------------------

    @classmethod
    def load(cls, path_or_preset) -> "Requirements":
        """Read a requirements file, or a shipped preset by name.

        Parameters
        ----------
        path_or_preset : str or os.PathLike
            A TOML file, or one of :data:`PRESETS` ("paper", "strict").

        Returns
        -------
        Requirements

        Raises
        ------
        qmadrc.errors.ScenarioError
            If the file does not exist or cannot be read, or a key is refused (the message names
            the file and the key).
        """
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
        """Requirements from a dict in the form of a requirements file, validated.

        Parameters
        ----------
        d : dict
            The file's tables (``[objective]``, ``[[step]]``, ``[[bound]]``, ...).
        source : str, default "<dict>"
            Where ``d`` comes from, kept in :attr:`source`.

        Returns
        -------
        Requirements

        Raises
        ------
        qmadrc.errors.ScenarioError
            For an unknown key, a value out of range, an empty band, or nothing to optimise;
            the message names the dotted key (``step[0].rise_time``).
        """
        if not isinstance(d, dict):
            raise ScenarioError(f"requirements must be a table, got {show(d)}")
        take("requirements", d, {*TOP_TABLE.by_name, *SUBTABLES})
        top = TOP_TABLE.parse({k: d[k] for k in TOP_TABLE.by_name if k in d}, at="")
        semantics = top["semantics"]
        sdo = semantics == "sdo"
        if top["tolerance"] is not None and not sdo:
            raise ScenarioError("tolerance: the normalised semantics have a fixed tolerance "
                                f"({NORMALISED_TOLERANCE:g} of the step or the bound's scale); "
                                "tolerances are given with semantics = 'sdo'")
        req = cls(name=top["name"], description=top["description"], source=source, semantics=semantics,
                  tolerance=SDO_TOLERANCE if top["tolerance"] is None else top["tolerance"])

        def tol_of(key, t, v):
            if "tolerance" in t and not sdo:
                raise ScenarioError(f"{key}.tolerance: only with semantics = 'sdo' (the normalised "
                                    f"semantics' tolerance is {NORMALISED_TOLERANCE:g})")
            return v["tolerance"]

        def items(name, table):
            for i, t in enumerate(array_of_tables(name, d.get(name, []))):
                key = f"{name}[{i}]"
                yield key, t, table.parse(t, at=key)

        obj = d.get("objective", {})
        w = OBJECTIVE_TABLE.parse(obj)
        req.weights = {m: w[m] for m in obj}  # in the file's order: the objective adds them so
        for key, s, v in items("step", STEP_TABLE):
            spec = StepSpec(**{k: v[k] for k in STEP_TABLE.by_name if k != "tolerance"}, tolerance=tol_of(key, s, v))
            # SDO's StepResponseEnvelope refuses envelopes whose edges cross or overlap.
            if spec.settling_time <= spec.rise_time:
                raise ScenarioError(f"{key}.settling_time = {spec.settling_time:g} must be > rise_time = "
                                    f"{spec.rise_time:g}")
            if not spec.rise_pct < 100.0 - spec.settling_pct:
                raise ScenarioError(f"{key}.rise_pct = {spec.rise_pct:g} must be < 100 - settling_pct = "
                                    f"{100.0 - spec.settling_pct:g} (SDO's StepResponseEnvelope: the rise level "
                                    f"must lie below the settling band)")
            if not spec.overshoot_pct > spec.settling_pct:
                raise ScenarioError(f"{key}.overshoot_pct = {spec.overshoot_pct:g} must be > settling_pct = "
                                    f"{spec.settling_pct:g} (SDO's StepResponseEnvelope: the overshoot bound must "
                                    f"lie above the settling band)")
            req.steps.append(spec)
        for key, b, v in items("bound", BOUND_TABLE):
            sig, use_abs = v["signal"], v["abs"]
            if v["upper"] is None and v["lower"] is None:
                raise ScenarioError(f"{key} needs upper and/or lower knots")
            up, lo = v["upper"] or [], v["lower"] or []
            _band(key, "t", up, lo)
            if sdo and use_abs and lo:
                raise ScenarioError(f"{key}: with abs = true only upper knots are allowed (|y| <= b is the two "
                                    f"bounds y <= b and y >= -b; |y| >= b is not a pair of bounds)")
            scale = v["scale"]
            if scale is not None:
                if sdo:
                    raise ScenarioError(f"{key}.scale: only with semantics = 'normalised' (SDO's constraints "
                                        f"are in the signal's own units)")
            else:
                scale = max(abs(x) for _, x in up + lo)
                if scale == 0.0 and not sdo:
                    raise ScenarioError(f"{key}: every knot is 0, so give a 'scale' (the signal size that "
                                        f"counts as a unit of violation)")
            req.bounds.append(BoundSpec(sig, use_abs, up, lo, scale if not sdo else 1.0, tol_of(key, b, v)))
        for key, _, v in items("track", TRACK_TABLE):
            ts, vs = v["times"], v["values"]
            if len(ts) != len(vs) or len(ts) < 2:
                raise ScenarioError(f"{key}: times and values must be lists of one length >= 2")
            if any(b < a for a, b in zip(ts, ts[1:])):
                raise ScenarioError(f"{key}.times must be non-decreasing")
            vals = np.array(vs)
            norm = sdo if v["normalize"] is None else v["normalize"]
            if norm and not np.any(vals):
                raise ScenarioError(f"{key}: every reference value is 0, so the error cannot be normalised by "
                                    f"the reference's largest magnitude; set normalize = false")
            req.tracks.append((v["signal"], np.array(ts), vals, v["weight"], norm))
        for key, pp, v in items("phase_plane", PHASE_PLANE_TABLE):
            if v["upper"] is None and v["lower"] is None:
                raise ScenarioError(f"{key} needs upper and/or lower [x, y] knots")
            up, lo = v["upper"] or [], v["lower"] or []
            _band(key, v["x"], up, lo)
            req.phase_planes.append(PhasePlaneSpec(v["x"], v["y"], up, lo, tol_of(key, pp, v)))
        for key, mo, v in items("monotonic", MONOTONIC_TABLE):
            start, end = v["start"], v["end"]
            if end is not None and end <= start:
                raise ScenarioError(f"{key}.end = {end:g} must be > start = {start:g}")
            req.monotonic.append(MonotonicSpec(v["signal"], v["direction"], start, end, tol_of(key, mo, v)))
        for key, _, v in items("margin", MARGIN_TABLE):
            given = {k: v[k] for k in MARGIN_LIMITS if v[k] is not None}
            if not given:
                raise ScenarioError(f"{key} needs at least one of {', '.join(MARGIN_LIMITS)}")
            req.margins.append(MarginSpec(v["channel"], **given))
        overlay = d.get("scenario", {})
        if not isinstance(overlay, dict):
            raise ScenarioError("[scenario] must be a table (a partial scenario, as in a scenario file)")
        try:
            Scenario.from_dict(overlay)
        except ScenarioError as e:
            raise ScenarioError(f"[scenario]: {e}") from None
        req.scenario_overlay = overlay
        if "robust" in d:
            req.robust = ROBUST_TABLE.parse(d["robust"])
        active = any(w for ws in req.weights.values() for w in ws.values()) or any(t[3] for t in req.tracks)
        if not (req.steps or req.bounds or req.phase_planes or req.monotonic or active):
            raise ScenarioError("requirements: nothing to optimise (no objective, step, bound, phase_plane, "
                                "monotonic or track)")
        return req

    # --- compile against a scenario --------------------------------------------------------

    def _tol(self, spec_tol):
        if self.semantics != "sdo":
            return NORMALISED_TOLERANCE
        return self.tolerance if spec_tol is None else spec_tol

    def segments(self, scenario) -> list[Segment]:
        """Every constraint, with step envelopes resolved against the scenario.

        Warns (:class:`~qmadrc.errors.ScenarioWarning`) where a bound runs past the run's end:
        the part after it is not checked.

        Parameters
        ----------
        scenario : qmadrc.scenario.Scenario
            The scenario tuned: its duration, initial state and references.

        Returns
        -------
        list of Segment
            One per constraint, each with a span > 0.

        Raises
        ------
        qmadrc.errors.ScenarioError
            For a step of zero size or settling after the run, a bound or window wholly after
            the run, or a step metric weighted on a reference that follows a profile.
        """
        t_end = scenario.simulation.duration
        sdo = self.semantics == "sdo"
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
            te = t_end
            if sdo:
                te = t0 + SETTLING_EDGE * s.settling_time
                if te > t_end:
                    warnings.warn(f"step[{i}] ({s.channel}): the settling edges end at {te:g} s ({SETTLING_EDGE:g} "
                                  f"x settling_time after the step, as SDO), after the run's end ({t_end:g} s); "
                                  f"they are checked up to {t_end:g} s", ScenarioWarning, stacklevel=2)
                    te = t_end
            base = f"step {s.channel}"
            tol = self._tol(s.tolerance)
            names = (f"{base}: overshoot <= {s.overshoot_pct:g}%", f"{base}: settled within {s.settling_pct:g}% (upper)",
                     f"{base}: undershoot <= {s.undershoot_pct:g}%", f"{base}: {s.rise_pct:g}% rise by {s.rise_time:g} s",
                     f"{base}: settled within {s.settling_pct:g}% (lower)")
            # (edge, span, level in units of the step from y0, on the step's side)
            levels = ((t0, ts, 1 + s.overshoot_pct / 100, "upper"), (ts, te, 1 + s.settling_pct / 100, "upper"),
                      (t0, tr, -s.undershoot_pct / 100, "lower"), (tr, ts, s.rise_pct / 100, "lower"),
                      (ts, te, 1 - s.settling_pct / 100, "lower"))
            for name, (a, b, lv, kind) in zip(names, levels):
                if sdo:
                    # Signal units, as SDO's stepspec: a falling step swaps the upper and lower bounds.
                    v = y0 + step * lv
                    if step < 0:
                        kind = "lower" if kind == "upper" else "upper"
                    out.append(Segment(name, sym, kind, a, v, b, v, tol=tol))
                else:
                    # Normalised by the (signed) step, a falling step has the same envelope as a rising one.
                    out.append(Segment(name, sym, kind, a, lv, b, lv, scale=step, offset=y0, tol=tol))
        for i, bd in enumerate(self.bounds):
            sig, up, lo = bd.signal, bd.upper, bd.lower
            if min(k[0] for k in up + lo) >= t_end:
                raise ScenarioError(f"bound[{i}] ({sig}): every knot lies at or after the end of the "
                                    f"simulation ({t_end} s)")
            last = max(k[0] for k in up + lo)
            if last > t_end:
                warnings.warn(f"bound[{i}] ({sig}): its knots run to {last:g} s, after the run's end ({t_end:g} s); "
                              f"it is checked up to {t_end:g} s", ScenarioWarning, stacklevel=2)
            tol = self._tol(bd.tolerance)
            for kind, knots in (("upper", up), ("lower", lo)):
                for (ta, va), (tb, vb) in zip(knots, knots[1:]):
                    if tb <= ta or ta >= t_end:
                        continue
                    t1 = min(tb, t_end)
                    v1 = va + (vb - va) * (t1 - ta) / (tb - ta)
                    span = f"[{ta:g}, {t1:g}] s"
                    if sdo and bd.use_abs:
                        # |y| <= b as SDO would state it: two bounds, y <= b and y >= -b.
                        out.append(Segment(f"|{sig}| upper bound {span}", sig, "upper", ta, va, t1, v1, tol=tol))
                        out.append(Segment(f"|{sig}| upper bound {span} (mirrored: {sig} >= -bound)", sig, "lower",
                                           ta, -va, t1, -v1, tol=tol))
                    elif sdo:
                        out.append(Segment(f"{sig} {kind} bound {span}", sig, kind, ta, va, t1, v1, tol=tol))
                    else:
                        label = f"|{sig}|" if bd.use_abs else sig
                        out.append(Segment(f"{label} {kind} bound {span}", sig, kind, ta, va / bd.scale, t1,
                                           v1 / bd.scale, scale=bd.scale, use_abs=bd.use_abs, tol=tol))
        for i, pp in enumerate(self.phase_planes):
            tol = self._tol(pp.tolerance)
            for kind, knots in (("upper", pp.upper), ("lower", pp.lower)):
                for (xa, va), (xb, vb) in zip(knots, knots[1:]):
                    out.append(Segment(f"phase plane {pp.y} vs {pp.x}: {kind} edge {pp.x} in [{xa:g}, {xb:g}]",
                                       pp.y, kind, xa, va, xb, vb, tol=tol, xsignal=pp.x))
        for i, mo in enumerate(self.monotonic):
            end = t_end if mo.end is None else mo.end
            if mo.start >= t_end:
                raise ScenarioError(f"monotonic[{i}] ({mo.signal}): start = {mo.start:g} s is at or after the end "
                                    f"of the run ({t_end:g} s)")
            if end > t_end:
                warnings.warn(f"monotonic[{i}] ({mo.signal}): end = {end:g} s is after the run's end ({t_end:g} s); "
                              f"it is checked up to {t_end:g} s", ScenarioWarning, stacklevel=2)
                end = t_end
            word = "non-decreasing" if mo.direction == "increasing" else "non-increasing"
            out.append(Segment(f"{mo.signal} {word} over [{mo.start:g}, {end:g}] s", mo.signal, mo.direction,
                               mo.start, 0.0, end, 0.0, tol=self._tol(mo.tolerance)))
        return [s for s in out if s.t1 > s.t0]

    def columns(self, segments) -> list:
        """The logged signals the constraints and tracking terms read, in a fixed order.

        Parameters
        ----------
        segments : list of Segment
            From :meth:`segments`.

        Returns
        -------
        list of str
            Each signal once, in order of first use.
        """
        names = []
        for s in segments:
            names += [s.signal] + ([s.xsignal] if s.xsignal else [])
        names += [t[0] for t in self.tracks]
        return list(dict.fromkeys(names))

    def table(self, segments, col) -> np.ndarray:
        """The compiled constraint table of ``segments`` (rows of :meth:`Segment.row`).

        Parameters
        ----------
        segments : list of Segment
        col : dict
            {signal name: row of the signal array}.

        Returns
        -------
        numpy.ndarray
            (len(segments), NTAB).
        """
        return np.array([s.row(col) for s in segments], dtype=float).reshape(len(segments), NTAB)

    def track_weights(self) -> np.ndarray:
        """Each tracking term's weight, divided by the square of the reference's largest magnitude
        where it is normalised (SDO's SignalTracking, Normalize on)."""
        return np.array([wt / (float(np.max(np.abs(vs))) ** 2 if norm else 1.0)
                         for _, _, vs, wt, norm in self.tracks])

    def signals_needed(self, segments) -> set:
        """The logged signals that :meth:`evaluate` reads, as a set (:meth:`columns`).

        Parameters
        ----------
        segments : list of Segment

        Returns
        -------
        set of str
        """
        return set(self.columns(segments))

    def evaluate(self, segments, t, signals: dict, metrics: np.ndarray):
        """(objective (N,), constraints (N, m)) for N runs.

        ``signals[name]`` is (N, T) on times ``t``; ``metrics`` is (N, 4, NMET).

        Parameters
        ----------
        segments : list of Segment
            The constraints (:meth:`segments`).
        t : array_like
            (T,) sample times, s.
        signals : dict
            {signal name: (N, T) array}, at least :meth:`signals_needed`.
        metrics : numpy.ndarray
            (N, 4, NMET) each run's metrics per channel (``qmadrc.metrics.METRIC_NAMES``).

        Returns
        -------
        objective : numpy.ndarray
            (N,) weighted metrics plus tracking terms.
        constraints : numpy.ndarray
            (N, len(segments)) each constraint's largest signed distance (> its ``tol``
            violates).
        """
        N = metrics.shape[0]
        t = np.ascontiguousarray(t, dtype=float)
        obj = self.metric_objective(metrics, t[-1] - t[0])
        wts = self.track_weights()
        for (sig, ts, vs, _, _), w in zip(self.tracks, wts):
            ref = np.interp(t, ts, vs)
            obj = obj + w * trapezoid((signals[sig] - ref) ** 2, t, axis=1)
        names = list(dict.fromkeys([n for s in segments for n in (s.signal, s.xsignal) if n]))
        col = {n: j for j, n in enumerate(names)}
        tab = self.table(segments, col)
        cons = np.empty((N, len(segments)))
        for i in range(N):
            Y = np.ascontiguousarray(np.stack([np.asarray(signals[n][i], dtype=float) for n in names])
                                     if names else np.zeros((1, len(t))))
            constraint_distances(t, Y, len(t), tab, cons[i])
        return obj, cons

    def metric_objective(self, metrics: np.ndarray, duration: float) -> np.ndarray:
        """The weighted metrics' part of the objective, (N,) from (N, 4, NMET).

        Parameters
        ----------
        metrics : numpy.ndarray
            (N, 4, NMET) metrics per run and channel; not changed.
        duration : float
            The run's length, s: a rise or settling time that is NaN (never reached) counts as it.

        Returns
        -------
        numpy.ndarray
            (N,)
        """
        obj = np.zeros(metrics.shape[0])
        # A response that never rises or settles within the run counts as doing so at its end.
        metrics = metrics.copy()
        for name in ("rise_time", "settling_time"):
            c = metrics[:, :, METRIC_NAMES.index(name)]
            c[np.isnan(c)] = duration
        for metric, w in self.weights.items():
            j = METRIC_NAMES.index(metric)
            for ch, wc in w.items():
                if wc:
                    obj += wc * metrics[:, CHANNELS.index(ch), j]
        return obj
