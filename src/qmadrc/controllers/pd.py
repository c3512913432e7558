"""PD per channel on the measured outputs and rates, with the model's gravity fed forward and
its input gains inverted (the ADRC's law without the observer): the baseline ADRC must beat."""

from __future__ import annotations

from numba import njit

from .. import _layout as L
from ..channels import INPUT, NAMES, STATE
from .base import C_K, GAIN_KEYS

NAME = "pd"
CODE = 1
K_KP = C_K
K_KD = C_K + 4
COLUMNS = ()
KEYS = list(GAIN_KEYS)


def pack(c, C) -> None:
    for i, ch in enumerate(NAMES):
        C[K_KP + i] = c.kp[ch]
        C[K_KD + i] = c.kd[ch]


@njit(cache=True, error_model="numpy")
def command(C, XC, xh, y, x, r, dr, ib, Pn, Tc, U):
    # Rates are taken as measured (gyros, vertical speed); gravity is fed forward.
    for ch in range(4):
        u0 = C[K_KP + ch] * (r[ch] - y[ch]) + C[K_KD + ch] * (dr[ch] - x[STATE[ch] + 1])
        if ch == 3:
            u0 += Pn[L.GRAV]
        U[INPUT[ch]] = u0 * ib[ch]
