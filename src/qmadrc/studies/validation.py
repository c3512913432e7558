"""Cross-checks against peers (the ``validation`` extra): the rigid-body plant against RotorPy.

:func:`against_rotorpy` drives RotorPy's ``Multirotor`` (aerodynamics off, rotors placed as
Eq. 13 numbers them, no rotor inertia, the CoM at the hub) with the rotor speeds that the
inverse of Eq. 13 gives for a manoeuvre, and the rigid-body plant (:mod:`qmadrc.rigid`) with the
inputs those speeds produce; it returns the largest differences. Used by tests/test_rigid.py and
benchmarks/fidelity.py.
"""

from __future__ import annotations

import numpy as np

from ..blocks import _layout as L
from ..model import rigid
from ..model.disturbances import Disturbances
from ..config.params import Vehicle
from ..model.plant import Plant, pack


def against_rotorpy(n: int = 1500, dt: float = 2e-3) -> dict:
    """``n`` steps of ``dt`` of a manoeuvre (thrust 10 % around hover, roll, pitch and yaw
    torques) on both; raises ImportError when RotorPy is not installed.

    Parameters
    ----------
    n : int, default 1500
        Number of control periods.
    dt : float, default 2e-3
        Control period, s (the inputs are held over it; the rigid-body plant takes 4 RK4
        substeps, RotorPy integrates with DOP853 at rtol 1e-10).

    Returns
    -------
    dict
        ``duration_s`` (s), ``max_position_error_m`` (m), ``max_quaternion_error`` (unitless, the
        smaller of q and -q), ``max_body_rate_error_rad_s`` (rad/s), and for scale the manoeuvre's
        ``travel_m`` (m) and ``peak_body_rate_rad_s`` (rad/s).
    """
    from rotorpy.vehicles.multirotor import Multirotor

    v = Vehicle(Jr=0.0, z_G=0.0, Iyy=0.02)
    P = rigid.apply(pack(v, Disturbances.none()), "rigid_body")
    plant = Plant(v, Disturbances.none())
    l = v.arm_length
    # Eq. 13's geometry: tau_x = l kf (W4 - W2), tau_y = l kf (W1 - W3), tau_z = km (W1 - W2 + W3 - W4).
    params = {"mass": v.mass, "Ixx": v.Ixx, "Iyy": v.Iyy, "Izz": v.Izz, "Ixy": 0.0, "Ixz": 0.0, "Iyz": 0.0,
              "num_rotors": 4, "rotor_radius": v.rotor_radius,
              "rotor_pos": {"r1": np.array([-l, 0, 0]), "r2": np.array([0, -l, 0]), "r3": np.array([l, 0, 0]),
                            "r4": np.array([0, l, 0])},
              "rotor_directions": np.array([1, -1, 1, -1]), "rI": np.zeros(3), "c_Dx": 0.0, "c_Dy": 0.0,
              "c_Dz": 0.0, "k_eta": v.kf, "k_m": v.km, "k_d": 0.0, "k_z": 0.0, "k_h": 0.0, "k_flap": 0.0,
              "tau_m": 0.005, "rotor_speed_min": 0.0, "rotor_speed_max": v.omega_max, "motor_noise_std": 0.0,
              "k_w": 1, "k_v": 10, "kp_att": 544, "kd_att": 46.64}
    t = np.arange(n) * dt
    U = np.stack([v.mass * v.g * (1 + 0.1 * np.sin(2 * t)), 0.3 * np.sin(3 * t), 0.2 * np.cos(2.5 * t),
                  0.05 * np.sin(1.5 * t)], axis=1)
    speeds = np.array([plant.mix(u)[0] for u in U])
    Ua = np.array([np.append(*plant.inputs_from_speeds(w)) for w in speeds])
    Ua[:, 4] = 0.0
    x0 = np.zeros(12)
    x0[L.Z] = 100.0  # far from the ground (RotorPy's is off, ours on)
    _, S = rigid.simulate(P, x0, Ua, dt, substeps=4)
    quad = Multirotor(params, aero=False, integrator_kwargs={"method": "DOP853", "rtol": 1e-10, "atol": 1e-12})
    st = {"x": np.array([0.0, 0.0, 100.0]), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]), "w": np.zeros(3),
          "wind": np.zeros(3), "rotor_speeds": speeds[0].copy()}
    ep = eq = ew = 0.0
    for k in range(n):
        st["rotor_speeds"] = speeds[k].copy()  # no motor lag: the speeds are held exactly
        st = quad.step(st, {"cmd_motor_speeds": speeds[k]}, dt)
        q = np.array([st["q"][3], *st["q"][:3]])  # RotorPy's (x, y, z, w) as (w, x, y, z)
        ep = max(ep, float(np.max(np.abs(st["x"] - S[k + 1, :3]))))
        eq = max(eq, float(min(np.max(np.abs(q - S[k + 1, 6:10])), np.max(np.abs(q + S[k + 1, 6:10])))))
        ew = max(ew, float(np.max(np.abs(st["w"] - S[k + 1, 10:13]))))
    return {"duration_s": n * dt, "max_position_error_m": ep, "max_quaternion_error": eq,
            "max_body_rate_error_rad_s": ew, "travel_m": float(np.max(np.abs(S[:, :3] - S[0, :3]))),
            "peak_body_rate_rad_s": float(np.max(np.abs(S[:, 10:13])))}
