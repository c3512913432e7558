"""PID per channel with back-calculation anti-windup: the PD baseline plus an integral of the
tracking error, so a constant disturbance is rejected without an observer.

Per channel, in the acceleration units of the channel's double integrator ``ydd = b u``:

    u0 = kp e + kd (dr - rate) + I + g (altitude),   u = u0 / b_model,   e = r - y
    I <- I + Tc (ki e + (b_model (u_applied - u) / Tt))

The second term of the update (back-calculation, Astrom and Hagglund) bleeds the integral
off while the rotors saturate, with time constant ``Tt = anti_windup_time``; without it the
integral winds up during a saturated take-off and overshoots.
"""

from __future__ import annotations

from numba import njit

from ...blocks import _layout as L
from ..adrc import PAPER_PD
from ...blocks.channels import INPUT, NAMES, STATE
from ...config.fields import Key, per_channel_numbers
from .base import C_K, GAIN_KEYS, K_KD, K_KP, fmt, pack_gains, pd_text, table2_pd

NAME = "pid"
CODE = 3
K_KI = C_K + 8
K_IAW = C_K + 12  # 1 / anti_windup_time
COLUMNS = ("int_phi", "int_theta", "int_psi", "int_z")
KEYS = list(GAIN_KEYS) + [
    # Default ki = kp kd / 10: a tenth of the Routh limit kp kd of s^3 + kd s^2 + kp s + ki.
    Key("ki", lambda: {ch: round(g[0] * g[1] / 10.0, 4) for ch, g in PAPER_PD.items()},
        **per_channel_numbers(0.0, 1e8), doc="integral gain per channel (pid); with 0 only the anti-windup term drives the integral"),
    Key("anti_windup_time", lambda: {ch: 0.2 for ch in NAMES}, **per_channel_numbers(1e-4, 1e4),
        doc="back-calculation time constant Tt per channel, s (pid)"),
]

SUPPORTS = frozenset({"analysis"})


def describe(c, chans) -> str:
    """The caption's controller part (contract item 8).

    Parameters
    ----------
    c : Controller
        The configuration of this kind.
    chans : list of str
        The channels the figure shows.

    Returns
    -------
    str
    """
    return f"PID with anti-windup, without observer ({c.rate_hz:g} Hz); {gains(c, chans)}"


def gains(c, chans) -> str:
    """kp, kd and ki of ``chans`` as run, and whether kp and kd are Table 2's.

    Parameters
    ----------
    c : Controller
        The configuration of this kind.
    chans : list of str
        The channels the figure shows.

    Returns
    -------
    str
    """
    lead = f"{chans[0]} gains " if len(chans) == 1 else "gains "
    txt = pd_text(c, chans) + ", ki " + ", ".join(fmt(c.ki[ch]) for ch in chans)
    return lead + txt + (" (Table 2 PD gains)" if table2_pd(c, chans) else " (not Table 2's PD gains)")


def law(c, ch) -> dict:
    """The channel's law for the frequency analysis: a PID on the measured output and rate.

    Parameters
    ----------
    c : Controller
        The configuration of this kind.
    ch : str
        The channel.

    Returns
    -------
    dict
        ``form`` ("observer" or "state") and the gains (contract item 9).
    """
    return {"form": "state", "kp": c.kp[ch], "kd": c.kd[ch], "ki": c.ki[ch]}


def pack(c, C) -> None:
    """kp, kd, ki and 1 / anti_windup_time of every channel into the kind's block (contract item 4).

    Parameters
    ----------
    c : Controller
        The configuration of this kind.
    C : ndarray, shape (C_SIZE,)
        The controller vector; ``C[C_K:C_K + 16]`` is written.
    """
    pack_gains(c, C)
    for i, ch in enumerate(NAMES):
        C[K_KI + i] = c.ki[ch]
        C[K_IAW + i] = 1.0 / c.anti_windup_time[ch]


@njit(cache=True, error_model="numpy")
def command(C, XC, xh, ym, r, dr, ib, Pn, Tc, U):
    """The PID law per channel: the PD law plus the integral ``XC[ch, 0]`` (contract item 5).

    ``u = (kp (r - y) + kd (dr - ydot) + I [+ g on altitude]) / b``, ``y`` and ``ydot`` read
    from ``ym``; :func:`after` updates ``I``.

    Parameters
    ----------
    C : ndarray, shape (C_SIZE,)
        The controller vector (:data:`qmadrc.controllers.base.CONTROL`); its ``kp``, ``kd`` are read.
    XC : ndarray, shape (4, NXC)
        The kind's state per channel; column 0 is the integral, m/s^2 or rad/s^2.
    xh : ndarray, shape (4, 3)
        The extended state observers' estimates (output, rate, total disturbance) per
        channel (unused).
    ym : ndarray, shape (12,)
        The measurements in state order (phi, dphi, theta, dtheta, psi, dpsi, z, dz, x, dx, y,
        dy; rad, rad/s, m, m/s), the law's inputs.
    r, dr : ndarray, shape (4,)
        The references (rad, rad, rad, m) and their slopes (rad/s, m/s), channel order roll,
        pitch, yaw, altitude.
    ib : ndarray, shape (4,)
        The inverse input gains 1 / b of the kind's model of the vehicle, per channel.
    Pn : ndarray
        The model's packed parameters (:mod:`qmadrc._layout`); ``Pn[GRAV]``, its gravity
        (m/s^2), is fed forward.
    Tc : float
        The control period, s (unused).
    U : ndarray, shape (4,)
        The commanded U1, U2, U3 (N) and U4 (N m), written.
    """
    for ch in range(4):
        u0 = C[K_KP + ch] * (r[ch] - ym[STATE[ch]]) + C[K_KD + ch] * (dr[ch] - ym[STATE[ch] + 1]) + XC[ch, 0]
        if ch == 3:
            u0 += Pn[L.GRAV]
        U[INPUT[ch]] = u0 * ib[ch]


@njit(cache=True, error_model="numpy")
def after(C, XC, ym, r, dr, U, Ua, b, Tc):
    """The integrals' update with back-calculation anti-windup (contract item 6).

    ``I <- I + Tc (ki (r - y) + b (Ua - U) / Tt)`` per channel, ``y`` read from ``ym``.

    Parameters
    ----------
    C : ndarray, shape (C_SIZE,)
        The controller vector; its ``ki`` and ``1 / Tt`` are read.
    XC : ndarray, shape (4, NXC)
        The kind's state; column 0, the integral (rad/s^2 or m/s^2), updated in place.
    ym : ndarray, shape (12,)
        The measurements in state order (rad, rad/s, m, m/s).
    r, dr : ndarray, shape (4,)
        The references (rad, rad, rad, m) and their slopes (unused), channel order.
    U : ndarray, shape (4,)
        The commanded U1..U4 (N, N, N, N m).
    Ua : ndarray, shape (4,)
        The applied (saturated) U1..U4 (N, N, N, N m).
    b : ndarray, shape (4,)
        The model's input gains per channel.
    Tc : float
        The control period, s.
    """
    for ch in range(4):
        j = INPUT[ch]
        XC[ch, 0] += Tc * (C[K_KI + ch] * (r[ch] - ym[STATE[ch]]) + C[K_IAW + ch] * b[ch] * (Ua[j] - U[j]))


@njit(cache=True, error_model="numpy")
def log(XC, out):
    """The integrals into the columns ``int_phi`` .. ``int_z`` (contract item 7).

    Parameters
    ----------
    XC : ndarray, shape (4, NXC)
        The kind's state; column 0, the integral per channel.
    out : ndarray, shape (NEXTRA,)
        The extra columns, written.
    """
    for ch in range(4):
        out[ch] = XC[ch, 0]
