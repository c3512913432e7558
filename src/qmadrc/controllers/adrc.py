"""Linear ADRC (the paper's controller): the extended state observer's estimates, the
disturbance cancelled and a PD on the estimated states (Eqs. 17, 21).

The observer itself (:mod:`qmadrc.adrc`: discretisation, the compiled correct/predict steps)
runs in the engine for every kind, so its estimates are logged whatever controls the vehicle;
this module only uses them.
"""

from __future__ import annotations

from numba import njit

from .. import adrc as eso
from ..channels import INPUT
from .base import GAIN_KEYS, K_KD, K_KP
from .base import pack_gains

NAME = "adrc"
CODE = 2
COLUMNS = ()
KEYS = list(GAIN_KEYS)
pack = pack_gains  # kp and kd are all it has


@njit(cache=True, error_model="numpy")
def command(C, XC, xh, ym, r, dr, ib, Pn, Tc, U):
    for ch in range(4):
        U[INPUT[ch]] = eso.adrc_law(xh, ch, r[ch], dr[ch], C[K_KP + ch], C[K_KD + ch], ib[ch])
