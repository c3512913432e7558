"""The plant against closed forms, an independent 2x2 solve and a tight solve_ivp reference."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from qmadrc import _layout as L
from qmadrc.disturbances import Disturbances, Drag, GroundEffect, Wind, min_skid_height
from qmadrc.errors import ParameterError
from qmadrc.params import Geometry, Vehicle
from qmadrc.plant import Plant, accelerations, pack, rhs

V = Vehicle()
NONE = Disturbances.none()


def state(**kw):
    x = np.zeros(12)
    for k, v in kw.items():
        x[L.STATE_NAMES.index(k)] = v
    return x


# --- parameters ---------------------------------------------------------------------------


def test_table1_defaults_and_derived_constants():
    v = Vehicle()
    assert (v.mass, v.Ixx, v.Iyy, v.Izz, v.arm_length, v.Jr, v.z_G) == (2, 0.018, 0.018, 0.035, 0.45, 6e-3, 0.08)
    a = v.a
    assert a[0] == pytest.approx((0.018 - 0.035) / 0.018)
    assert a[1] == pytest.approx(6e-3 / 0.018)
    assert a[4] == 0.0
    assert a[5] == pytest.approx(25.0)
    assert a[7] == pytest.approx(1 / 0.035)


def test_geometry_formulas_by_hand():
    g = Geometry(m_q=1.6, R_q=0.02, L_q=0.45, m_r=0.4, W_r=0.04, H_r=0.06, L_r=0.3, D_r=0.01, d1=0.25)
    # Eq. 5: zG = (1.6*0 + 0.4*0.25)/2.0
    assert g.z_G == pytest.approx(0.05)
    assert g.mass == pytest.approx(2.0)
    # Eq. 7: 1.6*(0.0001 + 0.016875 + 0.0002) = 0.02748; z: 1.6*(0.0001+0.016875+0.0001+0.016875)
    assert g.frame_inertia == pytest.approx((0.02748, 0.02748, 0.05432))
    # Eq. 8: 0.4*(0.0016/12 + 0.0036/12 + 0.0001), 0.4*(0.09/12 + 0.0036/12 + 0.0001), 0.4*(0.045+0.0008)
    assert g.arm_inertia == pytest.approx((2.1333333e-4, 3.16e-3, 1.832e-2))
    assert g.inertia == pytest.approx((0.02748 + 2.1333333e-4, 0.02748 + 3.16e-3, 0.05432 + 1.832e-2))
    v = Vehicle.from_geometry(g)
    assert (v.mass, v.z_G, v.Ixx) == pytest.approx((2.0, 0.05, g.inertia[0]))


@pytest.mark.parametrize("field,value", [("mass", -1.0), ("mass", float("nan")), ("Ixx", 0.0),
                                         ("arm_length", -0.1), ("omega_max", float("inf")), ("Jr", -1e-3)])
def test_bad_vehicle_parameters_name_the_field(field, value):
    with pytest.raises(ParameterError, match=field):
        Vehicle(**{field: value})


def test_bad_geometry_names_the_field():
    with pytest.raises(ParameterError, match="geometry.m_r"):
        Geometry(m_r=-0.1)


def test_singular_com_pair_is_refused():
    # 1 - m zG^2 = 0 at zG = 1/sqrt(2) for m = 2.
    with pytest.raises(ParameterError, match="z_G"):
        pack(Vehicle(z_G=1 / math.sqrt(2)), Disturbances())
    # Without the coupling the same vehicle is fine.
    pack(Vehicle(z_G=1 / math.sqrt(2)), Disturbances(com_coupling=False))


def test_skid_height_below_pole_is_refused():
    zstar = V.rotor_radius * math.sqrt(8.6) / 4
    assert zstar == pytest.approx(0.13967, abs=1e-5)
    with pytest.raises(ParameterError, match="skid_height"):
        pack(V, Disturbances(ground_effect=GroundEffect(skid_height=0.9 * zstar)))
    with pytest.raises(ParameterError, match="skid_height"):
        pack(V, Disturbances(ground_effect=GroundEffect(skid_height=zstar)))
    pack(V, Disturbances(ground_effect=GroundEffect(skid_height=min_skid_height(V.rotor_radius, 8.6) * 1.001)))


def test_bad_disturbance_vectors():
    with pytest.raises(ParameterError, match="drag_k"):
        Drag(k=[0.1, 0.2])
    with pytest.raises(ParameterError, match=r"wind_beta\[2\]"):
        Wind(beta=[1, 1, float("nan"), 1, 1, 1])


# --- ground effect -------------------------------------------------------------------------


def test_ground_effect_matches_eq3_and_holds_below_ground():
    h = 0.25
    p = Plant(V, Disturbances(ground_effect=GroundEffect(rho=8.6, skid_height=h)))
    for z in [0.0, 0.05, 0.3, 1.0, 4.0, 20.0]:
        zr = z + h
        assert p.ground_effect(z) == pytest.approx(1 / (1 - 8.6 * (0.1905 / (4 * zr)) ** 2), rel=1e-14)
    assert p.ground_effect(-0.1) == p.ground_effect(0.0)
    assert Plant(V, NONE).ground_effect(0.0) == 1.0
    # Monotone decreasing towards 1 with height.
    Gs = [p.ground_effect(z) for z in np.linspace(0, 5, 50)]
    assert all(a > b for a, b in zip(Gs, Gs[1:])) and Gs[-1] < 1.002


# --- mixing ---------------------------------------------------------------------------------


def test_mixing_round_trip_and_gyro_term():
    p = Plant()
    rng = np.random.default_rng(1)
    for _ in range(50):
        omega = rng.uniform(200, 650, 4)
        U, wr = p.inputs_from_speeds(omega)
        assert wr == pytest.approx(-omega[0] + omega[1] - omega[2] + omega[3])
        omega2, Ua, wr2 = p.mix(U)
        assert np.allclose(omega2, omega, rtol=1e-12)
        assert np.allclose(Ua, U, rtol=1e-12, atol=1e-12)
        assert wr2 == pytest.approx(wr, rel=1e-9, abs=1e-9)
    # Eq. 13 as a matrix against the kernel.
    kf, km = V.kf, V.km
    Mx = np.array([[kf] * 4, [0, -kf, 0, kf], [kf, 0, -kf, 0], [km, -km, km, -km]])
    omega = np.array([400.0, 420.0, 380.0, 450.0])
    assert np.allclose(p.inputs_from_speeds(omega)[0], Mx @ omega**2)


def test_mixing_clips_and_reports_applied_inputs():
    p = Plant()
    omega, Ua, _ = p.mix([1e4, 0, 0, 0])
    assert np.all(omega == V.omega_max)
    assert Ua[0] == pytest.approx(4 * V.kf * V.omega_max**2)
    omega, Ua, _ = p.mix([-5.0, 0, 0, 0])
    assert np.all(omega == 0) and np.all(Ua == 0)
    # A roll demand beyond what the rotors give at hover is clipped, and Ua says so.
    omega, Ua, _ = p.mix([19.62, 30.0, 0, 0])
    assert omega[1] == 0.0 and Ua[1] < 30.0
    assert np.all((omega >= 0) & (omega <= V.omega_max))


# --- closed forms ---------------------------------------------------------------------------


@pytest.mark.slow
def test_hover_stays_put_in_and_out_of_ground_effect():
    for z0, dist in [(2.0, NONE), (0.3, Disturbances(Drag(False), GroundEffect(True), Wind(False), False, True))]:
        p = Plant(V, dist)
        U1 = V.mass * V.g / p.ground_effect(z0)
        x0 = state(z=z0, x=1.0, y=-2.0, psi=0.3)
        out = p.simulate(x0, [[U1, 0, 0, 0]] * 1000, dt=0.01)
        assert np.max(np.abs(out - x0)) < 1e-10


def test_free_fall_is_exact():
    p = Plant(V, NONE)
    out = p.simulate(state(z=100.0, dz=1.0), [[0, 0, 0, 0]] * 300, dt=0.01)
    t = 3.0
    assert out[-1, L.Z] == pytest.approx(100 + t - V.g * t**2 / 2, abs=1e-10)
    assert out[-1, L.DZ] == pytest.approx(1 - V.g * t, abs=1e-10)


@pytest.mark.parametrize("name", ["dphi", "dtheta", "dpsi", "dz", "dx", "dy"])
def test_drag_decay_is_exponential(name):
    k = [0.1, 0.2, 0.3, 0.3729, 0.5, 0.6]
    p = Plant(V, Disturbances(Drag(True, k), GroundEffect(False), Wind(False), False, False))
    x0 = state(z=50.0, **{name: 2.0})
    out = p.simulate(x0, [[V.mass * V.g, 0, 0, 0]] * 400, dt=0.005)
    i = L.STATE_NAMES.index(name)
    ki = k[i // 2]
    t = np.arange(401) * 0.005
    assert np.allclose(out[:, i], 2.0 * np.exp(-ki * t), rtol=1e-9, atol=0)
    assert np.allclose(out[:, i - 1] - x0[i - 1], 2.0 / ki * (1 - np.exp(-ki * t)), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("channel", range(6))
def test_wind_acceleration_closed_form(channel):
    alpha = np.zeros(6)
    beta = np.zeros(6)
    alpha[channel], beta[channel] = 0.3, 0.8
    n, ph = 1.7, 0.4
    w = Wind(True, list(alpha), list(beta), n, ph)
    p = Plant(V, Disturbances(Drag(False), GroundEffect(False), w, False, False))
    out = p.simulate(state(z=50.0), [[V.mass * V.g, 0, 0, 0]] * 200, dt=0.01)
    t = np.arange(201) * 0.01
    a, b = 0.3, 0.8
    vel = a * t + b / n * (math.cos(ph) - np.cos(n * t + ph))
    pos = a * t**2 / 2 + b / n * t * math.cos(ph) - b / n**2 * (np.sin(n * t + ph) - math.sin(ph))
    i = 2 * channel
    base = 50.0 if i == L.Z else 0.0
    assert np.allclose(out[:, i + 1], vel, atol=1e-10)
    assert np.allclose(out[:, i] - base, pos, atol=1e-10)


def test_com_pairs_match_an_independent_linear_solve():
    """Eq. 6 as printed, solved by numpy, against the kernel's closed-form solve."""
    dist_on = Disturbances()
    dist_off = Disturbances(com_coupling=False)
    P_on, P_off = pack(V, dist_on), pack(V, dist_off)
    m, zG = V.mass, V.z_G
    rng = np.random.default_rng(7)
    for _ in range(200):
        x = rng.normal(0, 0.5, 12)
        x[L.Z] = abs(x[L.Z]) + 0.5
        u = np.array([rng.uniform(5, 40), *rng.normal(0, 0.5, 3), rng.normal(0, 50)])
        t = rng.uniform(0, 10)
        a_on, a_off = np.empty(6), np.empty(6)
        accelerations(t, x, u, P_on, a_on)
        accelerations(t, x, u, P_off, a_off)  # the uncoupled terms A_* of Eq. 11-12
        dphi, dth, dpsi, dX, dY = x[L.DPHI], x[L.DTHETA], x[L.DPSI], x[L.DX], x[L.DY]
        # phidd = A_phi + m zG (ydd + dx dpsi); ydd = A_y + zG (dth dpsi - phidd)
        M1 = np.array([[1.0, -m * zG], [zG, 1.0]])
        r1 = np.array([a_off[0] + m * zG * dX * dpsi, a_off[5] + zG * dth * dpsi])
        # thdd = A_th - m zG (xdd - dy dpsi); xdd = A_x + zG (dphi dpsi - thdd)
        M2 = np.array([[1.0, m * zG], [zG, 1.0]])
        r2 = np.array([a_off[1] + m * zG * dY * dpsi, a_off[4] + zG * dphi * dpsi])
        s1, s2 = np.linalg.solve(M1, r1), np.linalg.solve(M2, r2)
        assert np.allclose([a_on[0], a_on[5]], s1, rtol=1e-12, atol=1e-12)
        assert np.allclose([a_on[1], a_on[4]], s2, rtol=1e-12, atol=1e-12)
        assert a_on[2] == pytest.approx(a_off[2] + m * zG * dth * (dY + dphi), rel=1e-12, abs=1e-12)
        assert a_on[3] == pytest.approx(a_off[3] + zG * (dphi**2 - dth**2), rel=1e-12, abs=1e-12)


# --- ground contact -----------------------------------------------------------------------


def test_ground_contact_stops_the_fall_without_energy_gain():
    p = Plant(V, Disturbances(wind=Wind(False)))
    out = p.simulate(state(z=1.0), [[0, 0, 0, 0]] * 3000, dt=1e-3)
    assert out[:, L.Z].min() >= 0.0
    landed = np.argmax(out[:, L.Z] == 0.0)
    assert landed > 0
    assert np.all(out[landed:, L.Z] == 0.0) and np.all(out[landed:, L.DZ] == 0.0)
    # Below lift-off thrust it rests; above it, it lifts off.
    G0 = p.ground_effect(0.0)
    rest = p.simulate(state(), [[0.95 * V.mass * V.g / G0, 0, 0, 0]] * 1000, dt=1e-3)
    assert np.all(rest[:, L.Z] == 0.0)
    # Above it, it lifts off and rises towards the height where G(z) U1 = m g.
    lift = p.simulate(state(), [[1.05 * V.mass * V.g / G0, 0, 0, 0]] * 1000, dt=1e-3)
    assert lift[-1, L.Z] > 0.005


# --- the fast core against a tight solve_ivp reference ---------------------------------------


def _rk4_vs_dop853(h):
    """Max state error of the kernel's RK4 (step h) against DOP853 over a 10 s manoeuvre.

    In ground effect, with wind, drag, CoM coupling and the gyro term all on. Inputs are
    held for 50 ms segments (a slow attitude/altitude PD computed from the state, so the
    vehicle stays airborne and upright); within each segment both integrate the same ODE.
    """
    plant = Plant(V, Disturbances())
    P = plant.P
    seg = 0.05
    x_rk = state(z=0.6)
    x_ref = x_rk.copy()
    errs = []
    dx, acc = np.empty(12), np.empty(6)
    t = 0.0
    for k in range(int(10 / seg)):
        phi, dphi, th, dth, psi, dpsi, z, dz = x_rk[:8]
        G = plant.ground_effect(z)
        U1 = V.mass * (V.g + 4 * (0.6 + 0.2 * math.sin(0.5 * t) - z) - 4 * dz) / (G * math.cos(phi) * math.cos(th))
        U2 = (-4 * phi - 4 * dphi) / V.a[5]
        U3 = (-4 * (th - 0.05) - 4 * dth) / V.a[6]
        U4 = (-4 * (psi - 0.1) - 4 * dpsi) / V.a[7]
        _, Ua, wr = plant.mix([U1, U2, U3, U4])
        u = np.append(Ua, wr)
        x_rk = plant.simulate(x_rk, [u], dt=seg, substeps=int(round(seg / h)), t0=t)[-1]

        def f(tt, xx):
            rhs(tt, xx, u, P, dx, acc)
            return dx.copy()

        sol = solve_ivp(f, (t, t + seg), x_ref, method="DOP853", rtol=1e-10, atol=1e-12)
        x_ref = sol.y[:, -1]
        t += seg
        errs.append(np.max(np.abs(x_rk - x_ref)))
        assert x_rk[L.Z] > 0.05  # stayed airborne: contact is not part of this comparison
    assert abs(x_rk[L.PHI]) < 0.5 and abs(x_rk[L.THETA]) < 0.5
    return max(errs)


def test_rk4_against_solve_ivp_dop853_all_disturbances_on():
    e1 = _rk4_vs_dop853(1e-3)
    e2 = _rk4_vs_dop853(2e-3)
    print(f"max |RK4 - DOP853| over 10 s: {e1:.3e} at h = 1 ms, {e2:.3e} at 2 ms (ratio {e2 / e1:.1f})")
    # Measured 2.4e-8 at 1 ms; fourth order means halving h divides the error by about 16.
    assert e1 < 5e-8
    assert 12 < e2 / e1 < 24
