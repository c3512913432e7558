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
    C[K_U:K_U + 4] = c.open_loop_U


@njit(cache=True, error_model="numpy")
def command(C, XC, xh, ym, r, dr, ib, Pn, Tc, U):
    for i in range(4):
        U[i] = C[K_U + i]
