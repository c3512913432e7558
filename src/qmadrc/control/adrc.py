"""Linear ADRC: extended state observer (Eq. 16), cancellation (Eq. 17), PD (Eq. 21).

The observer sees the known input as ``v = bhat * u`` so that its discretisation does not
depend on ``bhat`` (the altitude channel's bhat varies with G(z) and the tilt):

    d/dt xh = Ao xh + [0 p1; 1 p2; 0 p3] [v; y],   Ao = [[-p1, 1, 0], [-p2, 0, 1], [-p3, 0, 0]]

Discretisations (sample time T), both run as "correct with y_k, control, predict":

- ``zoh`` (default): the current-observer form on the exact zero-order-hold model of the
  extended plant (Ad = expm(A T), Bd), with the correction gain Lc placed by Ackermann so
  that the error poles are exp(s_i T) for the roots s_i of s^3 + p1 s^2 + p2 s + p3. It
  is exact on a double integrator driven through a ZOH, uses y_k for the control at k (no
  sample of delay), and is stable at any rate.
- ``euler``: forward Euler of the continuous observer (no correction step, y_k enters the
  prediction); unstable when T is too long for the gains, which is refused.

:class:`ADRC` is a self-contained single-channel controller built on the same kernels as the
simulator's closed loop.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numba import njit

from .._cache import ensure_fresh_cache
from ..errors import ParameterError
from ..config.params import check_positive

DISCRETISATIONS = ("zoh", "euler")

# Table 2 of the paper.
PAPER_ESO_GAINS = (29.5659, 2907.0, 3000.0)
PAPER_PD = {"roll": (90.3979, 19.6321), "pitch": (79.3794, 21.1666),
            "yaw": (69.8457, 16.8096), "altitude": (10.5246, 9.5557)}

# Validation limits (each refusal message states the limit it applies).
# A bandwidth above 1e4 rad/s (1.6 kHz) is orders of magnitude past anything a rotor-driven
# vehicle can use (the paper's poles are below 60 rad/s, the tuner searches up to 1e3), and
# it keeps the bandwidth-derived gains at or below MAX_ESO_GAIN. Without a bound wo^3
# overflows (OverflowError) from wo ~ 5.6e102.
MAX_BANDWIDTH = 1.0e4
# Below 1e-6 rad/s (a time constant of 12 days) a bandwidth is a mistake; far below, wo^3
# underflows to zero.
MIN_BANDWIDTH = 1.0e-6
# wo^3 at wo = MAX_BANDWIDTH: the tuner's box stops at 1e9, so this refuses only absurd
# gains, and it keeps the Routh product p1 p2 <= 1e24 and the discretisation finite.
MAX_ESO_GAIN = 1.0e12
# The simulator's 1 MHz rate limit; the ZOH correction gain is verified to full precision there.
MIN_SAMPLE_TIME = 1.0e-6


def _is_real(value) -> bool:
    """A real number (int, float, numpy scalar or 0-d array), not a bool nor a string."""
    if isinstance(value, (bool, np.bool_)):
        return False
    if isinstance(value, numbers.Real):
        return True
    return isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf"


def _real(field: str, value, allowed: str = "a finite real number") -> float:
    """``value`` as a float, refusing non-numbers (strings, bools, None) and non-finite values."""
    if not _is_real(value):
        raise ParameterError(field, value, f"{allowed} (got {type(value).__name__})")
    v = float(value)
    if not math.isfinite(v):
        raise ParameterError(field, value, allowed)
    return v


def _input_gain(field: str, value) -> tuple[float, float]:
    """(b, 1/b) for a finite non-zero input gain whose reciprocal is finite too."""
    allowed = "a finite non-zero real number with a finite reciprocal (|b0| >= 1e-300)"
    b = _real(field, value, allowed)
    if not abs(b) >= 1e-300:
        raise ParameterError(field, value, allowed)
    return b, 1.0 / b


def _bandwidth(field: str, value) -> float:
    allowed = (f"a finite real number in [{MIN_BANDWIDTH:g}, {MAX_BANDWIDTH:.0e}] rad/s ({MAX_BANDWIDTH:.0e} rad/s "
               f"is far beyond any usable bandwidth and keeps the gains <= {MAX_ESO_GAIN:.0e})")
    v = _real(field, value, allowed)
    if not MIN_BANDWIDTH <= v <= MAX_BANDWIDTH:
        raise ParameterError(field, value, allowed)
    return v


def gains_from_bandwidth(wo: float, field: str = "eso_bandwidth") -> tuple[float, float, float]:
    """ESO gains placing all three observer poles at -wo: (3 wo, 3 wo^2, wo^3).

    ``wo`` must lie in [MIN_BANDWIDTH, MAX_BANDWIDTH] = [1e-6, 1e4] rad/s; ``field`` names it
    in the refusal (the scenario layer passes its dotted key).

    Parameters
    ----------
    wo : float
        Observer bandwidth, rad/s.
    field : str, default "eso_bandwidth"
        The name a refusal gives ``wo``.

    Returns
    -------
    tuple of float
        (p1, p2, p3) in 1/s, 1/s^2, 1/s^3.
    """
    wo = _bandwidth(field, wo)
    return 3.0 * wo, 3.0 * wo**2, wo**3


def pd_from_bandwidth(wc: float, field: str = "controller_bandwidth") -> tuple[float, float]:
    """PD gains placing both closed-loop poles at -wc: (wc^2, 2 wc); ``wc`` in [1e-6, 1e4] rad/s.

    Parameters
    ----------
    wc : float
        Controller bandwidth, rad/s.
    field : str, default "controller_bandwidth"
        The name a refusal gives ``wc``.

    Returns
    -------
    tuple of float
        (kp, kd) in 1/s^2 and 1/s.
    """
    wc = _bandwidth(field, wc)
    return wc**2, 2.0 * wc


def observer_matrices(p) -> tuple[np.ndarray, np.ndarray]:
    """Continuous observer (Ao, Bo) with inputs [v, y].

    Parameters
    ----------
    p : sequence of float
        The ESO gains (p1, p2, p3).

    Returns
    -------
    Ao : numpy.ndarray
        (3, 3) state matrix ``[[-p1, 1, 0], [-p2, 0, 1], [-p3, 0, 0]]``.
    Bo : numpy.ndarray
        (3, 2) input matrix for ``[v, y]``.
    """
    p1, p2, p3 = p
    Ao = np.array([[-p1, 1.0, 0.0], [-p2, 0.0, 1.0], [-p3, 0.0, 0.0]])
    Bo = np.array([[0.0, p1], [1.0, p2], [0.0, p3]])
    return Ao, Bo


def check_eso_gains(p, field: str = "controller.eso_gains") -> tuple[float, float, float]:
    """Three finite gains, each at most MAX_ESO_GAIN = 1e12, whose polynomial
    s^3 + p1 s^2 + p2 s + p3 is Hurwitz.

    Parameters
    ----------
    p : sequence of float
        The ESO gains (p1, p2, p3).
    field : str, default "controller.eso_gains"
        The name a refusal gives them.

    Returns
    -------
    tuple of float
        The gains as floats.

    Raises
    ------
    qmadrc.errors.ParameterError
        If they are not three finite real numbers, one exceeds 1e12, or the polynomial is not
        Hurwitz (p1, p2, p3 > 0 and p1 p2 > p3).
    """
    try:
        items = list(p) if not isinstance(p, (str, bytes, dict)) else None
    except TypeError:
        items = None
    if items is None or not all(_is_real(v) for v in items):
        raise ParameterError(field, p, "three real numbers [p1, p2, p3]")
    if len(items) != 3:
        raise ParameterError(field, p, "three finite numbers [p1, p2, p3]")
    p = tuple(float(v) for v in items)
    if not all(math.isfinite(v) for v in p):
        raise ParameterError(field, list(p), "three finite numbers [p1, p2, p3]")
    if max(abs(v) for v in p) > MAX_ESO_GAIN:
        raise ParameterError(field, list(p), f"gains each <= {MAX_ESO_GAIN:.0e} (wo^3 at the {MAX_BANDWIDTH:.0e} rad/s "
                             "bandwidth limit; far larger gains overflow the observer's arithmetic)")
    p1, p2, p3 = p
    # Routh-Hurwitz for a cubic (p1 p2 <= 1e24: no overflow).
    if not (p1 > 0 and p2 > 0 and p3 > 0 and p1 * p2 > p3):
        raise ParameterError(field, list(p), "gains with s^3 + p1 s^2 + p2 s + p3 Hurwitz "
                             "(p1, p2, p3 > 0 and p1 p2 > p3)")
    return p


def discretise(p, T: float, method: str = "zoh", field: str = "controller.eso_gains"):
    """(Phi, Gam) of the discrete observer at sample time T; refuses an unstable result.

    ``Phi`` (3, 3) and ``Gam`` (3, 3) define, per sample, the correction
    ``xh += Gam[:, 2] (y - xh[0])`` and the prediction ``xh <- Phi xh + Gam[:, 0] v + Gam[:, 1] y``.
    ``T`` must be at least MIN_SAMPLE_TIME = 1e-6 s (the simulator's 1 MHz limit).

    Parameters
    ----------
    p : sequence of float
        The ESO gains (p1, p2, p3), checked by :func:`check_eso_gains`.
    T : float
        Sample time, s.
    method : {"zoh", "euler"}, default "zoh"
        The discretisation (the module's docstring).
    field : str, default "controller.eso_gains"
        The name a refusal gives the gains.

    Returns
    -------
    Phi : numpy.ndarray
        (3, 3) prediction matrix.
    Gam : numpy.ndarray
        (3, 3): columns are the gains of v, of y in the prediction, and the correction gain Lc.

    Raises
    ------
    qmadrc.errors.ParameterError
        On bad gains, sample time or method, or when the discrete observer's spectral radius is
        not below 1 (the message says what rate would do).
    """
    p = check_eso_gains(p, field)
    T = check_positive("controller.rate_hz (as the sample time 1 / rate_hz)", T)
    if T < MIN_SAMPLE_TIME:
        raise ParameterError("controller.rate_hz (as the sample time 1 / rate_hz)", T,
                             f"a sample time >= {MIN_SAMPLE_TIME:g} s (a rate of at most 1 MHz)")
    if method not in DISCRETISATIONS:
        raise ParameterError("controller.discretisation", method, f"one of {DISCRETISATIONS}")
    Phi, Gam, radius = discretise_unchecked(p, T, method)
    if not radius < 1.0:  # also NaN
        raise ParameterError(field, list(p), _unstable_message(p, T, method, radius))
    return Phi.copy(), Gam.copy()


def _unstable_message(p, T: float, method: str, radius: float) -> str:
    """The refusal text for an unstable discrete observer; never raises, whatever the gains."""
    with np.errstate(all="ignore"):
        try:
            lam = observer_poles(p)
            poles = ", ".join(f"{z:.4g}" for z in lam)
            # Forward Euler maps s to 1 + sT, inside the unit circle iff T < -2 Re(s) / |s|^2
            # = -2 Re(1/s) (the second form neither overflows nor underflows).
            tmax = float(np.min(-2.0 * np.real(1.0 / lam)))
        except (ArithmeticError, ValueError, np.linalg.LinAlgError):
            poles, tmax = "not computable", math.nan
        if method == "zoh":
            hint = ("'zoh' maps s to exp(sT), so the poles are too slow (or the gains too extreme) "
                    "for exp(sT) to stay inside the unit circle in floating point")
        elif math.isfinite(tmax) and tmax > 0.0:
            need = float(np.float64(1.0) / np.float64(tmax))
            hint = f"forward Euler needs a rate above {need:.4g} Hz, 'zoh' is stable at any rate"
        else:
            hint = "forward Euler has no stable rate for these gains, 'zoh' is stable at any rate"
    return (f"a stable discrete observer: with {method} at {1.0 / T:g} Hz its spectral radius is "
            f"{radius:.6f} >= 1 (continuous poles {poles}); {hint}")


def error_matrix(Phi, Gam) -> np.ndarray:
    """One sample's transition of the prediction error, Phi (I - Lc C): its eigenvalues are the
    discrete observer poles (Phi already holds the y-feedback of the Euler form).

    Parameters
    ----------
    Phi : numpy.ndarray
        (3, 3) prediction matrix from :func:`discretise`.
    Gam : numpy.ndarray
        (3, 3) input and correction gains from :func:`discretise`.

    Returns
    -------
    numpy.ndarray
        (3, 3).
    """
    C = np.array([[1.0, 0.0, 0.0]])
    return Phi - Phi @ Gam[:, 2:3] @ C


@lru_cache(maxsize=4096)
def discretise_unchecked(p: tuple, T: float, method: str):
    """The discrete observer of gains ``p`` without the stability check: ``(Phi, Gam, radius)``.

    Cached: batches and tuners discretise the same gains many times. Never raises on finite
    input: a result that is not finite gets radius inf (refused by :func:`discretise`).

    Parameters
    ----------
    p : tuple of float
        The gains (p1, p2, p3).
    T : float
        The period, s.
    method : str
        "zoh" or "euler".

    Returns
    -------
    tuple
        ``Phi``, ``Gam`` (3, 3) and the spectral radius of the estimation error's matrix.
    """
    with np.errstate(all="ignore"):
        Gam = np.zeros((3, 3))
        if method == "zoh":
            Phi = np.array([[1.0, T, 0.5 * T * T], [0.0, 1.0, T], [0.0, 0.0, 1.0]])  # expm(A T)
            Gam[:, 0] = (0.5 * T * T, T, 0.0)  # the input v enters the second state
            # Ackermann for the pair (Phi, C Phi): eig(Phi - Lc C Phi) = exp(s_i T). Done in the
            # scaled state (x1, T x2, T^2 x3), where Phi = [[1, 1, 1/2], [0, 1, 1], [0, 0, 1]] for
            # any T: the observability matrix in plain units has condition ~ 1/T^3.
            # The desired polynomial is evaluated as the product of (Ps - z_i) = (N + (1 - z_i)) with
            # 1 - z_i = -expm1(s_i T): expanded coefficients near (z - 1)^3 lose it all at high rates.
            Ps = np.array([[1.0, 1.0, 0.5], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
            N = Ps - np.eye(3)
            char = np.eye(3, dtype=complex)
            for s_i in observer_poles(p):
                char = char @ (N - np.expm1(s_i * T) * np.eye(3))
            char = char.real
            Cm = np.array([1.0, 0.0, 0.0]) @ Ps
            O = np.vstack([Cm, Cm @ Ps, Cm @ Ps @ Ps])
            try:  # Python floats: T**2 overflows or 1/T**2 divides by zero for absurd T
                scale = np.array([1.0, 1.0 / T, 1.0 / T**2])
            except ArithmeticError:
                return Phi, Gam, math.inf
            Gam[:, 2] = (char @ np.linalg.solve(O, np.array([0.0, 0.0, 1.0]))) * scale
        else:
            Ao, Bo = observer_matrices(p)
            Phi = np.eye(3) + Ao * T
            Gam[:, :2] = Bo * T
        E = error_matrix(Phi, Gam)
        if not (np.all(np.isfinite(Phi)) and np.all(np.isfinite(Gam)) and np.all(np.isfinite(E))):
            return Phi, Gam, math.inf
        radius = float(np.max(np.abs(np.linalg.eigvals(E))))
    return Phi, Gam, radius


def observer_poles(p) -> np.ndarray:
    """Roots of s^3 + p1 s^2 + p2 s + p3.

    Parameters
    ----------
    p : sequence of float
        The ESO gains (p1, p2, p3).

    Returns
    -------
    numpy.ndarray
        The three continuous observer poles, rad/s (complex).
    """
    return np.roots([1.0, *p])


# --- compiled kernels (used by the engine and by ADRC) --------------------------------------


@njit(cache=True, error_model="numpy")
def eso_correct(xh, Gam, ch, y):
    """xh[ch] += Lc (y - xh[ch, 0]) (the current-observer correction; Lc = 0 for Euler).

    Arrays are (n, 3), (n, 3, 3) and indexed by channel rather than sliced: a slice in the
    hot loop costs a reference-counted view.

    Parameters
    ----------
    xh : numpy.ndarray
        (n, 3) estimates (y_hat, ydot_hat, f_hat) of n channels, updated in place.
    Gam : numpy.ndarray
        (n, 3, 3) gains per channel; column 2 is Lc.
    ch : int
        The channel's row.
    y : float
        The measurement (the channel's unit: rad or m).
    """
    e = y - xh[ch, 0]
    for i in range(3):
        xh[ch, i] += Gam[ch, i, 2] * e


@njit(cache=True, error_model="numpy")
def eso_predict(xh, Phi, Gam, ch, v, y):
    """xh[ch] <- Phi[ch] xh[ch] + Gam[ch, :, 0] v + Gam[ch, :, 1] y in place.

    Parameters
    ----------
    xh : numpy.ndarray
        (n, 3) estimates of n channels, updated in place.
    Phi : numpy.ndarray
        (n, 3, 3) prediction matrices.
    Gam : numpy.ndarray
        (n, 3, 3) input gains (columns 0 and 1 used here).
    ch : int
        The channel's row.
    v : float
        The known input as the observer sees it, ``bhat * u`` (rad/s^2 or m/s^2).
    y : float
        The measurement (rad or m).
    """
    a = xh[ch, 0]
    b = xh[ch, 1]
    c = xh[ch, 2]
    for i in range(3):
        xh[ch, i] = Phi[ch, i, 0] * a + Phi[ch, i, 1] * b + Phi[ch, i, 2] * c + Gam[ch, i, 0] * v + Gam[ch, i, 1] * y


@njit(cache=True, error_model="numpy")
def adrc_law(xh, ch, r, dr, kp, kd, inv_b):
    """u = (u0 - f_hat) / bhat with u0 = kp (r - xh1) + kd (dr - xh2)  (Eqs. 17, 21); takes 1/bhat.

    Parameters
    ----------
    xh : numpy.ndarray
        (n, 3) estimates (y_hat, ydot_hat, f_hat).
    ch : int
        The channel's row.
    r : float
        Reference (rad or m).
    dr : float
        Reference rate (rad/s or m/s).
    kp : float
        Proportional gain, 1/s^2.
    kd : float
        Derivative gain, 1/s.
    inv_b : float
        1 / bhat, the reciprocal of the nominal input gain.

    Returns
    -------
    float
        The channel's input (N or N m).
    """
    return (kp * (r - xh[ch, 0]) + kd * (dr - xh[ch, 1]) - xh[ch, 2]) * inv_b


@dataclass
class ADRC:
    """A single-channel discrete linear ADRC block for plants ydd = f + b u.

    >>> from qmadrc.adrc import ADRC
    >>> c = ADRC(b0=25.0, dt=1e-3, eso_bandwidth=60.0, controller_bandwidth=10.0)
    >>> u = c.update(measurement=0.0, reference=0.1)
    >>> round(u, 12)                 # kp (r - y) / b0 = 100 * 0.1 / 25 at the first sample
    0.4

    Give either ``eso_gains`` (p1, p2, p3) or ``eso_bandwidth``; either ``kp``/``kd`` or
    ``controller_bandwidth``. ``u_limits`` clips the output and the clipped value is what
    the observer sees, as it must be.

    Every numeric argument must be a real number (not a string or a bool), finite, and in
    range: ``b0`` non-zero; ``dt`` >= 1e-6 s; ``kp``, ``kd`` > 0; the bandwidths in
    [1e-6, 1e4] rad/s; each ESO gain <= 1e12. :meth:`update` refuses a non-finite
    measurement or reference (a NaN would otherwise poison the observer for good) and
    leaves the state as it was.

    Parameters
    ----------
    b0 : float
        Nominal input gain bhat of ``ydd = f + b u`` (the plant's unit per unit of u).
    dt : float
        Sample time, s.
    eso_gains : tuple of float or None, default None
        Observer gains (p1, p2, p3); exclusive with ``eso_bandwidth``.
    eso_bandwidth : float or None, default None
        Observer bandwidth wo, rad/s (all poles at -wo).
    kp : float or None, default None
        Proportional gain, 1/s^2 (with ``kd``).
    kd : float or None, default None
        Derivative gain, 1/s (with ``kp``).
    controller_bandwidth : float or None, default None
        Controller bandwidth wc, rad/s (kp = wc^2, kd = 2 wc); exclusive with ``kp``/``kd``.
    discretisation : {"zoh", "euler"}, default "zoh"
        The observer's discretisation (the module's docstring).
    u_limits : tuple of float, default (-inf, inf)
        (low, high) clip of the output, low < high.
    """

    b0: float
    dt: float
    eso_gains: tuple | None = None
    eso_bandwidth: float | None = None
    kp: float | None = None
    kd: float | None = None
    controller_bandwidth: float | None = None
    discretisation: str = "zoh"
    u_limits: tuple[float, float] = (-math.inf, math.inf)

    def __post_init__(self):
        ensure_fresh_cache()
        self.b0, self._inv_b0 = _input_gain("b0", self.b0)
        dt_allowed = f"a finite sample time in s, >= {MIN_SAMPLE_TIME:g} (a rate of at most 1 MHz)"
        self.dt = _real("dt", self.dt, dt_allowed)
        if not self.dt >= MIN_SAMPLE_TIME:
            raise ParameterError("dt", self.dt, dt_allowed)
        if (self.eso_gains is None) == (self.eso_bandwidth is None):
            raise ParameterError("eso_gains/eso_bandwidth", (self.eso_gains, self.eso_bandwidth),
                                 "exactly one of the two given")
        if self.eso_gains is None:
            self.eso_bandwidth = _bandwidth("eso_bandwidth", self.eso_bandwidth)
            self.eso_gains = gains_from_bandwidth(self.eso_bandwidth)
        else:
            self.eso_gains = check_eso_gains(self.eso_gains, "eso_gains")
        if self.controller_bandwidth is not None:
            if self.kp is not None or self.kd is not None:
                raise ParameterError("kp/kd/controller_bandwidth", self.controller_bandwidth,
                                     "either kp and kd, or controller_bandwidth, not both")
            self.controller_bandwidth = _bandwidth("controller_bandwidth", self.controller_bandwidth)
            self.kp, self.kd = pd_from_bandwidth(self.controller_bandwidth)
        if self.kp is None or self.kd is None:
            raise ParameterError("kp/kd", (self.kp, self.kd), "both given (or controller_bandwidth)")
        for name in ("kp", "kd"):
            v = _real(name, getattr(self, name), "a finite real number > 0")
            if not v > 0.0:
                raise ParameterError(name, v, "a finite real number > 0")
            setattr(self, name, v)
        self.u_limits = self._check_limits(self.u_limits)
        if self.discretisation not in DISCRETISATIONS:
            raise ParameterError("discretisation", self.discretisation, f"one of {DISCRETISATIONS}")
        Phi, Gam = discretise(self.eso_gains, self.dt, self.discretisation, "eso_gains")
        self.Phi, self.Gam = Phi[None], Gam[None]
        self.xh = np.zeros((1, 3))
        self.u = 0.0
        self._estimate = (0.0, 0.0, 0.0)
        self._started = False

    @staticmethod
    def _check_limits(limits) -> tuple[float, float]:
        allowed = "(low, high): two real numbers (+-inf allowed, not NaN) with low < high"
        try:
            lo, hi = limits
        except (TypeError, ValueError):
            raise ParameterError("u_limits", limits, allowed) from None
        if not (_is_real(lo) and _is_real(hi)) or not float(lo) < float(hi):
            raise ParameterError("u_limits", limits, allowed)
        return float(lo), float(hi)

    def reset(self, measurement: float = 0.0, velocity: float = 0.0, disturbance: float = 0.0):
        """Restart the observer at a known state (bumpless start).

        Parameters
        ----------
        measurement : float, default 0.0
            y_hat, the measured output's estimate.
        velocity : float, default 0.0
            ydot_hat, its rate's estimate.
        disturbance : float, default 0.0
            f_hat, the total disturbance's estimate.
        """
        state = (_real("measurement", measurement), _real("velocity", velocity),
                 _real("disturbance", disturbance))
        self.xh[0] = state
        self._estimate = tuple(self.xh[0])
        self._started = True

    def update(self, measurement: float, reference: float, reference_rate: float = 0.0,
               b0: float | None = None) -> float:
        """One sample: the control for this sample from the current estimate, then the observer step.

        ``b0`` overrides the input gain for this sample (for a plant whose gain varies); it
        must be finite and non-zero. A non-finite (or non-numeric) argument is refused with
        :class:`ParameterError` before anything changes. The first call, without a
        :meth:`reset`, starts the observer at the measurement.

        Parameters
        ----------
        measurement : float
            The output y at this sample.
        reference : float
            The set-point r.
        reference_rate : float, default 0.0
            Its rate dr/dt.
        b0 : float or None, default None
            This sample's input gain (None: the constructor's).

        Returns
        -------
        float
            The control u, clipped to ``u_limits``.
        """
        y = _real("measurement", measurement)
        r = _real("reference", reference)
        dr = _real("reference_rate", reference_rate)
        b, inv_b = (self.b0, self._inv_b0) if b0 is None else _input_gain("b0", b0)
        if not self._started:
            self.reset(y)
        eso_correct(self.xh, self.Gam, 0, y)
        self._estimate = tuple(self.xh[0])
        u = adrc_law(self.xh, 0, r, dr, self.kp, self.kd, inv_b)
        u = min(max(u, self.u_limits[0]), self.u_limits[1])
        eso_predict(self.xh, self.Phi, self.Gam, 0, b * u, y)
        self.u = u
        return u

    @property
    def estimate(self) -> tuple[float, float, float]:
        """(y_hat, ydot_hat, f_hat) at the last sample, the one the last control used."""
        return self._estimate
