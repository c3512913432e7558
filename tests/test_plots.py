"""Tests for qmadrc.plots: every paper figure is written as a real PNG, channels are checked."""

import gc
import os
import warnings

import matplotlib
import numpy as np
import pytest
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure

from qmadrc import engine, plots
from qmadrc.requirements import Requirements
from qmadrc.result import Result
from qmadrc.scenario import fig5, paper

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

EXPECTED = [
    "fig02_ground_effect.png", "fig05_bounce.png",
    "fig06_altitude_state.png", "fig07_altitude_disturbance.png", "fig08_altitude_control.png",
    "fig09_roll_state.png", "fig10_roll_disturbance.png", "fig11_roll_control.png",
    "fig12_pitch_state.png", "fig13_pitch_disturbance.png", "fig14_pitch_control.png",
    "fig15_yaw_state.png", "fig16_yaw_disturbance.png", "fig17_yaw_control.png",
    "overview.png",
]


@pytest.fixture(scope="module")
def runs():
    sc = paper().updated({"simulation": {"duration": 2.0}})
    bs = fig5().updated({"simulation": {"duration": 3.0}})
    return engine.run(sc.compile(), sc), engine.run(bs.compile(), bs)


@pytest.mark.slow
def test_paper_figures_writes_all_pngs(runs, tmp_path):
    res, bounce = runs
    backend = matplotlib.get_backend()
    out = tmp_path / "new" / "figs"  # does not exist yet
    paths = plots.paper_figures(res, bounce, out)
    assert [p.name for p in paths] == EXPECTED
    assert sorted(p.name for p in out.iterdir()) == sorted(EXPECTED)
    for p in paths:
        data = p.read_bytes()
        assert data[:8] == PNG_SIGNATURE, p.name
        assert len(data) > 10_000, f"{p.name} is only {len(data)} bytes"
    assert matplotlib.get_backend() == backend  # the user's backend is left alone


@pytest.mark.slow
def test_a_mission_run_gets_its_own_figures_not_the_papers_figs_2_and_5(tmp_path, monkeypatch, capsys):
    from qmadrc import cli

    scn = tmp_path / "leg.toml"
    scn.write_text('name = "leg"\n[simulation]\nduration = 4.0\n[initial]\nz = 2.0\n'
                   '[mission]\nwaypoints = [[1.0, 0.0, 2.0, 0.0]]\ntakeoff = false\nhold = 0.0\n')
    ran = []
    real = cli._run
    monkeypatch.setattr(cli, "_run", lambda s, *a, **k: (ran.append(s.name), real(s, *a, **k))[1])
    out = tmp_path / "out"
    assert cli.main(["simulate", str(scn), "--out", str(out)]) == 0
    names = sorted(p.name for p in (out / "figures").iterdir())
    assert not set(names) & set(plots.PAPER_ONLY), names  # the paper's ground-effect curve and drop test
    assert {"fig06_altitude_state.png", "overview.png", "trajectory_3d.png", "top_view.png"} <= set(names)
    assert ran == ["leg"]  # and the drop test is not even run
    for name in names:
        assert (out / "figures" / name).read_bytes()[:8] == PNG_SIGNATURE


@pytest.fixture(scope="module")
def pick_and_place_runs():
    from qmadrc import arm
    from qmadrc.metrics import event_metrics
    from qmadrc.scenario import pick_and_place

    out = {}
    for name, s in (("symmetric", pick_and_place()),
                    ("wind", pick_and_place().updated({"disturbances": {"wind": True}}))):
        r = engine.run(s.compile(), s)
        ev = arm.events(s)
        out[name] = (r, ev, event_metrics(r, ev))
    return out


@pytest.mark.slow
def test_the_events_figure_shows_the_recovery_and_no_flat_attitude_row(pick_and_place_runs):
    from qmadrc import plots_arm

    r, ev, m = pick_and_place_runs["symmetric"]
    assert max(x["attitude_peak_deg"] for x in m) == 0.0  # symmetric in roll and pitch
    fig = plots_arm.fig_events(r, ev, m)
    assert len(fig.axes) == len(ev)  # one row: the flat attitude row left out ...
    assert any("Roll and pitch errors stay 0" in t.get_text() for t in fig.texts)  # ... and said so
    # Every column reaches past the recovery its title states (3.4 s after the grasp, 3 s window).
    for ax, x in zip(fig.axes, m):
        assert x["recovery_time"] is not None
        shown = max(float(np.max(ln.get_xdata())) for ln in ax.get_lines() if ln.get_label() == "z - z_ref")
        assert shown >= x["recovery_time"], (x["kind"], shown, x["recovery_time"])
        assert f"back in {x['recovery_time']:.2f} s" in ax.get_title()
    assert max(x["recovery_time"] for x in m) > 3.0  # so the old 3 s window cut it off
    _check_layout(fig)
    # With wind the attitude moves: the row is drawn, with data.
    r, ev, m = pick_and_place_runs["wind"]
    fig = plots_arm.fig_events(r, ev, m)
    assert len(fig.axes) == 2 * len(ev)
    assert any(ln.get_label() == "phi - phi_ref" for ln in fig.axes[1].get_lines())
    _check_layout(fig)


# --- the arm's chain (revolute_arm_grasp) ------------------------------------------------------


@pytest.fixture(scope="module")
def revolute_run():
    from qmadrc.scenario import revolute_arm_grasp

    s = revolute_arm_grasp()
    r = engine.run(s.compile(log_every=10), s)
    r.scenario = s
    return r


def test_the_revolute_arm_preset_is_the_example_and_a_two_joint_chain():
    from pathlib import Path

    from qmadrc.scenario import PRESETS, Scenario, revolute_arm_grasp

    s = PRESETS["revolute_arm_grasp"]()
    assert s == revolute_arm_grasp() == Scenario.load(Path(__file__).parents[1] / "examples" / "revolute_arm_grasp.toml")
    assert s.plant.model == "rigid_body" and s.disturbances.wind.enabled  # the paper's wind
    assert [lk.joint for lk in s.arm.link] == ["revolute", "revolute"] and s.arm.shape == "minimum_jerk"
    assert [p.mass for p in s.payloads] == [0.3]


def _line(ax, label):
    (ln,) = [ln for ln in ax.get_lines() if ln.get_label() == label]
    return ln


@pytest.mark.slow
def test_the_chain_figure_draws_the_joints_in_degrees_and_the_tip_and_com_from_the_hub(revolute_run, tmp_path):
    from qmadrc import arm, plots_arm

    r = revolute_run
    assert plots_arm.chain_joints(r) == ["revolute", "revolute"]
    fig = plots_arm.fig_chain(r, arm.events(r.scenario))
    a_q, a_tip, a_com, _ = fig.axes
    # The profiles' end points, in degrees (the log holds rad).
    assert _line(a_q, "q1 (revolute)").get_ydata()[-1] == pytest.approx(90.0, abs=1e-9)
    assert _line(a_q, "q2 (revolute)").get_ydata()[-1] == pytest.approx(-90.0, abs=1e-9)
    assert "[deg]" in a_q.get_ylabel()
    # Held out: the upper link (0.2 m, 5 cm below the hub) horizontal along body y, the forearm
    # (0.25 m) hanging; the vehicle within 3 deg of level, so in world axes nearly the same.
    ty, tz = _line(a_tip, "tip y - y_O").get_ydata()[-1], _line(a_tip, "tip z - z_O").get_ydata()[-1]
    assert abs(ty - 0.2) < 0.02 and abs(tz - (-0.05 - 0.25)) < 0.02, (ty, tz)
    # Before the grasp the tip hangs straight down, 0.5 m below the hub.
    assert _line(a_tip, "tip z - z_O").get_ydata()[0] == pytest.approx(-0.5, abs=1e-12)
    # The system's CoM: the links' and the payload's first moments over the 2.15 kg.
    cy = (0.15 * 0.1 + 0.1 * 0.2 + 0.3 * 0.2) / 2.15
    assert _line(a_com, "CoM y - y_O").get_ydata()[-1] == pytest.approx(100 * cy, abs=0.3)
    _check_layout(fig)
    paths = plots_arm.arm_figures(r, arm.events(r.scenario), None, tmp_path)
    assert [p.name for p in paths] == ["arm.png", "events.png"]


@pytest.mark.slow
def test_the_paper_plants_arm_keeps_its_own_figure(pick_and_place_runs):
    from qmadrc import plots_arm

    r, ev, _ = pick_and_place_runs["symmetric"]
    assert plots_arm.chain_joints(r) is None  # the paper plant logs no chain
    with pytest.raises(ValueError, match="fig_arm"):
        plots_arm.fig_chain(r, ev)
    assert [ax.get_ylabel() for ax in plots_arm.fig_arm(r, ev).axes] == [
        "d1 [m]", "m [kg]", "z_G [m]", "inertia [kg m^2]"]


@pytest.mark.slow
def test_the_animation_draws_the_chain_from_the_hub_through_the_joints_to_the_tip(revolute_run):
    from qmadrc.figures import animate
    from qmadrc.figures.plots_mission import rotation

    r = revolute_run
    fig, built, n, update = animate._build(r, 2.0, 2.0)
    ax = fig.axes[0]
    arm_line, joints, load = (_line(ax, k) for k in ("arm", "arm points", "payload"))
    t = np.asarray(r.t)
    for i in (0, n - 1):
        update(i)
        j = min(np.searchsorted(t, i * 1.0 + 1e-9, side="right") - 1, len(t) - 1)
        pts = np.array(arm_line.get_data_3d()).T
        hub = np.array([r["x"][j], r["y"][j], r["z"][j]])
        assert pts.shape == (4, 3)  # hub, joint 1, joint 2, tip
        assert np.allclose(pts[0], hub, atol=1e-12)
        # Joint 1 is 5 cm below the hub along the body's z axis (the vehicle drawn enlarged).
        scale = np.linalg.norm(pts[1] - hub) / 0.05
        bz = rotation(r["phi"][j], r["theta"][j], r["psi"][j])[:, 2]
        assert np.allclose(pts[1], hub - 0.05 * scale * bz, atol=1e-12)
        tip = np.array([r["tip_x"][j], r["tip_y"][j], r["tip_z"][j]])  # the plant's, logged
        assert np.allclose(pts[-1], hub + scale * (tip - hub), atol=1e-9), (pts[-1], tip)
        assert np.array(joints.get_data_3d()).shape == (3, 2)
        held = r["payload"][j] > 0
        assert held == (i > 0)  # grasped at 5 s
        ld = np.array(load.get_data_3d()).T
        assert (np.allclose(ld, [pts[-1]]) if held else ld.size == 0)
    with warnings.catch_warnings():  # matplotlib's notice that the animation was never saved: it need not be
        warnings.simplefilter("ignore")
        del built
        gc.collect()


def test_channel_figures_return_figures(runs):
    res, bounce = runs
    for ch in plots.CHANNELS:
        for make in (plots.fig_state, plots.fig_disturbance, plots.fig_control):
            fig = make(res, ch)
            assert isinstance(fig, Figure)
            title = fig.axes[0].get_title()
            assert title.startswith("Fig. "), title
            # a caption naming the scenario sits at the bottom
            assert any("scenario 'paper'" in t.get_text() for t in fig.texts)
    assert isinstance(plots.fig_ground_effect(res.scenario), Figure)
    assert isinstance(plots.fig_bounce(bounce), Figure)


def test_angles_in_degrees(runs):
    res, _ = runs
    ax = plots.fig_state(res, "roll").axes[0]
    assert "[deg]" in ax.get_ylabel()
    ymax = max(line.get_ydata().max() for line in ax.get_lines())
    assert ymax > 4.0  # 5 deg reference, plotted in degrees, not 0.087 rad


@pytest.mark.parametrize("make", [plots.fig_state, plots.fig_disturbance, plots.fig_control])
def test_unknown_channel(runs, make):
    res, _ = runs
    with pytest.raises(ValueError) as e:
        make(res, "thrust")
    msg = str(e.value)
    assert "'thrust'" in msg
    for ch in ("roll", "pitch", "yaw", "altitude"):
        assert ch in msg


# --- captions ------------------------------------------------------------------------------


def _caption(fig):
    return " ".join(t.get_text() for t in fig.texts).replace("\n", " ")


def _with_scenario(res, scenario):
    """The same logged signals, labelled as coming from ``scenario`` (plots read only labels from it)."""
    return Result(res.data, res.columns, scenario=scenario)


@pytest.mark.slow
def test_caption_paper_gains(runs):
    res, bounce = runs
    cap = _caption(plots.fig_state(res, "altitude"))
    assert "scenario 'paper'" in cap and "(Table 2 gains)" in cap
    assert "29.5659, 2907, 3000" in cap and "kp = 10.5246, kd = 9.5557" in cap
    assert "Table 2 gains" in _caption(plots.fig_overview(res))
    bcap = _caption(plots.fig_bounce(bounce))
    assert "scenario 'fig5'" in bcap and "no controller" in bcap
    assert "Table 2" not in bcap and "kp" not in bcap  # open loop: no gains


def test_caption_names_the_scenario_and_its_own_gains(runs):
    res, _ = runs
    sc = paper().updated({"name": "my-gains", "controller": {"eso_gains": [60, 1200, 8000],
                                                             "kp": {"altitude": 9.0}, "kd": {"altitude": 6.0}}})
    other = _with_scenario(res, sc)
    cap = _caption(plots.fig_state(other, "altitude"))
    assert "scenario 'my-gains'" in cap
    assert "scenario 'paper'" not in cap
    assert "60, 1200, 8000" in cap and "kp = 9, kd = 6" in cap
    assert "Table 2 gains" not in cap
    # the roll channel kept Table 2's PD gains, but not its ESO gains
    roll = _caption(plots.fig_control(other, "roll"))
    assert "kp = 90.3979, kd = 19.6321" in roll and "Table 2 gains" not in roll
    assert "PD gains as in Table 2" in roll
    ov = _caption(plots.fig_overview(other))
    assert "my-gains" in ov and "altitude 9, 6" in ov and "Table 2 gains" not in ov
    # a PD run has no observer gains
    pd = _caption(plots.fig_state(_with_scenario(res, paper().updated({"name": "pd-run",
                                                                       "controller": {"kind": "pd"}})), "roll"))
    assert "pd-run" in pd and "PD" in pd and "ESO" not in pd and "p1" not in pd
    # no scenario: no invented gains
    none = _caption(plots.fig_state(Result(res.data, res.columns), "roll"))
    assert "unknown" in none and "Table 2" not in none


# --- Fig. 8 thrust limit -------------------------------------------------------------------------


def _hlines(ax):
    """y of every horizontal line spanning the axes (axhline) in ``ax``."""
    out = []
    for line in ax.get_lines():
        x, y = np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)
        if len(y) == 2 and y[0] == y[1] and list(x) == [0.0, 1.0]:
            out.append(float(y[0]))
    return out


def test_fig8_draws_the_scenario_thrust_limit(runs):
    res, _ = runs
    ax = plots.fig_control(res, "altitude").axes[0]
    limit = res.scenario.vehicle.max_thrust
    assert limit == pytest.approx(49.0)
    assert any(v == pytest.approx(limit) for v in _hlines(ax))
    # drawn from the scenario, not hard-coded
    slow = _with_scenario(res, paper().updated({"vehicle": {"omega_max": 600.0}}))
    ax = plots.fig_control(slow, "altitude").axes[0]
    assert any(v == pytest.approx(4 * 2.5e-5 * 600.0**2) for v in _hlines(ax))
    assert not any(v == pytest.approx(49.0) for v in _hlines(ax))
    lo, hi = ax.get_ylim()
    assert lo < 36.0 < hi


# --- difference panels ---------------------------------------------------------------------------


def _line_matching(ax, x, y):
    for line in ax.get_lines():
        lx, ly = np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)
        if lx.shape == x.shape and np.array_equal(lx, x) and np.allclose(ly, y, rtol=0, atol=1e-12):
            return line
    return None


@pytest.mark.parametrize("ch", plots.CHANNELS)
def test_state_figure_has_an_estimation_error_panel(runs, ch):
    res, _ = runs
    sym = {"altitude": "z", "roll": "phi", "pitch": "theta", "yaw": "psi"}[ch]
    k = 1.0 if ch == "altitude" else 180.0 / np.pi
    fig = plots.fig_state(res, ch)
    assert len(fig.axes) == 2
    main, err = fig.axes
    assert len(res) <= plots._MAX_POINTS  # short run: drawn sample for sample
    expected = (res[f"{sym}_hat"] - res[sym]) * k
    assert _line_matching(err, res.t, expected) is not None
    assert np.abs(expected).max() > 0  # a real difference, which the main panel cannot show
    assert err.get_shared_x_axes().joined(err, main)
    assert "[m]" in err.get_ylabel() if ch == "altitude" else "[deg]" in err.get_ylabel()
    lo, hi = err.get_ylim()
    assert lo <= expected.min() and hi >= expected.max()  # the whole error in view


@pytest.mark.parametrize("ch", plots.CHANNELS)
def test_control_figure_has_a_difference_panel(runs, ch):
    res, _ = runs
    u = {"altitude": "U1", "roll": "U2", "pitch": "U3", "yaw": "U4"}[ch]
    fig = plots.fig_control(res, ch)
    main, diff = fig.axes
    expected = res[f"{u}_cmd"] - res[u]
    assert _line_matching(diff, res.t, expected) is not None
    # the paper's run saturates at the start on every channel: shaded on both panels
    assert np.abs(expected).max() > 1e-3
    for ax in (main, diff):
        assert any(isinstance(c, PolyCollection) for c in ax.collections)


@pytest.mark.slow
def test_overview_has_the_difference_panels(runs):
    res, _ = runs
    fig = plots.fig_overview(res)
    assert len(fig.axes) == 4 * 5  # per channel: state + error, disturbance, control + difference
    titles = [ax.get_title() for ax in fig.axes if ax.get_title()]
    assert len(titles) == 12 and all(t.startswith("Fig. ") for t in titles)


# --- decimation ----------------------------------------------------------------------------------


def test_decimation_keeps_spikes_and_caps_points():
    t = np.linspace(0.0, 100.0, 100_001)
    y = np.sin(t)
    y[12_345] = 50.0
    y[67_890] = -40.0
    td, yd = plots._decimate(t, y)
    assert len(td) <= plots._MAX_POINTS + 2
    assert yd.max() == 50.0 and yd.min() == -40.0
    assert td[0] == t[0] and td[-1] == t[-1]
    assert np.all(np.diff(td) > 0)
    assert np.array_equal(np.interp(td, t, y), yd)  # only original samples
    short = np.arange(10.0)
    assert plots._decimate(short, short)[1] is not None and len(plots._decimate(short, short)[0]) == 10


def test_long_runs_are_drawn_decimated():
    sc = paper().updated({"simulation": {"duration": 6.0}})
    res = engine.run(sc.compile(), sc)
    assert len(res) > plots._MAX_POINTS
    for make in (plots.fig_state, plots.fig_disturbance, plots.fig_control):
        for ax in make(res, "roll").axes:
            assert all(len(line.get_xdata()) <= plots._MAX_POINTS + 2 for line in ax.get_lines())


# --- layout --------------------------------------------------------------------------------------


def _check_layout(fig):
    """Every axes with its labels and title inside the figure; no two axes' decorations, nor the
    caption, overlapping."""
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    W, H = fig.bbox.width, fig.bbox.height
    boxes = [ax.get_tightbbox(r) for ax in fig.axes if ax.get_visible()]
    for b in boxes:
        assert b.x0 >= -1 and b.y0 >= -1 and b.x1 <= W + 1 and b.y1 <= H + 1, (b, W, H)
    texts = [t.get_window_extent(r) for t in fig.texts if t.get_text()]
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:] + texts:
            inter = min(a.x1, b.x1) - max(a.x0, b.x0), min(a.y1, b.y1) - max(a.y0, b.y0)
            assert min(inter) <= 1.0, (a, b)


@pytest.mark.slow
def test_layout_without_overlaps(runs):
    res, bounce = runs
    _check_layout(plots.fig_ground_effect(res.scenario))
    _check_layout(plots.fig_bounce(bounce))
    for ch in plots.CHANNELS:
        for make in (plots.fig_state, plots.fig_disturbance, plots.fig_control):
            _check_layout(make(res, ch))
    _check_layout(plots.fig_overview(res))


# --- tuning figures ------------------------------------------------------------------------------


@pytest.mark.slow
def test_requirements_figure_units_and_allowed_band(runs):
    res, _ = runs
    segs = Requirements.load("paper").segments(paper())  # the bounds of the 10 s experiment
    fig = plots.fig_requirements(res, res, segs, "t")
    labels = {ax.get_ylabel(): ax for ax in fig.axes if ax.get_visible()}
    for lab in ("z [m]", "phi [deg]", "U1_cmd [N]", "U2_cmd [N]", "U4_cmd [N m]"):
        assert lab in labels, sorted(labels)
    # altitude: between 4 and 7 s the band is [80 % of the step, 110 %] = [4, 5.5] m
    band = [c for c in labels["z [m]"].collections if c.get_label() == "allowed band"]
    assert len(band) == 1
    paths = band[0].get_paths()

    def inside(x, y):
        return any(p.contains_point((x, y)) for p in paths)

    assert inside(5.0, 4.5) and inside(5.0, 5.4)
    assert not inside(5.0, 3.5) and not inside(5.0, 5.7)
    # |U2_cmd| <= 1: the band spans -1..1
    band = [c for c in labels["U2_cmd [N]"].collections if c.get_label() == "allowed band"][0]
    assert any(p.contains_point((5.0, -0.9)) for p in band.get_paths())
    assert not any(p.contains_point((5.0, 1.05)) for p in band.get_paths())
    # a diverged run (None) is left out, the figure still drawn
    for before, after in ((None, res), (res, None), (None, None)):
        f = plots.fig_requirements(before, after, segs)
        assert any("diverged" in t.get_text() for t in f.texts)
        f.canvas.draw()
    _check_layout(fig)


def _history(objectives, constraints):
    return [{"iteration": i, "objective": f, "max_constraint": c}
            for i, (f, c) in enumerate(zip(objectives, constraints))]


def test_difference_panels_draw_round_off_as_zero_not_as_a_solid_block():
    # Pitch never saturates here: commanded - applied is the mixer's round-off, up to 7e-16 N m.
    s = paper().updated({"simulation": {"duration": 2.0}, "initial": {"z": 5.0},
                         "reference": {"roll_deg": 1.0, "pitch_deg": 1.0, "yaw_deg": 1.0}})
    r = engine.run(s.compile(), s)
    raw = r["U3_cmd"] - r["U3"]
    assert 0 < np.abs(raw).max() < 1e-12
    fig = plots.fig_control(r, "pitch")
    diff = fig.axes[1]
    lo, hi = diff.get_ylim()
    assert hi >= 1e-6 * (1 + np.abs(r["U3"]).max()) and lo <= -1e-6  # not autoscaled to 1e-15
    line = [ln for ln in diff.get_lines() if "commanded" in str(ln.get_label())][0]
    assert not np.any(line.get_ydata()) and "round-off" in line.get_label()
    assert any("below round-off" in t.get_text() and "drawn as 0" in t.get_text() for t in fig.texts)
    _check_layout(fig)
    # A real saturation still shows, whole (roll saturates at the start).
    roll = plots.fig_control(r, "roll").axes[1]
    line = [ln for ln in roll.get_lines() if "commanded" in str(ln.get_label())][0]
    sat = np.abs(r["U2_cmd"] - r["U2"])
    assert np.max(np.abs(line.get_ydata())) == pytest.approx(sat.max()) and roll.get_ylim()[1] >= sat.max()
    # The estimate - true panel: a round-off error keeps a y-range of 1e-9 of the state's size.
    fig = Figure()
    ax = fig.add_subplot()
    t = np.linspace(0, 1, 200)
    plots._difference_panel(ax, t, 1e-15 * np.sin(50 * t), 200, "C3", "e", "e", None, floor=1e-9)
    assert ax.get_ylim()[1] >= 1e-9 and ax.get_ylim()[0] <= -1e-9


@pytest.mark.slow
def test_convergence_symlog_and_infinite_objectives():
    inf = float("inf")
    h = _history([20.0, inf, 5.0, inf, 3.0, 2.5], [1.9, 1000.0, 0.3, 1000.0, 0.01, 1e-5])
    fig = plots.fig_convergence(h)
    a1, a2 = fig.axes
    assert a2.get_yscale() == "symlog"
    # the final 1e-5 sits well clear of 0 on the axis
    y0 = a2.transData.transform((0.0, 0.0))[1]
    y1 = a2.transData.transform((0.0, 1e-5))[1]
    assert y1 - y0 > 10.0
    assert a2.get_ylim()[1] >= 1000.0  # diverged designs (1000) in view, not clipped
    # the infinite objectives are marked at their iterations
    marks = [ln for ln in a1.get_lines() if "infinite" in str(ln.get_label())]
    assert len(marks) == 1 and list(marks[0].get_xdata()) == [1.0, 3.0]
    assert a1.get_yscale() == "log"
    assert "[-]" in a1.get_ylabel()
    _check_layout(fig)
    # all finite, all infinite, and empty histories draw
    for hh in (_history([3.0, 2.0], [0.5, -0.2]), _history([inf, inf], [1000.0, 1000.0]), []):
        plots.fig_convergence(hh).canvas.draw()


def test_convergence_marks_the_design_returned_not_the_last_iterate():
    # As a search that ended with an iterate above the tolerance, having found a feasible design earlier.
    h = _history([20.0, 9.0, 4.0, 3.1, 3.0], [2.0, 0.1, 1e-3, 3.5e-6, 1.12e-4])
    for i, row in enumerate(h):
        row["best_objective"] = [20.0, 9.0, 4.0, 3.1, 3.1][i]
    final = {"objective": 3.1, "max_constraint": 3.5e-6, "feasible": True}
    req = Requirements.load("paper")
    fig = plots.fig_convergence(h, final=final, requirements=req)
    a1, a2 = fig.axes
    for ax, y in ((a1, 3.1), (a2, 3.5e-6)):
        star = [ln for ln in ax.get_lines() if str(ln.get_label()).startswith("returned design")]
        assert len(star) == 1 and list(star[0].get_xdata()) == [3.0] and list(star[0].get_ydata()) == [y]
        assert "feasible" in star[0].get_label() and "INFEASIBLE" not in star[0].get_label()
    texts = " ".join(t.get_text() for t in fig.texts + a2.texts)
    assert "final" not in texts and "0.000112" not in texts
    # The caption gives the set's units (SDO's: the signals' own), not the old normalised ones.
    assert "own SI units" in texts and "units of the step" not in texts
    assert not [p for p in a2.patches if "tolerance" in str(p.get_label())]  # no one-tolerance "met" band
    _check_layout(fig)
    # Without final, the history's best_objective still finds it (feasibility then unknown).
    star = [ln for ln in plots.fig_convergence(h).axes[1].get_lines() if str(ln.get_label()).startswith("returned")]
    assert list(star[0].get_xdata()) == [3.0] and list(star[0].get_ydata()) == [3.5e-6]


def test_feasibility_tolerance_matches_tuning():
    from qmadrc.tuning import FEASIBILITY_TOL

    assert plots._FEASIBILITY_TOL == FEASIBILITY_TOL


@pytest.mark.slow
def test_paper_figures_in_worker_processes_are_the_same_files(runs, tmp_path):
    """Drawn by two worker processes (or in this one, returned pending), every file is the one
    the serial drawing writes, byte for byte; a worker that fails leaves its figures to this
    process."""
    res, bounce = runs
    serial = plots.paper_figures(res, bounce, tmp_path / "serial")
    want = {p.name: p.read_bytes() for p in serial}
    parallel = plots.paper_figures(res, bounce, tmp_path / "parallel", workers=2)
    assert [p.name for p in parallel] == EXPECTED
    assert {p.name: p.read_bytes() for p in parallel} == want
    pending = plots.paper_figures(res, bounce, tmp_path / "pending", workers=2, wait=False)
    assert isinstance(pending, plots.PendingFigures)
    assert {p.name: p.read_bytes() for p in pending.wait()} == want
    with pytest.raises(ValueError, match="workers"):
        plots.paper_figures(res, bounce, tmp_path / "bad", workers=0)


@pytest.mark.slow
def test_a_failing_worker_leaves_its_figures_to_the_parent(runs, tmp_path, monkeypatch):
    import os

    res, bounce = runs
    monkeypatch.setattr(plots, "_draw_in_child", lambda jobs, out: os._exit(3))
    paths = plots.paper_figures(res, bounce, tmp_path / "figs", workers=2)
    assert [p.name for p in paths] == EXPECTED
    assert all(p.read_bytes()[:8] == PNG_SIGNATURE for p in paths)


@pytest.mark.slow
def test_the_figure_process_draws_the_same_files_or_leaves_them_to_this_one(runs, tmp_path, monkeypatch):
    """qmadrc simulate's process forked before the runs: the same bytes as drawn here; if it
    fails, or the runs cannot be handed over, wait() draws them here; stopped before the runs,
    it ends."""
    import os

    from qmadrc import _figproc

    res, bounce = runs
    want = {p.name: p.read_bytes() for p in plots.paper_figures(res, bounce, tmp_path / "serial")}
    class Unpicklable:
        def __reduce__(self):
            raise TypeError("not picklable")

    odd = Result(res.data, res.columns, res.scenario)
    odd.extra = Unpicklable()
    for name, serve, run in (("forked", _figproc._serve, res), ("failed", lambda *args: os._exit(1), res),
                             ("unpicklable", _figproc._serve, odd)):
        monkeypatch.setattr(_figproc, "_serve", serve)
        proc = _figproc.FigureProcess()
        try:
            proc.draw(run, bounce, tmp_path / name)
            proc.wait()
        finally:
            proc.stop()
        assert {p.name: p.read_bytes() for p in (tmp_path / name).iterdir()} == want, name
    monkeypatch.undo()
    proc = _figproc.FigureProcess()
    pid = proc._pid
    proc.stop()
    from qmadrc import speedups

    if pid is None:  # no fork where it is unsafe (numba's workers already started by an earlier test)
        assert not speedups.fork_safe()
        return
    with pytest.raises(ChildProcessError):
        os.waitpid(pid, 0)


def test_split_balances_the_drawing_cost():
    jobs = [(f"f{i}", None, c) for i, c in enumerate([1.5, 1, 1, 0.8, 1, 1, 0.8, 1, 1, 0.8, 1, 1, 0.8, 1, 8])]
    groups = plots._split(jobs, 2)
    loads = [sum(j[2] for j in g) for g in groups]
    assert sorted(j for g in groups for j in g) == sorted(jobs)
    assert max(loads) - min(loads) <= 1.5
    assert all([j[0] for j in g] == sorted((j[0] for j in g), key=lambda n: int(n[1:])) for g in groups)


def test_the_returned_design_star_shows_whole_at_the_edge_of_the_constraint_axis():
    # The returned design is the iterate with the smallest constraint (-5.39e-5, as a tune found),
    # others reach 1000 (diverged designs): the star sits at the bottom of the symlog axis.
    h = _history([50.0, 20.0, 9.0, 4.0, 3.5], [1000.0, 2.0, 0.1, -5.39e-5, 1e-3])
    for i, row in enumerate(h):
        row["best_objective"] = [50.0, 20.0, 9.0, 4.0, 4.0][i]
    fig = plots.fig_convergence(h, final={"objective": 4.0, "max_constraint": -5.39e-5, "feasible": True},
                                requirements=Requirements.load("paper"))
    fig.canvas.draw()
    a2 = fig.axes[1]
    (star,) = [ln for ln in a2.get_lines() if str(ln.get_label()).startswith("returned design")]
    x, y = a2.transData.transform((star.get_xdata()[0], star.get_ydata()[0]))
    half = star.get_markersize() / 2.0 * fig.dpi / 72.0
    box = a2.get_window_extent()
    assert box.y0 <= y - half and y + half <= box.y1
