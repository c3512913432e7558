"""Tuning: recovers known optima, never simulates an unstable observer, reports infeasibility."""

import json
import math

from dataclasses import fields

import numpy as np
import pytest

from qmadrc import tuning
from qmadrc.cli import main
from qmadrc.errors import ParameterError
from qmadrc.requirements import Requirements
from qmadrc.scenario import paper

WC = 6.0  # the closed-loop bandwidth the tracking target asks for: kp = 36, kd = 12
T0 = 0.5  # roll step time


def roll_problem():
    """Roll as a near-ideal double integrator: everything but the roll step switched off.

    With a fast observer (poles at -150) the ADRC loop is y'' = kp (r - y) - kd y', so the
    gains that make roll follow r (1 - (1 + wc t) e^{-wc t}) best are kp = wc^2, kd = 2 wc.
    The step comes at 0.5 s, once the altitude observer has learnt gravity (before that the
    thrust command is near zero and the rotors cannot produce a roll torque).
    """
    s = paper().updated({
        "disturbances": {"drag": False, "ground_effect": False, "wind": False, "com_coupling": False},
        "vehicle": {"Jr": 0.0},
        "reference": {"pitch_deg": 0.0, "yaw_deg": 0.0, "altitude": 5.0,
                      "roll_deg_profile": [[0.0, 0.0], [T0, 0.0], [T0, 5.0]]},
        "initial": {"z": 5.0},
        "controller": {"eso_bandwidth": 150.0, "kp": {"roll": 10.0}, "kd": {"roll": 3.0}},
        "simulation": {"duration": 2.5},
    })
    t = np.linspace(0, 2.5, 251)
    tau = np.maximum(t - T0, 0.0)
    target = math.radians(5.0) * (1 - (1 + WC * tau) * np.exp(-WC * tau))
    req = Requirements.from_dict({"track": [{"signal": "phi", "times": list(t), "values": list(target),
                                             "weight": 1e4}]})
    return s, req


@pytest.mark.parametrize("solver,maxiter", [("slsqp", 40), ("nelder-mead", 80)])
def test_optimiser_recovers_the_gains_of_a_known_closed_loop(solver, maxiter):
    s, req = roll_problem()
    res = tuning.tune(s, req, variables="per_channel", free=["kp_roll", "kd_roll"], solver=solver,
                      maxiter=maxiter, decimate=1)
    kp, kd = res.scenario.controller.kp["roll"], res.scenario.controller.kd["roll"]
    assert kp == pytest.approx(WC**2, rel=0.03)
    assert kd == pytest.approx(2 * WC, rel=0.03)
    assert res.final.objective < 1e-3 * res.start.objective
    # The held variables did not move.
    assert res.scenario.controller.kp["pitch"] == pytest.approx(s.controller.kp["pitch"])


def test_a_tuner_never_hands_an_unstable_observer_to_the_engine(monkeypatch):
    s = paper().updated({"simulation": {"duration": 1.0}})
    req = Requirements.from_dict({"objective": {"disturbance_rmse": 1.0}})
    seen = []
    original = tuning.Problem._simulate

    def checked(self, designs, stab):
        for z in designs:
            p = [self.space.values(z)[k] for k in ("p1", "p2", "p3")]
            seen.append(p)
            assert p[0] * p[1] > p[2] > 0, p  # Routh-Hurwitz
        return original(self, designs, stab)

    monkeypatch.setattr(tuning.Problem, "_simulate", checked)
    # Wide boxes: a random population is mostly non-Hurwitz.
    res = tuning.tune(s, req, solver="de", maxiter=2, popsize=4, free=["p1", "p2", "p3"], seed=3,
                      bounds={"p1": (1, 1000), "p2": (1, 1e5), "p3": (1, 1e8)})
    assert seen, "some stable designs were simulated"
    assert res.designs < 1 + 4 * 3 * 3  # fewer simulated than proposed: the unstable ones were not run
    assert res.final.feasible


def test_de_evaluates_its_population_in_small_batches_with_the_same_search(monkeypatch):
    # Small batches let Ctrl-C (and the page's stop) land between them; the search must not change.
    s = paper().updated({"simulation": {"duration": 1.0}})
    req = Requirements.from_dict({"objective": {"disturbance_rmse": 1.0}})
    sizes = []
    original = tuning.Problem._simulate

    def counted(self, designs, stab):
        sizes.append(len(designs))
        return original(self, designs, stab)

    monkeypatch.setattr(tuning.Problem, "_simulate", counted)
    runs = {}
    for per_thread in (1, 10**9):
        monkeypatch.setattr(tuning, "DE_BATCH_PER_THREAD", per_thread)
        sizes.clear()
        res = tuning.tune(s, req, solver="de", maxiter=2, popsize=4, free=["p1", "p2", "p3", "kp_roll"], seed=2,
                          threads=2)
        runs[per_thread] = (res, list(sizes))
    (small, small_sizes), (whole, whole_sizes) = runs[1], runs[10**9]
    assert max(small_sizes) <= 2 < max(whole_sizes)  # 1 simulation per thread, 2 threads
    assert small.z.tobytes() == whole.z.tobytes() and small.simulations == whole.simulations
    assert [r["objective"] for r in small.history] == [r["objective"] for r in whole.history]


def test_infeasible_requirements_end_with_a_clear_report():
    s = paper().updated({"simulation": {"duration": 4.0}})
    req = Requirements.from_dict({
        "objective": {"disturbance_rmse": 1.0},
        "step": [{"channel": "altitude", "rise_time": 0.3, "rise_pct": 90, "settling_time": 1.0}],
        "bound": [{"signal": "U1_cmd", "upper": [[0, 25.0], [4, 25.0]]}],
    })
    res = tuning.tune(s, req, solver="slsqp", maxiter=4)
    assert not res.final.feasible
    worst = dict(res.worst(k=3))
    assert any("altitude" in name and "rise" in name for name in worst)
    assert all(v > tuning.FEASIBILITY_TOL for v in worst.values())


def test_ctrl_c_keeps_the_best_design_so_far(monkeypatch):
    s = paper().updated({"simulation": {"duration": 1.0}})
    req = Requirements.from_dict({"objective": {"disturbance_rmse": 1.0}})
    calls = {"n": 0}
    original = tuning.Problem.evaluate

    def interrupting(self, Z):
        calls["n"] += 1
        if calls["n"] == 5:  # one Ctrl-C, mid-search
            raise KeyboardInterrupt
        return original(self, Z)

    monkeypatch.setattr(tuning.Problem, "evaluate", interrupting)
    res = tuning.tune(s, req, solver="nelder-mead", maxiter=50, free=["p1", "p2", "p3"])
    assert res.interrupted and calls["n"] > 5
    assert res.final.objective <= res.start.objective


def _short():
    """A 1 s paper run against one objective: each design a few ms, so a search takes well under a second."""
    return (paper().updated({"simulation": {"duration": 1.0}}),
            Requirements.from_dict({"objective": {"disturbance_rmse": 1.0}}))


CB_KW = {"maxiter": 6, "free": ["p1", "p2", "p3", "kp_roll"], "popsize": 4, "seed": 1}


@pytest.mark.parametrize("solver", tuning.SOLVERS)
def test_the_callback_sees_every_iteration_and_the_best_design_so_far(solver):
    s, req = _short()
    seen = []
    res = tuning.tune(s, req, solver=solver, callback=seen.append, **CB_KW)
    assert all(isinstance(p, tuning.TuneProgress) for p in seen)
    its = [p for p in seen if p.event == "iteration"]
    assert [p.iteration for p in its] == list(range(len(res.history))) and len(its) > 3
    assert [p.row for p in its] == res.history
    # Between iterations, each batch of new designs (DE's population in several).
    assert {p.event for p in seen} == {"iteration", "batch"} and all(p.row is None for p in seen
                                                                      if p.event == "batch")
    for key in ("iteration", "simulations", "designs", "wall_time"):
        v = [getattr(p, key) for p in seen]
        assert v == sorted(v), key
    assert seen[0].simulations >= 1 and seen[-1].simulations == res.simulations
    assert seen[-1].designs == res.designs and seen[-1].wall_time <= res.wall_time
    for p in its:  # the best so far, as the history has it
        assert p.objective == p.row["best_objective"] and p.fun == p.objective and p.nit == p.iteration
    space = tuning.DesignSpace.make("paper", free=CB_KW["free"])
    space.bind(s)
    for p in seen:  # the best design's three forms agree
        assert p.x is p.z and p.z.shape == (4,)
        assert p.values == space.values(p.z) and p.controller == space.overlay(p.z)
    # The last one is the design returned, with its numbers.
    last, ev = seen[-1], res.final
    assert last.z.tobytes() == res.z.tobytes()
    assert (last.objective, last.feasible, last.max_constraint) == (ev.objective, ev.feasible, max(ev.constraints))
    assert s.updated({"controller": last.controller}).controller == res.scenario.controller
    assert not res.interrupted


@pytest.mark.parametrize("solver", tuning.SOLVERS)
def test_a_callback_that_never_stops_leaves_the_search_as_it_is(solver):
    s, req = _short()
    plain = tuning.tune(s, req, solver=solver, **CB_KW)

    def meddling(p):  # returns a false value and scribbles on its copies
        p.z[:] = 0.0
        p.values.clear()
        return False

    watched = tuning.tune(s, req, solver=solver, callback=meddling, **CB_KW)
    assert watched.z.tobytes() == plain.z.tobytes()
    assert (watched.simulations, watched.designs, watched.message) == (plain.simulations, plain.designs, plain.message)
    strip = [{k: v for k, v in r.items() if k != "time_s"} for r in plain.history]
    assert [{k: v for k, v in r.items() if k != "time_s"} for r in watched.history] == strip
    assert watched.final.constraints.tobytes() == plain.final.constraints.tobytes()


@pytest.mark.parametrize("how", ["true", "stopiteration"])
@pytest.mark.parametrize("solver", tuning.SOLVERS)
def test_a_callback_stops_the_search_at_once_keeping_the_best_so_far(solver, how):
    s, req = _short()
    full = tuning.tune(s, req, solver=solver, **CB_KW)
    seen, after = [], []

    def stopper(p):
        if seen and seen[-1].iteration >= 2:
            after.append(p)  # called again after it asked to stop
        seen.append(p)
        if p.event == "iteration" and p.iteration == 2:
            if how == "true":
                return True
            raise StopIteration

    res = tuning.tune(s, req, solver=solver, callback=stopper, **CB_KW)
    assert not after
    assert res.interrupted and res.message == "stopped by the callback: best design so far kept"
    assert res.simulations == seen[-1].simulations < full.simulations
    assert len(res.history) == 3
    assert res.z.tobytes() == seen[-1].z.tobytes() and res.final.objective == seen[-1].objective
    assert res.final.objective == seen[-1].row["best_objective"] <= res.start.objective


def test_a_callback_stops_de_within_its_first_population(monkeypatch):
    # The batch events let a stop land between two batches of one generation.
    monkeypatch.setattr(tuning, "DE_BATCH_PER_THREAD", 1)
    s, req = _short()
    seen = []

    def stopper(p):
        seen.append(p)
        return p.event == "batch" and p.simulations >= 5

    res = tuning.tune(s, req, solver="de", threads=1, callback=stopper, **CB_KW)
    assert res.interrupted and [p.event for p in seen].count("iteration") == 1
    assert 5 <= res.simulations <= 6 and res.simulations == seen[-1].simulations
    assert res.z.tobytes() == seen[-1].z.tobytes()


def test_a_callback_may_stop_at_the_start_design():
    # (The page's stop pressed while the kernel compiles: the start design is kept.)
    s, req = _short()
    seen = []
    res = tuning.tune(s, req, solver="slsqp", callback=lambda p: seen.append(p) or True, **CB_KW)
    assert [(p.event, p.iteration) for p in seen] == [("batch", 0)]
    assert res.interrupted and res.simulations == 1 and res.history == []
    assert res.z.tobytes() == seen[0].z.tobytes() and res.final is res.start


def test_a_callback_error_propagates():
    s, req = _short()

    def broken(p):
        if p.iteration == 1:
            raise ZeroDivisionError("the callback's own bug")

    with pytest.raises(ZeroDivisionError, match="the callback's own bug"):
        tuning.tune(s, req, solver="nelder-mead", callback=broken, **CB_KW)


@pytest.mark.parametrize("bad", [1, "print", [print]])
def test_a_callback_that_cannot_be_called_is_refused_by_name(bad):
    s, req = _short()
    with pytest.raises(ParameterError, match=r"^callback = .*must be None or a callable"):
        tuning.tune(s, req, callback=bad)


def test_progress_lines_come_from_the_callback(capsys):
    s, req = _short()
    res = tuning.tune(s, req, solver="nelder-mead", progress=True, **CB_KW)
    printed = capsys.readouterr().err.splitlines()
    assert printed[0].split() == ["iter", "sims", "objective", "max", "constr", "step", "time", "s"]
    assert len(printed) == 1 + len(res.history)
    for line, row in zip(printed[1:], res.history):
        it, sims, obj, mc, step, _ = line.split()
        assert (int(it), int(sims)) == (row["iteration"], row["evaluations"])
        assert float(obj) == pytest.approx(row["objective"], rel=1e-4)
        assert float(mc) == pytest.approx(row["max_constraint"], rel=1e-3)
    # The printer is a callback like any other: the same lines from the same rows.
    import io

    out = io.StringIO()
    pr = tuning.ProgressPrinter(out)
    for row in res.history:
        pr(tuning.TuneProgress("batch", row["iteration"], res.z, {}, {}, 0.0, True, 0.0, 0, 0, 0.0))  # silent
        pr(tuning.TuneProgress("iteration", row["iteration"], res.z, {}, {}, 0.0, True, 0.0, 0, 0, 0.0, row))
    assert out.getvalue().splitlines() == printed


def test_robust_mode_keeps_the_nominal_controller_model():
    """By behaviour. Two robust samples, the nominal plant (2 kg) and one 30 % heavier (2.6 kg);
    the controller must keep the nominal 2 kg in its altitude input gain bhat = G cos cos / m
    on both, and the evaluation must aggregate the samples as documented.

    - The first altitude command is U1_cmd(0) = kp (5 - 0) / bhat(0) = 5 kp m / G(0) (the
      observer starts at rest: xh2 = xh3 = 0). It is each run's largest command, so the U1_cmd
      bound's constraint is 72.40 - 49 = 23.40 N on both samples, where a controller that took
      the heavy sample's mass would command 94.12 N (45.12 N).
    - Each sample's run equals a direct engine run with P = the sample and Pn = the nominal
      vehicle: the altitude IAE (objective) and the margin of z >= 4 m over [2.5, 3] s, whose
      worst sample is the heavy one with the nominal model (-0.543 m; -0.566 m with the sample's
      own mass as model, -0.581 m on the nominal plant).
    - Objective: the mean (or, with aggregate = "max", the largest) over the samples;
      constraints: the largest over the samples.
    """
    from dataclasses import replace

    from qmadrc import engine
    from qmadrc.metrics import channel_metrics

    # Latin-hypercube samples spread over their range, one per stratum.
    spread = Requirements.from_dict({"objective": {"disturbance_rmse": 1.0},
                                     "robust": {"samples": 3, "method": "lhs", "seed": 2,
                                                "ranges": {"vehicle.mass": [1.8, 2.4]}}})
    masses = sorted(d["vehicle"]["mass"] for d in tuning.Problem(paper(), spread, tuning.DesignSpace.make()).samples)
    assert [math.floor((m - 1.8) / 0.2) for m in masses] == [0, 1, 2]

    s = paper().updated({"simulation": {"duration": 3.0}})
    nominal_P = s.compile().P

    def direct(mass, model_mass):
        """(altitude IAE, margin of z >= 4 m over [2.5, 3] s) with the controller's model given."""
        plant = s.updated({"vehicle": {"mass": mass}})
        cp = plant.compile(log_every=5)  # metrics accumulated online, as in the tuner
        cp.Pn = nominal_P if model_mass == 2.0 else s.updated({"vehicle": {"mass": model_mass}}).compile().P
        r = engine.run(cp)
        full = engine.run(replace(cp, log_every=1))  # the tuner reads every sample
        return channel_metrics(r)["altitude"]["iae"], float(np.max(4.0 - full["z"][full.t >= 2.5]))

    runs = {(m, mm): direct(m, mm) for m, mm in ((2.0, 2.0), (2.6, 2.0), (2.6, 2.6))}
    light, heavy, heavy_own_model = runs[(2.0, 2.0)], runs[(2.6, 2.0)], runs[(2.6, 2.6)]
    assert abs(heavy_own_model[0] - heavy[0]) > 0.01 * heavy[0]  # the model's mass matters
    assert heavy[1] > heavy_own_model[1] + 0.012 and heavy[1] > light[1] + 0.012

    v, ge = s.vehicle, s.disturbances.ground_effect
    G0 = 1.0 / (1.0 - ge.rho * (v.rotor_radius / (4.0 * ge.skid_height)) ** 2)  # Eq. 3 on the ground
    first = 5.0 * s.controller.kp["altitude"] * 2.0 / G0
    for agg, objective in (("mean", (light[0] + heavy[0]) / 2), ("max", max(light[0], heavy[0]))):
        req = Requirements.from_dict({
            "objective": {"iae": {"altitude": 1.0}},
            "bound": [{"signal": "U1_cmd", "upper": [[0, 49.0], [1, 49.0]]},
                      {"signal": "z", "lower": [[2.5, 4.0], [3.0, 4.0]]}],
            "robust": {"samples": 2, "method": "corners", "aggregate": agg, "ranges": {"vehicle.mass": [2.0, 2.6]}}})
        prob = tuning.Problem(s, req, tuning.DesignSpace.make("paper"))
        assert prob.samples == [{"vehicle": {"mass": 2.0}}, {"vehicle": {"mass": 2.6}}]
        ev = prob.evaluate(prob.z0)[0]
        assert prob.simulations == 2 and ev.simulated
        assert ev.objective == pytest.approx(objective, rel=1e-12), agg
        assert ev.constraints[-2] == pytest.approx(first - 49.0, rel=1e-9)
        assert ev.constraints[-1] == pytest.approx(max(light[1], heavy[1]), rel=1e-12)


def test_bad_tuning_arguments():
    with pytest.raises(ParameterError, match="solver"):
        tuning.tune(paper(), Requirements.load("paper"), solver="bfgs")
    with pytest.raises(ParameterError, match="free"):
        tuning.DesignSpace.make("paper", free=["kp_thrust"])
    with pytest.raises(ParameterError, match="bounds"):
        tuning.DesignSpace.make("paper", bounds={"kp": (5, 1)})


@pytest.mark.slow
def test_cli_tune_writes_a_scenario_simulate_accepts(tmp_path, capsys):
    """Table 2 already meets this envelope (every margin <= -0.05), so the search can only keep
    or improve a feasible design: exit 0, a lower objective. Adding z >= 0.5 m over [0, 0.5] s,
    which the vehicle starting on the ground violates by exactly 0.5 m whatever the gains, makes
    it infeasible: exit 4, with the violation reported (in metres, SDO's units)."""
    from qmadrc.scenario import Scenario

    def tune_cli(name, extra_bounds=""):
        req = tmp_path / f"{name}.toml"
        req.write_text("[objective]\ndisturbance_rmse = 1.0\n\n[[step]]\nchannel = 'altitude'\n"
                       "rise_time = 3.0\nsettling_time = 3.5\nsettling_pct = 10\novershoot_pct = 20\n\n"
                       "[[bound]]\nsignal = 'U1_cmd'\nupper = [[0, 100.0], [4, 100.0]]\n" + extra_bounds)
        sc = tmp_path / "s.toml"
        sc.write_text("[simulation]\nduration = 4.0\n")
        out = tmp_path / name
        code = main(["tune", str(sc), "--requirements", str(req), "--out", str(out), "--maxiter", "2", "--quiet"])
        return code, req, out

    def check_output(req, out):
        """The files are there, and tuned.toml re-evaluates to the report's final numbers."""
        for name in ("tuned.toml", "log.csv", "report.json", "figures/requirements.png", "figures/convergence.png"):
            assert (out / name).is_file(), name
        rep = json.loads((out / "report.json").read_text())
        tuned = Scenario.load(out / "tuned.toml")
        ev, names, fails = tuning.evaluate_design(tuned, Requirements.load(req))
        assert not fails
        assert ev.objective == pytest.approx(rep["final"]["objective"], rel=1e-9)
        assert ev.feasible == rep["final"]["feasible"]
        assert [m["requirement"] for m in rep["margins"]] == names
        assert [m["final"] for m in rep["margins"]] == pytest.approx(list(ev.constraints), rel=1e-9, abs=1e-12)
        assert rep["final"]["max_constraint"] == pytest.approx(float(max(ev.constraints)), rel=1e-9, abs=1e-12)
        return rep, tuned

    code, req, out = tune_cli("feasible")
    assert code == 0
    rep, tuned = check_output(req, out)
    assert rep["start"]["feasible"] and rep["final"]["feasible"] and rep["simulations"] > 0
    assert rep["final"]["objective"] < 0.9 * rep["start"]["objective"]
    assert tuned.controller != paper().controller  # the gains moved
    assert main(["simulate", str(out / "tuned.toml"), "--out", str(tmp_path / "sim"), "--no-figures"]) == 0

    code, req, out = tune_cli("infeasible", "\n[[bound]]\nsignal = 'z'\nlower = [[0, 0.5], [0.5, 0.5]]\n")
    assert code == 4
    rep, _ = check_output(req, out)
    assert not rep["final"]["feasible"]
    assert rep["final"]["max_constraint"] == pytest.approx(0.5, rel=1e-12)
    printed = capsys.readouterr().out
    assert "INFEASIBLE" in printed and "z lower bound [0, 0.5] s" in printed
    assert main(["tune", "--requirements", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "x")]) == 2


@pytest.mark.parametrize("preset", ["paper", "strict"])
def test_designs_are_compiled_as_their_scenarios_would_be(preset):
    """The tuner builds a design's controller arrays once and combines them with each robust
    sample's compiled plant: every member must equal compiling that (design, sample) scenario,
    bit for bit."""
    req = Requirements.load(preset)
    prob = tuning.Problem(paper().updated({"controller": tuning.GENERIC_START}), req, tuning.DesignSpace.make())
    rng = np.random.default_rng(5)
    Z = [prob.z0] + [prob.z0 + rng.normal(0.0, 0.05, len(prob.z0)) for _ in range(3)]
    got = prob._problems(Z)
    assert prob._tpl  # the per-sample templates are the path under test
    want = []
    for z in Z:
        sc = prob.scenario(z)
        want += [(sc.updated(d) if d else sc).compile() for d in prob.samples]
    assert len(got) == len(want) == len(Z) * len(prob.samples)
    assert all(_same_problem(a, b) for a, b in zip(got, want))


def _same_problem(a, b) -> bool:
    """Two compiled problems are the same, block for block and bit for bit."""
    def flat(cp):
        out = []
        for f in fields(cp):
            v = getattr(cp, f.name)
            out += [(f.name + "." + k, x) for k, x in v._asdict().items()] if hasattr(v, "_asdict") else [(f.name, v)]
        return out

    for (n, x), (_, y) in zip(flat(a), flat(b)):
        if isinstance(x, np.ndarray):
            if x.shape != y.shape or x.dtype != y.dtype or x.tobytes() != y.tobytes():
                return False
        elif x != y:
            return False
    return True


def test_a_sample_that_changes_the_sensors_is_compiled_pair_by_pair():
    req = Requirements.from_dict({"objective": {"disturbance_rmse": 1.0},
                                  "robust": {"samples": 2, "method": "corners",
                                             "ranges": {"sensors.noise_phi": [0.0, 0.01]}}})
    prob = tuning.Problem(paper().updated({"simulation": {"duration": 1.0}}), req, tuning.DesignSpace.make())
    got = prob._problems([prob.z0])
    assert prob._tpl is False
    sc = prob.scenario(prob.z0)
    assert all(_same_problem(a, sc.updated(d).compile()) for a, d in zip(got, prob.samples))


def test_forward_and_central_differences_both_solve_the_known_closed_loop():
    s, req = roll_problem()
    for fd in tuning.FD_SCHEMES:
        res = tuning.tune(s, req, variables="per_channel", free=["kp_roll", "kd_roll"], maxiter=40, decimate=1, fd=fd)
        assert res.scenario.controller.kp["roll"] == pytest.approx(WC**2, rel=0.03), fd
        assert res.scenario.controller.kd["roll"] == pytest.approx(2 * WC, rel=0.03), fd
    with pytest.raises(ParameterError, match="fd"):
        tuning.tune(s, req, fd="backward")


def test_sdo_finite_difference_step():
    """MathWorks' "Gradient Computations": dx = eps^(1/3) max(|x|, |x_typical| / 10), the two
    points clipped to the bounds, dF/dx = (F_L - F_R) / (d_L - d_R). Here in log10 units."""
    e3 = np.finfo(float).eps ** (1 / 3)  # 6.055e-6
    lo, hi = np.log10([1.0, 1.0, 1.0]), np.log10([1e3, 1e3, 100.0 * (1 + 1e-6)])
    x = np.array([100.0, 1.0, 100.0])
    typical = np.array([100.0, 100.0, 100.0])
    up, dn = tuning._perturbations(np.log10(x), lo, hi, "sdo", "central", typical)
    # x = 100: +-6.055e-4; x = 1 with a typical 100: the step is eps^(1/3) x 10 (and 1 - dx is
    # below the lower bound 1, so the down point is the bound); x = 100 just under its upper
    # bound 100.0001: the up point is the bound.
    assert 10 ** up == pytest.approx([100 + 100 * e3, 1 + 10 * e3, 100.0 * (1 + 1e-6)], rel=1e-12)
    assert 10 ** dn == pytest.approx([100 - 100 * e3, 1.0, 100 - 100 * e3], rel=1e-12)
    # The log10 step of the present option, and forward differences (backward at the upper bound).
    z = np.log10(x)
    up, dn = tuning._perturbations(z, lo, hi, 1e-3, "forward", typical)
    assert up[0] == pytest.approx(z[0] + 1e-3) and dn[0] == z[0]
    assert up[2] == z[2] and dn[2] == pytest.approx(z[2] - 1e-3)
    with pytest.raises(ParameterError, match="fd_step"):
        tuning.tune(paper(), Requirements.load("paper"), fd_step=0.0)


def test_a_line_search_point_is_one_simulation(monkeypatch):
    """SLSQP asks for values at line-search points and for gradients only where it accepts one:
    every batch is either one design (a line-search point) or the 2d perturbations of an
    iterate (its centre is cached), never a whole 2d + 1 stencil per point."""
    s, req = roll_problem()
    sizes = []
    original = tuning.Problem._simulate

    def counted(self, designs, stab):
        sizes.append(len(designs))
        return original(self, designs, stab)

    monkeypatch.setattr(tuning.Problem, "_simulate", counted)
    res = tuning.tune(s, req, variables="per_channel", free=["kp_roll", "kd_roll"], maxiter=8)
    assert set(sizes) <= {1, 4} and 1 in sizes and 4 in sizes
    assert res.simulations == sum(sizes)


def test_the_tuner_checks_every_control_sample():
    """The tuner's constraints (read inside its batch kernel) equal the same requirements on a
    plain batch run's full 1 kHz log, and, for the bounds, the hand formulas max(U1_cmd) - 45 N
    and 2 N - min(U1_cmd) on that log."""
    from qmadrc.batch import simulate_batch

    s = paper().updated({"controller": tuning.GENERIC_START, "simulation": {"duration": 4.0}})
    req = Requirements.from_dict({"objective": {"disturbance_rmse": 1.0},
                                  "step": [{"channel": "altitude", "rise_time": 2.0, "settling_time": 2.5,
                                            "settling_pct": 5}],
                                  "bound": [{"signal": "U1_cmd", "upper": [[0, 45.0], [4, 45.0]],
                                             "lower": [[0, 2.0], [4, 2.0]]}],
                                  "monotonic": [{"signal": "z", "end": 1.0}]})
    prob = tuning.Problem(s, req, tuning.DesignSpace.make())
    assert prob.decimate == 1
    ev = prob.evaluate(prob.z0)[0]
    out = simulate_batch([s], log="full")
    r = out.result(0)
    segs = req.segments(s)
    names = req.signals_needed(segs)
    obj, c = req.evaluate(segs, r.t, {n: r[n][None] for n in names}, out.metrics[:1])
    assert ev.constraints[prob.n_stab:] == pytest.approx(c[0], rel=1e-12, abs=1e-12)
    u = r["U1_cmd"]
    assert ev.constraints[prob.n_stab + 5] == pytest.approx(u.max() - 45.0, rel=1e-12)
    assert ev.constraints[prob.n_stab + 6] == pytest.approx(2.0 - u.min(), rel=1e-12)
    assert ev.objective == pytest.approx(float(obj[0]), rel=1e-12)


@pytest.mark.slow
def test_a_plain_batch_takes_the_plain_loop_and_gets_the_general_loops_numbers(monkeypatch):
    """Members without an arm, wind additions, faults, rigid body or mission run in the tuner
    kernel compiled on the plain loop (engine.Features); it gives the kernel with everything's
    objectives and constraints bit for bit. A batch with one member that needs more takes the
    general kernel."""
    s = paper().updated({"controller": tuning.GENERIC_START, "simulation": {"duration": 4.0}})
    req = Requirements.from_dict({"objective": {"disturbance_rmse": 1.0, "iae": {"altitude": 1.0}},
                                  "bound": [{"signal": "U1_cmd", "upper": [[0, 45.0], [4, 45.0]]},
                                            {"signal": "phi", "upper": [[1, 0.2], [4, 0.2]], "abs": True}]})
    used = []

    def spy(name):
        kernel = getattr(tuning, name)
        monkeypatch.setattr(tuning, name, lambda *a: (used.append(name), kernel(*a))[1])

    spy("_tune_kernel")
    spy("_tune_kernel_plain")
    rng = np.random.default_rng(3)
    prob = tuning.Problem(s, req, tuning.DesignSpace.make())
    Z = [prob.z0 + rng.normal(0.0, 0.05, len(prob.z0)) for _ in range(3)]
    plain = prob.evaluate(Z)
    assert used == ["_tune_kernel_plain"]
    monkeypatch.setattr(tuning, "_tune_kernel_plain", tuning._tune_kernel)  # the general kernel for all
    general = tuning.Problem(s, req, tuning.DesignSpace.make()).evaluate(Z)
    assert used[-1] == "_tune_kernel"
    for a, b in zip(plain, general):
        assert a.objective == b.objective and np.array_equal(a.constraints, b.constraints)
    assert len({e.objective for e in plain}) == 3  # three different designs, not one
    used.clear()
    tuning.Problem(s.updated({"plant": {"model": "rigid_body"}}), req, tuning.DesignSpace.make()).evaluate(Z[:1])
    assert used == ["_tune_kernel"]


@pytest.mark.slow
@pytest.mark.parametrize("extra, name", [({}, "_tune_kernel_plain"), ({"plant": {"model": "rigid_body"}}, "_tune_kernel")],
                         ids=["plain", "with-everything"])
def test_the_tuners_loop_is_the_one_a_run_with_online_metrics_calls(extra, name, monkeypatch):
    """qmadrc tune draws its figures from runs with online metrics, so that they call the loop
    its batches compiled (a literal True for want_metrics would make a second compile of the
    loop on a cold cache, about 2 s plain or with everything); their log is the one a
    run without online metrics writes, bit for bit."""
    import numba

    from qmadrc import engine

    # Compiled here rather than loaded from the cache, so that typing its call gives the loop
    # the overload the tuner's batches use.
    monkeypatch.setattr(tuning, name, numba.njit(parallel=True)(getattr(tuning, name).py_func))
    s = paper().updated({"controller": tuning.GENERIC_START, "simulation": {"duration": 0.5}, **extra})
    prob = tuning.Problem(s, Requirements.from_dict({"objective": {"iae": {"altitude": 1.0}}}),
                          tuning.DesignSpace.make())
    prob.evaluate([prob.z0 + 0.01])
    cp = s.compile()
    loop = engine.kernel(engine.features_for(cp.P, cp.C, True))
    tuned = set(loop.signatures)
    assert tuned
    with_metrics = engine.run(cp, s, online_metrics=True)
    assert set(loop.signatures) == tuned  # no overload of its own: the run called the tuner's
    assert with_metrics.online_metrics is not None
    without = engine.run(cp, s)
    assert np.array_equal(without.data.view(np.uint64), with_metrics.data.view(np.uint64))


@pytest.mark.slow
def test_paper_set_from_the_generic_start_reaches_a_feasible_design():
    """The search itself, on the shipped paper set in SDO's semantics, from the generic start:
    feasible, and better than Table 2's design (11.24) by far."""
    res = tuning.tune(paper(), Requirements.load("paper"), start=tuning.GENERIC_START)
    assert res.final.feasible
    assert res.final.objective < 1.6
