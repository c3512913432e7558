"""The one place the compiled loop switches on the controller kind (a new kind: one branch in
each of the three functions below, after its registration in ``__init__``).

:func:`make` builds the three functions for one kind, or for any kind (``ANY``, chosen at
run time by the ``kind`` argument). The kind given to :func:`make` is a compile-time constant:
numba prunes the other kinds' branches before typing them, so a kernel built for one kind
compiles no other kind's code (the first run of the paper's experiment compiles ADRC only).

Like every kernel of the package these are plain ``njit`` functions, inlined by LLVM, not by
numba (``inline="always"``): numba's IR-level inlining binds each array argument to a new
variable with its own reference count, and behind a branch the pruning pass no longer removes
those increments (the closed-loop step went from 0.31 to 0.42 us with it); without it the step
is 0.28 us and the first compilation 6 s instead of 10."""

from __future__ import annotations

from numba import njit

from . import adrc, off, pd, pid

ANY = -1
_made: dict = {}


def make(kind: int = ANY):
    """``(command, after, log)`` for the controller kind code ``kind`` (or ``ANY``)."""
    if kind not in _made:
        _made[kind] = _build(int(kind))
    return _made[kind]


def _build(K):
    # Closure constants, so that the pruning pass can read every comparison below.
    ADRC, PD, PID = adrc.CODE, pd.CODE, pid.CODE
    DYN = K == ANY

    @njit(cache=True, error_model="numpy")
    def command(kind, C, XC, xh, y, x, r, dr, ib, Pn, Tc, U):
        if K == ADRC or (DYN and kind == ADRC):
            adrc.command(C, XC, xh, y, x, r, dr, ib, Pn, Tc, U)
        elif K == PD or (DYN and kind == PD):
            pd.command(C, XC, xh, y, x, r, dr, ib, Pn, Tc, U)
        elif K == PID or (DYN and kind == PID):
            pid.command(C, XC, xh, y, x, r, dr, ib, Pn, Tc, U)
        else:
            off.command(C, XC, xh, y, x, r, dr, ib, Pn, Tc, U)

    @njit(cache=True, error_model="numpy")
    def after(kind, C, XC, y, r, dr, x, U, Ua, b, Tc):
        if K == PID or (DYN and kind == PID):
            pid.after(C, XC, y, r, dr, x, U, Ua, b, Tc)

    @njit(cache=True, error_model="numpy")
    def log(kind, XC, out):
        if K == PID or (DYN and kind == PID):
            pid.log(XC, out)

    return command, after, log
