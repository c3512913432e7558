"""The position outer loop of a mission: world x, y errors to roll and pitch set-points.

Every control period, before the attitude controller of any kind runs, the desired horizontal
acceleration

    a = kp (p_ref - p) + kd (v_ref - v)                      (PD, the default), or
    a = kp (p_ref - p_hat) + kd (v_ref - v_hat) - f_hat      (an extended state observer per axis)

is limited to |a| <= g tan(max_tilt) and turned into tilt set-points through the measured yaw:
the thrust axis of Eq. 11, (c(phi) s(theta) c(psi) + s(phi) s(psi), c(phi) s(theta) s(psi) -
s(phi) c(psi), c(phi) c(theta)), is pointed along (a_x, a_y, g) exactly, which in the yaw frame
(forward f = a_x cos psi + a_y sin psi, left l = -a_x sin psi + a_y cos psi) gives

    theta_ref = atan2(f, g),  phi_ref = asin(-l / |(a_x, a_y, g)|).

The altitude loop holds the vertical part. The observer (with ``b = 1``:
its input is the acceleration asked for, after the tilt limit) takes the attitude loop's lag and
drag and wind as its total disturbance. Altitude and yaw references come from the mission.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..blocks import _layout as L
from .adrc import eso_correct, eso_predict
from ..errors import ParameterError
from .kinds.base import C_MIS_ESO, C_MIS_EVERY, C_MIS_GAM, C_MIS_KD, C_MIS_KP, C_MIS_PHI, C_MIS_TILT


def pack(mission, Tc: float, C) -> None:
    """The mission's outer-loop settings into the C block (qmadrc.controllers.base.C_MIS).

    Parameters
    ----------
    mission : qmadrc.missions.Mission
        Its ``position_controller``, ``position_kp`` (1/s^2), ``position_kd`` (1/s),
        ``max_tilt_deg`` (deg), ``position_eso_bandwidth`` (rad/s) and ``position_rate_hz`` are
        read.
    Tc : float
        The control period, s (the x/y observers are discretised at the position loop's period,
        ``Tc`` times ``MIS_EVERY``, ZOH).
    C : ndarray, shape (C_SIZE,)
        The controller vector; its ``MIS_*`` slots are written.

    Raises
    ------
    ParameterError
        If the x/y observer's bandwidth is out of range or its discretisation is not stable,
        naming ``mission.position_eso_bandwidth``, or if ``mission.position_rate_hz`` does not
        divide the control rate.
    """
    from .adrc import discretise, gains_from_bandwidth
    from .kinds.base import C_MIS_ON

    C[C_MIS_ON] = 1.0
    C[C_MIS_KP] = mission.position_kp
    C[C_MIS_KD] = mission.position_kd
    C[C_MIS_TILT] = math.radians(mission.max_tilt_deg)
    C[C_MIS_ESO] = 1.0 if mission.position_controller == "adrc" else 0.0
    every = periods(mission.position_rate_hz, Tc)
    C[C_MIS_EVERY] = float(every)
    p = gains_from_bandwidth(mission.position_eso_bandwidth, "mission.position_eso_bandwidth")
    Phi, Gam = discretise(p, Tc * every, "zoh", "mission.position_eso_bandwidth")
    C[C_MIS_PHI:C_MIS_PHI + 9] = Phi.ravel()
    C[C_MIS_GAM:C_MIS_GAM + 9] = Gam.ravel()


def periods(rate_hz: float, Tc: float) -> int:
    """Control periods between the position loop's updates for ``mission.position_rate_hz``.

    Parameters
    ----------
    rate_hz : float
        The position loop's rate, Hz (0: every control period).
    Tc : float
        The control period, s.

    Returns
    -------
    int

    Raises
    ------
    ParameterError
        Unless the rate divides the control rate 1 / Tc.
    """
    if rate_hz == 0.0:
        return 1
    n = 1.0 / (Tc * rate_hz)
    k = round(n)
    if k < 1 or abs(n - k) > 1e-9 * n:
        f = 1.0 / Tc
        raise ParameterError("mission.position_rate_hz", rate_hz,
                             f"0 (every control period) or a divisor of controller.rate_hz = {f:g} Hz "
                             f"({f:g}, {f / 2:g}, {f / 4:g}, {f / 5:g}, {f / 10:g}, ...)")
    return int(k)


@njit(cache=True, error_model="numpy")
def load_observer(C, Phi, Gam):
    """The x/y observer's matrices (2, 3, 3) from C (the same for both axes).

    Parameters
    ----------
    C : ndarray, shape (C_SIZE,)
        The controller vector (its ``MIS_PHI`` and ``MIS_GAM`` slots, row-major).
    Phi, Gam : ndarray, shape (2, 3, 3)
        The discrete observers of x and y (:func:`qmadrc.adrc.discretise`), written.
    """
    for a in range(2):
        for i in range(3):
            for j in range(3):
                Phi[a, i, j] = C[C_MIS_PHI + 3 * i + j]
                Gam[a, i, j] = C[C_MIS_GAM + 3 * i + j]


@njit(cache=True, error_model="numpy")
def command(C, XP, Phi, Gam, x, xr, vxr, yr, vyr, psi, g, out):
    """Roll and pitch set-points into out[0], out[1]; the horizontal acceleration asked for
    (after the tilt limit) into out[2], out[3]. ``XP`` (2, 3) is the x/y observers' state.

    Parameters
    ----------
    C : ndarray, shape (C_SIZE,)
        The controller vector (its ``MIS_*`` slots).
    XP : ndarray, shape (2, 3)
        The x and y observers' estimates (position m, velocity m/s, total disturbance m/s^2),
        corrected and predicted in place when ``MIS_ESO`` is on, else untouched.
    Phi, Gam : ndarray, shape (2, 3, 3)
        The x/y observers' discrete matrices (:func:`load_observer`).
    x : ndarray, shape (12,)
        The measurements in state order (the engine passes the sensor block's ``ym``, not the
        true state); ``x[X]``, ``x[DX]``, ``x[Y]``, ``x[DY]`` are read (m, m/s).
    xr, vxr : float
        The x reference, m, and its slope, m/s.
    yr, vyr : float
        The y reference, m, and its slope, m/s.
    psi : float
        The measured yaw, rad.
    g : float
        Gravity of the controller's model, m/s^2 (floored at 1e-9).
    out : ndarray, shape (4,)
        Written: roll and pitch set-points (rad), then the horizontal acceleration asked for,
        a_x and a_y (m/s^2).
    """
    kp = C[C_MIS_KP]
    kd = C[C_MIS_KD]
    eso = C[C_MIS_ESO] != 0.0
    if eso:
        ix, iy = np.int64(0), np.int64(1)  # not literals: the engine's own int64 copy is reused
        eso_correct(XP, Gam, ix, x[L.X])
        eso_correct(XP, Gam, iy, x[L.Y])
        ax = kp * (xr - XP[0, 0]) + kd * (vxr - XP[0, 1]) - XP[0, 2]
        ay = kp * (yr - XP[1, 0]) + kd * (vyr - XP[1, 1]) - XP[1, 2]
    else:
        ax = kp * (xr - x[L.X]) + kd * (vxr - x[L.DX])
        ay = kp * (yr - x[L.Y]) + kd * (vyr - x[L.DY])
    # The horizontal acceleration is limited to g tan(max_tilt), then the thrust axis is pointed
    # along (a_x, a_y, g) exactly: in the yaw frame it is (c(phi) s(theta), -s(phi), c(phi) c(theta)).
    gg = max(g, 1e-9)
    amax = gg * math.tan(C[C_MIS_TILT])
    a = math.sqrt(ax * ax + ay * ay)
    if a > amax:
        ax *= amax / a
        ay *= amax / a
    c = math.cos(psi)
    s = math.sin(psi)
    fwd = ax * c + ay * s
    left = -ax * s + ay * c
    n = math.sqrt(ax * ax + ay * ay + gg * gg)
    out[0] = math.asin(-left / n)
    out[1] = math.atan2(fwd, gg)
    out[2] = ax
    out[3] = ay
    if eso:
        ix, iy = np.int64(0), np.int64(1)
        eso_predict(XP, Phi, Gam, ix, ax, x[L.X])
        eso_predict(XP, Phi, Gam, iy, ay, x[L.Y])
