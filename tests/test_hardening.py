"""Hostile inputs and output folders: each case refused by
name with exit 2 and nothing written, or handled as documented."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

from qmadrc import engine
from qmadrc.cli import main
from qmadrc.errors import ScenarioError, ScenarioWarning, SimulationDiverged
from qmadrc.scenario import MAX_LOG_BYTES, Scenario, paper, show_toml

SHORT = "[simulation]\nduration = 0.2\n"


def write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return code, out, err


# --- scenario files that are not scenario files --------------------------------------------


@pytest.mark.parametrize("content", [b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", "name = 'x'\n".encode("utf-16"),
                                     bytes(range(256))], ids=["png", "utf16", "binary"])
def test_a_file_that_is_not_utf8_text_is_refused_by_name(tmp_path, capsys, content):
    f = tmp_path / "s.toml"
    f.write_bytes(content)
    code, _, err = run_cli(capsys, "simulate", str(f), "--out", str(tmp_path / "out"), "--no-figures")
    assert code == 2
    assert "is not UTF-8 text" in err and "s.toml" in err
    assert not (tmp_path / "out").exists()


def test_a_utf8_file_with_a_byte_order_mark_is_read():
    assert Scenario.from_toml("\ufeffname = 'bom'\n".encode("utf-8").decode("utf-8-sig")).name == "bom"


def test_a_directory_as_the_scenario_file_is_refused_as_a_directory(tmp_path, capsys):
    d = tmp_path / "scn.toml"
    d.mkdir()
    code, _, err = run_cli(capsys, "scenario", "check", str(d))
    assert code == 2 and "is a directory" in err


def test_deep_nesting_is_a_named_error_not_a_recursion_error():
    with pytest.raises(ScenarioError, match="nested too deeply"):
        Scenario.from_toml("x = " + "[" * 5000 + "]" * 5000)


# --- combinations refused before the run ----------------------------------------------------


def test_a_log_that_cannot_fit_in_memory_is_refused_up_front_with_the_way_out(tmp_path, capsys, monkeypatch):
    def no_run(*a, **k):
        raise AssertionError("the run started: the log's size must be refused before it")

    monkeypatch.setattr(engine, "run", no_run)
    f = write(tmp_path / "s.toml", "[simulation]\nduration = 2e4\n")
    code, _, err = run_cli(capsys, "simulate", str(f), "--out", str(tmp_path / "out"), "--no-figures")
    assert code == 2
    assert "GiB" in err and "simulation.log_every >= " in err and "metrics only" in err
    need = 20_000_000 * engine.NCOL * 8
    fit = -(-need // MAX_LOG_BYTES)
    assert f"simulation.log_every >= {fit}" in err
    assert not (tmp_path / "out").exists()
    # The way out it names works: with that log_every the scenario compiles.
    s = Scenario.load(f).updated({"simulation": {"log_every": fit}})
    assert s.compile().log_every == fit


def test_a_vehicle_that_cannot_hover_is_refused_naming_mass_and_both_thrusts(tmp_path, capsys):
    f = write(tmp_path / "s.toml", "[vehicle]\nmass = 6.0\n")
    code, _, err = run_cli(capsys, "scenario", "check", str(f))
    assert code == 2
    assert "vehicle.mass" in err and "58.86 N" in err and "49 N" in err
    # The bound is the thrust available: just below it the same vehicle is accepted.
    v = paper().vehicle
    ok_mass = 0.999 * v.max_thrust / v.g
    Scenario.from_dict({"vehicle": {"mass": ok_mass}, "simulation": {"duration": 0.1}}).compile()
    # Open loop commands U1 itself: a drop test of a heavy vehicle is a legitimate run.
    Scenario.from_dict({"vehicle": {"mass": 6.0}, "controller": {"kind": "off"}}).compile()


def test_an_altitude_set_point_below_the_ground_is_refused_naming_the_key(capsys, tmp_path):
    with pytest.raises(ScenarioError, match=r"reference\.altitude = -1 m is below the ground"):
        Scenario.from_dict({"reference": {"altitude": -1.0}}).compile()
    with pytest.raises(ScenarioError, match=r"reference\.altitude_profile\[1\]\[1\]"):
        Scenario.from_dict({"reference": {"altitude_profile": [[0, 0], [1, -0.5], [2, 1]]}}).compile()
    # Without ground contact there is no ground to be below.
    Scenario.from_dict({"reference": {"altitude": -1.0}, "disturbances": {"ground_contact": False},
                        "simulation": {"duration": 0.1}}).compile()


def test_a_run_shorter_than_one_control_period_is_refused():
    with pytest.raises(ScenarioError, match="simulation.duration = 0.0001 s is shorter than one control period"):
        Scenario.from_dict({"simulation": {"duration": 1e-4}}).compile()
    with pytest.raises(ScenarioError, match="simulation.duration"):
        Scenario.from_dict({"simulation": {"duration": 0.999}, "controller": {"rate_hz": 1.0}}).compile()
    assert Scenario.from_dict({"simulation": {"duration": 1e-3}}).compile().n_steps == 1


def test_the_step_budget_is_refused_up_front_and_can_be_raised():
    big = {"simulation": {"duration": 1e5, "log_every": 10**6}, "controller": {"rate_hz": 1e6}}
    with pytest.raises(ScenarioError, match=r"1e\+11 plant steps, beyond simulation.max_steps"):
        Scenario.from_dict(big).compile()
    many_sub = {"simulation": {"duration": 1e4, "substeps": 1000, "log_every": 10**6}}
    with pytest.raises(ScenarioError, match="simulation.max_steps"):
        Scenario.from_dict(many_sub).compile()
    # Overridable: a budget raised far enough compiles (it is not run here).
    Scenario.from_dict({"simulation": {**many_sub["simulation"], "max_steps": 10**10}}).compile()


def test_a_profile_running_past_the_end_warns_and_is_recorded(tmp_path, capsys):
    s = Scenario.from_dict({"reference": {"altitude_profile": [[0, 0], [0.1, 1], [2, 1]]},
                            "simulation": {"duration": 0.5}})
    with pytest.warns(ScenarioWarning, match=r"reference.altitude_profile runs to 2 s, past simulation.duration"):
        s.compile()
    f = write(tmp_path / "s.toml", s.to_toml())
    code, _, err = run_cli(capsys, "simulate", str(f), "--out", str(tmp_path / "out"), "--no-figures")
    assert code == 0 and "qmadrc: warning: reference.altitude_profile runs to 2 s" in err
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert len(m["warnings"]) == 1 and "past simulation.duration" in m["warnings"][0]
    # A profile that ends in time draws none.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        paper().compile()


def test_settings_without_effect_are_printed_and_recorded_as_warnings(tmp_path, capsys):
    # One rule for every setting the run never uses: valid, warned of, listed in metrics.json.
    f = write(tmp_path / "s.toml", "[simulation]\nduration = 0.5\n[plant]\naero_at = \"hub\"\n"
              "[[gust]]\naxis = \"x\"\namplitude = 1.0\nstart = 0.6\nduration = 1.0\n"
              "[[fault]]\nkind = \"rotor_efficiency\"\nrotor = 2\nefficiency = 0.5\nstart = 0.5\n"
              "[[payload]]\nmass = 0.1\ngrasp_time = 0.2\nrelease_time = 0.7\n")
    code, _, err = run_cli(capsys, "simulate", str(f), "--out", str(tmp_path / "out"), "--no-figures")
    assert code == 0
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    heads = sorted(w.split(" ")[0] for w in m["warnings"])
    assert heads == ["fault[0].start", "gust[0].start", "payload[0].release_time", "plant.aero_at"]
    for w in m["warnings"]:
        assert f"qmadrc: warning: {w}" in err


# --- output folders ----------------------------------------------------------------------------


@pytest.fixture()
def short(tmp_path):
    return write(tmp_path / "short.toml", SHORT)


def test_out_an_existing_file_is_refused_before_the_run(tmp_path, capsys, short, monkeypatch):
    f = write(tmp_path / "afile", "mine")
    ran = []
    monkeypatch.setattr(engine, "run", lambda *a, **k: ran.append(1))
    code, _, err = run_cli(capsys, "simulate", str(short), "--out", str(f), "--no-figures")
    assert code == 2 and "exists and is not a folder" in err
    assert ran == [] and f.read_text() == "mine"


@pytest.mark.parametrize("out", ["", "  ", "."])
def test_out_empty_or_the_current_folder_is_refused(tmp_path, capsys, short, monkeypatch, out):
    monkeypatch.chdir(tmp_path)
    before = sorted(os.listdir(tmp_path))
    code, _, err = run_cli(capsys, "simulate", str(short), "--out", out, "--no-figures")
    assert code == 2 and "--out" in err
    assert sorted(os.listdir(tmp_path)) == before


def test_a_users_folder_is_never_merged_into(tmp_path, capsys, short):
    d = tmp_path / "mine"
    (d / "figures").mkdir(parents=True)
    write(d / "figures" / "notes.txt", "keep me")
    code, _, err = run_cli(capsys, "simulate", str(short), "--out", str(d), "--no-figures")
    assert code == 2 and "figures/notes.txt" in err and "--force" in err
    assert sorted(p.name for p in d.rglob("*")) == ["figures", "notes.txt"]


@pytest.mark.slow
def test_a_previous_output_is_replaced_whole(tmp_path, capsys, short):
    out = tmp_path / "out"
    assert run_cli(capsys, "figures", str(short), "--out", str(out))[0] == 0
    assert any(out.glob("*.png"))
    # The same folder, now without figures: the old figures must not stay beside the new metrics.
    assert run_cli(capsys, "simulate", str(short), "--out", str(out), "--no-figures")[0] == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == [".qmadrc-output.json", "metrics.json", "scenario.toml", "timeseries.csv"]
    # A file the user added to a previous output makes it theirs: refused, then --force replaces it.
    write(out / "mine.txt", "x")
    assert run_cli(capsys, "simulate", str(short), "--out", str(out), "--no-figures")[0] == 2
    assert (out / "mine.txt").exists()
    assert run_cli(capsys, "simulate", str(short), "--out", str(out), "--no-figures", "--force")[0] == 0
    assert not (out / "mine.txt").exists()
    assert not list(tmp_path.glob(".qmadrc-*"))


def test_an_empty_folder_of_the_users_in_a_previous_output_makes_it_theirs(tmp_path, capsys, short):
    """A folder holds no file, yet it is the user's: replacing the output whole would delete it.
    The output's own folders (figures/, recorded in its marker) are not the user's."""
    out = tmp_path / "out"
    (out / "mynotes" / "deeper").mkdir(parents=True)
    code, _, err = run_cli(capsys, "simulate", str(short), "--out", str(out), "--no-figures")
    assert code == 2 and "mynotes/" in err and "--force" in err
    assert (out / "mynotes" / "deeper").is_dir()
    assert run_cli(capsys, "simulate", str(short), "--out", str(out), "--no-figures", "--force")[0] == 0
    assert not (out / "mynotes").exists()
    (out / "figures").mkdir()  # an empty folder the output did not have: the user's again
    assert run_cli(capsys, "simulate", str(short), "--out", str(out), "--no-figures")[0] == 2
    assert (out / "figures").is_dir()


def test_output_folders_follow_the_umask(tmp_path, capsys, short):
    old = os.umask(0o027)
    try:
        assert run_cli(capsys, "simulate", str(short), "--out", str(tmp_path / "o"), "--no-figures")[0] == 0
    finally:
        os.umask(old)
    assert (tmp_path / "o").stat().st_mode & 0o777 == 0o750
    assert (tmp_path / "o" / "metrics.json").stat().st_mode & 0o777 == 0o640


def _staging(folder: Path, name: str, pid: int, dest: str = "o") -> Path:
    """A staging folder as qmadrc makes one: its name, and the mark naming its process."""
    d = folder / name
    (d / "figures").mkdir(parents=True)
    write(d / "timeseries.csv", "partial")
    write(d / ".qmadrc-staging.json", json.dumps({"pid": pid, "dest": dest}))
    return d


def _dead_pid() -> int:
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    return dead.pid


def test_stale_staging_folders_of_dead_processes_are_removed(tmp_path, capsys, short):
    pid = _dead_pid()
    stale = _staging(tmp_path, f".qmadrc-stage-{pid}-abcd", pid)
    live = _staging(tmp_path, f".qmadrc-stage-{os.getppid()}-efgh", os.getppid())  # a running process's: kept
    assert run_cli(capsys, "simulate", str(short), "--out", str(tmp_path / "o"), "--no-figures")[0] == 0
    assert not stale.exists() and live.exists()


def test_cleanup_never_touches_a_folder_qmadrc_did_not_make(tmp_path, capsys, short):
    # Named like qmadrc's folders, old, of a dead process, but without the mark qmadrc puts in its own.
    pid = _dead_pid()
    mine = [tmp_path / ".qmadrc-mydata", tmp_path / f".qmadrc-stage-{pid}-mine", tmp_path / f".qmadrc-old-{pid}-x"]
    for d in mine:
        d.mkdir()
        write(d / "data.txt", "keep me")
        os.utime(d, (time.time() - 86400, time.time() - 86400))
    assert run_cli(capsys, "simulate", str(short), "--out", str(tmp_path / "o"), "--no-figures")[0] == 0
    assert all((d / "data.txt").read_text() == "keep me" for d in mine)


def test_a_previous_output_caught_mid_swap_is_put_back_not_deleted(tmp_path, capsys, short):
    # Killed between moving the previous output aside and moving the new one in: "prev" is gone
    # from its place, and lies in the old folder.
    pid = _dead_pid()
    old = tmp_path / f".qmadrc-old-{pid}-abcd"
    (old / "out").mkdir(parents=True)
    write(old / "out" / "metrics.json", "{}")
    write(old / ".qmadrc-staging.json", json.dumps({"pid": pid, "dest": "prev"}))
    assert run_cli(capsys, "simulate", str(short), "--out", str(tmp_path / "o"), "--no-figures")[0] == 0
    assert (tmp_path / "prev" / "metrics.json").read_text() == "{}" and not old.exists()


def test_out_a_link_to_an_earlier_output_is_written_through_and_the_link_stays(tmp_path, capsys, short):
    run1 = tmp_path / "runs" / "r1"
    assert run_cli(capsys, "simulate", str(short), "--out", str(run1), "--no-figures")[0] == 0
    latest = tmp_path / "latest"
    latest.symlink_to(Path("runs") / "r1", target_is_directory=True)
    write(tmp_path / "longer.toml", "[simulation]\nduration = 0.3\n")
    assert run_cli(capsys, "simulate", str(tmp_path / "longer.toml"), "--out", str(latest), "--no-figures")[0] == 0
    assert latest.is_symlink() and os.readlink(latest) == os.path.join("runs", "r1")
    assert Scenario.load(run1 / "scenario.toml").simulation.duration == 0.3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["latest", "longer.toml", "runs", "short.toml"]
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == ["r1"]


def test_out_a_dangling_link_is_created_where_it_points(tmp_path, capsys, short):
    link = tmp_path / "latest"
    link.symlink_to(tmp_path / "runs" / "r2")
    code, _, err = run_cli(capsys, "simulate", str(short), "--out", str(link), "--no-figures")
    assert code == 0, err
    assert link.is_symlink() and (link / "metrics.json").is_file()
    assert (tmp_path / "runs" / "r2" / "metrics.json").is_file()


def test_out_a_loop_of_links_is_refused_before_the_run(tmp_path, capsys, short, monkeypatch):
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    ran = []
    monkeypatch.setattr(engine, "run", lambda *a, **k: ran.append(1))
    code, _, err = run_cli(capsys, "simulate", str(short), "--out", str(tmp_path / "a"), "--no-figures")
    assert code == 2 and "loop of symbolic links" in err and ran == []


def _restore_sigint():
    # A suite started in the background by a non-interactive shell inherits SIGINT ignored, and
    # Python then leaves it ignored: give the child the default, as a terminal would.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _cli_process(args, cwd):
    return subprocess.Popen([sys.executable, "-m", "qmadrc", *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=_restore_sigint)


@pytest.mark.slow
@pytest.mark.parametrize("figures", [False, True])
@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_during_a_long_run_stops_it_and_writes_nothing(tmp_path, sig, code, figures):
    # About 30 s of simulation if it were not stopped. With figures, the process forked to draw
    # them is waiting meanwhile: it must end too (it holds stderr, so communicate() waits for it).
    write(tmp_path / "long.toml", "[reference]\nroll_deg = 0.0\npitch_deg = 0.0\n"
          "[simulation]\nduration = 1e5\nlog_every = 100000\nmax_distance = 1e6\n")
    p = _cli_process(["simulate", "long.toml", "--out", "out"] + ([] if figures else ["--no-figures"]), tmp_path)
    line = p.stderr.readline()
    assert "simulating" in line
    time.sleep(1.5)
    p.send_signal(sig)
    _, err = p.communicate(timeout=60)  # a hang guard; a run not stopped would exit 0 and write
    assert p.returncode == code, err
    assert "nothing was written" in err and "Traceback" not in err
    assert sorted(os.listdir(tmp_path)) == ["long.toml"]


# --- consistency -------------------------------------------------------------------------------


def test_scenario_show_prints_every_key_and_the_alternatives_and_reads_back(capsys):
    code, out, _ = run_cli(capsys, "scenario", "show")
    assert code == 0
    for alt in ("# eso_bandwidth = ", "# controller_bandwidth = ", "# altitude_profile = ", "# [vehicle.geometry]",
                "# m_q = ", "# d1 = "):
        assert alt in out
    assert Scenario.from_toml(out) == paper()
    # Each commented alternative, uncommented in place of what it replaces, is a valid scenario.
    geo = "\n".join(line[2:] for line in out.splitlines() if line.startswith("# ") and " = " in line
                    and line[2:].split(" = ")[0] in ("m_q", "R_q", "L_q", "m_r", "W_r", "H_r", "L_r", "D_r", "d1"))
    g = Scenario.from_toml("[vehicle.geometry]\n" + geo)
    assert g.vehicle.z_G == pytest.approx(0.08)


@pytest.mark.parametrize("name", ["\U0001F681 heli", 'q"uote\\back\x01\x7f', "\ud7ff\ue000", "line\nbreak"])
def test_the_written_scenario_reads_back_whatever_its_name(tmp_path, capsys, name):
    s = paper().updated({"name": name, "simulation": {"duration": 0.1}})
    assert Scenario.from_toml(s.to_toml()) == s
    out = tmp_path / "o"
    f = tmp_path / "s.toml"
    s.save(f)
    assert run_cli(capsys, "simulate", str(f), "--out", str(out), "--no-figures")[0] == 0
    assert run_cli(capsys, "scenario", "check", str(out / "scenario.toml"))[0] == 0
    assert Scenario.load(out / "scenario.toml") == s


def test_assess_exits_4_on_an_infeasible_design_and_0_on_a_feasible_one(tmp_path, capsys, short):
    tight = write(tmp_path / "tight.toml", "[[bound]]\nsignal = 'z'\nupper = [[0, 0.001], [0.2, 0.001]]\n")
    loose = write(tmp_path / "loose.toml", "[[bound]]\nsignal = 'z'\nupper = [[0, 100.0], [0.2, 100.0]]\n")
    assert run_cli(capsys, "assess", str(short), "--requirements", str(tight))[0] == 4
    assert run_cli(capsys, "assess", str(short), "--requirements", str(loose))[0] == 0


def test_an_infeasible_tune_says_so_in_tuned_toml_and_report(tmp_path, capsys, short):
    req = write(tmp_path / "req.toml", "[objective]\niae = 1.0\n\n[[bound]]\nsignal = 'z'\n"
                "upper = [[0, 0.001], [0.2, 0.001]]\n")
    code, _, _ = run_cli(capsys, "tune", str(short), "--requirements", str(req), "--out", str(tmp_path / "t"),
                         "--maxiter", "1", "--variables", "bandwidth", "--quiet")
    assert code == 4
    text = (tmp_path / "t" / "tuned.toml").read_text()
    assert text.startswith("# qmadrc tune against ") and "INFEASIBLE" in text.splitlines()[0]
    report = json.loads((tmp_path / "t" / "report.json").read_text())
    assert report["status"] == "infeasible" and report["feasible"] is False
    Scenario.load(tmp_path / "t" / "tuned.toml")


def test_results_folder_is_ignored_by_git():
    ignore = (Path(__file__).resolve().parents[1] / ".gitignore").read_text().split()
    assert "results/" in ignore or "/results/" in ignore


# --- hostile values the property suite does not draw ---------------------------------------


def test_the_stated_maximum_seed_is_accepted_and_larger_or_rounded_ones_refused():
    s = Scenario.from_dict({"sensors": {"seed": 2**63 - 1, "noise_z": 0.01}, "simulation": {"duration": 0.01}})
    assert s.sensors.seed == 2**63 - 1
    assert tomllib.loads(s.to_toml())["sensors"]["seed"] == 2**63 - 1
    engine.run(s.compile(), s)
    for bad in (2**63, -1, 1e17, 2.5, math.nan, True, "1"):
        with pytest.raises(ScenarioError, match="sensors.seed"):
            Scenario.from_dict({"sensors": {"seed": bad}})


def test_messages_name_the_full_key_and_truncate_huge_values():
    with pytest.raises(ScenarioError) as e:
        Scenario.from_dict({"vehicle": {"Ixx": -1.0}})
    assert str(e.value).startswith("vehicle.Ixx = -1.0")
    with pytest.raises(ScenarioError) as e:
        Scenario.from_dict({"disturbances": {"drag_k": [1.0] * 5000}})
    assert "disturbances.drag_k" in str(e.value) and len(str(e.value)) < 400
    with pytest.raises(ScenarioError) as e:
        Scenario.from_dict({"name": "x" * 30000, "vehicle": {"mass": "y" * 30000}})
    assert "vehicle.mass" in str(e.value) and len(str(e.value)) < 400


def test_python_construction_validates_like_toml():
    from qmadrc.scenario import Reference, Sensors, Simulation

    with pytest.raises(ScenarioError, match="simulation.substeps"):
        Simulation(substeps=0)
    with pytest.raises(ScenarioError, match="sensors.noise_z"):
        Sensors(noise_z=-1.0)
    with pytest.raises(ScenarioError, match=r"reference.altitude_profile\[1\]\[0\]"):
        Reference(altitude_profile=[(1.0, 0.0), (0.5, 1.0)])


def test_a_geometry_scenario_refuses_a_later_mass_change_everywhere():
    from qmadrc.batch import sweep

    g = Scenario.from_dict({"vehicle": {"geometry": {}}})
    for attempt in (lambda: g.updated({"vehicle": {"mass": 2.5}}),
                    lambda: sweep(g, {"vehicle.mass": [1.5, 2.5]}),
                    lambda: Scenario.from_dict({"vehicle": {"Ixx": 0.02}}, base=g)):
        with pytest.raises(ScenarioError, match="cannot be set on a vehicle given by"):
            attempt()
    # The geometry's own keys change the derived mass, and the rest of the vehicle stays editable.
    m = [s.vehicle.mass for s in sweep(g, {"vehicle.geometry.m_q": [1.1, 2.1]})]
    assert m == pytest.approx([1.5, 2.5])
    assert g.updated({"vehicle": {"kf": 3e-5}}).vehicle.kf == 3e-5


@pytest.mark.parametrize("change", [{"vehicle": {"arm_length": 1e-300}}, {"reference": {"altitude_profile": [[0, -1e300]]}},
                                    {"vehicle": {"rotor_radius": 1.4e154}}, {"controller": {"eso_bandwidth": 1e103}}])
def test_absurd_magnitudes_are_refused_by_name(change):
    key = next(iter(change.values()))
    with pytest.raises(ScenarioError, match=next(iter(key))):
        Scenario.from_dict(change)


def test_a_non_finite_command_is_reported_as_a_divergence_not_written():
    s = paper().updated({"simulation": {"duration": 0.05}})
    cp = s.compile()
    from qmadrc.controllers import adrc

    cp.C[adrc.K_KP + 3] = math.inf  # an altitude gain no scenario can hold
    with pytest.raises(SimulationDiverged, match="U1_cmd is non-finite") as e:
        engine.run(cp, s)
    assert e.value.state_name == "U1_cmd" and e.value.time == 0.0


def test_completed_runs_have_finite_logs_and_metrics():
    s = paper().updated({"simulation": {"duration": 1.0}})
    r = engine.run(s.compile(), s)
    assert np.isfinite(r.data).all()
    from qmadrc.metrics import channel_metrics

    for ch in channel_metrics(r).values():
        assert all(v is None or math.isfinite(v) for v in ch.values())


def test_show_toml_of_a_geometry_scenario_keeps_its_geometry():
    g = Scenario.from_dict({"vehicle": {"geometry": {"d1": 0.3}}})
    text = show_toml(g)
    assert Scenario.from_toml(text) == g and "# [vehicle.geometry]" not in text


@pytest.mark.slow
def test_a_long_run_reports_progress_and_matches_the_direct_kernel_call():
    calls = []
    s = paper().updated({"reference": {"roll_deg": 0.0, "pitch_deg": 0.0},
                         "simulation": {"duration": 4000.0, "max_distance": 1e6}})
    cp = s.compile(log_every=0)
    r = engine.run(cp, s, progress=lambda done, total: calls.append((done, total)))
    assert calls and all(0 <= d <= t == cp.n_steps for d, t in calls)
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)
    # The threaded path gives exactly what the kernel gives when called directly.
    from qmadrc.metrics import NMET

    met = np.full((4, NMET), np.nan)
    info = np.zeros(engine.INFO_SIZE)
    status = engine.closed_loop(*cp.blocks(np.empty((0, engine.NCOL)), met, info, True), engine.scratch())
    assert status == engine.OK and np.array_equal(met, r.online_metrics, equal_nan=True)


def test_scenario_show_has_the_controller_model_commented_and_it_reads_back_as_the_pinned_model(capsys):
    code, out, _ = run_cli(capsys, "scenario", "show", "--preset", "pick_and_place")
    assert code == 0 and "# [controller.model]" in out
    lines = out.splitlines()
    i = lines.index(next(line for line in lines if line.startswith("# [controller.model]")))
    block = ["[controller.model]"]
    for line in lines[i + 1:]:
        if not line.startswith("#"):
            break
        if not line.startswith("#  "):  # the keys, not the comment's continuation lines
            block.append(line[2:])
    from qmadrc.scenario import pick_and_place

    # Uncommented, the block is the model the controller had: the vehicle with the arm as at t = 0.
    assert Scenario.from_toml(out + "\n" + "\n".join(block) + "\n") == pick_and_place().pinned()
    assert len(block) == 1 + 15


# --- --set and integers past what Python reads -------------------------------------------------


def test_set_takes_the_indexed_keys_a_campaign_takes(tmp_path, capsys):
    from qmadrc.cli_shared import load_scenario
    from qmadrc.scenario import pick_and_place

    s = load_scenario(None, "pick_and_place", ["payload[0].mass=0.3", "disturbances.wind_beta[3]=0.25",
                                               "controller.kp.roll=80"])
    base = pick_and_place()
    assert s.payloads[0].mass == 0.3 and s.payloads[0].grasp_time == base.payloads[0].grasp_time
    assert s.disturbances.wind.beta == (1.0, 1.0, 1.0, 0.25, 1.0, 1.0) and s.controller.kp["roll"] == 80
    out = tmp_path / "o"
    code, _, err = run_cli(capsys, "simulate", "--set", "simulation.duration=0.1", "--set",
                           "disturbances.wind_beta[3]=0.5", "--out", str(out), "--no-figures")
    assert code == 0, err
    assert Scenario.load(out / "scenario.toml").disturbances.wind.beta == (1.0, 1.0, 1.0, 0.5, 1.0, 1.0)


@pytest.mark.parametrize("bad, needle", [
    ("payload[0].mass=0.3", "the scenario has no list at payload to index"),
    ("disturbances.wind_beta[6]=1", "index 6 is past the end of disturbances.wind_beta (6 items)"),
    ("vehicle.mass[0]=1", "no list at vehicle.mass"),
    ("vehicle..mass=1", "expected KEY=VALUE"),
])
def test_set_refuses_a_bad_index_by_name(tmp_path, capsys, bad, needle):
    code, _, err = run_cli(capsys, "simulate", "--set", bad, "--out", str(tmp_path / "o"), "--no-figures")
    assert code == 2 and needle in err and not (tmp_path / "o").exists()


def test_set_with_a_line_break_is_refused_not_cut(tmp_path, capsys, short):
    code, _, err = run_cli(capsys, "simulate", str(short), "--set", "controller.kind=pd\nsimulation.duration=0.1",
                           "--out", str(tmp_path / "o"), "--no-figures")
    assert code == 2 and "line break" in err and not (tmp_path / "o").exists()


BIG = "1" * 5000


@pytest.mark.parametrize("text, key", [
    (f"[vehicle]\nmass = {BIG}\n", "vehicle.mass"),
    (f"[[payload]]\nmass = -{BIG}\ngrasp_time = 1.0\n", "payload[0].mass"),
    (f"description = \"{BIG}\"\n[disturbances]\nwind_beta = [1, 2, 3_{BIG}, 4, 5, 6]\n", "disturbances.wind_beta[2]"),
])
def test_an_integer_too_long_to_read_is_refused_naming_its_key(tmp_path, capsys, text, key):
    f = write(tmp_path / "s.toml", text)
    code, _, err = run_cli(capsys, "simulate", str(f), "--out", str(tmp_path / "o"), "--no-figures")
    assert code == 2 and f"{key} = <an integer of 5,00" in err and "digits" in err
    assert not (tmp_path / "o").exists()


def test_an_integer_too_long_to_read_in_set_or_python_is_refused_naming_its_key(tmp_path, capsys):
    for item, key in ((f"vehicle.mass={BIG}", "vehicle.mass"), (f"controller.kp={{roll = {BIG}}}", "controller.kp.roll")):
        code, _, err = run_cli(capsys, "simulate", "--set", item, "--out", str(tmp_path / "o"), "--no-figures")
        assert code == 2 and f"--set {key} = <an integer of 5,000 digits>" in err
    with pytest.raises(ScenarioError, match=r"vehicle\.mass = <an integer of 5,001 digits> is not allowed"):
        paper().updated({"vehicle": {"mass": 10**5000}})


@pytest.mark.parametrize("command", ["simulate", "figures"])
@pytest.mark.parametrize("bad, needle", [("simulation.duration=1e-5", "shorter than one control period"),
                                         ("reference.altitude=-1", "below the ground")])
def test_a_bad_set_is_refused_before_anything_is_said_or_run(tmp_path, capsys, monkeypatch, command, bad, needle):
    ran = []
    monkeypatch.setattr(engine, "run", lambda *a, **k: ran.append(1))
    code, _, err = run_cli(capsys, command, "--set", bad, "--out", str(tmp_path / "o"))
    assert code == 2 and needle in err
    assert "simulating" not in err and ran == [] and not (tmp_path / "o").exists()
