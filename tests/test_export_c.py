"""The controller exported as C (qmadrc.control.export_c, ``qmadrc export-c``): it compiles with the
strictest flags in double and float, and flown through ctypes against the compiled plant it gives
the numba kernel's commands to 1e-12 (the paper run, a noisy run, mission_square); ``replay``
reproduces a run's logged commands from its timeseries.csv alone. Skipped without a C compiler."""

from __future__ import annotations

import ctypes
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from qmadrc.app.cli import main
from qmadrc.blocks.channels import STATE
from qmadrc.config.scenario import Scenario, mission_square, paper
from qmadrc.control import export_c
from qmadrc.blocks import _layout as L
from qmadrc.model import actuators
from qmadrc.model.plant import rk4_step, rk4_step_no_arm
from qmadrc.sim import engine

CC = shutil.which("cc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler (cc) on PATH: the C export is not compiled here")
FLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic"]
NOISY = {"sensors": {"noise_phi": 0.002, "noise_theta": 0.002, "noise_psi": 0.003, "noise_z": 0.01, "seed": 7}}


def build(scenario, folder: Path, single: bool = False, edit=None):
    """Export ``scenario`` into ``folder``, compile it as a shared library (double, or float with
    ``single``) and ``replay``; (library, replay path). ``edit`` changes the C source first."""
    folder.mkdir(parents=True, exist_ok=True)
    export_c.export(scenario, folder)
    src = folder / "qmadrc_controller.c"
    if edit is not None:
        src.write_text(edit(src.read_text()))
    tag = "f" if single else "d"
    macro = [f"-DQMADRC_FLOAT={int(single)}"]
    lib = folder / f"libqmadrc_{tag}.so"
    subprocess.run([CC, *FLAGS, *macro, "-fPIC", "-shared", "-o", str(lib), str(src), "-lm"], check=True)
    replay = folder / f"replay_{tag}"
    subprocess.run([CC, *FLAGS, *macro, "-o", str(replay), str(folder / "replay.c"), str(src), "-lm"], check=True)
    return ctypes.CDLL(str(lib)), replay


def c_loop(lib, cp, single: bool = False):
    """The engine's closed loop with the C controller: the same measurements (the true state plus
    the engine's noise draws), references and plant step; the commands (n_steps, 4)."""
    real = ctypes.c_float if single else ctypes.c_double

    class State(ctypes.Structure):
        _fields_ = [("xh", real * 12), ("integ", real * 4), ("xp", real * 6), ("att", real * 2),
                    ("phase", ctypes.c_uint)]

    class Output(ctypes.Structure):
        _fields_ = [("U_cmd", real * 4), ("U", real * 4), ("omega", real * 4), ("omega_r", real),
                    ("ref", real * 4)]

    arr = real * 12
    vec = real * 4
    st, out = State(), Output()
    P = cp.P.copy()  # the rotor dynamics keep their speeds in it
    act = P[L.ACT_ON] != 0.0
    abuf, wc, eff = np.zeros((actuators.MAX_DELAY_PERIODS + 1, 4)), np.zeros(4), np.zeros(4)
    x = cp.x0.copy()
    K = np.zeros(12)
    u5 = np.zeros(5)
    n, Tc, n_sub = cp.n_steps, cp.Tc, cp.n_sub
    h = Tc / n_sub
    noise = cp.sensors.noise
    G = engine.noise_table(noise, int(cp.sensors.seed), n)
    step = rk4_step if cp.features(False).arm else rk4_step_no_arm  # as the engine's variant steps
    ptr = np.zeros(engine.NREF, dtype=np.int64)
    mission = cp.mission
    lib.qmadrc_init(ctypes.byref(st), arr(*x))
    U = np.empty((n, 4))
    for k in range(n):
        t = k * Tc
        ym = x.copy()
        for ch in range(4):
            if noise[STATE[ch]] != 0.0:
                ym[STATE[ch]] += noise[STATE[ch]] * G[k, ch]
        r, dr = vec(), vec()
        for ch in range(4):
            r[ch], dr[ch] = engine.reference(ch, t, cp.ref_t, cp.ref_v, cp.ref_n, ptr)
        pos = None
        if mission:
            xr, vxr = engine.reference(4, t, cp.ref_t, cp.ref_v, cp.ref_n, ptr)
            yr, vyr = engine.reference(5, t, cp.ref_t, cp.ref_v, cp.ref_n, ptr)
            pos = vec(xr, vxr, yr, vyr)
        assert lib.qmadrc_step(ctypes.byref(st), arr(*ym), r, dr, pos, ctypes.byref(out)) == 0
        U[k] = out.U_cmd[:]
        u5[:4] = out.U[:]
        u5[4] = out.omega_r
        if act:  # the module's rotor speeds through the vehicle's motors ([actuators])
            actuators.command(k, P, np.array(out.omega[:]), abuf, wc)
        for j in range(n_sub):
            if act:
                actuators.advance(t + j * h, P, wc, h, u5, eff)
            step(t + j * h, x, u5, P, h, K)
    return U


def kernel_commands(scenario):
    r = engine.run(scenario.compile(), scenario)
    return np.column_stack([r[f"U{i}_cmd"] for i in range(1, 5)])


CASES = {
    "paper": lambda: paper(),
    "noisy": lambda: paper().updated(NOISY),
    "mission_square": lambda: mission_square(),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CASES))
def test_the_c_controller_flies_the_kernels_commands(name, tmp_path):
    """The double build against the compiled plant: the numba kernel's U*_cmd to 1e-12 over the
    whole run (paper: 10 s; mission_square: 40 s), and the float build within 2 % of each peak."""
    s = CASES[name]()
    ref = kernel_commands(s)
    cp = s.compile()
    lib, _ = build(s, tmp_path / "d")
    U = c_loop(lib, cp)
    assert U.shape == ref.shape
    assert np.max(np.abs(U - ref)) <= 1e-12
    lib_f, _ = build(s, tmp_path / "f", single=True)
    Uf = c_loop(lib_f, cp, single=True)
    # Measured (docs/export.md): at most 1.1 % of a channel's peak command (mission_square's U3), 3e-4
    # on the paper run; a float build that is really float differs.
    err, peak = np.max(np.abs(Uf - ref), axis=0), np.max(np.abs(ref), axis=0)
    assert np.all(err <= 0.02 * peak) and np.all(err[peak > 0] > 0), err / peak


@pytest.mark.slow
def test_the_position_observer_and_pid_are_ported_too(tmp_path):
    """mission_square's position loop with its x/y observers (also at 50 Hz, on motors with a lag and
    a delay); the paper run with PID, 4 s."""
    slow_outer = {"mission": {"position_controller": "adrc", "position_rate_hz": 50.0},
                  "actuators": {"motor_time_constant": 0.02, "delay_periods": 1}}
    for i, s in enumerate([mission_square().updated({"mission": {"position_controller": "adrc"}}),
                           mission_square().updated(slow_outer),
                           paper().updated({"controller": {"kind": "pid"}, "simulation": {"duration": 4.0}})]):
        lib, _ = build(s, tmp_path / str(i))
        assert np.max(np.abs(c_loop(lib, s.compile()) - kernel_commands(s))) <= 1e-12


def test_a_change_of_a_gain_in_its_ninth_digit_is_seen(tmp_path):
    """The round trip can fail: roll's kp changed by 1e-9 of itself moves the commands beyond 1e-12."""
    s = paper().updated({"simulation": {"duration": 1.0}})
    kp = s.compile().C[engine.C_K]
    bumped = repr(float(kp) * (1.0 + 1e-9))

    def edit(text):
        assert repr(float(kp)) in text
        return text.replace(repr(float(kp)), bumped, 1)

    lib, _ = build(s, tmp_path, edit=edit)
    assert np.max(np.abs(c_loop(lib, s.compile()) - kernel_commands(s))) > 1e-12


def replay(binary, csv: Path):
    p = subprocess.run([str(binary), str(csv)], capture_output=True, text=True, check=True)
    lines = p.stdout.splitlines()
    assert lines[0] == "t,U1_cmd,U2_cmd,U3_cmd,U4_cmd"
    return np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]]), p.stderr


@pytest.mark.slow
def test_replay_reproduces_a_runs_logged_commands(tmp_path):
    """A noisy mission with a sensor model (bias, delay, sampling) logged with [sensors] log = true:
    replay gives the logged U*_cmd to 1e-12 from timeseries.csv alone; the paper's default log
    (no measurement columns, step references) too, saying what it assumed."""
    s = mission_square().updated({"sensors": {
        "noise_phi": 0.002, "noise_z": 0.01, "noise_dx": 0.05, "bias": {"dphi": 0.01}, "delay": {"z": 0.002},
        "sample_hz": {"x": 50.0}, "log": True, "seed": 3}})
    r = engine.run(s.compile(), s)
    assert {"dphi_ref", "dz_ref", "vx_ref", "vy_ref", "x_meas"} <= set(r.columns)
    assert np.ptp(r["vx_ref"]) > 0 and np.ptp(r["dz_ref"]) > 0  # slopes that matter
    r.to_csv(tmp_path / "timeseries.csv")
    _, binary = build(s, tmp_path / "m")
    got, err = replay(binary, tmp_path / "timeseries.csv")
    assert err == ""
    np.testing.assert_array_equal(got[:, 0], r.t)
    assert np.max(np.abs(got[:, 1:] - np.column_stack([r[f"U{i}_cmd"] for i in range(1, 5)]))) <= 1e-12

    p = paper().updated({"simulation": {"duration": 2.0}})
    rp = engine.run(p.compile(), p)
    rp.to_csv(tmp_path / "paper.csv")
    _, binary = build(p, tmp_path / "p")
    got, err = replay(binary, tmp_path / "paper.csv")
    assert "true state is taken as measured" in err and "taken as 0" in err
    assert np.max(np.abs(got[:, 1:] - np.column_stack([rp[f"U{i}_cmd"] for i in range(1, 5)]))) <= 1e-12


def test_replay_refuses_a_log_that_skips_periods(tmp_path):
    s = paper().updated({"simulation": {"duration": 0.1, "log_every": 2}})
    engine.run(s.compile(), s).to_csv(tmp_path / "ts.csv")
    _, binary = build(s, tmp_path / "b")
    p = subprocess.run([str(binary), str(tmp_path / "ts.csv")], capture_output=True, text=True)
    assert p.returncode == 1 and "log_every = 1" in p.stderr


def test_the_log_gains_the_slopes_only_with_the_measurements():
    base = paper().updated({"simulation": {"duration": 0.05}})
    assert not any(c.endswith("_meas") or c.startswith("dphi_ref") for c in engine.run(base.compile()).columns)
    r = engine.run(base.updated({"sensors": {"log": True}}).compile())
    cols = list(r.columns)
    assert cols[cols.index("dz_ref") + 1] == "phi_meas"
    assert np.all(r["dphi_ref"] == 0.0)


def test_cli_export_c_writes_the_module_and_refuses_what_it_cannot_carry(tmp_path, capsys):
    out = tmp_path / "c"
    assert main(["export-c", "--preset", "mission_square", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(export_c.FILES + (".qmadrc-output.json",))
    h = (out / "qmadrc_controller.h").read_text()
    assert "#define QMADRC_MISSION 1" in h and "#define QMADRC_KIND 2" in h
    # The feed-forward of the arm changes the controller's model during the run: refused, nothing written.
    bad = tmp_path / "bad"
    assert main(["export-c", "--preset", "pick_and_place", "--set", "arm.feedforward=true", "--out", str(bad)]) == 2
    assert "arm.feedforward" in capsys.readouterr().err and not bad.exists()
    # A user's folder is never merged into.
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    assert main(["export-c", "--out", str(mine)]) == 2
    assert [p.name for p in mine.iterdir()] == ["notes.txt"]


@pytest.fixture
def registry():
    """The controller registry as it was before the test (a plug-in's registration is process-wide)."""
    from qmadrc.control import kinds as controllers

    saved = [dict(d) for d in (controllers.REGISTRY, controllers.KINDS, controllers._PLUGINS)]
    yield
    for d, old in zip((controllers.REGISTRY, controllers.KINDS, controllers._PLUGINS), saved):
        d.clear()
        d.update(old)


def test_a_plugin_kind_is_refused_with_its_reason(tmp_path, capsys, registry):
    root = Path(__file__).resolve().parents[1]
    plug = tmp_path / "my_pd.py"
    shutil.copy(root / "examples" / "controllers" / "my_pd.py", plug)
    sc = tmp_path / "s.toml"
    sc.write_text(f'[controller]\nplugin = "{plug.name}"\nkind = "my_pd"\n')
    assert main(["export-c", str(sc), "--out", str(tmp_path / "o")]) == 2
    assert "plug-in kind" in capsys.readouterr().err and not (tmp_path / "o").exists()


@pytest.mark.slow
def test_two_commands_take_a_tuned_design_to_a_compiled_module(tmp_path):
    """qmadrc tune ... --out T, then qmadrc export-c T/tuned.toml --out C: C compiles, and holds the
    tuned gains."""
    req = tmp_path / "req.toml"
    req.write_text("[objective]\ndisturbance_rmse = 1.0\n\n[[step]]\nchannel = 'altitude'\n"
                   "rise_time = 1.5\nsettling_time = 1.9\nsettling_pct = 10\novershoot_pct = 20\n")
    sc = tmp_path / "s.toml"
    sc.write_text("[simulation]\nduration = 2.0\n")
    assert main(["tune", str(sc), "--requirements", str(req), "--out", str(tmp_path / "t"), "--maxiter", "1",
                 "--quiet"]) in (0, 4)
    assert main(["export-c", str(tmp_path / "t" / "tuned.toml"), "--out", str(tmp_path / "c")]) == 0
    tuned = Scenario.load(tmp_path / "t" / "tuned.toml")
    src = (tmp_path / "c" / "qmadrc_controller.c").read_text()
    assert repr(float(tuned.controller.kp["altitude"])) in src
    subprocess.run([CC, *FLAGS, "-c", "-o", str(tmp_path / "c.o"), str(tmp_path / "c" / "qmadrc_controller.c")],
                   check=True)
    assert json.loads((tmp_path / "t" / "report.json").read_text())["simulations"] > 0
