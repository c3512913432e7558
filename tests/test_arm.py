"""The moving arm and payloads (qmadrc.arm, plant.arm_update) against closed forms and plain Python.

The closed forms here are the paper plant's (plant.model = "paper", the default): its printed
quasi-static arm, Eqs. 5-10 as changes to the stated vehicle. The rigid plant's arm is a multibody,
checked against the physics it must obey in tests/test_arm_dynamics.py and against Pinocchio in
tests/test_multibody.py.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from qmadrc import _layout as L
from qmadrc import arm, engine, plant
from qmadrc.batch import simulate_batch
from qmadrc.cli import main
from qmadrc.errors import ScenarioError
from qmadrc.metrics import event_metrics
from qmadrc.params import Geometry
from qmadrc.result import Result
from qmadrc.scenario import Scenario, paper

QUIET = {"drag": False, "ground_effect": False, "wind": False, "com_coupling": False, "ground_contact": False}


def run(s: Scenario) -> Result:
    return engine.run(s.compile(), s)


def mj(t, knots):
    """Minimum-jerk interpolation of [t, d] knots, plain Python (held outside them)."""
    if t <= knots[0][0]:
        return knots[0][1]
    for (t0, d0), (t1, d1) in zip(knots, knots[1:]):
        if t0 <= t < t1:
            s = (t - t0) / (t1 - t0)
            return d0 + (d1 - d0) * (10 * s**3 - 15 * s**4 + 6 * s**5)
    return knots[-1][1]


# --- the arm held still changes nothing ------------------------------------------------------


@pytest.mark.parametrize("extra", [{}, {"shape": "minimum_jerk", "reaction": True, "inertia_rate": True,
                                        "feedforward": True}])
def test_arm_held_at_its_reference_is_the_run_without_an_arm_bit_for_bit(extra):
    s = paper().updated({"simulation": {"duration": 3.0}})
    r0 = run(s)
    s1 = s.updated({"arm": {"extension": [[0.0, 0.4]], **extra}})
    r1 = run(s1)
    assert r1.columns[:len(r0.columns)] == r0.columns
    assert np.array_equal(r0.data, r1.data[:, :len(r0.columns)])
    assert np.all(r1["d1"] == 0.4) and np.all(r1["mass"] == 2.0) and np.all(r1["z_G"] == 0.08)
    assert np.all(r1["payload"] == 0.0)


def test_batch_members_with_and_without_an_arm_equal_their_single_runs():
    base = paper().updated({"simulation": {"duration": 1.0}})
    moving = base.updated({"arm": {"extension": [[0.0, 0.4], [0.5, 0.6]]},
                           "payload": [{"mass": 0.2, "grasp_time": 0.3}]})
    out = simulate_batch([base, moving], log="full")
    for i, s in enumerate((base, moving)):
        single = run(s)
        got = out.result(i)
        assert got.columns == single.columns
        assert np.array_equal(got.data, single.data)


# --- closed forms ----------------------------------------------------------------------------


def test_a_grasped_payload_changes_the_vertical_acceleration_to_U1_over_the_new_mass():
    mp, tg = 0.5, 1.0
    s = paper().updated({"disturbances": QUIET, "payload": [{"mass": mp, "grasp_time": tg}],
                         "controller": {"kind": "off"}})
    P = s.compile().P
    x = np.zeros(12)
    x[L.Z] = 3.0
    U1 = 21.0
    u = np.array([U1, 0.0, 0.0, 0.0, 0.0])
    dx = np.empty(12)
    m, g = s.vehicle.mass, s.vehicle.g
    plant.rhs(0.5, x, u, P, dx, np.empty(6))
    assert dx[L.DZ] == pytest.approx(U1 / m - g, rel=1e-15, abs=1e-14)
    plant.rhs(1.5, x, u, P, dx, np.empty(6))
    assert dx[L.DZ] == pytest.approx(U1 / (m + mp) - g, rel=1e-15, abs=1e-14)
    assert dx[L.DZ] != pytest.approx(U1 / m - g)


@pytest.mark.parametrize("inertia", ["printed", "parallel_axis"])
def test_mass_CoM_and_inertias_along_a_profile_are_eqs_5_and_7_to_10_in_plain_python(inertia):
    geo = {"m_q": 1.3, "m_r": 0.5, "L_r": 0.5, "D_r": 0.03, "d1": 0.35, "W_r": 0.05, "H_r": 0.03}
    knots = [[0.0, 0.35], [0.4, 0.7], [0.7, 0.7], [1.0, 0.2]]
    mp, tg, tr = 0.3, 0.5, 0.8
    s = paper().updated({"vehicle": {"geometry": geo}, "disturbances": {"wind": False},
                         "simulation": {"duration": 1.2},
                         "arm": {"extension": knots, "shape": "minimum_jerk", "inertia": inertia,
                                 "travel": [0.1, 1.0]},
                         "payload": [{"mass": mp, "grasp_time": tg, "release_time": tr}]})
    r = run(s)
    for k in np.linspace(0, len(r) - 1, 60).astype(int):
        t = r.t[k]
        d1 = mj(t, knots)
        g = Geometry(**{**geo, "d1": d1})
        held = mp if tg <= t < tr else 0.0
        h = d1 + geo["L_r"] / 2
        m = g.mass + held
        Ix, Iy, Iz = g.inertia
        pa = geo["m_r"] * d1**2 if inertia == "parallel_axis" else 0.0
        assert r["d1"][k] == pytest.approx(d1, rel=1e-12, abs=1e-14)
        assert r["payload"][k] == held
        assert r["mass"][k] == pytest.approx(m, rel=1e-14)
        assert r["z_G"][k] == pytest.approx((geo["m_r"] * d1 + held * h) / m, rel=1e-12)
        assert r["Ixx"][k] == pytest.approx(Ix + pa + held * h * h, rel=1e-12)
        assert r["Iyy"][k] == pytest.approx(Iy + pa + held * (h * h + geo["D_r"] ** 2), rel=1e-12)
        assert r["Izz"][k] == pytest.approx(Iz + held * geo["D_r"] ** 2, rel=1e-12)


def test_table1_vehicle_takes_the_arms_changes_on_its_stated_values():
    s = paper().updated({"simulation": {"duration": 1.0}, "arm": {"extension": [[0.0, 0.4], [1.0, 0.8]]},
                         "payload": [{"mass": 0.25, "grasp_time": 0.5}]})
    r = run(s)
    g0 = Geometry()
    for k in (0, 300, 499, 500, 800, len(r) - 1):
        t, d1 = r.t[k], r["d1"][k]
        assert d1 == pytest.approx(0.4 + 0.4 * t, rel=1e-12)
        held = 0.25 if t >= 0.5 else 0.0
        m = 2.0 + held
        h = d1 + g0.L_r / 2
        # Table 1's z_G = 0.08 is Eq. 5 at d1 = 0.4; the change follows Eq. 5.
        assert r["z_G"][k] == pytest.approx((2.0 * 0.08 + g0.m_r * (d1 - 0.4) + held * h) / m, rel=1e-12)
        assert r["Ixx"][k] == pytest.approx(0.018 + held * h * h, rel=1e-12)  # Eq. 8 as printed: no d1


def test_the_paper_plants_reaction_keeps_the_centre_of_mass_of_a_level_still_vehicle_in_place():
    """No thrust, no gravity, nothing else: only the arm moves, so the system's CoM must not. The
    printed reaction (m_r + m_p) d1'' / m along the thrust axis gives that only because the vehicle
    neither tilts nor rotates: the paper plant has no Coriolis term 2 w x c' (a rotating vehicle on
    the rigid plant: tests/test_arm_dynamics.py)."""
    s = paper().updated({"vehicle": {"g": 0.0}, "disturbances": QUIET, "initial": {"z": 10.0},
                         "controller": {"kind": "off", "open_loop_U": [0.0, 0.0, 0.0, 0.0]},
                         "simulation": {"duration": 2.0},
                         "arm": {"extension": [[0.2, 0.2], [1.2, 0.7]], "shape": "minimum_jerk", "reaction": True},
                         "payload": [{"mass": 0.3, "grasp_time": 0.0}]})
    r = run(s)
    com = r["z"] - r["z_G"]  # attitude stays level: the CoM is z_G below the body's reference point
    assert np.ptp(r["z"]) > 0.1  # the body moved up as the arm went down
    assert np.ptp(com) < 1e-9
    # Without the reaction the body stays put and the CoM drops by the arm's travel share.
    r2 = run(s.updated({"arm": {"reaction": False}}))
    assert np.ptp(r2["z"]) == 0.0
    assert np.ptp(r2["z"] - r2["z_G"]) == pytest.approx(0.5 * 0.7 / 2.3, rel=1e-9)


def test_the_paper_plants_rate_of_inertia_term_keeps_Ixx_dphi_as_printed():
    """arm.inertia_rate on the paper plant: the printed term -(d/dt Ixx) dphi / Ixx keeps Ixx dphi
    and Iyy dtheta, with Ixx, Iyy the paper's Eqs. 8-9 about the hub's axes. That is the printed
    equation, not the conservation of angular momentum: physics keeps J_G w about the moving
    system CoM, which the rigid plant does (tests/test_arm_dynamics.py: the torque-free roll)."""
    s = paper().updated({"disturbances": QUIET, "initial": {"z": 10.0, "dphi": 0.4, "dtheta": -0.3},
                         "vehicle": {"g": 0.0, "Jr": 0.0},
                         "controller": {"kind": "off", "open_loop_U": [0.0, 0.0, 0.0, 0.0]},
                         "simulation": {"duration": 1.5, "max_angle_deg": 180.0},
                         "arm": {"extension": [[0.1, 0.2], [1.1, 0.7]], "shape": "minimum_jerk",
                                 "inertia": "parallel_axis", "inertia_rate": True},
                         "payload": [{"mass": 0.3, "grasp_time": 0.0}]})
    r = run(s)
    assert r["Ixx"][-1] / r["Ixx"][0] > 2.0
    Hx = r["Ixx"] * r["dphi"]
    Hy = r["Iyy"] * r["dtheta"]
    assert np.ptp(Hx) < 1e-8 * abs(Hx[0]) + 1e-12
    assert np.ptp(Hy) < 1e-8 * abs(Hy[0]) + 1e-12
    r2 = run(s.updated({"arm": {"inertia_rate": False}}))
    assert np.ptp(r2["dphi"]) == 0.0  # without the term the rate is kept and the momentum is not


def test_pd_sags_by_g_mp_over_m_kp_after_a_grasp_unless_told_the_mass():
    mp = 0.3
    s = paper().updated({"controller": {"kind": "pd"}, "disturbances": {**QUIET, "ground_contact": True},
                         "reference": {"altitude": 2.0, "roll_deg": 0.0, "pitch_deg": 0.0, "yaw_deg": 0.0},
                         "initial": {"z": 2.0}, "simulation": {"duration": 20.0},
                         "payload": [{"mass": mp, "grasp_time": 1.0}]})
    kp = s.controller.kp["altitude"]
    sag = 2.0 - run(s)["z"][-1]
    assert sag == pytest.approx(s.vehicle.g * mp / (s.vehicle.mass * kp), rel=1e-4)
    told = run(s.updated({"arm": {"feedforward": True}}))
    assert abs(2.0 - told["z"][-1]) < 1e-6
    # The ADRC needs no telling: its observer takes the payload as part of the total disturbance.
    adrc = run(s.updated({"controller": {"kind": "adrc"}}))
    assert abs(2.0 - adrc["z"][-1]) < 1e-3


def test_the_controllers_model_is_the_vehicle_at_the_start():
    s = paper().updated({"arm": {"extension": [[0.0, 0.3], [2.0, 0.6]]},
                         "payload": [{"mass": 0.2, "grasp_time": 0.0, "release_time": 1.0}]})
    v = s.model.vehicle
    assert v.mass == pytest.approx(2.2)
    assert v.z_G == pytest.approx((2.0 * 0.08 + 0.4 * (0.3 - 0.4) + 0.2 * 0.5) / 2.2)
    pinned = s.pinned()
    assert pinned.controller.model.vehicle == v
    assert Scenario.from_toml(pinned.to_toml()) == pinned


# --- scenario in and out ------------------------------------------------------------------------


def test_scenario_show_lists_the_arm_keys_commented_and_still_reads_back():
    from qmadrc.scenario import show_toml

    text = show_toml(paper())
    assert "# [arm]" in text and "# [[payload]]" in text
    for k in arm.ARM_TABLE.keys:
        assert f"# {k.name} = " in text
    assert Scenario.from_toml(text) == paper()


def test_arm_and_payloads_round_trip_through_toml():
    s = paper().updated({"arm": {"extension": [[0.0, 0.3], [2.0, 0.6]], "shape": "minimum_jerk",
                                 "max_speed": 0.5, "travel": [0.1, 0.9], "inertia": "parallel_axis"},
                         "payload": [{"mass": 0.2, "grasp_time": 3.0, "release_time": 5.0},
                                     {"mass": 0.1, "grasp_time": 6.0}]})
    text = s.to_toml()
    assert "[[payload]]" in text and "[arm]" in text
    assert Scenario.from_toml(text) == s
    assert "[arm]" not in paper().to_toml() and "payload" not in paper().to_toml()


BAD = [
    ({"payload": [{"mass": 0.0, "grasp_time": 1.0}]}, "payload[0].mass"),
    ({"payload": [{"mass": math.nan, "grasp_time": 1.0}]}, "payload[0].mass"),
    ({"payload": [{"grasp_time": 1.0}]}, "payload[0].mass is required"),
    ({"payload": [{"mass": 0.2, "grasp_time": 2.0, "release_time": 1.0}]}, "must be after its grasp_time"),
    ({"payload": [{"mass": 0.2, "grasp_time": 1.0, "release_time": 5.0}, {"mass": 0.1, "grasp_time": 4.0}]},
     "payload[1].grasp_time = 4 s: the tip still holds payload[0]"),
    ({"payload": [{"mass": 0.2, "grasp_time": 1.0, "colour": "red"}]}, "payload[0].colour"),
    ({"arm": {"extension": [[0.0, 0.4], [1.0, 0.9]]}}, "arm.extension[1][1] = 0.9 m is outside the arm's travel"),
    ({"arm": {"extension": [[0.0, 0.4], [0.0, 0.5]]}}, "arm.extension[1][0]"),
    ({"arm": {"extension": [[0.0, 0.4], [1.0, 0.8]], "max_speed": 0.2}}, "above arm.max_speed"),
    ({"arm": {"extension": [[0.0, 0.4], [1.0, 0.8]], "reaction": True}}, "needs arm.shape"),
    ({"arm": {"extension": [[0.0, 0.4], [1.0, 0.8]], "shape": "minimum_jerk", "max_acceleration": 1.0}},
     "above arm.max_acceleration"),
    ({"arm": {"shape": "cubic"}}, "arm.shape"),
    ({"arm": {"travel": [0.5, 0.2]}}, "arm.travel"),
    ({"payload": [{"mass": 3.2, "grasp_time": 1.0}]}, "cannot hover at t = 1"),
    ({"payload": {"mass": 0.2}}, "payload must be an array of tables"),
]


@pytest.mark.parametrize("data, needle", BAD)
def test_bad_arm_and_payload_input_is_refused_by_name(data, needle):
    with pytest.raises(ScenarioError, match=None) as e:
        paper().updated(data).compile()
    assert needle in str(e.value)


def test_payload_events_after_the_end_warn_like_every_setting_without_effect_and_change_nothing():
    import warnings

    from qmadrc.errors import ScenarioWarning

    base = paper().updated({"simulation": {"duration": 3.0}, "arm": {"extension": [[0.0, 0.4], [2.0, 0.6]]}})
    carried = base.updated({"payload": [{"mass": 0.2, "grasp_time": 1.0}]})
    cases = [(carried, carried.updated({"payload": [{"mass": 0.2, "grasp_time": 1.0, "release_time": 3.5}]}),
              r"payload\[0\]\.release_time = 3\.5 s is after the end of the run .* carried to the end"),
             (carried, carried.updated({"payload": [{"mass": 0.2, "grasp_time": 1.0},
                                                    {"mass": 0.3, "grasp_time": 4.0}]}),
              r"payload\[1\]\.grasp_time = 4 s is after the end of the run .* never grasped")]
    for a, b, message in cases:
        with pytest.warns(ScenarioWarning, match=message):
            rb = engine.run(b.compile(), b)
        with warnings.catch_warnings():
            warnings.simplefilter("error", ScenarioWarning)
            ra = engine.run(a.compile(), a)
        assert np.array_equal(ra.data, rb.data)
        # The events listed (and measured in metrics.json) are those that happen.
        assert arm.events(b) == arm.events(a) == [{"time": 0.0, "kind": "extend", "what": "arm 0.4 -> 0.6 m by 2 s"},
                                                  {"time": 1.0, "kind": "grasp", "what": "payload[0] 0.2 kg"}]


def test_the_com_determinant_is_checked_over_the_whole_run_naming_the_time():
    s = paper().updated({"simulation": {"duration": 8.0}, "arm": {"extension": [[0.0, 0.4]], "travel": [0.0, 3.0]},
                         "payload": [{"mass": 2.0, "grasp_time": 5.0}]})
    s.compile()  # fine with the payload 0.6 m below ...
    bad = s.updated({"arm": {"extension": [[0.0, 0.4], [6.0, 0.4], [7.0, 0.8]]}})
    with pytest.raises(ScenarioError) as e:
        bad.compile()  # ... but not once the arm takes it past 0.85 m
    msg = str(e.value)
    assert "1 - m z_G^2" in msg and "at t = " in msg
    t = float(msg.split("at t = ")[1].split(" s")[0])
    assert 6.0 < t <= 7.0


def test_cli_refuses_a_bad_payload_with_exit_2_and_writes_nothing(tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text("[[payload]]\nmass = -1.0\ngrasp_time = 1.0\n")
    out = tmp_path / "out"
    assert main(["simulate", str(f), "--out", str(out)]) == 2
    assert not out.exists()
    assert "payload[0].mass" in capsys.readouterr().err


# --- events ----------------------------------------------------------------------------------


def test_event_metrics_on_a_known_trace():
    t = np.arange(0.0, 10.0, 0.01)
    z_ref = np.full_like(t, 2.0)
    # A dip of 5 cm at t = 2 recovering exponentially (tau 0.5 s): inside 2 cm after 0.5 ln 2.5.
    e = np.where(t >= 2.0, -0.05 * np.exp(-(t - 2.0) / 0.5), 0.0)
    cols = {"t": t, "z": z_ref + e, "z_ref": z_ref, "phi": np.radians(np.where(t >= 2, 1.5, 0.0)),
            "phi_ref": 0 * t, "theta": 0 * t, "theta_ref": 0 * t, "U1": 20 + 10 * (t >= 2) * (t < 2.2)}
    r = Result(np.column_stack(list(cols.values())), list(cols))
    (m,) = event_metrics(r, [{"time": 2.0, "kind": "grasp"}])
    assert m["altitude_dip"] == pytest.approx(0.05)
    assert m["attitude_peak_deg"] == pytest.approx(1.5)
    assert m["peak_control"] == 30
    assert m["recovery_time"] == pytest.approx(0.5 * math.log(2.5), abs=0.011)
    (m,) = event_metrics(r, [{"time": 2.0, "kind": "grasp"}], band=1e-9)
    assert m["recovery_time"] is None


@pytest.mark.slow
def test_simulate_writes_event_metrics_and_the_arm_figures(tmp_path):
    f = tmp_path / "pp.toml"
    f.write_text('[simulation]\nduration = 6.0\n[reference]\naltitude = 2.0\n[disturbances]\nwind = false\n'
                 '[arm]\nextension = [[0.0, 0.3], [1.0, 0.3], [2.0, 0.6]]\nshape = "minimum_jerk"\n'
                 '[[payload]]\nmass = 0.4\ngrasp_time = 2.5\nrelease_time = 4.5\n')
    out = tmp_path / "out"
    assert main(["simulate", str(f), "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    kinds = [e["kind"] for e in m["events"]]
    assert kinds == ["extend", "grasp", "release"]
    grasp = m["events"][1]
    assert grasp["altitude_dip"] > 0.01 and grasp["peak_control"] > 20.0
    assert (out / "figures" / "arm.png").stat().st_size > 10_000
    assert (out / "figures" / "events.png").stat().st_size > 10_000
    header = (out / "timeseries.csv").read_text().split("\n")[0].split(",")
    assert [c for c in engine.ARM_COLUMNS if c in header] == list(engine.ARM_COLUMNS)
    assert Scenario.load(out / "scenario.toml") == Scenario.load(f)


def test_pick_and_place_example_adrc_recovers_where_pd_does_not():
    from pathlib import Path

    from qmadrc.scenario import pick_and_place

    s = pick_and_place()
    assert Scenario.load(Path(__file__).parents[1] / "examples" / "pick_and_place.toml") == s
    ev = arm.events(s)
    a = {e["kind"]: e for e in event_metrics(run(s), ev)}
    p = {e["kind"]: e for e in event_metrics(run(s.updated({"controller": {"kind": "pd"}})), ev)}
    assert a["grasp"]["recovery_time"] is not None and p["grasp"]["recovery_time"] is None
    assert a["grasp"]["altitude_dip"] < p["grasp"]["altitude_dip"]
