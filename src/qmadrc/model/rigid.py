"""The rigid-body plant (``[plant] model = "rigid_body"``): Newton-Euler with a quaternion.

The paper's Eq. 11 treats Euler-angle rates as body rates and adds Eq. 6's coupling terms. This
plant integrates the mechanics instead, so the coupling follows from them (docs/fidelity.md):

- state ``S`` (13): position of the rotor hub O (x, y, and z as the paper's skid height, i.e. the
  hub's height minus ``skid_height``), its velocity (world, z up), the attitude quaternion
  (w, x, y, z; body to world), the body rates p, q, r;
- the CoM G sits ``z_G`` below O on the body z axis (at O with ``disturbances.com_coupling =
  false``). Thrust acts at O along body z (through G:
  no torque), the rotor torques are ``l U2, l U3, U4``, the rotors' angular momentum
  ``Jr Omega_r`` along body z gives the gyroscopic torque ``-omega x (0, 0, Jr Omega_r)``;
- Euler's equation about G with the inertia tensor ``diag(Ixx, Iyy, Izz)``;
- the translational drag and wind (Eqs. 1, 4: ``m (w_i - k_i v_i)`` per world axis) act at G
  (``plant.aero_at = "com"``, the paper's additive accelerations) or at O (``"hub"``, where a
  rotor's drag acts), where with ``z_G != 0`` they also torque the body; the rotational ones are torques
  ``J (w_i - k_i omega_i)`` in body axes; the ground effect scales the thrust's magnitude;
- O's acceleration is G's plus ``R (omega' x r + omega x (omega x r))``, ``r = (0, 0, z_G)``;
- ground contact as in the paper's plant (on O's height): no downward acceleration on the
  ground, and after a step no sinking and no downward velocity;
- a moving arm or payload (``plant.arm_update``) changes mass, ``z_G`` and inertias at every
  RK4 stage; the arm's reaction (``arm.reaction``) and ``(d/dt J) omega`` (``arm.inertia_rate``)
  enter as in the paper's plant.

The engine keeps ``S`` beside the paper's 12 states and writes those back (Euler angles ZYX and
their rates) after every period, so the controllers, logging and metrics are unchanged.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from numba import njit

from ..blocks import _layout as L
from ..errors import InertSetting, ScenarioWarning
from . import multibody
from .disturbances import ground_effect_gain, wind_from_phase
from .plant import arm_update, derive

NS = 13  # rigid state size
MODELS = ("paper", "rigid_body")
COM_FORMS = ("model", "printed")
AERO_POINTS = ("com", "hub")


def apply(P: np.ndarray, model: str = "paper", com_form: str = "model", aero_at: str = "com",
          rotor_reaction: bool = False) -> np.ndarray:
    """Write the ``[plant]`` switches into a packed ``P`` (in place) and re-derive it.

    Parameters
    ----------
    P : numpy.ndarray
        A packed parameter vector (:func:`qmadrc.plant.pack`).
    model : {"paper", "rigid_body"}, default "paper"
        ``plant.model``: Eq. 11's plant or this module's.
    com_form : {"model", "printed"}, default "model"
        ``plant.com_form``: Eq. 6's coupling as modelled or with z_G's sign as printed.
    aero_at : {"com", "hub"}, default "com"
        ``plant.aero_at``: where the translational drag and wind act on the rigid body.
    rotor_reaction : bool, default False
        ``plant.rotor_reaction``: the rigid body's spin-up reaction to a change of Omega_r.

    Returns
    -------
    numpy.ndarray
        ``P`` itself.

    Raises
    ------
    ValueError
        Naming the key whose value is not one of the allowed ones.
    """
    for key, v, allowed in (("plant.model", model, MODELS), ("plant.com_form", com_form, COM_FORMS),
                            ("plant.aero_at", aero_at, AERO_POINTS)):
        if v not in allowed:
            raise ValueError(f"{key} = {v!r}: must be one of {list(allowed)}")
    P[L.RIGID_ON] = 1.0 if model == "rigid_body" else 0.0
    P[L.COM_PRINTED] = 1.0 if com_form == "printed" else 0.0
    P[L.AERO_HUB] = 1.0 if aero_at == "hub" else 0.0
    P[L.SPIN_ON] = 1.0 if (model == "rigid_body" and rotor_reaction) else 0.0
    P[L.SPIN_PREV] = math.nan
    derive(P)
    return P


def check(scenario) -> None:
    """Warn (:class:`~qmadrc.errors.ScenarioWarning`) of a ``[plant]`` switch that the chosen model
    does not read: ``com_form`` is the paper plant's, ``aero_at`` the rigid body's, and both act
    only through z_G (nothing with ``disturbances.com_coupling = false``).

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario
        The scenario; an :class:`~qmadrc.errors.InertSetting` names each switch without effect.
    """
    pl = scenario.plant
    coupled = scenario.disturbances.com_coupling
    unused = []  # (the setting, why it has no effect)
    if pl.com_form != "model":
        if pl.model == "rigid_body":
            unused.append(("plant.com_form", f"has no effect on plant.model = 'rigid_body' (its coupling follows from "
                                             f"the mechanics; com_form selects the paper plant's Eq. 6)"))
        elif not coupled:
            unused.append(("plant.com_form", "has no effect with disturbances.com_coupling = false (Eq. 6's coupling "
                                             "is off)"))
    if pl.aero_at != "com":
        if pl.model == "paper":
            unused.append(("plant.aero_at", "has no effect on plant.model = 'paper' (its drag and wind are "
                                            "accelerations at the CoM; aero_at applies to plant.model = 'rigid_body')"))
        elif not coupled:
            unused.append(("plant.aero_at", "has no effect with disturbances.com_coupling = false (the CoM is then "
                                            "at the hub)"))
    for key, why in unused:
        value = pl.com_form if key == "plant.com_form" else pl.aero_at
        warnings.warn(InertSetting(f"{key} = {value!r} {why}", key), stacklevel=4)
    acts = scenario.actuators
    if pl.rotor_reaction and pl.model == "rigid_body" and not (acts.motor_time_constant or acts.slew_rate):
        warnings.warn(ScenarioWarning(
            "plant.rotor_reaction = true with instant rotors: their speeds step every period, so the reaction is "
            "an impulse each period that kicks the yaw rate (docs/model.md section 3b); give the motors a lag "
            "(actuators.motor_time_constant, e.g. 0.02 s) to make it the torque a real motor gives"), stacklevel=4)


@njit(cache=True, error_model="numpy")
def rhs(t, S, u, P, D):
    """dS/dt into ``D`` (13) for held inputs ``u`` = (U1..U4, Omega_r).

    Parameters
    ----------
    t : float
        Time, s.
    S : numpy.ndarray
        (13,) rigid state (the module's docstring).
    u : numpy.ndarray
        (5,) applied U1..U3 (N), U4 (N m) and Omega_r (rad/s).
    P : numpy.ndarray
        The parameter vector (an arm's slots are updated to ``t``).
    D : numpy.ndarray
        (13,) the derivative, written.
    """
    if P[L.ARM_ON] != 0.0:
        arm_update(t, P)
    nt = P[L.WIND_N] * t
    d = _rhs(math.sin(nt), math.cos(nt), S[0], S[1], S[2], S[3], S[4], S[5], S[6], S[7], S[8], S[9], S[10],
             S[11], S[12], u, P)
    for i in range(NS):
        D[i] = d[i]


@njit(cache=True, error_model="numpy")
def _rhs(sw, cw, X, Y, Z, vx, vy, vz, qw, qx, qy, qz, p, q, r, u, P):
    """dS/dt as a tuple from the state's scalars (RK4 keeps its stages in registers); ``sw``,
    ``cw``: sin, cos of the wind's n t."""
    if P[L.CH_ON] != 0.0:
        ax, ay, az, dp, dq, dr = _chain_accelerations(sw, cw, Z, vx, vy, vz, qw, qx, qy, qz, p, q, r, u, P)
    else:
        ax, ay, az, dp, dq, dr = _accelerations(sw, cw, Z, vx, vy, vz, qw, qx, qy, qz, p, q, r, u, P)
    if P[L.CONTACT_ON] != 0.0 and Z <= 0.0 and az < 0.0:
        az = 0.0
    return (vx, vy, vz, ax, ay, az,
            -0.5 * (qx * p + qy * q + qz * r), 0.5 * (qw * p + qy * r - qz * q),
            0.5 * (qw * q + qz * p - qx * r), 0.5 * (qw * r + qx * q - qy * p), dp, dq, dr)


@njit(cache=True, error_model="numpy")
def _accelerations(sw, cw, Z, vx, vy, vz, qw, qx, qy, qz, p, q, r, u, P):
    """The hub's acceleration (world) and the angular acceleration (body) of the rigid body
    without an arm's chain."""
    # Rotation body -> world.
    R11, R12, R13, R21, R22, R23, R31, R32, R33 = multibody.rotation(qw, qx, qy, qz)
    m = P[L.M]
    Ixx = P[L.IXX]
    Iyy = P[L.IYY]
    Izz = P[L.IZZ]
    zG = P[L.ZG_TRUE] if P[L.COM_ON] != 0.0 else 0.0
    w0, w1, w2, w3, w4, w5 = wind_from_phase(sw, cw, P)
    d = L.DRAG
    # Aerodynamic specific force at O (world): wind and drag of Eqs. 1, 4 per axis, the drag on
    # the airspeed (velocity minus the gusts' and turbulence's wind, qmadrc.wind; 0 without them).
    fx = w4 - P[d + 4] * (vx - P[L.WV_X])
    fy = w5 - P[d + 5] * (vy - P[L.WV_Y])
    fz = w3 - P[d + 3] * (vz - P[L.WV_Z])
    # ... in body axes; applied at the hub O (plant.aero_at = "hub"), z_G above G, it torques
    # the body: r x (m f), r = (0, 0, zG). At the CoM ("com") it does not.
    fbx = R11 * fx + R21 * fy + R31 * fz
    fby = R12 * fx + R22 * fy + R32 * fz
    mz = m * zG * P[L.AERO_HUB]
    h = P[L.JR] * u[4]  # rotors' angular momentum along body z
    tx = P[L.ARM_L] * u[1] + Ixx * (w0 - P[d] * p) - mz * fby
    ty = P[L.ARM_L] * u[2] + Iyy * (w1 - P[d + 1] * q) + mz * fbx
    tz = u[3] + Izz * (w2 - P[d + 2] * r)
    # Euler about G: J w' = tau - w x J w - w x (0, 0, h) - J' w.
    dp = (tx - (Izz - Iyy) * q * r - h * q) / Ixx - P[L.ARM_JX] * p
    dq = (ty - (Ixx - Izz) * r * p + h * p) / Iyy - P[L.ARM_JY] * q
    dr = (tz - (Iyy - Ixx) * p * q) / Izz
    # O's acceleration: thrust (with the ground effect on its magnitude) and the arm's reaction
    # along body z, gravity, the aerodynamic force, and O's motion about G.
    T = ground_effect_gain(Z, P) * u[0] * P[L.INV_M] + P[L.ARM_ACC]
    kx = zG * (dq + p * r)
    ky = zG * (q * r - dp)
    kz = -zG * (p * p + q * q)
    ax = T * R13 + fx + R11 * kx + R12 * ky + R13 * kz
    ay = T * R23 + fy + R21 * kx + R22 * ky + R23 * kz
    az = T * R33 - P[L.GRAV] + fz + R31 * kx + R32 * ky + R33 * kz
    return ax, ay, az, dp, dq, dr


@njit(cache=True, error_model="numpy")
def _chain_accelerations(sw, cw, Z, vx, vy, vz, qw, qx, qy, qz, p, q, r, u, P):
    """The hub's and the angular acceleration with the arm as a multibody (``P[CH_ON]``; the
    chain updated to the stage's time): the forces on the frame and their moments about the
    system's CoM G, then :func:`qmadrc.multibody.frame_accelerations` (Euler's law about G,
    Newton's for G)."""
    R11, R12, R13, R21, R22, R23, R31, R32, R33 = multibody.rotation(qw, qx, qy, qz)
    m = P[L.M]
    w0, w1, w2, w3, w4, w5 = wind_from_phase(sw, cw, P)
    d = L.DRAG
    # The aerodynamic specific force (world), as without the chain; m f acts at G ("com") or at
    # the hub O ("hub").
    fx = w4 - P[d + 4] * (vx - P[L.WV_X])
    fy = w5 - P[d + 5] * (vy - P[L.WV_Y])
    fz = w3 - P[d + 3] * (vz - P[L.WV_Z])
    T = ground_effect_gain(Z, P) * u[0]
    # The forces at O in body axes (thrust along z; the aerodynamic force when it acts there) and
    # their moment about G: (O - G) x F = -c x F.
    k = m * P[L.AERO_HUB]
    Fx = k * (R11 * fx + R21 * fy + R31 * fz)
    Fy = k * (R12 * fx + R22 * fy + R32 * fz)
    Fz = k * (R13 * fx + R23 * fy + R33 * fz) + T
    cx = P[L.CH_C]
    cy = P[L.CH_C + 1]
    cz = P[L.CH_C + 2]
    hr = P[L.JR] * u[4]  # the rotors' angular momentum along body z: torque -w x (0, 0, hr)
    # The rotational drag and wind of Eqs. 1 and 4 are angular accelerations of the stated vehicle:
    # as torques they are those of its inertias (ARM_I0), which the arm's reach does not change.
    J0 = L.ARM_I0
    tx = P[L.ARM_L] * u[1] + P[J0] * (w0 - P[d] * p) - (cy * Fz - cz * Fy) - hr * q
    ty = P[L.ARM_L] * u[2] + P[J0 + 1] * (w1 - P[d + 1] * q) - (cz * Fx - cx * Fz) + hr * p
    tz = u[3] + P[J0 + 2] * (w2 - P[d + 2] * r) - (cx * Fy - cy * Fx)
    ax, ay, az, dp, dq, dr = multibody.frame_accelerations(P, R11, R12, R13, R21, R22, R23, R31, R32, R33, p, q, r,
                                                           T * R13 + m * fx, T * R23 + m * fy, T * R33 + m * fz,
                                                           tx, ty, tz, P[L.GRAV])
    return ax, ay, az, dp, dq, dr


@njit(cache=True, error_model="numpy")
def spin_up(t, S, omega_r, P):
    """The rotors' net speed steps to ``omega_r`` at t: the body's rates jump so that the angular
    momentum of body and rotors is unchanged (an impulsive reaction torque -Jr dOmega_r/dt about
    body z), ``J dw = -(0, 0, Jr dOmega_r)``. The first period has no step (``SPIN_PREV`` NaN).

    Parameters
    ----------
    t : float
        Time, s.
    S : numpy.ndarray
        (13,) rigid state, its rates changed in place.
    omega_r : float
        The new Omega_r, rad/s.
    P : numpy.ndarray
        The plant block; ``SPIN_PREV`` is set to ``omega_r``.
    """
    prev = P[L.SPIN_PREV]
    P[L.SPIN_PREV] = omega_r
    if prev != prev:
        return
    dh = P[L.JR] * (omega_r - prev)
    if P[L.CH_ON] != 0.0:
        arm_update(t, P)
        I = L.CH_JGI
        S[10] -= P[I + 4] * dh
        S[11] -= P[I + 5] * dh
        S[12] -= P[I + 2] * dh
    else:
        if P[L.ARM_ON] != 0.0:
            arm_update(t, P)
        S[12] -= dh / P[L.IZZ]


@njit(cache=True, error_model="numpy")
def step(t, S, u, P, h, K):
    """One classical RK4 step of length h in place on ``S``, input held (stages in registers,
    as in ``plant.rk4_step``: arrays for them cost 0.95 instead of 0.32 us per period).

    ``K`` (12) receives the first stage's derivative in the paper's Euler form (the engine
    takes the true total disturbance from it). The quaternion is renormalised after the step,
    and the ground contact applied.

    Parameters
    ----------
    t : float
        Time at the start of the step, s.
    S : numpy.ndarray
        (13,) rigid state, advanced in place.
    u : numpy.ndarray
        (5,) applied U1..U4 and Omega_r, held over the step.
    P : numpy.ndarray
        The parameter vector.
    h : float
        Step length, s.
    K : numpy.ndarray
        (12,) written.
    """
    hh = 0.5 * h
    arm = P[L.ARM_ON] != 0.0
    n = P[L.WIND_N]
    if P[L.SPIN_ON] != 0.0 and u[4] != P[L.SPIN_PREV]:
        spin_up(t, S, u[4], P)
    s0, s1, s2, s3, s4, s5, s6, s7, s8, s9, s10, s11, s12 = (S[0], S[1], S[2], S[3], S[4], S[5], S[6], S[7],
                                                              S[8], S[9], S[10], S[11], S[12])
    if arm:
        arm_update(t, P)
    a = _rhs(math.sin(n * t), math.cos(n * t), s0, s1, s2, s3, s4, s5, s6, s7, s8, s9, s10, s11, s12, u, P)
    euler_derivative(s3, s4, s5, s6, s7, s8, s9, s10, s11, s12, a[3], a[4], a[5], a[10], a[11], a[12], K)
    sm = math.sin(n * (t + hh))
    cm = math.cos(n * (t + hh))
    if arm:  # the two middle stages share their time
        arm_update(t + hh, P)
    b = _rhs(sm, cm, s0 + hh * a[0], s1 + hh * a[1], s2 + hh * a[2], s3 + hh * a[3], s4 + hh * a[4],
             s5 + hh * a[5], s6 + hh * a[6], s7 + hh * a[7], s8 + hh * a[8], s9 + hh * a[9], s10 + hh * a[10],
             s11 + hh * a[11], s12 + hh * a[12], u, P)
    c = _rhs(sm, cm, s0 + hh * b[0], s1 + hh * b[1], s2 + hh * b[2], s3 + hh * b[3], s4 + hh * b[4],
             s5 + hh * b[5], s6 + hh * b[6], s7 + hh * b[7], s8 + hh * b[8], s9 + hh * b[9], s10 + hh * b[10],
             s11 + hh * b[11], s12 + hh * b[12], u, P)
    if arm:
        arm_update(t + h, P)
    e = _rhs(math.sin(n * (t + h)), math.cos(n * (t + h)), s0 + h * c[0], s1 + h * c[1], s2 + h * c[2],
             s3 + h * c[3], s4 + h * c[4], s5 + h * c[5], s6 + h * c[6], s7 + h * c[7], s8 + h * c[8],
             s9 + h * c[9], s10 + h * c[10], s11 + h * c[11], s12 + h * c[12], u, P)
    g = h / 6.0
    S[0] = s0 + g * (a[0] + 2.0 * (b[0] + c[0]) + e[0])
    S[1] = s1 + g * (a[1] + 2.0 * (b[1] + c[1]) + e[1])
    S[2] = s2 + g * (a[2] + 2.0 * (b[2] + c[2]) + e[2])
    S[3] = s3 + g * (a[3] + 2.0 * (b[3] + c[3]) + e[3])
    S[4] = s4 + g * (a[4] + 2.0 * (b[4] + c[4]) + e[4])
    S[5] = s5 + g * (a[5] + 2.0 * (b[5] + c[5]) + e[5])
    qw = s6 + g * (a[6] + 2.0 * (b[6] + c[6]) + e[6])
    qx = s7 + g * (a[7] + 2.0 * (b[7] + c[7]) + e[7])
    qy = s8 + g * (a[8] + 2.0 * (b[8] + c[8]) + e[8])
    qz = s9 + g * (a[9] + 2.0 * (b[9] + c[9]) + e[9])
    S[10] = s10 + g * (a[10] + 2.0 * (b[10] + c[10]) + e[10])
    S[11] = s11 + g * (a[11] + 2.0 * (b[11] + c[11]) + e[11])
    S[12] = s12 + g * (a[12] + 2.0 * (b[12] + c[12]) + e[12])
    inv = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    S[6] = qw * inv
    S[7] = qx * inv
    S[8] = qy * inv
    S[9] = qz * inv
    if P[L.CONTACT_ON] != 0.0 and S[2] <= 0.0:
        S[2] = 0.0
        if S[5] < 0.0:
            S[5] = 0.0


@njit(cache=True, error_model="numpy")
def from_euler(x, S):
    """``S`` from the paper's 12 states (ZYX Euler angles and their rates).

    Parameters
    ----------
    x : numpy.ndarray
        (12,) the paper's state.
    S : numpy.ndarray
        (13,) rigid state, written (body rates from the Euler rates).
    """
    c1 = math.cos(0.5 * x[L.PHI])
    s1 = math.sin(0.5 * x[L.PHI])
    c2 = math.cos(0.5 * x[L.THETA])
    s2 = math.sin(0.5 * x[L.THETA])
    c3 = math.cos(0.5 * x[L.PSI])
    s3 = math.sin(0.5 * x[L.PSI])
    S[0] = x[L.X]
    S[1] = x[L.Y]
    S[2] = x[L.Z]
    S[3] = x[L.DX]
    S[4] = x[L.DY]
    S[5] = x[L.DZ]
    S[6] = c1 * c2 * c3 + s1 * s2 * s3
    S[7] = s1 * c2 * c3 - c1 * s2 * s3
    S[8] = c1 * s2 * c3 + s1 * c2 * s3
    S[9] = c1 * c2 * s3 - s1 * s2 * c3
    sp = math.sin(x[L.PHI])
    cp = math.cos(x[L.PHI])
    st = math.sin(x[L.THETA])
    ct = math.cos(x[L.THETA])
    S[10] = x[L.DPHI] - st * x[L.DPSI]
    S[11] = cp * x[L.DTHETA] + sp * ct * x[L.DPSI]
    S[12] = -sp * x[L.DTHETA] + cp * ct * x[L.DPSI]


@njit(cache=True, error_model="numpy")
def to_euler(S, x):
    """The paper's 12 states from ``S``; psi continues from ``x[PSI]`` (no wrap at +-pi).

    Parameters
    ----------
    S : numpy.ndarray
        (13,) rigid state.
    x : numpy.ndarray
        (12,) the paper's state: its psi is read (to continue it), then every entry written.
    """
    qw = S[6]
    qx = S[7]
    qy = S[8]
    qz = S[9]
    R11 = 1.0 - 2.0 * (qy * qy + qz * qz)
    R21 = 2.0 * (qx * qy + qw * qz)
    R31 = 2.0 * (qx * qz - qw * qy)
    R32 = 2.0 * (qy * qz + qw * qx)
    R33 = 1.0 - 2.0 * (qx * qx + qy * qy)
    st = min(1.0, max(-1.0, -R31))
    th = math.asin(st)
    psi = math.atan2(R21, R11)
    dpsi_wrap = psi - x[L.PSI]
    if abs(dpsi_wrap) > math.pi:
        dpsi_wrap -= 2.0 * math.pi * math.floor(dpsi_wrap / (2.0 * math.pi) + 0.5)
    x[L.PHI] = math.atan2(R32, R33)
    x[L.THETA] = th
    x[L.PSI] = x[L.PSI] + dpsi_wrap
    # sin, cos of phi and cos theta from R (cos theta > 0 away from the Euler singularity).
    ct = math.sqrt(R32 * R32 + R33 * R33)
    ict = 1.0 / ct
    sp = R32 * ict
    cp = R33 * ict
    p = S[10]
    q = S[11]
    r = S[12]
    w = q * sp + r * cp
    x[L.DPHI] = p + w * st * ict
    x[L.DTHETA] = q * cp - r * sp
    x[L.DPSI] = w * ict
    x[L.X] = S[0]
    x[L.DX] = S[3]
    x[L.Y] = S[1]
    x[L.DY] = S[4]
    x[L.Z] = S[2]
    x[L.DZ] = S[5]


@njit(cache=True, error_model="numpy")
def euler_derivative(vx, vy, vz, qw, qx, qy, qz, p, q, r, ax, ay, az, dp, dq, dr, K):
    """d/dt of the paper's 12 states into ``K`` from the rigid state's velocities, quaternion and
    rates and its accelerations (the Euler angles' by differentiating the ZYX kinematics).

    Parameters
    ----------
    vx, vy, vz : float
        Hub velocity, world frame, m/s.
    qw, qx, qy, qz : float
        Attitude quaternion, body to world.
    p, q, r : float
        Body rates, rad/s.
    ax, ay, az : float
        Hub acceleration, world frame, m/s^2.
    dp, dq, dr : float
        Body angular accelerations, rad/s^2.
    K : numpy.ndarray
        (12,) the paper's state derivative, written.
    """
    R31 = 2.0 * (qx * qz - qw * qy)
    R32 = 2.0 * (qy * qz + qw * qx)
    R33 = 1.0 - 2.0 * (qx * qx + qy * qy)
    st = -R31
    ct = math.sqrt(R32 * R32 + R33 * R33)
    ict = 1.0 / ct
    sp = R32 * ict
    cp = R33 * ict
    tt = st * ict
    w = q * sp + r * cp  # and its rate
    v = q * cp - r * sp
    dw = dq * sp + dr * cp
    dv = dq * cp - dr * sp
    dphi = p + w * tt
    dth = v
    K[0] = dphi
    K[1] = dp + dw * tt + v * dphi * tt + w * dth * ict * ict
    K[2] = dth
    K[3] = dv - w * dphi
    K[4] = w * ict
    K[5] = dw * ict + v * dphi * ict + w * tt * ict * dth
    K[6] = vz
    K[7] = az
    K[8] = vx
    K[9] = ax
    K[10] = vy
    K[11] = ay


def euler_rates(S, D) -> np.ndarray:
    """The paper's 12-state derivative from a rigid state and its derivative (Python face).

    Parameters
    ----------
    S : array_like
        (13,) rigid state.
    D : array_like
        (13,) its derivative (:func:`derivative`).

    Returns
    -------
    numpy.ndarray
        (12,).
    """
    K = np.empty(12)
    euler_derivative(S[3], S[4], S[5], S[6], S[7], S[8], S[9], S[10], S[11], S[12], D[3], D[4], D[5], D[10],
                     D[11], D[12], K)
    return K


@njit(cache=True, error_model="numpy")
def integrate_zoh(x0, t0, h, n_sub, U_seq, P, out, out_S):
    """Open loop: hold each row of ``U_seq`` (n, 5) for n_sub RK4 steps of h from the Euler state
    ``x0``; Euler states into ``out`` (n+1, 12), rigid states into ``out_S`` (n+1, 13).

    Parameters
    ----------
    x0 : numpy.ndarray
        (12,) initial state in the paper's form.
    t0 : float
        Initial time, s.
    h : float
        RK4 step, s.
    n_sub : int
        Steps per row.
    U_seq : numpy.ndarray
        (n, 5) applied U1..U4 and Omega_r.
    P : numpy.ndarray
        The parameter vector (copied first when it has an arm).
    out : numpy.ndarray
        (n + 1, 12), written.
    out_S : numpy.ndarray
        (n + 1, 13), written.
    """
    K = np.empty(12)
    u = np.empty(5)
    S = np.empty(NS)
    x = x0.copy()
    if P[L.ARM_ON] != 0.0 or P[L.SPIN_ON] != 0.0:
        P = P.copy()  # the arm updates the mass terms in place, the rotors their last speed
    from_euler(x, S)
    out[0] = x
    out_S[0] = S
    t = t0
    for k in range(U_seq.shape[0]):
        for i in range(5):
            u[i] = U_seq[k, i]
        for j in range(n_sub):
            step(t, S, u, P, h, K)
            t = t0 + (k * n_sub + j + 1) * h
        to_euler(S, x)
        out[k + 1] = x
        out_S[k + 1] = S


def simulate(P: np.ndarray, x0, U_seq, dt: float, substeps: int = 1, t0: float = 0.0):
    """Open-loop rigid-body run with each row (U1..U4, Omega_r) held for ``dt``.

    ``P`` is a packed parameter vector (``plant.pack``; the rigid switch need not be set).
    Returns (Euler states (n+1, 12), rigid states (n+1, 13)).

    Parameters
    ----------
    P : numpy.ndarray
        The parameter vector.
    x0 : array_like
        (12,) initial state in the paper's form.
    U_seq : array_like
        (n, 5) applied U1..U3 (N), U4 (N m) and Omega_r (rad/s).
    dt : float
        Hold time of each row, s (> 0).
    substeps : int, default 1
        RK4 steps per row (>= 1).
    t0 : float, default 0.0
        Initial time, s.

    Returns
    -------
    x : numpy.ndarray
        (n + 1, 12) Euler states.
    S : numpy.ndarray
        (n + 1, 13) rigid states.
    """
    U_seq = np.ascontiguousarray(np.atleast_2d(np.asarray(U_seq, dtype=float)))
    if U_seq.shape[1] != 5:
        raise ValueError("U_seq rows must hold U1..U4, Omega_r")
    if not (dt > 0 and substeps >= 1):
        raise ValueError("dt must be > 0 and substeps >= 1")
    x0 = np.ascontiguousarray(x0, dtype=float)
    if x0.shape != (12,):
        raise ValueError(f"x0 must have 12 entries, got shape {x0.shape}")
    out = np.empty((len(U_seq) + 1, 12))
    out_S = np.empty((len(U_seq) + 1, NS))
    integrate_zoh(x0, float(t0), dt / substeps, int(substeps), U_seq, P, out, out_S)
    return out, out_S


def derivative(P: np.ndarray, t: float, S, u) -> np.ndarray:
    """dS/dt at (t, S) for u = (U1..U4, Omega_r); the rigid state's derivative (13).

    Parameters
    ----------
    P : numpy.ndarray
        The parameter vector.
    t : float
        Time, s.
    S : array_like
        (13,) rigid state.
    u : array_like
        (5,) applied U1..U4 and Omega_r.

    Returns
    -------
    numpy.ndarray
        (13,).
    """
    D = np.empty(NS)
    rhs(float(t), np.ascontiguousarray(S, dtype=float), np.ascontiguousarray(u, dtype=float), P, D)
    return D


def chain_columns(n: int) -> tuple:
    """The columns a run with an ``n``-link chain logs beyond the arm's (:func:`chain_log`).

    Parameters
    ----------
    n : int
        Links.

    Returns
    -------
    tuple of str
        ``q1..qn`` (m or rad), ``com_x, com_y, com_z`` (the system's CoM, world, m),
        ``H_x, H_y, H_z`` (angular momentum about it, world, kg m^2/s), ``tip_x, tip_y, tip_z``
        (the last link's tip, world, m).
    """
    return (tuple(f"q{i + 1}" for i in range(n)) + ("com_x", "com_y", "com_z", "H_x", "H_y", "H_z",
                                                   "tip_x", "tip_y", "tip_z"))


@njit(cache=True, error_model="numpy")
def chain_row(S, P, out, o, j):
    """The chain's logged quantities (:func:`chain_columns`) from the rigid state ``S`` and the
    chain in ``P`` (updated to the state's time) into ``out[o, j:]``.

    Parameters
    ----------
    S : numpy.ndarray
        (13,) rigid state.
    P : numpy.ndarray
        The plant block, its chain updated to the state's time.
    out : numpy.ndarray
        (rows, columns) written in row ``o`` from column ``j``.
    o, j : int
        Row and first column.
    """
    p, q, r = S[10], S[11], S[12]
    R00, R01, R02, R10, R11, R12, R20, R21, R22 = multibody.rotation(S[6], S[7], S[8], S[9])
    J = L.CH_JG
    h0 = P[J] * p + P[J + 3] * q + P[J + 4] * r + P[L.CH_H]
    h1 = P[J + 3] * p + P[J + 1] * q + P[J + 5] * r + P[L.CH_H + 1]
    h2 = P[J + 4] * p + P[J + 5] * q + P[J + 2] * r + P[L.CH_H + 2]
    n = int(P[L.CH_N])
    for i in range(n):
        out[o, j + i] = P[L.CH_Q + i]
    j += n
    for a, (b0, b1, b2) in enumerate(((R00, R01, R02), (R10, R11, R12), (R20, R21, R22))):
        out[o, j + a] = S[a] + b0 * P[L.CH_C] + b1 * P[L.CH_C + 1] + b2 * P[L.CH_C + 2]
        out[o, j + 3 + a] = b0 * h0 + b1 * h1 + b2 * h2
        out[o, j + 6 + a] = S[a] + b0 * P[L.CH_TIP] + b1 * P[L.CH_TIP + 1] + b2 * P[L.CH_TIP + 2]


@njit(cache=True, error_model="numpy")
def _chain_log(P, t, X, out):
    S = np.empty(NS)
    for k in range(t.shape[0]):
        P[L.ARM_T] = math.nan
        arm_update(t[k], P)
        from_euler(X[k], S)
        chain_row(S, P, out, k, np.int64(0))


def chain_log(P: np.ndarray, t, X) -> np.ndarray:
    """The chain's quantities at the times ``t`` of the states ``X`` (paper form, (n, 12)): one
    row per time, the columns of :func:`chain_columns` (what a closed-loop run logs; for the
    states of an open-loop :func:`simulate`).

    Parameters
    ----------
    P : numpy.ndarray
        The plant block with the chain (not modified).
    t : array_like
        (n,) times, s.
    X : array_like
        (n, 12) states.

    Returns
    -------
    numpy.ndarray
        (n, len(chain_columns(links))).
    """
    Q = np.array(P, dtype=float)
    Q[L.CH_CUR:L.CH_CUR + L.NLINK] = 0.0
    t = np.ascontiguousarray(t, dtype=float)
    X = np.ascontiguousarray(X, dtype=float)
    out = np.empty((t.shape[0], int(Q[L.CH_N]) + 9))
    _chain_log(Q, t, X, out)
    return out
