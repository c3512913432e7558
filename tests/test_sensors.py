"""The sensor block (qmadrc.sensors): what a controller reads is measured, never the true state.

Each test checks the measurement against the true state logged beside it (an exact delay, an
exact hold, a statistical noise level), or a closed loop against what feedback on a biased
measurement must do (settle the measured value on the set-point, so the true one is off by the bias).
"""

from __future__ import annotations

import inspect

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
    text = s.compile().describe()
    assert "dphi: bias 0.01" in text and "z: delayed 5 periods" in text and "x: noise 0.02" in text
    assert "closed_loop_all" in text and "z_meas" in text


def test_a_figures_caption_names_the_sensor_model():
    from qmadrc import plots

    s = paper().updated({"sensors": {"noise_z": 0.01, "bias": {"dphi": 0.01}, "delay": {"z": 0.002}}})
    text = plots.describe(s)
    assert "sensor noise std z 0.01" in text and "dphi: bias 0.01" in text and "z: noise 0.01, delayed 2 periods" in text
    assert "sensor model" not in plots.describe(paper().updated({"sensors": {"noise_z": 0.01}}))
