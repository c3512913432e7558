"""The rigid plant's arm as a multibody in motion (plant.model = "rigid_body") against physics that
shares no code with it: conservation of the system's linear and angular momentum (the logged
``com_*`` and ``H_*`` columns), free fall of the system's CoM through a grasp, the closed form of a
torque-free roll while a prismatic arm extends, the statics of a hover with an arm held out
sideways, and the rigid plant without an arm where that one was already right.

Every run here is the classical RK4 of the engine at h = 1 ms (controller.rate_hz = 1000,
simulation.substeps = 1). The conserved quantities then hold to 5e-14..4e-13 m (CoM) and
2e-13..3e-12 (H, relative) over 5 s; what remains is RK4's truncation error, O(h^4): on the two
revolute links H drifts by 1.7e-9 at 200 Hz, 2.7e-8 at 100 Hz, 4.4e-7 at 50 Hz.
"""

from __future__ import annotations

import numpy as np
import pytest

from qmadrc import engine, rigid
from qmadrc.params import Geometry
from qmadrc.scenario import paper

# Nothing but the arm acts on a free vehicle: no thrust, no aerodynamics, no ground. The CoM
# coupling stays on (on the rigid plant with an arm the CoM follows from the links anyway).
QUIET = {"drag": False, "ground_effect": False, "wind": False, "com_coupling": True, "ground_contact": False}
STEP = {"controller": {"kind": "off", "open_loop_U": [0.0, 0.0, 0.0, 0.0], "rate_hz": 1000.0},
        "simulation": {"duration": 5.0, "substeps": 1, "max_angle_deg": 180.0}}
# The vehicle tumbles at about 2 rad/s (body rates 2, 0.3, 0.5 rad/s at level attitude).
TUMBLING = {"z": 10.0, "dphi": 2.0, "dtheta": 0.3, "dpsi": 0.5}

# Links with tilted axes, offsets from their parents and products of inertia.
REV1 = {"joint": "revolute", "axis": [0.3, 1.0, 0.2], "origin": [0.05, 0.02, -0.06], "mass": 0.25,
        "com": [0.12, 0.01, -0.02], "inertia": [2e-4, 8e-4, 9e-4, 1e-5, -2e-5, 3e-5],
        "profile": [[0.3, 0.0], [2.0, 60.0], [3.5, -30.0], [4.5, 10.0]]}
REV2 = {"joint": "revolute", "axis": [1.0, 0.2, -0.3], "origin": [0.25, 0.0, 0.01], "mass": 0.15,
        "com": [0.1, 0.0, 0.01], "inertia": [1e-4, 4e-4, 4.5e-4, -1e-5, 2e-5, 1e-5],
        "profile": [[0.0, 0.0], [1.5, -45.0], [3.0, 30.0], [4.8, 0.0]]}
PRI1 = {"joint": "prismatic", "axis": [0.1, 0.0, -1.0], "origin": [0.02, -0.01, -0.05], "mass": 0.2,
        "com": [0.0, 0.0, -0.05], "inertia": [3e-4, 3e-4, 2e-5, 1e-6, 0.0, -2e-6],
        "profile": [[0.2, 0.0], [1.7, 0.3], [3.2, 0.1], [4.6, 0.25]]}
PRI4 = {"joint": "prismatic", "axis": [0.0, 1.0, 0.2], "origin": [0.15, 0.0, 0.0], "mass": 0.08,
        "com": [0.02, 0.0, 0.0], "inertia": [5e-5, 2e-5, 5e-5, 0.0, 1e-6, 0.0],
        "profile": [[0.0, 0.0], [2.5, 0.12], [4.0, -0.05]]}

ARMS = {
    # (a) today's [arm]: one prismatic link along -z body, a payload at its tip from t = 0.
    "prismatic [arm]": {"arm": {"extension": [[0.5, 0.3], [2.0, 0.7], [3.0, 0.7], [4.5, 0.2]],
                                "shape": "minimum_jerk"}},
    # (b) two revolute links.
    "2 revolute links": {"arm": {"shape": "minimum_jerk", "link": [REV1, {**REV2, "tip": [0.2, 0.01, 0.0]}]}},
    # (c) four links, prismatic and revolute.
    "4 mixed links": {"arm": {"shape": "minimum_jerk",
                              "link": [PRI1, REV1, REV2, {**PRI4, "tip": [0.05, 0.0, -0.02]}]}},
}


def run(s):
    return engine.run(s.compile(), s)


def free(arm, g=0.0, grasp=0.0, initial=TUMBLING):
    return paper().updated({"plant": {"model": "rigid_body"}, "vehicle": {"g": g, "Jr": 0.0},
                            "disturbances": QUIET, "initial": initial, **STEP, **arm,
                            "payload": [{"mass": 0.2, "grasp_time": grasp}]})


def columns(r, *names):
    return np.column_stack([r[c] for c in names])


def off_polynomial(t, y, deg):
    """The largest distance of each column of y from its least-squares polynomial in t."""
    tc = t - t.mean()
    V = np.vander(tc, deg + 1)
    coef, *_ = np.linalg.lstsq(V, y, rcond=None)
    return np.max(np.abs(y - V @ coef))


def mj(t, knots):
    """Minimum-jerk interpolation of [t, q] knots, plain Python (held outside them)."""
    if t <= knots[0][0]:
        return knots[0][1]
    for (t0, q0), (t1, q1) in zip(knots, knots[1:]):
        if t0 <= t < t1:
            s = (t - t0) / (t1 - t0)
            return q0 + (q1 - q0) * (10 * s**3 - 15 * s**4 + 6 * s**5)
    return knots[-1][1]


def parallel_axis(m, r):
    r = np.asarray(r, float)
    return m * (r @ r * np.eye(3) - np.outer(r, r))


# --- conservation ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(ARMS))
def test_a_free_tumbling_vehicle_moving_its_arm_keeps_its_momentum(name):
    """Thrust off, g = 0: the system's CoM moves uniformly and its angular momentum about the CoM
    is fixed in the world, to 1e-9 (m; relative) over 5 s at h = 1 ms, while the arm's motion moves
    the CoM in the body by tens of cm and the body rates by O(1). The hub's Coriolis term
    2 w x c', the rate of inertia or the chain's relative momentum dropped breaks both."""
    r = run(free(ARMS[name]))
    t = r.t
    com = columns(r, "com_x", "com_y", "com_z")
    H = columns(r, "H_x", "H_y", "H_z")
    assert off_polynomial(t, com, 1) < 1e-9
    assert np.max(np.abs(H - H[0])) < 1e-9 * np.linalg.norm(H[0])
    # Not a trivial motion: the CoM moves in the body, the body's rates change, the CoM drifts.
    hub = columns(r, "x", "y", "z")
    assert np.max(np.ptp(com - hub, axis=0)) > 0.1
    assert np.ptp(r["dphi"]) > 0.5 and np.ptp(r["dtheta"]) > 0.5
    assert np.linalg.norm(com[-1] - com[0]) > 0.1


def test_what_the_momentum_drifts_by_is_rk4s_truncation_error():
    """Halving the step divides the drift of H by 2^4 = 16: the residual is the integrator's, not
    a missing term (which would drift by the same O(1) at every step)."""
    drift = []
    for rate in (100.0, 50.0):
        r = run(free(ARMS["2 revolute links"]).updated({"controller": {"rate_hz": rate}}))
        H = columns(r, "H_x", "H_y", "H_z")
        drift.append(np.max(np.abs(H - H[0])) / np.linalg.norm(H[0]))
    assert 12.0 < drift[1] / drift[0] < 20.0


@pytest.mark.parametrize("name", list(ARMS))
def test_free_fall_the_cms_acceleration_is_minus_g_before_and_after_a_grasp(name):
    """With g on and the payload grasped at 2 s, mid-motion of a tumbling vehicle: on each side of
    the grasp the CoM's path is a parabola with acceleration (0, 0, -g) to 1e-9 m and the angular
    momentum about it is fixed (uniform gravity acts at G, no torque about it). The grasp itself
    moves G (a mass joins at the tip) and changes H (it brings the tip's momentum)."""
    g, tg = 9.81, 2.0
    r = run(free(ARMS[name], g=g, grasp=tg))
    t = r.t
    com = columns(r, "com_x", "com_y", "com_z")
    H = columns(r, "H_x", "H_y", "H_z")
    com[:, 2] += 0.5 * g * t * t
    assert r["payload"][t < tg].max() == 0.0 and r["payload"][t >= tg].min() == 0.2
    for seg in (t < tg, t >= tg):
        assert off_polynomial(t[seg], com[seg], 1) < 1e-9
        Hs = H[seg]
        assert np.max(np.abs(Hs - Hs[0])) < 1e-9 * np.linalg.norm(Hs[0])
    # The grasp does move the CoM in the body.
    before, after = np.flatnonzero(t < tg)[-1], np.flatnonzero(t >= tg)[0]
    jump = np.linalg.norm((com[after] - columns(r, "x", "y", "z")[after])
                          - (com[before] - columns(r, "x", "y", "z")[before]))
    assert jump > 0.01


# --- closed forms ---------------------------------------------------------------------------


def test_torque_free_roll_while_the_prismatic_arm_extends_keeps_JG_p():
    """Rolling at p0 about body x, the arm (on the central axis: D_r = 0) going 0.2 -> 0.7 -> 0.35 m
    with a payload: the chain moves along body z alone, so x stays a principal axis about G, the
    chain has no relative momentum about it, and p(t) = J_G(0) p0 / J_G(t), with J_G the roll
    inertia about the moving system CoM, here from the masses and positions by the parallel-axis
    theorem (frame + arm point mass + payload; arm.inertia = "printed": vehicle.Ixx is the frame's
    own about its CoM)."""
    geo = Geometry()
    assert geo.D_r == 0.0
    knots = [[0.5, 0.2], [2.5, 0.7], [3.5, 0.7], [4.5, 0.35]]
    p0, mp = 2.0, 0.3
    s = paper().updated({"plant": {"model": "rigid_body"}, "vehicle": {"g": 0.0, "Jr": 0.0}, "disturbances": QUIET,
                         "initial": {"z": 10.0, "dphi": p0}, **STEP,
                         "arm": {"extension": knots, "shape": "minimum_jerk"},
                         "payload": [{"mass": mp, "grasp_time": 0.0}]})
    r = run(s)
    v = s.vehicle
    # The frame: the stated vehicle (arm at the geometry's d1) without the arm's point mass.
    mr, M = geo.m_r, v.mass
    mb = M - mr
    zb = (-M * v.z_G + mr * geo.d1) / mb

    def JG(t):
        d = mj(t, knots)
        m = np.array([mb, mr, mp])
        z = np.array([zb, -d, -(d + 0.5 * geo.L_r)])
        zG = m @ z / m.sum()
        return v.Ixx + m @ (z - zG) ** 2

    J = np.array([JG(t) for t in r.t])
    assert J.max() / J.min() > 2.5
    assert np.max(np.abs(r["Ixx"] - J) / J) < 1e-12  # the logged Ixx is J_G's xx entry
    assert np.max(np.abs(r["dphi"] - J[0] * p0 / J)) < 1e-9 * p0
    assert np.max(np.abs(columns(r, "theta", "psi", "dtheta", "dpsi"))) < 1e-12


def test_hover_with_an_arm_held_out_sideways_needs_the_static_roll_torque():
    """One revolute link about body x held at 90 deg puts its CoM y_c = 0.25 m to the side of the
    thrust line (and x_c = 0.03 m forward). Statics about the hub: the rotors must give the roll
    torque m_l g y_c and the pitch torque -m_l g x_c, i.e. U2 = m_l g y_c / arm_length and
    U3 = -m_l g x_c / arm_length, with thrust the total weight; then the vehicle hangs still.
    Without them, J_G w' = (-m_l g y_c, m_l g x_c, 0) with J_G the composite inertia about G
    computed here from the frame's and the link's inertias by the parallel-axis theorem."""
    ml, xc, lc, oz = 0.3, 0.03, 0.25, -0.05
    Il = np.diag([4e-3, 3.5e-3, 6e-4])
    link = {"joint": "revolute", "axis": [1.0, 0.0, 0.0], "origin": [xc, 0.0, oz], "mass": ml,
            "com": [0.0, 0.0, -lc], "inertia": list(np.diag(Il)), "profile": [[0.0, 90.0]]}
    s = paper().updated({"plant": {"model": "rigid_body"}, "disturbances": QUIET, "initial": {"z": 5.0},
                         "controller": {"kind": "off", "open_loop_U": [0.0, 0.0, 0.0, 0.0]},
                         "arm": {"shape": "minimum_jerk", "link": [link]}})
    v = s.vehicle
    P = s.compile().P
    S = np.zeros(13)
    S[2], S[6] = 5.0, 1.0
    W = (v.mass + ml) * v.g
    U2 = ml * v.g * lc / v.arm_length
    U3 = -ml * v.g * xc / v.arm_length
    D = rigid.derivative(P, 1.0, S, [W, U2, U3, 0.0, 0.0])
    assert np.max(np.abs(D[3:6])) < 1e-12 and np.max(np.abs(D[10:13])) < 1e-12
    # Without the torques: the angular acceleration from the composite inertia about G.
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # Rot(x, 90 deg)
    rl = np.array([xc, 0.0, oz]) + Rx @ np.array([0.0, 0.0, -lc])
    assert rl[1] == pytest.approx(lc)
    rf = np.array([0.0, 0.0, -v.z_G])
    G = (v.mass * rf + ml * rl) / (v.mass + ml)
    JG = (np.diag([v.Ixx, v.Iyy, v.Izz]) + parallel_axis(v.mass, rf - G) + Rx @ Il @ Rx.T
          + parallel_axis(ml, rl - G))
    want = np.linalg.solve(JG, [-ml * v.g * lc, ml * v.g * xc, 0.0])
    D = rigid.derivative(P, 1.0, S, [W, 0.0, 0.0, 0.0, 0.0])
    assert np.max(np.abs(D[10:13] - want)) < 1e-12 * np.linalg.norm(want)
    assert abs(want[0]) > 1.0 and abs(want[2]) > 0.01  # it rolls, and yaws by J_G's products


# --- today's rigid plant where it was right ---------------------------------------------------


def test_the_one_link_arm_held_still_is_the_rigid_plant_without_an_arm_to_round_off():
    """arm.inertia = "parallel_axis": the stated inertias are the whole vehicle's about its CoM with
    the arm at the geometry's d1. Held there with no payload, the chain (frame + arm link) is that
    vehicle: the paper's closed loop in its wind flies the same to round-off (7.5e-14 measured)."""
    s0 = paper().updated({"plant": {"model": "rigid_body"}, "vehicle": {"Ixx": 0.1, "Iyy": 0.1, "Izz": 0.15},
                          "simulation": {"duration": 5.0}})
    r0 = run(s0)
    r1 = run(s0.updated({"arm": {"inertia": "parallel_axis"}}))
    n = len(r0.columns)
    assert r1.columns[:n] == r0.columns
    states = ("phi", "dphi", "theta", "dtheta", "psi", "dpsi", "z", "dz", "x", "dx", "y", "dy")
    assert max(np.max(np.abs(r1[c] - r0[c])) for c in states) < 1e-11
    assert np.max(np.abs(r1["U1"] - r0["U1"])) < 1e-9
    assert np.ptp(r0["phi"]) > 0.05  # the wind does move it
    for c, want in (("mass", 2.0), ("Ixx", 0.1), ("Iyy", 0.1), ("Izz", 0.15), ("z_G", 0.08)):
        assert np.max(np.abs(r1[c] - want)) < 1e-14
