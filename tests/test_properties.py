"""Property-based tests: every scenario, valid or not, has a defined outcome.

A valid scenario either runs -- finite outputs, time strictly increasing, applied inputs within
the rotor limits, no sinking with ground contact on, identical on a rerun -- or is refused with
a ScenarioError naming a key, or diverges naming one of the 12 states. An invalid one (one key
broken) is refused with a ScenarioError naming its full dotted key. TOML out and in is the
identity; a batch equals its single runs bit for bit; the CLI never shows a traceback.

Strategies: tests/strategies.py. Profiles (example counts): tests/conftest.py; the default
"ci" profile is derandomized, ``HYPOTHESIS_PROFILE=deep`` runs thousands of examples.
"""

from __future__ import annotations

import contextlib
import io
import math
import tempfile
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, event, example, given, note, settings
from hypothesis import strategies as st

import strategies as S
from qmadrc import engine
from qmadrc.batch import simulate_batch, sweep
from qmadrc.cli import main
from qmadrc.errors import ParameterError, ScenarioError, SimulationDiverged
from qmadrc.metrics import METRIC_NAMES, channel_metrics, metrics_dict
from qmadrc.requirements import Requirements
from qmadrc.scenario import Scenario

try:
    from qmadrc.scenario import show_toml
except ImportError:  # pragma: no cover - older package
    show_toml = None

pytestmark = pytest.mark.filterwarnings("ignore::qmadrc.errors.ScenarioWarning")

# What SimulationDiverged.state_name may be: one of the 12 states (the contract of SimulationDiverged).
# A divergence names a state, or a command that went non-finite (engine.diverged_error).
STATE_NAMES = set(S.STATE_NAMES) | {f"U{i}_cmd" for i in range(1, 5)}
MAX_MESSAGE = 2000
# Metrics defined for every completed run (the others may be None: no step, never settled).
ALWAYS_DEFINED = ("iae", "ise", "itae", "disturbance_rmse", "peak_control", "state_rmse", "effort")
RUN_SIZE_KEYS = ("simulation.duration", "controller.rate_hz", "simulation.substeps", "simulation.log_every")
# A run the engine must refuse at compile time rather than start: more RK4 steps than this
# (about an hour at 3 M steps/s) or a log larger than this.
STEP_BUDGET_MAX = 1e10
LOG_BYTES_MAX = 64 * 2**30


def scaled(fraction: float, minimum: int = 5):
    """Settings with a fraction of the profile's example count (for the expensive properties)."""
    return settings(max_examples=max(minimum, int(settings().max_examples * fraction)))


# --- helpers ---------------------------------------------------------------------------------


def assert_named_refusal(err: BaseException) -> None:
    """A refusal of a valid-per-key scenario: a ScenarioError/ParameterError naming a scenario key."""
    assert isinstance(err, (ScenarioError, ParameterError)), type(err)
    msg = str(err)
    assert S.keys_named(msg), f"refusal names no scenario key: {msg!r}"
    assert len(msg) < MAX_MESSAGE, f"message of {len(msg)} chars"


def assert_refused_naming(err: BaseException, keys) -> None:
    msg = str(err)
    assert any(S.names_key(msg, k) for k in keys), f"message does not name {' or '.join(keys)}: {msg[:500]!r}"
    assert len(msg) < MAX_MESSAGE, f"message of {len(msg)} chars (values must be truncated)"


def refusal(data: dict, compile_too: bool = True) -> ScenarioError:
    """The ScenarioError that from_dict (then compile) raises for ``data``; fails if none."""
    with pytest.raises(ScenarioError) as ei:
        s = Scenario.from_dict(data)
        if compile_too:
            s.compile()
    return ei.value


def check_completed_run(s: Scenario, result) -> None:
    """The invariants of a run that came back."""
    data = result.data
    assert data.ndim == 2 and data.shape[0] >= 1 and data.shape[1] == len(result.columns)
    bad = [c for c in result.columns if not np.isfinite(result[c]).all()]
    assert not bad, f"a completed run logged non-finite values in {bad}"
    t = result.t
    assert np.all(np.diff(t) > 0), "t is not strictly increasing"
    v = s.vehicle
    eps = 4 * np.finfo(float).eps
    for i in range(1, 5):
        w = result[f"omega{i}"]
        assert w.min() >= 0.0 and w.max() <= v.omega_max * (1 + eps), f"omega{i} outside [0, omega_max]"
    u1 = result["U1"]
    assert u1.min() >= 0.0 and u1.max() <= 4.0 * v.kf * v.omega_max**2 * (1 + eps), "U1 beyond the rotors"
    if s.disturbances.ground_contact:
        assert result["z"].min() >= 0.0, "z < 0 with ground contact on"
    # The metrics accumulated in the loop (NaN marks an undefined one; infinity is an overflow,
    # which channel_metrics would hide as None) are those of the logged series.
    online = result.online_metrics
    if online is None:
        online = engine.run(s.compile(log_every=0), s).online_metrics
    inf = [f"{ch}.{name}" for ch, row in zip(engine.CHANNELS, online) for name, v in zip(METRIC_NAMES, row)
           if np.isinf(v)]
    assert not inf, f"infinite metrics {inf}"
    assert metrics_dict(online) == channel_metrics(result), "online and logged metrics differ"
    for ch, m in channel_metrics(result).items():
        for name, val in m.items():
            assert val is None or math.isfinite(val), (ch, name, val)
            if name in ALWAYS_DEFINED:
                assert val is not None, f"{ch}.{name} is undefined (non-finite) in a completed run"


def outcome(s: Scenario) -> str:
    """Compile and run ``s``; check what came back; rerun and compare."""
    try:
        problem = s.compile()
    except (ScenarioError, ParameterError) as e:
        assert_named_refusal(e)
        return "refused at compile"
    try:
        r = engine.run(problem, s)
    except SimulationDiverged as e:
        assert e.state_name in STATE_NAMES, f"SimulationDiverged.state_name {e.state_name!r} is not one of the 12 states"
        with pytest.raises(SimulationDiverged) as again:
            engine.run(s.compile(), s)
        assert (again.value.state_name, again.value.time) == (e.state_name, e.time), "rerun diverged differently"
        return "diverged"
    check_completed_run(s, r)
    r2 = engine.run(s.compile(), s)
    assert np.array_equal(r.data, r2.data), "an identical rerun differs"
    if r.online_metrics is not None:
        assert np.array_equal(r.online_metrics, r2.online_metrics, equal_nan=True)
    return "ran"


# --- valid scenarios -------------------------------------------------------------------------


@pytest.mark.slow
@scaled(3)
@given(st.one_of(S.valid_scenario_dicts(), S.valid_scenario_dicts(short=False)))
@example({"reference": {"roll_deg": 1.80538985705977e-309}, "simulation": {"log_every": 10**9, "duration": 0.05}})
@example({"controller": {"controller_bandwidth": 5e-324}, "simulation": {"duration": 0.05}})
@example({"controller": {"eso_bandwidth": 1e-7}, "simulation": {"duration": 0.05}})
@example({"sensors": {"seed": 2**63 - 1, "noise_phi": 1e3}, "simulation": {"duration": 0.05}})
@example({"controller": {"kind": "pid", "model": {}}, "simulation": {"duration": 0.05}})
@example({"disturbances": {"skid_height": 1e-200, "ground_effect_rho": 0.0}, "simulation": {"duration": 0.05}})
def test_a_valid_scenario_runs_diverges_or_is_refused_by_name(d):
    try:
        s = Scenario.from_dict(d)
    except (ScenarioError, ParameterError) as e:
        assert_named_refusal(e)
        event("refused by from_dict")
        return
    event(outcome(s))


@pytest.mark.slow
@given(S.valid_scenario_dicts(short=False))
def test_toml_out_and_in_is_the_identity(d):
    try:
        s = Scenario.from_dict(d)
    except ScenarioError:
        assume(False)
    text = s.to_toml()
    assert Scenario.from_toml(text) == s
    assert Scenario.from_dict(s.to_dict()) == s
    if show_toml is not None:  # what `qmadrc scenario show` prints reads back as the same scenario
        assert Scenario.from_toml(show_toml(s)) == s


NASTY = ["\U0001F600 quadrotor", "tab\there", "nul\x00", "del\x7f", 'quote " and \'', "back\\slash", "\\u0041",
         "line\nbreak\r\n", "\u2028\u2029", "\ufeffbom", "'''", '"""', "\x1b[31m", "\U0010FFFF", "é" * 50, ""]


@given(name=st.text(), description=st.text())
@example(name=NASTY[0], description=NASTY[1])
@example(name=NASTY[2], description=NASTY[3])
@example(name=NASTY[4], description=NASTY[5])
@example(name=NASTY[6], description=NASTY[7])
@example(name=NASTY[8], description=NASTY[9])
@example(name=NASTY[10], description=NASTY[11])
@example(name=NASTY[12], description=NASTY[13])
@example(name=NASTY[14], description=NASTY[15])
def test_names_of_any_unicode_survive_toml(name, description):
    s = Scenario().updated({"name": name, "description": description})
    back = Scenario.from_toml(s.to_toml())
    assert (back.name, back.description) == (name, description)
    assert back == s


def _flat_keys(d: dict, prefix: str = "") -> list[str]:
    out = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        out += _flat_keys(v, key + ".") if isinstance(v, dict) else [key]
    return out


def test_the_strategies_know_every_key():
    # Every key `qmadrc scenario show` prints (and the geometry's, the controller model's) is in
    # the strategies' schema, so generated scenarios cover it and every key is broken in turn.
    shown = Scenario().to_dict()
    for kind in S.KINDS:  # each kind's own keys too
        shown["controller"].update(Scenario.from_dict({"controller": {"kind": kind}}).to_dict()["controller"])
    geo = Scenario.from_dict({"vehicle": {"geometry": {}}}).to_dict()
    try:
        model = Scenario.from_dict({"controller": {"model": {}}}).to_dict()
    except ScenarioError:  # a package without [controller.model]
        model = {}
    arm = Scenario.from_dict({"arm": {"extension": [[0.0, 0.4]], "max_speed": 1.0, "max_acceleration": 1.0,
                                      "travel": [0.0, 0.8]},
                              "payload": [{"mass": 0.1, "grasp_time": 1.0, "release_time": 2.0}],
                              "fault": [{"kind": "rotor_efficiency", "rotor": 1, "efficiency": 0.5, "start": 1.0},
                                        {"kind": "sensor_freeze", "channel": "roll", "start": 1.0, "end": 2.0}],
                              "gust": [{"axis": "x", "amplitude": 1.0, "start": 1.0, "duration": 1.0}],
                              "turbulence": {},
                              "mission": {}}).to_dict()
    for name, allowed in S.ARRAY_KEYS.items():
        for p in arm.pop(name):
            assert all(k in allowed for k in p)
    keys = set(_flat_keys(shown) + _flat_keys(geo) + _flat_keys(model) + _flat_keys(arm))
    missing = sorted(k for k in keys if not S.known_key(k))
    assert not missing, f"keys the strategies do not generate: {missing} (add them to strategies.SCHEMA)"
    # ... and the schema has no key the package does not know (only the alternatives to printed
    # keys are not printed).
    heads = {k.rpartition(".")[0] if isinstance(S.SCHEMA.get(k.rpartition(".")[0]), S.Chan) else k for k in keys}
    alternatives = {"controller.eso_bandwidth", "controller.controller_bandwidth"} | {
        f"reference.{r}_profile" for r in ("roll_deg", "pitch_deg", "yaw_deg", "altitude")}
    extra = sorted(set(S.SCHEMA) - heads - alternatives)
    assert not extra, f"strategies.SCHEMA keys that scenario show does not print: {extra}"


@given(S.valid_scenario_dicts(short=False))
def test_the_test_toml_writer_is_faithful(d):
    # Guards the strategies: files written for the parser and the CLI say what the dict says.
    assert tomllib.loads(S.toml_text(d)) == d


# --- invalid scenarios -----------------------------------------------------------------------


@given(S.invalid_scenario_dicts(), st.booleans())
def test_an_invalid_scenario_is_refused_naming_its_full_key(broken, via_toml):
    event(broken.what)
    if via_toml and not S.has_none(broken.data):
        text = S.toml_text(broken.data)
        with pytest.raises(ScenarioError) as ei:
            Scenario.from_toml(text).compile()
    else:
        with pytest.raises(ScenarioError) as ei:
            Scenario.from_dict(broken.data).compile()
    assert_refused_naming(ei.value, broken.keys)


@scaled(0.1, minimum=4)
@pytest.mark.parametrize("key", sorted(S.SCHEMA))
@given(data=st.data())
def test_every_key_refuses_its_invalid_values_by_name(key, data):
    broken = data.draw(S.invalid_scenario_dicts(key=key), label="broken")
    with pytest.raises(ScenarioError) as ei:
        Scenario.from_dict(broken.data).compile()
    assert_refused_naming(ei.value, broken.keys)


@scaled(0.1, minimum=4)
@pytest.mark.parametrize("where", [("table", t) for t in S.TABLES + S.CHAN_TABLES]
                         + [("section", s) for s in S.SECTIONS + ("vehicle.geometry",)],
                         ids=lambda w: f"{w[0]}:{w[1] or 'top'}")
@given(data=st.data())
def test_unknown_keys_and_non_tables_are_refused_by_name(where, data):
    kind, name = where
    broken = data.draw(S.invalid_scenario_dicts(**{kind: name}), label="broken")
    with pytest.raises(ScenarioError) as ei:
        Scenario.from_dict(broken.data).compile()
    assert_refused_naming(ei.value, broken.keys)


CONTRACT_CASES = [
    ({"controller": {"eso_bandwidth": 1e103}}, "controller.eso_bandwidth"),
    ({"controller": {"eso_bandwidth": {"yaw": 1e103}}}, "controller.eso_bandwidth.yaw"),
    ({"controller": {"eso_gains": [1e200, 1e300, 1e300]}}, "controller.eso_gains"),
    ({"controller": {"kind": ["adrc"]}}, "controller.kind"),
    ({"controller": {"discretisation": {"zoh": 1}}}, "controller.discretisation"),
    ({"vehicle": {"mass": 10**320}}, "vehicle.mass"),
    ({"vehicle": {"mass": 0}}, "vehicle.mass"),
    ({"vehicle": {"geometry": {"m_q": -1.0}}}, "vehicle.geometry.m_q"),
    ({"controller": {"kp": {"roll": 1.0, "rol": 2.0}}}, "controller.kp.rol"),
    ({"disturbances": {"drag_k": [0.1] * 5}}, "disturbances.drag_k"),
    ({"reference": {"altitude_profile": [[0, 1], [1, 2], [math.nan, 3]]}}, "reference.altitude_profile[2][0]"),
    ({"name": "x" * 20_000, "vehicle": {"Ixx": "y" * 20_000}}, "vehicle.Ixx"),
] + [({"simulation": {k: v}}, f"simulation.{k}") for k in ("substeps", "log_every")
     for v in (math.nan, math.inf, -math.inf)] + [
    ({"sensors": {"seed": v}}, "sensors.seed") for v in (math.nan, math.inf, -1, 2**63, 0.5, 10**400)]


@pytest.mark.parametrize("data, key", CONTRACT_CASES, ids=[k for _, k in CONTRACT_CASES])
def test_contract_examples_are_refused_by_name(data, key):
    assert_refused_naming(refusal(data), (key,))


@given(depth=st.integers(1, 3000), closed=st.booleans(), key=st.sampled_from(("name", "vehicle.mass",
                                                                               "controller.eso_gains")))
@example(depth=500, closed=True, key="vehicle.mass")
@example(depth=500, closed=False, key="name")
def test_deeply_nested_toml_is_refused_not_crashed(depth, closed, key):
    section, _, k = key.rpartition(".")
    value = "[" * depth + ("]" * depth if closed else "")
    text = (f"[{section}]\n" if section else "") + f"{k} = {value}\n"
    with pytest.raises(ScenarioError) as ei:
        Scenario.from_toml(text).compile()
    assert len(str(ei.value)) < MAX_MESSAGE
    if closed and depth < 400:  # valid TOML: the refusal is about the key
        assert_refused_naming(ei.value, (key,))


def test_requirements_signal_given_as_a_list_is_refused_by_name():
    with pytest.raises(ScenarioError) as ei:
        Requirements.from_dict({"objective": {"iae": 1.0}, "bound": [{"signal": ["z"], "upper": [[0, 1], [1, 1]]}]})
    assert_refused_naming(ei.value, ("bound[0].signal",))


# --- contracts on particular keys ------------------------------------------------------------


@given(st.integers(0, 2**63 - 1))
@example(2**63 - 1)
@example(2**53 + 1)
@example(0)
def test_any_seed_in_range_is_kept_exactly(seed):
    s = Scenario.from_dict({"sensors": {"seed": seed}})
    assert type(s.sensors.seed) is int and s.sensors.seed == seed
    assert s.compile().seed == seed
    assert Scenario.from_toml(s.to_toml()).sensors.seed == seed


def test_the_largest_seed_runs():
    s = Scenario.from_dict({"sensors": {"seed": 2**63 - 1, "noise_z": 0.01}, "simulation": {"duration": 0.05}})
    outcome(s)
    simulate_batch([s], log="metrics")


@given(st.one_of(st.integers(max_value=-1), st.integers(min_value=2**63)))
@example(2**63)
@example(-1)
def test_a_seed_out_of_range_is_refused(seed):
    assert_refused_naming(refusal({"sensors": {"seed": seed}}), ("sensors.seed",))


@given(st.floats(0.0, 2.0**64).filter(lambda f: f == int(f)))
@example(1e17)
@example(2.0**63)
def test_a_float_seed_is_refused_or_exact(f):
    try:
        s = Scenario.from_dict({"sensors": {"seed": f}})
    except ScenarioError as e:
        assert_refused_naming(e, ("sensors.seed",))
        return
    assert f < 2**63 and s.sensors.seed == int(f) and type(s.sensors.seed) is int


@given(rate=st.floats(1.0, 1e6), frac=st.floats(1e-6, 0.999))
@example(rate=1000.0, frac=0.5)
@example(rate=1.0, frac=0.999)
def test_a_run_shorter_than_one_control_period_is_refused(rate, frac):
    duration = frac / rate
    assume(0.0 < duration < 1.0 / rate)
    err = refusal({"controller": {"rate_hz": rate}, "simulation": {"duration": duration}})
    assert_refused_naming(err, ("simulation.duration",))


def _log_uniform(lo_exp, hi_exp):
    return st.floats(lo_exp, hi_exp).map(lambda e: 10.0**e)


@given(rate=_log_uniform(0, 6), duration=_log_uniform(-3, 5), substeps=st.integers(1, 1000),
       log_every=_log_uniform(0, 9).map(lambda v: max(1, min(10**9, int(v)))))
@example(rate=1e6, duration=1e5, substeps=1, log_every=10**9)
@example(rate=1e6, duration=1e5, substeps=1, log_every=1)
@example(rate=1e4, duration=2000.0, substeps=1, log_every=1)
def test_a_run_too_large_for_the_machine_is_refused_at_compile(rate, duration, substeps, log_every):
    assume(duration <= 1e5)
    data = {"controller": {"rate_hz": rate},
            "simulation": {"duration": duration, "substeps": substeps, "log_every": log_every}}
    try:
        s = Scenario.from_dict(data)
        problem = s.compile()  # compile only: never start (or allocate) such a run here
    except ScenarioError as e:
        assert_refused_naming(e, RUN_SIZE_KEYS)
        steps = duration * rate
        log_bytes = math.ceil(steps / log_every) * engine.NCOL * 8
        if log_bytes > LOG_BYTES_MAX and steps * substeps <= 1e8:
            assert_refused_naming(e, ("simulation.log_every",))
        return
    steps = problem.n_steps * problem.n_sub
    log_bytes = engine.log_rows(problem.n_steps, problem.log_every) * engine.NCOL * 8
    assert steps <= STEP_BUDGET_MAX, f"compiled a run of {steps:.3g} RK4 steps"
    assert log_bytes <= LOG_BYTES_MAX, f"compiled a run whose log needs {log_bytes / 2**30:.3g} GiB"


@given(kf=S.around(2.5e-5), omega_max=S.around(700.0), g=S.around(9.81), excess=st.floats(1.001, 100.0),
       kind=st.sampled_from(tuple(k for k in S.KINDS if k != "off")))
def test_a_closed_loop_vehicle_that_cannot_hover_is_refused(kf, omega_max, g, excess, kind):
    # kind = "off" is exempt: an open-loop drop of a vehicle too heavy to fly is a valid experiment.
    mass = 4.0 * kf * omega_max**2 / g * excess
    assume(mass * g > 4.0 * kf * omega_max**2)
    data = {"vehicle": {"mass": mass, "g": g, "kf": kf, "omega_max": omega_max},
            "disturbances": {"com_coupling": False}, "controller": {"kind": kind},
            "simulation": {"duration": 0.05}}
    assert_refused_naming(refusal(data), ("vehicle.mass",))


@given(alt=st.floats(-1e4, -1e-9), form=st.sampled_from(("constant", "profile")), contact=st.booleans(),
       i=st.integers(0, 2))
def test_an_altitude_set_point_below_ground_is_refused_with_ground_contact(alt, form, contact, i):
    if form == "constant":
        ref, key = {"altitude": alt}, "reference.altitude"
    else:
        knots = [[0.0, 1.0], [0.1, 2.0], [0.2, 3.0]]
        knots[i][1] = alt
        ref, key = {"altitude_profile": knots}, "reference.altitude_profile"  # or ...[i][1]
    data = {"reference": ref, "disturbances": {"ground_contact": contact}, "simulation": {"duration": 0.05}}
    if contact:
        assert_refused_naming(refusal(data), (key,))
    else:
        Scenario.from_dict(data).compile()


@given(key=st.sampled_from(S.GEOMETRY_DERIVED), value=st.floats(0.01, 0.1), via=st.sampled_from(("updated",
                                                                                                    "sweep")))
def test_a_geometry_scenario_updated_with_mass_or_inertia_is_refused_as_a_clash(key, value, via):
    geo = Scenario.from_dict({"vehicle": {"geometry": {}}})
    file_error = refusal({"vehicle": {"geometry": {}, key: value}}, compile_too=False)
    with pytest.raises(ScenarioError) as ei:
        if via == "updated":
            geo.updated({"vehicle": {key: value}})
        else:
            sweep(geo, {f"vehicle.{key}": [value]})
    assert_refused_naming(ei.value, (f"vehicle.{key}",))
    assert str(ei.value) == str(file_error)


# --- batch -----------------------------------------------------------------------------------

POISON = {"initial": {"dphi": 500.0}, "simulation": {"duration": 0.05}}  # diverges at once (dphi)


@st.composite
def batch_members(draw):
    ds = draw(st.lists(S.valid_scenario_dicts(), min_size=1, max_size=4))
    if draw(st.booleans()):
        ds.insert(draw(st.integers(0, len(ds))), POISON)
    members = []
    for d in ds:
        try:
            s = Scenario.from_dict(d)
            s.compile()
        except ScenarioError:
            continue
        members.append(s)
    assume(members)
    return members


@pytest.mark.slow
@scaled(0.5)
@given(batch_members(), st.sampled_from(("full", "decimated", "metrics")), st.integers(1, 7),
       st.one_of(st.none(), st.integers(1, 6)))
def test_a_batch_equals_its_single_runs_bit_for_bit(members, log, decimate, chunk):
    out = simulate_batch(members, log=log, decimate=decimate, chunk=chunk)
    every = {"full": 1, "decimated": decimate, "metrics": 0}[log]
    for i, s in enumerate(members):
        try:
            single = engine.run(s.compile(log_every=every), s)
        except SimulationDiverged as e:
            event("member diverged")
            assert not out.ok[i]
            with pytest.raises(SimulationDiverged) as eb:
                out.result(i)
            assert (eb.value.state_name, eb.value.time) == (e.state_name, e.time)
            assert np.isnan(out.metrics[i]).all()
            continue
        assert out.ok[i], out.failures()
        if log == "metrics":
            assert np.array_equal(out.metrics[i], single.online_metrics, equal_nan=True)
            continue
        assert np.array_equal(out.result(i).data, single.data)
        if log == "full":
            assert out.metrics_of(i) == channel_metrics(single)
            # The contract's form: a scenario that logs every period is its batch member.
            if s.simulation.log_every == 1:
                assert np.array_equal(out.result(i).data, engine.run(s.compile(), s).data)


@given(st.one_of(st.integers(max_value=0), st.floats(allow_nan=True), st.text(max_size=3), st.just([2])))
@example(0)
@example(-1)
@example(2.0)
@example("2")
def test_batch_chunk_must_be_a_positive_int(chunk):
    s = Scenario.from_dict({"simulation": {"duration": 0.05}})
    with pytest.raises(ParameterError) as ei:
        simulate_batch([s, s], log="metrics", chunk=chunk)
    assert S.names_key(str(ei.value), "chunk"), str(ei.value)


# --- requirements ----------------------------------------------------------------------------


@given(S.valid_requirements_dicts())
def test_valid_requirements_are_accepted(d):
    Requirements.from_dict(d)


@given(S.invalid_requirements_dicts())
def test_invalid_requirements_are_refused_naming_the_key(case):
    d, keys = case
    with pytest.raises(ScenarioError) as ei:
        Requirements.from_dict(d)
    assert_refused_naming(ei.value, keys)


# --- the command line ------------------------------------------------------------------------

PNG = b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR"


FILE_KINDS = ("valid", "invalid", "bytes", "utf16", "png", "bad_utf8", "bom", "nested", "text", "empty", "dir",
              "missing")


@st.composite
def scenario_files(draw, kind):
    """(kind, bytes | "dir" | "missing"): what a user might pass as a scenario file."""
    if kind in ("dir", "missing"):
        return kind, kind
    if kind == "valid":
        return kind, S.toml_text(draw(S.valid_scenario_dicts())).encode()
    if kind == "invalid":
        b = draw(S.invalid_scenario_dicts())
        assume(not S.has_none(b.data))
        return kind, S.toml_text(b.data).encode()
    if kind == "bytes":
        return kind, draw(st.binary(max_size=300))
    if kind == "utf16":
        return kind, S.toml_text(draw(S.valid_scenario_dicts())).encode(draw(st.sampled_from(("utf-16",
                                                                                               "utf-16-le"))))
    if kind == "png":
        return kind, PNG + draw(st.binary(max_size=100))
    if kind == "bad_utf8":
        text = S.toml_text(draw(S.valid_scenario_dicts())).encode()
        at = draw(st.integers(0, len(text)))
        return kind, text[:at] + draw(st.sampled_from((b"\xff", b"\xc3", b"\xed\xa0\x80", b"\x80"))) + text[at:]
    if kind == "bom":
        return kind, b"\xef\xbb\xbf" + S.toml_text(draw(S.valid_scenario_dicts())).encode()
    if kind == "nested":
        n = draw(st.integers(1, 3000))
        return kind, ("name = " + "[" * n + "]" * n + "\n").encode()
    if kind == "text":
        return kind, draw(st.text(max_size=200)).encode("utf-8", "surrogatepass")
    return kind, b""


def _snapshot(path: Path):
    if not path.exists():
        return None
    if path.is_file():
        return path.read_bytes()
    return sorted((str(p.relative_to(path)), p.read_bytes() if p.is_file() else None) for p in path.rglob("*"))


@scaled(0.2, minimum=4)
@pytest.mark.parametrize("kind", FILE_KINDS)
@given(data=st.data(), command=st.sampled_from(("check", "simulate")),
       out_kind=st.sampled_from(("new", "existing_dir", "existing_file")))
def test_the_cli_never_shows_a_traceback(kind, data, command, out_kind):
    _, content = data.draw(scenario_files(kind), label="file")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        path = tmp / "scenario.toml"
        if content == "dir":
            path.mkdir()
        elif content != "missing":
            path.write_bytes(content)
        out = tmp / "out"
        if out_kind == "existing_dir":
            out.mkdir()
            (out / "keep.txt").write_text("keep")
        elif out_kind == "existing_file":
            out.write_text("keep")
        before = _snapshot(out)
        argv = (["scenario", "check", str(path)] if command == "check"
                else ["simulate", str(path), "--out", str(out), "--no-figures"])
        stdout, stderr = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            try:
                rc = main(argv)
            except Exception as exc:  # the real CLI would print this as a traceback
                raise AssertionError(f"qmadrc {' '.join(argv[:2])} raised {type(exc).__name__}: "
                                     f"{str(exc)[:300]}") from exc
        note(f"rc={rc} stderr={stderr.getvalue()[:500]!r}")
        assert rc in (0, 2, 3)
        assert "Traceback" not in stderr.getvalue() + stdout.getvalue()
        if kind in ("dir", "missing", "png", "nested", "invalid", "bad_utf8") or (kind == "utf16" and content):
            assert rc == 2, f"a {kind} scenario file was not refused (exit {rc})"
        if command == "simulate":
            if rc == 0:
                assert {"timeseries.csv", "metrics.json", "scenario.toml"} <= {p.name for p in out.iterdir()}
            else:
                assert _snapshot(out) == before, f"exit {rc} changed --out"
                assert not [p for p in tmp.iterdir() if p.name.startswith(".qmadrc-")], "staging left behind"


REQUIREMENT_FILE_KINDS = ("valid", "invalid", "bytes", "nested", "dir", "missing")


@scaled(0.1, minimum=3)
@pytest.mark.parametrize("kind", REQUIREMENT_FILE_KINDS)
@given(data=st.data())
def test_the_cli_assess_never_shows_a_traceback(kind, data):
    if kind == "valid":
        content = S.toml_text(data.draw(S.valid_requirements_dicts(), label="requirements")).encode()
    elif kind == "invalid":
        d, _ = data.draw(S.invalid_requirements_dicts(), label="requirements")
        assume(not S.has_none(d))
        content = S.toml_text(d).encode()
    elif kind == "bytes":
        content = data.draw(st.binary(max_size=200), label="bytes")
    elif kind == "nested":
        n = data.draw(st.integers(1, 3000), label="depth")
        content = ("[[bound]]\nsignal = " + "[" * n + "]" * n + "\n").encode()
    else:
        content = kind
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "requirements.toml"
        if content == "dir":
            path.mkdir()
        elif content != "missing":
            path.write_bytes(content)
        argv = ["assess", "--requirements", str(path)]
        stdout, stderr = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            try:
                rc = main(argv)
            except Exception as exc:  # the real CLI would print this as a traceback
                raise AssertionError(f"qmadrc assess raised {type(exc).__name__}: {str(exc)[:300]}") from exc
        note(f"rc={rc} stderr={stderr.getvalue()[:500]!r}")
        assert rc in (0, 2, 3, 4)
        assert "Traceback" not in stderr.getvalue() + stdout.getvalue()
        if kind in ("invalid", "nested", "dir", "missing"):
            assert rc == 2, f"a {kind} requirements file was not refused (exit {rc})"
