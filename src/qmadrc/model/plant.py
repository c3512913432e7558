"""The quadrotor-manipulator plant: Eqs. 6 and 11-13, compiled.

State ``x`` (12): phi, dphi, theta, dtheta, psi, dpsi, z, dz, x, dx, y, dy (rad, m, s).
z is the skids' height above the ground, positive up (docs/model.md, "Conventions").
Right-hand-side input ``u`` (5): applied U1 (N), U2 (N), U3 (N), U4 (N m), Omega_r (rad/s).

The kernels work on flat float64 arrays and a parameter vector packed once by :func:`pack`;
:class:`Plant` is the thin Python face for users and tests.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..blocks import _layout as L
from . import multibody
from .disturbances import Disturbances, ground_effect_gain, wind_from_phase
from .._cache import ensure_fresh_cache, njit_variant
from ..config.params import Vehicle

def pack(vehicle: Vehicle = Vehicle(), disturbances: Disturbances = Disturbances()) -> np.ndarray:
    """Validate the combination, pack its primary parameters and derive the rest (:func:`derive`).

    Parameters
    ----------
    vehicle : qmadrc.params.Vehicle, default Vehicle()
        The vehicle (Table 1 by default).
    disturbances : qmadrc.disturbances.Disturbances, default Disturbances()
        The disturbance switches and parameters.

    Returns
    -------
    numpy.ndarray
        The parameter vector ``P`` of ``_layout.SIZE`` (slots named in :mod:`qmadrc._layout`).

    Raises
    ------
    qmadrc.errors.ParameterError
        If the CoM coupling is on and unsolvable for this z_G, or the skid height puts the rotors
        too near the ground-effect pole.
    """
    ensure_fresh_cache()
    if disturbances.com_coupling:
        vehicle.check_com_solvable()
    disturbances.ground_effect.check_against(vehicle.rotor_radius)
    P = np.zeros(L.SIZE)
    # The vehicle's and the disturbances' slots from their declared sources (_layout.PLANT).
    L.pack_sources(P, L.PLANT, {"vehicle": vehicle, "disturbances": disturbances})
    w = disturbances.wind
    if w.enabled:
        P[L.WIND_N] = w.frequency
        P[L.WIND_ALPHA:L.WIND_ALPHA + 6] = w.alpha
        P[L.WIND_BETA:L.WIND_BETA + 6] = w.beta
        P[L.WIND_PHASE:L.WIND_PHASE + 6] = w.phase
    P[L.ROTOR_EFF:L.ROTOR_EFF + 4] = 1.0  # healthy rotors; qmadrc.faults writes a fault's window
    P[L.ROTOR_T0:L.ROTOR_T0 + 4] = math.inf
    P[L.ROTOR_T1:L.ROTOR_T1 + 4] = math.inf
    derive(P)
    return P


def derive(P):
    """Every derived term of ``P`` from its primary parameters, in place (see qmadrc._layout).

    Called by the packing only, so interpreted: a plain run then compiles neither this nor
    :func:`derive_inertial` (0.3 s of its first run). The loop re-derives with the compiled
    :func:`derive_inertial`, which gives the same numbers bit for bit (tested).

    Parameters
    ----------
    P : numpy.ndarray
        The parameter vector, its primary slots set.
    """
    derive_inertial.py_func(P)
    r = P[L.ROTOR_R]
    P[L.GE_ZSTAR2] = P[L.GE_RHO] * (r * r) / 16.0  # this order: bit for bit the value packed before
    for i in range(6):
        P[L.WIND_BC + i] = P[L.WIND_BETA + i] * math.cos(P[L.WIND_PHASE + i])
        P[L.WIND_BS + i] = P[L.WIND_BETA + i] * math.sin(P[L.WIND_PHASE + i])
    P[L.INV_KF] = 1.0 / P[L.KF]
    P[L.INV_KM] = 1.0 / P[L.KM]


@njit(cache=True, error_model="numpy")
def derive_inertial(P):
    """The terms that follow mass, CoM shift and inertias (a1..a8, zG, 1/m, the Eq. 6
    determinants): what a moving arm or a payload changes during a run.

    Parameters
    ----------
    P : numpy.ndarray
        The parameter vector, updated in place.
    """
    Ixx = P[L.IXX]
    Iyy = P[L.IYY]
    Izz = P[L.IZZ]
    Jr = P[L.JR]
    # Eq. 11's constants.
    P[L.A1] = (Iyy - Izz) / Ixx
    P[L.A1 + 1] = Jr / Ixx
    P[L.A1 + 2] = (Izz - Ixx) / Iyy
    P[L.A1 + 3] = Jr / Iyy
    P[L.A1 + 4] = (Ixx - Iyy) / Izz
    P[L.A1 + 5] = P[L.ARM_L] / Ixx
    P[L.A1 + 6] = P[L.ARM_L] / Iyy
    P[L.A1 + 7] = 1.0 / Izz
    zG = P[L.ZG_TRUE] if P[L.COM_ON] != 0.0 else 0.0
    # plant.com_form = "printed" reverses z_G in the roll-y and pitch-x pairs (docs/fidelity.md).
    P[L.ZG] = zG * (1.0 - 2.0 * P[L.COM_PRINTED])
    P[L.INV_M] = 1.0 / P[L.M]
    c = P[L.M] * zG * zG
    P[L.INV_DET1] = 1.0 / (1.0 + c)
    P[L.INV_DET2] = 1.0 / (1.0 - c)


# --- the moving arm and payloads (qmadrc.arm packs the program) ----------------------------


@njit(cache=True, error_model="numpy")
def arm_extension(t, P):
    """The arm's extension d1 (m), its rate and its acceleration at t from the profile in P.

    Held before the first knot and after the last; between knots linear, or the minimum-jerk
    blend s = 10 tau^3 - 15 tau^4 + 6 tau^5 (rest to rest). ``P[ARM_CUR]`` remembers the segment.

    Parameters
    ----------
    t : float
        Time, s.
    P : numpy.ndarray
        The parameter vector with its arm program (:func:`qmadrc.arm.pack`); ``ARM_CUR`` is
        updated.

    Returns
    -------
    tuple of float
        (d1 in m, its rate in m/s, its acceleration in m/s^2).
    """
    return multibody.knots_at(t, P, L.ARM_PROGRAM, int(P[L.ARM_NK]), L.ARM_CUR, P[L.ARM_SHAPE])


@njit(cache=True, error_model="numpy")
def arm_update(t, P):
    """Mass, CoM shift and inertias at t from the arm's extension and the attached payloads,
    and the terms derived from them (Eqs. 5, 7-10 as changes to the stated vehicle; docs/model.md
    section 3a). A payload is a point mass at the arm's tip, ARM_TIP below the arm's CoM.

    Does nothing when called again at the same ``t``.

    Parameters
    ----------
    t : float
        Time, s.
    P : numpy.ndarray
        The parameter vector with its arm program, updated in place.
    """
    if t == P[L.ARM_T]:
        return
    P[L.ARM_T] = t
    if P[L.CH_ON] != 0.0:  # the rigid plant's multibody arm: every effect from the chain itself
        if multibody.update(t, P):
            derive_inertial(P)
        return
    d1, v, a = arm_extension(t, P)
    mp = multibody.held_mass(t, P, L.ARM_PROGRAM + 2 * int(P[L.ARM_NK]), int(P[L.ARM_NPL]))
    mr = P[L.ARM_MR]
    h = d1 + P[L.ARM_TIP]
    m = P[L.ARM_M0] + mp
    zg0 = P[L.ARM_ZG0]
    # Eq. 5's first moment, as a change to the stated z_G (exact when nothing changed).
    P[L.ZG_TRUE] = zg0 + (mr * (d1 - P[L.ARM_DREF]) + mp * h - mp * zg0) / m
    arm_sq = P[L.ARM_KPA] * mr * (d1 * d1 - P[L.ARM_DREF2])
    h2 = h * h
    P[L.M] = m
    P[L.IXX] = P[L.ARM_I0] + arm_sq + mp * h2
    P[L.IYY] = P[L.ARM_I0 + 1] + arm_sq + mp * (h2 + P[L.ARM_DR2])
    P[L.IZZ] = P[L.ARM_I0 + 2] + mp * P[L.ARM_DR2]
    derive_inertial(P)
    P[L.ARM_D1] = d1
    P[L.ARM_MP] = mp
    # The body's reaction to the arm and payload accelerating along -z_body (momentum): a
    # specific force (m_r + m_p) d1'' / m along the thrust axis.
    P[L.ARM_ACC] = P[L.ARM_REACT] * (mr + mp) * a / m
    # (d/dt J) omega: the rate of Ixx, Iyy over Ixx, Iyy (Izz changes only at events).
    if P[L.ARM_JDOT] != 0.0:
        dI = 2.0 * (P[L.ARM_KPA] * mr * d1 + mp * h) * v
        P[L.ARM_JX] = dI / P[L.IXX]
        P[L.ARM_JY] = dI / P[L.IYY]


# --- rotor mixing, Eq. 13 ---------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def mix(U, P, omega, U_applied):
    """Rotor speeds for commanded U1..U4 (inverse of Eq. 13), clipped to [0, omega_max].

    Writes the rotor speeds into ``omega`` (4) and the inputs they actually produce into
    ``U_applied`` (4); returns Omega_r = -O1 + O2 - O3 + O4.

    Parameters
    ----------
    U : numpy.ndarray
        (4,) commanded U1, U2, U3 (N) and U4 (N m).
    P : numpy.ndarray
        The parameter vector (kf, km, omega_max).
    omega : numpy.ndarray
        (4,) rotor speeds, rad/s, written.
    U_applied : numpy.ndarray
        (4,) the inputs those speeds give, written.

    Returns
    -------
    float
        Omega_r, rad/s.
    """
    kf = P[L.KF]
    km = P[L.KM]
    wmax2 = P[L.OMEGA_MAX] * P[L.OMEGA_MAX]
    ikf = P[L.INV_KF]
    ikm = P[L.INV_KM]
    s13 = 0.5 * (U[0] * ikf + U[3] * ikm)  # w1 + w3
    s24 = 0.5 * (U[0] * ikf - U[3] * ikm)  # w2 + w4
    w1 = 0.5 * (s13 + U[2] * ikf)
    w3 = 0.5 * (s13 - U[2] * ikf)
    w4 = 0.5 * (s24 + U[1] * ikf)
    w2 = 0.5 * (s24 - U[1] * ikf)
    w1 = min(max(w1, 0.0), wmax2)
    w2 = min(max(w2, 0.0), wmax2)
    w3 = min(max(w3, 0.0), wmax2)
    w4 = min(max(w4, 0.0), wmax2)
    omega[0] = math.sqrt(w1)
    omega[1] = math.sqrt(w2)
    omega[2] = math.sqrt(w3)
    omega[3] = math.sqrt(w4)
    forward(kf, km, w1, w2, w3, w4, U_applied)
    return -omega[0] + omega[1] - omega[2] + omega[3]


@njit(cache=True, error_model="numpy")
def forward(kf, km, w1, w2, w3, w4, U):
    """Eq. 13: U1..U4 into ``U`` from the squared rotor speeds w1..w4.

    Parameters
    ----------
    kf : float
        Thrust constant, N s^2/rad^2.
    km : float
        Drag-torque constant, N m s^2/rad^2.
    w1, w2, w3, w4 : float
        Squared rotor speeds, rad^2/s^2.
    U : numpy.ndarray
        (4,) U1..U3 (N) and U4 (N m), written.
    """
    U[0] = kf * (w1 + w2 + w3 + w4)
    U[1] = kf * (w4 - w2)
    U[2] = kf * (w1 - w3)
    U[3] = km * (w1 - w2 + w3 - w4)


@njit(cache=True, error_model="numpy")
def inputs_from_speeds(omega, P, U):
    """Eq. 13 forward: U1..U4 from rotor speeds; returns Omega_r.

    Parameters
    ----------
    omega : numpy.ndarray
        (4,) rotor speeds, rad/s.
    P : numpy.ndarray
        The parameter vector (kf, km).
    U : numpy.ndarray
        (4,) U1..U3 (N) and U4 (N m), written.

    Returns
    -------
    float
        Omega_r = -O1 + O2 - O3 + O4, rad/s.
    """
    kf = P[L.KF]
    km = P[L.KM]
    forward(kf, km, omega[0] * omega[0], omega[1] * omega[1], omega[2] * omega[2], omega[3] * omega[3], U)
    return -omega[0] + omega[1] - omega[2] + omega[3]


# --- dynamics, Eqs. 6, 11, 12 -------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def accelerations(t, x, u, P, acc):
    """Second derivatives (phi, theta, psi, z, x, y) into ``acc`` (6).

    Parameters
    ----------
    t : float
        Time, s.
    x : numpy.ndarray
        (12,) state (the module's docstring).
    u : numpy.ndarray
        (5,) applied U1..U4 and Omega_r.
    P : numpy.ndarray
        The parameter vector (an arm's slots are updated to ``t``).
    acc : numpy.ndarray
        (6,) rad/s^2 for the angles, m/s^2 for z, x, y, written.
    """
    a0, a1, a2, a3, a4, a5 = acceleration_tuple(t, x, u, P)
    acc[0] = a0
    acc[1] = a1
    acc[2] = a2
    acc[3] = a3
    acc[4] = a4
    acc[5] = a5


@njit(cache=True, error_model="numpy")
def acceleration_tuple(t, x, u, P):
    """Second derivatives (phi, theta, psi, z, x, y) as a tuple (kept in registers).

    Parameters
    ----------
    t : float
        Time, s.
    x : numpy.ndarray
        (12,) state.
    u : numpy.ndarray
        (5,) applied U1..U4 and Omega_r.
    P : numpy.ndarray
        The parameter vector (an arm's slots are updated to ``t``).

    Returns
    -------
    tuple of float
        Six accelerations: rad/s^2 for the angles, m/s^2 for z, x, y.
    """
    if P[L.ARM_ON] != 0.0:
        arm_update(t, P)
    nt = P[L.WIND_N] * t
    return _accelerations(math.sin(nt), math.cos(nt), x[L.PHI], x[L.DPHI], x[L.THETA], x[L.DTHETA], x[L.PSI],
                          x[L.DPSI], x[L.Z], x[L.DZ], x[L.DX], x[L.DY], u, P)


@njit(cache=True, error_model="numpy")
def _accelerations(sw, cw, phi, dphi, th, dth, psi, dpsi, z, dz, dX, dY, u, P):
    """Eq. 11 with the disturbances of Eq. 12, z up, linear damping drag, and the Eq. 6
    CoM coupling solved exactly as two 2x2 systems (roll with y, pitch with x).

    Scalars in, a tuple out: RK4 keeps its stages in registers rather than arrays. ``sw``,
    ``cw`` are sin(n t), cos(n t) of the wind (RK4's two middle stages share them).
    """
    sphi = math.sin(phi)
    cphi = math.cos(phi)
    sth = math.sin(th)
    cth = math.cos(th)
    spsi = math.sin(psi)
    cpsi = math.cos(psi)
    Wr = u[4]
    T = u[0] * P[L.INV_M]  # specific thrust U1 / m
    w0, w1, w2, w3, w4, w5 = wind_from_phase(sw, cw, P)
    G = ground_effect_gain(z, P)
    d = L.DRAG
    # The arm's terms (qmadrc.arm) are exact zeros without an arm, which leaves every sum here
    # bit for bit what it is without them.
    Ta = P[L.ARM_ACC]
    A_phi = (u[1] * P[L.A1 + 5] - P[L.A1 + 1] * dth * Wr + P[L.A1] * dth * dpsi - P[d] * dphi + w0
             - P[L.ARM_JX] * dphi)
    A_th = (u[2] * P[L.A1 + 6] + P[L.A1 + 3] * dphi * Wr + P[L.A1 + 2] * dphi * dpsi - P[d + 1] * dth + w1
            - P[L.ARM_JY] * dth)
    A_psi = u[3] * P[L.A1 + 7] + P[L.A1 + 4] * dphi * dth - P[d + 2] * dpsi + w2
    # Gusts and turbulence (qmadrc.wind) act through the drag on the airspeed, velocity minus
    # wind; the wind is an exact zero without them.
    A_z = -P[L.GRAV] + (G * T + Ta) * cth * cphi - P[d + 3] * (dz - P[L.WV_Z]) + w3
    A_x = (T + Ta) * (cphi * sth * cpsi + sphi * spsi) - P[d + 4] * (dX - P[L.WV_X]) + w4
    A_y = (T + Ta) * (cphi * sth * spsi - sphi * cpsi) - P[d + 5] * (dY - P[L.WV_Y]) + w5
    zG = P[L.ZG]
    c = P[L.M] * zG
    # Eq. 6 / Eq. 12 (as printed):
    #   phidd = A_phi + m zG (ydd + dx dpsi),  ydd = A_y + zG (dtheta dpsi - phidd)
    #   thdd  = A_th - m zG (xdd - dy dpsi),   xdd = A_x + zG (dphi dpsi - thdd)
    b1 = A_phi + c * dX * dpsi
    b2 = A_y + zG * dth * dpsi
    b3 = A_th + c * dY * dpsi
    b4 = A_x + zG * dphi * dpsi
    sg = 1.0 - 2.0 * P[L.COM_PRINTED]  # -1 for the printed form (then zG above is -z_G); exact 1 otherwise
    zdd = A_z + sg * zG * (dphi * dphi - dth * dth)
    # The skids can push the vehicle up but never pull it down.
    if P[L.CONTACT_ON] != 0.0 and z <= 0.0 and zdd < 0.0:
        zdd = 0.0
    i1 = P[L.INV_DET1]
    i2 = P[L.INV_DET2]
    return ((b1 + c * b2) * i1, (b3 - c * b4) * i2, A_psi + c * dth * (dY + sg * dphi), zdd,
            (b4 - zG * b3) * i2, (b2 - zG * b1) * i1)


@njit(cache=True, error_model="numpy")
def rhs(t, x, u, P, dx, acc):
    """dx/dt of the 12 states into ``dx``; ``acc`` (6) is scratch and ends holding the accelerations.

    Parameters
    ----------
    t : float
        Time, s.
    x : numpy.ndarray
        (12,) state.
    u : numpy.ndarray
        (5,) applied U1..U4 and Omega_r.
    P : numpy.ndarray
        The parameter vector.
    dx : numpy.ndarray
        (12,) the derivative, written.
    acc : numpy.ndarray
        (6,) scratch.
    """
    accelerations(t, x, u, P, acc)
    for i in range(6):
        dx[2 * i] = x[2 * i + 1]
        dx[2 * i + 1] = acc[i]


@njit(cache=True, error_model="numpy")
def ground_projection(x, P):
    """Inelastic ground contact after a step: no sinking below z = 0, no downward velocity there.

    Parameters
    ----------
    x : numpy.ndarray
        (12,) state, corrected in place (only with ground contact on).
    P : numpy.ndarray
        The parameter vector.
    """
    if P[L.CONTACT_ON] != 0.0 and x[L.Z] <= 0.0:
        x[L.Z] = 0.0
        if x[L.DZ] < 0.0:
            x[L.DZ] = 0.0


def _make_rk4_step(with_arm: bool):
    """The RK4 step below, with the moving arm's updates (``with_arm``) or without them.

    ``with_arm`` is a compile-time constant: without it numba prunes the arm's branches before
    typing them, so a kernel that needs no arm compiles none of its code. Both variants
    give the same numbers on a run without an arm (bit for bit, tested).
    """
    ARM = bool(with_arm)

    @njit_variant("rk4_step" if ARM else "rk4_step_no_arm", error_model="numpy")
    def rk4_step(t, x, u, P, h, K):
        """One classical RK4 step of length h in place on ``x``, input held constant.

        The stages live in local scalars (registers, not arrays: 12 % faster); ``K`` (12)
        receives the first stage's derivative, from which the engine logs the accelerations at
        the tick. ``rk4_step_no_arm`` is the same step compiled without the moving arm's updates.

        Parameters
        ----------
        t : float
            Time at the start of the step, s.
        x : numpy.ndarray
            (12,) state, advanced in place (then projected onto the ground).
        u : numpy.ndarray
            (5,) applied U1..U4 and Omega_r, held over the step.
        P : numpy.ndarray
            The parameter vector (an arm's slots are updated at the stages).
        h : float
            Step length, s.
        K : numpy.ndarray
            (12,) the first stage's derivative, written.
        """
        p0 = x[0]
        v0 = x[1]
        p1 = x[2]
        v1 = x[3]
        p2 = x[4]
        v2 = x[5]
        p3 = x[6]
        v3 = x[7]
        p4 = x[8]
        v4 = x[9]
        p5 = x[10]
        v5 = x[11]
        hh = 0.5 * h
        arm = P[L.ARM_ON] != 0.0  # ARM: compiled in; arm: this run has one
        # stage 1
        if ARM and arm:
            arm_update(t, P)
        n = P[L.WIND_N]
        a0, a1, a2, a3, a4, a5 = _accelerations(math.sin(n * t), math.cos(n * t), p0, v0, p1, v1, p2, v2, p3, v3,
                                                v4, v5, u, P)
        K[0] = v0
        K[1] = a0
        K[2] = v1
        K[3] = a1
        K[4] = v2
        K[5] = a2
        K[6] = v3
        K[7] = a3
        K[8] = v4
        K[9] = a4
        K[10] = v5
        K[11] = a5
        # stage 2 at x + h/2 k1
        q0 = p0 + hh * v0
        w0 = v0 + hh * a0
        q1 = p1 + hh * v1
        w1 = v1 + hh * a1
        q2 = p2 + hh * v2
        w2 = v2 + hh * a2
        q3 = p3 + hh * v3
        w3 = v3 + hh * a3
        w4 = v4 + hh * a4
        w5 = v5 + hh * a5
        sm = math.sin(n * (t + hh))
        cm = math.cos(n * (t + hh))
        if ARM and arm:  # the two middle stages share their time
            arm_update(t + hh, P)
        b0, b1, b2, b3, b4, b5 = _accelerations(sm, cm, q0, w0, q1, w1, q2, w2, q3, w3, w4, w5, u, P)
        # stage 3 at x + h/2 k2
        r0 = p0 + hh * w0
        s0 = v0 + hh * b0
        r1 = p1 + hh * w1
        s1 = v1 + hh * b1
        r2 = p2 + hh * w2
        s2 = v2 + hh * b2
        r3 = p3 + hh * w3
        s3 = v3 + hh * b3
        s4 = v4 + hh * b4
        s5 = v5 + hh * b5
        c0, c1, c2, c3, c4, c5 = _accelerations(sm, cm, r0, s0, r1, s1, r2, s2, r3, s3, s4, s5, u, P)
        # stage 4 at x + h k3
        e0 = p0 + h * s0
        f0 = v0 + h * c0
        e1 = p1 + h * s1
        f1 = v1 + h * c1
        e2 = p2 + h * s2
        f2 = v2 + h * c2
        e3 = p3 + h * s3
        f3 = v3 + h * c3
        f4 = v4 + h * c4
        f5 = v5 + h * c5
        if ARM and arm:
            arm_update(t + h, P)
        d0, d1, d2, d3, d4, d5 = _accelerations(math.sin(n * (t + h)), math.cos(n * (t + h)), e0, f0, e1, f1, e2, f2,
                                                e3, f3, f4, f5, u, P)
        g = h / 6.0
        x[0] = p0 + g * (v0 + 2.0 * w0 + 2.0 * s0 + f0)
        x[1] = v0 + g * (a0 + 2.0 * b0 + 2.0 * c0 + d0)
        x[2] = p1 + g * (v1 + 2.0 * w1 + 2.0 * s1 + f1)
        x[3] = v1 + g * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
        x[4] = p2 + g * (v2 + 2.0 * w2 + 2.0 * s2 + f2)
        x[5] = v2 + g * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
        x[6] = p3 + g * (v3 + 2.0 * w3 + 2.0 * s3 + f3)
        x[7] = v3 + g * (a3 + 2.0 * b3 + 2.0 * c3 + d3)
        x[8] = p4 + g * (v4 + 2.0 * w4 + 2.0 * s4 + f4)
        x[9] = v4 + g * (a4 + 2.0 * b4 + 2.0 * c4 + d4)
        x[10] = p5 + g * (v5 + 2.0 * w5 + 2.0 * s5 + f5)
        x[11] = v5 + g * (a5 + 2.0 * b5 + 2.0 * c5 + d5)
        ground_projection(x, P)

    return rk4_step


rk4_step = _make_rk4_step(True)
rk4_step_no_arm = _make_rk4_step(False)


@njit(cache=True, error_model="numpy")
def integrate_zoh(x0, t0, h, n_sub, U_seq, P, out):
    """Open loop: hold each row of ``U_seq`` (n, 5) for n_sub RK4 steps of h; states into out (n+1, 12).

    Parameters
    ----------
    x0 : numpy.ndarray
        (12,) initial state.
    t0 : float
        Initial time, s.
    h : float
        RK4 step, s.
    n_sub : int
        Steps per row of ``U_seq``.
    U_seq : numpy.ndarray
        (n, 5) applied U1..U4 and Omega_r, one row per hold.
    P : numpy.ndarray
        The parameter vector (copied first when it has an arm: not modified).
    out : numpy.ndarray
        (n + 1, 12) the states at the start and after each hold, written.
    """
    K = np.empty(12)
    u = np.empty(5)
    x = x0.copy()
    if P[L.ARM_ON] != 0.0:
        P = P.copy()  # the arm updates the mass terms in place
    out[0] = x
    t = t0
    for k in range(U_seq.shape[0]):
        for i in range(5):
            u[i] = U_seq[k, i]
        for j in range(n_sub):
            rk4_step(t, x, u, P, h, K)
            t = t0 + (k * n_sub + j + 1) * h
        out[k + 1] = x


class Plant:
    """Python face of the compiled plant for one vehicle and disturbance configuration.

    Parameters
    ----------
    vehicle : qmadrc.params.Vehicle, default Vehicle()
        The vehicle.
    disturbances : qmadrc.disturbances.Disturbances, default Disturbances()
        The disturbances; packed with the vehicle into ``P`` (:func:`pack`).
    """

    def __init__(self, vehicle: Vehicle = Vehicle(), disturbances: Disturbances = Disturbances()):
        self.vehicle = vehicle
        self.disturbances = disturbances
        self.P = pack(vehicle, disturbances)

    @staticmethod
    def _u(U, omega_r=0.0):
        U = np.asarray(U, dtype=float)
        if U.shape != (4,):
            raise ValueError(f"U must have 4 entries (U1..U4), got shape {U.shape}")
        return np.append(U, float(omega_r))

    def derivative(self, t: float, x, U, omega_r: float = 0.0) -> np.ndarray:
        """dx/dt at (t, x) for applied inputs U1..U4 and rotor-speed sum Omega_r.

        Parameters
        ----------
        t : float
            Time, s.
        x : array_like
            (12,) state.
        U : array_like
            (4,) applied U1..U3 (N) and U4 (N m).
        omega_r : float, default 0.0
            Omega_r, rad/s (gyroscopic terms).

        Returns
        -------
        numpy.ndarray
            (12,) dx/dt.
        """
        dx = np.empty(12)
        rhs(float(t), np.ascontiguousarray(x, dtype=float), self._u(U, omega_r), self.P, dx, np.empty(6))
        return dx

    def ground_effect(self, z: float) -> float:
        """The ground-effect thrust gain G (Eq. 3) at skid height ``z``; 1 when off.

        Parameters
        ----------
        z : float
            Skid height above the ground, m.

        Returns
        -------
        float
        """
        return ground_effect_gain(float(z), self.P)

    def mix(self, U):
        """(rotor speeds, applied U1..U4, Omega_r) for commanded U1..U4.

        Parameters
        ----------
        U : array_like
            (4,) commanded U1..U3 (N) and U4 (N m).

        Returns
        -------
        omega : numpy.ndarray
            (4,) rotor speeds, rad/s, clipped to [0, omega_max].
        U_applied : numpy.ndarray
            (4,) the inputs they give.
        omega_r : float
            Omega_r, rad/s.
        """
        omega = np.empty(4)
        Ua = np.empty(4)
        wr = mix(np.asarray(U, dtype=float), self.P, omega, Ua)
        return omega, Ua, wr

    def inputs_from_speeds(self, omega):
        """(U1..U4, Omega_r) produced by rotor speeds ``omega`` (Eq. 13).

        Parameters
        ----------
        omega : array_like
            (4,) rotor speeds, rad/s.

        Returns
        -------
        U : numpy.ndarray
            (4,) U1..U3 (N) and U4 (N m).
        omega_r : float
            Omega_r, rad/s.
        """
        U = np.empty(4)
        wr = inputs_from_speeds(np.asarray(omega, dtype=float), self.P, U)
        return U, wr

    def simulate(self, x0, U_seq, dt: float, substeps: int = 1, t0: float = 0.0) -> np.ndarray:
        """Open-loop RK4 with each input row (U1..U4[, Omega_r]) held for ``dt``.

        Returns the states at t0, t0 + dt, ..., shape (len(U_seq) + 1, 12).

        Parameters
        ----------
        x0 : array_like
            (12,) initial state.
        U_seq : array_like
            (n, 4) applied U1..U4, or (n, 5) with Omega_r (rad/s; 0 when not given).
        dt : float
            Hold time of each row, s (> 0).
        substeps : int, default 1
            RK4 steps per row (>= 1).
        t0 : float, default 0.0
            Initial time, s.

        Returns
        -------
        numpy.ndarray
            (n + 1, 12).
        """
        U_seq = np.atleast_2d(np.asarray(U_seq, dtype=float))
        if U_seq.shape[1] == 4:
            U_seq = np.hstack([U_seq, np.zeros((len(U_seq), 1))])
        if U_seq.shape[1] != 5:
            raise ValueError("U_seq rows must hold U1..U4 or U1..U4, Omega_r")
        if not (dt > 0 and substeps >= 1):
            raise ValueError("dt must be > 0 and substeps >= 1")
        x0 = np.ascontiguousarray(x0, dtype=float)
        if x0.shape != (12,):
            raise ValueError(f"x0 must have 12 entries, got shape {x0.shape}")
        out = np.empty((len(U_seq) + 1, 12))
        integrate_zoh(x0, float(t0), dt / substeps, int(substeps), np.ascontiguousarray(U_seq), self.P, out)
        return out
