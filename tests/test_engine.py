"""The closed loop, scenarios and the command line, end to end."""

import json
import math
import warnings

import numpy as np
import pytest

from qmadrc import engine
from qmadrc.cli import main
from qmadrc.errors import ScenarioError, ScenarioWarning, SimulationDiverged
from qmadrc.metrics import channel_metrics
from qmadrc.scenario import Scenario, fig5, paper


@pytest.fixture(scope="module")
def paper_run():
    s = paper()
    return engine.run(s.compile(), s)


def test_paper_scenario_reaches_every_set_point(paper_run):
    r = paper_run
    late = r.t > 8.0
    for sym in ("phi", "theta", "psi"):
        err = np.degrees(r[sym][late]) - 5.0
        # The 1 rad/s^2 sinusoidal wind leaves a residual oscillation of under a degree.
        assert abs(err.mean()) < 0.2 and np.max(np.abs(err)) < 1.0, sym
    assert abs(np.mean(r["z"][late]) - 5.0) < 0.03
    assert np.max(np.abs(r["z"][late] - 5.0)) < 0.1
    m = channel_metrics(r)
    assert m["altitude"]["settling_time"] is not None and m["altitude"]["settling_time"] < 8.0


def test_logged_true_disturbance_is_consistent_with_the_plant():
    """f_true = acceleration - bhat * applied input, recomputed from the logged states alone.

    The forward difference of a logged velocity is the mean acceleration over the sample
    (input held), which differs from the logged value at the tick by O(T): run at 5 kHz.
    """
    s = paper().updated({"controller": {"rate_hz": 5000.0}, "simulation": {"duration": 3.0}})
    r = engine.run(s.compile(), s)
    v = s.vehicle
    T = r.t[1] - r.t[0]
    ge = s.disturbances.ground_effect
    zr = np.maximum(r["z"], 0.0) + ge.skid_height
    G = 1.0 / (1.0 - ge.rho * (v.rotor_radius / (4 * zr)) ** 2)  # Eq. 3
    bhats = {"phi": v.arm_length / v.Ixx, "theta": v.arm_length / v.Iyy, "psi": 1.0 / v.Izz,
             "z": G * np.cos(r["phi"]) * np.cos(r["theta"]) / v.mass}
    inputs = {"phi": "U2", "theta": "U3", "psi": "U4", "z": "U1"}
    for sym, b in bhats.items():
        vel = r["d" + sym]
        b = b[:-1] if np.ndim(b) else b
        recomputed = (vel[1:] - vel[:-1]) / T - b * r[inputs[sym]][:-1]
        logged = r[f"f_{sym}_true"][:-1]
        dev = np.sqrt(np.mean((recomputed - logged) ** 2))
        assert dev < 0.01 * np.sqrt(np.mean(logged**2)), (sym, dev)


def test_fig5_open_loop_bounces_on_the_ground_cushion():
    s = fig5()
    r = engine.run(s.compile(), s)
    z = r["z"]
    i = int(np.argmin(z))
    assert 0.0 < z[i] < 0.3  # pushed back up before the skids touch
    assert z[i:].max() > z[i] + 0.2  # and it rises again: the bounce
    assert np.all(r["U1"] == r["U1"][0])  # no controller


def test_diverging_run_is_reported_not_returned():
    s = paper().updated({"controller": {"kind": "off", "open_loop_U": [19.62, 0.3, 0.0, 0.0]},
                         "initial": {"z": 50.0}})
    with pytest.raises(SimulationDiverged, match="phi") as e:
        engine.run(s.compile(), s)
    assert 0 < e.value.time < 10


@pytest.mark.parametrize("log_every", [1, 7])
def test_a_diverged_run_carries_its_log_up_to_the_divergence(log_every):
    import pickle

    s = paper().updated({"controller": {"kind": "off", "open_loop_U": [19.62, 0.3, 0.0, 0.0]},
                         "initial": {"z": 50.0}, "simulation": {"log_every": log_every}})
    with pytest.raises(SimulationDiverged) as e:
        engine.run(s.compile(), s)
    d = e.value
    part = d.result
    assert d.state_name == "phi" and abs(d.value) > math.radians(s.simulation.max_angle_deg)
    assert part.columns == s.compile().columns and part.scenario is s
    assert part.t[-1] < d.time <= part.t[-1] + log_every * 1e-3 + 1e-12
    assert np.isfinite(part.data).all()
    # The rows of a run that stops at the last logged period (before the step that diverged):
    # the log is the run's own.
    short = s.updated({"simulation": {"duration": part.t[-1]}})
    with warnings.catch_warnings():  # (it passes simulation.validity_angle_deg: a warning, as it should)
        warnings.simplefilter("ignore", ScenarioWarning)
        rows = engine.run(short.compile(), short).data
    assert len(rows) == len(part) - 1 and np.array_equal(rows, part.data[:-1])
    back = pickle.loads(pickle.dumps(d))
    assert (str(back), back.time, back.state_name, back.value) == (str(d), d.time, d.state_name, d.value)
    assert np.array_equal(back.result.data, part.data)


def test_zoh_and_euler_observers_converge_together_as_the_rate_grows():
    diffs = []
    for rate in (1000.0, 10000.0):
        a = paper().updated({"simulation": {"duration": 3.0}, "controller": {"rate_hz": rate}})
        b = a.updated({"controller": {"discretisation": "euler"}})
        ra, rb = engine.run(a.compile(), a), engine.run(b.compile(), b)
        diffs.append(max(np.max(np.abs(ra[s] - rb[s])) for s in ("phi", "theta", "psi", "z")))
    assert diffs[1] < diffs[0] / 5
    assert diffs[1] < math.radians(0.5)


def test_noise_is_seeded_and_reproducible():
    base = paper().updated({"simulation": {"duration": 1.0}, "sensors": {"noise_phi": 1e-3, "noise_z": 1e-3}})
    r1 = engine.run(base.compile(), base)
    r2 = engine.run(base.compile(), base)
    other = base.updated({"sensors": {"seed": 5}})
    r3 = engine.run(other.compile(), other)
    assert np.array_equal(r1.data, r2.data)
    assert not np.array_equal(r1.data, r3.data)
    clean = paper().updated({"simulation": {"duration": 1.0}})
    r0 = engine.run(clean.compile(), clean)
    assert np.std(r1["phi_hat"] - r0["phi_hat"]) > 1e-5


def test_bandwidth_inputs_and_pd_controller():
    """Bandwidth parameterisation against its closed forms, and the loops it defines.

    eso_bandwidth wo gives (3 wo, 3 wo^2, wo^3) on every channel; controller_bandwidth wc gives
    kp = wc^2, kd = 2 wc. With every disturbance off and level attitude references, altitude is
    a double integrator zdd = u0 (gravity fed forward by PD, estimated by ADRC), so a 1 m step
    follows the critically damped 1 - (1 + wc tau) e^{-wc tau}. PD (exact rate, exact gravity)
    departs from it only through the zero-order hold: an error first order in Ts, close to
    (Ts/2) max|zdot| = Ts wc / (2e) (3.7e-4 m at 1 kHz; measured 3.79e-4, and half that at
    2 kHz). ADRC adds the observer's lag (wc/wo = 1/40; measured 5.4e-4 m at 1 kHz): bound 1e-3.
    """
    s = paper().updated({"controller": {"eso_bandwidth": 80.0, "controller_bandwidth": {"altitude": 2.0}}})
    for ch in engine.CHANNELS:
        assert s.controller.eso_gains[ch] == (240.0, 3 * 80.0**2, 80.0**3)
    assert s.controller.kp["altitude"] == 4.0 and s.controller.kd["altitude"] == 4.0
    assert s.controller.kp["roll"] == paper().controller.kp["roll"]
    assert s.controller.kd["roll"] == paper().controller.kd["roll"]
    mixed = paper().updated({"controller": {"eso_bandwidth": {"yaw": 50.0}, "controller_bandwidth": 3.0}})
    assert mixed.controller.eso_gains["yaw"] == (150.0, 7500.0, 125000.0)
    assert all(mixed.controller.kp[ch] == 9.0 and mixed.controller.kd[ch] == 6.0 for ch in engine.CHANNELS)

    wc, t1 = 2.0, 4.0  # the step comes once ADRC's observer has learnt gravity (and the drop it
    # caused has decayed, (1 + wc t) e^{-wc t} < 3e-3 by then)

    def altitude_step(kind, rate):
        sc = paper().updated({
            "controller": {"kind": kind, "eso_bandwidth": 80.0, "controller_bandwidth": {"altitude": wc},
                           "rate_hz": rate},
            "disturbances": {"drag": False, "ground_effect": False, "wind": False, "com_coupling": False},
            "reference": {"roll_deg": 0.0, "pitch_deg": 0.0, "yaw_deg": 0.0,
                          "altitude_profile": [[0.0, 5.0], [t1, 5.0], [t1, 6.0]]},
            "initial": {"z": 5.0}, "simulation": {"duration": 9.0}})
        r = engine.run(sc.compile(), sc)
        for sym in ("phi", "theta", "psi", "x", "y"):  # level rotors, equal speeds: nothing else moves
            assert np.all(r[sym] == 0.0), (kind, sym)
        tau = np.maximum(r.t - t1, 0.0)
        ideal = 5.0 + (r.t >= t1) * (1.0 - (1.0 + wc * tau) * np.exp(-wc * tau))
        after = r.t >= t1
        return np.max(np.abs(r["z"] - ideal)[after]), np.max(np.abs(r["z"] - ideal)[~after])

    bound = 1e-3 * wc / (2 * math.e)
    pd1, pd_before = altitude_step("pd", 1000.0)
    pd2, _ = altitude_step("pd", 2000.0)
    assert pd_before == 0.0  # hover with gravity fed forward is exact
    assert pd1 < 1.1 * bound
    assert 0.45 < pd2 / pd1 < 0.55
    adrc1, _ = altitude_step("adrc", 1000.0)
    assert adrc1 < 1e-3


# --- scenarios -----------------------------------------------------------------------------


def test_scenario_toml_round_trip():
    s = paper().updated({"reference": {"altitude_profile": [[0, 0], [2, 1.5], [5, 1.5]]},
                         "controller": {"eso_gains": {"yaw": [60, 1200, 8000]}},
                         "vehicle": {"geometry": {"m_r": 0.5}}})
    back = Scenario.from_toml(s.to_toml())
    assert back == s
    assert back.to_toml() == s.to_toml()


def test_a_scenario_file_names_the_preset_it_changes_as_its_base(tmp_path, capsys):
    from dataclasses import replace

    from qmadrc.scenario import paper_corrected

    f = tmp_path / "s.toml"
    f.write_text('base = "paper-corrected"\n[simulation]\nduration = 0.5\n')
    pc = paper_corrected()
    assert Scenario.load(f) == replace(pc, simulation=replace(pc.simulation, duration=0.5))
    assert main(["scenario", "check", str(f)]) == 0
    f.write_text('base = "paper_corected"\n')
    with pytest.raises(ScenarioError, match=r"s\.toml: base = 'paper_corected': must be one of \[.*'paper-corrected'"):
        Scenario.load(f)
    # Not in a change to a scenario already given (it would replace it): --set, a campaign's [base].
    with pytest.raises(ScenarioError, match="names its preset only at the top of a file"):
        paper().updated({"base": "fig5"})
    assert main(["simulate", "--set", "base=fig5", "--out", str(tmp_path / "o")]) == 2
    assert "names its preset only at the top of a file" in capsys.readouterr().err


def test_the_compile_notice_says_why_it_compiles(monkeypatch, capsys):
    import time

    from qmadrc import _precompile, cli, cli_shared

    monkeypatch.setattr(engine, "run", lambda *a, **k: time.sleep(0.5))
    monkeypatch.setattr(engine, "any_loaded", lambda: False)
    monkeypatch.setattr(cli, "_NOTICE_DELAY", 0.05)
    said = {}
    for cold in (True, False):
        monkeypatch.setattr(_precompile, "needed", lambda: cold)
        monkeypatch.setattr(cli, "_noticed", [])
        cold_list = []  # cli reads the list cli_shared.start_precompiling fills
        monkeypatch.setattr(cli, "_cold", cold_list)
        monkeypatch.setattr(cli_shared, "cold", cold_list)
        monkeypatch.setattr(cli, "_helper", [None])  # (no compiling process started)
        cli._run(paper())
        said[cold] = capsys.readouterr().err
    assert "the first run after an install or an update" in said[True]
    # A warm cache that lacks only this variant: not "the first run after an install".
    assert "compiling the simulation kernel for plain runs (the first such run" in said[False]
    assert "the first run after" not in said[False]


@pytest.mark.parametrize("text,key", [
    ("[controller]\nfoo = 1\n", "controller.foo"),
    ("[vehicle]\nmass = 'heavy'\n", "vehicle.mass"),
    ("[vehicle]\nmass = -2\n", "mass"),
    ("[simulation]\nduration = -1\n", "simulation.duration"),
    ("[controller]\nkind = 'lqr'\n", "controller.kind"),
    ("[controller]\nrate_hz = 100\ndiscretisation = 'euler'\n", "spectral radius"),
    ("[disturbances]\nskid_height = 0.1\n", "skid_height"),
    ("[vehicle]\nz_G = 0.8\n", "z_G"),
    ("[reference]\naltitude_profile = [[1, 0], [0, 1]]\n", "non-decreasing"),
    ("[initial]\nz = -1\n", "initial.z"),
    ("[disturbances]\nwind_alpha = [1, 2]\n", "wind_alpha"),
    ("nonsense = = 1", "not valid TOML"),
])
def test_bad_scenarios_name_the_key(text, key):
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.").replace("(", r"\(")):
        Scenario.from_toml(text).compile()


# --- command line ----------------------------------------------------------------------------


def test_cli_simulate_writes_results(tmp_path, capsys):
    sc = tmp_path / "short.toml"
    sc.write_text("[simulation]\nduration = 2.0\n")
    out = tmp_path / "out"
    assert main(["simulate", str(sc), "--out", str(out), "--no-figures"]) == 0
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    for col in ("t", "phi", "dy", "phi_hat", "dphi_hat", "f_phi_hat", "f_phi_true", "f_z_true", "z_ref",
                "U1", "U4", "omega1", "omega4"):
        assert col in header
    m = json.loads((out / "metrics.json").read_text())
    assert set(m["channels"]) == {"roll", "pitch", "yaw", "altitude"}
    assert set(m["channels"]["roll"]) >= {"rise_time", "settling_time", "overshoot_pct", "steady_state_error",
                                          "iae", "ise", "itae", "disturbance_rmse", "peak_control"}
    assert Scenario.load(out / "scenario.toml").simulation.duration == 2.0


# A 3 kg geometry vehicle grasping 0.5 kg the controller does not know of: theta
# passes 90 deg at 2.383 s.
GRASP_DIVERGES = """[vehicle.geometry]
m_q = 2.4
m_r = 0.6
[simulation]
duration = 3.0
[[payload]]
mass = 0.5
grasp_time = 2.0
"""


@pytest.mark.slow
@pytest.mark.parametrize("figures", [False, True])
def test_a_diverged_simulate_writes_the_run_up_to_it_beside_out_and_leaves_out_alone(tmp_path, capsys, figures):
    short = tmp_path / "short.toml"
    short.write_text("[simulation]\nduration = 0.2\n")
    out = tmp_path / "out"
    assert main(["simulate", str(short), "--out", str(out), "--no-figures"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()
    div = tmp_path / "grasp.toml"
    div.write_text(GRASP_DIVERGES)
    assert main(["simulate", str(div), "--out", str(out)] + ([] if figures else ["--no-figures"])) == 3
    err = capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # --out as it was
    d = tmp_path / "out.diverged"
    assert f"the run up to it is in {d}/" in err and "--out is left as it was" in err
    m = json.loads((d / "metrics.json").read_text())
    dv = m["diverged"]
    assert dv["state"] == "theta" and dv["time"] == pytest.approx(2.383)
    assert dv["value"] > math.pi / 2 and dv["limit"] == {"key": "simulation.max_angle_deg", "value": 90.0}
    assert dv["likely_causes"] == ["the 0.5 kg payload[0] grasped at 2 s"]
    rows = (d / "timeseries.csv").read_text().splitlines()
    assert len(rows) == 1 + 2383 and float(rows[-1].split(",")[0]) == pytest.approx(2.382)
    assert m["events"][0]["kind"] == "grasp" and m["events"][0]["altitude_dip"] is not None
    assert Scenario.load(d / "scenario.toml") == Scenario.load(div)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["grasp.toml", "out", "out.diverged", "short.toml"]
    if figures:
        assert {"overview.png", "events.png", "arm.png"} <= {p.name for p in (d / "figures").glob("*.png")}
    else:
        assert not (d / "figures").exists()


def test_cli_bad_input_fails_cleanly_and_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[controller]\nkp = {roll = -1}\n")
    out = tmp_path / "out"
    assert main(["simulate", str(bad), "--out", str(out)]) == 2
    assert "controller.kp.roll" in capsys.readouterr().err
    assert not out.exists()
    diverge = tmp_path / "div.toml"
    diverge.write_text("[controller]\nkind = 'off'\nopen_loop_U = [19.62, 0.3, 0, 0]\n[initial]\nz = 50.0\n")
    assert main(["simulate", str(diverge), "--out", str(out), "--no-figures"]) == 3
    assert "diverged" in capsys.readouterr().err
    assert not out.exists()  # (the run up to it is in out.diverged/)
    assert main(["simulate", str(tmp_path / "missing.toml"), "--out", str(out)]) == 2
    assert not out.exists()
    assert list(tmp_path.glob(".qmadrc-*")) == []


def test_csv_is_what_csv_writer_writes(tmp_path):
    """repr-exact floats (NaN, infinities, -0.0, subnormals), the bytes csv.writer writes."""
    import csv
    import io

    from qmadrc.result import Result

    rng = np.random.default_rng(1)
    data = rng.standard_normal((4321, 7)) * 10.0 ** rng.integers(-30, 30, (4321, 7))
    data[::5, 0] = 49.0
    data[1:10, 1] = [np.nan, np.inf, -np.inf, -0.0, 5e-324, 1e22, 1 / 3, 2.5, 0.0]
    res = Result(data, ["t", "a", "b_c", "d", "e", "f", "g"])
    want = io.StringIO(newline="")
    w = csv.writer(want)
    w.writerow(res.columns)
    w.writerows(data.tolist())
    res.to_csv(tmp_path / "r.csv")
    assert (tmp_path / "r.csv").read_bytes() == want.getvalue().encode()


_IMPORTS = """
import sys
from qmadrc.cli import main
assert main(sys.argv[1:]) == 0
print(",".join(sorted(m for m in ("matplotlib", "scipy.optimize", "qmadrc.plots", "qmadrc.campaign",
                                 "qmadrc.tuning") if m in sys.modules)))
"""


@pytest.mark.slow
def test_simulate_imports_only_what_it_needs(tmp_path):
    """Without figures nothing imports matplotlib; with them, the process forked to draw them
    does, not this one (or it fell back to drawing here)."""
    import subprocess
    import sys

    sc = tmp_path / "short.toml"
    sc.write_text("[simulation]\nduration = 0.5\n")
    for extra in (["--no-figures"], []):
        out = tmp_path / f"out{len(extra)}"
        p = subprocess.run([sys.executable, "-c", _IMPORTS, "simulate", str(sc), "--out", str(out), *extra],
                           capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, p.stderr
        assert p.stdout.splitlines()[-1] == "", (extra, p.stdout.splitlines()[-1])
        if not extra:
            assert len(list((out / "figures").glob("*.png"))) == 15


@pytest.mark.slow
def test_cli_figures_and_scenario_show(tmp_path, capsys):
    sc = tmp_path / "short.toml"
    sc.write_text("[simulation]\nduration = 1.0\n")
    assert main(["figures", str(sc), "--out", str(tmp_path / "figs")]) == 0
    names = sorted(p.name for p in (tmp_path / "figs").glob("*.png"))
    assert "fig02_ground_effect.png" in names and "fig17_yaw_control.png" in names and len(names) == 15
    capsys.readouterr()
    assert main(["scenario", "show", "--preset", "fig5"]) == 0
    shown = capsys.readouterr().out
    assert Scenario.from_toml(shown) == fig5()


def test_cli_assess_reports_each_requirement(tmp_path, capsys):
    """Every number assess prints is the design's own evaluation (evaluate_design), to the digits
    printed; the U1_cmd margin also by hand: Table 2's largest command is the first,
    U1_cmd(0) = 5 kp m / G(0) = 72.40 N (the observer starts at rest), so the margin to 49 N is
    72.40 - 49 = 23.40 N (SDO's constraints are in the signal's units). Exit 4 when infeasible,
    0 when feasible."""
    import re

    from qmadrc.requirements import Requirements
    from qmadrc.tuning import evaluate_design

    def assess(limit):
        req = tmp_path / f"req{limit:g}.toml"
        req.write_text("[objective]\ndisturbance_rmse = 1.0\n\n[[step]]\nchannel = 'altitude'\n"
                       "rise_time = 3.0\nsettling_time = 3.5\nsettling_pct = 10\novershoot_pct = 20\n\n"
                       f"[[bound]]\nsignal = 'U1_cmd'\nupper = [[0, {limit}], [2, {limit}]]\n")
        sc = tmp_path / "s.toml"
        sc.write_text("[simulation]\nduration = 4.0\n")
        code = main(["assess", str(sc), "--requirements", str(req)])
        out = capsys.readouterr().out
        ev, names, fails = evaluate_design(Scenario.load(sc), Requirements.load(req))
        assert not fails
        head = re.search(r"objective (\S+), (feasible|INFEASIBLE), largest constraint (\S+) ", out)
        assert head, out
        assert float(head.group(1)) == float(f"{ev.objective:.5g}")
        assert (head.group(2) == "feasible") == ev.feasible
        assert float(head.group(3)) == float(f"{max(ev.constraints):.4g}")
        lines = out.splitlines()
        table = lines[[i for i, ln in enumerate(lines) if ln.startswith("requirement")][0] + 1:]
        table = [ln for ln in table if ln.strip() and not ln.startswith("(")]
        printed = {ln[:52].rstrip(): float(ln[52:]) for ln in table}
        assert printed == {n[:52]: float(f"{c:.4g}") for n, c in zip(names, ev.constraints)}
        assert len(printed) == len(names) == 2 + 5 + 1  # stability, the step's five edges, the bound
        return code, printed, ev

    s = paper()
    v, ge = s.vehicle, s.disturbances.ground_effect
    G0 = 1.0 / (1.0 - ge.rho * (v.rotor_radius / (4.0 * ge.skid_height)) ** 2)
    first = 5.0 * s.controller.kp["altitude"] * v.mass / G0
    assert first == pytest.approx(72.40, abs=0.005)

    code, printed, ev = assess(49.0)
    assert not ev.feasible and code == 4
    assert printed["U1_cmd upper bound [0, 2] s"] == float(f"{first - 49.0:.4g}") == 23.4
    code, printed, ev = assess(100.0)
    assert ev.feasible and code == 0
    assert printed["U1_cmd upper bound [0, 2] s"] == float(f"{first - 100.0:.4g}") == -27.6


def test_leaving_the_euler_models_validity_range_draws_a_warning_with_the_largest_angle():
    import warnings

    from qmadrc import engine as eng
    from qmadrc.errors import ScenarioWarning
    from qmadrc.scenario import paper

    s = paper().updated({"reference": {"roll_deg": 25.0}, "simulation": {"duration": 3.0}})
    with pytest.warns(ScenarioWarning, match=r"\|phi\| reached .* simulation.validity_angle_deg = 15") as rec:
        r = eng.run(s.compile(), s)
    peak = float(np.degrees(np.max(np.abs(r["phi"]))))
    assert f"{peak:.3g} deg" in str(rec[0].message)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        p = paper().updated({"simulation": {"duration": 3.0}})
        eng.run(p.compile(), p)  # the paper run stays under 15 deg (9.2 deg of roll)
        loose = s.updated({"simulation": {"validity_angle_deg": 60.0}})
        eng.run(loose.compile(), loose)
