"""The sensor block (qmadrc.sensors): what a controller reads is measured, never the true state.

Each test checks the measurement against the true state logged beside it (an exact delay, an
exact hold, a statistical noise level), or a closed loop against what feedback on a biased
measurement must do (settle the measured value on the set-point, so the true one is off by the bias).
"""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest

from qmadrc import controllers, engine
from qmadrc.batch import simulate_batch
from qmadrc.errors import ScenarioError
from qmadrc.scenario import Scenario, mission_square, paper

SHORT = {"simulation": {"duration": 2.0}}


def run(s):
    return engine.run(s.compile(), s)


def test_by_default_every_measurement_is_the_true_state_and_nothing_is_logged_twice():
    s = paper().updated({**SHORT, "sensors": {"log": True}})
    r = run(s)
    for name in engine.L.STATE_NAMES:
        np.testing.assert_array_equal(r[f"{name}_meas"], r[name])
    assert not any(c.endswith("_meas") for c in run(paper().updated(SHORT)).columns)


def test_a_delay_shifts_the_measurement_by_exactly_its_periods():
    d = 7
    s = paper().updated({**SHORT, "sensors": {"log": True, "delay": {"z": d * 1e-3, "dphi": 2e-3}}})
    r = run(s)
    z, zm = r["z"], r["z_meas"]
    np.testing.assert_array_equal(zm[d:], z[:-d])
    assert np.all(zm[:d] == z[0])  # before the first sample arrives: the first sample
    np.testing.assert_array_equal(r["dphi_meas"][2:], r["dphi"][:-2])


def test_sampling_holds_each_sample_until_the_next():
    s = mission_square().updated({"sensors": {"log": True, "sample_hz": {"x": 50.0}}})
    r = run(s)
    k = np.arange(len(r))
    np.testing.assert_array_equal(r["x_meas"], r["x"][k - k % 20])  # 1000 Hz / 50 Hz: every 20th period
    assert np.ptp(r["x"]) > 0.1  # the vehicle moved: the hold was tested on a moving signal


def test_noise_on_a_rate_has_its_standard_deviation_and_leaves_the_outputs_draws_alone():
    base = paper().updated({**SHORT, "sensors": {"log": True, "noise_phi": 0.002, "seed": 11}})
    noisy = base.updated({"sensors": {"noise_dphi": 0.05, "noise_dx": 0.1}})
    a, b = run(base), run(noisy)
    err = b["dphi_meas"] - b["dphi"]
    assert np.std(err) == pytest.approx(0.05, rel=0.05) and abs(np.mean(err)) < 0.005
    assert np.std(b["dx_meas"] - b["dx"]) == pytest.approx(0.1, rel=0.05)
    # ADRC reads no rate: the flight is the same to the bit, and so are phi's draws (first stream).
    for c in a.columns:
        if c not in ("dphi_meas", "dx_meas"):
            np.testing.assert_array_equal(a[c], b[c], err_msg=c)


def test_a_pd_reads_its_rates_from_the_gyro():
    base = paper().updated({**SHORT, "controller": {"kind": "pd"}})
    a, b = run(base), run(base.updated({"sensors": {"noise_dtheta": 0.2, "seed": 3}}))
    assert np.max(np.abs(a["U3_cmd"] - b["U3_cmd"])) > 0.01  # the pitch command follows the noisy gyro
    k = np.argmax(np.abs(a["U3_cmd"] - b["U3_cmd"]) > 0)
    assert k == 0  # from the first period: the gyro's noise, not a consequence of the flight


def test_feedback_on_a_biased_altimeter_puts_the_true_altitude_off_by_the_bias():
    bias = 0.3
    s = paper().updated({"simulation": {"duration": 8.0}})
    a, b = run(s), run(s.updated({"sensors": {"bias": {"z": bias}, "log": True}}))
    last = a.t > 6.0
    # the loop holds the measured altitude where it held the true one (the paper's wind moves both
    # by the same few cm), so the true altitude sits lower by the bias
    assert np.mean(b["z_meas"][last] - a["z"][last]) == pytest.approx(0.0, abs=0.005)
    assert np.mean(b["z"][last] - a["z"][last]) == pytest.approx(-bias, abs=0.005)


def test_the_position_loop_flies_on_the_measured_position():
    m = mission_square()
    a, b = run(m), run(m.updated({"sensors": {"bias": {"x": 0.5}}}))
    # the same measured path, so the true one is shifted back by the bias
    assert np.mean(b["x"][-500:] - a["x"][-500:]) == pytest.approx(-0.5, abs=0.05)


def test_no_controller_kind_is_handed_the_true_state():
    for name, mod in controllers.REGISTRY.items():
        params = list(inspect.signature(mod.command.py_func).parameters)
        assert params == ["C", "XC", "xh", "ym", "r", "dr", "ib", "Pn", "Tc", "U"], name
        if hasattr(mod, "after"):
            assert "x" not in inspect.signature(mod.after.py_func).parameters, name


def test_a_batch_member_with_a_sensor_model_is_its_single_run_bit_for_bit():
    s = paper().updated({**SHORT, "controller": {"kind": "pid"},
                         "sensors": {"log": True, "noise_dphi": 0.01, "noise_z": 0.01, "seed": 4,
                                     "delay": {"theta": 3e-3}, "sample_hz": {"z": 250.0}, "bias": {"psi": 0.01}}})
    members = [s, s.updated({"sensors": {"seed": 5}}), paper().updated(SHORT)]
    out = simulate_batch(members, log="full")
    for i, m in enumerate(members):
        single = run(m)
        got = out.result(i)
        assert got.columns == single.columns
        np.testing.assert_array_equal(got.data, single.data)


def test_the_measurements_columns_come_before_the_kinds_own():
    s = paper().updated({**SHORT, "controller": {"kind": "pid"}, "sensors": {"log": True}})
    cols = s.compile().columns
    assert cols.index("dy_meas") + 1 == cols.index("int_phi")
    r = run(s)
    assert np.ptp(r["int_phi"]) > 0.0 and np.array_equal(r["phi_meas"], r["phi"])


@pytest.mark.parametrize("table, message", [
    ({"sample_hz": {"x": 300.0}}, r"sensors\.sample_hz\.x = 300 Hz must be a divisor of controller\.rate_hz"),
    ({"delay": {"z": 0.0015}}, r"sensors\.delay\.z = 0\.0015 s must be a whole number of control periods"),
    ({"delay": {"z": 20.0}}, r"sensors\.delay\.z"),
    ({"bias": {"q": 0.1}}, r"sensors\.bias\.q.*quantities"),
    ({"bias": 0.1}, r"sensors\.bias must be a table"),
    ({"noise_dx": -1.0}, r"sensors\.noise_dx"),
])
def test_bad_sensor_settings_are_refused_by_name(table, message):
    with pytest.raises(ScenarioError, match=message):
        paper().updated({"sensors": table}).compile()


def test_a_sensor_model_round_trips_through_toml_and_is_described():
    s = paper().updated({"sensors": {"bias": {"dphi": 0.01}, "delay": {"z": 0.005}, "noise_x": 0.02, "log": True}})
    assert Scenario.from_toml(s.to_toml()) == s
    cp = s.compile()
    text = cp.describe()
    assert "dphi: bias 0.01" in text and "z: delayed 5 periods" in text and "x: noise 0.02" in text
    # the kernel with the sensor model compiled in, and without the extras this run has not
    f = cp.features(False)
    assert f.sensors and not (f.arm or f.wind or f.rigid or f.mission or f.actuators)
    assert f"closed_loop_{f.tag}" in text and "z_meas" in text


def test_a_figures_caption_names_the_sensor_model():
    from qmadrc import plots

    s = paper().updated({"sensors": {"noise_z": 0.01, "bias": {"dphi": 0.01}, "delay": {"z": 0.002}}})
    text = plots.describe(s)
    assert "sensor noise std z 0.01" in text and "dphi: bias 0.01" in text and "z: noise 0.01, delayed 2 periods" in text
    assert "sensor model" not in plots.describe(paper().updated({"sensors": {"noise_z": 0.01}}))


# --- the inertial unit (gyro, complementary filter) and the position sensor -----------------------
#
# The gyro's and the filter's tests drive the compiled `sensors.imu` directly on a synthetic true
# state (a stationary record for the gyro, a sinusoidal attitude for the filter) and compare with
# closed forms computed here: the Allan deviation of white noise and of a random walk, the white
# noise's PSD level, the first-order filter's transfer functions.

from numba import njit  # noqa: E402

from qmadrc import sensors as sensors_  # noqa: E402


def imu_block(rate_hz=1000.0, **keys):
    s = paper().updated({"controller": {"rate_hz": rate_hz}, "sensors": {"seed": 7, **keys}})
    return s.compile().sensors


# Not cached: numba's cache would keep the inlined sensors.imu of an earlier build of the package.
@njit
def _drive(sens, X, ACC, grav, out_rates, out_att):
    # X[k] the true state and ACC[k] its derivative at period k; the unit's rates and attitude out
    st = np.zeros(sensors_.NIMU_STATE)
    rng = np.zeros(1, dtype=np.uint64)
    rng[0] = np.uint64(sens.seed) ^ np.uint64(sensors_.STREAM3)
    xs = np.zeros(12)
    y = np.zeros(4)
    for k in range(X.shape[0]):
        y[0] = X[k, 0]
        y[1] = X[k, 2]
        sensors_.imu(k, X[k], ACC[k], grav, y, sens, st, rng, xs)
        out_rates[k, 0] = xs[1]
        out_rates[k, 1] = xs[3]
        out_rates[k, 2] = xs[5]
        out_att[k, 0] = xs[0]
        out_att[k, 1] = xs[2]
        out_att[k, 2] = y[0] - xs[0]  # phi's output follows the estimate
        out_att[k, 3] = y[1] - xs[2]


def drive(sens, X, ACC, grav=9.81):
    rates, att = np.zeros((len(X), 3)), np.zeros((len(X), 4))
    _drive(sens, X, ACC, grav, rates, att)
    return rates, att


def stationary(sens, n):
    X = np.zeros((n, 12))
    return drive(sens, X, np.zeros((n, 12)))[0]


def allan(rate, dt, m):
    """Overlapping Allan deviation of a rate record at cluster size m (IEEE Std 952, Annex C)."""
    theta = np.concatenate([[0.0], np.cumsum(rate) * dt])
    tau = m * dt
    d = theta[2 * m:] - 2.0 * theta[m:-m] + theta[:-2 * m]
    return math.sqrt(np.mean(d ** 2) / (2.0 * tau ** 2))


def test_the_gyros_white_noise_has_the_allan_deviation_n_over_sqrt_tau_and_its_psd():
    N, fs = 8.7e-5, 1000.0
    w = stationary(imu_block(fs, gyro_noise_density=N), 1_000_000)  # 1000 s at rest
    for a in range(3):
        for tau in (0.01, 0.1, 1.0, 10.0):
            # an Allan deviation from M = T / tau clusters has a relative standard error of about
            # 1 / sqrt(2 (M - 1)) (IEEE Std 952, C.6); 4 of those (the overlapping estimate is tighter)
            tol = 4.0 / math.sqrt(2.0 * (1000.0 / tau - 1.0))
            assert allan(w[:, a], 1.0 / fs, int(tau * fs)) == pytest.approx(N / math.sqrt(tau), rel=tol), (a, tau)
    # The one-sided PSD of white noise of density N (two-sided N^2) is flat at 2 N^2.
    from scipy.signal import welch

    f, p = welch(w[:, 0], fs=fs, nperseg=4096)
    band = (f > 1.0) & (f < 400.0)
    # 244 Welch segments: each bin's estimate has a relative std of about 1 / sqrt(244), the band's mean far less
    assert np.mean(p[band]) == pytest.approx(2.0 * N ** 2, rel=0.02)
    assert np.max(np.abs(p[band] / (2.0 * N ** 2) - 1.0)) < 6.0 / math.sqrt(244.0)  # flat: white
    # the three axes are independent
    c = np.corrcoef(w.T)
    assert np.max(np.abs(c - np.eye(3))) < 5.0 / math.sqrt(len(w))


def test_the_gyros_bias_walk_has_the_allan_deviation_k_sqrt_tau_over_3():
    K, fs, n = 1e-3, 100.0, 1_000_000  # 10,000 s at 100 Hz
    w = stationary(imu_block(fs, gyro_bias_walk=K), n)
    T = n / fs
    for tau in (10.0, 30.0, 100.0):
        got = np.array([allan(w[:, a], 1.0 / fs, int(tau * fs)) for a in range(3)])
        # a random walk's Allan deviation from M = T / tau clusters: relative error about
        # 1 / sqrt(M) per axis (the overlapping clusters are correlated); 3 of those on the axes' rms
        tol = 3.0 / math.sqrt(3.0 * T / tau)
        assert math.sqrt(np.mean(got ** 2)) == pytest.approx(K * math.sqrt(tau / 3.0), rel=tol), tau
    # the bias starts at zero and wanders: its spread over the record is K sqrt(t)
    assert np.std(w[-1]) == pytest.approx(K * math.sqrt(T), rel=1.0)


def sinusoid(f, A, n, Tc, gravity_only: bool):
    """Roll A sin(2 pi f t) with its exact rate; the world acceleration such that the accelerometer
    reads gravity alone (gravity_only) or the thrust alone (a multirotor: no tilt in it)."""
    t = np.arange(n) * Tc
    w = 2.0 * math.pi * f
    X = np.zeros((n, 12))
    X[:, 0], X[:, 1] = A * np.sin(w * t), A * w * np.cos(w * t)
    ACC = np.zeros((n, 12))
    if not gravity_only:  # f_world = R e_z g: a_world = f_world - g e_z, with R = Rx(phi)
        g = 9.81
        ACC[:, 11] = -np.sin(X[:, 0]) * g
        ACC[:, 7] = np.cos(X[:, 0]) * g - g
    return t, X, ACC


def fit(t, e, w):
    M = np.column_stack([np.sin(w * t), np.cos(w * t)])
    a, b = np.linalg.lstsq(M, e, rcond=None)[0]
    return complex(a, b)  # a sin + b cos = Im((a + j b) e^{j w t})


@pytest.mark.parametrize("ratio", [0.25, 1.0, 4.0])
def test_the_complementary_filter_passes_the_accelerometers_error_low_and_the_gyros_high(ratio):
    fc, Tc, A = 0.5, 1e-3, 0.05
    tau = 1.0 / (2.0 * math.pi * fc)
    f = ratio * fc
    w = 2.0 * math.pi * f
    sens = imu_block(1.0 / Tc, attitude="complementary", attitude_crossover_hz=fc)
    n_skip = int(10 * tau / Tc)  # the start's transient decays as exp(-t / tau)
    n = n_skip + int(round(4 / f / Tc))  # then four whole periods
    # The filter is linear in its two inputs: a run with a sensor error minus the run with both
    # sensors exact is the error's response alone (the gyro integration's own small discretisation
    # error on the true motion cancels).
    t, X, ACC = sinusoid(f, A, n, Tc, gravity_only=True)
    exact = drive(sens, X, ACC)[1][:, 0]
    assert np.max(np.abs(exact - X[:, 0])) < 0.01 * A  # both sensors exact: the estimate is the truth
    after = slice(n_skip, None)
    # (a) the accelerometer reads the thrust only (a multirotor): its tilt error is -phi, passed by
    # the low-pass 1 / (1 + j w tau)
    _, _, ACC_thrust = sinusoid(f, A, n, Tc, gravity_only=False)
    e = drive(sens, X, ACC_thrust)[1][:, 0] - exact
    got = fit(t[after], e[after], w) / fit(t[after], -X[after, 0], w)
    want = 1.0 / (1.0 + 1j * w * tau)
    assert abs(got) == pytest.approx(abs(want), rel=0.01)
    assert math.degrees(np.angle(got / want)) == pytest.approx(0.0, abs=0.5)
    if ratio == 1.0:  # the crossover: half the power through
        assert abs(got) == pytest.approx(1.0 / math.sqrt(2.0), rel=0.01)
    # (b) the gyro reads a rate error e_g = B cos(w t): the estimate's error is tau / (1 + j w tau) e_g
    # (the integrated gyro error, high-passed by j w tau / (1 + j w tau))
    B = 0.01
    Xg = X.copy()
    Xg[:, 1] += B * np.cos(w * t)
    e = drive(sens, Xg, ACC)[1][:, 0] - exact
    got = fit(t[after], e[after], w) / fit(t[after], B * np.cos(w * t[after]), w)
    want = tau / (1.0 + 1j * w * tau)
    assert abs(got) == pytest.approx(abs(want), rel=0.01)
    assert math.degrees(np.angle(got / want)) == pytest.approx(0.0, abs=0.5)


def test_the_accelerometer_sees_the_tilt_of_gravity_in_pitch_and_under_yaw():
    # the vehicle at rest, tilted and turned: the filter, started level, converges on the true tilt
    fc, Tc = 1.0, 1e-3
    sens = imu_block(1.0 / Tc, attitude="complementary", attitude_crossover_hz=fc)
    n = 5000
    X = np.zeros((n, 12))
    X[:, 0], X[:, 2], X[:, 4] = 0.1, -0.2, 1.3
    X[0, 0] = X[0, 2] = 0.0  # the first period aligns on a level vehicle
    att = drive(sens, X, np.zeros((n, 12)))[1]
    assert att[-1, 0] == pytest.approx(0.1, abs=1e-6) and att[-1, 1] == pytest.approx(-0.2, abs=1e-6)
    # after t, a step's error decays as exp(-2 pi fc t)
    k = 500
    assert att[k, 1] - (-0.2) == pytest.approx(0.2 * math.exp(-2 * math.pi * fc * k * Tc), rel=0.02)
    # the same attitude in flight on thrust alone (the plant's A_x, A_y, A_z directions, docs/model.md
    # section 6): the accelerometer reads no tilt and the estimate goes level
    phi, th, psi = 0.1, -0.2, 1.3
    thrust = 9.81 / (math.cos(phi) * math.cos(th))  # holding altitude
    ACC = np.zeros((n, 12))
    ACC[:, 9] = thrust * (math.cos(phi) * math.sin(th) * math.cos(psi) + math.sin(phi) * math.sin(psi))
    ACC[:, 11] = thrust * (math.cos(phi) * math.sin(th) * math.sin(psi) - math.sin(phi) * math.cos(psi))
    ACC[:, 7] = thrust * math.cos(th) * math.cos(phi) - 9.81
    X[0, 0], X[0, 2] = phi, th
    att = drive(sens, X, ACC)[1]
    assert abs(att[-1, 0]) < 1e-6 and abs(att[-1, 1]) < 1e-6


def test_the_filters_error_from_the_gyros_white_noise_has_its_closed_form_spread():
    # level and at rest, the accelerometer exact: the error is the gyro's white noise through
    # tau / (1 + s tau), of variance N^2 tau / 2 (two-sided density N^2 over all frequencies)
    N, fc, Tc, n = 1e-2, 0.5, 1e-3, 400_000
    tau = 1.0 / (2.0 * math.pi * fc)
    sens = imu_block(1.0 / Tc, gyro_noise_density=N, attitude="complementary", attitude_crossover_hz=fc)
    att = drive(sens, np.zeros((n, 12)), np.zeros((n, 12)))[1]
    # 400 s is 1250 correlation times tau: the std's relative error is about 1 / sqrt(2 * 625)
    assert np.std(att[:, 0]) == pytest.approx(N * math.sqrt(tau / 2.0), rel=0.1)
    assert np.std(att[:, 1]) == pytest.approx(N * math.sqrt(tau / 2.0), rel=0.1)


def test_a_position_step_appears_exactly_its_latency_later_held_at_the_sensors_rate():
    rate, hz, latency = 1000.0, 50.0, 0.1
    sens = imu_block(rate, position_rate_hz=hz, position_delay=latency)
    H, D = int(rate / hz), int(round(latency * rate))
    assert list(sens.hold[[8, 9, 10, 11]]) == [H] * 4 and list(sens.delay[[8, 9, 10, 11]]) == [D] * 4
    assert sens.hold[6] == 1 and sens.delay[6] == 0  # altitude is not the position sensor's
    n, k0 = 400, 33  # the step between two samples
    held, buf, ym, draw, y = np.zeros(12), np.zeros((12, sens.buffer)), np.zeros(12), np.zeros(12), np.zeros(4)
    xm = []
    for k in range(n):
        x = np.zeros(12)
        x[8] = 1.0 if k >= k0 else 0.0
        sensors_.shape(k, x, y, sens, draw, held, buf, ym)
        xm.append(ym[8])
    xm = np.array(xm)
    first = (k0 + H - 1) // H * H + D  # the first sample after the step, D periods later
    assert np.all(xm[:first] == 0.0) and np.all(xm[first:] == 1.0)
    assert first == 140  # the step at 33 ms is sampled at 40 ms (every 20 ms) and seen 100 ms later


def test_the_position_sensor_on_a_mission_reads_the_position_held_and_late():
    m = mission_square().updated({"sensors": {"log": True, "position_rate_hz": 10.0, "position_delay": 0.05}})
    r = run(m)
    k = np.arange(len(r))
    src = np.maximum(k - 50, 0)
    src = src - src % 100
    for q in ("x", "y", "dx", "dy"):
        np.testing.assert_array_equal(r[f"{q}_meas"], r[q][src], err_msg=q)
    np.testing.assert_array_equal(r["z_meas"], r["z"])
    assert np.max(np.abs(r["x"] - run(mission_square())["x"])) > 0.01  # the loop flew on the late position


@pytest.mark.parametrize("table, message", [
    ({"position_rate_hz": 50.0, "sample_hz": {"dy": 100.0}},
     r"sensors\.position_rate_hz and sensors\.sample_hz\.dy both set"),
    ({"position_delay": 0.01, "delay": {"x": 0.002}}, r"sensors\.position_delay and sensors\.delay\.x both set"),
    ({"position_rate_hz": 30.0}, r"sensors\.position_rate_hz = 30 Hz must be a divisor of controller\.rate_hz"),
    ({"position_delay": 0.015}, r"sensors\.position_delay = 0\.015 s must be a whole number of control periods"),
    ({"gyro_noise_density": -1e-4}, r"sensors\.gyro_noise_density.*>= 0"),
    ({"gyro_bias_walk": 2.0}, r"sensors\.gyro_bias_walk.*<= 1"),
    ({"accel_noise_density": "x"}, r"sensors\.accel_noise_density"),
    ({"attitude": "kalman"}, r"sensors\.attitude = 'kalman'.*\['ideal', 'complementary'\]"),
    ({"attitude_crossover_hz": 0.0}, r"sensors\.attitude_crossover_hz.*> 0"),
    ({"attitude": "complementary", "attitude_crossover_hz": 60.0},
     r"sensors\.attitude_crossover_hz = 60 Hz must be below half of controller\.rate_hz \(< 50 Hz\)"),
])
def test_bad_imu_and_position_settings_are_refused_by_name(table, message):
    with pytest.raises(ScenarioError, match=message):
        paper().updated({"controller": {"rate_hz": 100.0}, "sensors": table}).compile()


def test_the_gyro_draws_from_a_stream_of_its_own_and_adrc_flies_the_same():
    base = paper().updated({**SHORT, "sensors": {"log": True, "noise_phi": 0.002, "noise_dx": 0.05, "seed": 11}})
    gyro = base.updated({"sensors": {"gyro_noise_density": 8.7e-5, "gyro_bias_walk": 1e-5}})
    a, b = run(base), run(gyro)
    err = b["dtheta_meas"] - b["dtheta"]
    assert np.std(err) == pytest.approx(8.7e-5 * math.sqrt(1000.0), rel=0.05)
    # ADRC reads no rate: the flight, phi's noise (first stream) and dx's (second) are the same to the bit
    for c in a.columns:
        if c not in ("dphi_meas", "dtheta_meas", "dpsi_meas"):
            np.testing.assert_array_equal(a[c], b[c], err_msg=c)


def test_the_imu_round_trips_through_toml_and_is_described():
    s = paper().updated({"sensors": {"gyro_noise_density": 8.7e-5, "gyro_bias_walk": 1e-5, "attitude": "complementary",
                                     "attitude_crossover_hz": 0.05, "accel_noise_density": 3.9e-3,
                                     "position_rate_hz": 10.0, "position_delay": 0.1}})
    assert Scenario.from_toml(s.to_toml()) == s
    text = s.compile().describe()
    assert "gyro: noise density 8.7e-05 rad/s/sqrt(Hz), bias walk 1e-05 rad/s^2/sqrt(Hz)" in text
    assert "attitude: complementary filter, crossover 0.05 Hz, accelerometer noise density 0.0039" in text
    assert "position sensor: 10 Hz, latency 0.1 s" in text and "x: held 100 periods, delayed 100 periods" in text
    assert "gyro" not in paper().compile().describe()


def test_a_batch_member_with_the_imu_is_its_single_run_bit_for_bit():
    s = paper().updated({**SHORT, "controller": {"kind": "pd"},
                         "sensors": {"log": True, "gyro_noise_density": 1e-3, "gyro_bias_walk": 1e-4, "seed": 4,
                                     "attitude": "complementary", "accel_noise_density": 0.01}})
    members = [s, s.updated({"sensors": {"seed": 5}}), paper().updated(SHORT)]
    out = simulate_batch(members, log="full")
    for i, m in enumerate(members):
        np.testing.assert_array_equal(out.result(i).data, run(m).data)
    assert not np.array_equal(out.result(0).data, out.result(1).data)


REALISTIC = {"gyro_noise_density": 8.7e-5, "gyro_bias_walk": 1e-5, "attitude": "complementary",
             "attitude_crossover_hz": 0.03, "accel_noise_density": 3.9e-3}


@pytest.mark.slow
def test_the_paper_flight_on_realistic_sensors_stays_stable_and_close():
    from qmadrc.metrics import channel_metrics

    ideal = run(paper())
    real = run(paper().updated({"sensors": {**REALISTIC, "log": True}}))
    assert real.t[-1] == ideal.t[-1]  # flew the whole 10 s
    a, b = channel_metrics(ideal), channel_metrics(real)
    for ch in a:
        print(ch, a[ch]["overshoot_pct"], b[ch]["overshoot_pct"], a[ch]["ise"], b[ch]["ise"])
    for ch in ("yaw", "altitude"):  # the filter is on roll and pitch only
        assert b[ch]["ise"] == pytest.approx(a[ch]["ise"], rel=0.01), ch
    # In the paper's sustained 5 deg tilt the vehicle accelerates and the accelerometer reads mostly
    # thrust, so the estimate creeps toward level: its error is bounded by the tilt low-passed over the run.
    tau = 1.0 / (2.0 * math.pi * REALISTIC["attitude_crossover_hz"])
    for q in ("phi", "theta"):
        est = real[f"{q}_meas"] - real[q]
        assert 0.005 < np.max(np.abs(est)) < np.max(np.abs(real[q])) * (1.0 - math.exp(-10.0 / tau)), q
        assert np.max(np.abs(real[q])) < math.radians(15.0), q  # within the validity guard


@pytest.mark.parametrize("key, value", [("attitude_crossover_hz", 0.1), ("accel_noise_density", 1e-3)])
def test_a_filter_setting_without_the_filter_is_named_as_without_effect(key, value):
    from qmadrc.errors import InertSetting

    short = {"simulation": {"duration": 0.5}, "sensors": {"noise_phi": 0.01}}
    with pytest.warns(InertSetting, match=f"sensors.{key}.*no effect"):
        cp = paper().updated(short).updated({"sensors": {key: value}}).compile()
    np.testing.assert_array_equal(engine.run(cp).data, engine.run(paper().updated(short).compile()).data)
