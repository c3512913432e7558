"""Batch simulation: equal to single runs, thread-independent, failures isolated; metrics paths agree."""

import doctest

import numba
import numpy as np
import pytest

import qmadrc.batch
from qmadrc import engine
from qmadrc.batch import Stacked, simulate_batch, sweep
from qmadrc.errors import ParameterError, ScenarioError
from qmadrc.metrics import CHANNEL_SIGNALS, channel_metrics, iae, ise, itae, step_info
from qmadrc.scenario import paper

BASE = paper().updated({"simulation": {"duration": 1.5}})


def members():
    return sweep(BASE.updated({"sensors": {"noise_phi": 2e-4, "noise_z": 1e-3}}), {
        "vehicle.mass": [1.8, 2.0, 2.2, 2.4],
        "controller.kp.roll": [60.0, 90.3979, 120.0, 75.0],
        "sensors.seed": [1, 2, 3, 4],
        "reference.altitude": [2.0, 5.0, 3.0, 1.0],
    })


def test_sweep_builds_the_members():
    ms = members()
    assert [m.vehicle.mass for m in ms] == [1.8, 2.0, 2.2, 2.4]
    assert ms[2].controller.kp["roll"] == 120.0 and ms[2].controller.kp["pitch"] == BASE.controller.kp["pitch"]
    with pytest.raises(ParameterError, match="columns"):
        sweep(BASE, {"vehicle.mass": [1, 2], "sensors.seed": [1]})


def test_batch_members_equal_single_runs_bit_for_bit():
    ms = members()
    out = simulate_batch(ms, log="full")
    assert out.ok.all()
    for i, s in enumerate(ms):
        single = engine.run(s.compile(), s)
        assert np.array_equal(out.result(i).data, single.data)
        assert out.metrics_of(i) == channel_metrics(single)


def test_members_sharing_their_noise_read_it_drawn_once_and_equal_single_runs_bit_for_bit():
    # Two pairs share seed, noisy channels and length (pre-drawn tables); the fifth member has a
    # seed of its own, the sixth the first pair's seed on other channels: both draw their own.
    noisy = BASE.updated({"sensors": {"noise_phi": 2e-4, "noise_z": 1e-3}})
    ms = sweep(noisy, {"controller.kp.roll": [60.0, 120.0, 75.0, 90.0, 80.0, 70.0],
                       "sensors.seed": [3, 3, 9, 9, 4, 3],
                       "sensors.noise_phi": [2e-4, 4e-4, 2e-4, 2e-4, 2e-4, 0.0]})
    st = Stacked.of([m.compile() for m in ms])
    NT, TI = st.noise_tables()
    assert TI.tolist() == [0, 0, 1, 1, -1, -1] and NT.shape == (2, st.NS[0], 4)
    np.testing.assert_array_equal(NT[0, :, 1:3], 0.0)  # no draws for pitch and yaw
    assert np.std(NT[0, :, 0]) == pytest.approx(1.0, abs=0.05)
    out = simulate_batch(ms, log="full")
    assert out.ok.all()
    for i, s in enumerate(ms):
        single = engine.run(s.compile(), s)  # draws its noise in the kernel
        assert np.array_equal(out.result(i).data, single.data)
    # distinct seeds (a campaign's members) share nothing: no table is drawn
    assert (Stacked.of([m.compile() for m in members()]).noise_tables()[1] == -1).all()


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs two numba threads")
def test_results_do_not_depend_on_the_thread_count():
    ms = members()
    one = simulate_batch(ms, log="decimated", decimate=7, threads=1)
    two = simulate_batch(ms, log="decimated", decimate=7, threads=2)
    assert np.array_equal(one.logs, two.logs)
    assert np.array_equal(one.metrics, two.metrics, equal_nan=True)


def test_decimated_log_is_every_nth_row_and_metrics_stay_full_rate():
    ms = members()[:2]
    full = simulate_batch(ms, log="full")
    dec = simulate_batch(ms, log="decimated", decimate=10)
    met = simulate_batch(ms, log="metrics")
    assert met.logs is None
    for i in range(2):
        assert np.array_equal(dec.result(i).data, full.result(i).data[::10])
    assert np.array_equal(full.metrics, dec.metrics, equal_nan=True)
    assert np.array_equal(full.metrics, met.metrics, equal_nan=True)


def test_diverging_members_are_reported_and_the_others_kept():
    ms = members()
    bad = BASE.updated({"controller": {"kind": "off", "open_loop_U": [19.62, 0.3, 0.0, 0.0]},
                        "initial": {"z": 50.0}})
    batch = [ms[0], bad, ms[1], bad]
    out = simulate_batch(batch, log="full")
    assert list(out.ok) == [True, False, True, False]
    fails = out.failures()
    assert [i for i, _ in fails] == [1, 3] and "phi" in fails[0][1]
    assert np.all(np.isnan(out.metrics[1])) and np.all(np.isnan(out.metrics[3]))
    assert np.array_equal(out.result(2).data, engine.run(ms[1].compile(), ms[1]).data)
    with pytest.raises(Exception, match="diverged"):
        out.result(1)


def test_log_memory_is_bounded_up_front():
    with pytest.raises(ParameterError, match="max_log_bytes"):
        simulate_batch(members(), log="full", max_log_bytes=10_000)
    with pytest.raises(ParameterError, match="log"):
        simulate_batch(members(), log="everything")


def test_online_metrics_equal_offline_metrics_bit_for_bit():
    s = paper()
    full = engine.run(s.compile(), s)  # metrics computed afterwards from the full log
    online = engine.run(s.compile(log_every=0), s)  # accumulated inside the loop
    assert len(online) == 0
    assert channel_metrics(online) == channel_metrics(full)


def test_channel_metrics_agree_with_step_info_and_the_error_integrals():
    s = paper()
    r = engine.run(s.compile(), s)
    m = channel_metrics(r)
    for ch, (ys, rs, yh, fh, ft, us) in CHANNEL_SIGNALS.items():
        y, ref = r[ys], r[rs]
        info = step_info(r.t, y, y_final=ref[-1], y_init=y[0])
        for key, want in (("rise_time", info.rise_time), ("overshoot_pct", info.overshoot),
                          ("settling_time", info.settling_time), ("iae", iae(r.t, ref - y)),
                          ("ise", ise(r.t, ref - y)), ("itae", itae(r.t, ref - y))):
            got = m[ch][key]
            if np.isnan(want):
                assert got is None, (ch, key)
            else:
                assert got == pytest.approx(want, rel=1e-12, abs=1e-15), (ch, key)
        assert m[ch]["disturbance_rmse"] == pytest.approx(np.sqrt(np.mean((r[fh] - r[ft]) ** 2)), rel=1e-12)
        assert m[ch]["peak_control"] == np.max(np.abs(r[us]))
        assert m[ch]["state_rmse"] == pytest.approx(np.sqrt(np.mean((r[yh] - y) ** 2)), rel=1e-12)
        assert m[ch]["effort"] == pytest.approx(ise(r.t, r[us]), rel=1e-12)


def short_members(n=3):
    return sweep(BASE.updated({"simulation": {"duration": 0.05}}), {"vehicle.mass": np.linspace(1.9, 2.1, n)})


@pytest.mark.parametrize("value", [-1, 0, True, False, 1.5, 2.0, "4", np.int64(0)])
def test_bad_chunk_is_refused_naming_it(value):
    """chunk=-1 used to run nothing and report every member ok; chunk=0 raised range()'s ValueError."""
    with pytest.raises(ParameterError, match="chunk") as e:
        simulate_batch(short_members(), chunk=value)
    assert e.value.field == "chunk"


@pytest.mark.parametrize("chunk", [None, 1, 2, np.int64(2), 100])
def test_every_valid_chunk_runs_every_member(chunk):
    ms = short_members()
    out = simulate_batch(ms, chunk=chunk)
    assert out.ok.all() and out.steps == sum(m.compile().n_steps for m in ms)
    assert np.array_equal(out.metrics, simulate_batch(ms).metrics, equal_nan=True)


@pytest.mark.parametrize("kwargs,field", [
    (dict(threads=0), "threads"), (dict(threads=True), "threads"), (dict(threads=1.0), "threads"),
    (dict(threads="2"), "threads"), (dict(threads=numba.config.NUMBA_NUM_THREADS + 1), "threads"),
    (dict(max_log_bytes=0), "max_log_bytes"), (dict(max_log_bytes=-5), "max_log_bytes"),
    (dict(max_log_bytes=1e9), "max_log_bytes"), (dict(max_log_bytes=True), "max_log_bytes"),
    (dict(log="decimated", decimate=0), "decimate"), (dict(log="decimated", decimate=True), "decimate"),
    (dict(decimate=2.5), "decimate"),
])
def test_bad_batch_options_are_refused_naming_them(kwargs, field):
    with pytest.raises(ParameterError) as e:
        simulate_batch(short_members(), **kwargs)
    assert e.value.field == field


def test_bad_members_are_refused():
    with pytest.raises(ParameterError, match="members"):
        simulate_batch([])
    with pytest.raises(ParameterError, match="members"):
        simulate_batch(BASE)  # one scenario, not a sequence
    with pytest.raises(ScenarioError, match=r"^members\[1\]: expected a qmadrc Scenario, got dict"):
        simulate_batch([BASE, {"vehicle": {"mass": 2.0}}])


def test_a_member_that_fails_to_compile_refuses_the_batch_naming_it():
    ms = short_members(4)
    bad = ms[2].updated({"simulation": {"max_steps": 10}})
    with pytest.raises(ScenarioError) as e:
        bad.compile()
    original = str(e.value)
    with pytest.raises(ScenarioError) as e:
        simulate_batch([ms[0], ms[1], bad, ms[3]])
    assert str(e.value) == f"members[2]: {original}"
    assert isinstance(e.value.__cause__, ScenarioError)


def _fill_threads():
    """Put numba at its maximum thread count so that threads=1 is an observable change."""
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    return numba.get_num_threads()


def test_thread_count_is_restored_after_a_call():
    before = _fill_threads()
    out = simulate_batch(short_members(), threads=1)
    assert out.ok.all()
    assert numba.get_num_threads() == before


def test_thread_count_is_restored_after_an_error(monkeypatch):
    before = _fill_threads()
    ms = short_members()
    with pytest.raises(ParameterError, match="chunk"):  # validation error
        simulate_batch(ms, threads=1, chunk=0)
    assert numba.get_num_threads() == before
    with pytest.raises(ScenarioError, match=r"members\[0\]"):  # compile error
        simulate_batch([ms[0].updated({"simulation": {"max_steps": 10}})], threads=1)
    assert numba.get_num_threads() == before

    seen = []

    def boom(*args):
        seen.append(numba.get_num_threads())
        raise RuntimeError("kernel failed")

    monkeypatch.setattr(qmadrc.batch, "_batch_kernel", boom)
    with pytest.raises(RuntimeError, match="kernel failed"):  # an error while running
        simulate_batch(ms, threads=1)
    assert seen == [1]
    assert numba.get_num_threads() == before


def test_stacked_members_run_and_chunk_is_still_validated():
    ms = short_members()
    st = Stacked.of([m.compile() for m in ms])
    assert np.array_equal(simulate_batch(st, chunk=1).metrics, simulate_batch(ms).metrics, equal_nan=True)
    with pytest.raises(ParameterError, match="chunk"):
        simulate_batch(st, chunk=-1)


def test_module_docstring_examples_run_as_written():
    res = doctest.testmod(qmadrc.batch, optionflags=doctest.ELLIPSIS)
    assert res.attempted >= 8 and res.failed == 0
