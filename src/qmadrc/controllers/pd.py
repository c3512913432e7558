"""PD per channel on the measured outputs and rates, with the model's gravity fed forward and
its input gains inverted (the ADRC's law without the observer): the baseline ADRC must beat."""

from __future__ import annotations

from numba import njit

from .. import _layout as L
from ..channels import INPUT, STATE
from .base import GAIN_KEYS, K_KD, K_KP
from .base import pack_gains

NAME = "pd"
CODE = 1
COLUMNS = ()
KEYS = list(GAIN_KEYS)
pack = pack_gains  # kp and kd are all it has


@njit(cache=True, error_model="numpy")
def command(C, XC, xh, ym, r, dr, ib, Pn, Tc, U):
    # Rates are taken as measured (gyros, vertical speed); gravity is fed forward.
    for ch in range(4):
        u0 = C[K_KP + ch] * (r[ch] - ym[STATE[ch]]) + C[K_KD + ch] * (dr[ch] - ym[STATE[ch] + 1])
        if ch == 3:
            u0 += Pn[L.GRAV]
        U[INPUT[ch]] = u0 * ib[ch]
