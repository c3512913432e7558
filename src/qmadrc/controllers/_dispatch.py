"""The one place the compiled loop switches on the controller kind (a new kind: one branch in
each of the three functions below, after its registration in ``__init__``)."""

from __future__ import annotations

from numba import njit

from . import adrc, off, pd, pid


@njit(cache=True, error_model="numpy", inline="always")
def command(kind, C, XC, xh, y, x, r, dr, ib, Pn, Tc, U):
    if kind == adrc.CODE:
        adrc.command(C, XC, xh, y, x, r, dr, ib, Pn, Tc, U)
    elif kind == pd.CODE:
        pd.command(C, XC, xh, y, x, r, dr, ib, Pn, Tc, U)
    elif kind == pid.CODE:
        pid.command(C, XC, xh, y, x, r, dr, ib, Pn, Tc, U)
    else:
        off.command(C, XC, xh, y, x, r, dr, ib, Pn, Tc, U)


@njit(cache=True, error_model="numpy", inline="always")
def after(kind, C, XC, y, r, dr, x, U, Ua, b, Tc):
    if kind == pid.CODE:
        pid.after(C, XC, y, r, dr, x, U, Ua, b, Tc)


@njit(cache=True, error_model="numpy", inline="always")
def log(kind, XC, out):
    if kind == pid.CODE:
        pid.log(XC, out)
