"""Every snippet in the README runs as pasted: Python blocks are executed, TOML blocks
are scenario files that must validate and run, shell blocks are run by bash in a scratch folder.

Two things are not run here, with reason: the ``pip install ...`` part of a command line (CI
runs the README's install commands verbatim in a fresh virtual environment, .ci/run) and the
test command itself (it is this suite)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
BLOCKS = [(m.group(1), m.group(2), README[: m.start()].count("\n") + 1)
          for m in re.finditer(r"^```(\w+)\n(.*?)^```$", README, flags=re.S | re.M)]


def _ids(kind):
    return [pytest.param(code, id=f"line{line}") for k, code, line in BLOCKS if k == kind]


def test_the_readme_has_the_snippets_this_file_runs():
    kinds = [k for k, _, _ in BLOCKS]
    assert kinds.count("python") >= 2 and kinds.count("bash") >= 4 and kinds.count("toml") >= 1


@pytest.mark.slow
@pytest.mark.parametrize("code", _ids("python"))
def test_python_snippet_runs(code, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md", "exec"), {"__name__": "__readme__"})


@pytest.mark.parametrize("code", _ids("toml"))
def test_toml_snippet_is_a_scenario_that_runs_without_warnings(code, tmp_path):
    import warnings

    from qmadrc import engine
    from qmadrc.scenario import Scenario

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = Scenario.from_toml(code, "README.md")
        engine.run(s.compile(log_every=0), s)


def _shell_lines(code: str) -> list[str]:
    out = []
    for line in code.splitlines():
        if "pytest" in line:
            continue  # the test command: this suite
        out.append(re.sub(r"^pip install \S+ && ", "", line))
    return [line for line in out if line.strip()]


@pytest.mark.slow
@pytest.mark.parametrize("code", _ids("bash"))
def test_shell_snippet_runs(code, tmp_path):
    lines = _shell_lines(code)
    if not lines:
        pytest.skip("only the test command (this suite) and installs (run by CI in a fresh venv)")
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    for line in lines:  # one at a time, as typed at a prompt
        p = subprocess.run(["bash", "-o", "pipefail", "-c", line], cwd=tmp_path, env=env,
                           capture_output=True, text=True, timeout=600)
        # Exit 4 is assess's documented verdict "infeasible" (Table 2's gains): the command worked.
        ok = p.returncode == 0 or (p.returncode == 4 and line.startswith("qmadrc assess"))
        assert ok, f"{line!r}: exit {p.returncode}\n{p.stderr[-3000:]}"
        assert "Traceback" not in p.stderr
