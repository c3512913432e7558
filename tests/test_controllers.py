"""Controller kinds: each owns its keys, packing, captions and studies (the contract of
qmadrc.controllers.base); a user's kind registers from their own file (qmadrc.controllers.register,
load_plugin, [controller] plugin); every registered kind runs, batches and draws (conformance);
the PID baseline's behaviour; the controller's model of the vehicle apart from the true vehicle."""

from __future__ import annotations

import dataclasses
import pickle
import shutil
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from qmadrc import _layout as L
from qmadrc import analysis, controllers, engine, plots
from qmadrc.controllers import base
from qmadrc.errors import ScenarioError
from qmadrc.fields import Key, number
from qmadrc.batch import simulate_batch, sweep
from qmadrc.metrics import channel_metrics
from qmadrc.scenario import Controller, ControllerModel, Scenario, fig5, paper, show_toml

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "controllers" / "my_pd.py"
NEEDS_KERNEL = pytest.mark.skipif(not hasattr(engine, "kernel_for"),
                                  reason="the compiled plug-in path (engine.kernel_for) is not in this tree yet")


@pytest.fixture
def registry():
    """The registry as it was before the test: registrations are process-wide."""
    reg, kinds, plugins = dict(controllers.REGISTRY), dict(controllers.KINDS), dict(controllers._PLUGINS)
    yield controllers
    for d, saved in ((controllers.REGISTRY, reg), (controllers.KINDS, kinds), (controllers._PLUGINS, plugins)):
        d.clear()
        d.update(saved)


@pytest.fixture
def my_pd(registry, tmp_path):
    """The example plug-in, loaded from a copy (its numba cache stays out of the repository)."""
    path = tmp_path / "plugins" / "my_pd.py"
    path.parent.mkdir()
    shutil.copy(EXAMPLE, path)
    return registry.load_plugin(path)


@njit
def _command(C, XC, xh, ym, r, dr, ib, Pn, Tc, U):
    for i in range(4):
        U[i] = 0.0


@njit
def _log(XC, out):
    out[0] = XC[0, 0]


def _kind(**changes):
    """A minimal valid plug-in module, with ``changes`` (None: the attribute removed)."""
    m = types.ModuleType("test_kind")
    attrs = dict(NAME="test_kind", KEYS=[], pack=lambda c, C: None, command=_command, describe=lambda c, chs: "T",
                 gains=lambda c, chs: "", SUPPORTS=frozenset())
    attrs.update(changes)
    for k, v in attrs.items():
        if v is not None:
            setattr(m, k, v)
    return m


# --- per-kind configuration -------------------------------------------------------------


def test_a_key_of_another_kind_is_refused_naming_the_key_and_its_kinds():
    with pytest.raises(ScenarioError, match=r"controller\.ki is a key of kind 'pid', not of 'adrc'"):
        Scenario.from_toml("[controller]\nki = 1.0\n")
    with pytest.raises(ScenarioError, match=r"controller\.open_loop_U is a key of kind 'off', not of 'pid'"):
        paper().updated({"controller": {"kind": "pid", "open_loop_U": [0, 0, 0, 0]}})
    with pytest.raises(ScenarioError, match=r"controller\.kp is a key of kinds 'pd', 'adrc', 'pid', not of 'off'"):
        fig5().updated({"controller": {"kp": 1.0}})
    with pytest.raises(ScenarioError, match=r"controller\.ki is a key of kind 'pid', not of 'adrc'"):
        Controller(ki={"roll": 1.0, "pitch": 1.0, "yaw": 1.0, "altitude": 1.0})
    with pytest.raises(ScenarioError, match=r"unknown key\(s\) controller\.nope; allowed in \[controller\]: "
                                            r"bhat_ground_effect, .*model, open_loop_U, plugin"):
        fig5().updated({"controller": {"nope": 1.0}})


@pytest.mark.parametrize("kind", ["off", "pd", "adrc", "pid"])
def test_a_scenario_writes_only_its_kinds_keys_and_reads_them_back(kind):
    s = paper().updated({"controller": {"kind": kind}})
    own = {k.name for k in controllers.get(kind).KEYS if k.writes is None}
    common = {k.name for k in base.COMMON_KEYS if k.writes is None}
    assert set(s.to_dict()["controller"]) == {"kind"} | common | own
    assert {f.name for f in dataclasses.fields(s.controller)} == {"kind", "model"} | common | own
    assert Scenario.from_toml(s.to_toml()) == s
    text = show_toml(s)
    shown = text[text.index("[controller]"):text.index("[reference]")]
    for other in {k.name for m in controllers.BUILTIN for k in m.KEYS if k.writes is None} - own:
        assert f"\n{other} = " not in shown and f"[controller.{other}]" not in shown, other


def test_changing_the_kind_keeps_the_keys_both_have_and_drops_the_others():
    pid = paper().updated({"controller": {"kind": "pid", "kp": {"roll": 50.0}, "ki": 2.0}})
    adrc = pid.updated({"controller": {"kind": "adrc"}})
    assert adrc.controller.kp["roll"] == 50.0 and not hasattr(adrc.controller, "ki")
    again = adrc.updated({"controller": {"kind": "pid"}})
    assert again.controller.ki == Controller(kind="pid").ki  # the default, not pid's 2.0
    # dataclasses.replace changes the kind the same way (the old kind's own keys stay behind).
    assert dataclasses.replace(pid.controller, kind="adrc") == adrc.controller
    assert dataclasses.replace(adrc.controller, kind="off").open_loop_U == (19.62, 0.0, 0.0, 0.0)
    assert pickle.loads(pickle.dumps(pid)) == pid
    assert isinstance(pid.controller, Controller) and type(pid.controller) is not type(adrc.controller)


def test_every_shipped_scenario_loads_and_round_trips():
    files = sorted((ROOT / "examples").glob("*.toml")) + sorted((ROOT / "src" / "qmadrc" / "config" / "data").glob("*.toml"))
    scenarios = [f for f in files if not f.name.startswith(("campaign", "requirements"))]
    assert len(scenarios) >= 7
    for f in scenarios:
        s = Scenario.load(f)
        assert Scenario.from_toml(s.to_toml()) == s, f
    from qmadrc.campaign import Campaign

    for f in files:
        if f.name.startswith("campaign"):
            Campaign.from_toml(f.read_text())


# --- captions and studies ------------------------------------------------------------------


def test_captions_are_the_kinds_own_words():
    cases = {
        "adrc": "ADRC (ZOH ESO, 1000 Hz); roll gains ESO p1, p2, p3 = 29.5659, 2907, 3000, kp = 90.3979, "
                "kd = 19.6321 (Table 2 gains)",
        "pd": "PD without observer (1000 Hz); roll gains kp = 90.3979, kd = 19.6321 (Table 2 PD gains)",
        "pid": "PID with anti-windup, without observer (1000 Hz); roll gains kp = 90.3979, kd = 19.6321, "
               "ki 177.47 (Table 2 PD gains)",
        "off": "no controller (open loop, U1..U4 = 19.62 N, 0 N, 0 N, 0 N m)",
    }
    for kind, text in cases.items():
        s = paper().updated({"controller": {"kind": kind}})
        assert plots.describe(s, "roll") == f"scenario 'paper': {text}; disturbances: drag, ground effect " \
                                             f"(rho 8.6), wind, CoM coupling; ideal sensors.", kind
    assert plots.describe(fig5()).startswith("scenario 'fig5': no controller (open loop, U1..U4 = 18.639 N")
    assert plots._gains(fig5().controller, ["roll"]) == ""


def test_a_plugins_figures_carry_its_own_caption(my_pd):
    s = paper().updated({"controller": {"kind": "my_pd", "kp": {"roll": 80.0}}})
    text = plots.describe(s, "roll")
    assert "my PD, a plug-in (1000 Hz); roll gains kp = 80, kd = 19.6321 (not Table 2's PD gains)" in text
    assert "open loop" not in text
    model = s.updated({"controller": {"model": {"mass": 2.2}}})
    assert "the controller's model differs: mass 2.2 (true 2)" in plots.describe(model)


def test_studies_refuse_a_kind_they_do_not_support_by_name():
    with pytest.raises(ScenarioError, match=r"the frequency analysis does not support controller.kind = 'off' "
                                            r"\(it supports no study\); the kinds it supports: \['pd', 'adrc', 'pid'\]"):
        analysis.loops(fig5())
    with pytest.raises(ScenarioError, match="roll-pitch coupling analysis .* not controller.kind = 'pd'"):
        analysis.roll_pitch_closed_loop(paper().updated({"controller": {"kind": "pd"}}), 100.0)
    assert analysis.kinds() == ["pd", "adrc", "pid"]
    assert analysis.observer_law(paper()) and not analysis.observer_law(paper().updated({"controller": {"kind": "pid"}}))


def test_the_tuner_refuses_a_kind_without_tuning():
    from qmadrc.requirements import Requirements
    from qmadrc.tuning import DesignSpace, Problem

    with pytest.raises(ScenarioError, match=r"tuning does not support controller.kind = 'pid' \(it supports "
                                            r"\['analysis'\]\); the kinds it supports: \['adrc'\]"):
        Problem(paper().updated({"controller": {"kind": "pid"}}), Requirements.load("paper"), DesignSpace.make())


def test_a_plugins_analysis_is_the_built_in_pds(my_pd):
    s = paper().updated({"controller": {"kind": "pd", "kp": {"pitch": 60.0}}})
    mine = s.updated({"controller": {"kind": "my_pd"}})
    assert analysis.all_margins(mine) == analysis.all_margins(s)


# --- registering a kind -------------------------------------------------------------------


@pytest.mark.parametrize("changes, message", [
    ({"command": None}, r"misses command \(the contract"),
    ({"NAME": "adrc"}, r"NAME = 'adrc' is already a built-in kind"),
    ({"NAME": "my kind"}, r"NAME = 'my kind': must be a str, a Python identifier"),
    ({"command": _command.py_func}, r"command must be compiled with numba.njit"),
    ({"command": njit(lambda C, XC, xh, y, x, r, dr, ib, Pn, Tc, U: None)},
     r"takes 11 arguments; the contract's is command\(C, XC, xh, ym, r, dr, ib, Pn, Tc, U\)"),
    ({"KEYS": [Key("rate_hz", 1.0, lambda k, v, cur: number(k, v))]}, r"KEYS has \['rate_hz'\]: common to every"),
    ({"KEYS": [Key("plugin", 1.0, lambda k, v, cur: v)]}, r"KEYS has \['plugin'\]"),
    ({"KEYS": ["kp"]}, r"KEYS must be a list of qmadrc.fields.Key"),
    ({"COLUMNS": ("a", "b", "c", "d", "e"), "log": _log}, r"COLUMNS has 5 names; a kind logs at most NEXTRA = 4"),
    ({"COLUMNS": ("a",)}, r"has COLUMNS but no log\(XC, out\)"),
    ({"COLUMNS": ("z",), "log": _log}, r"COLUMNS \['z'\]: names must be new and distinct, \['z'\] is taken"),
    ({"SUPPORTS": frozenset({"flying"})}, r"SUPPORTS = frozenset\(\{'flying'\}\): must be a frozenset of"),
    ({"SUPPORTS": frozenset({"tuning"})}, r"SUPPORTS tuning, which tunes kp and kd: KEYS must include"),
    ({"SUPPORTS": frozenset({"analysis"})}, r"SUPPORTS analysis, which needs law\(config, channel\)"),
])
def test_register_refuses_a_module_off_the_contract_naming_what_is_wrong(registry, changes, message):
    with pytest.raises(ScenarioError, match=message):
        registry.register(_kind(**changes))
    assert "test_kind" not in registry.REGISTRY


def test_register_assigns_unique_codes_from_100_and_the_kind_is_selectable(registry):
    a = registry.register(_kind(NAME="kind_a", KEYS=[Key("gain", 2.0, lambda k, v, cur: number(k, v, 0.0, 9.0),
                                                          check=lambda k, v: number(k, v, 0.0, 9.0))]))
    b = registry.register(_kind(NAME="kind_b", COLUMNS=("extra",), log=_log))
    assert (a.CODE, b.CODE) == (100, 101) and engine.KINDS["kind_a"] == 100
    assert registry.register(a) is a and a.CODE == 100  # again: nothing changes
    with pytest.raises(ScenarioError, match=r"NAME = 'kind_a' is already the plug-in"):
        registry.register(_kind(NAME="kind_a"))
    s = paper().updated({"controller": {"kind": "kind_a", "gain": 3.0}})
    assert s.controller.gain == 3.0 and Scenario.from_toml(s.to_toml()) == s
    with pytest.raises(ScenarioError, match=r"controller\.gain = 10"):
        s.updated({"controller": {"gain": 10.0}})
    with pytest.raises(ScenarioError, match=r"controller\.gain is a key of kind 'kind_a', not of 'pd'"):
        paper().updated({"controller": {"kind": "pd", "gain": 3.0}})
    assert s.compile(log_every=0).C[base.C_KIND] == 100
    assert engine.columns("kind_b")[-1] == "extra" and engine.columns(b.CODE)[-1] == "extra"  # (a batch: codes)
    assert "kind_a (gain)" in show_toml(paper())
    assert plots.describe(s).startswith("scenario 'paper': T;")


# --- plug-ins from files -------------------------------------------------------------------


def test_load_plugin_imports_a_file_once_and_names_its_errors(registry, tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    path = tmp_path / "a" / "my_pd.py"
    shutil.copy(EXAMPLE, path)
    m = registry.load_plugin(path)
    assert m.NAME == "my_pd" and m.CODE >= 100 and registry.load_plugin(tmp_path / "b" / ".." / "a" / "my_pd.py") is m
    assert sys.modules[m.__name__] is m and m.__name__ != "my_pd"
    with pytest.raises(ScenarioError, match=r"controller\.plugin = '.*nothere\.py': no such file"):
        registry.load_plugin(tmp_path / "nothere.py")
    bad = tmp_path / "bad.py"
    bad.write_text("import numpy\nraise RuntimeError('my bug')\n")
    with pytest.raises(ScenarioError, match=r"controller\.plugin = '.*bad\.py': the file fails to import: "
                                            r"RuntimeError: my bug"):
        registry.load_plugin(bad)
    half = tmp_path / "half.py"
    half.write_text("NAME = 'half'\n")
    with pytest.raises(ScenarioError, match=r"controller\.plugin = '.*half\.py': controller plug-in .*half\.py: "
                                            r"misses KEYS, pack, command"):
        registry.load_plugin(half)
    # A file of the same name elsewhere is another module; taking the same NAME, it is refused,
    # naming the file that has it.
    twin = tmp_path / "b" / "my_pd.py"
    shutil.copy(EXAMPLE, twin)
    with pytest.raises(ScenarioError, match=r"NAME = 'my_pd' is already the plug-in .*/a/my_pd\.py"):
        registry.load_plugin(twin)


def test_a_scenario_names_its_plugin_relative_to_its_file_and_saves_it_findable(my_pd, tmp_path, monkeypatch):
    registry = controllers
    # A fresh registry: the file's kind is loaded from the scenario.
    controllers.REGISTRY.pop("my_pd")
    controllers.KINDS.pop("my_pd")
    folder = tmp_path / "plugins"
    (folder / "run.toml").write_text('[controller]\nkind = "my_pd"\nplugin = "my_pd.py"\nkp = {roll = 70.0}\n')
    s = Scenario.load(folder / "run.toml")
    assert s.controller.kind == "my_pd" and s.controller.kp["roll"] == 70.0 and "my_pd" in registry.REGISTRY
    # From a string: relative to the current directory.
    monkeypatch.chdir(folder)
    assert Scenario.from_toml('[controller]\nplugin = "my_pd.py"\n').controller.kind == "my_pd"
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ScenarioError, match=r"<string>: controller\.plugin = 'my_pd\.py': no such file"):
        Scenario.from_toml('[controller]\nkind = "my_pd"\nplugin = "my_pd.py"\n')
    with pytest.raises(ScenarioError, match=r"controller\.plugin = 'sub/x\.py' \(.*plugins/sub/x\.py\): no such file"):
        Scenario.from_toml('[controller]\nplugin = "sub/x.py"\n', folder=folder)
    with pytest.raises(ScenarioError, match=r"controller\.plugin = 'my_pd\.py' defines kind 'my_pd', but "
                                            r"controller\.kind = 'pd': set controller\.kind = 'my_pd'"):
        Scenario.from_toml('[controller]\nkind = "pd"\nplugin = "my_pd.py"\n', folder=folder)
    with pytest.raises(ScenarioError, match=r"controller\.plugin must be the path of a Python file"):
        Scenario.from_toml('[controller]\nplugin = 3\n')
    # Saved elsewhere, the file still finds its plug-in (its absolute path is written).
    out = tmp_path / "elsewhere" / "saved.toml"
    out.parent.mkdir()
    s.save(out)
    assert f'plugin = "{(folder / "my_pd.py").resolve()}"' in out.read_text()
    assert Scenario.load(out) == s


def test_a_module_registered_from_python_is_the_one_its_saved_scenario_loads(registry, tmp_path):
    import importlib.util

    path = tmp_path / "mine.py"
    shutil.copy(EXAMPLE, path)
    spec = importlib.util.spec_from_file_location("mine", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    registry.register(module)
    s = paper().updated({"controller": {"kind": "my_pd", "kp": 50.0}})
    s.save(tmp_path / "s.toml")
    assert Scenario.load(tmp_path / "s.toml") == s and registry.load_plugin(path) is module


def test_a_plugin_scenario_unpickles_in_a_fresh_process(my_pd, tmp_path):
    # A campaign's worker processes receive scenarios pickled: the plug-in is loaded there too.
    s = paper().updated({"controller": {"kind": "my_pd", "kd": {"yaw": 12.0}}})
    blob = tmp_path / "s.pickle"
    blob.write_bytes(pickle.dumps(s))
    code = ("import pickle, sys; s = pickle.loads(open(sys.argv[1], 'rb').read()); "
            "print(s.controller.kind, s.controller.kd['yaw'], type(s.controller).__qualname__)")
    out = subprocess.run([sys.executable, "-c", code, str(blob)], capture_output=True, text=True, check=True,
                         env={**__import__("os").environ, "PYTHONPATH": str(ROOT / "src")})
    assert out.stdout.split() == ["my_pd", "12.0", "Controller"]


# --- conformance: every registered kind runs, batches and draws ---------------------------


def _kinds():
    return [m.NAME for m in controllers.BUILTIN] + [pytest.param("my_pd", marks=NEEDS_KERNEL)]


def test_the_example_follows_the_contract_and_packs_the_built_in_pds_block(my_pd):
    s = paper().updated({"controller": {"kind": "pd", "kp": {"roll": 70.0}, "kd": 15.0}})
    a, b = s.compile(log_every=0).C, s.updated({"controller": {"kind": "my_pd"}}).compile(log_every=0).C
    assert a[base.C_KIND] == 1 and b[base.C_KIND] == my_pd.CODE
    a[base.C_KIND] = b[base.C_KIND] = 0
    assert np.array_equal(a, b)


@pytest.mark.slow
@pytest.mark.parametrize("kind", _kinds())
def test_every_registered_kind_runs_batches_and_draws(my_pd, kind, tmp_path):
    s = paper().updated({"controller": {"kind": kind}, "simulation": {"duration": 0.5}})
    r = engine.run(s.compile(), s)
    assert r.columns == engine.columns(kind) and np.isfinite(r.data).all()
    out = engine_batch([s, paper().updated({"simulation": {"duration": 0.5}}), s])
    for i in (0, 2):
        assert np.array_equal(out.result(i).data, r.data)
    for ch in ("roll", "altitude"):
        fig = plots.fig_state(r, ch)
        fig.savefig(tmp_path / f"{kind}_{ch}.png")
        assert (tmp_path / f"{kind}_{ch}.png").stat().st_size > 10_000
    plots.fig_overview(r).savefig(tmp_path / f"{kind}.png")
    assert controllers.get(kind).describe(s.controller, ["roll"]) in plots.describe(s, "roll")


def engine_batch(members):
    from qmadrc.batch import simulate_batch

    return simulate_batch(members, log="full")


@NEEDS_KERNEL
def test_the_example_plugin_gives_the_built_in_pds_log_bit_for_bit(my_pd):
    s = paper().updated({"controller": {"kind": "pd", "kp": {"roll": 70.0}}, "simulation": {"duration": 2.0},
                         "sensors": {"noise_phi": 0.002, "noise_z": 0.01, "seed": 3}})
    mine = s.updated({"controller": {"kind": "my_pd"}})
    a, b = engine.run(s.compile(), s), engine.run(mine.compile(), mine)
    assert a.columns == b.columns and np.array_equal(a.data, b.data)
    out = engine_batch([mine, s])
    assert np.array_equal(out.result(0).data, a.data) and np.array_equal(out.result(1).data, a.data)


@pytest.mark.slow
def test_a_users_controller_from_its_own_file_flies_a_campaign_as_the_built_in_pd(tmp_path, registry):
    """The plug-in named in a campaign file's [base] (a path relative to the campaign file) runs in
    every member: its samples are the built-in PD's campaign's, number for number."""
    from qmadrc.campaign import Campaign, run as run_campaign

    shutil.copy(EXAMPLE, tmp_path / "my_pd.py")
    text = """
[campaign]
name = "plug"
samples = 6
seed = 4
chunk = 3
[base]
controller = {{ {controller} }}
simulation = {{ duration = 1.5 }}
sensors = {{ noise_z = 0.01 }}
[[parameter]]
key = "vehicle.mass"
distribution = "uniform"
low = 1.8
high = 2.4
"""
    (tmp_path / "c.toml").write_text(text.format(controller='plugin = "my_pd.py"'))
    mine = run_campaign(Campaign.load(tmp_path / "c.toml"), workers=1)
    builtin = run_campaign(Campaign.from_toml(text.format(controller='kind = "pd"')), workers=1)
    assert mine.campaign.base.controller.kind == "my_pd"
    assert (mine.status == builtin.status).all() and np.array_equal(mine.metrics, builtin.metrics, equal_nan=True)


QUIET = {"disturbances": {"wind": False, "drag": False, "com_coupling": False, "ground_effect": False}}


def run(s):
    return engine.run(s.compile(), s)


# --- PID -----------------------------------------------------------------------------------


def test_pid_from_toml_logs_its_integrators_and_reads_back():
    s = Scenario.from_toml("[controller]\nkind = 'pid'\nki = {altitude = 5.0}\nanti_windup_time = 0.5\n"
                           "[simulation]\nduration = 2.0\n")
    assert s.controller.ki["altitude"] == 5.0 and s.controller.anti_windup_time["roll"] == 0.5
    assert Scenario.from_toml(s.to_toml()) == s
    r = run(s)
    assert r.columns[-4:] == ("int_phi", "int_theta", "int_psi", "int_z")
    # The integrator is ki times the integral of the tracking error while nothing saturates
    # (the back-calculation term is zero then): check it against the logged error.
    e = r["z_ref"] - r["z"]
    sat = np.abs(r["U1"] - r["U1_cmd"]) > 1e-12
    k = np.argmax(sat) if sat.any() else len(e)
    if k > 10:
        integral = 5.0 * np.concatenate([[0.0], np.cumsum(e[:k - 1]) * 1e-3])
        assert r["int_z"][:k] == pytest.approx(integral, rel=1e-9, abs=1e-12)


def test_pid_removes_the_steady_error_of_a_constant_disturbance_that_pd_leaves():
    # A constant downward push on z (wind alpha) that the PD's gravity feed-forward does not know.
    base = paper().updated({**QUIET, "disturbances": {**QUIET["disturbances"], "wind": True,
                                                      "wind_alpha": [0, 0, 0, -2.0, 0, 0], "wind_beta": 0.0},
                            "reference": {"altitude": 2.0, "roll_deg": 0, "pitch_deg": 0, "yaw_deg": 0},
                            "simulation": {"duration": 20.0}})
    kp, kd = base.controller.kp["altitude"], base.controller.kd["altitude"]
    pd = channel_metrics(run(base.updated({"controller": {"kind": "pd"}})))["altitude"]
    pid = channel_metrics(run(base.updated({"controller": {"kind": "pid"}})))["altitude"]
    # PD: the disturbance -2 m/s^2 balances kp e: e = 2 / kp exactly at rest (mean over the last 2 s).
    assert pd["steady_state_error"] == pytest.approx(2.0 / kp, rel=0.02)
    assert abs(pid["steady_state_error"]) < 0.02 * 2.0 / kp
    assert kd > 0


def test_pid_anti_windup_limits_the_overshoot_of_a_saturated_climb():
    s = paper().updated({**QUIET, "reference": {"altitude": 20.0, "roll_deg": 0, "pitch_deg": 0, "yaw_deg": 0},
                         "controller": {"kind": "pid", "ki": {"altitude": 8.0}},
                         "simulation": {"duration": 15.0}})
    with_aw = channel_metrics(run(s))["altitude"]["overshoot_pct"]
    without = channel_metrics(run(s.updated({"controller": {"anti_windup_time": 1e4}})))["altitude"]["overshoot_pct"]
    assert without > 2.0 * with_aw and without > 5.0


@pytest.mark.slow
def test_pid_in_a_batch_equals_its_single_runs_and_mixes_with_other_kinds():
    members = [paper().updated({"controller": {"kind": k}, "simulation": {"duration": 0.5}})
               for k in ("pid", "adrc", "pd", "pid")]
    out = simulate_batch(members, log="full")
    for i, m in enumerate(members):
        single = run(m)
        got = out.result(i)
        assert got.columns == single.columns
        assert np.array_equal(got.data, single.data)


@pytest.mark.slow
def test_pid_figures_are_drawn(tmp_path):
    from qmadrc import plots
    from qmadrc.scenario import fig5

    s = paper().updated({"controller": {"kind": "pid"}, "simulation": {"duration": 1.0}})
    b = fig5().updated({"simulation": {"duration": 1.0}})
    paths = plots.paper_figures(run(s), run(b), tmp_path)
    assert len(paths) == 15 and all(p.stat().st_size > 10_000 for p in paths)


def test_a_kind_is_its_module_plus_its_registration():
    from qmadrc.scenario import controller_table

    for name, mod in controllers.REGISTRY.items():
        assert mod.NAME == name and engine.KINDS[name] == mod.CODE
        assert callable(mod.pack) and callable(mod.command)
        assert callable(mod.describe) and callable(mod.gains) and mod.SUPPORTS <= controllers.STUDIES
        assert [k.name for k in controller_table(name).keys] == ["kind"] + [
            k.name for k in controllers.COMMON_KEYS + list(mod.KEYS)]
    assert len(set(engine.KINDS.values())) == len(engine.KINDS)


# --- the controller's model ----------------------------------------------------------------


def test_a_mass_sweep_changes_the_true_vehicle_only():
    base = paper().updated({"simulation": {"duration": 6.0}})
    members = sweep(base, {"vehicle.mass": [2.0, 2.5]})
    cps = [m.compile() for m in members]
    # The observer's input gain comes from the model: the same 1/m in both members ...
    assert cps[0].Pn[L.INV_M] == cps[1].Pn[L.INV_M] == 1.0 / 2.0
    # ... while the plants differ.
    assert cps[1].P[L.M] == 2.5 and cps[0].P[L.M] == 2.0
    out = simulate_batch(members, log="metrics")
    iae = out.metric("altitude", "iae")
    assert iae[1] > 1.02 * iae[0]  # a heavier vehicle than the controller believes tracks worse
    # A controller that knew the new mass (the model named in the sweep) tracks better again.
    told = sweep(base, {"vehicle.mass": [2.5], "controller.model.mass": [2.5]})
    assert told[0].compile().Pn[L.INV_M] == 1.0 / 2.5
    assert simulate_batch(told, log="metrics").metric("altitude", "iae")[0] < iae[1]


def test_the_model_follows_a_files_vehicle_unless_the_file_sets_it():
    s = Scenario.from_toml("[vehicle]\nmass = 2.4\n")
    assert s.controller.model is None and s.model.vehicle.mass == 2.4
    m = Scenario.from_toml("[vehicle]\nmass = 2.4\n[controller.model]\nmass = 2.0\nIxx = 0.02\n")
    assert m.model.vehicle.mass == 2.0 and m.model.vehicle.Ixx == 0.02 and m.vehicle.mass == 2.4
    cp = m.compile()
    assert cp.Pn[L.A1 + 5] == pytest.approx(m.vehicle.arm_length / 0.02)  # roll gain l / Ixx of the model
    assert cp.P[L.A1 + 5] == pytest.approx(m.vehicle.arm_length / m.vehicle.Ixx)
    assert Scenario.from_toml(m.to_toml()) == m
    with pytest.raises(ScenarioError, match="controller.model.mass"):
        Scenario.from_toml("[controller.model]\nmass = -1\n")
    with pytest.raises(ScenarioError, match=r"controller\.model\.wrong"):
        Scenario.from_toml("[controller.model]\nwrong = 1\n")


def test_pinned_model_equal_to_the_vehicle_gives_the_same_run_bit_for_bit():
    s = paper().updated({"simulation": {"duration": 1.0}})
    assert np.array_equal(run(s).data, run(s.pinned()).data)
    assert s.pinned().controller.model == ControllerModel.of(s.vehicle, s.disturbances)


def test_pd_gravity_feed_forward_comes_from_the_model():
    s = paper().updated({**QUIET, "controller": {"kind": "pd"}, "reference": {"altitude": 1.0},
                         "simulation": {"duration": 15.0}})
    kp = s.controller.kp["altitude"]
    off = s.pinned().updated({"controller": {"model": {"g": 9.31}}})  # believes 0.5 m/s^2 less gravity
    e_true = channel_metrics(run(s))["altitude"]["steady_state_error"]
    e_off = channel_metrics(run(off))["altitude"]["steady_state_error"]
    assert abs(e_true) < 1e-4
    # At rest kp e = the gravity the model leaves out, scaled by the mass ratio of nothing: 0.5 / kp.
    assert e_off == pytest.approx(0.5 / kp, rel=0.02)
