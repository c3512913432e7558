"""The arm as a floating-base multibody: the frame plus a serial chain of up to four links.

Each joint is prismatic or revolute about any axis; each link has a mass, a centre of mass and an
inertia tensor; payloads are point masses at the last link's tip. The joints follow their profiles
kinematically (``q(t)``, ``q'(t)``, ``q''(t)`` from knots), so the chain's geometry in the body
frame is a function of time alone, and the frame's motion is the only dynamic unknown. From the
chain at time t this module computes, in body axes with origin at the rotor hub O:

- the mass ``m``, the system's centre of mass ``c`` (G from O) and its body-frame rates ``c'``,
  ``c''``;
- the composite inertia about G, ``J_G``, its inverse and its body-frame rate ``J_G'``;
- the angular momentum about G of the chain's motion relative to the frame, ``h``, and ``h'``,

so that the angular momentum of the whole system about G is ``H = R (J_G w + h)`` and Euler's law
about G and Newton's law for G give (docs/model.md, section 3b)::

    J_G w' = tau_G - J_G' w - h' - w x (J_G w + h)
    a_O   = F / m - R (w' x c + w x (w x c) + 2 w x c' + c'')

Every effect of a moving arm follows from these at once: the parallel-axis inertias (about G,
not O), the reaction of the chain's accelerations, the Coriolis term ``2 w x c'``, the centrifugal
terms, the rate of change of inertia and the chain's relative angular momentum; uniform gravity
acts at G and torques nothing about it. Nothing is added by hand.

The kernels here read and write the plant block ``P`` (:mod:`qmadrc.blocks._layout`, the ``CH_*``
slots); :func:`pack` writes a chain into it. This module imports no configuration.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..blocks import _layout as L

NLINK = L.NLINK
PRISMATIC, REVOLUTE = 0, 1


def pack(P: np.ndarray, base, links, tip, profiles, payloads, shapes=None) -> np.ndarray:
    """A plant block with a chain: ``P`` (of ``_layout.SIZE``) extended by the chain's programme.

    Parameters
    ----------
    P : numpy.ndarray
        A packed plant block (its ``CH_*`` slots are written in the copy returned).
    base : tuple
        (mass kg, CoM (3,) m from O in body axes, inertia about that CoM (3, 3) kg m^2): the frame
        without the chain and payloads.
    links : sequence of dict
        Per link: ``joint`` ("prismatic" or "revolute"), ``axis`` (3, unit after normalising, parent
        frame), ``origin`` (3, m, parent frame), ``mass`` (kg), ``com`` (3, m, link frame) and
        ``inertia`` ((3, 3) about the CoM, link frame, kg m^2).
    tip : array_like
        (3,) the tip in the last link's frame, m.
    profiles : sequence of sequence of (float, float)
        Per link, its (t, q) knots (s; m or rad), times increasing.
    payloads : sequence of (float, float, float)
        (mass kg, grasp time s, release time s or inf).
    shapes : sequence of int, optional
        Per link, 0 piecewise linear or 1 minimum jerk (default 1).

    Returns
    -------
    numpy.ndarray
        A new block: the fixed layout, then each link's knot times and positions, then the
        payloads' triples.

    Raises
    ------
    ValueError
        For more than ``NLINK`` links, a zero axis, or mismatched lengths.
    """
    n = len(links)
    if not 1 <= n <= NLINK:
        raise ValueError(f"a chain has 1 to {NLINK} links, got {n}")
    if len(profiles) != n:
        raise ValueError(f"{n} links need {n} profiles, got {len(profiles)}")
    shapes = [1] * n if shapes is None else list(shapes)
    size = L.SIZE + sum(2 * len(p) for p in profiles) + 3 * len(payloads)
    out = np.zeros(size)
    out[:L.SIZE] = P[:L.SIZE]
    out[L.CH_ON] = 1.0
    out[L.CH_N] = n
    mb, cb, Ib = base
    cb = np.asarray(cb, dtype=float)
    out[L.CH_MB] = mb
    out[L.CH_CB:L.CH_CB + 3] = cb
    JO = np.asarray(Ib, dtype=float) + mb * (cb @ cb * np.eye(3) - np.outer(cb, cb))
    out[L.CH_JB:L.CH_JB + 6] = _sym6(JO)
    k = L.SIZE
    for i, (lk, prof) in enumerate(zip(links, profiles)):
        ax = np.asarray(lk["axis"], dtype=float)
        na = float(np.linalg.norm(ax))
        if not na > 0.0:
            raise ValueError(f"link {i}: the joint's axis must not be zero")
        out[L.CH_JOINT + i] = 1.0 if lk["joint"] == "revolute" else 0.0
        out[L.CH_AXIS + 3 * i:L.CH_AXIS + 3 * i + 3] = ax / na
        out[L.CH_ORIGIN + 3 * i:L.CH_ORIGIN + 3 * i + 3] = lk["origin"]
        out[L.CH_LM + i] = lk["mass"]
        out[L.CH_LC + 3 * i:L.CH_LC + 3 * i + 3] = lk["com"]
        out[L.CH_LI + 6 * i:L.CH_LI + 6 * i + 6] = _sym6(np.asarray(lk["inertia"], dtype=float))
        out[L.CH_NK + i] = len(prof)
        out[L.CH_K0 + i] = k
        out[L.CH_SHAPE + i] = shapes[i]
        out[k:k + len(prof)] = [t for t, _ in prof]
        out[k + len(prof):k + 2 * len(prof)] = [q for _, q in prof]
        k += 2 * len(prof)
    out[L.CH_TIPOFF:L.CH_TIPOFF + 3] = tip
    out[L.CH_PL0] = k
    for j, (m, t0, t1) in enumerate(payloads):
        out[k + 3 * j:k + 3 * j + 3] = m, t0, t1
    out[L.ARM_NPL] = len(payloads)
    out[L.ARM_T] = math.nan
    return out


def _sym6(A) -> list:
    """(3, 3) symmetric -> [xx, yy, zz, xy, xz, yz]."""
    return [A[0, 0], A[1, 1], A[2, 2], A[0, 1], A[0, 2], A[1, 2]]


def sym33(v) -> np.ndarray:
    """[xx, yy, zz, xy, xz, yz] -> the (3, 3) symmetric matrix.

    Parameters
    ----------
    v : array_like
        Six entries.

    Returns
    -------
    numpy.ndarray
        (3, 3).
    """
    return np.array([[v[0], v[3], v[4]], [v[3], v[1], v[5]], [v[4], v[5], v[2]]])


@njit(cache=True, error_model="numpy")
def rotation(qw, qx, qy, qz):
    """The rotation matrix of a unit quaternion (body to world), row by row.

    Parameters
    ----------
    qw, qx, qy, qz : float
        The quaternion.

    Returns
    -------
    tuple of float
        (R11, R12, R13, R21, R22, R23, R31, R32, R33).
    """
    return (1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy - qw * qz), 2.0 * (qx * qz + qw * qy),
            2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qx * qx + qz * qz), 2.0 * (qy * qz - qw * qx),
            2.0 * (qx * qz - qw * qy), 2.0 * (qy * qz + qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy))


@njit(cache=True, error_model="numpy")
def knots_at(t, P, T0, nk, cur, shape):
    """A profile's value, rate and acceleration at t from its ``nk`` knots in ``P`` (times from
    index ``T0``, values after them), the paper plant's arm extension and each link's alike.

    Held before the first knot and after the last; between knots linear (``shape`` 0), or the
    minimum-jerk blend ``s = 10 tau^3 - 15 tau^4 + 6 tau^5`` (rest to rest). ``P[cur]``
    remembers the segment (the next call starts its search there).

    Parameters
    ----------
    t : float
        Time, s.
    P : numpy.ndarray
        The plant block with the programme.
    T0, nk : int
        The first knot time's index and the knots.
    cur : int
        The index of the slot that remembers the segment.
    shape : float
        0 piecewise linear, 1 minimum jerk.

    Returns
    -------
    tuple of float
        (value, rate, acceleration).
    """
    D0 = T0 + nk
    j = int(P[cur])
    while j + 1 < nk and P[T0 + j + 1] <= t:
        j += 1
    while j > 0 and P[T0 + j] > t:
        j -= 1
    P[cur] = j
    if j + 1 >= nk or t <= P[T0]:
        k = nk - 1 if j + 1 >= nk else 0
        return P[D0 + k], 0.0, 0.0
    ta = P[T0 + j]
    dt = P[T0 + j + 1] - ta
    qa = P[D0 + j]
    delta = P[D0 + j + 1] - qa
    tau = (t - ta) / dt
    if shape == 0.0:
        return qa + delta * tau, delta / dt, 0.0
    u = 1.0 - tau
    s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau)
    ds = 30.0 * tau * tau * u * u
    dds = 60.0 * tau * u * (u - tau)
    return qa + delta * s, delta * ds / dt, delta * dds / (dt * dt)


@njit(cache=True, error_model="numpy")
def held_mass(t, P, k0, npl):
    """The payload mass held at t, kg: the ``npl`` (mass, grasp, release) triples from index
    ``k0``, each held over [grasp, release).

    Parameters
    ----------
    t : float
        Time, s.
    P : numpy.ndarray
        The plant block with the programme.
    k0, npl : int
        The first triple's index and the payloads.

    Returns
    -------
    float
    """
    mp = 0.0
    for j in range(npl):
        k = k0 + 3 * j
        if P[k + 1] <= t < P[k + 2]:
            mp += P[k]
    return mp


@njit(cache=True, error_model="numpy")
def profile(t, P, i):
    """Link i's joint position, rate and acceleration at t (:func:`knots_at` on its knots).

    Parameters
    ----------
    t : float
        Time, s.
    P : numpy.ndarray
        The plant block with the chain's programme.
    i : int
        The link.

    Returns
    -------
    tuple of float
        (q, q', q'').
    """
    return knots_at(t, P, int(P[L.CH_K0 + i]), int(P[L.CH_NK + i]), L.CH_CUR + i, P[L.CH_SHAPE + i])


@njit(cache=True, error_model="numpy")
def payload_mass(t, P):
    """The payload mass held at the chain's tip at t, kg (:func:`held_mass`).

    Parameters
    ----------
    t : float
        Time, s.
    P : numpy.ndarray
        The plant block with the chain's programme.

    Returns
    -------
    float
    """
    return held_mass(t, P, int(P[L.CH_PL0]), int(P[L.ARM_NPL]))


@njit(cache=True, error_model="numpy")
def update(t, P):
    """The chain at t: joint profiles, payload, then :func:`composite` into ``P``.

    Parameters
    ----------
    t : float
        Time, s.
    P : numpy.ndarray
        The plant block with the chain's programme; its ``CH_*`` state slots, ``M``, ``IXX``,
        ``IYY``, ``IZZ``, ``ZG_TRUE``, ``ARM_D1`` (q1) and ``ARM_MP`` are written.

    Returns
    -------
    bool
        Whether anything changed (False: the joints and the payload are as at the last update,
        whose results stand; a held arm costs only its profiles' look-up).
    """
    same = P[L.CH_FRESH] != 0.0
    if same and P[L.CH_HOLD] <= t < P[L.CH_HOLD + 1]:
        return False  # inside the window where every joint is held and no payload event falls
    n = int(P[L.CH_N])
    lo = -math.inf
    hi = math.inf
    for i in range(n):
        q, qd, qdd = profile(t, P, i)
        if q != P[L.CH_Q + i] or qd != P[L.CH_QD + i] or qdd != P[L.CH_QDD + i]:
            same = False
            P[L.CH_Q + i] = q
            P[L.CH_QD + i] = qd
            P[L.CH_QDD + i] = qdd
        # The window around t in which this joint is held (profile's cases, in its order).
        nk = int(P[L.CH_NK + i])
        T0 = int(P[L.CH_K0 + i])
        j = int(P[L.CH_CUR + i])
        if nk == 1:
            continue
        if j + 1 >= nk:
            lo = max(lo, P[T0 + nk - 1])
        elif t <= P[T0]:
            hi = min(hi, P[T0])
        elif P[T0 + nk + j] == P[T0 + nk + j + 1]:
            lo = max(lo, P[T0 + j])
            hi = min(hi, P[T0 + j + 1])
        else:
            hi = -math.inf  # moving: no window
    k0 = int(P[L.CH_PL0])
    for j in range(int(P[L.ARM_NPL])):
        for e in (P[k0 + 3 * j + 1], P[k0 + 3 * j + 2]):
            if e <= t:
                lo = max(lo, e)
            else:
                hi = min(hi, e)
    P[L.CH_HOLD] = lo
    P[L.CH_HOLD + 1] = hi
    mp = payload_mass(t, P)
    if same and mp == P[L.ARM_MP]:
        return False  # a held arm: everything below is a function of (q, q', q'', mp) alone
    composite(P, mp)
    P[L.CH_FRESH] = 1.0
    P[L.ARM_D1] = P[L.CH_Q]
    P[L.ARM_MP] = mp
    return True


@njit(cache=True, error_model="numpy")
def composite(P, mp):
    """The chain's mass properties and relative momentum from ``CH_Q``, ``CH_QD`` and the joint
    accelerations in ``CH_QDD``, with a payload ``mp`` (kg) at the tip; written into ``P``.

    One forward pass over the links accumulates, about O in body axes, the first moments, the
    inertia and the angular momentum of the relative motion (and their body-frame rates), then
    shifts them to G by the parallel-axis theorem.

    Parameters
    ----------
    P : numpy.ndarray
        The plant block with the chain.
    mp : float
        Payload mass at the tip, kg.
    """
    n = int(P[L.CH_N])
    # The parent's frame, relative to the body: rotation R (row-major), origin p, its velocity
    # v and acceleration a, angular velocity w and acceleration al (all body axes).
    R00, R01, R02, R10, R11, R12, R20, R21, R22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    px = py = pz = 0.0
    vx = vy = vz = 0.0
    ax_ = ay_ = az_ = 0.0
    wx = wy = wz = 0.0
    bx = by = bz = 0.0
    # Sums about O: mass, first moment and its rates, inertia (6), angular momentum (3), their rates.
    mb = P[L.CH_MB]
    m = mb
    sx = mb * P[L.CH_CB]
    sy = mb * P[L.CH_CB + 1]
    sz = mb * P[L.CH_CB + 2]
    sdx = sdy = sdz = 0.0
    sddx = sddy = sddz = 0.0
    Jxx = P[L.CH_JB]
    Jyy = P[L.CH_JB + 1]
    Jzz = P[L.CH_JB + 2]
    Jxy = P[L.CH_JB + 3]
    Jxz = P[L.CH_JB + 4]
    Jyz = P[L.CH_JB + 5]
    Dxx = Dyy = Dzz = Dxy = Dxz = Dyz = 0.0
    hx = hy = hz = 0.0
    hdx = hdy = hdz = 0.0
    for i in range(n + 1):
        if i < n:
            a3 = L.CH_AXIS + 3 * i
            o3 = L.CH_ORIGIN + 3 * i
            q = P[L.CH_Q + i]
            qd = P[L.CH_QD + i]
            qdd = P[L.CH_QDD + i]
            # The joint's axis e and offset s in body axes.
            ex = R00 * P[a3] + R01 * P[a3 + 1] + R02 * P[a3 + 2]
            ey = R10 * P[a3] + R11 * P[a3 + 1] + R12 * P[a3 + 2]
            ez = R20 * P[a3] + R21 * P[a3 + 1] + R22 * P[a3 + 2]
            ox = R00 * P[o3] + R01 * P[o3 + 1] + R02 * P[o3 + 2]
            oy = R10 * P[o3] + R11 * P[o3 + 1] + R12 * P[o3 + 2]
            oz = R20 * P[o3] + R21 * P[o3 + 1] + R22 * P[o3 + 2]
            revolute = P[L.CH_JOINT + i] != 0.0
            if not revolute:
                ox += ex * q
                oy += ey * q
                oz += ez * q
            # e' = w x e; s' = w x s (+ e q'); s'' = al x s + w x s' (+ e' q' + e q'').
            edx = wy * ez - wz * ey
            edy = wz * ex - wx * ez
            edz = wx * ey - wy * ex
            odx = wy * oz - wz * oy
            ody = wz * ox - wx * oz
            odz = wx * oy - wy * ox
            if not revolute:
                odx += ex * qd
                ody += ey * qd
                odz += ez * qd
            oddx = by * oz - bz * oy + wy * odz - wz * ody
            oddy = bz * ox - bx * oz + wz * odx - wx * odz
            oddz = bx * oy - by * ox + wx * ody - wy * odx
            if not revolute:
                oddx += edx * qd + ex * qdd
                oddy += edy * qd + ey * qdd
                oddz += edz * qd + ez * qdd
            px += ox
            py += oy
            pz += oz
            vx += odx
            vy += ody
            vz += odz
            ax_ += oddx
            ay_ += oddy
            az_ += oddz
            if revolute:
                # R <- R Rot(axis, q): Rodrigues in the parent's axes, u the local axis.
                ux = P[a3]
                uy = P[a3 + 1]
                uz = P[a3 + 2]
                c = math.cos(q)
                s_ = math.sin(q)
                k = 1.0 - c
                r00 = c + k * ux * ux
                r01 = k * ux * uy - s_ * uz
                r02 = k * ux * uz + s_ * uy
                r10 = k * uy * ux + s_ * uz
                r11 = c + k * uy * uy
                r12 = k * uy * uz - s_ * ux
                r20 = k * uz * ux - s_ * uy
                r21 = k * uz * uy + s_ * ux
                r22 = c + k * uz * uz
                n00 = R00 * r00 + R01 * r10 + R02 * r20
                n01 = R00 * r01 + R01 * r11 + R02 * r21
                n02 = R00 * r02 + R01 * r12 + R02 * r22
                n10 = R10 * r00 + R11 * r10 + R12 * r20
                n11 = R10 * r01 + R11 * r11 + R12 * r21
                n12 = R10 * r02 + R11 * r12 + R12 * r22
                n20 = R20 * r00 + R21 * r10 + R22 * r20
                n21 = R20 * r01 + R21 * r11 + R22 * r21
                n22 = R20 * r02 + R21 * r12 + R22 * r22
                R00, R01, R02, R10, R11, R12, R20, R21, R22 = n00, n01, n02, n10, n11, n12, n20, n21, n22
                # w <- w + e q'; al <- al + e' q' + e q''.
                bx += edx * qd + ex * qdd
                by += edy * qd + ey * qdd
                bz += edz * qd + ez * qdd
                wx += ex * qd
                wy += ey * qd
                wz += ez * qd
            ml = P[L.CH_LM + i]
            c3 = L.CH_LC + 3 * i
            lx = P[c3]
            ly = P[c3 + 1]
            lz = P[c3 + 2]
        else:  # the payload: a point mass at the tip of the last link
            if mp == 0.0:
                break
            ml = mp
            lx = P[L.CH_TIPOFF]
            ly = P[L.CH_TIPOFF + 1]
            lz = P[L.CH_TIPOFF + 2]
        # The link's CoM g = p + R l and its rates (l fixed in the link).
        rx = R00 * lx + R01 * ly + R02 * lz
        ry = R10 * lx + R11 * ly + R12 * lz
        rz = R20 * lx + R21 * ly + R22 * lz
        rdx = wy * rz - wz * ry
        rdy = wz * rx - wx * rz
        rdz = wx * ry - wy * rx
        gx = px + rx
        gy = py + ry
        gz = pz + rz
        gdx = vx + rdx
        gdy = vy + rdy
        gdz = vz + rdz
        gddx = ax_ + by * rz - bz * ry + wy * rdz - wz * rdy
        gddy = ay_ + bz * rx - bx * rz + wz * rdx - wx * rdz
        gddz = az_ + bx * ry - by * rx + wx * rdy - wy * rdx
        m += ml
        sx += ml * gx
        sy += ml * gy
        sz += ml * gz
        sdx += ml * gdx
        sdy += ml * gdy
        sdz += ml * gdz
        sddx += ml * gddx
        sddy += ml * gddy
        sddz += ml * gddz
        # Point-mass terms about O: m (|g|^2 1 - g g^T), its rate, m g x g', m g x g''.
        gg = gx * gx + gy * gy + gz * gz
        Jxx += ml * (gg - gx * gx)
        Jyy += ml * (gg - gy * gy)
        Jzz += ml * (gg - gz * gz)
        Jxy -= ml * gx * gy
        Jxz -= ml * gx * gz
        Jyz -= ml * gy * gz
        gdg = 2.0 * (gx * gdx + gy * gdy + gz * gdz)
        Dxx += ml * (gdg - 2.0 * gx * gdx)
        Dyy += ml * (gdg - 2.0 * gy * gdy)
        Dzz += ml * (gdg - 2.0 * gz * gdz)
        Dxy -= ml * (gdx * gy + gx * gdy)
        Dxz -= ml * (gdx * gz + gx * gdz)
        Dyz -= ml * (gdy * gz + gy * gdz)
        hx += ml * (gy * gdz - gz * gdy)
        hy += ml * (gz * gdx - gx * gdz)
        hz += ml * (gx * gdy - gy * gdx)
        hdx += ml * (gy * gddz - gz * gddy)
        hdy += ml * (gz * gddx - gx * gddz)
        hdz += ml * (gx * gddy - gy * gddx)
        if i < n:
            # The link's own inertia in body axes, I = R I_l R^T, its rate w x I - I x w applied
            # as [w]I - I[w], and its angular momentum I w and rate I' w + I al = w x (I w) + I al.
            i6 = L.CH_LI + 6 * i
            a00 = P[i6]
            a11 = P[i6 + 1]
            a22 = P[i6 + 2]
            a01 = P[i6 + 3]
            a02 = P[i6 + 4]
            a12 = P[i6 + 5]
            # T = R A (A symmetric), then I = T R^T.
            t00 = R00 * a00 + R01 * a01 + R02 * a02
            t01 = R00 * a01 + R01 * a11 + R02 * a12
            t02 = R00 * a02 + R01 * a12 + R02 * a22
            t10 = R10 * a00 + R11 * a01 + R12 * a02
            t11 = R10 * a01 + R11 * a11 + R12 * a12
            t12 = R10 * a02 + R11 * a12 + R12 * a22
            t20 = R20 * a00 + R21 * a01 + R22 * a02
            t21 = R20 * a01 + R21 * a11 + R22 * a12
            t22 = R20 * a02 + R21 * a12 + R22 * a22
            Ixx = t00 * R00 + t01 * R01 + t02 * R02
            Iyy = t10 * R10 + t11 * R11 + t12 * R12
            Izz = t20 * R20 + t21 * R21 + t22 * R22
            Ixy = t00 * R10 + t01 * R11 + t02 * R12
            Ixz = t00 * R20 + t01 * R21 + t02 * R22
            Iyz = t10 * R20 + t11 * R21 + t12 * R22
            Jxx += Ixx
            Jyy += Iyy
            Jzz += Izz
            Jxy += Ixy
            Jxz += Ixz
            Jyz += Iyz
            Iwx = Ixx * wx + Ixy * wy + Ixz * wz
            Iwy = Ixy * wx + Iyy * wy + Iyz * wz
            Iwz = Ixz * wx + Iyz * wy + Izz * wz
            # [w]I - I[w] = M + M^T with M = [w] I (I[w] = -M^T, I symmetric).
            m00 = wy * Ixz - wz * Ixy
            m01 = wy * Iyz - wz * Iyy
            m02 = wy * Izz - wz * Iyz
            m10 = wz * Ixx - wx * Ixz
            m11 = wz * Ixy - wx * Iyz
            m12 = wz * Ixz - wx * Izz
            m20 = wx * Ixy - wy * Ixx
            m21 = wx * Iyy - wy * Ixy
            m22 = wx * Iyz - wy * Ixz
            Dxx += 2.0 * m00
            Dyy += 2.0 * m11
            Dzz += 2.0 * m22
            Dxy += m01 + m10
            Dxz += m02 + m20
            Dyz += m12 + m21
            hx += Iwx
            hy += Iwy
            hz += Iwz
            hdx += wy * Iwz - wz * Iwy + Ixx * bx + Ixy * by + Ixz * bz
            hdy += wz * Iwx - wx * Iwz + Ixy * bx + Iyy * by + Iyz * bz
            hdz += wx * Iwy - wy * Iwx + Ixz * bx + Iyz * by + Izz * bz
        if i == n - 1:
            tx = R00 * P[L.CH_TIPOFF] + R01 * P[L.CH_TIPOFF + 1] + R02 * P[L.CH_TIPOFF + 2]
            ty = R10 * P[L.CH_TIPOFF] + R11 * P[L.CH_TIPOFF + 1] + R12 * P[L.CH_TIPOFF + 2]
            tz = R20 * P[L.CH_TIPOFF] + R21 * P[L.CH_TIPOFF + 1] + R22 * P[L.CH_TIPOFF + 2]
            P[L.CH_TIP] = px + tx
            P[L.CH_TIP + 1] = py + ty
            P[L.CH_TIP + 2] = pz + tz
    # Shift to G: c = s / m; J_G = J_O - m (|c|^2 1 - c c^T); h_G = h_O - m c x c'; and their rates.
    im = 1.0 / m
    cx = sx * im
    cy = sy * im
    cz = sz * im
    cdx = sdx * im
    cdy = sdy * im
    cdz = sdz * im
    cc = cx * cx + cy * cy + cz * cz
    Gxx = Jxx - m * (cc - cx * cx)
    Gyy = Jyy - m * (cc - cy * cy)
    Gzz = Jzz - m * (cc - cz * cz)
    Gxy = Jxy + m * cx * cy
    Gxz = Jxz + m * cx * cz
    Gyz = Jyz + m * cy * cz
    cdc = 2.0 * (cx * cdx + cy * cdy + cz * cdz)
    P[L.CH_JGD] = Dxx - m * (cdc - 2.0 * cx * cdx)
    P[L.CH_JGD + 1] = Dyy - m * (cdc - 2.0 * cy * cdy)
    P[L.CH_JGD + 2] = Dzz - m * (cdc - 2.0 * cz * cdz)
    P[L.CH_JGD + 3] = Dxy + m * (cdx * cy + cx * cdy)
    P[L.CH_JGD + 4] = Dxz + m * (cdx * cz + cx * cdz)
    P[L.CH_JGD + 5] = Dyz + m * (cdy * cz + cy * cdz)
    P[L.CH_H] = hx - (sy * cdz - sz * cdy)
    P[L.CH_H + 1] = hy - (sz * cdx - sx * cdz)
    P[L.CH_H + 2] = hz - (sx * cdy - sy * cdx)
    cddx = sddx * im
    cddy = sddy * im
    cddz = sddz * im
    P[L.CH_HD] = hdx - (sy * cddz - sz * cddy)
    P[L.CH_HD + 1] = hdy - (sz * cddx - sx * cddz)
    P[L.CH_HD + 2] = hdz - (sx * cddy - sy * cddx)
    P[L.CH_C] = cx
    P[L.CH_C + 1] = cy
    P[L.CH_C + 2] = cz
    P[L.CH_CD] = cdx
    P[L.CH_CD + 1] = cdy
    P[L.CH_CD + 2] = cdz
    P[L.CH_CDD] = cddx
    P[L.CH_CDD + 1] = cddy
    P[L.CH_CDD + 2] = cddz
    P[L.CH_JG] = Gxx
    P[L.CH_JG + 1] = Gyy
    P[L.CH_JG + 2] = Gzz
    P[L.CH_JG + 3] = Gxy
    P[L.CH_JG + 4] = Gxz
    P[L.CH_JG + 5] = Gyz
    # The inverse by the adjugate (J_G is symmetric positive definite).
    A00 = Gyy * Gzz - Gyz * Gyz
    A01 = Gxz * Gyz - Gxy * Gzz
    A02 = Gxy * Gyz - Gxz * Gyy
    idet = 1.0 / (Gxx * A00 + Gxy * A01 + Gxz * A02)
    P[L.CH_JGI] = A00 * idet
    P[L.CH_JGI + 1] = (Gxx * Gzz - Gxz * Gxz) * idet
    P[L.CH_JGI + 2] = (Gxx * Gyy - Gxy * Gxy) * idet
    P[L.CH_JGI + 3] = A01 * idet
    P[L.CH_JGI + 4] = A02 * idet
    P[L.CH_JGI + 5] = (Gxy * Gxz - Gxx * Gyz) * idet
    # The paper's names for what the controllers' feed-forward and the log read: the composite
    # values about G (z_G: G's depth below O along body z).
    P[L.M] = m
    P[L.IXX] = Gxx
    P[L.IYY] = Gyy
    P[L.IZZ] = Gzz
    P[L.ZG_TRUE] = -cz


@njit(cache=True, error_model="numpy")
def accelerations(P, qw, qx, qy, qz, p, q, r, fx, fy, fz, nx, ny, nz, g):
    """The frame's accelerations from the chain's state in ``P`` (after :func:`update`).

    Parameters
    ----------
    P : numpy.ndarray
        The plant block, its chain updated to the time.
    qw, qx, qy, qz : float
        Attitude quaternion, body to world.
    p, q, r : float
        Body rates, rad/s.
    fx, fy, fz : float
        The external force other than gravity, world axes, N.
    nx, ny, nz : float
        The external torque about G, body axes, N m (every force's moment about G included).
    g : float
        Gravity, m/s^2 (along -z world).

    Returns
    -------
    tuple of float
        (O's acceleration, world (3), m/s^2; the body's angular acceleration, body axes (3), rad/s^2).
    """
    R11, R12, R13, R21, R22, R23, R31, R32, R33 = rotation(qw, qx, qy, qz)
    return frame_accelerations(P, R11, R12, R13, R21, R22, R23, R31, R32, R33, p, q, r, fx, fy, fz, nx, ny, nz, g)


@njit(cache=True, error_model="numpy")
def frame_accelerations(P, R11, R12, R13, R21, R22, R23, R31, R32, R33, p, q, r, fx, fy, fz, nx, ny, nz, g):
    """:func:`accelerations` with the attitude as its rotation matrix ``R`` (body to world, by
    entries), for a caller that has it already (the rigid plant's right-hand side).

    Parameters
    ----------
    P : numpy.ndarray
        The plant block, its chain updated to the time.
    R11, R12, R13, R21, R22, R23, R31, R32, R33 : float
        The rotation body to world.
    p, q, r : float
        Body rates, rad/s.
    fx, fy, fz : float
        The external force other than gravity, world axes, N.
    nx, ny, nz : float
        The external torque about G, body axes, N m.
    g : float
        Gravity, m/s^2.

    Returns
    -------
    tuple of float
        (O's acceleration, world (3); the angular acceleration, body axes (3)).
    """
    J = L.CH_JG
    Jxx, Jyy, Jzz, Jxy, Jxz, Jyz = P[J], P[J + 1], P[J + 2], P[J + 3], P[J + 4], P[J + 5]
    D = L.CH_JGD
    # Angular momentum about G in body axes, H = J_G w + h.
    Hx = Jxx * p + Jxy * q + Jxz * r + P[L.CH_H]
    Hy = Jxy * p + Jyy * q + Jyz * r + P[L.CH_H + 1]
    Hz = Jxz * p + Jyz * q + Jzz * r + P[L.CH_H + 2]
    ex = nx - (P[D] * p + P[D + 3] * q + P[D + 4] * r) - P[L.CH_HD] - (q * Hz - r * Hy)
    ey = ny - (P[D + 3] * p + P[D + 1] * q + P[D + 5] * r) - P[L.CH_HD + 1] - (r * Hx - p * Hz)
    ez = nz - (P[D + 4] * p + P[D + 5] * q + P[D + 2] * r) - P[L.CH_HD + 2] - (p * Hy - q * Hx)
    I = L.CH_JGI
    dp = P[I] * ex + P[I + 3] * ey + P[I + 4] * ez
    dq = P[I + 3] * ex + P[I + 1] * ey + P[I + 5] * ez
    dr = P[I + 4] * ex + P[I + 5] * ey + P[I + 2] * ez
    # O = G - R c: a_O = a_G - R (w' x c + w x (w x c) + 2 w x c' + c'').
    cx, cy, cz = P[L.CH_C], P[L.CH_C + 1], P[L.CH_C + 2]
    cdx, cdy, cdz = P[L.CH_CD], P[L.CH_CD + 1], P[L.CH_CD + 2]
    wcx = q * cz - r * cy
    wcy = r * cx - p * cz
    wcz = p * cy - q * cx
    kx = dq * cz - dr * cy + (q * wcz - r * wcy) + 2.0 * (q * cdz - r * cdy) + P[L.CH_CDD]
    ky = dr * cx - dp * cz + (r * wcx - p * wcz) + 2.0 * (r * cdx - p * cdz) + P[L.CH_CDD + 1]
    kz = dp * cy - dq * cx + (p * wcy - q * wcx) + 2.0 * (p * cdy - q * cdx) + P[L.CH_CDD + 2]
    im = 1.0 / P[L.M]
    ax = fx * im - (R11 * kx + R12 * ky + R13 * kz)
    ay = fy * im - (R21 * kx + R22 * ky + R23 * kz)
    az = fz * im - g - (R31 * kx + R32 * ky + R33 * kz)
    return ax, ay, az, dp, dq, dr


def points(P: np.ndarray, t: float) -> np.ndarray:
    """The chain's drawing at t: the hub O, the joints of links 1..n and the tip, body axes.

    The kinematics of :func:`composite`: link i's frame is ``R_i = R_{i-1} Rot(axis_i, q_i)``
    (revolute) and ``p_i = p_{i-1} + R_{i-1} (origin_i + axis_i q_i)`` (the ``axis_i q_i`` term
    for a prismatic joint only), from ``R_0 = 1``, ``p_0 = O``; the tip is ``p_n + R_n tip``.

    Parameters
    ----------
    P : numpy.ndarray
        A plant block with the chain's programme (:func:`pack`; ``scenario.compile().P``); not
        modified (the profiles are evaluated on a copy).
    t : float
        Time, s.

    Returns
    -------
    numpy.ndarray
        (n + 2, 3), m, from O in body axes: row 0 the hub (zeros), row i the frame of link i
        (where its joint is, after a prismatic joint's slide), row n + 1 the tip.
    """
    Q = np.array(P, dtype=float)
    Q[L.ARM_T] = math.nan
    update(float(t), Q)
    n = int(Q[L.CH_N])
    out = np.zeros((n + 2, 3))
    R = np.eye(3)
    p = np.zeros(3)
    for i in range(n):
        u = Q[L.CH_AXIS + 3 * i:L.CH_AXIS + 3 * i + 3]
        q = Q[L.CH_Q + i]
        s = Q[L.CH_ORIGIN + 3 * i:L.CH_ORIGIN + 3 * i + 3].copy()
        revolute = Q[L.CH_JOINT + i] != 0.0
        if not revolute:
            s += u * q
        p = p + R @ s
        if revolute:
            K = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
            R = R @ (np.eye(3) + math.sin(q) * K + (1.0 - math.cos(q)) * (K @ K))
        out[i + 1] = p
    out[n + 1] = p + R @ Q[L.CH_TIPOFF:L.CH_TIPOFF + 3]
    return out
