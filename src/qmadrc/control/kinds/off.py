"""No controller: constant inputs U1..U4 (Fig. 5's open-loop drop)."""

from __future__ import annotations

from numba import njit

from ...config.fields import Key, numbers
from .base import C_K, fmt

NAME = "off"
CODE = 0
K_U = C_K
COLUMNS = ()
SUPPORTS = frozenset()
CLOSED_LOOP = False  # it flies no references
U_LIMITS = (-1e4, 1e4)
KEYS = [
    Key("open_loop_U", (19.62, 0.0, 0.0, 0.0), lambda k, v, cur: tuple(numbers(k, v, 4, *U_LIMITS)),
        check=lambda k, v: numbers(k, list(v) if isinstance(v, tuple) else v, 4, *U_LIMITS), dump=list,
        doc="U1..U4 held constant (N, N, N, N m)"),
]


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
    U = ", ".join(f"{fmt(u)} {unit}" for u, unit in zip(c.open_loop_U, ("N", "N", "N", "N m")))
    return f"no controller (open loop, U1..U4 = {U})"


def gains(c, chans) -> str:
    """No gains.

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
    return ""


def pack(c, C) -> None:
    """``open_loop_U`` into the kind's block (contract item 4).

    Parameters
    ----------
    c : Controller
        The configuration of this kind.
    C : ndarray, shape (C_SIZE,)
        The controller vector; ``C[C_K:C_K + 4]`` is written.
    """
    C[K_U:K_U + 4] = c.open_loop_U


@njit(cache=True, error_model="numpy")
def command(C, XC, xh, ym, r, dr, ib, Pn, Tc, U):
    """The constant inputs ``open_loop_U`` into ``U``, whatever is measured (contract item 5).

    Parameters
    ----------
    C : ndarray, shape (C_SIZE,)
        The controller vector (:data:`qmadrc.controllers.base.CONTROL`); its block holds the four inputs.
    XC : ndarray, shape (4, NXC)
        The kind's state per channel (unused).
    xh : ndarray, shape (4, 3)
        The extended state observers' estimates (output, rate, total disturbance) per
        channel (unused).
    ym : ndarray, shape (12,)
        The measurements in state order (phi, dphi, theta, dtheta, psi, dpsi, z, dz, x, dx, y,
        dy; rad, rad/s, m, m/s) (unused).
    r, dr : ndarray, shape (4,)
        The references (rad, rad, rad, m) and their slopes (rad/s, m/s), channel order roll,
        pitch, yaw, altitude (unused).
    ib : ndarray, shape (4,)
        The inverse input gains 1 / b of the kind's model of the vehicle, per channel (unused).
    Pn : ndarray
        The model's packed parameters (:mod:`qmadrc._layout`) (unused).
    Tc : float
        The control period, s (unused).
    U : ndarray, shape (4,)
        The commanded U1, U2, U3 (N) and U4 (N m), written.
    """
    for i in range(4):
        U[i] = C[K_U + i]
