"""A plain-Python right-hand side of the plant, written from docs/model.md alone.

It is the test oracle for ``qmadrc.plant``: it imports nothing from the package (it reads the
numbers off the ``Vehicle`` and ``Disturbances`` dataclasses it is given, by attribute), derives
a1..a8 itself, evaluates Eqs. 1, 3, 4, 11 and 12 term by term in the z-up convention, and solves
the two Eq. 6 pairs with ``numpy.linalg.solve`` rather than in closed form. Sections refer to
docs/model.md.
"""

from __future__ import annotations

import math

import numpy as np


def derived_constants(v):
    """a1..a8 of Eq. 11 (section 2)."""
    Ixx, Iyy, Izz, l, Jr = v.Ixx, v.Iyy, v.Izz, v.arm_length, v.Jr
    return ((Iyy - Izz) / Ixx, Jr / Ixx, (Izz - Ixx) / Iyy, Jr / Iyy, (Ixx - Iyy) / Izz,
            l / Ixx, l / Iyy, 1.0 / Izz)


def ground_effect(v, d, z):
    """Eq. 3 at the rotor height z_r = max(z, 0) + h_skid (section 4); 1 when off."""
    ge = d.ground_effect
    if not ge.enabled:
        return 1.0
    zr = max(z, 0.0) + ge.skid_height
    return 1.0 / (1.0 - ge.rho * (v.rotor_radius / (4.0 * zr)) ** 2)


def wind(d, t):
    """Eq. 4 on the six velocity states (section 5); zeros when off."""
    w = d.wind
    if not w.enabled:
        return [0.0] * 6
    return [w.alpha[i] + w.beta[i] * math.sin(w.frequency * t + w.phase[i]) for i in range(6)]


def accelerations(v, d, t, x, U, omega_r, with_scale=False):
    """(phidd, thetadd, psidd, zdd, xdd, ydd) of section 6 with the contact rule of section 8.

    With ``with_scale`` also returns the sum of the magnitudes of every term that entered,
    the natural yardstick for rounding differences.
    """
    phi, dphi, th, dth, psi, dpsi, z, dz, _X, dX, _Y, dY = (float(s) for s in x)
    U1, U2, U3, U4 = (float(u) for u in U)
    Wr = float(omega_r)
    a1, a2, a3, a4, a5, a6, a7, a8 = derived_constants(v)
    k = tuple(d.drag.k) if d.drag.enabled else (0.0,) * 6
    w = wind(d, t)
    G = ground_effect(v, d, z)
    m, g = v.mass, v.g
    T = U1 / m
    sphi, cphi = math.sin(phi), math.cos(phi)
    sth, cth = math.sin(th), math.cos(th)
    spsi, cpsi = math.sin(psi), math.cos(psi)

    terms = {
        "phi": [a6 * U2, -a2 * dth * Wr, a1 * dth * dpsi, -k[0] * dphi, w[0]],
        "th": [a7 * U3, a4 * dphi * Wr, a3 * dphi * dpsi, -k[1] * dth, w[1]],
        "psi": [a8 * U4, a5 * dphi * dth, -k[2] * dpsi, w[2]],
        "z": [-g, G * T * cth * cphi, -k[3] * dz, w[3]],
        "x": [T * (cphi * sth * cpsi + sphi * spsi), -k[4] * dX, w[4]],
        "y": [T * (cphi * sth * spsi - sphi * cpsi), -k[5] * dY, w[5]],
    }
    A = {key: sum(vals) for key, vals in terms.items()}

    zG = v.z_G if d.com_coupling else 0.0
    c = m * zG
    # phidd = A_phi + c (ydd + dx dpsi);  ydd = A_y + zG (dtheta dpsi - phidd)
    phidd, ydd = np.linalg.solve(np.array([[1.0, -c], [zG, 1.0]]),
                                 np.array([A["phi"] + c * dX * dpsi, A["y"] + zG * dth * dpsi]))
    # thetadd = A_th - c (xdd - dy dpsi);  xdd = A_x + zG (dphi dpsi - thetadd)
    thdd, xdd = np.linalg.solve(np.array([[1.0, c], [zG, 1.0]]),
                                np.array([A["th"] + c * dY * dpsi, A["x"] + zG * dphi * dpsi]))
    psidd = A["psi"] + c * dth * (dY + dphi)
    zdd = A["z"] + zG * (dphi * dphi - dth * dth)
    if d.ground_contact and z <= 0.0 and zdd < 0.0:
        zdd = 0.0
    acc = (float(phidd), float(thdd), float(psidd), float(zdd), float(xdd), float(ydd))
    if not with_scale:
        return acc
    scale = sum(abs(t) for vals in terms.values() for t in vals)
    scale += abs(c) * (abs(dX * dpsi) + abs(dY * dpsi) + abs(dth * (dY + dphi)) + abs(ydd) + abs(xdd))
    scale += abs(zG) * (abs(dth * dpsi) + abs(dphi * dpsi) + dphi * dphi + dth * dth + abs(phidd) + abs(thdd))
    return acc, scale


def derivative(v, d, t, x, U, omega_r=0.0):
    """dx/dt of the 12 states (Eq. 11 order)."""
    acc = accelerations(v, d, t, x, U, omega_r)
    out = np.empty(12)
    out[0::2] = np.asarray(x, dtype=float)[1::2]
    out[1::2] = acc
    return out
