"""Missions: the reference generator's kinematics, the position loop's signs, tracking, landing."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from qmadrc import engine, missions
from qmadrc.batch import simulate_batch
from qmadrc.cli import main
from qmadrc.controllers import position
from qmadrc.controllers.base import C_SIZE
from qmadrc.errors import ScenarioError
from qmadrc.landing import landing_runs
from qmadrc.metrics import landing_metrics
from qmadrc.scenario import Scenario, mission_square, paper

QUIET = {"drag": False, "ground_effect": False, "wind": False, "com_coupling": False}


def run(s):
    return engine.run(s.compile(), s)


# --- the reference generator ---------------------------------------------------------------


@pytest.mark.parametrize("profile", missions.PROFILES)
@pytest.mark.parametrize("speed, acc", [(1.0, 1.0), (2.0, 0.5), (0.3, 2.0)])
def test_generated_references_hit_the_waypoints_within_the_speed_and_acceleration_limits(profile, speed, acc):
    wps = ((0.0, 0.0, 2.0, 0.0), (3.0, 0.0, 2.0, 90.0), (3.0, 4.0, 3.0, 90.0), (3.0, 4.0, 3.0, 0.0))
    m = missions.Mission(waypoints=wps, speed=speed, max_acceleration=acc, profile=profile, land=True,
                         landing_speed=0.4, hold=0.5)
    p = missions.plan(m, (0.0, 0.0, 0.0, 0.0))
    assert [lg.kind for lg in p.legs] == ["takeoff", "waypoint", "waypoint", "waypoint", "waypoint", "land"]
    (tx, vx), (ty, vy), (tz, vz), (tp, vp), _ = p.knots
    assert np.array_equal(tx, ty) and np.array_equal(tx, tz)
    for lg in p.legs:  # at rest at each leg's end and through its hold
        i = np.searchsorted(tx, lg.t1 - 1e-12)
        for vals, j in ((vx, 0), (vy, 1), (vz, 2)):
            assert vals[i] == pytest.approx(lg.end[j], abs=1e-12)
        assert vp[i] == pytest.approx(lg.end[3], abs=1e-12)
    dt = np.diff(tx)
    move = dt > 0
    P = np.column_stack([vx, vy, vz])
    v = np.linalg.norm(np.diff(P, axis=0)[move], axis=1) / dt[move]
    landing = (tx[:-1] >= p.legs[-1].t0 - 1e-12)[move]
    assert v[~landing].max() <= speed * (1 + 1e-9)
    assert v[landing].max() <= 0.4 * (1 + 1e-9)  # the landing has its own speed
    assert v.max() > 0.6 * min(speed, math.sqrt(3.0 * acc))  # the limits are used, not just respected
    # Accelerations between knot slopes (sampled every KNOT_DT; minimum jerk's peak is 5.77 L/T^2).
    slopes = np.diff(P, axis=0) / np.where(move, dt, 1.0)[:, None]
    mid = 0.5 * (tx[1:] + tx[:-1])
    a = np.linalg.norm(np.diff(slopes, axis=0), axis=1) / np.maximum(np.diff(mid), 1e-12)
    ok = move[1:] & move[:-1]
    assert a[ok].max() <= acc * (1 + 0.05)
    # Starts and ends at rest.
    assert v[0] <= 0.5 * acc * missions.KNOT_DT * (1 + 1e-9) and v[-1] <= 0.5 * acc * missions.KNOT_DT * 1.01
    assert vz[-1] == 0.0 and p.landing_target == (3.0, 4.0)


def test_a_trapezoidal_leg_lasts_L_over_v_plus_v_over_a():
    m = missions.Mission(waypoints=((5.0, 0.0, 2.0, 0.0),), speed=2.0, max_acceleration=1.0, takeoff=False, hold=0.0)
    (leg,) = missions.plan(m, (0.0, 0.0, 2.0, 0.0)).legs
    assert leg.t1 - leg.t0 == pytest.approx(5.0 / 2.0 + 2.0 / 1.0)
    short = missions.Mission(waypoints=((1.0, 0.0, 2.0, 0.0),), speed=2.0, max_acceleration=1.0, takeoff=False)
    (leg,) = missions.plan(short, (0.0, 0.0, 2.0, 0.0)).legs
    assert leg.t1 - leg.t0 == pytest.approx(2.0 * math.sqrt(1.0 / 1.0))  # never reaches 2 m/s


def test_a_yaw_turn_is_stretched_to_the_yaw_rate_limit():
    m = missions.Mission(waypoints=((0.0, 0.0, 2.0, 180.0),), takeoff=False, yaw_rate_deg=30.0, hold=0.0)
    (leg,) = missions.plan(m, (0.0, 0.0, 2.0, 0.0)).legs
    assert leg.t1 - leg.t0 == pytest.approx(missions.MJ_SPEED * 180.0 / 30.0)


# --- the position loop -----------------------------------------------------------------------


@given(st.floats(-math.pi, math.pi), st.floats(0.1, 5.0), st.sampled_from(("x", "y")), st.sampled_from((1, -1)))
def test_a_position_error_tilts_the_thrust_toward_the_target_at_any_yaw(psi, err, axis, sign):
    m = missions.Mission()
    C = np.zeros(C_SIZE)
    position.pack(m, 1e-3, C)
    Phi, Gam = np.zeros((2, 3, 3)), np.zeros((2, 3, 3))
    position.load_observer(C, Phi, Gam)
    x = np.zeros(12)
    out = np.zeros(4)
    xr, yr = (sign * err, 0.0) if axis == "x" else (0.0, sign * err)
    position.command(C, np.zeros((2, 3)), Phi, Gam, x, xr, 0.0, yr, 0.0, psi, 9.81, out)
    ph, th = out[0], out[1]
    # The plant's thrust direction (plant._accelerations: A_x, A_y per unit thrust).
    ax = math.cos(ph) * math.sin(th) * math.cos(psi) + math.sin(ph) * math.sin(psi)
    ay = math.cos(ph) * math.sin(th) * math.sin(psi) - math.sin(ph) * math.cos(psi)
    along, across = (ax, ay) if axis == "x" else (ay, ax)
    assert sign * along > 0
    assert abs(across) < 1e-12 * abs(along) + 1e-15  # exactly toward it
    tilt = math.acos(math.cos(ph) * math.cos(th))
    assert tilt <= math.radians(m.max_tilt_deg) * (1 + 1e-12)
    assert out[2] == pytest.approx(9.81 * math.tan(tilt) * along / math.hypot(along, across), rel=1e-9) or axis == "y"


@pytest.mark.parametrize("controller", missions.POSITION_CONTROLLERS)
def test_a_straight_leg_with_disturbances_off_is_tracked_to_zero_error(controller):
    s = paper().updated({"disturbances": QUIET, "initial": {"z": 2.0}, "simulation": {"duration": 25.0},
                         "reference": {"roll_deg": 0.0, "pitch_deg": 0.0, "yaw_deg": 0.0, "altitude": 2.0},
                         "mission": {"waypoints": [[3.0, -1.0, 2.0, 30.0]], "takeoff": False, "hold": 0.0,
                                     "position_controller": controller}})
    r = run(s)
    assert r["x_ref"][-1] == 3.0 and r["y_ref"][-1] == -1.0
    assert abs(r["x"][-1] - 3.0) < 2e-3 and abs(r["y"][-1] + 1.0) < 2e-3
    assert abs(r["psi"][-1] - math.radians(30.0)) < 1e-3
    assert np.max(np.hypot(r["x"] - 3.0, r["y"] + 1.0)[-1000:]) < 5e-3


@pytest.mark.parametrize("controller", missions.POSITION_CONTROLLERS)
def test_a_slower_position_loop_holds_its_set_points_and_still_tracks(controller):
    """mission.position_rate_hz = 50 at a 1 kHz attitude loop: the roll/pitch set-points change only
    every 20th period (the outer loop runs then and its output is held), and the leg is still
    tracked (the x/y observer is discretised at the outer loop's 20 ms)."""
    base = {"disturbances": QUIET, "initial": {"z": 2.0}, "simulation": {"duration": 25.0},
            "reference": {"roll_deg": 0.0, "pitch_deg": 0.0, "yaw_deg": 0.0, "altitude": 2.0},
            "mission": {"waypoints": [[3.0, -1.0, 2.0, 30.0]], "takeoff": False, "hold": 0.0,
                        "position_controller": controller, "position_rate_hz": 50.0}}
    r = run(paper().updated(base))
    for ref in ("phi_ref", "theta_ref"):
        changed = np.flatnonzero(np.diff(r[ref]) != 0.0) + 1  # the periods whose set-point is new
        assert len(changed) > 100 and np.all(changed % 20 == 0)
    assert abs(r["x"][-1] - 3.0) < 2e-3 and abs(r["y"][-1] + 1.0) < 2e-3


@pytest.mark.parametrize("rate", [300.0, 2000.0, -1.0])
def test_a_position_rate_that_does_not_divide_the_control_rate_is_refused(rate):
    with pytest.raises(ScenarioError, match="mission.position_rate_hz"):
        mission_square().updated({"mission": {"position_rate_hz": rate}}).compile()


def test_the_mission_square_reaches_every_waypoint_and_lands_at_the_start(tmp_path):
    out = tmp_path / "sq"
    assert main(["simulate", "--preset", "mission_square", "--out", str(out), "--no-figures"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["mission"]["waypoints_reached"] == m["mission"]["waypoints"] == 5
    assert m["mission"]["max_cross_track_error"] < 0.5
    land = m["landing"]
    assert land["contact"] and land["bounce_count"] == 0 and land["landing_error"] < 0.05
    assert 0.0 < land["touchdown_speed"] < 0.5
    header = (out / "timeseries.csv").read_text().split("\n")[0].split(",")
    assert [c for c in engine.MISSION_COLUMNS if c in header] == list(engine.MISSION_COLUMNS)


def test_batch_members_with_and_without_a_mission_equal_their_single_runs():
    a = paper().updated({"simulation": {"duration": 2.0}})
    b = mission_square().updated({"simulation": {"duration": 40.0}})
    out = simulate_batch([a, b], log="full")
    for i, s in enumerate((a, b)):
        single = run(s)
        assert out.result(i).columns == single.columns
        assert np.array_equal(out.result(i).data, single.data)


def _log(t, x, z=2.0):
    """A logged flight along x at height z, the references at the origin, leg 0 throughout."""
    from qmadrc.result import Result

    cols = ("t", "x", "y", "z", "x_ref", "y_ref", "z_ref", "mission_leg")
    zero = np.zeros_like(t)
    return Result(np.column_stack([t, x, zero, zero + z, zero, zero, zero + z, zero]), cols)


def test_a_waypoint_counts_as_reached_only_once_the_vehicle_stays_within_the_radius():
    from qmadrc.metrics import mission_metrics

    m = missions.Mission(waypoints=((0.0, 0.0, 2.0, 0.0),), takeoff=False, hold=1.0)
    plan = missions.plan(m, (0.0, 0.0, 2.0, 0.0), 10.0)
    t = np.linspace(0.0, 10.0, 1001)
    # Starting at the waypoint and sliding 6 m away: never reached, though within 0.2 m at t = 0.
    slide = mission_metrics(_log(t, 0.6 * t), plan, 0.2)
    assert slide["waypoints_reached"] == 0 and slide["leg_times"] == [None]
    # Out to 0.5 m and back: reached once it is back for good (x = 0.2 at t = 2.75 s on the way back).
    back = mission_metrics(_log(t, np.interp(t, [0.0, 2.0, 3.5, 10.0], [0.0, 0.5, -0.1, 0.0])), plan, 0.2)
    assert back["waypoints_reached"] == 1 and back["leg_times"][0] == pytest.approx(2.75, abs=1e-9)
    # Two waypoints: the first is left when the second leg starts, and a late arrival, after
    # that, counts as it passes.
    m2 = missions.Mission(waypoints=((0.0, 0.0, 2.0, 0.0), (4.0, 0.0, 2.0, 0.0)), takeoff=False, hold=1.0)
    p2 = missions.plan(m2, (-2.0, 0.0, 2.0, 0.0), 20.0)
    assert p2.legs[1].t0 == pytest.approx(p2.legs[0].hold_end) and p2.legs[0].t1 > 1.0
    t = np.linspace(0.0, 20.0, 2001)
    x = np.interp(t, [0.0, p2.legs[1].t0 + 1.0, p2.legs[1].t0 + 7.0, 20.0], [-2.0, -0.1, 4.0, 4.0])
    late = mission_metrics(_log(t, x), p2, 0.2)
    assert late["waypoints_reached"] == 2
    first = float(t[np.flatnonzero(np.abs(x) <= 0.2)[0]])
    assert late["leg_times"][0] == pytest.approx(first - p2.legs[0].t0)


def test_a_vehicle_pushed_off_its_starting_waypoint_reaches_it_when_back():
    # Hovering at the waypoint at t = 0 with 2 m/s along x: out of the radius at once; the
    # position loop brings it back.
    s = paper().updated({"disturbances": QUIET, "initial": {"z": 2.0, "dx": 2.0}, "simulation": {"duration": 15.0},
                         "mission": {"waypoints": [[0.0, 0.0, 2.0, 0.0]], "takeoff": False, "hold": 14.0}})
    from qmadrc.metrics import mission_metrics

    r = run(s)
    m = mission_metrics(r, missions.check(s), 0.2)
    d = np.hypot(np.hypot(r["x"], r["y"]), r["z"] - 2.0)
    assert d.max() > 1.0 and m["waypoints_reached"] == 1
    k = np.flatnonzero(d > 0.2)[-1] + 1  # back inside for good
    assert m["leg_times"][0] == pytest.approx(r.t[k]) and r.t[k] > 2.0


def test_a_mission_that_never_leaves_the_ground_and_a_landing_without_ground_are_refused(tmp_path, capsys):
    for data, needle in (
            ({"mission": {"waypoints": [[0.0, 0.0, 0.0, 0.0]], "takeoff": False}},
             "mission.waypoints: the only waypoint is on the ground (z = 0) and so is the start (initial.z = 0)"),
            ({"mission": {"waypoints": [[0.0, 0.0, 0.0, 0.0], [3.0, 0.0, 0.0, 0.0]]}},
             "every waypoint is on the ground"),
            ({"mission": {"land": True}, "disturbances": {"ground_contact": False}},
             "mission.land = true needs disturbances.ground_contact = true")):
        with pytest.raises(ScenarioError) as e:
            paper().updated(data).compile()
        assert needle in str(e.value)
    f = tmp_path / "s.toml"
    f.write_text("[disturbances]\nground_contact = false\n[initial]\nz = 2.0\n[mission]\n"
                 "waypoints = [[0.0, 0.0, 2.0, 0.0]]\ntakeoff = false\nland = true\n")
    assert main(["simulate", str(f), "--out", str(tmp_path / "o"), "--no-figures"]) == 2
    assert "mission.land = true needs disturbances.ground_contact" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    # A ground waypoint the vehicle descends to from the air, or one without a ground, is flown.
    paper().updated({"initial": {"z": 2.0}, "mission": {"waypoints": [[0.0, 0.0, 0.0, 0.0]], "takeoff": False}}
                    ).compile()
    paper().updated({"disturbances": {"ground_contact": False},
                     "mission": {"waypoints": [[0.0, 0.0, 0.0, 0.0]], "takeoff": False}}).compile()


def test_without_ground_contact_no_landing_metrics_are_reported(tmp_path):
    # The run descends through z = 0 (there is no ground): no touchdown, no bounces to report.
    f = tmp_path / "s.toml"
    f.write_text("[disturbances]\nground_contact = false\nwind = false\n[initial]\nz = 1.0\n"
                 "[reference]\naltitude_profile = [[0.0, 1.0], [2.0, 1.0], [4.0, -0.5]]\n"
                 "[simulation]\nduration = 6.0\n")
    assert main(["simulate", str(f), "--out", str(tmp_path / "o"), "--no-figures"]) == 0
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert "landing" not in m
    z = np.loadtxt(tmp_path / "o" / "timeseries.csv", delimiter=",", skiprows=1, usecols=[7])
    assert z.min() < -0.3


# --- landing --------------------------------------------------------------------------------


def test_touchdown_metrics_on_a_synthetic_log_with_two_bounces():
    t = np.arange(0.0, 6.0, 0.001)
    z = np.maximum(1.0 - 0.5 * t, 0.0)  # down at 0.5 m/s, touching at t = 2
    hop = lambda t0, h: np.where((t > t0) & (t < t0 + 0.4), h * np.sin(np.pi * (t - t0) / 0.4), 0.0)  # noqa: E731
    z = z + hop(2.5, 0.05) + hop(3.5, 0.02)
    dz = np.gradient(z, t)
    m = landing_metrics(t, z, dz, x=np.full_like(t, 0.3), y=np.full_like(t, 0.4), target=(0.0, 0.0))
    assert m["contact"] and m["touchdown_time"] == pytest.approx(2.0, abs=1e-3)
    assert m["touchdown_speed"] == pytest.approx(0.5, rel=1e-3)
    assert m["bounce_count"] == 2
    assert m["max_bounce_height"] == pytest.approx(0.05, rel=1e-4)
    # At rest once the second hop is back under 1 mm.
    assert m["time_to_rest"] == pytest.approx(3.5 + 0.4 - 0.4 * math.asin(1e-3 / 0.02) / math.pi - 2.0, abs=2e-3)
    assert m["landing_error"] == pytest.approx(0.5)
    small = landing_metrics(t, np.maximum(1.0 - 0.5 * t, 0.0) + hop(2.5, 0.005), dz)
    assert small["bounce_count"] == 0  # under 1 cm is not a bounce
    assert landing_metrics(t, np.full_like(t, 2.0), np.zeros_like(t)) is None  # never comes down


def test_fig5_bounces_on_the_cushion_and_the_adrc_with_the_ground_effect_model_does_not():
    runs = landing_runs()
    fig5 = runs["Fig. 5 open loop (U1 = 0.95 m g, from 1 m)"][2]
    assert not fig5["contact"] and fig5["bounce_count"] >= 2 and fig5["max_bounce_height"] > 0.3
    adrc = runs["ADRC, G(z) in its input gain"][2]
    assert adrc["contact"] and adrc["bounce_count"] == 0 and adrc["time_to_rest"] == 0.0
    blind = runs["ADRC, no ground-effect model"][2]
    assert blind["bounce_count"] >= 1  # without G(z) in its gain the cushion holds it up
    pd = runs["PD, G(z) in its input gain"][2]
    assert pd["contact"] and pd["bounce_count"] == 0


# --- input ----------------------------------------------------------------------------------


BAD = [
    ({"mission": {"waypoints": []}}, "mission.waypoints must be a list of at least one"),
    ({"mission": {"waypoints": [[0.0, math.nan, 2.0, 0.0]]}}, "mission.waypoints[0][1]"),
    ({"mission": {"waypoints": [[0.0, 0.0, -1.0, 0.0]]}}, "mission.waypoints[0][2] = -1 m is below the skids"),
    ({"mission": {"waypoints": [[0.0, 0.0, 2.0]]}}, "mission.waypoints[0] must be [x, y, z, yaw_deg]"),
    ({"mission": {"speed": 0.0}}, "mission.speed"),
    ({"mission": {"landing_speed": -1.0}}, "mission.landing_speed"),
    ({"mission": {"max_tilt_deg": 0.0}}, "mission.max_tilt_deg"),
    ({"mission": {"max_tilt_deg": 61.0}}, "mission.max_tilt_deg"),
    ({"mission": {"position_controller": "lqr"}}, "mission.position_controller"),
    ({"mission": {"waypoints": [[100.0, 0.0, 2.0, 0.0]]}}, "set simulation.duration >= "),
    ({"mission": {}, "controller": {"kind": "off"}}, "[mission] needs a controller"),
    ({"mission": {}, "reference": {"altitude_profile": [[0.0, 1.0]]}}, "reference.altitude_profile and [mission]"),
]


@pytest.mark.parametrize("data, needle", BAD)
def test_bad_missions_are_refused_by_name(data, needle):
    with pytest.raises(ScenarioError) as e:
        paper().updated(data).compile()
    assert needle in str(e.value)


def test_cli_refuses_a_mission_too_long_for_the_run_with_exit_2_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["simulate", "--preset", "mission_square", "--set", "simulation.duration=20", "--out", str(out)])
    assert code == 2 and not out.exists()
    err = capsys.readouterr().err
    assert "simulation.duration >= 35.5" in err


def test_set_changes_one_key_and_bad_set_is_refused(tmp_path, capsys):
    out = tmp_path / "pd"
    assert main(["simulate", "--set", "controller.kind=pd", "--set", "simulation.duration=0.5",
                 "--set", "reference.altitude=2", "--out", str(out), "--no-figures"]) == 0
    s = Scenario.load(out / "scenario.toml")
    assert s.controller.kind == "pd" and s.simulation.duration == 0.5 and s.reference.altitude == 2.0
    for bad, needle in (("controller.kind", "expected KEY=VALUE"), ("vehicle.mass=-1", "vehicle.mass"),
                        ("vehicle.colour=red", "vehicle.colour")):
        assert main(["simulate", "--set", bad, "--out", str(tmp_path / "x")]) == 2
        assert needle in capsys.readouterr().err
        assert not (tmp_path / "x").exists()


def test_scenario_show_lists_the_mission_keys_commented():
    from qmadrc.scenario import show_toml

    text = show_toml(paper())
    for k in missions.MISSION_TABLE.keys:
        assert f"# {k.name} = " in text
    assert Scenario.from_toml(text) == paper()


def test_missions_round_trip_through_toml():
    s = mission_square().updated({"mission": {"profile": "minimum_jerk", "position_controller": "adrc"}})
    assert Scenario.from_toml(s.to_toml()) == s
    assert "[mission]" not in paper().to_toml()


def test_the_shipped_take_off_hover_land_example_holds_its_position_in_the_wind_and_lands():
    """examples/heavier_arm_landing.toml says: take off to 2 m, hover, land, near its start, in the
    paper's wind. Without the mission's position loop the same profile drifts away (the README's
    snippet says by how much): this is what keeps the example's description true."""
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    s = Scenario.load(root / "examples" / "heavier_arm_landing.toml")
    assert s.disturbances.wind  # the paper's wind is on: the claim is about flying in it
    r = engine.run(s.compile(), s)
    x, y, z = r["x"], r["y"], r["z"]
    assert 1.9 < z.max() < 2.15 and z[-1] < 0.01  # climbed to the waypoint, back on the ground
    assert np.hypot(x, y).max() < 1.6 and np.hypot(x[-1], y[-1]) < 1.2

    readme = (root / "README.md").read_text()
    block = re.search(r"```toml\n(\[vehicle\]\nmass = 2\.4\nz_G = 0\.12.*?)```", readme, re.S).group(1)
    free = Scenario.from_toml(block, "README.md")  # the same profile with no position loop
    rf = engine.run(free.compile(), free)
    drift = np.hypot(rf["x"], rf["y"]).max()
    assert 7.7 < drift < 8.7  # "carries it 8.2 m sideways"
    assert np.abs(rf["phi"]).max() < math.radians(3)  # level set-points, not the paper's 5 deg
