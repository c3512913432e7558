"""qmadrc speed benchmark: prints a table and writes benchmarks/latest.json.

    python benchmarks/run.py            # full (about ten minutes on 2 cores)
    python benchmarks/run.py --quick    # a few minutes
    python benchmarks/run.py --waits    # only what a user waits for (commands, tuning)
    python benchmarks/run.py --waits --fresh-venv   # the same in a new venv with only `pip install .`
    python benchmarks/run.py --speedups --fresh-venv   # QMADRC_SPEEDUPS=1 / 0 / the release, side by side

Everything is measured in this one run on this machine, baselines included:
- compile time in a fresh process with an empty numba cache, and again with the cache warm;
- one paper run (10 s at 1 kHz) with full logging and with metrics only;
- batch throughput for N members on 1 and 2 cores, and its growth with N and duration;
- the same paper scenario by scipy solve_ivp on a plain-Python closed-loop RHS
  (benchmarks/reference_python.py), the speed ratio and the state agreement;
- what a user waits for (issue 16): the first ``qmadrc simulate --out DIR`` and ``qmadrc tune``
  on an empty cache, warm ``qmadrc simulate --out DIR`` with and without the figures, ``qmadrc tune`` on the paper set and on the strict robust set from the generic
  start, each against the same commands of a baseline commit (``--baseline``, default
  BASELINE below: the release before the tuning and figure speed-ups), extracted with
  ``git archive`` into a temporary directory and run here, in this run; and the paper figures
  drawn in one process and in two;
- campaigns (issue 12): 10,000 members x 10 s metrics only, locally and on a two-process Dask
  LocalCluster, and the peak memory at 1,000 and at 10,000 members (``--campaigns`` for only these);
- the browser page's latencies (issue 14, benchmarks/web_latency.py; ``--web`` for only these): a slider
  step in headless Chromium until the next painted frame, against a bare run of the same design;
- the exported C controller's step (issue 29, ``qmadrc export-c``; ``--c-step`` for only these): ns per
  step of the paper's four channels and the mixer, timed in C with clock_gettime, double and float.

Each report records the environment it ran in (``environment``). ``--fresh-venv`` runs in a new
virtual environment holding only what ``pip install .`` brings (the README's quick start; the extras
too for rows that need them): what a newcomer waits. A fuller environment is slower to start: numba
imports cffi when it is installed, and numpy.f2py (which scipy's import pulls in) imports
charset_normalizer; both are on the way of every warm command.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import web_latency as web  # noqa: E402  (the browser page's latencies)

COLD = """
import time; t0 = time.perf_counter()
from qmadrc.scenario import paper; from qmadrc import engine
s = paper(); cp = s.compile(); t1 = time.perf_counter()
engine.run(cp, s); t2 = time.perf_counter()
from qmadrc.batch import simulate_batch; simulate_batch([s.updated({"simulation": {"duration": 0.01}})])
t3 = time.perf_counter()
print(t1 - t0, t2 - t1, t3 - t2)
"""


BASELINE = "5d1c3fe"  # before: eager finite-difference stencils, every (design, sample) compiled, serial figures
REPO = HERE.parent

WARM = """
from qmadrc.scenario import paper; from qmadrc import engine; from qmadrc.batch import simulate_batch
s = paper(); engine.run(s.compile(), s); simulate_batch([s.updated({"simulation": {"duration": 0.01}})])
"""


def best_of(fn, repeat):
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def _bytecode(src: Path) -> None:
    """Byte-compile the package in ``src``, as ``pip install`` does: otherwise, where
    PYTHONDONTWRITEBYTECODE is set, every timed command would compile its modules from source
    (about 50 ms of each warm command), which an installed package never does."""
    subprocess.run([sys.executable, "-m", "compileall", "-q", str(src)], check=True, capture_output=True)


def compile_times():
    """First-call times in fresh processes: empty cache, then the cache that run left."""
    out = {}
    import qmadrc

    _bytecode(Path(qmadrc.__file__).parent)
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("cold", "warm"):
            r = subprocess.run([sys.executable, "-c", COLD], env=env, capture_output=True, text=True, check=True)
            imp, run, batch = map(float, r.stdout.split())
            out[label] = {"import_s": imp, "first_run_s": run, "first_batch_s": batch}
    return out


def kernel_costs(n=1_000_000, repeat=5):
    """ns per right-hand-side evaluation and per RK4 step, each in a compiled loop of n calls."""
    from numba import njit

    from qmadrc.plant import pack, rhs, rk4_step

    P = pack()

    @njit
    def loop_rhs(n, x, u, P):
        dx = np.empty(12)
        acc = np.empty(6)
        s = 0.0
        for k in range(n):
            x[0] = 1e-9 * k  # a new state each call, so nothing is hoisted out of the loop
            rhs(k * 1e-3, x, u, P, dx, acc)
            s += dx[1]
        return s

    @njit
    def loop_rk4(n, x, u, P):
        K = np.empty(12)
        for k in range(n):
            rk4_step(k * 1e-3, x, u, P, 1e-3, K)
        return x[0]

    x = np.zeros(12)
    x[6] = 1.0
    u = np.array([19.0, 0.01, 0.01, 0.001, 5.0])
    out = {}
    for name, f in (("rhs_ns", loop_rhs), ("rk4_step_ns", loop_rk4)):
        f(10, x.copy(), u, P)
        out[name] = best_of(lambda: f(n, x.copy(), u, P), repeat) / n * 1e9
    return out


def chain_scenario(n: int) -> dict:
    """The paper run's changes for an n-link arm on the rigid plant (issue 28's speed case): a
    1.6 kg frame, light links (revolute, revolute, prismatic, revolute) that move in turn between
    2 and 8 s of the 10 s run (minimum jerk), a 0.3 kg payload grasped at 1 s."""
    def link(joint, axis, origin, mass, length, profile):
        return {"joint": joint, "axis": axis, "origin": origin, "mass": mass, "com": [0.0, 0.0, -length / 2],
                "inertia": [mass * length**2 / 12, mass * length**2 / 12, 1e-5], "tip": [0.0, 0.0, -length],
                "profile": profile}

    links = [link("revolute", [1.0, 0.0, 0.0], [0.0, 0.0, -0.05], 0.15, 0.2, [[0.0, 0.0], [2.0, 0.0], [5.0, 60.0]]),
             link("revolute", [0.0, 1.0, 0.0], [0.0, 0.0, -0.2], 0.1, 0.2, [[0.0, 0.0], [3.0, 0.0], [6.0, -45.0]]),
             link("prismatic", [0.0, 0.0, -1.0], [0.0, 0.0, -0.2], 0.05, 0.1, [[0.0, 0.0], [4.0, 0.0], [7.0, 0.1]]),
             link("revolute", [0.0, 0.6, 0.8], [0.0, 0.0, -0.1], 0.05, 0.1, [[0.0, 0.0], [5.0, 0.0], [8.0, 30.0]])][:n]
    for lk in links[:-1]:
        lk["tip"] = [0.0, 0.0, 0.0]
    return {"plant": {"model": "rigid_body"}, "vehicle": {"mass": 1.6, "z_G": 0.0, "Ixx": 0.03, "Iyy": 0.03, "Izz": 0.05},
            "arm": {"link": links, "shape": "minimum_jerk"}, "payload": [{"mass": 0.3, "grasp_time": 1.0}]}


def single_run(repeat):
    from qmadrc import engine
    from qmadrc.scenario import paper

    s = paper()
    cp = s.compile()
    engine.run(cp, s)
    full = best_of(lambda: engine.run(cp, s), repeat)
    cp0 = s.compile(log_every=0)
    engine.run(cp0, s)
    metrics_only = best_of(lambda: engine.run(cp0, s), repeat)
    out = {"steps": cp.n_steps, "full_log_s": full, "metrics_only_s": metrics_only}
    for kind in ("pd", "pid"):
        sk = s.updated({"controller": {"kind": kind}})
        ck = sk.compile()
        engine.run(ck, sk)
        out[f"{kind}_full_log_s"] = best_of(lambda: engine.run(ck, sk), repeat)
    # Issue 15: a moving arm (minimum jerk, reaction and rate-of-inertia terms on) with a payload
    # grasped and released, so arm_update runs at every RK4 stage; issue 10: a mission (the
    # position loop and three more reference rows): mission_square, 40 s at 1 kHz.
    from qmadrc.scenario import PRESETS, mission_square

    cases = {
        "arm": s.updated({"arm": {"extension": [[0.0, 0.4], [3.0, 0.6], [5.0, 0.6], [6.0, 0.3]],
                                  "shape": "minimum_jerk", "reaction": True, "inertia_rate": True},
                          "payload": [{"mass": 0.3, "grasp_time": 4.0, "release_time": 7.0}]}),
        "mission": mission_square().updated({"simulation": {"duration": 40.0}}),
        # Issue 11: the rigid-body plant (qmadrc.rigid) on the paper run.
        "rigid": s.updated({"plant": {"model": "rigid_body"}}),
        # Issue 28: the arm as a multibody on the rigid plant, 2 and 4 links, a payload grasped.
        "chain2": s.updated(chain_scenario(2)),
        "chain4": s.updated(chain_scenario(4)),
        # Issue 29: realistic sensors (an MPU-6000-class gyro, the complementary attitude filter);
        # "sensing" is the same kernel with a sensor model that costs nothing (a 1e-9 bias), so
        # the two rows' difference is the inertial unit's own cost.
        "sensors": s.updated({"sensors": {"gyro_noise_density": 8.7e-5, "gyro_bias_walk": 1e-5,
                                          "attitude": "complementary", "accel_noise_density": 3.9e-3}}),
        "sensing": s.updated({"sensors": {"bias": {"dphi": 1e-9}}}),
        # Rotor dynamics (a 30 ms motor lag, a period of delay) with those sensors: issue 29's bar
        # (0.45 us on the developers' machine, 1.55 x its 0.29 us paper step). On paper-corrected:
        # Table 2 on the printed vehicle diverges with a 30 ms lag (docs/model.md section 7b).
        "vehicle": PRESETS["paper-corrected"]().updated({
            "sensors": {"gyro_noise_density": 8.7e-5, "gyro_bias_walk": 1e-5, "attitude": "complementary",
                        "accel_noise_density": 3.9e-3},
            "actuators": {"motor_time_constant": 0.03, "delay_periods": 1}}),
        "rotors": PRESETS["paper-corrected"]().updated({"actuators": {"motor_time_constant": 0.03}}),
        "corrected": PRESETS["paper-corrected"](),  # the two rows above against it
    }
    for name, sk in cases.items():
        ck = sk.compile()
        engine.run(ck, sk)
        out[f"{name}_full_log_s"] = best_of(lambda: engine.run(ck, sk), repeat)
        out[f"{name}_steps"] = ck.n_steps
    return out


def batch_throughput(ns, cores, duration):
    from qmadrc.batch import Stacked, simulate_batch, sweep
    from qmadrc.scenario import paper

    base = paper().updated({"simulation": {"duration": duration}, "sensors": {"noise_phi": 1e-4, "noise_z": 1e-3}})
    rows = []
    simulate_batch(sweep(base, {"sensors.seed": [1, 2]}))
    for n in ns:
        rng = np.random.default_rng(n)
        t = time.perf_counter()
        members = sweep(base, {"vehicle.mass": rng.uniform(1.7, 2.3, n), "sensors.seed": np.arange(n)})
        st = Stacked.of([m.compile() for m in members])
        setup = time.perf_counter() - t
        for c in cores:
            # Best of a few: this machine is a VM whose neighbours steal time now and then.
            out = min((simulate_batch(st, log="metrics", threads=c) for _ in range(1 if n >= 10000 else 3)),
                      key=lambda o: o.wall_time)
            rows.append({"n": n, "cores": c, "duration_s": duration, "steps": out.steps, "wall_s": out.wall_time,
                         "steps_per_s": out.steps / out.wall_time, "setup_s": setup, "failed": int((~out.ok).sum())})
            print(f"  batch N={n:>6} cores={c}: {rows[-1]['steps_per_s'] / 1e6:6.2f} M steps/s "
                  f"({out.wall_time:.3f} s, setup {setup:.2f} s)", flush=True)
    return rows


def duration_growth(durations, n, cores):
    from qmadrc.batch import Stacked, simulate_batch, sweep
    from qmadrc.scenario import paper

    rows = []
    for d in durations:
        base = paper().updated({"simulation": {"duration": d}})
        st = Stacked.of([m.compile() for m in sweep(base, {"sensors.seed": np.arange(n)})])
        out = min((simulate_batch(st, log="metrics", threads=cores) for _ in range(3)), key=lambda o: o.wall_time)
        rows.append({"duration_s": d, "n": n, "cores": cores, "wall_s": out.wall_time,
                     "steps_per_s": out.steps / out.wall_time})
    return rows


def reference_comparison(duration, rtols):
    from reference_python import simulate

    from qmadrc import engine
    from qmadrc.scenario import paper

    s = paper().updated({"simulation": {"duration": duration}})
    t_eval = np.arange(0, duration - 1e-9, 1e-3)
    cp = s.compile()
    engine.run(cp, s)
    t_engine = best_of(lambda: engine.run(cp, s), 5)
    X = {}
    for rate in (1000, 10000):
        si = s.updated({"controller": {"rate_hz": rate}})
        X[rate] = engine.run(si.compile(log_every=rate // 1000), si).data[:, 1:13]
    rows = []
    for rtol in rtols:
        t = time.perf_counter()
        sol = simulate(s, duration, rtol=rtol, atol=rtol * 1e-2, t_eval=t_eval)
        wall = time.perf_counter() - t
        n = min(len(t_eval), X[1000].shape[0])
        ref = sol.y[:12, :n].T
        rows.append({"rtol": rtol, "wall_s": wall, "nfev": int(sol.nfev), "ratio": wall / t_engine,
                     "max_state_error_1khz": float(np.max(np.abs(X[1000][:n] - ref))),
                     "max_state_error_10khz": float(np.max(np.abs(X[10000][:n] - ref))),
                     "max_angle_error_1khz_rad": float(np.max(np.abs(X[1000][:n, [0, 2, 4]] - ref[:, [0, 2, 4]]))),
                     "max_altitude_error_1khz_m": float(np.max(np.abs(X[1000][:n, 6] - ref[:, 6])))})
        print(f"  solve_ivp rtol={rtol:g}: {wall:.3f} s, {sol.nfev} RHS calls, ratio {wall / t_engine:.0f}x", flush=True)
    return {"duration_s": duration, "engine_s": t_engine, "runs": rows}


IN_VENV = "QMADRC_BENCH_FRESH_VENV"  # set in the run that --fresh-venv starts


def environment() -> dict:
    """The Python environment the rows were measured in."""
    from importlib import metadata, util

    return {"python": sys.executable, "venv": sys.prefix != sys.base_prefix,
            "fresh_venv": bool(os.environ.get(IN_VENV)),
            "distributions": len({d.metadata["Name"].lower() for d in metadata.distributions()}),
            "optional_imports_found": [m for m in ("cffi", "charset_normalizer") if util.find_spec(m)]}


def _in_fresh_venv(argv: list, extras: str) -> int:
    """Run this script with ``argv`` in a new virtual environment with ``pip install .[extras]``."""
    with tempfile.TemporaryDirectory(prefix="qmadrc-bench-venv-") as d:
        py = Path(d) / "bin" / "python"
        print(f"a fresh virtual environment in {d}: pip install .{extras} ...", flush=True)
        subprocess.run([sys.executable, "-m", "venv", d], check=True)
        pkgs = [f"{REPO}{extras}"] + (["selenium>=4.51"] if "web" in extras else [])
        subprocess.run([str(py), "-m", "pip", "install", "--quiet", *pkgs], check=True)
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
        env[IN_VENV] = "1"
        return subprocess.run([str(py), str(Path(__file__).resolve()), *argv], env=env).returncode


def _command(src: Path, args: list, out: Path, cold: bool = False) -> float:
    """Wall time of ``python -m qmadrc ARGS --out OUT --force`` run on the package in ``src``
    (``cold``: with an empty numba cache of its own)."""
    env = dict(os.environ, PYTHONPATH=str(src))
    if cold:
        env["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(dir=out.parent)
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "qmadrc", *args, "--out", str(out), "--force"], env=env, check=False,
                   capture_output=True, text=True)
    return time.perf_counter() - t


def _tune(src: Path, requirements: str, out: Path) -> dict:
    wall = _command(src, ["tune", "--requirements", requirements, "--start", "generic", "--quiet"], out)
    rep = json.loads((out / "report.json").read_text())
    return {"command_s": wall, "tune_s": rep["wall_time_s"], "simulations": rep["simulations"],
            "objective": rep["final"]["objective"], "max_constraint": rep["final"]["max_constraint"],
            "feasible": rep["final"]["feasible"], "message": rep["message"]}


def _figures_in_process(repeat: int) -> dict:
    from qmadrc import engine, plots
    from qmadrc.scenario import fig5, paper

    s, b = paper(), fig5()
    res, bounce = engine.run(s.compile(), s), engine.run(b.compile(), b)
    out = {}
    with tempfile.TemporaryDirectory() as d:
        for w in (1, 2):
            out[f"workers_{w}_s"] = best_of(lambda: plots.paper_figures(res, bounce, Path(d) / str(w), workers=w),
                                            repeat)
    return out


def requirement_costs(repeat: int = 5, runs: int = 20) -> dict:
    """CPU time per tuner run (one thread) on the paper set: requirements read on every 1 kHz
    sample (the default, issue 17), on every 5th (the tuner before it) and on none (a log row
    every 1000 periods, no constraints): what checking every sample costs. Best of ``repeat``,
    the three alternating."""
    from qmadrc import tuning
    from qmadrc.requirements import Requirements
    from qmadrc.scenario import paper

    req = Requirements.load("paper")
    rng = np.random.default_rng(0)
    probs = {}
    for label, dec in (("every_sample", 1), ("every_5th", 5), ("none", 1000)):
        p = tuning.Problem(paper().updated({"controller": tuning.GENERIC_START}), req, tuning.DesignSpace.make(),
                           decimate=dec, threads=1)
        if label == "none":
            p._cols, p._tab, p.segments, p.tols = p._cols[:0], p._tab[:0], [], p.tols[:p.n_stab]
        p.evaluate([p.z0])  # compile or load the kernel
        probs[label] = p
    best = {k: math.inf for k in probs}
    for _ in range(repeat):
        for k, p in probs.items():
            Z = [p.z0 + rng.normal(0.0, 0.01, len(p.z0)) for _ in range(runs)]
            t = time.process_time()
            p.evaluate(Z)
            best[k] = min(best[k], (time.process_time() - t) / runs * 1e3)
    return {f"{k}_ms": v for k, v in best.items()}


FLOOR = """
from numba import njit


@njit(cache=True, error_model="numpy")
def f(a):
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i]
    return s
"""


def user_waits(baseline: str = BASELINE, repeat: int = 3, strict: bool = True) -> dict:
    """Warm CLI commands and tuning runs, this tree against ``baseline``, measured in this run.

    Short commands: best of ``repeat``, the two trees alternating. Strict robust tuning (over a
    minute on the baseline): once each. The baseline's numba cache is built first (not timed).
    """
    rows = {"baseline": baseline}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        base = tmp / "baseline"
        base.mkdir()
        arc = subprocess.run(["git", "-C", str(REPO), "archive", baseline, "src"], capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", str(base)], input=arc.stdout, check=True)
        trees = {"now": REPO / "src", "baseline": base / "src"}
        for src in trees.values():  # compile (a cold baseline cache) or load: not timed
            _bytecode(src)
            subprocess.run([sys.executable, "-c", WARM], env=dict(os.environ, PYTHONPATH=str(src)), check=True)
        for label, args in (("simulate_figures", ["simulate"]), ("simulate_no_figures", ["simulate", "--no-figures"])):
            best = {k: math.inf for k in trees}
            for _ in range(repeat):
                for k, src in trees.items():
                    best[k] = min(best[k], _command(src, args, tmp / f"{label}-{k}"))
            rows[label] = {"now_s": best["now"], "baseline_s": best["baseline"], "ratio": best["baseline"] / best["now"]}
            print(f"  {label}: {best['now']:.2f} s, baseline {best['baseline']:.2f} s", flush=True)
        # The floor under a warm command: a fresh Python that imports numba and calls one cached
        # njit function (numba's start and its first cache load, which loads its registries).
        (tmp / "floor").mkdir()
        (tmp / "floor" / "nbfloor.py").write_text(FLOOR)
        env = dict(os.environ, PYTHONPATH=str(tmp / "floor"))
        call = [sys.executable, "-c", "import numpy as np, nbfloor; nbfloor.f(np.ones(3))"]
        subprocess.run(call, env=env, check=True)
        best = math.inf
        for _ in range(2 * repeat):
            t = time.perf_counter()
            subprocess.run(call, env=env, check=True)
            best = min(best, time.perf_counter() - t)
        rows["numba_floor_s"] = best
        print(f"  numba floor: {best:.2f} s", flush=True)
        # The first simulate and the first tune after an install: an empty cache in a fresh
        # process (the tune once each: the baseline's takes about half a minute).
        for label, args, n in (("cold_simulate_figures", ["simulate"], repeat),
                               ("cold_simulate_no_figures", ["simulate", "--no-figures"], repeat),
                               ("cold_tune_paper", ["tune", "--requirements", "paper", "--start", "generic",
                                                    "--quiet"], 1)):
            best = {k: math.inf for k in trees}
            for _ in range(n):
                for k, src in trees.items():
                    best[k] = min(best[k], _command(src, args, tmp / f"{label}-{k}", cold=True))
            rows[label] = {"now_s": best["now"], "baseline_s": best["baseline"], "ratio": best["baseline"] / best["now"]}
            print(f"  {label}: {best['now']:.2f} s, baseline {best['baseline']:.2f} s", flush=True)
        sets = [("paper", repeat)] + ([("strict", 1)] if strict else [])
        for req, n in sets:
            runs = {k: [] for k in trees}
            for _ in range(n):
                for k, src in trees.items():
                    runs[k].append(_tune(src, req, tmp / f"tune-{req}-{k}"))
            now, was = (min(runs[k], key=lambda r: r["tune_s"]) for k in ("now", "baseline"))
            rows[f"tune_{req}"] = {"now": now, "baseline": was, "ratio": was["tune_s"] / now["tune_s"],
                                   "repeats": n}
            print(f"  tune {req}: {now['tune_s']:.1f} s, {now['simulations']} simulations, objective "
                  f"{now['objective']:.5g} ({'feasible' if now['feasible'] else 'INFEASIBLE'}); baseline "
                  f"{was['tune_s']:.1f} s, {was['simulations']}, {was['objective']:.5g}", flush=True)
    rows["figures_in_process"] = _figures_in_process(repeat)
    return rows


SPEEDUPS_RELEASE = "afdf3be"  # the release before the start-up tricks went behind QMADRC_SPEEDUPS (issue 27)
NOISY = ["--set", "sensors.noise_phi=0.002", "--set", "sensors.noise_theta=0.002", "--set", "sensors.noise_psi=0.003",
         "--set", "sensors.noise_z=0.01", "--set", "sensors.seed=7"]


SPEEDUPS_CASES = (("simulate", ["simulate"], (True, False)),
                  ("simulate_no_figures", ["simulate", "--no-figures"], (True, False)),
                  ("simulate_noisy", ["simulate", *NOISY], (True, False)),
                  ("tune", ["tune", "--requirements", "paper", "--start", "generic", "--quiet"], (True,)))


def speedups_switch(release: str = SPEEDUPS_RELEASE, repeat: int = 3, cases=SPEEDUPS_CASES) -> dict:
    """The start-up tricks' worth (qmadrc.speedups): this tree with ``QMADRC_SPEEDUPS`` 1 and 0,
    and ``release``, side by side (the three alternate within each repeat; the median of
    ``repeat``), for the first (an empty numba cache of its own) and a warm ``simulate --out
    DIR`` with figures, without, a noisy one, and a first ``tune`` (``cases``: (label, the
    command's arguments, (True: the first, False: a warm one))). Wall and CPU seconds (the
    CPU of every process the command starts: what a trick's second process costs)."""
    import resource
    import statistics

    rows = {"release": release}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        arc = subprocess.run(["git", "-C", str(REPO), "archive", release, "src"], capture_output=True, check=True)
        (tmp / "release").mkdir()
        subprocess.run(["tar", "-x", "-C", str(tmp / "release")], input=arc.stdout, check=True)
        configs = {"on": (REPO / "src", "1"), "off": (REPO / "src", "0"), "release": (tmp / "release" / "src", "1")}
        for src, _ in configs.values():
            _bytecode(src)
        for label, args, colds in cases:
            for cold in colds:
                warm = {k: tmp / f"warm-{k}" for k in configs}
                wall, cpu = {k: [] for k in configs}, {k: [] for k in configs}
                for i in range(repeat + (0 if cold else 1)):  # warm: a first round fills the caches
                    for k, (src, on) in configs.items():
                        env = dict(os.environ, PYTHONPATH=str(src), QMADRC_SPEEDUPS=on,
                                   NUMBA_CACHE_DIR=str(tempfile.mkdtemp(dir=tmp) if cold else warm[k]))
                        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
                        t = time.perf_counter()
                        subprocess.run([sys.executable, "-m", "qmadrc", *args, "--out", str(tmp / f"out-{k}"),
                                        "--force"], env=env, check=False, capture_output=True)
                        dt = time.perf_counter() - t
                        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
                        if cold or i > 0:
                            wall[k].append(dt)
                            cpu[k].append(r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime)
                key = ("cold_" if cold else "warm_") + label
                rows[key] = {k: {"wall_s": statistics.median(wall[k]), "cpu_s": statistics.median(cpu[k]),
                                 "walls": wall[k]} for k in configs}
                print(f"  {key}: " + ", ".join(f"{k} {v['wall_s']:.2f} s (cpu {v['cpu_s']:.2f})"
                                               for k, v in rows[key].items()), flush=True)
    return rows


def _speedups_table(w: dict) -> list:
    return [(f"{key} {k} wall / cpu [s]", v[m]) for key, row in w.items() if isinstance(row, dict) and "on" in row
            for k, v in row.items() for m in ("wall_s", "cpu_s")]


def _waits_table(w: dict) -> list:
    out = []
    for label, what in (("simulate_figures", "warm `simulate --out DIR`, all figures"),
                        ("simulate_no_figures", "warm `simulate --out DIR --no-figures`"),
                        ("cold_simulate_figures", "first `simulate --out DIR`, empty cache"),
                        ("cold_simulate_no_figures", "first `simulate --no-figures`, empty cache"),
                        ("cold_tune_paper", "first `tune` (paper set, generic start), empty cache")):
        if label not in w:
            continue
        r = w[label]
        out += [(f"{what} [s]", r["now_s"]), (f"  the same, baseline {w['baseline']} [s]", r["baseline_s"]),
                ("  baseline / now [x]", r["ratio"])]
        if label == "simulate_no_figures" and "numba_floor_s" in w:
            out.append(("  floor: fresh Python, numba, one cached njit call [s]", w["numba_floor_s"]))
    for req in ("paper", "strict"):
        if f"tune_{req}" not in w:
            continue
        r = w[f"tune_{req}"]
        out += [(f"tune {req} from generic: search [s]", r["now"]["tune_s"]),
                ("  the command, its files and figures [s]", r["now"]["command_s"]),
                ("  simulations", r["now"]["simulations"]), ("  objective", r["now"]["objective"]),
                ("  feasible (1 = yes)", float(r["now"]["feasible"])),
                ("  baseline search [s]", r["baseline"]["tune_s"]),
                ("  baseline simulations", r["baseline"]["simulations"]),
                ("  baseline objective", r["baseline"]["objective"]), ("  baseline / now [x]", r["ratio"])]
    f = w["figures_in_process"]
    out += [("15 paper figures, 1 process [s]", f["workers_1_s"]), ("15 paper figures, 2 processes [s]", f["workers_2_s"]),
            ("  1 / 2 processes [x]", f["workers_1_s"] / f["workers_2_s"])]
    return out


CAMPAIGN = """
[campaign]
name = "bench"
samples = {n}
seed = 1
plan = "random"
chunk = 500
[base]
simulation = {{ duration = 10.0 }}
[[parameter]]
key = "vehicle.mass"
distribution = "uniform"
low = 1.9
high = 2.1
[[parameter]]
key = "sensors.noise_z"
distribution = "uniform"
low = 0.0
high = 0.01
"""

CAMPAIGN_RSS = """
import resource, sys
from qmadrc.campaign import Campaign, run
c = Campaign.from_toml(sys.argv[1])
r = run(c, quiet=True)
print(r.wall_time, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
"""


def campaigns(n: int = 10_000, dask: bool = True) -> dict:
    """Issue 12: n members x 10 s at 1 kHz, metrics only, on the local backend (all cores) and on
    a two-process Dask LocalCluster (its start-up included); peak memory at n / 10 and at n
    members, each in a fresh process."""
    from qmadrc.campaign import Campaign, run

    c = Campaign.from_toml(CAMPAIGN.format(n=n))
    run(Campaign.from_toml(CAMPAIGN.format(n=8)), quiet=True)  # load the kernels: not timed
    local = run(c, quiet=True)
    out = {"n": n, "duration_s": 10.0, "local_s": local.wall_time, "steps": local.steps}
    print(f"  local: {local.wall_time:.1f} s for {n:,} members", flush=True)
    if dask:
        try:
            import distributed  # noqa: F401
        except ImportError:
            out["dask"] = "distributed not installed"
        else:
            d = run(c, scheduler="local", workers=2, quiet=True)
            same = bool(np.array_equal(d.metrics, local.metrics, equal_nan=True))
            out.update(dask_s=d.wall_time, dask_over_local=d.wall_time / local.wall_time, dask_identical=same)
            print(f"  dask LocalCluster (2 processes): {d.wall_time:.1f} s, identical: {same}", flush=True)
    rss = {}
    for m in (n // 10, n):
        p = subprocess.run([sys.executable, "-c", CAMPAIGN_RSS, CAMPAIGN.format(n=m)], capture_output=True,
                           text=True, check=True)
        rss[m] = float(p.stdout.split()[1])
    out["peak_rss_mb"] = {str(k): v for k, v in rss.items()}
    out["rss_ratio"] = rss[n] / rss[n // 10]
    return out


def _compile_table(comp: dict) -> list:
    return [("first run, empty cache (compile) [s]", comp["cold"]["first_run_s"]),
            ("first run, warm cache, new process [s]", comp["warm"]["first_run_s"]),
            ("first batch call, empty cache [s]", comp["cold"]["first_batch_s"]),
            ("first batch call, warm cache [s]", comp["warm"]["first_batch_s"])]


def _campaign_table(c: dict) -> list:
    rows = [(f"campaign {c['n']:,} x 10 s, local, 2 cores [s] (<= 30)", c["local_s"])]
    if "dask_s" in c:
        rows += [("  the same, Dask LocalCluster, 2 processes [s]", c["dask_s"]),
                 ("  Dask / local [x] (<= 1.25)", c["dask_over_local"])]
    m = list(c["peak_rss_mb"])
    rows += [(f"  peak memory at {int(m[0]):,} members [MB]", c["peak_rss_mb"][m[0]]),
             (f"  peak memory at {int(m[1]):,} members [MB]", c["peak_rss_mb"][m[1]]),
             ("  memory ratio, 10x the members [x]", c["rss_ratio"])]
    return rows


C_BENCH = r"""
#define _POSIX_C_SOURCE 199309L /* clock_gettime under -std=c99 */
#include "qmadrc_controller.h"
#include <stdio.h>
#include <stdlib.h>
#include <math.h>
#include <time.h>
#define NTAB 1000
int main(int argc, char **argv)
{
    static qmadrc_real tab[NTAB][12];
    long n = argc > 1 ? atol(argv[1]) : 1000000L, k, j;
    int i, rep;
    qmadrc_state s;
    qmadrc_output o;
    qmadrc_real r[4] = {0.0872664626, 0.0872664626, 0.0872664626, 5.0}, dr[4] = {0, 0, 0, 0};
    double best = 1e300, sink = 0.0;
    /* Measurements along a hover with small attitude swings, made before the clock starts. */
    for (k = 0; k < NTAB; k++) {
        double a = 6.283185307179586 * (double)k / NTAB;
        for (i = 0; i < 12; i++)
            tab[k][i] = (qmadrc_real)(0.05 * sin(a + i));
        tab[k][6] = (qmadrc_real)(1.0 + 0.5 * sin(a));
    }
    for (rep = 0; rep < 5; rep++) {
        struct timespec t0, t1;
        double ns;
        qmadrc_init(&s, tab[0]);
        clock_gettime(CLOCK_MONOTONIC, &t0);
        for (k = 0, j = 0; k < n; k++) {
            qmadrc_step(&s, tab[j], r, dr, NULL, &o);
            sink += (double)o.U_cmd[0];
            if (++j == NTAB) /* (not k % NTAB: a division per step would be timed with the step) */
                j = 0;
        }
        clock_gettime(CLOCK_MONOTONIC, &t1);
        ns = ((double)(t1.tv_sec - t0.tv_sec) * 1e9 + (double)(t1.tv_nsec - t0.tv_nsec)) / (double)n;
        if (ns < best)
            best = ns;
    }
    printf("%.6f %g\n", best, sink);
    return 0;
}
"""


def c_step_time(n: int = 2_000_000) -> dict:
    """The exported controller's step (qmadrc export-c, the paper's ADRC, four channels and the
    mixer), timed in C with clock_gettime over ``n`` steps, best of 5, compiled
    ``cc -std=c99 -O2``; double and float builds (ns per step). Skipped without ``cc``."""
    import shutil

    cc = shutil.which("cc")
    if cc is None:
        return {"skipped": "no C compiler (cc)"}
    from qmadrc.control import export_c
    from qmadrc.scenario import paper

    out = {"n": n, "flags": "-std=c99 -O2"}
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        export_c.export(paper(), d)
        (d / "bench.c").write_text(C_BENCH)
        for tag, single in (("double", 0), ("float", 1)):
            exe = d / f"bench_{tag}"
            subprocess.run([cc, "-std=c99", "-O2", f"-DQMADRC_FLOAT={single}", "-o", str(exe), str(d / "bench.c"),
                            str(d / "qmadrc_controller.c"), "-lm"], check=True)
            res = subprocess.run([str(exe), str(n)], capture_output=True, text=True, check=True)
            out[f"{tag}_ns"] = float(res.stdout.split()[0])
    return out


def _c_step_table(c: dict) -> list:
    if "skipped" in c:
        return []
    return [("C controller step, 4 channels + mixer, double [ns] (<= 100)", c["double_ns"]),
            ("C controller step, 4 channels + mixer, float [ns]", c["float_ns"])]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="smaller batches and a shorter reference run (< 1 min)")
    ap.add_argument("--waits", action="store_true", help="only the user-facing waits (commands and tuning)")
    ap.add_argument("--campaigns", action="store_true", help="only the campaign rows (issue 12)")
    ap.add_argument("--compile", action="store_true", help="only the first-run (compile) rows")
    ap.add_argument("--web", action="store_true", help="only the browser page's latencies (issue 14)")
    ap.add_argument("--c-step", action="store_true", help="only the exported C controller's step time (issue 29)")
    ap.add_argument("--speedups", action="store_true",
                    help="only the start-up tricks' worth: QMADRC_SPEEDUPS=1 / 0 / the release, side by side")
    ap.add_argument("--baseline", default=BASELINE, help="git commit the waits are compared with")
    ap.add_argument("--out", default=str(HERE / "latest.json"))
    ap.add_argument("--fresh-venv", action="store_true",
                    help="run in a new virtual environment with only the package installed (and the extras the "
                         "chosen rows need); --waits and the other row modes store their rows as KEY_fresh_venv")
    args = ap.parse_args(argv)
    if args.fresh_venv and not os.environ.get(IN_VENV):
        rest = [a for a in (sys.argv[1:] if argv is None else argv) if a != "--fresh-venv"]
        extras = "" if (args.waits or args.compile or args.speedups) else "[dask,web]"
        raise SystemExit(_in_fresh_venv(rest + ["--out", str(Path(args.out).resolve())], extras))
    suffix = "_fresh_venv" if os.environ.get(IN_VENV) else ""
    import numba

    quick = args.quick
    for flag, key, what, measure, table in (
            (args.waits, "user_waits", "user waits (commands, tuning) against the baseline",
             lambda: user_waits(args.baseline, repeat=3, strict=True), _waits_table),
            (args.campaigns, "campaigns", "campaigns", campaigns, _campaign_table),
            (args.compile, "compile", "compile (fresh processes)", compile_times, _compile_table),
            (args.web, "web", "the browser page's latencies", web.measure, web.table),
            (args.c_step, "c_step", "the exported C controller's step", c_step_time, _c_step_table),
            (args.speedups, "speedups", "the start-up tricks, on / off / the release", speedups_switch,
             _speedups_table)):
        if flag:  # only these rows, merged into the report file
            print(f"{what} ...", flush=True)
            rows = measure()
            if isinstance(rows, dict):
                rows["environment"] = environment()
            if isinstance(rows, dict) and "skipped" in rows:
                print(f"skipped: {rows['skipped']}")
            out = Path(args.out)
            report = json.loads(out.read_text()) if out.exists() else {}
            report[key + suffix] = rows
            out.write_text(json.dumps(report, indent=2))
            print()
            for name, v in table(rows):
                print(f"{name:<52} {v:>14.6g}")
            print(f"\nwrote {args.out} ({key + suffix})")
            return
    cores = [c for c in (1, 2) if c <= numba.config.NUMBA_NUM_THREADS]
    print("compile (fresh processes) ...", flush=True)
    comp = compile_times()
    print("kernels ...", flush=True)
    kern = kernel_costs(200_000 if quick else 1_000_000)
    print("single paper run ...", flush=True)
    single = single_run(repeat=5 if quick else 20)
    print("batches ...", flush=True)
    ns = [1, 10, 100, 1000] if quick else [1, 10, 100, 1000, 10000]
    batch = batch_throughput(ns, cores, duration=2.0 if quick else 10.0)
    growth = duration_growth([1.0, 2.0, 4.0] if quick else [2.0, 5.0, 10.0, 20.0], n=50 if quick else 200,
                             cores=max(cores))
    print("solve_ivp reference ...", flush=True)
    ref = reference_comparison(2.0 if quick else 10.0, [1e-6, 1e-8, 1e-10])
    matching = ref["runs"][-1]
    print("requirements on every sample ...", flush=True)
    reqcost = requirement_costs(repeat=3 if quick else 5)
    print("user waits (commands, tuning) against the baseline ...", flush=True)
    waits = user_waits(args.baseline, repeat=1 if quick else 3, strict=not quick)
    print("campaigns ...", flush=True)
    camp = campaigns(1000 if quick else 10_000)
    print("the browser page's latencies ...", flush=True)
    page = web.measure(10 if quick else web.CHANGES)
    print("the exported C controller's step ...", flush=True)
    cstep = c_step_time(500_000 if quick else 2_000_000)

    steps = single["steps"]
    best_batch = max((r for r in batch if r["n"] >= 100), key=lambda r: r["steps_per_s"])
    by = {(r["n"], r["cores"]): r["steps_per_s"] for r in batch}
    report = {
        "machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                    "python": platform.python_version(), "numpy": np.__version__, "numba": numba.__version__,
                    "quick": quick, "environment": environment()},
        "rhs_ns": kern["rhs_ns"],
        "rk4_step_ns": kern["rk4_step_ns"],
        "us_per_step_single": single["full_log_s"] / steps * 1e6,
        "us_per_step_metrics_only": single["metrics_only_s"] / steps * 1e6,
        "us_per_step_pd": single["pd_full_log_s"] / steps * 1e6,
        "us_per_step_pid": single["pid_full_log_s"] / steps * 1e6,
        "us_per_step_arm": single["arm_full_log_s"] / single["arm_steps"] * 1e6,
        "us_per_step_mission": single["mission_full_log_s"] / single["mission_steps"] * 1e6,
        "us_per_step_rigid": single["rigid_full_log_s"] / single["rigid_steps"] * 1e6,
        "us_per_step_chain2": single["chain2_full_log_s"] / single["chain2_steps"] * 1e6,
        "us_per_step_chain4": single["chain4_full_log_s"] / single["chain4_steps"] * 1e6,
        "us_per_step_sensors": single["sensors_full_log_s"] / single["sensors_steps"] * 1e6,
        "us_per_step_sensing": single["sensing_full_log_s"] / single["sensing_steps"] * 1e6,
        "us_per_step_vehicle": single["vehicle_full_log_s"] / single["vehicle_steps"] * 1e6,
        "us_per_step_rotors": single["rotors_full_log_s"] / single["rotors_steps"] * 1e6,
        "us_per_step_corrected": single["corrected_full_log_s"] / single["corrected_steps"] * 1e6,
        "paper_run_ms": single["full_log_s"] * 1e3,
        "paper_run_metrics_only_ms": single["metrics_only_s"] * 1e3,
        "compile_s": comp["cold"]["first_run_s"],
        "compile": comp,
        "batch_steps_per_s": [{"n": r["n"], "cores": r["cores"], "steps_per_s": r["steps_per_s"]} for r in batch],
        "batch": batch,
        "batch_duration_growth": growth,
        "solve_ivp_ratio": matching["ratio"],
        "solve_ivp_matching_rtol": matching["rtol"],
        "max_state_error_vs_reference": matching["max_state_error_1khz"],
        "reference": ref,
        "user_waits": waits,
        "campaigns": camp,
        "web": page,
        "tuner_run_cpu_ms": reqcost,
        "c_step": cstep,
    }
    Path(args.out).write_text(json.dumps(report, indent=2))

    print()
    print(f"machine: {report['machine']['cpu']}, {report['machine']['cores']} cores, Python "
          f"{report['machine']['python']}, numba {report['machine']['numba']}")
    print(f"{'measure':<52} {'value':>14}")
    rows = [
        ("one right-hand-side evaluation [ns]", kern["rhs_ns"]),
        ("one RK4 step of the plant [ns]", kern["rk4_step_ns"]),
        ("one closed-loop step, full logging [us]", report["us_per_step_single"]),
        ("one closed-loop step, metrics only [us]", report["us_per_step_metrics_only"]),
        ("one closed-loop step, PD, full logging [us]", report["us_per_step_pd"]),
        ("one closed-loop step, PID, full logging [us]", report["us_per_step_pid"]),
        ("PID step / ADRC step [x]", report["us_per_step_pid"] / report["us_per_step_single"]),
        ("one step, moving arm + payload, full logging [us] (<= 0.45)", report["us_per_step_arm"]),
        ("arm step / ADRC step [x]", report["us_per_step_arm"] / report["us_per_step_single"]),
        ("one step, flying a mission, full logging [us] (<= 0.45)", report["us_per_step_mission"]),
        ("mission step / ADRC step [x]", report["us_per_step_mission"] / report["us_per_step_single"]),
        ("one step, rigid-body plant, full logging [us] (<= 0.6)", report["us_per_step_rigid"]),
        ("rigid step / ADRC step [x]", report["us_per_step_rigid"] / report["us_per_step_single"]),
        ("realistic sensors step / ADRC step [x]", report["us_per_step_sensors"] / report["us_per_step_single"]),
        ("rotor dynamics + realistic sensors step / its step without them [x] (<= 1.55)",
         report["us_per_step_vehicle"] / report["us_per_step_corrected"]),
        ("motor lag step / its step without [x]", report["us_per_step_rotors"] / report["us_per_step_corrected"]),
        ("  the IMU's own cost / ADRC step [x]",
         (report["us_per_step_sensors"] - report["us_per_step_sensing"]) / report["us_per_step_single"]),
        ("one step, rigid plant, 2-link arm + payload, full logging [us] (<= 0.6)", report["us_per_step_chain2"]),
        ("one step, rigid plant, 4-link arm + payload, full logging [us] (<= 1.0)", report["us_per_step_chain4"]),
        ("2-link arm step / rigid step [x]", report["us_per_step_chain2"] / report["us_per_step_rigid"]),
        ("paper run 10 s @ 1 kHz, full logging [ms]", report["paper_run_ms"]),
        ("tuner run, paper set, requirements on every 1 kHz sample [ms cpu]", reqcost["every_sample_ms"]),
        ("  the same on every 5th sample (before issue 17) [ms cpu]", reqcost["every_5th_ms"]),
        ("  the same without requirements (metrics only) [ms cpu]", reqcost["none_ms"]),
        ("paper run, metrics only [ms]", report["paper_run_metrics_only_ms"]),
    ] + _c_step_table(cstep) + _compile_table(comp)
    for n in ns:
        for c in cores:
            rows.append((f"batch N={n}, {c} core(s) [M steps/s]", by[(n, c)] / 1e6))
    if len(cores) == 2:
        rows.append((f"2-core / 1-core speed-up at N={ns[-1]}", by[(ns[-1], 2)] / by[(ns[-1], 1)]))
    for g in growth:
        rows.append((f"N={g['n']}, {g['duration_s']:g} s runs, {g['cores']} cores [M steps/s]", g["steps_per_s"] / 1e6))
    for r in ref["runs"]:
        rows.append((f"solve_ivp RK45 rtol={r['rtol']:g} / engine [x]", r["ratio"]))
    rows.append(("max state error vs reference, engine at 1 kHz", matching["max_state_error_1khz"]))
    rows.append(("max state error vs reference, engine at 10 kHz", matching["max_state_error_10khz"]))
    for name, v in rows:
        print(f"{name:<52} {v:>14.4g}")
    for name, v in _waits_table(waits):
        print(f"{name:<52} {v:>14.6g}")
    for name, v in _campaign_table(camp):
        print(f"{name:<52} {v:>14.6g}")
    for name, v in web.table(page):
        print(f"{name:<52} {v:>14.6g}")
    if "skipped" in page:
        print(f"the browser page's latencies: skipped ({page['skipped']})")
    print(f"\nbest batch: {best_batch['steps_per_s'] / 1e6:.2f} M steps/s (N={best_batch['n']}, "
          f"{best_batch['cores']} cores); wrote {args.out}")


if __name__ == "__main__":
    main()
