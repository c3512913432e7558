"""qmadrc compare, qmadrc animate and the flight-path figures (plots_mission) on real short runs."""

import argparse
import json
import math
import shutil

import numpy as np
import pytest
from matplotlib.figure import Figure
from PIL import Image

from qmadrc import animate as anim
from qmadrc import cli, cli_tools, plots_mission
from qmadrc.compare import MAIN_METRICS, compare, load_run
from qmadrc.errors import ScenarioError
from qmadrc.result import Result


def _cli(argv, monkeypatch):
    """cli.main with the tools registered (register() does nothing once cli.py calls it itself)."""
    orig = cli.build_parser

    def build():
        p = orig()
        sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
        cli_tools.register(sub)
        return p

    monkeypatch.setattr(cli, "build_parser", build)
    return cli.main(argv)


def _tree(folder):
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*"))


@pytest.fixture(scope="module")
def run_dirs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    dirs = {}
    for name, body in (("adrc", '[simulation]\nduration = 1.0\n'),
                       ("pd", '[simulation]\nduration = 1.0\n[controller]\nkind = "pd"\n')):
        scn = root / f"{name}.toml"
        scn.write_text(body)
        d = root / name
        assert cli.main(["simulate", str(scn), "--out", str(d), "--no-figures"]) == 0
        dirs[name] = d
    return dirs


def _md_tables(text):
    """{section: {run label: {column: cell}}} of the markdown tables under '## section' heads."""
    out, sec, head = {}, None, None
    for line in text.splitlines():
        if line.startswith("## "):
            sec, head = line[3:].strip(), None
            out[sec] = {}
        elif sec and line.startswith("|") and not line.startswith("|---"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if head is None:
                head = cells
            else:
                out[sec][cells[0]] = dict(zip(head[1:], cells[1:]))
    return out


def _digits(cell: str) -> int:
    mant = cell.lstrip("-").split("e")[0].replace(".", "").lstrip("0")
    return len(mant)


def _same(cell, value):
    """The table's cell is the value to 4 significant digits (a whole number in full)."""
    if value is None:
        return cell == "-"
    if isinstance(value, list):
        cells = cell.strip("[]").split(", ")
        return len(cells) == len(value) and all(_same(c, v) for c, v in zip(cells, value))
    if isinstance(value, int) or value == 0:
        return cell == str(int(value))
    mag = abs(value)
    return (abs(float(cell) - value) <= 5e-4 * mag * (1 + 1e-9)
            and (_digits(cell) <= 4 or (mag >= 1e3 and "e" not in cell and "." not in cell)))


# --- compare ------------------------------------------------------------------------------------


def test_compare_tables_each_runs_metrics_rounded_and_keeps_them_exact_in_json(run_dirs, tmp_path, monkeypatch):
    out = tmp_path / "cmp"
    rc = _cli(["compare", str(run_dirs["adrc"]), str(run_dirs["pd"]), "--out", str(out), "--labels", "ADRC,PD"],
              monkeypatch)
    assert rc == 0
    tables = _md_tables((out / "metrics.md").read_text())
    numbers = json.loads((out / "metrics.json").read_text())["runs"]
    assert list(numbers) == ["ADRC", "PD"]
    checked = 0
    for label, d in (("ADRC", run_dirs["adrc"]), ("PD", run_dirs["pd"])):
        own = json.loads((d / "metrics.json").read_text())["channels"]
        assert numbers[label]["controller"] == label.lower()
        for ch in ("roll", "pitch", "yaw", "altitude"):
            row = tables[ch][label]
            for m in MAIN_METRICS:
                assert _same(row[m], own[ch][m]), (label, ch, m, row[m], own[ch][m])
                assert numbers[label]["channels"][ch][m] == own[ch][m]
                checked += 1
    assert checked == 2 * 4 * len(MAIN_METRICS)
    # The duration is the scenario's (1 s), not the last sample's time (0.999).
    text = (out / "metrics.md").read_text()
    summary = [ln for ln in text.splitlines() if ln.startswith("| ADRC |") and "adrc" in ln.split("|")[4]]
    assert len(summary) == 1 and summary[0].endswith("| adrc | 1 |"), summary
    assert numbers["ADRC"]["duration_s"] == 1.0
    figs = sorted(p.name for p in (out / "figures").iterdir())
    assert figs == sorted(["roll.png", "pitch.png", "yaw.png", "altitude.png", "top_view.png", "position_error.png"])
    for f in figs:
        assert (out / "figures" / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_compare_tables_landing_and_mission_when_present_and_labels_default_unique(run_dirs, tmp_path):
    a = tmp_path / "x" / "run"
    b = tmp_path / "y" / "run"
    shutil.copytree(run_dirs["adrc"], a)
    shutil.copytree(run_dirs["pd"], b)
    m = json.loads((b / "metrics.json").read_text())
    m["landing"] = {"touchdown_speed": 0.123456789012345, "bounce_count": 2, "max_bounce_height": None,
                    "time_to_rest": 3.5, "landing_error": 0.01}
    m["mission"] = {"waypoints_reached": 4, "leg_times": [1.25, 2.0000000001, 3.0], "max_cross_track_error": 0.2,
                    "rms_position_error": 0.05}
    (b / "metrics.json").write_text(json.dumps(m))
    out = tmp_path / "cmp"
    compare([a, b], out)
    tables = _md_tables((out / "metrics.md").read_text())
    assert set(tables["landing"]) == {"run", "run-2"}
    for sec in ("landing", "mission"):
        for k, v in m[sec].items():
            assert _same(tables[sec]["run-2"][k], v), (sec, k)
            assert all(c == "-" for c in tables[sec]["run"].values())
    numbers = json.loads((out / "metrics.json").read_text())["runs"]
    assert numbers["run-2"]["landing"] == m["landing"] and numbers["run-2"]["mission"] == m["mission"]
    assert "landing" not in numbers["run"]
    assert tables["mission"]["run-2"]["leg_times"] == "[1.25, 2, 3]"  # not 2.0000000001


def test_compare_tables_the_arm_and_payload_events(run_dirs, tmp_path):
    a = tmp_path / "arm"
    shutil.copytree(run_dirs["adrc"], a)
    m = json.loads((a / "metrics.json").read_text())
    m["events"] = [{"time": 0.5, "kind": "grasp", "what": "payload[0] 0.4 kg", "altitude_dip": 0.08259846079297639,
                    "attitude_peak_deg": 0.0, "recovery_time": 3.405000000000001, "peak_control": 23.948905543197906},
                   {"time": 0.8, "kind": "release", "what": "payload[0] 0.4 kg", "altitude_dip": 0.0834,
                    "attitude_peak_deg": 1.25, "recovery_time": None, "peak_control": 23.5}]
    (a / "metrics.json").write_text(json.dumps(m))
    out = tmp_path / "cmp"
    compare([a, run_dirs["pd"]], out, labels=["ARM", "PD"])
    text = (out / "metrics.md").read_text()
    rows = [ln for ln in text.splitlines() if ln.startswith("| ARM | grasp") or ln.startswith("| ARM | release")]
    assert rows == ["| ARM | grasp at 0.5 s | payload[0] 0.4 kg | 0.0826 | 0 | 3.405 | 23.95 |",
                    "| ARM | release at 0.8 s | payload[0] 0.4 kg | 0.0834 | 1.25 | - | 23.5 |"]
    assert "No arm or payload events in: PD." in text
    numbers = json.loads((out / "metrics.json").read_text())["runs"]
    assert numbers["ARM"]["events"] == m["events"] and "events" not in numbers["PD"]


@pytest.mark.slow
def test_compare_refuses_by_name_and_writes_nothing(run_dirs, tmp_path, monkeypatch, capsys):
    a, b = str(run_dirs["adrc"]), str(run_dirs["pd"])
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "notes.txt").write_text("not a run")
    out = tmp_path / "cmp"
    for argv, word in ((["compare", a, str(junk), "--out", str(out)], str(junk)),
                       (["compare", a, str(tmp_path / "missing"), "--out", str(out)], "missing"),
                       (["compare", a, b, "--out", str(out), "--labels", "one"], "--labels"),
                       (["compare", a, b, "--out", str(out), "--labels", "p,p"], "--labels"),
                       (["compare", a, b, "--out", a], "--out")):
        before = _tree(run_dirs["adrc"])
        assert _cli(argv, monkeypatch) == 2, argv
        assert word in capsys.readouterr().err
        assert not out.exists()
        assert _tree(run_dirs["adrc"]) == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".qmadrc")]
    # An output folder inside a run directory is fine.
    inside = run_dirs["pd"] / "comparison"
    try:
        assert _cli(["compare", a, b, "--out", str(inside)], monkeypatch) == 0
        assert (inside / "metrics.md").is_file()
    finally:
        shutil.rmtree(inside, ignore_errors=True)
    with pytest.raises(ScenarioError, match="not a run directory"):
        load_run(junk)


# --- animate -----------------------------------------------------------------------------------


def test_animate_writes_a_gif_of_the_expected_frames(run_dirs, tmp_path, monkeypatch):
    out = tmp_path / "sub" / "run.gif"  # the folder is created
    fps, speed = 10, 0.5
    assert _cli(["animate", str(run_dirs["adrc"]), "--out", str(out), "--fps", str(fps), "--speed", str(speed)],
                monkeypatch) == 0
    res, _ = load_run(run_dirs["adrc"], with_scenario=False)
    n = anim.frame_count(res.t[-1] - res.t[0], fps, speed)
    assert n == math.floor((res.t[-1] - res.t[0]) * fps / speed) + 1 == 20
    with Image.open(out) as im:
        assert im.format == "GIF"
        assert im.n_frames == n
        assert im.info["duration"] == 1000 // fps
    assert [p.name for p in out.parent.iterdir()] == ["run.gif"]  # no temporary file left
    # An existing file is kept unless --force.
    assert _cli(["animate", str(run_dirs["adrc"]), "--out", str(out)], monkeypatch) == 2
    assert _cli(["animate", str(run_dirs["adrc"]), "--out", str(out), "--force", "--fps", "4"], monkeypatch) == 0
    with Image.open(out) as im:
        assert im.n_frames == anim.frame_count(res.t[-1] - res.t[0], 4, 1.0)


def test_animate_refuses_mp4_without_ffmpeg_and_other_bad_input(run_dirs, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(shutil, "which", lambda *a, **k: None)
    run = str(run_dirs["adrc"])
    for argv, word in ((["animate", run, "--out", str(tmp_path / "a.mp4")], "ffmpeg"),
                       (["animate", run, "--out", str(tmp_path / "a.avi")], "--out"),
                       (["animate", run, "--out", str(tmp_path / "a.gif"), "--fps", "0"], "--fps"),
                       (["animate", run, "--out", str(tmp_path / "a.gif"), "--speed", "nan"], "--speed"),
                       (["animate", str(tmp_path), "--out", str(tmp_path / "a.gif")], "not a run directory")):
        assert _cli(argv, monkeypatch) == 2, argv
        assert word in capsys.readouterr().err
        assert list(tmp_path.iterdir()) == []
    res, _ = load_run(run)
    with pytest.raises(ScenarioError, match="ffmpeg"):
        anim.animate(res, tmp_path / "b.mp4")
    assert list(tmp_path.iterdir()) == []


def test_an_interrupted_animation_leaves_nothing_and_keeps_the_old_file(run_dirs, tmp_path):
    res, _ = load_run(run_dirs["adrc"])
    out = tmp_path / "a.gif"
    out.write_bytes(b"old")
    calls = []

    def progress(done, total):
        calls.append((done, total))
        if done == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        anim.animate(res, out, fps=5, progress=progress)
    assert out.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.gif"]
    calls.clear()
    anim.animate(res, out, fps=5, progress=lambda d, t: calls.append((d, t)))
    n = anim.frame_count(res.t[-1] - res.t[0], 5, 1.0)
    assert calls == [(i, n) for i in range(1, n + 1)]


# --- figures and drawing conventions ----------------------------------------------------------


def test_mission_figures_have_their_axes_and_the_top_view_is_x_right_y_up(run_dirs, tmp_path):
    res, _ = load_run(run_dirs["adrc"])
    x, y = res["x"], res["y"]
    assert not np.allclose(x, y)  # a swap would show
    wp = [[0.0, 0.0, 1.0, 0.0], [1.0, 0.5, 2.0, 90.0]]
    fig = plots_mission.fig_trajectory_3d(res, wp, arm_instants=4)
    assert isinstance(fig, Figure)
    assert [ax.name for ax in fig.axes] == ["3d"]
    assert fig.axes[0].get_xlabel() == "x [m]" and fig.axes[0].get_zlabel() == "z [m]"
    top = plots_mission.fig_top_view(res, wp)
    (ax,) = top.axes
    assert ax.name == "rectilinear" and ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"
    (path,) = [ln for ln in ax.get_lines() if ln.get_gid() == "path"]
    assert np.array_equal(path.get_xdata(), x) and np.array_equal(path.get_ydata(), y)
    err = plots_mission.fig_position_error(res)
    assert len(err.axes) == 3
    assert [a.get_ylabel() for a in err.axes] == ["x [m]", "y [m]", "z error [m]"]  # no x_ref, y_ref logged
    z_line = err.axes[2].get_lines()[0]
    assert np.allclose(z_line.get_ydata(), (res["z"] - res["z_ref"]))
    paths = plots_mission.mission_figures(res, wp, tmp_path / "figs")
    assert [p.name for p in paths] == ["trajectory_3d.png", "top_view.png", "position_error.png"]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in paths)


def test_position_error_uses_the_references_when_logged(run_dirs):
    res, _ = load_run(run_dirs["pd"])
    cols = list(res.columns) + ["x_ref", "y_ref", "mission_leg"]
    n = len(res)
    leg = (res.t > 0.5).astype(float)
    data = np.column_stack([res.data, 0.5 * res.t, -0.25 * res.t, leg])
    r2 = Result(data, cols)
    fig = plots_mission.fig_position_error(r2)
    assert [a.get_ylabel() for a in fig.axes] == ["x error [m]", "y error [m]", "z error [m]"]
    assert np.allclose(fig.axes[0].get_lines()[0].get_ydata(), res["x"] - 0.5 * res.t)
    assert np.allclose(fig.axes[1].get_lines()[0].get_ydata(), res["y"] + 0.25 * res.t)
    top = plots_mission.fig_top_view(r2)
    refs = [ln for ln in top.axes[0].get_lines() if ln.get_label().startswith("reference")]
    assert len(refs) == 1 and np.allclose(refs[0].get_xdata(), 0.5 * res.t) and n == len(refs[0].get_ydata())


def test_vehicle_drawing_follows_the_attitude_convention():
    d1 = 0.4
    p = plots_mission.vehicle_points([1.0], [2.0], [3.0], [0.0], [0.0], [0.0], [d1])
    front = p["front"][0, :-1].mean(axis=0)  # the disc's centre
    assert np.allclose(front, [1.45, 2.0, 3.0])
    assert np.allclose(p["arm"][0, -1], [1.0, 2.0, 3.0 - d1 - plots_mission.ARM_TIP_BEYOND_COM])
    assert np.allclose(p["arm_com"][0, 0], [1.0, 2.0, 3.0 - d1])
    # Yaw 90 deg: the front rotor points along +y.
    p = plots_mission.vehicle_points([0.0], [0.0], [0.0], [0.0], [0.0], [math.pi / 2], [d1])
    assert np.allclose(p["front"][0, :-1].mean(axis=0), [0.0, 0.45, 0.0], atol=1e-12)
    # Any attitude: the arm's tip is -(d1 + 0.2) along the body z axis of R = Rz Ry Rx.
    rng = np.random.default_rng(0)
    for phi, th, psi in rng.uniform(-1.0, 1.0, (5, 3)):
        bz = np.array([math.cos(phi) * math.sin(th) * math.cos(psi) + math.sin(phi) * math.sin(psi),
                       math.cos(phi) * math.sin(th) * math.sin(psi) - math.sin(phi) * math.cos(psi),
                       math.cos(phi) * math.cos(th)])
        p = plots_mission.vehicle_points([0.0], [0.0], [0.0], [phi], [th], [psi], [d1])
        assert np.allclose(p["arm"][0, -1], -(d1 + 0.2) * bz)
    # Positive roll tilts the body z axis toward -y, so the hanging arm swings toward +y.
    p = plots_mission.vehicle_points([0.0], [0.0], [0.0], [0.2], [0.0], [0.0], [d1])
    assert p["arm"][0, -1][1] > 0


def test_mp4_goes_through_ffmpeg_when_it_exists(run_dirs, tmp_path, monkeypatch):
    """With a stand-in ffmpeg that stores the raw frames it is piped: the frames arrive, at the
    frame size and count expected, and the file is renamed into place."""
    import sys

    import matplotlib

    fake = tmp_path / "bin" / "ffmpeg"
    fake.parent.mkdir()
    fake.write_text(f"#!{sys.executable}\nimport sys\nopen(sys.argv[-1], 'wb').write(sys.stdin.buffer.read())\n")
    fake.chmod(0o755)
    monkeypatch.setitem(matplotlib.rcParams, "animation.ffmpeg_path", str(fake))
    res, _ = load_run(run_dirs["adrc"])
    out = tmp_path / "out" / "run.mp4"
    out.parent.mkdir()
    anim.animate(res, out, fps=8, speed=1.0)
    n = anim.frame_count(res.t[-1] - res.t[0], 8, 1.0)
    w, h = (round(v * anim.DPI) for v in anim.FIGSIZE)
    assert w % 2 == 0 and h % 2 == 0  # H.264 with yuv420p needs even sizes
    assert out.stat().st_size == n * w * h * 4  # rgba frames
    assert [p.name for p in out.parent.iterdir()] == ["run.mp4"]


def test_waypoints_come_from_the_runs_mission_when_not_given(run_dirs, tmp_path):
    d = tmp_path / "run"
    shutil.copytree(run_dirs["pd"], d)
    m = json.loads((d / "metrics.json").read_text())
    wp = [[0.0, 0.0, 1.0, 0.0], [2.0, 1.0, 1.5, 45.0]]
    m["scenario"]["mission"] = {"waypoints": wp}
    (d / "metrics.json").write_text(json.dumps(m))
    res, _ = load_run(d)
    (line,) = [ln for ln in plots_mission.fig_top_view(res).axes[0].get_lines() if ln.get_label() == "waypoints"]
    assert np.array_equal(line.get_xdata(), [0.0, 2.0]) and np.array_equal(line.get_ydata(), [0.0, 1.0])
    assert not [ln for ln in plots_mission.fig_top_view(load_run(run_dirs["pd"])[0]).axes[0].get_lines()
                if ln.get_label() == "waypoints"]
