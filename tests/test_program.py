"""The qmadrc program's process policy (qmadrc._program): the collector's threshold is raised
by the program's entry only, never by a library call; qmadrc serve settles it once started."""

from __future__ import annotations

import gc
import json
import subprocess
import sys
import tomllib
from pathlib import Path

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
