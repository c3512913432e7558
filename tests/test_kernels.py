"""The closed-loop kernel's compiled variants (qmadrc.engine.Features): a plain run gets one
compiled without the extras' code, which must change no number and
must really leave that code uncompiled."""

import os
import subprocess
import sys

from dataclasses import fields

import numpy as np
import pytest

from qmadrc import _layout as L
from qmadrc import engine, plant
from qmadrc.metrics import NMET
from qmadrc.scenario import PRESETS, mission_square, paper, pick_and_place


def _raw(kernel, cp, online):
    nrow = engine.log_rows(cp.n_steps, cp.log_every)
    log = np.zeros((nrow, len(cp.columns)))  # a diverged run leaves rows unwritten
    met = np.full((4, NMET), np.nan)
    info = np.zeros(engine.INFO_SIZE)
    status = kernel(*cp.blocks(log, met, info, online), engine.scratch())
    return status, log, met, info


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["adrc", "pd", "pid", "off"])
@pytest.mark.parametrize("log_every", [1, 10])
def test_a_plain_runs_kernel_gives_the_general_kernels_numbers_bit_for_bit(kind, log_every):
    s = paper().updated({"controller": {"kind": kind}, "simulation": {"duration": 3.0}})
    cp = s.compile(log_every=log_every)
    online = log_every != 1
    f = engine.features_for(cp.P, cp.C, online)
    # The paper's kinds (adrc, and off for its open-loop drop) get a variant with only theirs.
    assert f == engine.Features(False, False, False, False, False, online, kinds=kind in ("pd", "pid"), sensors=False,
                                actuators=False)
    a, b = _raw(engine.kernel(f), cp, online), _raw(engine.closed_loop, cp, online)
    assert a[0] == b[0]  # "off" falls to its divergence limit: at the same period in both
    for x, y in zip(a[1:], b[1:]):
        np.testing.assert_array_equal(x, y)
    if b[0] == engine.OK:  # engine.run takes that variant: its log is the general kernel's
        np.testing.assert_array_equal(engine.run(cp, s).data, b[1])


@pytest.mark.slow
def test_a_run_with_extras_gets_the_general_kernel_and_a_variant_with_them_agrees():
    s = pick_and_place()
    cp = s.compile()
    assert engine.features_for(cp.P, cp.C, False) is engine.ALL
    m = mission_square()
    cm = m.compile()
    assert engine.features_for(cm.P, cm.C, False) is engine.ALL
    # A variant with exactly the arm compiled in still reads the run's switches.
    f = engine.Features(arm=True, wind=False, faults=False, rigid=False, mission=False, metrics=False, sensors=False,
                        actuators=False)
    a, b = _raw(engine.kernel(f), cp, False), _raw(engine.closed_loop, cp, False)
    assert a[0] == b[0] == engine.OK
    np.testing.assert_array_equal(a[1], b[1])
    assert np.ptp(a[1][:, cp.columns.index("mass")]) > 0.3  # the payload was really grasped


@pytest.mark.parametrize("make", [lambda: pick_and_place().updated({"controller": {"kind": "pid"}}),
                                  mission_square], ids=["arm-pid", "mission"])
def test_a_lean_log_holds_the_full_logs_columns_bit_for_bit(make):
    """The tuner's lean log (engine.scratch's keep: a few columns, in any order): each of its
    columns is that column of the full log, and the run's other outputs are unchanged; on runs
    with an arm's, a mission's and a kind's own columns."""
    cp = make().compile()
    full = _raw(engine.closed_loop, cp, True)
    width = len(cp.columns)
    keep = np.array([0, width - 1, cp.columns.index("U1_cmd"), 1,
                     cp.columns.index("mass" if "mass" in cp.columns else "x_ref")], dtype=np.int64)
    nrow = engine.log_rows(cp.n_steps, cp.log_every)
    log = np.full((nrow, len(keep)), np.nan)
    met = np.full((4, NMET), np.nan)
    info = np.zeros(engine.INFO_SIZE)
    status = engine.closed_loop(*cp.blocks(log, met, info, True), engine.scratch(width, keep))
    assert status == full[0] == engine.OK
    np.testing.assert_array_equal(log, full[1][:, keep])
    np.testing.assert_array_equal(met, full[2])
    np.testing.assert_array_equal(info, full[3])
    assert np.ptp(log[:, -1]) > 0.0 and np.ptp(log[:, 1]) > 0.0  # columns that move, not zeros


COLD = """
from qmadrc import engine, plant, rigid, wind, faults, metrics
from qmadrc.controllers import _dispatch, pd, pid, position
from qmadrc.scenario import paper
s = paper()
engine.run(s.compile(), s)
untouched = {name: f.signatures for name, f in {
    "rigid.step": rigid.step, "plant.arm_update": plant.arm_update, "wind.turbulence_output": wind.turbulence_output,
    "wind.gust_velocity": wind.gust_velocity, "faults.sensors": faults.sensors, "faults.rotor_inputs": faults.rotor_inputs,
    "position.command": position.command, "metrics.acc_update": metrics.acc_update, "engine.closed_loop": engine.closed_loop,
    "plant.derive_inertial": plant.derive_inertial, "engine.scratch_compiled": engine.scratch_compiled,
    "_dispatch.command": _dispatch.command, "pd.command": pd.command, "pid.command": pid.command,
    "_dispatch.after": _dispatch.after}.items()}
assert not any(untouched.values()), {k: v for k, v in untouched.items() if v}
assert plant.rk4_step_no_arm.signatures and not plant.rk4_step.signatures
print("ok")
"""


WARM = """
from qmadrc import engine
from qmadrc.scenario import paper
s = paper()
cp = s.compile()
engine.run(cp, s)
st = engine.kernel(engine.features_for(cp.P, cp.C, False)).stats
print(len(st.cache_hits), len(st.cache_misses))
"""


@pytest.mark.slow
def test_the_papers_first_run_compiles_none_of_the_extras_code_and_the_next_process_loads_it(tmp_path):
    # An empty cache: every function the run needs is compiled (and so typed) in this process.
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    r = subprocess.run([sys.executable, "-c", COLD], env=env, capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-3000:]
    # The variant is keyed on its closure's constants: a new process must find it on disk.
    r = subprocess.run([sys.executable, "-c", WARM], env=env, capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.split() == ["1", "0"], (r.stdout, r.stderr[-3000:])


VARIANT = """
import itertools, json, sys
import numpy as np
from numba.core import bytecode
from qmadrc import engine
from qmadrc.batch import simulate_batch
from qmadrc.metrics import NMET
from qmadrc.scenario import paper

s = paper().updated({"simulation": {"duration": 1.0}})
cp = s.compile()
out = {}
for what in sys.argv[1:]:
    # Every process numbers the functions it compiles from the same value, as two fresh ones may.
    bytecode.FunctionIdentity._unique_ids = itertools.count(10**6)
    if what == "plain":  # the plain run's variant (no online metrics)
        out[what] = engine.run(cp, s).online_metrics
    elif what == "all":  # the kernel with everything, compiled first, then linked into the batch kernel
        met = np.full((4, NMET), np.nan)
        engine.closed_loop(*cp.blocks(np.zeros((engine.log_rows(cp.n_steps, cp.log_every), len(cp.columns))), met,
                                      np.zeros(engine.INFO_SIZE), True), engine.scratch())
        out[what] = met.tolist()
    else:
        out[what] = simulate_batch([s]).metrics[0].tolist()
print(json.dumps(out))
"""


@pytest.mark.slow
def test_variants_compiled_in_two_processes_stay_apart_when_one_loads_both(tmp_path):
    """The plain run's kernel variant and the kernel with everything (linked into the batch
    kernel) compiled in two fresh processes whose function counters agree, then both loaded by
    a third: each runs its own code. numba names a compiled function by its qualified name and
    a per-process counter; under one name (numba issue #10486) the third process's batch ran the
    plain loop, and every metric of the batch was NaN."""
    import json

    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    runs = []
    for args in (["plain"], ["all", "batch"], ["plain", "batch"]):
        r = subprocess.run([sys.executable, "-c", VARIANT, *args], env=env, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr[-3000:]
        runs.append(json.loads(r.stdout))
    want = np.array(runs[1]["all"], dtype=float)
    assert np.isfinite(want).all(axis=0).sum() >= 5  # metrics every channel has (IAE, RMSE, ...)
    np.testing.assert_array_equal(np.array(runs[1]["batch"], dtype=float), want)
    assert runs[2]["plain"] is None
    np.testing.assert_array_equal(np.array(runs[2]["batch"], dtype=float), want)


def test_every_kernel_variant_has_a_name_of_its_own():
    """The guard against the collision above: two variants of one factory-built function never
    share a qualified name, so their compiled symbols differ whatever the counters."""
    from itertools import product

    n = len(fields(engine.Features))
    names = {engine.kernel(engine.Features(*flags)).py_func.__qualname__ for flags in product([False, True], repeat=n)}
    assert len(names) == 2 ** n
    assert engine.closed_loop.py_func.__qualname__ == "closed_loop_all"
    assert plant.rk4_step.py_func.__qualname__ != plant.rk4_step_no_arm.py_func.__qualname__


AFTER_PRECOMPILE = """
import sys
from qmadrc import engine, _precompile
from qmadrc.metrics import channel_metrics
from qmadrc.scenario import paper, pick_and_place
if sys.argv[1] == "tune":  # the tuner's batch on the plain loop (qmadrc tune on the paper's scenario)
    from qmadrc import tuning
    from qmadrc.requirements import Requirements
    prob = tuning.Problem(paper().updated({"controller": tuning.GENERIC_START}), Requirements.load("paper"),
                          tuning.DesignSpace.make())
    prob.evaluate([prob.z0])
else:
    s = {"plain": paper(), "kinds": paper().updated({"controller": {"kind": "pid"}}), "all": pick_and_place()}[sys.argv[1]]
    assert _precompile.variant_of(engine.features_for(*(lambda cp: (cp.P, cp.C))(s.compile()), False)) == sys.argv[1]
    channel_metrics(engine.run(s.compile(), s))
for fn, sig in _precompile.callees(sys.argv[1]):
    st = fn.stats
    assert st.cache_hits and not st.cache_misses, (fn.py_func.__qualname__, st)
print(_precompile.needed())
"""


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["plain", "kinds", "all", "tune"])
def test_the_precompiling_process_leaves_every_callee_the_kernel_needs_on_disk(tmp_path, variant):
    # Its signatures must be the ones the kernel's compilation asks for: a stale one would be
    # compiled in vain and the kernel would compile that callee again (a cache miss here). It
    # waits for the variant on its standard input, as the CLI tells it.
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    pre = subprocess.run([sys.executable, "-c", "from qmadrc import _precompile; print(_precompile.needed()); "
                          "_precompile.main(); print(_precompile.needed())"], env=env, capture_output=True,
                         text=True, input=variant + "\n")
    assert pre.returncode == 0 and pre.stdout.split() == ["True", "False"], pre.stderr[-3000:]
    r = subprocess.run([sys.executable, "-c", AFTER_PRECOMPILE, variant], env=env, capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.split() == ["False"], r.stderr[-3000:]


FORKED = """
import os, sys, threading
from qmadrc import _precompile, speedups
assert speedups.fork_safe()
p = _precompile.start()
assert isinstance(p, _precompile._Forked)
if sys.argv[1] == "stop":  # stopped before it is told: it ends, and has compiled nothing
    pid = p.pid
    _precompile.stop(p)
    try:
        os.waitpid(pid, 0)
        raise SystemExit("not reaped")
    except ChildProcessError:
        pass
    print(_precompile.needed())
else:
    _precompile.tell(p, "plain")
    _, status = os.waitpid(p.pid, 0)
    p.pid = None
    print(status, _precompile.needed())
t = threading.Thread(target=threading.Event().wait, args=(30,), daemon=True)
t.start()
print(speedups.fork_safe())  # a second thread: a new interpreter instead
"""


@pytest.mark.slow
@pytest.mark.parametrize("how", ["told", "stop"])
def test_the_forked_compiling_process_compiles_what_it_is_told_or_ends_when_stopped(tmp_path, how):
    """Forked from the CLI's process (one thread, numba's workers not started), it shares that
    process's imports; told the variant, it leaves every callee on disk (the kernel then loads
    each one) and exits 0; stopped first, it ends at once."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    r = subprocess.run([sys.executable, "-c", FORKED, how], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.split() == (["0", "False", "False"] if how == "told" else ["True", "False"]), r.stdout
    if how == "told":
        r = subprocess.run([sys.executable, "-c", AFTER_PRECOMPILE, "plain"], env=env, capture_output=True, text=True)
        assert r.returncode == 0 and r.stdout.split() == ["False"], r.stderr[-3000:]


@pytest.mark.slow
def test_a_cold_first_simulate_with_its_compiling_process_writes_what_a_warm_one_writes(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    outs = []
    for label in ("cold", "warm"):
        out = tmp_path / label
        r = subprocess.run([sys.executable, "-m", "qmadrc", "simulate", "--no-figures", "--out", str(out)], env=env,
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr[-3000:]
        outs.append(out)
    assert (outs[0] / "timeseries.csv").read_bytes() == (outs[1] / "timeseries.csv").read_bytes()


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_the_packing_derives_what_the_compiled_loop_derives_bit_for_bit(preset):
    # The packing runs plant.derive interpreted (a plain run compiles none of it); the loop
    # re-derives the inertial terms compiled (arm_update, feed-forward): the two must agree.
    s = PRESETS[preset]().updated({"disturbances": {"wind_beta": [2.0] * 6,
                                                    "wind_phase": [0.3, 1.1, -2.0, 0.7, 2.9, -0.4]}})
    cp = s.compile()
    for P in (cp.P, cp.Pn):
        again = P.copy()
        plant.derive_inertial(again)
        assert np.array_equal(again, P, equal_nan=True)
        # ... and a vehicle changed in place re-derives to what packing that vehicle gives.
        heavier = P.copy()
        heavier[L.M] *= 1.25
        heavier[L.IXX] *= 1.1
        plant.derive_inertial(heavier)
        ref = s.updated({"vehicle": {"mass": float(P[L.M] * 1.25), "Ixx": float(P[L.IXX] * 1.1)}})
        if P is cp.P and P[L.ARM_ON] == 0.0:
            assert np.array_equal(heavier, ref.compile().P, equal_nan=True)
