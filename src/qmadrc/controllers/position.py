"""The position outer loop of a mission: world x, y errors to roll and pitch set-points.

Every control period, before the attitude controller of any kind runs, the desired horizontal
acceleration

    a = kp (p_ref - p) + kd (v_ref - v)                      (PD, the default), or
    a = kp (p_ref - p_hat) + kd (v_ref - v_hat) - f_hat      (an extended state observer per axis)

is turned into tilt set-points through the measured yaw. The model's A_x, A_y of Eq. 11 are, for
small angles and thrust T = g, g (theta cos psi + phi sin psi) and g (theta sin psi - phi cos psi), so

    theta_ref = atan((a_x cos psi + a_y sin psi) / g),  phi_ref = atan((a_x sin psi - a_y cos psi) / g),

scaled together so that sqrt(phi_ref^2 + theta_ref^2) <= max_tilt. The observer (with ``b = 1``:
its input is the acceleration asked for, after the tilt limit) takes the attitude loop's lag and
drag and wind as its total disturbance. Altitude and yaw references come from the mission.
"""

from __future__ import annotations

import math

from numba import njit

from .. import _layout as L
from ..adrc import eso_correct, eso_predict
from .base import C_MIS_ESO, C_MIS_GAM, C_MIS_KD, C_MIS_KP, C_MIS_PHI, C_MIS_TILT


def pack(mission, Tc: float, C) -> None:
    """The mission's outer-loop settings into the C block (qmadrc.controllers.base.C_MIS)."""
    from ..adrc import discretise, gains_from_bandwidth
    from .base import C_MIS_ON

    C[C_MIS_ON] = 1.0
    C[C_MIS_KP] = mission.position_kp
    C[C_MIS_KD] = mission.position_kd
    C[C_MIS_TILT] = math.radians(mission.max_tilt_deg)
    C[C_MIS_ESO] = 1.0 if mission.position_controller == "adrc" else 0.0
    p = gains_from_bandwidth(mission.position_eso_bandwidth, "mission.position_eso_bandwidth")
    Phi, Gam = discretise(p, Tc, "zoh", "mission.position_eso_bandwidth")
    C[C_MIS_PHI:C_MIS_PHI + 9] = Phi.ravel()
    C[C_MIS_GAM:C_MIS_GAM + 9] = Gam.ravel()


@njit(cache=True, error_model="numpy")
def load_observer(C, Phi, Gam):
    """The x/y observer's matrices (2, 3, 3) from C (the same for both axes)."""
    for a in range(2):
        for i in range(3):
            for j in range(3):
                Phi[a, i, j] = C[C_MIS_PHI + 3 * i + j]
                Gam[a, i, j] = C[C_MIS_GAM + 3 * i + j]


@njit(cache=True, error_model="numpy")
def command(C, XP, Phi, Gam, x, xr, vxr, yr, vyr, psi, g, out):
    """Roll and pitch set-points into out[0], out[1]; the horizontal acceleration asked for
    (after the tilt limit) into out[2], out[3]. ``XP`` (2, 3) is the x/y observers' state."""
    kp = C[C_MIS_KP]
    kd = C[C_MIS_KD]
    eso = C[C_MIS_ESO] != 0.0
    if eso:
        eso_correct(XP, Gam, 0, x[L.X])
        eso_correct(XP, Gam, 1, x[L.Y])
        ax = kp * (xr - XP[0, 0]) + kd * (vxr - XP[0, 1]) - XP[0, 2]
        ay = kp * (yr - XP[1, 0]) + kd * (vyr - XP[1, 1]) - XP[1, 2]
    else:
        ax = kp * (xr - x[L.X]) + kd * (vxr - x[L.DX])
        ay = kp * (yr - x[L.Y]) + kd * (vyr - x[L.DY])
    c = math.cos(psi)
    s = math.sin(psi)
    gg = max(g, 1e-9)
    th = math.atan((ax * c + ay * s) / gg)
    ph = math.atan((ax * s - ay * c) / gg)
    tilt = math.sqrt(th * th + ph * ph)
    lim = C[C_MIS_TILT]
    if tilt > lim:
        th *= lim / tilt
        ph *= lim / tilt
    out[0] = ph
    out[1] = th
    # The acceleration these tilts give (for the observer's input).
    tb = gg * math.tan(th)
    pb = gg * math.tan(ph)
    out[2] = tb * c + pb * s
    out[3] = tb * s - pb * c
    if eso:
        eso_predict(XP, Phi, Gam, 0, out[2], x[L.X])
        eso_predict(XP, Phi, Gam, 1, out[3], x[L.Y])
