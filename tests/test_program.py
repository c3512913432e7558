"""The qmadrc program's process policy (qmadrc._program): the collector's threshold is raised
by the program's entry only, never by a library call; qmadrc serve settles it once started. Its
start-up tricks (qmadrc.speedups): one switch gives the plain path with the same files, and no
trick forks while another thread is alive."""

from __future__ import annotations

import gc
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from qmadrc import _program, cli

ROOT = Path(__file__).resolve().parents[1]

PROBE = """
import gc, json, runpy, sys
default = gc.get_threshold()
sys.argv = ["qmadrc", "--version"]
try:
    runpy.run_module("qmadrc", run_name="__main__")
except SystemExit as e:
    code = e.code
from qmadrc import _program
during = gc.get_threshold()
_program.settle()
print(json.dumps({"code": code, "default": default, "during": during, "settled": gc.get_threshold()}))
"""


def test_python_m_qmadrc_runs_under_the_raised_threshold_and_settle_restores_the_default():
    p = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, check=True)
    r = json.loads(p.stdout.strip().splitlines()[-1])
    assert r["code"] == 0
    assert r["during"] == [_program.THRESHOLD, *r["default"][1:]]
    assert r["default"][0] < _program.THRESHOLD
    assert r["settled"] == r["default"]


def test_the_console_script_is_the_program_entry():
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts["qmadrc"] == "qmadrc.app._program:main"


def test_a_library_call_of_the_command_line_leaves_the_collector_alone(tmp_path, capsys):
    before, frozen = gc.get_threshold(), gc.get_freeze_count()
    assert cli.main(["simulate", "--preset", "paper", "--set", "simulation.duration=0.05", "--no-figures",
                     "--out", str(tmp_path / "run")]) == 0
    _program.settle()  # not under the program's entry: nothing to undo, nothing frozen
    assert gc.get_threshold() == before
    assert gc.get_freeze_count() == frozen


# --- the start-up tricks' switch (qmadrc.speedups) ---------------------------------------------

def _simulate(tmp_path, label, speedups, *extra):
    import os

    env = {k: v for k, v in os.environ.items() if k != "QMADRC_SPEEDUPS"}
    if speedups is not None:
        env["QMADRC_SPEEDUPS"] = speedups
    out = tmp_path / label
    r = subprocess.run([sys.executable, "-m", "qmadrc", "simulate", "--set", "simulation.duration=0.5", *extra,
                        "--out", str(out)], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    return out


def _files(out: Path) -> dict:
    files = {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}
    m = json.loads(files.pop("metrics.json"))
    del m["run"]["wall_time_s"]  # the one number a trick may change
    return files | {"metrics.json": json.dumps(m).encode()}


def test_the_plain_path_writes_the_same_files(tmp_path):
    """QMADRC_SPEEDUPS=0 (no fork, no helper process, the collector's defaults) and the tricks
    (the default) write the same timeseries.csv, metrics.json, scenario.toml and figures, byte
    for byte; so does a noisy run without figures."""
    plain, tricks = (_files(_simulate(tmp_path, k, v)) for k, v in (("plain", "0"), ("tricks", None)))
    assert "figures/overview.png" in plain and "timeseries.csv" in plain
    assert plain == tricks
    noisy = ("--no-figures", "--set", "sensors.noise_phi=0.002", "--set", "sensors.noise_z=0.01", "--set",
             "sensors.seed=7")
    assert _files(_simulate(tmp_path, "n0", "0", *noisy)) == _files(_simulate(tmp_path, "n1", "1", *noisy))


def test_switched_off_the_program_forks_nothing_and_leaves_the_collector_alone(tmp_path, monkeypatch):
    import os

    from qmadrc import _precompile, speedups

    monkeypatch.setenv("QMADRC_SPEEDUPS", "0")
    monkeypatch.setattr(speedups, "fork_safe", lambda: True)  # (so that only the switch says no)

    def no_fork():
        raise AssertionError("forked with QMADRC_SPEEDUPS=0")

    monkeypatch.setattr(os, "fork", no_fork)
    monkeypatch.setattr(_precompile, "needed", lambda: True)  # a cold cache: the compiling process is not started
    monkeypatch.setattr(cli, "_helper", [])
    monkeypatch.setattr(cli, "_cold", [])
    assert cli.main(["simulate", "--set", "simulation.duration=0.05", "--out", str(tmp_path / "run")]) == 0
    assert (tmp_path / "run" / "figures" / "overview.png").is_file()
    env = dict(os.environ, QMADRC_SPEEDUPS="0")
    r = json.loads(subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True,
                                  check=True).stdout.strip().splitlines()[-1])
    assert r["during"] == r["default"]


def test_a_bad_switch_value_is_refused_by_name(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("QMADRC_SPEEDUPS", "yes")
    assert cli.main(["simulate", "--no-figures", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "QMADRC_SPEEDUPS = 'yes' is not allowed: must be 0" in err
    assert not (tmp_path / "run").exists()


FORKS = """
import json, threading
import numpy as np
from numba import njit, prange
from qmadrc import _figproc, _precompile, plots, speedups
said = {"alone": speedups.fork_safe()}
stop = threading.Event()
t = threading.Thread(target=stop.wait, daemon=True)
t.start()
said["thread"] = [speedups.fork_safe(), speedups.fork(), _precompile._fork(), _figproc.FigureProcess()._pid,
                  plots._worker_count(2)]
stop.set()
t.join()
said["joined"] = speedups.fork_safe()
@njit(parallel=True)
def total(a):
    s = 0.0
    for i in prange(a.shape[0]):
        s += a[i]
    return s
total(np.ones(10))  # numba's worker threads start (not Python threads: active_count() stays 1)
said["numba"] = [threading.active_count(), speedups.fork_safe(), speedups.fork(), plots._worker_count(2)]
print(json.dumps(said))
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the tricks fork on Linux only")
def test_no_fork_while_other_threads_are_alive():
    """Every fork refuses while a second Python thread is alive or numba's threading layer has
    started (a fork would copy only the calling thread, with any lock another one holds): the
    compiling process, the figure process and the drawing workers all take the plain path."""
    r = subprocess.run([sys.executable, "-c", FORKS], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    said = json.loads(r.stdout.strip().splitlines()[-1])
    assert said == {"alone": True, "thread": [False, None, None, None, 1], "joined": True,
                    "numba": [1, False, None, 1]}
