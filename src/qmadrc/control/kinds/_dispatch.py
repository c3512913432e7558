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
    """The built-in kind ``kind``'s command (contract item 5) into ``U``.

    Parameters
    ----------
    kind : int
        The kind's ``CODE`` (``C[C_KIND]``); a code no built-in kind has writes NaN into ``U``,
        which stops the run as diverged (a plug-in kind runs on a loop of its own).
    C : ndarray, shape (C_SIZE,)
        The controller vector (:data:`qmadrc.controllers.base.CONTROL`).
    XC : ndarray, shape (4, NXC)
        The kind's state per channel, zero at the start.
    xh : ndarray, shape (4, 3)
        The extended state observers' estimates (output, rate, total disturbance) per channel.
    ym : ndarray, shape (12,)
        The measurements, in state order (rad, rad/s, m, m/s); never the true state.
    r, dr : ndarray, shape (4,)
        The references (rad, rad, rad, m) and their slopes (per s), channel order roll, pitch,
        yaw, altitude.
    ib : ndarray, shape (4,)
        The inverse input gains of the kind's model of the vehicle, per channel.
    Pn : ndarray
        The model's packed parameters (:mod:`qmadrc._layout`).
    Tc : float
        The control period, s.
    U : ndarray, shape (4,)
        The commanded U1, U2, U3 (N) and U4 (N m), written.
    """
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
    """The kind's state update once the applied inputs are known (contract item 6; PID's only).

    Parameters
    ----------
    kind : int
        The kind's ``CODE``; the kinds without ``after`` do nothing.
    C : ndarray, shape (C_SIZE,)
        The controller vector.
    XC : ndarray, shape (4, NXC)
        The kind's state per channel, updated in place.
    ym : ndarray, shape (12,)
        The measurements, in state order.
    r, dr : ndarray, shape (4,)
        The references and their slopes, channel order.
    U : ndarray, shape (4,)
        The commanded U1..U4 (N, N, N, N m).
    Ua : ndarray, shape (4,)
        The applied (saturated) U1..U4 (N, N, N, N m).
    b : ndarray, shape (4,)
        The model's input gains per channel.
    Tc : float
        The control period, s.
    """
    if kind == pid.CODE:
        pid.after(C, XC, ym, r, dr, U, Ua, b, Tc)


@njit(cache=True, error_model="numpy")
def log(kind, XC, out):
    """The kind's extra logged columns (contract item 7; PID's only) into ``out``.

    Parameters
    ----------
    kind : int
        The kind's ``CODE``; the kinds without columns write nothing.
    XC : ndarray, shape (4, NXC)
        The kind's state per channel.
    out : ndarray, shape (NEXTRA,)
        The extra columns, written.
    """
    if kind == pid.CODE:
        pid.log(XC, out)
