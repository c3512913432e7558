"""Campaigns (qmadrc.campaign): the file's refusals, the distributions and plans against their
definitions, members equal to single runs, identical results whatever the chunking, threads
or backend, resuming after an interrupt, the Wilson interval, and SALib's indices."""

from __future__ import annotations

import csv
import json
import math
import os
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


@pytest.mark.skipif(not HAVE_DASK, reason="the dask extra is not installed (pip install '.[dask]')")
def test_an_unreachable_scheduler_is_a_clear_error_within_the_timeout(tmp_path, capsys):
    f = tmp_path / "c.toml"
    f.write_text(BASE.format(n=16, chunk=8, plan="sobol"))
    out = tmp_path / "out"
    t = time.perf_counter()
    assert main(["campaign", str(f), "--out", str(out), "--scheduler", "tcp://127.0.0.1:9"]) == 2
    assert time.perf_counter() - t < execute.CONNECT_TIMEOUT + 20
    assert "no Dask scheduler answered" in capsys.readouterr().err
    assert not out.exists()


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
