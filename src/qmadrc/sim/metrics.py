"""Step-response characteristics (MATLAB ``stepinfo`` semantics) and
tracking-error integrals (IAE, ISE, ITAE)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .._cache import ensure_fresh_cache
from ..blocks.channels import CHANNELS as CHANNEL_TABLE

__all__ = ["StepInfo", "step_info", "iae", "ise", "itae", "channel_metrics", "CHANNEL_SIGNALS"]

# numpy.trapz was renamed numpy.trapezoid in numpy 2.0 and later removed;
# pyproject still allows numpy 1.26, so fall back rather than pin. Public: requirements uses it.
trapezoid = getattr(np, "trapezoid", None) or getattr(np, "trapz")

_NAN = math.nan


@dataclass(frozen=True)
class StepInfo:
    """Step-response characteristics; fields mirror MATLAB ``stepinfo``.

    Times are measured from ``t[0]`` (the instant the step is applied);
    ``overshoot`` and ``undershoot`` are percentages of the step size
    ``|y_final - y_init|``. Fields that are undefined for the given data are
    NaN. :func:`step_info` says how each is computed.

    Parameters
    ----------
    rise_time : float
        From the first crossing of the low rise level to the first crossing of the high one, s.
    settling_time : float
        From ``t[0]`` until the response stays in the settling band, s.
    settling_min, settling_max : float
        Extremes of ``y`` once it has reached the high rise level (``y``'s unit).
    overshoot : float
        Excursion beyond ``y_final``, percent of the step.
    undershoot : float
        Excursion behind ``y_init``, percent of the step.
    peak : float
        Largest ``|y|`` (``y``'s unit).
    peak_time : float
        When it occurs, s from ``t[0]``.
    """

    rise_time: float
    settling_time: float
    settling_min: float
    settling_max: float
    overshoot: float
    undershoot: float
    peak: float
    peak_time: float


def _as_time_series(t, y, y_name: str) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.ndim != 1:
        raise ValueError(f"t must be 1-D, got shape {t.shape}")
    if y.ndim != 1:
        raise ValueError(f"{y_name} must be 1-D, got shape {y.shape}")
    if t.size < 2:
        raise ValueError(f"t must have at least 2 samples, got {t.size}")
    if y.size != t.size:
        raise ValueError(
            f"{y_name} must have the same length as t ({t.size}), got {y.size}"
        )
    if not np.all(np.isfinite(t)):
        raise ValueError("t must be finite")
    if not np.all(np.isfinite(y)):
        raise ValueError(f"{y_name} must be finite")
    if not np.all(np.diff(t) > 0):
        raise ValueError("t must be strictly increasing")
    return t, y


def _finite_scalar(value, name: str) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real scalar, got {value!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return value


def _first_crossing(t: np.ndarray, s: np.ndarray, level: float) -> float:
    """Interpolated time at which ``s`` first reaches ``level`` from below.

    NaN if it never does.
    """
    hits = np.flatnonzero(s >= level)
    if hits.size == 0:
        return _NAN
    i = int(hits[0])
    if i == 0:
        return float(t[0])
    # s[i-1] < level <= s[i], so the denominator is strictly positive.
    frac = (level - s[i - 1]) / (s[i] - s[i - 1])
    return float(t[i - 1] + frac * (t[i] - t[i - 1]))


def step_info(
    t,
    y,
    y_final: float | None = None,
    y_init: float | None = None,
    settling_threshold: float = 0.02,
    rise_limits: tuple[float, float] = (0.1, 0.9),
) -> StepInfo:
    """Step-response characteristics of sampled data, as MATLAB ``stepinfo``.

    Parameters
    ----------
    t, y : 1-D arrays of equal length (>= 2), finite, ``t`` strictly
        increasing. The step is taken to be applied at ``t[0]``.
    y_final : steady-state value; defaults to ``y[-1]``. For a simulated LTI
        model pass the DC gain, as MATLAB ``stepinfo(sys)`` does.
    y_init : value before the step; defaults to ``y[0]`` (MATLAB's data
        syntax defaults to 0 instead: pass ``y_init=0.0`` to match it when
        ``y[0] != 0``, e.g. for systems with direct feedthrough).
    settling_threshold : settling band as a fraction of ``|y_final - y_init|``.
    rise_limits : (low, high) fractions of the step for the rise time.

    Returns
    -------
    StepInfo
        ``rise_time``: from the first crossing of ``low`` to the first
        crossing of ``high`` (linearly interpolated). ``settling_time``: first
        time after which ``|y - y_final| <= settling_threshold*|y_final -
        y_init|`` holds, interpolated at the last exit from the band.
        ``settling_min``/``settling_max``: extremes of ``y`` once it has
        reached the ``high`` rise level. ``overshoot``/``undershoot``: percent
        excursion beyond ``y_final`` / behind ``y_init``, relative to the
        step. ``peak``/``peak_time``: max of ``|y|`` and when it occurs.

        Zero-size step: every field except ``peak``/``peak_time`` is NaN.
        Rise level never reached: ``rise_time``, ``settling_min`` and
        ``settling_max`` are NaN. Last sample outside the settling band:
        ``settling_time`` is NaN.
    """
    t, y = _as_time_series(t, y, "y")
    y_final = float(y[-1]) if y_final is None else _finite_scalar(y_final, "y_final")
    y_init = float(y[0]) if y_init is None else _finite_scalar(y_init, "y_init")
    settling_threshold = _finite_scalar(settling_threshold, "settling_threshold")
    if not 0.0 < settling_threshold < 1.0:
        raise ValueError(
            f"settling_threshold must lie in (0, 1), got {settling_threshold}"
        )
    try:
        lo, hi = (float(v) for v in rise_limits)
    except (TypeError, ValueError):
        raise ValueError(
            f"rise_limits must be a pair of numbers, got {rise_limits!r}"
        ) from None
    if not (0.0 <= lo < hi <= 1.0):
        raise ValueError(f"rise_limits must satisfy 0 <= low < high <= 1, got {rise_limits!r}")

    t0 = float(t[0])
    # Peak does not depend on the step size, so it is reported even when the
    # step is degenerate (MATLAB: "peak absolute value of y(t)").
    k_peak = int(np.argmax(np.abs(y)))
    peak = float(abs(y[k_peak]))
    peak_time = float(t[k_peak]) - t0

    step = y_final - y_init
    if step == 0.0:
        return StepInfo(_NAN, _NAN, _NAN, _NAN, _NAN, _NAN, peak, peak_time)

    # Work on the response normalised to 0 -> 1 so that negative steps are
    # handled by exactly the same code path as positive ones.
    s = (y - y_init) / step

    t_lo = _first_crossing(t, s, lo)
    t_hi = _first_crossing(t, s, hi)
    rise_time = t_hi - t_lo  # NaN propagates if either level is never reached

    if math.isnan(t_hi):
        settling_min = settling_max = _NAN
    else:
        risen = y[t >= t_hi]
        settling_min = float(np.min(risen))
        settling_max = float(np.max(risen))

    # Band is relative to the step size (MATLAB R2021b+), not to the peak
    # error (that older definition is MATLAB's TransientTime).
    err = np.abs(s - 1.0)
    outside = np.flatnonzero(err > settling_threshold)
    if outside.size == 0:
        settling_time = 0.0
    elif outside[-1] == y.size - 1:
        settling_time = _NAN
    else:
        k = int(outside[-1])
        # The band edge crossed between k and k+1 is the one on the side of
        # s[k]; s[k+1] is inside the band, so the crossing lies in between.
        edge = 1.0 + settling_threshold if s[k] > 1.0 else 1.0 - settling_threshold
        frac = (edge - s[k]) / (s[k + 1] - s[k])
        settling_time = float(t[k] + frac * (t[k + 1] - t[k])) - t0

    overshoot = 100.0 * max(0.0, float(np.max(s)) - 1.0)
    undershoot = 100.0 * max(0.0, -float(np.min(s)))

    return StepInfo(
        rise_time=float(rise_time),
        settling_time=float(settling_time),
        settling_min=settling_min,
        settling_max=settling_max,
        overshoot=overshoot,
        undershoot=undershoot,
        peak=peak,
        peak_time=peak_time,
    )


def iae(t, e) -> float:
    """Integral of absolute error, ``∫|e| dt`` (trapezoidal).

    Parameters
    ----------
    t : array_like
        1-D sample times, s, finite and strictly increasing (at least 2).
    e : array_like
        1-D error samples of the same length, finite.

    Returns
    -------
    float
        In ``e``'s unit times s.
    """
    t, e = _as_time_series(t, e, "e")
    return float(trapezoid(np.abs(e), t))


def ise(t, e) -> float:
    """Integral of squared error, ``∫e² dt`` (trapezoidal).

    Parameters
    ----------
    t : array_like
        1-D sample times, s, finite and strictly increasing (at least 2).
    e : array_like
        1-D error samples of the same length, finite.

    Returns
    -------
    float
        In ``e``'s unit squared times s.
    """
    t, e = _as_time_series(t, e, "e")
    return float(trapezoid(e * e, t))


def itae(t, e) -> float:
    """Integral of time-weighted absolute error, ``∫(t - t[0])|e| dt``.

    Time is weighted from ``t[0]`` so that the result does not depend on the
    absolute clock at which the record starts.

    Parameters
    ----------
    t : array_like
        1-D sample times, s, finite and strictly increasing (at least 2).
    e : array_like
        1-D error samples of the same length, finite.

    Returns
    -------
    float
        In ``e``'s unit times s^2.
    """
    t, e = _as_time_series(t, e, "e")
    return float(trapezoid((t - t[0]) * np.abs(e), t))


# Channel -> (output, reference, output estimate, estimated and true total disturbance, input).
CHANNEL_SIGNALS = {c.name: (c.symbol, f"{c.symbol}_ref", f"{c.symbol}_hat", f"f_{c.symbol}_hat",
                            f"f_{c.symbol}_true", c.input_name) for c in CHANNEL_TABLE}
METRIC_NAMES = ("rise_time", "settling_time", "overshoot_pct", "steady_state_error", "iae", "ise", "itae",
                "disturbance_rmse", "peak_control", "state_rmse", "effort", "max_error")
# Step characteristics: defined only when the channel's reference is one constant set-point.
STEP_METRICS = ("rise_time", "settling_time", "overshoot_pct")
NMET = len(METRIC_NAMES)
STEADY_FRACTION = 0.1  # steady_state_error: mean over the last 10 % of the run
# A channel's step smaller than this (rad or m) counts as no step: normalising by it would
# overflow (a set-point of 1e-309 rad), and no such step is meant.
MIN_STEP = 1e-9
SETTLING_THRESHOLD = 0.02
RISE_LO, RISE_HI = 0.1, 0.9

# --- streaming channel metrics --------------------------------------------------------------
# One accumulator serves the closed loop (online, for runs that log little or nothing) and
# logged results (offline), so the two give the same numbers bit for bit. Its step-response
# rules are those of step_info above (the tests hold them to it).

_A_YI, _A_YF, _A_STEP, _A_T0, _A_TAIL = 0, 1, 2, 3, 4
_A_PT, _A_PS, _A_PAE, _A_PE2, _A_PTAE = 5, 6, 7, 8, 9
_A_TLO, _A_THI, _A_MAXS, _A_SETT, _A_LASTOUT, _A_EVEROUT = 10, 11, 12, 13, 14, 15
_A_IAE, _A_ISE, _A_ITAE, _A_DSQ, _A_N, _A_PEAKU, _A_TAILSUM, _A_TAILN = 16, 17, 18, 19, 20, 21, 22, 23
_A_YSQ, _A_EFF, _A_PU2, _A_RVAR, _A_MAXE = 24, 25, 26, 27, 28
NACC = 29


@njit(cache=True, error_model="numpy")
def acc_start(A, ch, y_init, y_final, t0, t_last):
    """Start channel ``ch``'s streaming-metrics accumulator (compiled; :func:`acc_update` feeds it).

    Parameters
    ----------
    A : numpy.ndarray
        (n, NACC) accumulators, row ``ch`` reset in place.
    ch : int
        The channel's row (engine order: roll, pitch, yaw, altitude).
    y_init : float
        The output before the step (its first sample), rad or m.
    y_final : float
        The final reference value, the step's target, rad or m.
    t0 : float
        Time of the first sample, s (the step is applied then).
    t_last : float
        Time of the last sample, s (the last 10 % of [t0, t_last] is the steady-state tail).
    """
    A[ch, :] = 0.0
    A[ch, _A_YI] = y_init
    A[ch, _A_YF] = y_final
    A[ch, _A_STEP] = y_final - y_init
    A[ch, _A_T0] = t0
    A[ch, _A_TAIL] = t0 + (1.0 - STEADY_FRACTION) * (t_last - t0)
    A[ch, _A_TLO] = np.nan
    A[ch, _A_THI] = np.nan
    A[ch, _A_MAXS] = -np.inf


@njit(cache=True, error_model="numpy")
def acc_update(A, ch, k, t, y, r, y_hat, f_hat, f_true, u):
    """Add sample k (time t) of channel ch: output y, reference r, output estimate, disturbance
    estimate and truth, input u.

    Parameters
    ----------
    A : numpy.ndarray
        (n, NACC) accumulators, row ``ch`` updated in place.
    ch : int
        The channel's row.
    k : int
        The sample's index (0 for the first: no integration step yet).
    t : float
        Its time, s.
    y : float
        The output (rad or m).
    r : float
        The reference (rad or m).
    y_hat : float
        The output's estimate (rad or m).
    f_hat : float
        The estimated total disturbance (rad/s^2 or m/s^2).
    f_true : float
        The true total disturbance (same unit).
    u : float
        The applied input (N or N m).
    """
    e = r - y
    ae = abs(e)
    e2 = e * e
    tae = (t - A[ch, _A_T0]) * ae
    if k > 0:
        dt = t - A[ch, _A_PT]
        A[ch, _A_IAE] += 0.5 * dt * (ae + A[ch, _A_PAE])
        A[ch, _A_ISE] += 0.5 * dt * (e2 + A[ch, _A_PE2])
        A[ch, _A_ITAE] += 0.5 * dt * (tae + A[ch, _A_PTAE])
        A[ch, _A_EFF] += 0.5 * dt * (u * u + A[ch, _A_PU2])
    A[ch, _A_PU2] = u * u
    if r != A[ch, _A_YF]:
        A[ch, _A_RVAR] = 1.0
    if ae > A[ch, _A_MAXE]:
        A[ch, _A_MAXE] = ae
    dy = y_hat - y
    A[ch, _A_YSQ] += dy * dy
    d = f_hat - f_true
    A[ch, _A_DSQ] += d * d
    A[ch, _A_N] += 1.0
    if abs(u) > A[ch, _A_PEAKU]:
        A[ch, _A_PEAKU] = abs(u)
    if t >= A[ch, _A_TAIL]:
        A[ch, _A_TAILSUM] += e
        A[ch, _A_TAILN] += 1.0
    step = A[ch, _A_STEP]
    if abs(step) >= MIN_STEP:
        s = (y - A[ch, _A_YI]) / step
        ps = A[ch, _A_PS]
        pt = A[ch, _A_PT]
        if s > A[ch, _A_MAXS]:
            A[ch, _A_MAXS] = s
        if math.isnan(A[ch, _A_TLO]) and s >= RISE_LO:
            A[ch, _A_TLO] = t if k == 0 else pt + (RISE_LO - ps) / (s - ps) * (t - pt)
        if math.isnan(A[ch, _A_THI]) and s >= RISE_HI:
            A[ch, _A_THI] = t if k == 0 else pt + (RISE_HI - ps) / (s - ps) * (t - pt)
        outside = abs(s - 1.0) > SETTLING_THRESHOLD
        if outside:
            A[ch, _A_EVEROUT] = 1.0
        elif A[ch, _A_LASTOUT] != 0.0:
            edge = 1.0 + SETTLING_THRESHOLD if ps > 1.0 else 1.0 - SETTLING_THRESHOLD
            A[ch, _A_SETT] = pt + (edge - ps) / (s - ps) * (t - pt)
        A[ch, _A_LASTOUT] = 1.0 if outside else 0.0
        A[ch, _A_PS] = s
    A[ch, _A_PT] = t
    A[ch, _A_PAE] = ae
    A[ch, _A_PE2] = e2
    A[ch, _A_PTAE] = tae


@njit(cache=True, error_model="numpy")
def acc_finish(A, ch, out):
    """The NMET metrics of channel ch (METRIC_NAMES order; NaN where undefined).

    The step characteristics are NaN for a step below MIN_STEP and when the reference moved
    during the run (a profile):
    an overshoot of a ramp or a take-off-and-land profile means nothing; the tracking
    integrals and ``max_error`` say how well it was followed.

    Parameters
    ----------
    A : numpy.ndarray
        (n, NACC) accumulators fed by :func:`acc_update`.
    ch : int
        The channel's row.
    out : numpy.ndarray
        (NMET,) written in place.
    """
    if abs(A[ch, _A_STEP]) >= MIN_STEP and A[ch, _A_RVAR] == 0.0:
        out[0] = A[ch, _A_THI] - A[ch, _A_TLO]
        if A[ch, _A_EVEROUT] == 0.0:
            out[1] = 0.0
        elif A[ch, _A_LASTOUT] != 0.0:
            out[1] = np.nan
        else:
            out[1] = A[ch, _A_SETT] - A[ch, _A_T0]
        out[2] = 100.0 * max(0.0, A[ch, _A_MAXS] - 1.0)
    else:
        out[0] = np.nan
        out[1] = np.nan
        out[2] = np.nan
    out[3] = A[ch, _A_TAILSUM] / A[ch, _A_TAILN] if A[ch, _A_TAILN] > 0 else np.nan
    out[4] = A[ch, _A_IAE]
    out[5] = A[ch, _A_ISE]
    out[6] = A[ch, _A_ITAE]
    out[7] = math.sqrt(A[ch, _A_DSQ] / A[ch, _A_N]) if A[ch, _A_N] > 0 else np.nan
    out[8] = A[ch, _A_PEAKU]
    out[9] = math.sqrt(A[ch, _A_YSQ] / A[ch, _A_N]) if A[ch, _A_N] > 0 else np.nan
    out[10] = A[ch, _A_EFF]
    out[11] = A[ch, _A_MAXE]


@njit(cache=True, error_model="numpy")
def series_metrics(t, Y, R, YH, FH, FT, U, out):
    """Offline driver of the online accumulators, compiled: a logged run's channel metrics.

    Parameters
    ----------
    t : numpy.ndarray
        (n,) sample times, s.
    Y, R, YH, FH, FT, U : numpy.ndarray
        (n, 4) each, channels in engine order: the state, its reference, its estimate, the
        estimated and the true disturbance, the applied input.
    out : numpy.ndarray
        (4, NMET), written: each channel's metrics in :data:`METRIC_NAMES` order.
    """
    A = np.empty((4, NACC))
    n = t.shape[0]
    for ch in range(4):
        acc_start(A, ch, Y[0, ch], R[n - 1, ch], t[0], t[n - 1])
        for k in range(n):
            acc_update(A, ch, k, t[k], Y[k, ch], R[k, ch], YH[k, ch], FH[k, ch], FT[k, ch], U[k, ch])
        acc_finish(A, ch, out[ch])


def metrics_dict(M) -> dict:
    """{channel: {metric: value}} from a (4, NMET) array; undefined values become None.

    Parameters
    ----------
    M : array_like
        (4, NMET): channels in engine order, metrics in METRIC_NAMES order.

    Returns
    -------
    dict
    """
    return {ch: {name: (float(v) if math.isfinite(v) else None) for name, v in zip(METRIC_NAMES, row)}
            for ch, row in zip(CHANNEL_SIGNALS, np.asarray(M))}


def channel_metrics(result) -> dict:
    """Tracking and estimation metrics of each channel of a closed-loop result.

    Step characteristics (MATLAB ``stepinfo`` rules, as :func:`step_info`) are taken from
    the initial output to the final reference value, for a channel whose reference is one
    constant set-point (None when it follows a profile); ``max_error`` is the largest
    |reference - output|; ``steady_state_error`` is the mean of
    reference - output over the last 10 % of the run; IAE/ISE/ITAE integrate reference -
    output (trapezoidal); ``disturbance_rmse`` compares the estimated with the true total
    disturbance and ``state_rmse`` the output estimate with the output; ``peak_control`` is
    the largest applied input and ``effort`` the integral of its square. SI units (rad for angles);
    undefined values (zero step, never settled) are None. A result that was logged
    sparsely carries the metrics accumulated online at every period, which are used instead.

    Parameters
    ----------
    result : qmadrc.result.Result
        A closed-loop run's log (the columns of :data:`CHANNEL_SIGNALS`), or one carrying
        ``online_metrics``.

    Returns
    -------
    dict
        {channel: {metric: float or None}}, METRIC_NAMES for each of roll, pitch, yaw, altitude.
    """
    if getattr(result, "online_metrics", None) is not None:
        return metrics_dict(result.online_metrics)
    ensure_fresh_cache()
    t = np.ascontiguousarray(result.t)
    cols = list(zip(*CHANNEL_SIGNALS.values()))
    Y, R, YH, FH, FT, U = (np.ascontiguousarray(np.column_stack([result[c] for c in group])) for group in cols)
    M = np.empty((4, NMET))
    series_metrics(t, Y, R, YH, FH, FT, U, M)
    return metrics_dict(M)


# --- events (a grasp, a release, an arm movement: qmadrc.arm.events) ----------------------------

EVENT_WINDOW = 3.0  # s after an event in which the dip, attitude peak and peak control are taken
RECOVERY_BAND = 0.02  # m: recovered once |z - z_ref| stays below this


def event_metrics(result, events, window: float = EVENT_WINDOW, band: float = RECOVERY_BAND) -> list[dict]:
    """How the closed loop rides through each event, from the logged signals.

    For an event at ``te``: ``altitude_dip`` is the largest |z - z_ref| (m) in [te, te + window];
    ``attitude_peak_deg`` the largest |phi - phi_ref| or |theta - theta_ref| (deg) there;
    ``peak_control`` the largest thrust U1 (N) there; ``recovery_time`` (s) the time from te until
    |z - z_ref| stays below ``band``, looked for up to the next later event or the next change of
    z_ref (a commanded climb is not a disturbance), or the end of the run: 0 if it never left the
    band, None if it had not come back by then. A decimated log gives these at its own rate.

    Parameters
    ----------
    result : qmadrc.result.Result
        The run's log.
    events : list of dict
        Events with ``"time"`` (s), ``"kind"`` and optionally ``"what"`` (:func:`qmadrc.arm.events`).
    window : float, default EVENT_WINDOW (3.0)
        Length of the window after each event, s.
    band : float, default RECOVERY_BAND (0.02)
        Altitude error under which the vehicle has recovered, m.

    Returns
    -------
    list of dict
        One per event: ``time``, ``kind``, ``what`` and the four metrics above (all None when
        the log has no sample in the window).
    """
    t = result.t
    ez = np.abs(result["z"] - result["z_ref"])
    att = np.maximum(np.abs(result["phi"] - result["phi_ref"]), np.abs(result["theta"] - result["theta_ref"]))
    U1 = result["U1"]
    times = sorted({e["time"] for e in events})
    out = []
    for e in events:
        te = e["time"]
        later = [x for x in times if x > te]
        stop = later[0] if later else math.inf
        i0 = min(int(np.searchsorted(t, te)), len(t) - 1)
        moved = np.flatnonzero((t > te) & (np.abs(result["z_ref"] - result["z_ref"][i0]) > 1e-12))
        if moved.size:
            stop = min(stop, float(t[moved[0]]))
        win = (t >= te) & (t <= te + window)
        seg = (t >= te) & (t < stop)
        if not win.any():
            out.append({"time": te, "kind": e["kind"], "what": e.get("what", ""), "altitude_dip": None,
                        "attitude_peak_deg": None, "recovery_time": None, "peak_control": None})
            continue
        idx = np.flatnonzero(seg)
        outside = idx[ez[idx] >= band]
        if outside.size == 0:
            rec = 0.0
        elif outside[-1] == idx[-1]:
            rec = None
        else:
            rec = float(t[outside[-1] + 1] - te)
        out.append({"time": te, "kind": e["kind"], "what": e.get("what", ""),
                    "altitude_dip": float(ez[win].max()), "attitude_peak_deg": float(np.degrees(att[win].max())),
                    "recovery_time": rec, "peak_control": float(U1[win].max())})
    return out


# --- landing and missions (qmadrc.missions) ------------------------------------------------------

BOUNCE_HEIGHT = 0.01  # m: leaving the ground by more than this after the first contact is a bounce
REST_HEIGHT = 1e-3  # m: at rest once the skids stay this close to the ground


def landing_metrics(t, z, dz, x=None, y=None, target=None, cushion: float = 0.0) -> dict | None:
    """Touchdown of a logged descent (z: skid height, 0 on the ground), or None if the run never
    comes down after being above BOUNCE_HEIGHT.

    The touchdown is the first instant, after the vehicle first rose above BOUNCE_HEIGHT, at which
    the skids touch the ground, or the descent turns back up below ``cushion`` (m; the
    height under which the ground effect holds the vehicle up, as in Fig. 5, where it never
    touches). ``contact``: whether it touched; ``touchdown_speed``: the descent speed (m/s,
    positive down) at the sample before; ``bounce_count``: rises of more than BOUNCE_HEIGHT above
    the lowest point before each (on the ground: leaving it by more than 1 cm) after the
    touchdown; ``max_bounce_height``: the highest z after it minus z at the touchdown;
    ``time_to_rest``: from the touchdown until the skids stay on the ground (z <= REST_HEIGHT) to
    the end (None if they do not); ``landing_error``: the horizontal distance of the final
    position from ``target`` (x, y), if given.

    Parameters
    ----------
    t : array_like
        Sample times, s.
    z : array_like
        Skid height above the ground, m.
    dz : array_like
        Vertical speed, m/s (positive up).
    x, y : array_like or None, default None
        Horizontal position, m (for ``landing_error``).
    target : tuple of float or None, default None
        (x, y) of the intended landing point, m.
    cushion : float, default 0.0
        Height under which the ground effect holds the vehicle up, m (:func:`cushion_height`).

    Returns
    -------
    dict or None
        ``touchdown_time`` (s), ``contact``, ``touchdown_speed``, ``bounce_count``,
        ``max_bounce_height`` (m), ``time_to_rest`` (s or None), ``landing_error`` (m or None).
    """
    t, z, dz = (np.asarray(a, dtype=float) for a in (t, z, dz))
    n = len(z)
    air = np.flatnonzero(z > BOUNCE_HEIGHT)
    if air.size == 0:
        return None
    k = None
    for i in range(int(air[0]) + 1, n):
        if z[i] <= 1e-9:
            k = i
            break
        if z[i] < cushion and dz[i - 1] < 0.0 <= dz[i]:
            k = i
            break
    if k is None:
        return None
    bounces, low, rising, high = 0, z[k], False, z[k]
    for v in z[k + 1:]:
        if not rising:
            low = min(low, v)
            if v > low + BOUNCE_HEIGHT:
                bounces += 1
                rising, high = True, v
        else:
            high = max(high, v)
            if v < high - BOUNCE_HEIGHT:
                rising, low = False, v
    above = np.flatnonzero(z[k:] > REST_HEIGHT)
    if above.size == 0:
        rest = 0.0
    elif above[-1] + k == n - 1:
        rest = None
    else:
        rest = float(t[k + above[-1] + 1] - t[k])
    err = None
    if target is not None and x is not None and y is not None:
        err = float(math.hypot(x[-1] - target[0], y[-1] - target[1]))
    return {"touchdown_time": float(t[k]), "contact": bool(z[k] <= 1e-9),
            "touchdown_speed": float(-dz[k - 1]), "bounce_count": bounces,
            "max_bounce_height": float(z[k:].max() - z[k]), "time_to_rest": rest, "landing_error": err}


def cushion_height(scenario, G: float = 1.05) -> float:
    """Skid height below which the scenario's ground effect gives more than ``G`` (0 without it).

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario
        Gives the ground effect (``rho``, ``skid_height``) and the rotor radius.
    G : float, default 1.05
        Ground-effect thrust gain (1: none).

    Returns
    -------
    float
        Skid height, m (0 when the ground effect is off or never reaches ``G`` above the ground).
    """
    ge = scenario.disturbances.ground_effect
    if not ge.enabled or ge.rho <= 0.0:
        return 0.0
    zr = scenario.vehicle.rotor_radius / 4.0 * math.sqrt(ge.rho / (1.0 - 1.0 / G))
    return max(0.0, zr - ge.skid_height)


def mission_metrics(result, plan, acceptance_radius: float) -> dict:
    """How a mission was flown: ``waypoints_reached`` (how many were reached, 3D, within
    ``acceptance_radius``), ``leg_times`` (per waypoint leg, from its planned start to the time
    it was reached; None if never), ``max_cross_track_error`` (largest distance from the current
    leg's straight segment, m) and ``rms_position_error`` (3D, against the references, m).

    A waypoint is reached at the first time, after its leg starts, from which the vehicle stays
    within the radius until the next leg starts (the last waypoint: to the end of the run); one
    arrived at only after that counts when it comes within the radius. So a vehicle that starts
    at a waypoint and drifts away has not reached it, and one that overshoots and comes back
    reaches it when it is back for good.

    Parameters
    ----------
    result : qmadrc.result.Result
        The run's log (positions, their references and ``mission_leg``).
    plan : qmadrc.missions.Plan
        The mission's plan (:func:`qmadrc.missions.plan`).
    acceptance_radius : float
        Distance within which a waypoint counts as reached, m.

    Returns
    -------
    dict
        The four metrics above and ``waypoints`` (how many the plan has).
    """
    t = result.t
    P = np.column_stack([result["x"], result["y"], result["z"]])
    R = np.column_stack([result["x_ref"], result["y_ref"], result["z_ref"]])
    leg = np.rint(result["mission_leg"]).astype(int)
    reached, times = 0, []
    for j, lg in enumerate(plan.legs):
        if lg.kind != "waypoint":
            continue
        held_to = plan.legs[j + 1].t0 if j + 1 < len(plan.legs) else t[-1]
        d = np.linalg.norm(P - np.asarray(lg.end[:3]), axis=1)
        after = t >= lg.t0 - 1e-9
        inside = d <= acceptance_radius
        left = np.flatnonzero(after & ~inside & (t <= held_to + 1e-9))
        hit = np.flatnonzero(after & inside & (np.arange(len(t)) > (left[-1] if left.size else -1)))
        if hit.size:
            reached += 1
            times.append(float(t[hit[0]] - lg.t0))
        else:
            times.append(None)
    cross = np.zeros(len(t))
    for j, lg in enumerate(plan.legs):
        sel = leg == j
        if not sel.any():
            continue
        a = np.asarray(lg.start[:3])
        b = np.asarray(lg.end[:3])
        ab = b - a
        L2 = float(ab @ ab)
        q = P[sel] - a
        if L2 > 0:
            s = np.clip(q @ ab / L2, 0.0, 1.0)
            cross[sel] = np.linalg.norm(q - s[:, None] * ab, axis=1)
        else:
            cross[sel] = np.linalg.norm(q, axis=1)
    err = np.linalg.norm(P - R, axis=1)
    return {"waypoints_reached": reached, "waypoints": sum(1 for lg in plan.legs if lg.kind == "waypoint"),
            "leg_times": times, "max_cross_track_error": float(cross.max()),
            "rms_position_error": float(np.sqrt(np.mean(err * err)))}


def landing_and_mission_metrics(scenario, result) -> dict:
    """metrics.json's ``"landing"`` and ``"mission"`` parts of one run.

    Parameters
    ----------
    scenario : Scenario
        The scenario that was run.
    result : Result
        Its log.

    Returns
    -------
    dict
        ``"landing"`` (:func:`landing_metrics`) when the run comes down to the ground and the
        scenario has ground contact (without a ground there is no touchdown to report), and
        ``"mission"`` (:func:`mission_metrics`) when it flies a ``[mission]``; either may be absent.
        ``qmadrc simulate`` and a campaign's criteria both read this, so they agree.
    """
    from ..control import missions

    out = {}
    plan = missions.check(scenario) if scenario.mission is not None else None
    target = plan.landing_target if plan is not None else None
    if target is None:
        x0 = scenario.initial
        target = (x0[8], x0[10])
    landing = landing_metrics(result.t, result["z"], result["dz"], result["x"], result["y"], target,
                              cushion=cushion_height(scenario))
    if landing is not None and scenario.disturbances.ground_contact:  # without a ground, no touchdown
        out["landing"] = landing
    if plan is not None:
        out["mission"] = mission_metrics(result, plan, scenario.mission.acceptance_radius)
    return out
