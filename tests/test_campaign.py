"""Campaigns (qmadrc.campaign): the file's refusals, the distributions and plans against their
definitions, members equal to single runs, identical results whatever the chunking, threads
or backend, resuming after an interrupt, the Wilson interval, and SALib's indices."""

from __future__ import annotations

import csv
import json
import math
import os
import re
import time

import numpy as np
import pytest

from qmadrc import engine
from qmadrc.campaign import Campaign, execute, run, wilson
from qmadrc.campaign.spec import Parameter
from qmadrc.cli import main
from qmadrc.errors import ScenarioError
from qmadrc.metrics import METRIC_NAMES
from qmadrc.scenario import Scenario

try:
    import distributed  # noqa: F401

    HAVE_DASK = True
except ImportError:
    HAVE_DASK = False
try:
    import SALib  # noqa: F401

    HAVE_SALIB = True
except ImportError:
    HAVE_SALIB = False

BASE = """
[campaign]
name = "t"
samples = {n}
seed = 5
chunk = {chunk}
plan = "{plan}"
[base]
simulation = {{ duration = 1.0 }}
fault = [{{ kind = "rotor_efficiency", rotor = 2, efficiency = 0.95, start = 0.5 }}]
[[parameter]]
key = "vehicle.mass"
distribution = "uniform"
low = 1.8
high = 2.4
[[parameter]]
key = "sensors.noise_z"
distribution = "uniform"
low = 0.0
high = 0.01
[[parameter]]
key = "fault[0].efficiency"
distribution = "choice"
values = [0.9, 0.95, 1.0]
[[criterion]]
metric = "altitude.max_error"
max = 5.5
"""


def camp(n=24, chunk=8, plan="lhs", extra="") -> Campaign:
    return Campaign.from_toml(BASE.format(n=n, chunk=chunk, plan=plan) + extra)


# --- the campaign file -------------------------------------------------------------------------


@pytest.mark.parametrize("change, msg", [
    (("samples = 24", "samples = 0"), r"campaign\.samples"),
    (("low = 1.8\nhigh = 2.4", "low = 2.4\nhigh = 1.8"), r"parameter\[0\]\.low = 2\.4 must be below parameter\[0\]\.high"),
    (("metric = \"altitude.max_error\"", "metric = \"altitude.wobble\""), r"criterion\[0\]\.metric = 'altitude\.wobble'"),
    (("metric = \"altitude.max_error\"", "metric = \"height.iae\""), r"criterion\[0\]\.metric.*channels are"),
    (("plan = \"lhs\"", "plan = \"grid\""), r"campaign\.plan"),
    (("key = \"vehicle.mass\"", "key = \"vehicle.colour\""), r"parameter\[0\].*vehicle\.colour"),
    (("low = 1.8\nhigh = 2.4", "low = -1.0\nhigh = 2.4"), r"parameter\[0\] \(vehicle\.mass = -1\.0\).*vehicle\.mass"),
    (("key = \"fault[0].efficiency\"", "key = \"fault[3].efficiency\""), r"index 3 is past the end"),
    (("distribution = \"uniform\"\nlow = 1.8", "distribution = \"normal\"\nlow = 1.8"), r"parameter\[0\]"),
    (("seed = 5", "seed = 5\ncolour = 1"), r"campaign\.colour"),
])
def test_a_bad_campaign_is_refused_by_name(change, msg):
    text = BASE.format(n=24, chunk=8, plan="lhs").replace(*change)
    with pytest.raises(ScenarioError, match=msg):
        Campaign.from_toml(text)


def test_a_negative_spread_and_a_missing_argument_are_refused_by_name():
    with pytest.raises(ScenarioError, match=r"parameter\[0\]\.std = -0\.1: must be > 0"):
        Campaign.from_toml(BASE.format(n=4, chunk=4, plan="lhs").replace(
            'distribution = "uniform"\nlow = 1.8\nhigh = 2.4', 'distribution = "normal"\nmean = 2.0\nstd = -0.1', 1))
    with pytest.raises(ScenarioError, match=r"parameter\[0\]\.std is required for distribution = 'normal'"):
        Campaign.from_toml(BASE.format(n=4, chunk=4, plan="lhs").replace(
            'distribution = "uniform"\nlow = 1.8\nhigh = 2.4', 'distribution = "normal"\nmean = 2.0', 1))
    with pytest.raises(ScenarioError, match=r"sobol.*power of 2"):
        camp(n=24, extra='[sensitivity]\nmethod = "sobol"\nmetric = "altitude.iae"\n')


def test_the_command_line_offers_the_shipped_campaigns():
    from qmadrc import cli_campaign
    from qmadrc.campaign.spec import PRESETS

    assert sorted(cli_campaign.PRESET_NAMES) == sorted(PRESETS)


# --- distributions and plans -----------------------------------------------------------------


def test_the_inverse_cdfs_are_the_distributions():
    from scipy import stats

    u = np.array([0.1, 0.5, 0.9])
    assert np.allclose(Parameter("k", "uniform", {"low": 1.0, "high": 3.0}).ppf(u), [1.2, 2.0, 2.8])
    lg = Parameter("k", "loguniform", {"low": 0.01, "high": 100.0}).ppf(u)
    assert np.allclose(lg, [10 ** -1.6, 1.0, 10 ** 1.6])  # uniform in log10 from -2 to 2
    nm = Parameter("k", "normal", {"mean": 2.0, "std": 0.5}).ppf(u)
    assert np.allclose(nm, 2.0 + 0.5 * np.array([-1.2815515655446004, 0.0, 1.2815515655446004]))
    tn = Parameter("k", "truncnormal", {"mean": 0.0, "std": 1.0, "low": 0.0, "high": 10.0}).ppf(u)
    # a half-normal: F(x) = 2 Phi(x) - 1
    assert np.allclose(2 * stats.norm.cdf(tn) - 1, u)
    ch = Parameter("k", "choice", {"values": ["a", "b", "c"], "weights": [1.0, 2.0, 1.0]})
    assert ch.ppf(np.array([0.2, 0.3, 0.7, 0.8])) == ["a", "b", "b", "c"]


def test_a_latin_hypercube_has_one_point_per_stratum_and_a_plan_is_reproducible():
    from qmadrc.campaign.sampling import unit_plan

    U = unit_plan("lhs", 50, 3, 9)
    for j in range(3):
        assert sorted(np.floor(U[:, j] * 50).astype(int)) == list(range(50))
    assert np.array_equal(U, unit_plan("lhs", 50, 3, 9))
    assert not np.array_equal(U, unit_plan("lhs", 50, 3, 10))
    S = unit_plan("sobol", 64, 2, 1)
    # a scrambled Sobol net of 2^6 points: one point in each of the 8 x 8 cells
    cells = {(int(a * 8), int(b * 8)) for a, b in S}
    assert len(cells) == 64


def test_the_wilson_interval_of_published_examples():
    lo, hi = wilson(8, 10)  # Wilson (1927) as tabulated, e.g. Newcombe (1998): 0.490 to 0.943
    assert (round(lo, 3), round(hi, 3)) == (0.490, 0.943)
    lo, hi = wilson(0, 64)
    assert lo == 0.0 and hi == pytest.approx(1.959964**2 / (64 + 1.959964**2), rel=1e-6)


# --- members are single runs, whatever the execution ------------------------------------------


def test_each_member_equals_its_single_run_and_its_toml_reruns_it_exactly(tmp_path):
    c = camp()
    r = run(c, quiet=True)
    assert r.n == 24 and (r.status == execute.OK).all()
    for i in (0, 7, 23):
        s = r.member_scenario(i)
        assert s.vehicle.mass == r.values[0][i] and s.faults[0].efficiency == r.values[2][i]
        one = engine.run(s.compile(log_every=0))
        assert np.array_equal(one.online_metrics, r.metrics[i], equal_nan=True)
        path = tmp_path / f"m{i}.toml"
        s.save(path)
        again = engine.run(Scenario.load(path).compile(log_every=0))
        assert np.array_equal(again.online_metrics, r.metrics[i], equal_nan=True)
    # the campaign changed the true vehicle only: the controller's model is the base's
    assert all(r.member_scenario(i).controller.model == c.base.controller.model for i in range(3))


def test_chunking_and_threads_do_not_change_a_bit():
    a = run(camp(chunk=5), workers=1, quiet=True)
    b = run(camp(chunk=24), workers=2, quiet=True)
    assert np.array_equal(a.metrics, b.metrics, equal_nan=True)
    assert np.array_equal(a.status, b.status)


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_DASK, reason="the dask extra is not installed (pip install '.[dask]')")
def test_a_two_process_local_cluster_gives_the_local_backends_numbers():
    a = run(camp(chunk=6), quiet=True)
    b = run(camp(chunk=6), scheduler="local", workers=2, quiet=True)
    assert b.backend.startswith("dask")
    assert np.array_equal(a.metrics, b.metrics, equal_nan=True)
    assert np.array_equal(a.status, b.status)


def test_an_interrupt_keeps_finished_chunks_and_resume_runs_only_the_rest(tmp_path, monkeypatch):
    out = tmp_path / "out"
    full = run(camp(), quiet=True)
    calls = []
    real = execute.simulate_prepared  # the kernel's part of a chunk (its members are built ahead)

    def flaky(task, prepared):
        if task.index < 0:  # the base scenario, run before any member
            return real(task, prepared)
        calls.append(task.index)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(task, prepared)

    monkeypatch.setattr(execute, "simulate_prepared", flaky)
    with pytest.raises(KeyboardInterrupt):
        run(camp(), out, quiet=True)
    part = tmp_path / "out.partial"
    assert sorted(p.name for p in part.glob("chunk_*.npz")) == ["chunk_000000.npz", "chunk_000001.npz"]
    with pytest.raises(ScenarioError, match="--resume"):
        run(camp(), out, quiet=True)
    with pytest.raises(ScenarioError, match="different campaign"):
        run(camp(plan="random"), out, resume=True, quiet=True)
    calls.clear()
    monkeypatch.setattr(execute, "simulate_prepared", lambda t, p: (calls.append(t.index), real(t, p))[1])
    again = run(camp(), out, resume=True, quiet=True)
    assert calls == [-1, 2] and again.resumed == 16 and full.resumed == 0
    assert np.array_equal(again.metrics, full.metrics, equal_nan=True)


# --- the command ----------------------------------------------------------------------------------


@pytest.mark.slow
def test_campaign_command_writes_every_output(tmp_path, capsys):
    f = tmp_path / "c.toml"
    f.write_text(BASE.format(n=16, chunk=8, plan="sobol"))
    out = tmp_path / "out"
    assert main(["campaign", str(f), "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    rows = list(csv.DictReader(open(out / "samples.csv")))
    assert s["n"] == 16 == len(rows)
    ok = [r["pass"] == "true" for r in rows]
    assert s["passed"] == sum(ok) and s["pass_rate"] == sum(ok) / 16
    assert s["pass_rate_wilson95"] == list(wilson(sum(ok), 16))
    v = [float(r["altitude.max_error"]) for r in rows if r["status"] == "ok"]
    assert s["metrics"]["altitude.max_error"]["p50"] == pytest.approx(float(np.percentile(v, 50)))
    assert s["metrics"]["altitude.max_error"]["max"] == max(v)
    assert [all(float(r["altitude.max_error"]) <= 5.5 for _ in [0]) for r in rows] == ok
    worst = sorted(os.listdir(out / "worst"))
    assert len(worst) == 5
    i = int(worst[0].split("_")[1].split(".")[0])
    rerun = engine.run(Scenario.load(out / "worst" / worst[0]).compile(log_every=0))
    got = [float(rows[i][f"{ch}.{m}"]) if rows[i][f"{ch}.{m}"] else math.nan
           for ch in ("roll", "pitch", "yaw", "altitude") for m in METRIC_NAMES]
    assert np.array_equal(rerun.online_metrics.ravel(), np.array(got), equal_nan=True)
    assert {"histograms.png", "scatter.png", "worst.png"} <= set(os.listdir(out / "figures"))
    assert not (tmp_path / "out.partial").exists()
    assert "pass (" in capsys.readouterr().out


def test_a_bad_campaign_file_exits_2_and_writes_nothing(tmp_path, capsys):
    f = tmp_path / "c.toml"
    f.write_text(BASE.format(n=16, chunk=8, plan="sobol").replace("high = 2.4", "high = 1.0"))
    out = tmp_path / "out"
    assert main(["campaign", str(f), "--out", str(out)]) == 2
    assert "parameter[0].low = 1.8 must be below parameter[0].high" in capsys.readouterr().err
    assert not out.exists() and not (tmp_path / "out.partial").exists()


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_DASK, reason="the dask extra is not installed (pip install '.[dask]')")
def test_an_unreachable_scheduler_is_a_clear_error_within_the_timeout(tmp_path, capsys):
    f = tmp_path / "c.toml"
    f.write_text(BASE.format(n=16, chunk=8, plan="sobol"))
    out = tmp_path / "out"
    t = time.perf_counter()
    assert main(["campaign", str(f), "--out", str(out), "--scheduler", "tcp://127.0.0.1:9"]) == 2
    assert time.perf_counter() - t < execute.CONNECT_TIMEOUT + 20
    err = capsys.readouterr().err
    assert "no Dask scheduler answered" in err and "nothing was written" in err
    assert not out.exists() and not (tmp_path / "out.partial").exists()  # nothing blocks the next run


# --- sensitivity ---------------------------------------------------------------------------------

# Two gains over [1, 3]: altitude.iae depends on the altitude gain and (next to) not at all on
# the yaw gain.
SENSITIVITY = """
[campaign]
samples = {n}
seed = 1
[base]
simulation = {{ duration = 3.0 }}
[[parameter]]
key = "controller.kp.altitude"
distribution = "uniform"
low = 1.0
high = 3.0
[[parameter]]
key = "controller.kp.yaw"
{yaw}
[sensitivity]
method = "{method}"
metric = "altitude.iae"
"""


@pytest.mark.skipif(not HAVE_SALIB, reason="SALib is not installed (pip install '.[sensitivity]')")
def test_sobol_indices_put_the_altitude_error_on_the_altitude_parameter():
    # altitude.iae depends on the altitude gain and not at all on the yaw gain: S1 and ST say so
    c = Campaign.from_toml(SENSITIVITY.format(n=64, method="sobol",
                                              yaw='distribution = "uniform"\nlow = 1.0\nhigh = 3.0'))
    from qmadrc.campaign import report

    r = run(c, quiet=True)
    assert r.n == 64 * 4
    s = report.sensitivity(r)["indices"]
    assert s["controller.kp.altitude"]["ST"] > 0.9 and s["controller.kp.altitude"]["S1"] > 0.8
    assert abs(s["controller.kp.yaw"]["ST"]) < 1e-6 and abs(s["controller.kp.yaw"]["S1"]) < 0.05


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_DASK, reason="the dask extra is not installed (pip install '.[dask]')")
def test_robust_tuning_on_a_local_cluster_finds_the_local_design_bit_for_bit():
    from qmadrc import tuning
    from qmadrc.campaign.execute import TuneBackend
    from qmadrc.requirements import Requirements
    from qmadrc.scenario import paper

    req = Requirements.from_dict({
        "objective": {"iae": {"altitude": 1.0}},
        "bound": [{"signal": "U1_cmd", "upper": [[0, 60.0], [2, 60.0]]}],
        "robust": {"samples": 3, "method": "lhs", "seed": 1, "ranges": {"vehicle.mass": [1.9, 2.3]}}})
    s = paper().updated({"simulation": {"duration": 2.0}})
    kw = dict(variables="per_channel", free=["kp_altitude", "kd_altitude"], maxiter=3)
    here = tuning.tune(s, req, **kw)
    with TuneBackend("local", 2) as backend:
        assert backend.workers == 2
        there = tuning.tune(s, req, backend=backend, **kw)
    assert np.array_equal(here.z, there.z)
    assert here.final.objective == there.final.objective and here.simulations == there.simulations
    assert np.array_equal(here.final.constraints, there.final.constraints)


def test_a_requirements_file_is_a_criterion_on_every_control_sample(tmp_path):
    (tmp_path / "req.toml").write_text("""
[objective]
iae = { altitude = 1.0 }
[[bound]]
signal = "z"
lower = [[8.0, 4.97], [10.0, 4.97]]
""")
    c = Campaign.from_toml("""
[campaign]
samples = 12
seed = 4
chunk = 5
requirements = "req.toml"
[base]
simulation = { duration = 10.0 }
[[parameter]]
key = "vehicle.mass"
distribution = "uniform"
low = 1.6
high = 2.6
""", root=tmp_path)
    r = run(c, quiet=True)
    assert r.constraint_names and r.constraints.shape == (12, len(r.constraint_names))
    for i in range(12):
        s = r.member_scenario(i)
        full = engine.run(s.compile(log_every=1))
        win = full.t >= 8.0
        # the lower bound z >= 4.97 over [8, 10] s: SDO's distance, the largest 4.9 - z on a sample
        assert r.constraints[i].max() == pytest.approx(float(np.max(4.97 - full["z"][win])), abs=1e-12)
        assert r.passed[i] == (np.max(4.97 - full["z"][win]) <= r.tolerances.max())
        assert np.array_equal(engine.run(s.compile(log_every=0)).online_metrics, r.metrics[i], equal_nan=True)
    assert 0 < r.passed.sum() < 12  # the heavy members sag below the bound
    with pytest.raises(ScenarioError, match="cannot vary with them"):
        Campaign.from_toml("""
[campaign]
samples = 4
requirements = "req.toml"
[[parameter]]
key = "reference.altitude"
distribution = "uniform"
low = 4.0
high = 6.0
""", root=tmp_path)


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_SALIB, reason="SALib is not installed (pip install '.[sensitivity]')")
def test_morris_elementary_effects_rank_the_altitude_gain_first(tmp_path):
    c = Campaign.from_toml(SENSITIVITY.format(n=8, method="morris",
                                              yaw='distribution = "normal"\nmean = 2.0\nstd = 0.3'))
    from qmadrc.campaign import report

    r = run(c, quiet=True)
    assert r.n == 8 * 3  # trajectories of d + 1 points
    # each trajectory moves one parameter at a time by one grid step (levels = 4: a third)
    steps = np.abs(np.diff(r.U.reshape(8, 3, 2), axis=1))
    assert np.all(np.sum(steps > 1e-12, axis=2) == 1)
    s = report.sensitivity(r)["indices"]
    assert s["controller.kp.altitude"]["mu_star"] > 1e4 * s["controller.kp.yaw"]["mu_star"]
    # a higher altitude gain climbs faster: the IAE falls, so the mean effect is negative
    assert s["controller.kp.altitude"]["mu"] < 0
    assert (report.write(r, tmp_path)["sensitivity"]["method"] == "morris"
            and (tmp_path / "figures" / "sensitivity.png").exists())


# --- members the scenario refuses, keys that would do nothing, metrics beyond the channels --------


def _far_tail(monkeypatch, member=3, u=1e-7):
    """Put one member of every plan in the far lower tail (where a normal's draw can be refused)."""
    from qmadrc.campaign import sampling

    real = sampling.unit_plan

    def plan(*a, **k):
        U = real(*a, **k)
        U[member, 0] = u
        return U

    monkeypatch.setattr(sampling, "unit_plan", plan)


TAIL = BASE.replace('key = "sensors.noise_z"\ndistribution = "uniform"\nlow = 0.0\nhigh = 0.01',
                    'key = "vehicle.mass"\ndistribution = "uniform"\nlow = 1.8\nhigh = 2.4', 1).replace(
    'key = "vehicle.mass"\ndistribution = "uniform"\nlow = 1.8\nhigh = 2.4',
    'key = "sensors.noise_z"\ndistribution = "normal"\nmean = 0.0031\nstd = 0.001', 1)


@pytest.mark.slow
def test_a_member_the_scenario_refuses_is_reported_and_the_campaign_still_finishes(tmp_path, monkeypatch, capsys):
    # noise_z ~ normal(0.0031, 0.001): its 0.1 % point is positive (the probe accepts it), but a
    # member drawn below about 0.1 % gets a negative noise level, which the scenario refuses
    _far_tail(monkeypatch)
    f = tmp_path / "c.toml"
    f.write_text(TAIL.format(n=16, chunk=8, plan="sobol"))
    out = tmp_path / "out"
    assert main(["campaign", str(f), "--out", str(out), "--quiet"]) == 0
    rows = list(csv.DictReader(open(out / "samples.csv")))
    assert rows[3]["status"] == "refused" and "sensors.noise_z" in rows[3]["reason"]
    assert [r["status"] for i, r in enumerate(rows) if i != 3] == ["ok"] * 15
    s = json.loads((out / "summary.json").read_text())
    assert s["failures"]["by_reason"]["refused"]["members"] == [3]
    # the worst members are those that ran: each has its scenario file, and the refused one none
    assert 3 not in [w["member"] for w in s["worst"]] and len(s["worst"]) == 5
    assert sorted(os.listdir(out / "worst")) == sorted(f"member_{w['member']}.toml" for w in s["worst"])
    assert not (tmp_path / "out.partial").exists()


def test_every_member_refused_still_writes_the_outputs(tmp_path):
    from qmadrc.campaign import report

    r = run(Campaign.from_toml(TAIL.format(n=4, chunk=4, plan="random")), quiet=True)
    r.status[:] = execute.REFUSED  # as if the scenario had refused every draw
    r.metrics[:] = np.nan
    s = report.write(r, tmp_path, figures=True)
    assert s["worst"] == [] and os.listdir(tmp_path / "worst") == [] and s["failures"]["count"] == 4


def test_a_continuous_draw_on_a_whole_number_key_is_refused_up_front():
    text = BASE.format(n=8, chunk=8, plan="lhs").replace(
        'key = "sensors.noise_z"\ndistribution = "uniform"\nlow = 0.0\nhigh = 0.01',
        'key = "sensors.seed"\ndistribution = "uniform"\nlow = 0\nhigh = 10')
    # the ends (0 and 10) are whole numbers: only a point inside shows that every draw is refused
    with pytest.raises(ScenarioError, match=r"parameter\[1\] \(sensors\.seed = 2\.5\).*whole numbers only.*choice"):
        Campaign.from_toml(text)
    Campaign.from_toml(text.replace('distribution = "uniform"\nlow = 0\nhigh = 10', 'distribution = "choice"\n'
                                    'values = [0, 1, 2]'))


@pytest.mark.parametrize("base, key, msg", [
    ("", "mission.speed", r"parameter\[0\]\.key = 'mission\.speed': the base scenario has no \[mission\]"),
    ("arm = { extension = [[0.0, 0.3]] }\n", "payload[0].mass", r"no \[payload\]"),
    ("turbulence = { enabled = false }\n", "turbulence.w20",
     r"'turbulence\.w20': turbulence\.enabled = false in the base scenario, so this key would change nothing"),
    ("disturbances = { wind = false }\n", "disturbances.wind_beta[3]", r"disturbances\.wind = false"),
    ("disturbances = { ground_effect = false }\n", "disturbances.ground_effect_rho", r"disturbances\.ground_effect = false"),
])
def test_a_key_under_a_table_the_base_lacks_or_has_off_is_refused_by_name(base, key, msg):
    text = f"""
[campaign]
samples = 4
[base]
simulation = {{ duration = 1.0 }}
{base}[[parameter]]
key = "{key}"
distribution = "uniform"
low = 1.0
high = 2.0
"""
    with pytest.raises(ScenarioError, match=msg):
        Campaign.from_toml(text)
    if "enabled = false" in base:  # on, the same key is a study of it
        Campaign.from_toml(text.replace("enabled = false", "enabled = true"))


def test_a_warning_of_the_base_is_said_once_not_once_per_member(tmp_path, capsys):
    f = tmp_path / "c.toml"
    f.write_text("""
[campaign]
samples = 20
chunk = 8
[base]
simulation = { duration = 0.5 }
[[base.gust]]
axis = "x"
amplitude = 3.0
start = 30.0
duration = 0.5
[[parameter]]
key = "vehicle.mass"
distribution = "uniform"
low = 1.9
high = 2.1
""")
    assert main(["campaign", str(f), "--out", str(tmp_path / "out"), "--quiet", "--no-figures"]) == 0
    assert capsys.readouterr().err.count("warning: gust[0].start = 30 s is at or after the end") == 1

@pytest.mark.parametrize("table, key, low, high, msg", [
    ("[[base.gust]]\naxis = \"x\"\namplitude = 3.0\nstart = 30.0\nduration = 0.5\n", "gust[0].amplitude", 1.0, 10.0,
     r"gust\[0\]\.start = 30 s is at or after the end of the run .* so varying gust\[0\]\.amplitude would change nothing"),
    ("[[base.fault]]\nkind = \"rotor_efficiency\"\nrotor = 1\nefficiency = 0.9\nstart = 30.0\n", "fault[0].efficiency",
     0.5, 0.9, r"fault\[0\]\.start = 30 s .* never acts, so varying fault\[0\]\.efficiency would change nothing"),
    ("[[base.gust]]\naxis = \"x\"\namplitude = 3.0\nstart = 0.5\nduration = 0.5\n", "gust[0].start", 5.0, 9.0,
     r"gust\[0\]\.start = 5 s is at or after the end .* so varying gust\[0\]\.start would change nothing"),
])
def test_a_key_under_a_setting_without_effect_is_refused_by_name(table, key, low, high, msg):
    """A gust or fault that starts after the run never acts, whatever its other keys: a study of
    them would be a study of nothing (every member alike). Within the run, the same key is a study."""
    text = f"""
[campaign]
samples = 4
[base]
simulation = {{ duration = 1.0 }}
{table}[[parameter]]
key = "{key}"
distribution = "uniform"
low = {low}
high = {high}
"""
    with pytest.raises(ScenarioError, match=rf"^<string>: parameter\[0\] \({re.escape(key)}\): " + msg):
        Campaign.from_toml(text)
    if key.endswith(".start"):  # some values within the run: a study of when the gust comes
        Campaign.from_toml(text.replace(f"low = {low}", "low = 0.2"))
    else:
        Campaign.from_toml(text.replace("start = 30.0", "start = 0.5"))


# --- the partial folder: damage, locking, sync ----------------------------------------------------


def _counting(monkeypatch, calls):
    real = execute.simulate_prepared
    monkeypatch.setattr(execute, "simulate_prepared", lambda t, p: (calls.append(t.index), real(t, p))[1])


def test_damaged_chunks_are_run_again_on_resume(tmp_path, monkeypatch, capsys):
    out = tmp_path / "out"
    full = run(camp(), out, quiet=True)  # the API keeps <out>.partial: the caller removes it
    part = tmp_path / "out.partial"
    c0, c1, c2 = (part / f"chunk_00000{k}.npz" for k in range(3))
    c0.write_bytes(c0.read_bytes()[: c0.stat().st_size // 2])  # cut off
    c1.write_bytes(b"")  # emptied
    b = bytearray(c2.read_bytes())
    b[len(b) // 2] ^= 0x10  # one bit of one byte
    c2.write_bytes(bytes(b))
    calls = []
    _counting(monkeypatch, calls)
    again = run(camp(), out, resume=True)
    assert calls == [-1, 0, 1, 2]  # the base, then each damaged chunk again
    assert np.array_equal(again.metrics, full.metrics, equal_nan=True)
    assert "3 kept chunk(s) could not be read whole" in capsys.readouterr().err
    calls.clear()
    run(camp(), out, resume=True, quiet=True)  # now whole, and kept
    assert calls == [-1]


def test_a_kept_chunk_is_synced_to_the_disk_before_it_is_renamed_into_place(tmp_path, monkeypatch):
    events = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(os, "fsync", lambda fd: (events.append("fsync"), real_fsync(fd))[1])
    monkeypatch.setattr(os, "replace", lambda a, b: (events.append(("replace", os.path.basename(b))),
                                                     real_replace(a, b))[1])
    run(camp(), tmp_path / "out", quiet=True)
    renames = [i for i, e in enumerate(events) if isinstance(e, tuple) and e[1].startswith("chunk_")]
    assert len(renames) == 3
    assert all(events[i - 1] == "fsync" for i in renames)  # the file's data, then its name
    assert all(events[i + 1] == "fsync" for i in renames)  # and the folder's entry


def test_a_cut_off_campaign_stamp_is_called_unreadable(tmp_path):
    out = tmp_path / "out"
    run(camp(), out, quiet=True)
    stamp = tmp_path / "out.partial" / "campaign.json"
    stamp.write_text(stamp.read_text()[:20])
    with pytest.raises(ScenarioError, match=r"campaign\.json is unreadable \(JSONDecodeError"):
        run(camp(), out, resume=True, quiet=True)


def test_a_second_campaign_into_the_same_out_is_refused_while_the_first_runs(tmp_path, monkeypatch):
    out = tmp_path / "out"
    c = camp()
    U, _ = execute.plan(c)
    first = execute.Store(out, c, U, c.chunk, resume=False)  # as a running campaign holds it
    try:
        calls = []
        _counting(monkeypatch, calls)
        with pytest.raises(ScenarioError, match=rf"out\.partial is in use by another qmadrc campaign "
                                                rf"\(process {os.getpid()}\) writing the same --out"):
            run(c, out, resume=True, quiet=True)
        assert calls == []  # refused before anything ran, the base included
        assert main(["campaign", "--preset", "payload_wind", "--out", str(out), "--resume", "--chunk", "8"]) == 2
    finally:
        first.close()
    run(c, out, resume=True, quiet=True)  # released: it continues


@pytest.mark.parametrize("contents", [{"notes.txt": "mine"}, {}, {"campaign.json": "{}", "notes.txt": "mine"}])
@pytest.mark.parametrize("resume", [False, True])
def test_a_users_folder_named_like_the_partial_folder_is_refused_and_left_as_it_was(tmp_path, monkeypatch, contents,
                                                                                     resume):
    """``out.partial`` that qmadrc did not make (a user's notes, an empty folder, a stamp beside a
    file qmadrc never writes): refused by name before anything runs, and not a byte written into it
    (no lock file either)."""
    part = tmp_path / "out.partial"
    part.mkdir()
    for name, text in contents.items():
        (part / name).write_text(text)
    calls = []
    _counting(monkeypatch, calls)
    with pytest.raises(ScenarioError, match=r"out\.partial exists and is not a folder qmadrc made"):
        run(camp(), tmp_path / "out", resume=resume, quiet=True)
    assert calls == []
    assert {p.name: p.read_text() for p in part.iterdir()} == contents
    assert not (tmp_path / "out").exists()


# --- the base first, schedulers, interrupts and messages -------------------------------------------


def test_a_base_that_diverges_is_refused_before_any_member_runs(tmp_path, monkeypatch, capsys):
    f = tmp_path / "c.toml"
    f.write_text(BASE.format(n=16, chunk=8, plan="sobol").replace(
        "efficiency = 0.95, start = 0.5", "efficiency = 0.0, start = 0.1"))
    calls = []
    _counting(monkeypatch, calls)
    assert main(["campaign", str(f), "--out", str(tmp_path / "out")]) == 3
    assert calls == [-1]
    err = capsys.readouterr().err
    assert "the base scenario itself diverges (simulation diverged at t = 0.2" in err and "no member was run" in err
    assert err.count("nothing was written") == 1  # said once, by the program
    assert not (tmp_path / "out").exists() and not (tmp_path / "out.partial").exists()


@pytest.mark.parametrize("address, msg", [
    ("tcp://", r"--scheduler 'tcp://': needs a host and a port"),
    ("tcp://127.0.0.1", r"needs a host and a port"),
    ("tcp://127.0.0.1:99999", r"needs a host and a port"),
    ("foo://127.0.0.1:8786", r"--scheduler 'foo://127\.0\.0\.1:8786': unknown protocol 'foo'; qmadrc connects "
                             r"over tcp:// or ws://"),
    # Protocols Dask has that need more than an address (certificates, UCX): said so, not a traceback.
    ("tls://127.0.0.1:1", r"the tls:// protocol needs a TLS security configuration"),
    ("wss://127.0.0.1:1", r"the wss:// protocol needs a TLS security configuration"),
    ("ucx://127.0.0.1:1", r"the ucx:// protocol needs UCX"),
    ("127.0.0.1:8786", r"give 'local' or an address such as tcp://HOST:8786"),
    ("", r"--scheduler is empty"),
])
def test_a_malformed_scheduler_address_is_refused_by_name_in_campaign_and_tune(tmp_path, capsys, address, msg):
    import re

    f = tmp_path / "c.toml"
    f.write_text(BASE.format(n=16, chunk=8, plan="sobol"))
    assert main(["campaign", str(f), "--out", str(tmp_path / "out"), "--scheduler", address]) == 2
    assert re.search(msg, capsys.readouterr().err)
    assert main(["tune", "--preset", "paper", "--requirements", "paper", "--out", str(tmp_path / "t"),
                 "--scheduler", address]) == 2
    assert re.search(msg, capsys.readouterr().err)
    assert not any(tmp_path.glob("out*")) and not (tmp_path / "t").exists()


def test_ctrl_c_says_what_was_kept_and_nothing_else(tmp_path, monkeypatch, capsys):
    f = tmp_path / "c.toml"
    f.write_text(BASE.format(n=24, chunk=8, plan="sobol"))
    real = execute.simulate_prepared
    stop_at = [1]

    def flaky(task, prepared):
        if task.index == stop_at[0]:
            raise KeyboardInterrupt
        return real(task, prepared)

    monkeypatch.setattr(execute, "simulate_prepared", flaky)
    monkeypatch.chdir(tmp_path)
    assert main(["campaign", "c.toml", "--out", "out", "--quiet"]) == 130
    err = capsys.readouterr().err
    assert "1 finished chunk(s) are kept in out.partial: rerun with --resume" in err
    assert "nothing was written" not in err
    # stopped before the first chunk: nothing is kept, and no folder is left to block the next run
    stop_at[0] = 0
    assert main(["campaign", "c.toml", "--out", "out2", "--quiet"]) == 130
    err = capsys.readouterr().err
    assert "interrupted; nothing was written" in err and not (tmp_path / "out2.partial").exists()


def test_wrote_names_the_folder_as_given_and_member_files_name_no_folder(tmp_path, monkeypatch, capsys):
    f = tmp_path / "c.toml"
    f.write_text(BASE.format(n=16, chunk=8, plan="sobol"))
    monkeypatch.chdir(tmp_path)
    assert main(["campaign", str(f), "--out", "out", "--quiet", "--no-figures"]) == 0
    assert capsys.readouterr().err.splitlines()[-1] == "wrote out"
    for p in (tmp_path / "out" / "worst").iterdir():
        text = p.read_text()
        assert str(tmp_path) not in text and "(c.toml)" in text


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_DASK, reason="the dask extra is not installed (pip install '.[dask]')")
def test_a_local_cluster_campaign_prints_no_dask_chatter(tmp_path, capfd):
    import socket

    f = tmp_path / "c.toml"
    f.write_text(BASE.format(n=16, chunk=8, plan="sobol"))
    busy = socket.socket()
    try:
        try:  # Dask's default HTTP port taken, as by another cluster on the machine
            busy.bind(("", 8787))
            busy.listen()
        except OSError:
            pass  # already taken
        assert main(["campaign", str(f), "--out", str(tmp_path / "out"), "--scheduler", "local", "--workers", "2",
                     "--quiet"]) == 0
    finally:
        busy.close()
    err = capfd.readouterr().err
    assert "distributed." not in err and "warning" not in err.lower() and "8787" not in err, err


# --- metrics beyond the channels ---------------------------------------------------------------------

MISSION = """
[campaign]
preset = "mission_square"
samples = 3
seed = 2
chunk = 2
[[parameter]]
key = "vehicle.mass"
distribution = "uniform"
low = 1.9
high = 2.2
[[criterion]]
metric = "mission.waypoints_reached"
min = 5
[[criterion]]
metric = "landing.contact"
min = 1
[[criterion]]
metric = "altitude.max_error"
max = 10.0
"""


def test_criteria_on_mission_and_landing_metrics_are_those_of_simulate(tmp_path):
    from qmadrc.metrics import landing_and_mission_metrics

    r = run(Campaign.from_toml(MISSION), quiet=True)
    assert r.extra_names == ["mission.waypoints_reached", "landing.contact"]
    for i in range(3):
        s = r.member_scenario(i)
        res = engine.run(s.compile(), s)
        d = landing_and_mission_metrics(s, res)  # what simulate writes to metrics.json
        assert r.metric("mission.waypoints_reached")[i] == d["mission"]["waypoints_reached"]
        assert r.metric("landing.contact")[i] == float(d["landing"]["contact"])
        # the logged run gives the channel metrics of a metrics-only run, bit for bit
        assert np.array_equal(r.metrics[i], engine.run(s.compile(log_every=0)).online_metrics, equal_nan=True)
    assert r.passed.all() == bool(np.all(r.metric("mission.waypoints_reached") >= 5))
    from qmadrc.campaign import report

    (tmp_path / "o").mkdir()
    s = report.write(r, tmp_path / "o", figures=False)
    rows = list(csv.DictReader(open(tmp_path / "o" / "samples.csv")))
    assert list(rows[0])[-2:] == ["mission.waypoints_reached", "landing.contact"]
    assert s["metrics"]["mission.waypoints_reached"]["n"] == 3


@pytest.mark.parametrize("preset, metric, msg", [
    ("paper", "mission.waypoints_reached", r"criterion\[0\]\.metric = 'mission\.waypoints_reached': the base "
                                           r"scenario flies no \[mission\]"),
    ("paper", "events[0].altitude_dip", r"has 0 arm events \(no \[arm\]"),
    ("pick_and_place", "events[4].altitude_dip", r"has 4 arm events \(events\[0\] to events\[3\]: extend at 6 s"),
    ("mission_square", "mission.leg_times[5]", r"has 5 waypoints"),
    ("paper", "mission.wobble", r"is not a metric: give <channel>\.<metric>.*mission\.<waypoints_reached"),
    ("paper", "landing.speed", r"is not a metric.*landing\.<touchdown_time"),
])
def test_a_criterion_on_a_metric_the_base_cannot_have_is_refused_by_name(preset, metric, msg):
    text = (f'[campaign]\npreset = "{preset}"\nsamples = 2\n[[parameter]]\nkey = "vehicle.mass"\n'
            f'distribution = "uniform"\nlow = 1.9\nhigh = 2.1\n[[criterion]]\nmetric = "{metric}"\nmax = 1.0\n')
    with pytest.raises(ScenarioError, match=msg):
        Campaign.from_toml(text)


def test_the_campaign_knows_every_number_of_metrics_json():
    # the names a criterion may take are the keys simulate writes (a short mission and an arm event)
    from qmadrc import arm
    from qmadrc.campaign import spec
    from qmadrc.metrics import landing_and_mission_metrics
    from qmadrc.metrics import event_metrics
    from qmadrc.scenario import PRESETS

    s = PRESETS["mission_square"]()
    d = landing_and_mission_metrics(s, engine.run(s.compile(), s))
    assert set(d["mission"]) - {"leg_times"} == set(spec.MISSION_METRICS)
    assert set(d["landing"]) == set(spec.LANDING_METRICS)
    p = PRESETS["pick_and_place"]()
    ev = event_metrics(engine.run(p.compile(), p), arm.events(p))
    assert set(ev[0]) - {"time", "kind", "what"} == set(spec.EVENT_METRICS)


# --- figures show the failures ----------------------------------------------------------------------

DIVERGING = BASE.replace('values = [0.9, 0.95, 1.0]', 'values = [0.3, 1.0]').replace("start = 0.5", "start = 0.1")


def test_the_figures_show_diverged_members():
    from qmadrc.campaign import plots

    r = run(Campaign.from_toml(DIVERGING.format(n=16, chunk=8, plan="sobol")), quiet=True)
    gone = np.flatnonzero(r.status == execute.DIVERGED)
    assert 0 < len(gone) < 16
    fig = plots.scatter(r)
    for ax in fig.axes:
        marks = [c for c in ax.collections if c.get_label().startswith("diverged")]
        assert len(marks) == 1 and len(marks[0].get_offsets()) == len(gone)
    fig = plots.worst(r)
    worst = r.worst(4)
    assert all(r.status[i] == execute.DIVERGED for i in worst)  # the diverged ones are the worst
    for ax in fig.axes:
        lines = {ln.get_label(): ln for ln in ax.get_lines()}
        for i in worst:
            (ln,) = [v for k, v in lines.items() if k.startswith(f"member {i} (diverged at")]
            t = ln.get_xdata()
            stop = float(ln.get_label().split("at ")[1].split(" s")[0])
            assert len(t) > 10 and stop - 0.05 < t[-1] <= stop + 0.005  # (the label rounds to 10 ms)


def test_the_scatter_title_fits_a_figure_of_one_parameter():
    # One parameter: one column of panels, narrower than the title's line about diverged members.
    from qmadrc.campaign import plots

    text = ('[campaign]\nname = "t"\nsamples = 4\nseed = 5\nchunk = 4\n[base]\nsimulation = { duration = 1.0 }\n'
            'fault = [{ kind = "rotor_efficiency", rotor = 2, efficiency = 0.95, start = 0.1 }]\n'
            '[[parameter]]\nkey = "fault[0].efficiency"\ndistribution = "choice"\nvalues = [0.3, 1.0]\n')
    r = run(Campaign.from_toml(text), quiet=True)
    assert (r.status == execute.DIVERGED).any()
    fig = plots.scatter(r)
    fig.canvas.draw()
    title = fig._suptitle
    box = title.get_window_extent(fig.canvas.get_renderer())
    W, H = fig.canvas.get_width_height()
    assert 0 <= box.x0 and box.x1 <= W and box.y1 <= H
    assert "diverged members (no metric)" in title.get_text().replace("\n", " ")


def test_every_campaign_key_is_declared_in_a_table_with_its_doc():
    from qmadrc.campaign import spec

    tables = [spec.CAMPAIGN_TABLE, spec.CRITERION_TABLE, spec.SENSITIVITY_TABLE, *spec.PARAMETER_TABLES.values()]
    assert all(k.doc for t in tables for k in t.keys)
    for dist, args in spec.DISTRIBUTIONS.items():
        assert set(spec.PARAMETER_TABLES[dist].by_name) == {"key", "distribution", *args, *spec.OPTIONAL.get(dist, ())}
    with pytest.raises(ScenarioError, match=r"campaign\.samples is required \(an integer from 1 to 10,000,000\)"):
        Campaign.from_toml(BASE.format(n=4, chunk=4, plan="lhs").replace("samples = 4\n", "", 1))
    with pytest.raises(ScenarioError, match=r"criterion\[0\]\.metric is required \(<channel>\.<metric>"):
        Campaign.from_toml(BASE.format(n=4, chunk=4, plan="lhs").replace('metric = "altitude.max_error"\n', "", 1))
