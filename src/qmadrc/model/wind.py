"""Wind beyond Eq. 4: gusts (``[[gust]]``: a 1-cosine pulse or MIL-F-8785C's rise-and-hold) and Dryden
turbulence (``[turbulence]``).

Both give a wind velocity w (m/s, world frame) that acts through the translational drag of
Eq. 1: the drag term on x, y and z becomes ``-k_i (v_i - w_i)`` (the airspeed, not the ground
speed). The engine evaluates w once per control period and holds it over the period.

Gust, on one world axis, of one of two shapes (``shape``)::

    "1-cosine" (the default; the full pulse of FAR / CS 25.341, gust gradient H = D / 2):
    w(t) = A / 2 (1 - cos(2 pi (t - t0) / D))     for t0 <= t <= t0 + D, else 0

    "mil-f-8785c" (the discrete gust of MIL-F-8785C 3.7.4 / MIL-HDBK-1797, gust length d_m = D):
    w(t) = A / 2 (1 - cos(pi (t - t0) / D))       for t0 <= t <= t0 + D,
    w(t) = A                                      for t > t0 + D (held to the end of the run), else 0

Turbulence: the Dryden forms of MIL-F-8785C (MIL-HDBK-1797's low-altitude model; its 2 L_v and
2 L_w are the L_v and L_w here), with the frozen field carried past at the airspeed V::

    Phi_u(w) = sigma_u^2 2 L_u / (pi V) / (1 + (L_u w / V)^2)
    Phi_v(w) = sigma_v^2 L_v / (pi V) (1 + 3 (L_v w / V)^2) / (1 + (L_v w / V)^2)^2   (w likewise)

    low altitude (h in ft):  L_w = h,  L_u = L_v = h / (0.177 + 0.000823 h)^1.2,
                             sigma_w = 0.1 W20,  sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4

u is along world x, v along y, w along z. Each axis is a shaping filter driven by white noise
and sampled exactly (the discrete process has the continuous one's covariance at the ticks),
started in its stationary distribution, from a seeded stream of its own.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict

import numpy as np
from numba import njit

from ..blocks import _layout as L
from ..errors import InertSetting, ScenarioError, ScenarioWarning, show
from ..config.fields import Key, Table, choice, flag_key, number_key, required, section_class

AXES = ("x", "y", "z")
FT = 0.3048  # m
_TIME = dict(lo=0.0, hi=1e6)


def _amplitude(key, v, cur=None):
    return required(key, v, "the peak wind speed, m/s", lo=-100.0, hi=100.0)


def _start(key, v, cur=None):
    return required(key, v, "a time, s", **_TIME)


def _duration(key, v, cur=None):
    return required(key, v, "a length of time > 0, s", lo=0.0, hi=1e6, lo_open=True)


SHAPES = ("1-cosine", "mil-f-8785c")
GUST_TABLE = Table("gust", [
    Key("axis", "x", lambda k, v, cur: choice(k, v, AXES), check=lambda k, v: choice(k, v, AXES),
        doc="world axis the gust blows along"),
    Key("amplitude", None, _amplitude, check=_amplitude, doc="peak wind speed A, m/s (signed)"),
    Key("start", None, _start, check=_start, doc="t0, s"),
    Key("duration", None, _duration, check=_duration,
        doc="D, s: the whole pulse (1-cosine) or the rise to A (mil-f-8785c)"),
    Key("shape", "1-cosine", lambda k, v, cur: choice(k, v, SHAPES), check=lambda k, v: choice(k, v, SHAPES),
        doc="'1-cosine': the full pulse, back to 0 after D (FAR/CS 25.341); 'mil-f-8785c': rises as a "
            "half 1-cosine over D, then holds A"),
])
Gust = section_class("Gust", GUST_TABLE, __name__, "A gust on one world axis: a 1-cosine pulse or MIL-F-8785C's "
                                                   "rise-and-hold.")

TURBULENCE_TABLE = Table("turbulence", [
    flag_key("enabled", False, "Dryden turbulence on x, y and z"),
    number_key("w20", 7.7, "wind speed at 20 ft, m/s (MIL-F-8785C: light 7.7, moderate 15.4, severe 23.2)",
               lo=0.0, hi=50.0),
    number_key("altitude", 10.0, "height for the scale lengths and intensities, m (the low-altitude model: "
               "below 1000 ft; 3 m at least)", lo=3.0, hi=304.8),
    number_key("airspeed", 5.0, "speed V at which the frozen field passes the vehicle, m/s", lo=0.1, hi=100.0),
    number_key("seed", 0, "the turbulence stream's seed", lo=0, hi=2**53 - 1, integer=True),
])
Turbulence = section_class("Turbulence", TURBULENCE_TABLE, __name__, "Dryden turbulence (MIL-F-8785C forms).")


def parse_gusts(data) -> tuple:
    """``[[gust]]`` tables -> a tuple of Gust (replaces the current ones).

    Parameters
    ----------
    data : list of dict
        The TOML array of ``[[gust]]`` tables (at most ``_layout.NGUST``).

    Returns
    -------
    tuple of Gust

    Raises
    ------
    qmadrc.errors.ScenarioError
        Naming ``gust[i].<key>`` for a malformed entry, or when too many are given.
    """
    if not isinstance(data, list):
        raise ScenarioError(f"gust must be an array of tables ([[gust]] in TOML), got {show(data)}")
    if len(data) > L.NGUST:
        raise ScenarioError(f"gust: {len(data)} gusts given, at most {L.NGUST}")
    out = []
    for i, d in enumerate(data):
        values = Table(f"gust[{i}]", GUST_TABLE.keys).parse(d, GUST_TABLE.defaults())
        for k, check in (("amplitude", _amplitude), ("start", _start), ("duration", _duration),
                         ("shape", lambda k, v: choice(k, v, SHAPES))):
            check(f"gust[{i}].{k}", values[k])
        out.append(Gust(**values))
    return tuple(out)


def dump_gusts(gusts) -> list:
    """The gusts as a TOML array of tables (the inverse of :func:`parse_gusts`).

    Parameters
    ----------
    gusts : iterable of Gust
        The scenario's gusts.

    Returns
    -------
    list of dict
        One table per gust; ``shape`` is left out when it is the default ``"1-cosine"``.
    """
    out = []
    for g in gusts:
        d = GUST_TABLE.dump(asdict(g))
        if d.get("shape") == "1-cosine":  # the default: files written before the key stay as they were
            del d["shape"]
        out.append(d)
    return out


def dryden(t: Turbulence) -> dict:
    """Scale lengths (m) and intensities (m/s) per axis, low-altitude model.

    Parameters
    ----------
    t : Turbulence
        Gives ``w20`` (m/s) and ``altitude`` (m).

    Returns
    -------
    dict
        {"x": (L_u, sigma_u), "y": (L_v, sigma_v), "z": (L_w, sigma_w)}: m and m/s.
    """
    h = t.altitude / FT
    a = 0.177 + 0.000823 * h
    Lu = h / a ** 1.2 * FT
    sw = 0.1 * t.w20
    su = sw / a ** 0.4
    return {"x": (Lu, su), "y": (Lu, su), "z": (h * FT, sw)}


def _filter(axis: str, Ls: float, sigma: float, V: float):
    """Shaping filter (A, B, c) with unit white-noise intensity, output variance sigma^2."""
    import scipy.linalg  # here: importing it costs 0.1 s that a run without turbulence need not pay

    tau = Ls / V
    if axis == "x":  # first order
        A = np.array([[-1.0 / tau, 0.0], [0.0, -1.0]])
        B = np.array([1.0, 0.0])
        c0 = np.array([1.0, 0.0])
    else:  # (1 + sqrt(3) tau s) / (1 + tau s)^2
        A = np.array([[0.0, 1.0], [-1.0 / tau**2, -2.0 / tau]])
        B = np.array([0.0, 1.0])
        c0 = np.array([1.0, math.sqrt(3.0) * tau])
    Pinf = scipy.linalg.solve_continuous_lyapunov(A, -np.outer(B, B))
    if axis == "x":
        Pinf[1, :] = Pinf[:, 1] = 0.0
    c = c0 * (sigma / math.sqrt(c0 @ Pinf @ c0)) if sigma > 0 else np.zeros(2)
    return A, B, c, Pinf


def _chol(M) -> tuple:
    """Lower Cholesky factor (l11, l21, l22) of a 2x2 covariance that may be singular."""
    l11 = math.sqrt(max(M[0, 0], 0.0))
    l21 = M[1, 0] / l11 if l11 > 0 else 0.0
    l22 = math.sqrt(max(M[1, 1] - l21 * l21, 0.0))
    return l11, l21, l22


def discrete(axis: str, Ls: float, sigma: float, V: float, Tc: float):
    """Exact sampling of the axis's filter: Phi, chol(Qd), c, chol(Pinf) (Van Loan's method).

    Parameters
    ----------
    axis : {"x", "y", "z"}
        ``"x"`` has the first-order (u) form, ``"y"`` and ``"z"`` the second-order (v, w) one.
    Ls : float
        Scale length, m.
    sigma : float
        Intensity (the output's standard deviation), m/s.
    V : float
        Airspeed, m/s.
    Tc : float
        Sample time (the control period), s.

    Returns
    -------
    Phi : numpy.ndarray
        (2, 2) state transition over ``Tc``.
    lq : tuple of float
        (l11, l21, l22), the lower Cholesky factor of the process noise covariance Qd.
    c : numpy.ndarray
        (2,) output row, m/s per unit state.
    lp : tuple of float
        The lower Cholesky factor of the stationary covariance (to start in it).
    """
    import scipy.linalg

    A, B, c, Pinf = _filter(axis, Ls, sigma, V)
    n = 2
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = np.outer(B, B)
    M[n:, n:] = A.T
    E = scipy.linalg.expm(M * Tc)
    Phi = E[n:, n:].T
    Qd = Phi @ E[:n, n:]
    Qd = 0.5 * (Qd + Qd.T)
    if axis == "x":
        Phi[1, :] = Phi[:, 1] = 0.0
        Qd[1, :] = Qd[:, 1] = 0.0
    return Phi, _chol(Qd), c, _chol(Pinf)


def pack(P: np.ndarray, scenario, Tc: float) -> None:
    """The gusts and the turbulence filters into their slots of ``P`` (see qmadrc._layout).

    Parameters
    ----------
    P : numpy.ndarray
        The packed plant vector, written in place.
    scenario : qmadrc.scenario.Scenario
        Gives ``gusts`` and ``turbulence``.
    Tc : float
        The control period, s (the turbulence is sampled at it).
    """
    gusts = scenario.gusts
    P[L.GUST_N] = len(gusts)
    for i, g in enumerate(gusts):
        j = L.GUST + 4 * i
        # The shape shares the axis slot (axis + 3 x shape index), so the layout keeps 4 per gust.
        P[j:j + 4] = (AXES.index(g.axis) + 3 * SHAPES.index(g.shape), g.amplitude, g.start, g.duration)
    t = scenario.turbulence
    if t is None or not t.enabled:
        return
    P[L.TURB_ON] = 1.0
    P[L.TURB_SEED] = float(t.seed)
    for i, (axis, (Ls, sigma)) in enumerate(dryden(t).items()):
        Phi, lq, c, lp = discrete(axis, Ls, sigma, t.airspeed, Tc)
        j = L.TURB + L.TURB_AXIS * i
        P[j:j + 4] = Phi.ravel()
        P[j + 4:j + 7] = lq
        P[j + 7:j + 9] = c
        P[j + 9:j + 12] = lp


def check(scenario) -> None:
    """Gusts and turbulence act through the drag: refuse them on an axis without drag. Warn
    (:class:`~qmadrc.errors.ScenarioWarning`) of a gust that starts at or after the end of the run.

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario
        The scenario.

    Raises
    ------
    qmadrc.errors.ScenarioError
        For a gust on an axis with no drag, or turbulence while an axis has none.
    """
    k = scenario.disturbances.drag.effective
    drag = {"x": k[4], "y": k[5], "z": k[3]}
    name = {"x": "disturbances.drag_k[4] (x)", "y": "disturbances.drag_k[5] (y)", "z": "disturbances.drag_k[3] (z)"}
    for i, g in enumerate(scenario.gusts):
        if drag[g.axis] <= 0.0:
            raise ScenarioError(f"gust[{i}] blows along {g.axis}, but the wind acts through the drag (Eq. 1) and "
                                f"{name[g.axis]} is 0 or disturbances.drag is off: enable the drag")
    T = scenario.simulation.duration
    for i, g in enumerate(scenario.gusts):
        if g.start >= T:
            warnings.warn(InertSetting(f"gust[{i}].start = {g.start:g} s is at or after the end of the run "
                                       f"(simulation.duration = {T:g} s): the gust never blows", f"gust[{i}]"),
                          stacklevel=3)
    t = scenario.turbulence
    if t is not None and t.enabled and min(drag.values()) <= 0.0:
        ax = min(drag, key=drag.get)
        raise ScenarioError(f"turbulence.enabled: the wind acts through the drag (Eq. 1) and {name[ax]} is 0 or "
                            f"disturbances.drag is off: enable the drag")


def active(P) -> bool:
    """Whether the packed vector ``P`` has gusts or turbulence (the wind needs computing).

    Parameters
    ----------
    P : numpy.ndarray
        The packed plant vector.

    Returns
    -------
    bool
    """
    return P[L.GUST_N] > 0 or P[L.TURB_ON] != 0.0


# --- compiled: the wind velocity at a control tick -------------------------------------------


@njit(cache=True, error_model="numpy")
def gust_velocity(t, P, w):
    """Adds every gust's velocity at t to ``w`` (3).

    Parameters
    ----------
    t : float
        Time, s.
    P : numpy.ndarray
        The packed plant vector (its gust slots).
    w : numpy.ndarray
        (3,) wind velocity (x, y, z), m/s, world frame; added to in place.
    """
    for i in range(int(P[L.GUST_N])):
        j = L.GUST + 4 * i
        s = (t - P[j + 2]) / P[j + 3]
        code = int(P[j])
        if code < 3:  # the full 1-cosine pulse
            if 0.0 <= s <= 1.0:
                w[code] += 0.5 * P[j + 1] * (1.0 - math.cos(2.0 * math.pi * s))
        elif s >= 0.0:  # MIL-F-8785C: half a 1-cosine up to A, then held
            w[code - 3] += 0.5 * P[j + 1] * (1.0 - math.cos(math.pi * s)) if s <= 1.0 else P[j + 1]


@njit(cache=True, error_model="numpy")
def turbulence_start(P, S, n):
    """Filter states (3, 2) drawn from the stationary distribution, from standard normals n (6).

    Parameters
    ----------
    P : numpy.ndarray
        The packed plant vector (its turbulence slots).
    S : numpy.ndarray
        (3, 2) filter states, one row per axis, written in place.
    n : numpy.ndarray
        (6,) standard normal draws.
    """
    for i in range(3):
        j = L.TURB + L.TURB_AXIS * i + 9
        S[i, 0] = P[j] * n[2 * i]
        S[i, 1] = P[j + 1] * n[2 * i] + P[j + 2] * n[2 * i + 1]


@njit(cache=True, error_model="numpy")
def turbulence_output(P, S, w):
    """Adds the turbulence velocity c S of each axis to ``w`` (3).

    Parameters
    ----------
    P : numpy.ndarray
        The packed plant vector (its turbulence slots).
    S : numpy.ndarray
        (3, 2) filter states.
    w : numpy.ndarray
        (3,) wind velocity, m/s, world frame; added to in place.
    """
    for i in range(3):
        j = L.TURB + L.TURB_AXIS * i
        w[i] += P[j + 7] * S[i, 0] + P[j + 8] * S[i, 1]


@njit(cache=True, error_model="numpy")
def turbulence_advance(P, S, n):
    """One control period: S <- Phi S + chol(Qd) n, from standard normals n (6).

    Parameters
    ----------
    P : numpy.ndarray
        The packed plant vector (its turbulence slots).
    S : numpy.ndarray
        (3, 2) filter states, advanced in place.
    n : numpy.ndarray
        (6,) standard normal draws.
    """
    for i in range(3):
        j = L.TURB + L.TURB_AXIS * i
        a = S[i, 0]
        b = S[i, 1]
        S[i, 0] = P[j] * a + P[j + 1] * b + P[j + 4] * n[2 * i]
        S[i, 1] = P[j + 2] * a + P[j + 3] * b + P[j + 5] * n[2 * i] + P[j + 6] * n[2 * i + 1]
