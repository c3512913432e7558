"""Rotor dynamics between the mixer and the plant: quantisation, command delay, slew limit and a
first-order motor lag per rotor (``[actuators]``; all off by default).

Role: physics, compiled, reading only the plant block ``P`` (its ``ACT_*`` slots, packed by
:mod:`qmadrc.blocks.actuators`). Each control period the mixer's rotor-speed command
``w_mix`` (rad/s, already clipped to ``[0, omega_max]``) is

1. quantised to ``resolution`` levels between zero and full speed,
   ``w_q = round(w_mix / omega_max * N) * omega_max / N`` (an ESC's command resolution);
2. delayed by ``delay_periods`` whole control periods (``w_c(k) = w_q(k - d)``; before the first
   ``d`` periods have passed the first command is repeated);
3. followed by each rotor's speed ``w``, a state of the simulation, through
   ``dw/dt = clip((w_c - w) / tau, -S, S)`` with the motor time constant ``tau`` and the slew
   limit ``S`` (either may be off: ``tau = 0`` is an instant motor, ``S = 0`` no limit).

The motor ODE is linear between slew phases, so it is advanced exactly over each RK4 step of
the plant (no integration error of its own): a ramp at the slew limit until the remaining error
is ``S tau``, then the exponential ``w = w_c - (w_c - w_a) exp(-t / tau)``. The plant's inputs
over the step are those of the step's *mean* squared speeds (thrust and drag torque go with
``w^2``, Eq. 13) and mean speeds (``Omega_r``), so the impulse the rotors give over every step is
exact; the body's RK4 holds that input over the step. ``tests/test_actuators.py`` checks the
whole against a tight ``solve_ivp`` run of the plant with the four rotor speeds as states.

The rotors start at the first command's speed (a vehicle trimmed at t = 0): ``ACT_W`` is NaN
until the first period writes it.

Reads: ``P`` (``ACT_*``, ``OMEGA_MAX``, ``KF``, ``KM``, the rotor faults' ``ROTOR_*``).
Writes: ``P[ACT_W]`` (the rotor speeds), the plant's input ``u`` (5).
"""

from __future__ import annotations

import math

from numba import njit

from ..blocks import _layout as L
from .faults import efficiencies
from .plant import forward

MAX_DELAY_PERIODS = 100  # the command delay line's length (the scratch array ``abuf`` has one more row)


def derive(P, h: float) -> None:
    """The motor lag's constants for RK4 steps of length ``h`` into ``P`` (``ACT_H``, ``ACT_E1``,
    ``ACT_C1``, ``ACT_C2``): with no slew phase in a step, the step's end speed and mean speed
    and mean squared speed are linear in the start error with these coefficients, so a step needs
    no exponential.

    Parameters
    ----------
    P : numpy.ndarray
        The plant block (``ACT_TAU`` read).
    h : float
        The plant's RK4 step, s (the control period over ``simulation.substeps``).
    """
    tau = P[L.ACT_TAU]
    P[L.ACT_H] = h
    if tau > 0.0:
        x = h / tau
        e1 = math.exp(-x)
        P[L.ACT_E1] = e1
        P[L.ACT_C1] = -math.expm1(-x) / x  # mean of exp(-t/tau) over the step
        P[L.ACT_C2] = -math.expm1(-2.0 * x) / (2.0 * x)  # mean of exp(-2t/tau)
    else:
        P[L.ACT_E1] = 0.0
        P[L.ACT_C1] = 0.0
        P[L.ACT_C2] = 0.0


@njit(cache=True, error_model="numpy")
def command(k, P, w_mix, buf, wc):
    """The rotor-speed command that reaches the motors in control period ``k``: quantised and
    delayed (steps 1-2 of the module docstring).

    Parameters
    ----------
    k : int
        The control period.
    P : numpy.ndarray
        The plant block.
    w_mix : numpy.ndarray
        (4,) the mixer's rotor speeds, rad/s.
    buf : numpy.ndarray
        (MAX_DELAY_PERIODS + 1, 4) the delay line (kept between periods).
    wc : numpy.ndarray
        (4,) written: the speeds commanded to the motors, rad/s.
    """
    n = P[L.ACT_RES]
    wmax = P[L.OMEGA_MAX]
    d = int(P[L.ACT_DELAY])
    D = d + 1
    instant = P[L.ACT_TAU] == 0.0 and P[L.ACT_SLEW] == 0.0
    for i in range(4):
        w = w_mix[i]
        if n > 0.0:
            w = math.floor(w / wmax * n + 0.5) * (wmax / n)
        if d > 0:
            buf[k % D, i] = w
            w = buf[(k - d) % D, i] if k >= d else buf[0, i]
        wc[i] = w
        # The first period: the rotors start at their command. An instant motor turns at it at once
        # (its speed, like the inputs U, is logged as what acts over the period).
        if P[L.ACT_W + i] != P[L.ACT_W + i] or instant:
            P[L.ACT_W + i] = w


@njit(cache=True, error_model="numpy")
def _rotor(w0, wc, tau, S, h, E1, C1, C2, h0):
    """One rotor over a step of length h from speed ``w0`` toward ``wc``: (end speed, mean speed,
    mean squared speed), exact for ``dw/dt = clip((wc - w)/tau, -S, S)``."""
    e0 = wc - w0
    if e0 == 0.0:
        return wc, wc, wc * wc
    s = 1.0 if e0 > 0.0 else -1.0
    a = abs(e0)
    # The ramp at the slew limit lasts until the error is S tau (for an instant motor: until it is 0).
    tr = 0.0
    if S > 0.0 and a > S * tau:
        tr = (a - S * tau) / S
    if tr >= h:  # the whole step on the ramp
        w1 = w0 + s * S * h
        return w1, w0 + 0.5 * s * S * h, w0 * w0 + w0 * s * S * h + S * S * h * h / 3.0
    I1 = 0.0  # integrals of w and w^2 over the step
    I2 = 0.0
    wa = w0
    if tr > 0.0:
        I1 = w0 * tr + 0.5 * s * S * tr * tr
        I2 = w0 * w0 * tr + w0 * s * S * tr * tr + S * S * tr * tr * tr / 3.0
        wa = w0 + s * S * tr
    T = h - tr
    ea = wc - wa
    if tau <= 0.0:  # an instant motor after its ramp
        return wc, (I1 + wc * T) / h, (I2 + wc * wc * T) / h
    if tr == 0.0 and h == h0:  # the usual step: the constants derived beforehand
        m1 = C1
        m2 = C2
        e = E1
    else:
        x = T / tau
        e = math.exp(-x)
        m1 = -math.expm1(-x) / x
        m2 = -math.expm1(-2.0 * x) / (2.0 * x)
    # w = wc - ea exp(-t/tau) over the remaining T
    I1 += T * (wc - ea * m1)
    I2 += T * (wc * wc - 2.0 * wc * ea * m1 + ea * ea * m2)
    return wc - ea * e, I1 / h, I2 / h


@njit(cache=True, error_model="numpy")
def advance(t, P, wc, h, u, e):
    """Advance the four rotor speeds ``P[ACT_W]`` over one RK4 step of length ``h`` toward ``wc``
    and write the plant's input ``u`` for the step: Eq. 13 of the mean squared speeds (each
    times its efficiency under a rotor fault), and ``Omega_r`` of the mean speeds.

    Parameters
    ----------
    t : float
        The step's start, s (a rotor fault's window is read at it).
    P : numpy.ndarray
        The plant block; ``ACT_W`` advanced in place.
    wc : numpy.ndarray
        (4,) the speeds commanded to the motors (:func:`command`), rad/s.
    h : float
        The step's length, s.
    u : numpy.ndarray
        (5,) written: U1..U4 and Omega_r over the step.
    e : numpy.ndarray
        (4,) scratch for the rotors' efficiencies.
    """
    tau = P[L.ACT_TAU]
    S = P[L.ACT_SLEW]
    E1 = P[L.ACT_E1]
    C1 = P[L.ACT_C1]
    C2 = P[L.ACT_C2]
    h0 = P[L.ACT_H]
    if S == 0.0 and tau > 0.0 and h == h0:
        # The lag alone over the usual step: end speed, mean and mean square are linear in the
        # start error d (w = wc - d exp(-t/tau)): _rotor's formulas to round-off, without its branches.
        c, d = wc[0], wc[0] - P[L.ACT_W]
        w1, m1, q1 = c - d * E1, c - d * C1, c * c - 2.0 * c * d * C1 + d * d * C2
        c, d = wc[1], wc[1] - P[L.ACT_W + 1]
        w2, m2, q2 = c - d * E1, c - d * C1, c * c - 2.0 * c * d * C1 + d * d * C2
        c, d = wc[2], wc[2] - P[L.ACT_W + 2]
        w3, m3, q3 = c - d * E1, c - d * C1, c * c - 2.0 * c * d * C1 + d * d * C2
        c, d = wc[3], wc[3] - P[L.ACT_W + 3]
        w4, m4, q4 = c - d * E1, c - d * C1, c * c - 2.0 * c * d * C1 + d * d * C2
    else:
        w1, m1, q1 = _rotor(P[L.ACT_W], wc[0], tau, S, h, E1, C1, C2, h0)
        w2, m2, q2 = _rotor(P[L.ACT_W + 1], wc[1], tau, S, h, E1, C1, C2, h0)
        w3, m3, q3 = _rotor(P[L.ACT_W + 2], wc[2], tau, S, h, E1, C1, C2, h0)
        w4, m4, q4 = _rotor(P[L.ACT_W + 3], wc[3], tau, S, h, E1, C1, C2, h0)
    P[L.ACT_W] = w1
    P[L.ACT_W + 1] = w2
    P[L.ACT_W + 2] = w3
    P[L.ACT_W + 3] = w4
    if P[L.FAULT_ON] != 0.0 and efficiencies(t, P, e):
        q1 *= e[0]
        q2 *= e[1]
        q3 *= e[2]
        q4 *= e[3]
    forward(P[L.KF], P[L.KM], q1, q2, q3, q4, u)
    u[4] = -m1 + m2 - m3 + m4
