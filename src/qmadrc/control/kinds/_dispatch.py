"""The one place the compiled loop switches on the controller kind (a new kind: one branch in
each of the three functions below, after its registration in ``__init__``). The exception is
the loop variant of a plain run of the paper's two kinds (``engine.Features.kinds`` off), which
calls ``adrc.command`` and ``off.command`` itself, so that its first compile leaves PD and PID out;
a new kind runs through here.

Like every kernel of the package these are plain ``njit`` functions, inlined by LLVM, not by
numba (``inline="always"``): numba's IR-level inlining binds each array argument to a new
variable with its own reference count, and behind a branch the pruning pass no longer removes
those increments (the closed-loop step went from 0.31 to 0.42 us with it); without it the step
is 0.28 us and the first compilation 6 s instead of 10."""

from __future__ import annotations

import math

from numba import njit

from . import adrc, off, pd, pid


@njit(cache=True, error_model="numpy")
def command(kind, C, XC, xh, ym, r, dr, ib, Pn, Tc, U):
    if kind == adrc.CODE:
        adrc.command(C, XC, xh, ym, r, dr, ib, Pn, Tc, U)
    elif kind == pd.CODE:
        pd.command(C, XC, xh, ym, r, dr, ib, Pn, Tc, U)
    elif kind == pid.CODE:
        pid.command(C, XC, xh, ym, r, dr, ib, Pn, Tc, U)
    elif kind == off.CODE:
        off.command(C, XC, xh, ym, r, dr, ib, Pn, Tc, U)
    else:  # a code no built-in kind has (a plug-in's runs on a loop of its own): stop the run, by name
        for i in range(4):
            U[i] = math.nan


@njit(cache=True, error_model="numpy")
def after(kind, C, XC, ym, r, dr, U, Ua, b, Tc):
    if kind == pid.CODE:
        pid.after(C, XC, ym, r, dr, U, Ua, b, Tc)


@njit(cache=True, error_model="numpy")
def log(kind, XC, out):
    if kind == pid.CODE:
        pid.log(XC, out)
