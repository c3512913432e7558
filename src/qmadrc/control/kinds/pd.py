"""PD per channel on the measured outputs and rates, with the model's gravity fed forward and
its input gains inverted (the ADRC's law without the observer): the baseline ADRC must beat."""

from __future__ import annotations

from numba import njit

from ...blocks import _layout as L
from ...blocks.channels import INPUT, STATE
from .base import GAIN_KEYS, K_KD, K_KP, pack_gains, pd_text, table2_pd

NAME = "pd"
CODE = 1
COLUMNS = ()
KEYS = list(GAIN_KEYS)
SUPPORTS = frozenset({"analysis"})
pack = pack_gains  # kp and kd are all it has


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
    return f"PD without observer ({c.rate_hz:g} Hz); {gains(c, chans)}"


def gains(c, chans) -> str:
    """kp and kd of ``chans`` as run, and whether they are Table 2's.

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
    return lead + pd_text(c, chans) + (" (Table 2 PD gains)" if table2_pd(c, chans) else " (not Table 2's PD gains)")


def law(c, ch) -> dict:
    """The channel's law for the frequency analysis: a PD on the measured output and rate.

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
    return {"form": "state", "kp": c.kp[ch], "kd": c.kd[ch], "ki": 0.0}


@njit(cache=True, error_model="numpy")
def command(C, XC, xh, ym, r, dr, ib, Pn, Tc, U):
    """The PD law per channel on the measured output and rate (contract item 5).

    ``u = (kp (r - y) + kd (dr - ydot) [+ g on altitude]) / b``, ``y`` and ``ydot`` read from
    ``ym``.

    Parameters
    ----------
    C : ndarray, shape (C_SIZE,)
        The controller vector (:data:`qmadrc.controllers.base.CONTROL`); its ``kp``, ``kd`` are read.
    XC : ndarray, shape (4, NXC)
        The kind's state per channel (unused).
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
    # Rates are taken as measured (gyros, vertical speed); gravity is fed forward.
    for ch in range(4):
        u0 = C[K_KP + ch] * (r[ch] - ym[STATE[ch]]) + C[K_KD + ch] * (dr[ch] - ym[STATE[ch] + 1])
        if ch == 3:
            u0 += Pn[L.GRAV]
        U[INPUT[ch]] = u0 * ib[ch]
