"""Linear ADRC (the paper's controller): the extended state observer's estimates, the
disturbance cancelled and a PD on the estimated states (Eqs. 17, 21).

The observer itself (:mod:`qmadrc.adrc`: discretisation, the compiled correct/predict steps)
runs in the engine for every kind, so its estimates are logged whatever controls the vehicle;
this module only uses them.
"""

from __future__ import annotations

import math

from numba import njit

from .. import adrc as eso
from ...blocks.channels import INPUT
from .base import GAIN_KEYS, K_KD, K_KP, fmt, same, pack_gains, pd_text, table2_pd

NAME = "adrc"
CODE = 2
COLUMNS = ()
KEYS = list(GAIN_KEYS)
SUPPORTS = frozenset({"tuning", "analysis"})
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
    return f"ADRC ({c.discretisation.upper()} ESO, {c.rate_hz:g} Hz); {gains(c, chans)}"


def gains(c, chans) -> str:
    """The observer and PD gains of ``chans`` as run, and whether they are Table 2's.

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
    pd, pd_t2 = pd_text(c, chans), table2_pd(c, chans)
    obs = [tuple(c.eso_gains[ch]) for ch in chans]
    eso_t2 = all(same(g, eso.PAPER_ESO_GAINS) for g in obs)
    if len(chans) == 1:
        txt = f"{chans[0]} gains ESO p1, p2, p3 = {', '.join(map(fmt, obs[0]))}, {pd}"
    elif all(same(g, obs[0]) for g in obs):
        txt = f"gains ESO p1, p2, p3 = {', '.join(map(fmt, obs[0]))} (all channels); {pd}"
    else:
        txt = ("gains ESO p1, p2, p3: " + "; ".join(f"{ch} {', '.join(map(fmt, g))}" for ch, g in zip(chans, obs))
               + f"; {pd}")
    if eso_t2 and pd_t2:
        tag = "Table 2 gains"
    elif eso_t2:
        tag = "ESO gains as in Table 2, PD gains not"
    elif pd_t2:
        tag = "PD gains as in Table 2, ESO gains not"
    else:
        tag = "gains differ from Table 2"
    bs = [(ch, c.bhat_scale[ch]) for ch in chans if not math.isclose(c.bhat_scale[ch], 1.0)]
    if bs:
        txt += "; b0 scaled " + ", ".join(f"x{fmt(s)} ({ch})" for ch, s in bs)
    return f"{txt} ({tag})"


def law(c, ch) -> dict:
    """The channel's law for the frequency analysis: the PD on the observer's estimates.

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
    return {"form": "observer", "kp": c.kp[ch], "kd": c.kd[ch]}


@njit(cache=True, error_model="numpy")
def command(C, XC, xh, ym, r, dr, ib, Pn, Tc, U):
    """The ADRC law per channel on the observer's estimates, disturbance cancelled (contract item 5).

    ``u = (kp (r - y_hat) + kd (dr - ydot_hat) - f_hat) / b`` into the channel's input
    (:func:`qmadrc.adrc.adrc_law`).

    Parameters
    ----------
    C : ndarray, shape (C_SIZE,)
        The controller vector (:data:`qmadrc.controllers.base.CONTROL`); its ``kp``, ``kd`` are read.
    XC : ndarray, shape (4, NXC)
        The kind's state per channel (unused).
    xh : ndarray, shape (4, 3)
        The extended state observers' estimates (output, rate, total disturbance) per
        channel, the law's inputs.
    ym : ndarray, shape (12,)
        The measurements in state order (phi, dphi, theta, dtheta, psi, dpsi, z, dz, x, dx, y,
        dy; rad, rad/s, m, m/s) (unused).
    r, dr : ndarray, shape (4,)
        The references (rad, rad, rad, m) and their slopes (rad/s, m/s), channel order roll,
        pitch, yaw, altitude.
    ib : ndarray, shape (4,)
        The inverse input gains 1 / b of the kind's model of the vehicle, per channel.
    Pn : ndarray
        The model's packed parameters (:mod:`qmadrc._layout`) (unused).
    Tc : float
        The control period, s (unused).
    U : ndarray, shape (4,)
        The commanded U1, U2, U3 (N) and U4 (N m), written.
    """
    for ch in range(4):
        U[INPUT[ch]] = eso.adrc_law(xh, ch, r[ch], dr[ch], C[K_KP + ch], C[K_KD + ch], ib[ch])
