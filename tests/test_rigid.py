"""The rigid-body plant (qmadrc.rigid) against closed forms, conservation laws, an independent
solve_ivp right-hand side (rotation matrix, vector form) and, when installed, RotorPy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from qmadrc import _layout as L
from qmadrc import engine, rigid
from qmadrc.batch import simulate_batch
from qmadrc.disturbances import Disturbances, Drag, GroundEffect, Wind
from qmadrc.errors import ScenarioError
from qmadrc.params import Vehicle
from qmadrc.plant import Plant, pack
from qmadrc.scenario import Scenario


def packed(vehicle=None, disturbances=None, **plant):
    v = Vehicle() if vehicle is None else vehicle
    d = Disturbances.none() if disturbances is None else disturbances
    return rigid.apply(pack(v, d), "rigid_body", **plant)


def held(U, wr=0.0, n=1):
    return np.tile(np.append(np.asarray(U, float), wr), (n, 1))


def rot(S):
    """Body-to-world rotation of a rigid state (w, x, y, z quaternion), written out again."""
    w, a, b, c = S[6:10]
    return np.array([[1 - 2 * (b * b + c * c), 2 * (a * b - w * c), 2 * (a * c + w * b)],
                     [2 * (a * b + w * c), 1 - 2 * (a * a + c * c), 2 * (b * c - w * a)],
                     [2 * (a * c - w * b), 2 * (b * c + w * a), 1 - 2 * (a * a + b * b)]])


# --- conservation and closed forms -----------------------------------------------------------


@pytest.mark.parametrize("jr, wr", [(0.0, 0.0), (6e-3, 300.0)])
def test_torque_free_precession_conserves_world_angular_momentum_and_energy(jr, wr):
    """No force, no torque: L = R (J w + Jr Omega_r e3) is fixed in the world, and the kinetic
    energy 1/2 w.J w too (the rotor's momentum is body-fixed). A flipped sign in w x J w or in
    the gyroscopic torque breaks both."""
    v = Vehicle(Ixx=0.018, Iyy=0.025, Izz=0.035, Jr=jr, g=0.0)
    P = packed(v)
    J = np.diag([v.Ixx, v.Iyy, v.Izz])
    x0 = np.zeros(12)
    x0[L.DPHI], x0[L.DTHETA], x0[L.DPSI] = 1.0, 0.5, 3.0  # not about a principal axis
    _, S = rigid.simulate(P, x0, held([0, 0, 0, 0], wr, 4000), 1e-3, substeps=4)
    Lw = np.array([rot(s) @ (J @ s[10:13] + [0, 0, jr * wr]) for s in S])
    E = np.array([0.5 * s[10:13] @ J @ s[10:13] for s in S])
    # RK4's truncation error only (a flipped sign drifts by O(1)).
    assert np.max(np.abs(Lw - Lw[0])) < 1e-8 * np.linalg.norm(Lw[0])
    assert np.max(np.abs(E - E[0])) < 1e-8 * E[0]
    # It does precess: the body rates change by O(1).
    assert np.ptp(S[:, 10]) > 0.1


def test_free_fall_is_a_parabola():
    P = packed(Vehicle(z_G=0.08))
    x0 = np.zeros(12)
    x0[L.Z], x0[L.DZ], x0[L.DX], x0[L.DY] = 100.0, 2.0, 1.0, -0.5
    x, _ = rigid.simulate(P, x0, held([0, 0, 0, 0], 0.0, 2000), 1e-3)
    t = 2.0
    assert x[-1, L.Z] == pytest.approx(100.0 + 2.0 * t - 0.5 * 9.81 * t * t, abs=1e-9)
    assert x[-1, L.X] == pytest.approx(1.0 * t, abs=1e-12)
    assert x[-1, L.Y] == pytest.approx(-0.5 * t, abs=1e-12)
    assert np.max(np.abs(x[:, [L.PHI, L.THETA, L.PSI]])) == 0.0


def test_hover_holds_and_a_tilted_hover_accelerates_sideways_by_g_tan():
    v = Vehicle()
    P = packed(v)
    x0 = np.zeros(12)
    x0[L.Z] = 5.0
    x, _ = rigid.simulate(P, x0, held([v.mass * v.g, 0, 0, 0], 0.0, 1000), 1e-3)
    assert np.max(np.abs(x[-1] - x0)) < 1e-12
    # Rolled by phi with thrust m g / cos(phi): no vertical acceleration, ydd = -g tan(phi) (z up:
    # a positive roll tilts the thrust towards -y), and no angular acceleration whatever z_G is.
    phi = 0.1
    for zG in (0.0, 0.08):
        P = packed(Vehicle(z_G=zG), Disturbances.none())
        S = np.empty(13)
        x0[L.PHI] = phi
        rigid.from_euler(x0, S)
        D = rigid.derivative(P, 0.0, S, [v.mass * v.g / math.cos(phi), 0, 0, 0, 0])
        assert D[5] == pytest.approx(0.0, abs=1e-12)
        assert D[4] == pytest.approx(-v.g * math.tan(phi), rel=1e-12)
        assert np.max(np.abs(D[10:13])) < 1e-12


def test_com_coupling_sign_the_rigid_body_is_neutral_the_model_restoring_the_printed_destabilising():
    """docs/fidelity.md: thrust along body z through the CoM gives no tilt torque; Eq. 6 as
    implemented gives phi'' = -m z_G g phi, transcribed from the printed z-down form +m z_G g phi."""
    v = Vehicle()
    d = Disturbances(drag=Drag(False), ground_effect=GroundEffect(False), wind=Wind(False), com_coupling=True,
                     ground_contact=False)
    x = np.zeros(12)
    x[L.PHI] = 0.1
    x[L.THETA] = 0.1
    U = [v.mass * v.g, 0, 0, 0]
    model = Plant(v, d).derivative(0.0, x, U)
    printed = Plant(v, d)
    rigid.apply(printed.P, "paper", "printed")
    printed = printed.derivative(0.0, x, U)
    S = np.empty(13)
    rigid.from_euler(x, S)
    K = rigid.euler_rates(S, rigid.derivative(packed(v, d), 0.0, S, U + [0.0]))
    c = v.mass * v.z_G * v.g
    assert model[L.DPHI] < -0.9 * c * 0.1 and printed[L.DPHI] > 0.9 * c * 0.1
    assert model[L.DTHETA] < -0.9 * c * 0.1 and printed[L.DTHETA] > 0.9 * c * 0.1
    assert abs(K[L.DPHI]) < 1e-12 and abs(K[L.DTHETA]) < 1e-12


def test_the_printed_form_is_eq6_transcribed_from_z_down_axes():
    """com_form = "printed" against Eq. 6 rewritten by hand in our axes (y, z, theta, psi
    reversed) and solved with numpy.linalg.solve; the terms without z_G from tests/reference_model."""
    import dataclasses

    import reference_model as ref

    v = Vehicle()
    d = Disturbances(drag=Drag(True), ground_effect=GroundEffect(True), wind=Wind(True), com_coupling=True,
                     ground_contact=False)
    plant = Plant(v, d)
    rigid.apply(plant.P, "paper", "printed")
    d0 = dataclasses.replace(d, com_coupling=False)
    rng = np.random.default_rng(11)
    m, zG = v.mass, v.z_G
    c = m * zG
    for _ in range(50):
        x = rng.normal(size=12) * 0.5
        x[L.Z] = abs(x[L.Z]) + 0.5
        U = [20 + rng.normal(), rng.normal(), rng.normal(), 0.1 * rng.normal()]
        wr = 100 * rng.normal()
        t = rng.uniform(0, 10)
        A_phi, A_th, A_psi, A_z, A_x, A_y = ref.accelerations(v, d0, t, x, U, wr)
        dphi, dth, dpsi, dX, dY = x[L.DPHI], x[L.DTHETA], x[L.DPSI], x[L.DX], x[L.DY]
        # phidd = A_phi - c (ydd + dx dpsi);  ydd = A_y - zG (dth dpsi - phidd)
        phidd, ydd = np.linalg.solve([[1.0, c], [-zG, 1.0]], [A_phi - c * dX * dpsi, A_y - zG * dth * dpsi])
        # thdd = A_th + c (xdd - dy dpsi);  xdd = A_x - zG (dphi dpsi - thdd)
        thdd, xdd = np.linalg.solve([[1.0, -c], [-zG, 1.0]], [A_th - c * dY * dpsi, A_x - zG * dphi * dpsi])
        want = [phidd, thdd, A_psi + c * dth * (dphi - dY), A_z + zG * (dphi ** 2 - dth ** 2), xdd, ydd]
        got = plant.derivative(t, x, U, wr)[1::2]
        assert np.allclose(got, want, rtol=1e-12, atol=1e-12)


def test_drag_at_the_rotor_hub_above_the_com_rolls_the_thrust_against_the_motion():
    """Moving along +y, the drag force (-y) acts z_G above the CoM: a positive roll torque, which
    tilts the thrust towards -y. Its size is m z_G k v / Ixx."""
    v = Vehicle()
    d = Disturbances(drag=Drag(True), ground_effect=GroundEffect(False), wind=Wind(False), com_coupling=True,
                     ground_contact=False)
    P = packed(v, d, aero_at="hub")
    x = np.zeros(12)
    x[L.DY] = 1.0
    S = np.empty(13)
    rigid.from_euler(x, S)
    D = rigid.derivative(P, 0.0, S, [v.mass * v.g, 0, 0, 0, 0])
    k = d.drag.effective[5]
    assert D[10] == pytest.approx(v.mass * v.z_G * k * 1.0 / v.Ixx, rel=1e-12)
    # At the CoM (the default) the same drag does not torque the body.
    D = rigid.derivative(packed(v, d), 0.0, S, [v.mass * v.g, 0, 0, 0, 0])
    assert D[10] == 0.0


def test_small_motions_agree_with_the_paper_model():
    """Near hover (small angles and rates, no CoM offset) the Euler-form derivative of the rigid
    body equals Eq. 11's, gyroscopic and drag terms included, up to second-order terms: a sign
    that differs between the two plants shows as a first-order mismatch."""
    v = Vehicle()
    d = Disturbances(drag=Drag(True), ground_effect=GroundEffect(True), wind=Wind(True), com_coupling=False,
                     ground_contact=False)
    paper = Plant(v, d)
    P = packed(v, d)
    rng = np.random.default_rng(3)
    big = 0.0
    for _ in range(20):
        eps = 1e-4
        x = rng.normal(size=12) * eps
        x[L.Z] = 2.0 + x[L.Z]
        U = [v.mass * v.g + rng.normal(), 0.01 * rng.normal(), 0.01 * rng.normal(), 0.001 * rng.normal()]
        wr = 200.0 * rng.normal()
        S = np.empty(13)
        rigid.from_euler(x, S)
        K = rigid.euler_rates(S, rigid.derivative(P, 0.7, S, U + [wr]))
        ref = paper.derivative(0.7, x, U, wr)
        # The Euler-rate approximation is first order in the angles times the angular
        # accelerations, here O(1); the gyroscopic term is a2 Omega_r dtheta, about 7e-3.
        tol = 2 * eps * (1 + np.max(np.abs(ref[1:6:2])))
        assert np.max(np.abs(K - ref)) < tol, (K - ref)
        big = max(big, abs(v.Jr / v.Ixx * wr * x[L.DTHETA]) / tol)
    assert big > 10  # the gyroscopic terms were well above the tolerance somewhere


# --- an independent right-hand side, solve_ivp ---------------------------------------------------


def reference_rhs(v, d, U, wr):
    """Newton-Euler in vector form with a rotation matrix, from the docs (docs/fidelity.md):
    state (p_O, v_O, R (9, row major), w)."""
    m, g = v.mass, v.g
    J = np.diag([v.Ixx, v.Iyy, v.Izz])
    r = np.array([0.0, 0.0, v.z_G])
    kr = np.array(d.drag.effective[:3])
    kt = np.array([d.drag.effective[4], d.drag.effective[5], d.drag.effective[3]])  # x, y, z
    w_ = d.wind

    def wind(t):
        if not w_.enabled:
            return np.zeros(6)
        return np.array([w_.alpha[i] + w_.beta[i] * math.sin(w_.frequency * t + w_.phase[i]) for i in range(6)])

    def f(t, s):
        vO, R, w = s[3:6], s[6:15].reshape(3, 3), s[15:18]
        wd = wind(t)
        fa = np.array([wd[4], wd[5], wd[3]]) - kt * vO  # specific aerodynamic force, world, at O
        fb = R.T @ (m * fa)
        tau = (np.array([v.arm_length * U[1], v.arm_length * U[2], U[3]]) + J @ (wd[:3] - kr * w)
               + np.cross(r, fb))
        h = np.array([0.0, 0.0, v.Jr * wr])
        dw = np.linalg.solve(J, tau - np.cross(w, J @ w) - np.cross(w, h))
        a = (R @ np.array([0.0, 0.0, U[0] / m]) + np.array([0.0, 0.0, -g]) + fa
             + R @ (np.cross(dw, r) + np.cross(w, np.cross(w, r))))
        W = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        return np.concatenate([vO, a, (R @ W).ravel(), dw])

    return f


def test_rk4_against_an_independent_solve_ivp_reference():
    v = Vehicle(z_G=0.08, Iyy=0.022)
    d = Disturbances(drag=Drag(True), ground_effect=GroundEffect(False), wind=Wind(True), com_coupling=True,
                     ground_contact=False)
    P = packed(v, d, aero_at="hub")
    U = np.array([v.mass * v.g * 1.05, 0.05, -0.04, 0.01])
    wr = 150.0
    x0 = np.zeros(12)
    x0[L.Z] = 3.0
    x0[L.DPHI], x0[L.DTHETA], x0[L.DPSI] = 0.3, -0.2, 0.5
    x0[L.PHI], x0[L.THETA] = 0.2, -0.1
    T = 2.0
    x, S = rigid.simulate(P, x0, held(U, wr, 2000), 1e-3, substeps=4)
    s0 = np.concatenate([S[0, :6], rot(S[0]).ravel(), S[0, 10:13]])
    sol = solve_ivp(reference_rhs(v, d, U, wr), (0, T), s0, method="DOP853", rtol=1e-11, atol=1e-12)
    ref = sol.y[:, -1]
    assert np.max(np.abs(S[-1, :6] - ref[:6])) < 1e-7
    assert np.max(np.abs(rot(S[-1]) - ref[6:15].reshape(3, 3))) < 1e-8
    assert np.max(np.abs(S[-1, 10:13] - ref[15:18])) < 1e-7
    # The Euler angles written back are those of the same rotation (ZYX).
    Rr = ref[6:15].reshape(3, 3)
    assert x[-1, L.PHI] == pytest.approx(math.atan2(Rr[2, 1], Rr[2, 2]), abs=1e-8)
    assert x[-1, L.THETA] == pytest.approx(-math.asin(Rr[2, 0]), abs=1e-8)


def test_the_euler_form_derivative_is_the_rate_of_the_written_back_states():
    v = Vehicle(z_G=0.08)
    d = Disturbances(drag=Drag(True), ground_effect=GroundEffect(True), wind=Wind(True), com_coupling=True,
                     ground_contact=False)
    P = packed(v, d)
    x0 = np.array([0.3, 0.4, -0.2, -0.5, 0.7, 1.1, 2.0, 0.3, 0.0, 0.2, 0.0, -0.1])
    S = np.empty(13)
    rigid.from_euler(x0, S)
    u = np.array([21.0, 0.1, -0.2, 0.03, 120.0])
    K = rigid.euler_rates(S, rigid.derivative(P, 0.0, S, u))
    h = 1e-5
    xp = rigid.simulate(P, x0, u[None, :], h)[0][1]
    # Forward difference against the derivative, O(h) error.
    assert np.max(np.abs((xp - x0) / h - K)) < 1e-3 * (1 + np.max(np.abs(K)))
    # And the round trip Euler -> rigid -> Euler is exact.
    x = x0.copy()
    rigid.to_euler(S, x)
    assert np.max(np.abs(x - x0)) < 1e-13


# --- in the engine -----------------------------------------------------------------------------


def short(model="rigid_body", **extra):
    return Scenario().updated({"plant": {"model": model}, "simulation": {"duration": 1.0}, **extra})


def test_engine_rigid_run_writes_consistent_euler_states_and_the_batch_agrees():
    s = short()
    r = engine.run(s.compile(), s)
    assert r["z"][-1] > 0.3  # it takes off
    # The logged true disturbance is the Euler-form acceleration minus bhat u: finite and the
    # altitude's about -g at the end of the climb.
    assert np.all(np.isfinite(r["f_z_true"]))
    out = simulate_batch([s, short("paper")], log="full")
    assert np.array_equal(out.result(0).data, r.data)
    p = engine.run(short("paper").compile(), short("paper"))
    assert np.array_equal(out.result(1).data, p.data)
    assert not np.array_equal(p.data, r.data)


def test_rigid_with_a_moving_arm_and_payload_runs():
    from qmadrc.scenario import pick_and_place

    s = pick_and_place().updated({"plant": {"model": "rigid_body"}})
    r = engine.run(s.compile(), s)
    p = engine.run(pick_and_place().compile(), pick_and_place())
    # The same mission flown on both plants: close, not equal.
    assert np.max(np.abs(r["z"] - p["z"])) < 0.2
    assert np.max(np.abs(r["z"] - p["z"])) > 0.0


# The arm on this plant (a multibody: its momentum, free fall, closed forms, the one-link case
# against this plant without an arm) is tests/test_arm_dynamics.py.


def test_the_validity_guard_is_for_the_paper_plant_only():
    import warnings

    from qmadrc.errors import ScenarioWarning

    big = {"reference": {"roll_deg": 20.0}, "simulation": {"duration": 1.0}}
    with pytest.warns(ScenarioWarning, match="validity_angle_deg"):
        engine.run(Scenario().updated(big).compile(), Scenario().updated(big))
    s = Scenario().updated({**big, "plant": {"model": "rigid_body"}})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = engine.run(s.compile(), s)
    assert np.degrees(np.max(np.abs(r["phi"]))) > 15


def test_paper_corrected_constants_follow_from_the_stated_propeller_data():
    """docs/model.md section 7a: APC 15x8E static row at 6,000 rpm, 23.16 N and 293.9 W."""
    from qmadrc.scenario import PRESETS

    v = PRESETS["paper-corrected"]().vehicle
    w = 6000 * 2 * math.pi / 60
    assert v.Jr == 6e-5 and v.rotor_radius == 0.1905
    assert v.kf * w * w == pytest.approx(23.16, rel=2e-4)
    assert v.km * w ** 3 == pytest.approx(293.9, rel=2e-4)
    assert 4 * v.kf * v.omega_max ** 2 == pytest.approx(2.5 * v.mass * v.g, rel=1e-3)


def test_plant_table_round_trips_and_refuses_with_the_key():
    s = Scenario().updated({"plant": {"model": "rigid_body", "com_form": "printed", "aero_at": "hub"}})
    assert Scenario.from_toml(s.to_toml()) == s
    assert s.plant.model == "rigid_body"
    with pytest.raises(ScenarioError, match=r"plant\.model.*\['paper', 'rigid_body'\]"):
        Scenario().updated({"plant": {"model": "rigid"}})
    with pytest.raises(ScenarioError, match=r"plant\.com_form.*\['model', 'printed'\]"):
        Scenario().updated({"plant": {"com_form": 1}})
    with pytest.raises(ScenarioError, match=r"plant\.wrong"):
        Scenario().updated({"plant": {"wrong": 1}})


# --- RotorPy -----------------------------------------------------------------------------------


@pytest.mark.slow
def test_against_rotorpy_rigid_body_aerodynamics_off():
    """RotorPy's multirotor (aero off, no rotor inertia) driven by the rotor speeds that the
    inverse of Eq. 13 gives for a manoeuvre: the same trajectory (Jr = 0, z_G = 0)."""
    from qmadrc.validation import against_rotorpy

    try:
        r = against_rotorpy(750)
    except ImportError as e:
        pytest.skip(f"RotorPy is not installed (pip install 'qmadrc[validation]'): {e}")
    assert r["peak_body_rate_rad_s"] > 0.5  # it did manoeuvre
    assert r["max_position_error_m"] < 1e-5 and r["max_quaternion_error"] < 1e-6, r

