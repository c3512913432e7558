"""Tests that can catch physics and definition mistakes: closed forms, invariants, an independent reference.

- The compiled right-hand side against an independent plain-Python implementation of
  docs/model.md (``reference_model.py``), at random states, inputs and times, for every on/off
  combination of drag, ground effect, wind, CoM coupling and ground contact.
- Directions that a sign slip would reverse: the horizontal thrust projection at psi = 0 and
  psi = 90 deg, the Euler and gyroscopic terms.
- The channel metrics (``qmadrc.metrics.channel_metrics``) on synthetic results with known answers.
"""

import itertools
import math

import numpy as np
import pytest
from scipy import optimize

import reference_model as ref
from qmadrc import _layout as L
from qmadrc.disturbances import Disturbances, Drag, GroundEffect, Wind
from qmadrc.engine import COLUMNS
from qmadrc.metrics import channel_metrics
from qmadrc.params import Vehicle
from qmadrc.plant import Plant
from qmadrc.result import Result

SWITCHES = ("drag", "ground_effect", "wind", "com_coupling", "ground_contact")
COMBOS = list(itertools.product([False, True], repeat=len(SWITCHES)))


def _random_vehicle(rng):
    """Unequal Ixx and Iyy (so a5 != 0), a CoM shift of either sign, a non-zero rotor inertia."""
    m = rng.uniform(1.2, 3.0)
    return Vehicle(mass=m, g=rng.uniform(9.7, 9.9), Ixx=rng.uniform(0.01, 0.03), Iyy=rng.uniform(0.01, 0.03),
                   Izz=rng.uniform(0.02, 0.05), arm_length=rng.uniform(0.2, 0.5),
                   rotor_radius=rng.uniform(0.1, 0.2), Jr=rng.uniform(1e-3, 1e-2),
                   z_G=rng.choice([-1.0, 1.0]) * rng.uniform(0.03, 0.12))


def _random_disturbances(rng, vehicle, switches):
    on = dict(zip(SWITCHES, switches))
    rho = rng.uniform(2.0, 12.0)
    pole = vehicle.rotor_radius * math.sqrt(rho) / 4.0  # section 4: z* = r sqrt(rho) / 4
    skid = pole / math.sqrt(1.0 - 1.0 / 10.0) * rng.uniform(1.05, 2.0)  # keep G on the ground <= 10
    return Disturbances(
        drag=Drag(on["drag"], tuple(rng.uniform(0.05, 1.0, 6))),
        ground_effect=GroundEffect(on["ground_effect"], rho, skid),
        wind=Wind(on["wind"], tuple(rng.normal(0.0, 0.5, 6)), tuple(rng.uniform(0.2, 1.5, 6)),
                  rng.uniform(0.3, 3.0), tuple(rng.uniform(-math.pi, math.pi, 6))),
        com_coupling=on["com_coupling"], ground_contact=on["ground_contact"])


def _random_point(rng, i):
    """State, inputs, Omega_r, t; every fourth point on the ground, every fourth slightly below."""
    x = np.empty(12)
    x[L.PHI], x[L.THETA] = rng.uniform(-1.0, 1.0, 2)
    x[L.PSI] = rng.uniform(-math.pi, math.pi)
    x[[L.DPHI, L.DTHETA, L.DPSI]] = rng.normal(0.0, 2.0, 3)
    x[[L.DZ, L.DX, L.DY]] = rng.normal(0.0, 3.0, 3)
    x[[L.X, L.Y]] = rng.normal(0.0, 10.0, 2)
    x[L.Z] = (rng.uniform(0.0, 5.0), 0.0, -rng.uniform(0.0, 0.01), rng.uniform(0.0, 0.5))[i % 4]
    U = np.array([rng.uniform(0.0, 50.0), *rng.normal(0.0, 0.5, 2), rng.normal(0.0, 0.05)])
    return x, U, rng.normal(0.0, 200.0), rng.uniform(0.0, 20.0)


@pytest.mark.parametrize("switches", COMBOS, ids=["-".join(s[:4] if on else "." for s, on in zip(SWITCHES, c))
                                                  for c in COMBOS])
def test_rhs_matches_the_independent_reference(switches):
    """Plant.derivative against reference_model at 24 random points per vehicle, 2 vehicles per
    combination (Table 1 and a random one with a5 != 0): 1536 points in all.

    Any sign slip in a term that the combination switches on changes an acceleration by O(1),
    while the two implementations agree to rounding (< 1e-12 of the sum of |terms|).
    """
    rng = np.random.default_rng(1000 + COMBOS.index(switches))
    clamped = free = 0
    for vehicle in (Vehicle(), _random_vehicle(rng)):
        dist = _random_disturbances(rng, vehicle, switches)
        plant = Plant(vehicle, dist)
        for i in range(24):
            x, U, wr, t = _random_point(rng, i)
            got = plant.derivative(t, x, U, wr)
            want, scale = ref.accelerations(vehicle, dist, t, x, U, wr, with_scale=True)
            assert np.array_equal(got[0::2], x[1::2])
            err = np.abs(got[1::2] - np.array(want))
            assert np.all(err <= 1e-12 * (1.0 + scale)), (switches, i, x, U, wr, t, got[1::2], want)
            if x[L.Z] <= 0.0:
                if dist.ground_contact and want[3] == 0.0:
                    clamped += 1
                else:
                    free += 1
    # The contact rule was exercised both ways where it applies.
    if dict(zip(SWITCHES, switches))["ground_contact"]:
        assert clamped >= 3 and free >= 3, (clamped, free)


def test_reference_model_is_not_vacuous():
    """The oracle itself: each disturbance, when switched on, changes its channel."""
    rng = np.random.default_rng(5)
    v = _random_vehicle(rng)
    x, U, wr, t = _random_point(rng, 3)
    base = ref.accelerations(v, _random_disturbances(np.random.default_rng(1), v, (False,) * 5), t, x, U, wr)
    for j, name in enumerate(SWITCHES[:4]):
        sw = [False] * 5
        sw[j] = True
        other = ref.accelerations(v, _random_disturbances(np.random.default_rng(1), v, tuple(sw)), t, x, U, wr)
        assert np.max(np.abs(np.subtract(other, base))) > 1e-3, name


# --- directions a sign slip would reverse ------------------------------------------------


def _acc(plant, **kw):
    x = np.zeros(12)
    x[L.Z] = 10.0
    U = kw.pop("U", [Vehicle().mass * Vehicle().g, 0.0, 0.0, 0.0])
    wr = kw.pop("omega_r", 0.0)
    for k, val in kw.items():
        x[L.STATE_NAMES.index(k)] = val
    return plant.derivative(0.0, x, U, wr)[1::2]  # phidd, thetadd, psidd, zdd, xdd, ydd


def test_tilted_thrust_points_where_the_rotation_matrix_says():
    """z up, thrust along body +z, R = Rz(psi) Ry(theta) Rx(phi): positive pitch pushes along +x at
    psi = 0 and along +y at psi = 90 deg; positive roll pushes along -y at psi = 0, +x at 90 deg."""
    v = Vehicle()
    p = Plant(v, Disturbances.none())
    T = v.g  # U1 = m g
    a = math.radians(10.0)
    s = math.sin(a)
    for psi, pitch_dir, roll_dir in ((0.0, (1.0, 0.0), (0.0, -1.0)), (math.pi / 2, (0.0, 1.0), (1.0, 0.0)),
                                     (math.pi, (-1.0, 0.0), (0.0, 1.0)), (-math.pi / 2, (0.0, -1.0), (-1.0, 0.0))):
        acc = _acc(p, theta=a, psi=psi)
        assert acc[4:] == pytest.approx(np.multiply(pitch_dir, T * s), abs=1e-12), psi
        assert acc[3] == pytest.approx(-v.g + T * math.cos(a), abs=1e-12)
        acc = _acc(p, phi=a, psi=psi)
        assert acc[4:] == pytest.approx(np.multiply(roll_dir, T * s), abs=1e-12), psi
    # Upright hover: no horizontal force whatever the heading; gravity pulls down when thrust is cut.
    assert _acc(p, psi=0.7)[3:] == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)
    assert _acc(p, U=[0.0, 0.0, 0.0, 0.0])[3] == -v.g


def test_euler_and_gyroscopic_terms_by_hand():
    """The a1..a5 and Jr Omega_r terms, each alone, with values that make every sign visible."""
    v = Vehicle(Ixx=0.02, Iyy=0.03, Izz=0.04, Jr=5e-3)
    p = Plant(v, Disturbances.none())
    a1, a2, a3, a4, a5 = (0.03 - 0.04) / 0.02, 5e-3 / 0.02, (0.04 - 0.02) / 0.03, 5e-3 / 0.03, (0.02 - 0.03) / 0.04
    assert (a1, a3, a5) == pytest.approx((-0.5, 2 / 3, -0.25))
    # dtheta dpsi drives roll through a1; dphi dpsi pitch through a3; dphi dtheta yaw through a5.
    assert _acc(p, dtheta=2.0, dpsi=3.0)[0] == pytest.approx(a1 * 6.0, rel=1e-14)
    assert _acc(p, dphi=2.0, dpsi=3.0)[1] == pytest.approx(a3 * 6.0, rel=1e-14)
    assert _acc(p, dphi=2.0, dtheta=3.0)[2] == pytest.approx(a5 * 6.0, rel=1e-14)
    # Gyroscopic: roll gets -a2 dtheta Omega_r, pitch +a4 dphi Omega_r.
    assert _acc(p, dtheta=2.0, omega_r=100.0)[0] == pytest.approx(-a2 * 200.0, rel=1e-14)
    assert _acc(p, dphi=2.0, omega_r=100.0)[1] == pytest.approx(a4 * 200.0, rel=1e-14)
    # Inputs: U2 rolls positive, U3 pitches positive, U4 yaws positive.
    hover = v.mass * v.g
    assert _acc(p, U=[hover, 0.1, 0.0, 0.0])[0] == pytest.approx(0.1 * v.arm_length / v.Ixx, rel=1e-14)
    assert _acc(p, U=[hover, 0.0, 0.1, 0.0])[1] == pytest.approx(0.1 * v.arm_length / v.Iyy, rel=1e-14)
    assert _acc(p, U=[hover, 0.0, 0.0, 0.1])[2] == pytest.approx(0.1 / v.Izz, rel=1e-14)


def test_each_disturbance_acts_in_its_documented_direction():
    """Drag opposes the velocity, wind adds +alpha, ground effect raises the thrust, CoM coupling
    adds +z_G dphi^2 to the altitude acceleration (docs/model.md sections 1, 4, 5, 6)."""
    v = Vehicle()
    off = Disturbances.none()
    drag = Disturbances(Drag(True, 0.5), GroundEffect(False), Wind(False), False, True)
    wind = Disturbances(Drag(False), GroundEffect(False), Wind(True, 0.3, 0.0), False, True)
    ge = Disturbances(Drag(False), GroundEffect(True), Wind(False), False, True)
    com = Disturbances(Drag(False), GroundEffect(False), Wind(False), True, True)
    vel = dict(dphi=1.0, dtheta=-2.0, dpsi=0.5, dz=1.5, dx=-1.0, dy=2.0)
    still = _acc(Plant(v, off), **vel)
    assert _acc(Plant(v, drag), **vel) - still == pytest.approx(
        -0.5 * np.array([1.0, -2.0, 0.5, 1.5, -1.0, 2.0]), abs=1e-12)
    assert _acc(Plant(v, wind)) - _acc(Plant(v, off)) == pytest.approx([0.3] * 6, abs=1e-12)
    G = 1.0 / (1.0 - 8.6 * (v.rotor_radius / (4 * (10.0 + 0.25))) ** 2)
    assert _acc(Plant(v, ge))[3] == pytest.approx(v.g * (G - 1.0), rel=1e-12)
    assert G > 1.0
    assert _acc(Plant(v, com), dphi=2.0)[3] == pytest.approx(v.z_G * 4.0, rel=1e-12)
    assert _acc(Plant(v, com), dtheta=2.0)[3] == pytest.approx(-v.z_G * 4.0, rel=1e-12)


# --- channel metrics on signals with known answers -------------------------------------------


def _result(t, **signals):
    data = np.zeros((len(t), len(COLUMNS)))
    data[:, COLUMNS.index("t")] = t
    for name, values in signals.items():
        data[:, COLUMNS.index(name)] = values
    return Result(data, COLUMNS)


def _second_order(t, zeta, wn):
    b = math.sqrt(1.0 - zeta**2)
    return 1.0 - np.exp(-zeta * wn * t) * (np.cos(wn * b * t) + zeta / b * np.sin(wn * b * t))


TEND = 10.0
DT = 1e-3
T = np.linspace(0.0, TEND, int(round(TEND / DT)) + 1)


def test_steady_state_error_is_the_mean_over_the_last_tenth():
    """A ramp error e = c t: the mean over the last 10 % of [0, 10] s is 9.5 c; over the last
    30 % it would be 8.5 c. A piecewise error on another channel: 0.2 over the last tenth,
    0.5 before (last-30 % mean 0.4)."""
    c = 0.01
    piece = np.where(T >= 9.0, 0.2, np.where(T >= 7.0, 0.5, 1.0))
    r = _result(T, phi_ref=np.full_like(T, 0.3), phi=0.3 - c * T, z_ref=np.full_like(T, 5.0), z=5.0 - piece)
    m = channel_metrics(r)
    assert m["roll"]["steady_state_error"] == pytest.approx(9.5 * c, rel=1e-3)
    assert m["altitude"]["steady_state_error"] == pytest.approx(0.2, rel=1e-12)
    # Reference minus output, so an output above its reference gives a negative error.
    neg = channel_metrics(_result(T, theta_ref=np.zeros_like(T), theta=np.full_like(T, 0.25)))
    assert neg["pitch"]["steady_state_error"] == pytest.approx(-0.25, rel=1e-12)


def test_error_integrals_of_an_exponential_error():
    """e = A exp(-t / tau) on [0, T]: IAE = A tau (1 - e^{-T/tau}), ISE = A^2 tau/2 (1 - e^{-2T/tau}),
    ITAE = A tau^2 (1 - (1 + T/tau) e^{-T/tau}). Trapezoidal error ~ dt^2/(12 tau^2) ~ 1e-7."""
    A, tau = 0.7, 1.5
    e = A * np.exp(-T / tau)
    m = channel_metrics(_result(T, psi_ref=np.full_like(T, 1.0), psi=1.0 - e))["yaw"]
    q = math.exp(-TEND / tau)
    assert m["iae"] == pytest.approx(A * tau * (1 - q), rel=1e-6)
    assert m["ise"] == pytest.approx(A * A * tau / 2 * (1 - q * q), rel=1e-6)
    assert m["itae"] == pytest.approx(A * tau * tau * (1 - (1 + TEND / tau) * q), rel=1e-6)
    # A negative error integrates by its magnitude.
    m2 = channel_metrics(_result(T, psi_ref=np.zeros_like(T), psi=e))["yaw"]
    assert (m2["iae"], m2["ise"], m2["itae"]) == pytest.approx((m["iae"], m["ise"], m["itae"]), rel=1e-12)
    # ITAE weights by the time since the record's start: a record starting at t = 5 s gives the
    # same numbers (weighting by the clock would add 5 IAE).
    m3 = channel_metrics(_result(T + 5.0, psi_ref=np.full_like(T, 1.0), psi=1.0 - e))["yaw"]
    assert (m3["iae"], m3["ise"], m3["itae"]) == pytest.approx((m["iae"], m["ise"], m["itae"]), rel=1e-9)


@pytest.mark.parametrize("zeta,wn", [(0.3, 2.0), (0.6, 3.0)])
def test_step_characteristics_of_a_known_second_order_response(zeta, wn):
    """Unit step of wn^2/(s^2 + 2 zeta wn s + wn^2) from 0 to the reference 1: overshoot
    100 exp(-pi zeta / sqrt(1 - zeta^2)), 10-90 % rise and 2 % settling from root-finding on the
    exact response."""
    y = _second_order(T, zeta, wn)
    m = channel_metrics(_result(T, phi_ref=np.ones_like(T), phi=y, theta_ref=np.full_like(T, -2.0),
                                theta=-2.0 * y))
    b = math.sqrt(1 - zeta**2)
    t_peak = math.pi / (wn * b)

    def f(tt):
        return float(_second_order(np.array([tt]), zeta, wn)[0])

    rise = optimize.brentq(lambda s: f(s) - 0.9, 0, t_peak) - optimize.brentq(lambda s: f(s) - 0.1, 0, t_peak)
    # Last exit from the 2 % band: the envelope exp(-zeta wn t)/b bounds |y - 1|; search back from
    # where the envelope falls below 2 % for the last crossing.
    grid = np.linspace(0.0, -math.log(0.02 * b) / (zeta * wn), 200001)
    outside = np.abs(_second_order(grid, zeta, wn) - 1.0) > 0.02
    k = int(np.flatnonzero(outside)[-1])
    edge = 1.02 if f(grid[k]) > 1 else 0.98
    settle = optimize.brentq(lambda s: f(s) - edge, grid[k], grid[k + 1])
    for ch in ("roll", "pitch"):  # pitch: a step of -2, the same characteristics
        assert m[ch]["overshoot_pct"] == pytest.approx(100 * math.exp(-math.pi * zeta / b), rel=1e-5), ch
        assert m[ch]["rise_time"] == pytest.approx(rise, rel=1e-5), ch
        assert m[ch]["settling_time"] == pytest.approx(settle, abs=1e-6), ch
    # A flat channel has no step: undefined, reported as None.
    assert m["yaw"]["rise_time"] is None and m["yaw"]["overshoot_pct"] is None


def test_estimation_and_effort_metrics_have_their_closed_forms():
    """disturbance_rmse over the samples of c + a sin(2 pi t) (10 whole periods, 10001 samples:
    mean of sin^2 = 5000/10001), state_rmse of a constant offset, effort = the integral of u^2 for a
    linear u, peak_control = the largest |u|."""
    cst, amp = 0.2, 0.5
    f_true = np.cos(T)
    f_hat = f_true + cst + amp * np.sin(2 * math.pi * T)
    u = 2.0 - 0.5 * T  # 2 -> -3
    r = _result(T, z_ref=np.ones_like(T), z=np.ones_like(T), z_hat=np.ones_like(T) + 0.04,
                f_z_hat=f_hat, f_z_true=f_true, U1=u)
    m = channel_metrics(r)["altitude"]
    n = len(T)
    assert m["disturbance_rmse"] == pytest.approx(math.sqrt(cst**2 * 1.0 + amp**2 * 5000.0 / n), rel=1e-9)
    assert m["state_rmse"] == pytest.approx(0.04, rel=1e-9)
    a, b = 2.0, -0.5
    exact = a * a * TEND + a * b * TEND**2 + b * b * TEND**3 / 3
    assert m["effort"] == pytest.approx(exact, rel=1e-7)
    assert m["peak_control"] == 3.0
    # Each channel reads its own input: roll's is U2, all zero here.
    assert channel_metrics(r)["roll"]["peak_control"] == 0.0
