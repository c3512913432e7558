"""The architecture's rules: one channel table and one key table per section drive the columns,
the metrics and `scenario show`; each packed block is laid out by its declaration (its kinds of
slot are what the code writes); no module uses another's private names; no import cycle."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest

from qmadrc import _layout as L
from qmadrc import channels, controllers, engine
from qmadrc.errors import ScenarioError
from qmadrc.scenario import Scenario, paper, show_toml

# --- tables -------------------------------------------------------------------------------


def test_one_channel_table_drives_the_logged_columns_and_metrics():
    from qmadrc.metrics import CHANNEL_SIGNALS

    assert engine.CHANNELS == channels.NAMES
    for c in channels.CHANNELS:
        assert f"{c.symbol}_hat" in engine.COL and f"f_{c.symbol}_true" in engine.COL
        assert CHANNEL_SIGNALS[c.name][0] == c.symbol and CHANNEL_SIGNALS[c.name][-1] == c.input_name
        assert L.STATE_NAMES[c.state] == c.symbol


def test_scenario_show_lists_every_key_of_every_table():
    from qmadrc.scenario import controller_table

    for kind in controllers.REGISTRY:  # the keys of the scenario's kind
        text = show_toml(paper().updated({"controller": {"kind": kind}}))
        for k in controller_table(kind).keys:
            assert (f"\n{k.name} = " in text) or (f"[controller.{k.name}]" in text) or (f"# {k.name} = " in text), k
    text = show_toml(paper())
    assert "# other kinds, each with its own keys: off (open_loop_U); pd (kp, kd); pid (kp, kd, ki," in text
    from qmadrc.scenario import _SECTIONS

    for name, (table, _, _) in _SECTIONS.items():
        for k in table.keys:
            present = f"\n{k.name} = " in text or f"# {k.name} = " in text or k.name.endswith("_profile")
            assert present, f"{name}.{k.name}"


def test_python_construction_of_a_controller_validates_like_toml():
    from qmadrc.scenario import Controller

    with pytest.raises(ScenarioError, match="controller.kind"):
        Controller(kind=["adrc"])
    with pytest.raises(ScenarioError, match=r"controller.ki.altitude"):
        Controller(kind="pid", ki={"roll": 1.0, "pitch": 1.0, "yaw": 1.0, "altitude": -1.0})
    c = Controller(kind="pid")
    assert c.ki["roll"] == pytest.approx(round(90.3979 * 19.6321 / 10, 4))
    assert math.isfinite(c.anti_windup_time["z" if False else "altitude"])


def test_captions_name_the_pid_and_a_model_that_differs_from_the_vehicle():
    from qmadrc import plots

    s = Scenario.from_toml("[controller]\nkind = 'pid'\n[controller.model]\nmass = 2.2\n[simulation]\nduration = 0.2\n")
    text = plots.describe(s, "altitude")
    assert "PID with anti-windup" in text and "ki 10.057" in text
    assert "the controller's model differs: mass 2.2 (true 2)" in text
    assert "open loop" not in text


def test_derive_gives_the_plain_python_formulas_bit_for_bit():
    # Bit for bit, not approximately: a last-bit change in a derived term moves a tuner's path.
    from qmadrc.disturbances import Disturbances, GroundEffect, Wind
    from qmadrc.params import Vehicle
    from qmadrc.plant import pack

    v = Vehicle(mass=2.3, Ixx=0.021, Iyy=0.019, Izz=0.04, z_G=0.11, rotor_radius=0.2)
    d = Disturbances(ground_effect=GroundEffect(rho=7.3), wind=Wind(beta=[1.0, 0.5, 0.2, 1.5, 0.3, 0.1], phase=0.0))
    P = pack(v, d)
    assert P[L.A1:L.A1 + 8].tolist() == list(v.a)
    assert P[L.GE_ZSTAR2] == 7.3 * 0.2**2 / 16.0
    c = v.mass * v.z_G**2
    assert (P[L.INV_DET1], P[L.INV_DET2]) == (1.0 / (1.0 + c), 1.0 / (1.0 - c))
    assert (P[L.INV_M], P[L.INV_KF], P[L.INV_KM]) == (1.0 / v.mass, 1.0 / v.kf, 1.0 / v.km)
    assert P[L.WIND_BC:L.WIND_BC + 6].tolist() == list(d.wind.beta) and not P[L.WIND_BS:L.WIND_BS + 6].any()


@pytest.mark.parametrize("preset", ["paper", "pick_and_place", "mission_square", "revolute_arm_grasp"])
def test_the_plant_layouts_kinds_are_what_the_code_writes(preset):
    """The declaration says which slots plant.derive computes ("derived") and which a kernel
    writes while it runs ("state"): poisoned, derive writes every derived slot and no other, and a
    packed vector holds every declared slot (SIZE, then the arm's program)."""
    from qmadrc import plant
    from qmadrc.scenario import PRESETS

    s = PRESETS[preset]()
    P = s.compile().P
    assert len(P) >= L.SIZE and sum(slot.size for slot in L.PLANT) == L.SIZE
    span = {slot.kind: [] for slot in L.PLANT}
    for slot in L.PLANT:
        span[slot.kind] += range(L.INDEX[slot.name], L.INDEX[slot.name] + slot.size)
    Q = P.copy()
    Q[span["derived"]] = np.nan
    plant.derive(Q)
    assert np.array_equal(Q[span["derived"]], P[span["derived"]], equal_nan=False)  # written, as packing did
    untouched = span["primary"] + span["state"]
    assert np.array_equal(Q[untouched], P[untouched], equal_nan=True)
    assert np.array_equal(Q[L.SIZE:], P[L.SIZE:], equal_nan=True)  # the arm's program
    assert "| 0 | `M` | kg | primary | real | `vehicle.mass` | mass |" in L.table()


def test_the_layout_document_is_generated_from_the_declarations():
    """docs/layout.md is what the slot declarations print (regenerate it with
    ``python -m qmadrc._layout > docs/layout.md`` after changing a block)."""
    doc = (Path(__file__).resolve().parents[1] / "docs" / "layout.md").read_text()
    assert doc == L.document()
    from qmadrc.controllers import base

    assert base.C_SIZE == sum(s.size for s in L.CONTROL) and f"`C_SIZE` = {base.C_SIZE}" in doc
    assert f"| {base.C_MIS_PHI}..{base.C_MIS_PHI + 8} | `MIS_PHI` |" in doc
    # every source a slot names exists on the objects packed
    from qmadrc.disturbances import Disturbances
    from qmadrc.params import Vehicle

    P = np.zeros(L.SIZE)
    L.pack_sources(P, L.PLANT, {"vehicle": Vehicle(), "disturbances": Disturbances()})
    assert P[L.M] == Vehicle().mass and P[L.GE_ON] == 1.0


# --- import rules (docs/architecture.md, "Import rules") ------------------------------------------

SRC = Path(__file__).resolve().parents[1] / "src"

# Private names used across modules that only the kernel rewrite can remove: the module that
# owns the name (engine, tuning) or the one that uses it (tuning) is being rewritten by the lead.
# (user, "owner.name"): empty this as those files land.
PRIVATE_ALLOWED: set = set()  # (empty: every helper used across modules is public)


def _modules() -> dict:
    """Every module of the package: dotted name -> (path, is a package's __init__)."""
    out = {}
    for f in sorted((SRC / "qmadrc").rglob("*.py")):
        parts = list(f.relative_to(SRC).with_suffix("").parts)
        init = parts[-1] == "__init__"
        out[".".join(parts[:-1] if init else parts)] = (f, init)
    return out


def _imports(mods: dict) -> tuple[dict, list]:
    """(module -> the qmadrc modules it imports, at module level or inside a function: a deferred
    import that closes a cycle is a cycle all the same), and every use of another module's private
    name as (user, "owner.name", line): ``from owner import _x`` or ``owner._x``. Dunder names
    (``__version__``) are public."""
    def private(name):
        return name.startswith("_") and not name.startswith("__")

    graph, uses = {}, []
    for m, (f, init) in mods.items():
        tree = ast.parse(f.read_text(), str(f))
        here = m.split(".") if init else m.split(".")[:-1]
        alias, edges = {}, set()
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                base = here[:len(here) - node.level + 1] if node.level else []
                owner = ".".join(base + ([node.module] if node.module else [])) if node.level else node.module
                for a in node.names:
                    sub = f"{owner}.{a.name}"
                    if sub in mods:  # a module: from . import engine
                        alias[a.asname or a.name] = sub
                        edges.add(sub)
                    elif owner in mods:
                        edges.add(owner)
                        if private(a.name) and owner != m:
                            uses.append((m, f"{owner}.{a.name}", node.lineno))
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name in mods:
                        edges.add(a.name)
                        if a.asname:
                            alias[a.asname] = a.name
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and private(node.attr)
                    and alias.get(node.value.id, m) != m):
                uses.append((m, f"{alias[node.value.id]}.{node.attr}", node.lineno))
        graph[m] = edges - {m}
    return graph, uses


def _cycles(graph: dict) -> list:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_module_uses_another_modules_private_names():
    _, uses = _imports(_modules())
    bad = sorted({(m, name) for m, name, _ in uses} - PRIVATE_ALLOWED)
    lines = [f"{m}:{line} uses {name}" for m, name, line in sorted(uses) if (m, name) in bad]
    assert not bad, ("private names used across modules (make the helper public, with a docstring, in the "
                     "module it belongs to):\n" + "\n".join(lines))
    stale = sorted(PRIVATE_ALLOWED - {(m, name) for m, name, _ in uses})
    assert not stale, f"allowed private uses that are gone (remove them from PRIVATE_ALLOWED): {stale}"


def test_no_import_cycle_among_the_packages_modules():
    cycles = _cycles(_imports(_modules())[0])
    assert not cycles, "import cycles (module-level and deferred imports alike):\n" + "\n".join(
        " <-> ".join(c) for c in cycles)


def test_the_import_checks_catch_a_private_use_and_a_cycle(tmp_path):
    pkg = tmp_path / "qmadrc"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("__version__ = '0'\n")
    (pkg / "a.py").write_text("from .b import _hidden\nfrom . import __version__\n\ndef _own():\n    pass\n")
    (pkg / "b.py").write_text("def _hidden():\n    pass\n\ndef f():\n    from . import a\n    a._own()\n")
    mods = {"qmadrc": (pkg / "__init__.py", True), "qmadrc.a": (pkg / "a.py", False),
            "qmadrc.b": (pkg / "b.py", False)}
    graph, uses = _imports(mods)
    assert sorted((m, n) for m, n, _ in uses) == [("qmadrc.a", "qmadrc.b._hidden"), ("qmadrc.b", "qmadrc.a._own")]
    assert _cycles(graph) == [["qmadrc.a", "qmadrc.b"]]


# --- folders by role (docs/architecture.md, "Where things live") ----------------------------------

def test_every_name_from_before_the_folders_imports_as_the_same_module():
    import importlib
    import sys

    import qmadrc

    old = dict(qmadrc._MOVED)
    # Submodules follow their package: every module under a moved package, by its old name.
    for name in _modules():
        for o, n in qmadrc._MOVED.items():
            if name.startswith(n + ".") and not any(name == v or name.startswith(v + ".") for v in old.values()
                                                    if len(v) > len(n)):
                old.setdefault(o + name[len(n):], name)
    assert len(old) > len(qmadrc._MOVED)  # the kinds' and the campaign's modules are in
    for o, n in sorted(old.items()):
        assert n in _modules(), f"{o} -> {n}: no such module"
        m = importlib.import_module(o)
        assert m is importlib.import_module(n) is sys.modules[o] is sys.modules[n], o
        assert m.__name__ == m.__spec__.name == n  # one module with its new name, not a second copy
    from qmadrc.scenario import _SECTIONS, paper  # private names too: the same objects
    from qmadrc.config import scenario

    assert paper is scenario.paper and _SECTIONS is scenario._SECTIONS
    from qmadrc.controllers import base, position  # a submodule of a moved package, and one that left it

    assert base is sys.modules["qmadrc.control.kinds.base"] and position is sys.modules["qmadrc.control.position"]
    # No module is loaded twice (by the path finder, through the moved package's __path__).
    ids = {}
    for k, m in list(sys.modules.items()):
        if k.startswith("qmadrc") and getattr(m, "__file__", None):
            ids.setdefault(m.__file__, set()).add(id(m))
    assert ids and all(len(v) == 1 for v in ids.values())


def test_a_pickled_scenario_names_the_new_module_and_loads_by_either_name():
    import pickle

    from qmadrc.scenario import Scenario, paper

    s = paper()
    data = pickle.dumps(s, protocol=0)  # text: the module's name is a plain line, replaced below
    assert b"qmadrc.config.scenario" in data and pickle.loads(data) == s
    # A pickle written before the folders names the old module: it loads as the same class.
    old = data.replace(b"qmadrc.config.scenario", b"qmadrc.scenario")
    assert type(pickle.loads(old)) is Scenario and pickle.loads(old) == s


def test_old_names_run_with_python_m_and_the_top_level_holds_only_the_cross_cutting_modules(tmp_path):
    import subprocess
    import sys

    env = {**__import__("os").environ, "PYTHONPATH": str(SRC)}
    # In a new process, the moved package first by its new name (as the engine imports it), then
    # the module that left it, by the old package's name.
    code = ("import qmadrc.sim.engine\nfrom qmadrc.controllers import position\n"
            "import qmadrc.control.position as p\nassert position is p")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == 0, p.stderr
    # The old name of a module that runs as a script, through the alias: its own __main__ block runs.
    code = "import runpy, sys; sys.argv = ['x', '--version']; runpy.run_module('qmadrc.cli', run_name='__main__')"
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == 0 and p.stdout.startswith("qmadrc "), p.stderr
    p = subprocess.run([sys.executable, "-m", "qmadrc.cli", "--version"], capture_output=True, text=True, env=env,
                       timeout=120)
    assert p.returncode == 0 and p.stdout.startswith("qmadrc "), p.stderr
    top = sorted(f.name for f in (SRC / "qmadrc").iterdir() if f.suffix == ".py")
    assert top == ["__init__.py", "__main__.py", "_cache.py", "_machine.py", "_output.py", "errors.py", "speedups.py"]
    folders = sorted(f.name for f in (SRC / "qmadrc").iterdir() if (f / "__init__.py").is_file())
    assert folders == ["app", "blocks", "config", "control", "figures", "model", "sim", "studies"]
    for f in folders:  # each folder's docstring states its role and names its modules
        import importlib

        doc = importlib.import_module(f"qmadrc.{f}").__doc__
        for m in (SRC / "qmadrc" / f).iterdir():
            if m.name != "__init__.py" and (m.suffix == ".py" or (m / "__init__.py").is_file()):
                assert f":mod:`.{m.stem}`" in doc, (f, m.name)


# Role folders from the bottom up; from sim up, each imports only those before it.
LAYERS = ("config", "blocks", "model", "control", "sim", "studies", "figures", "app")
UPWARD_ALLOWED = {  # a campaign's and the landing study's figures are drawn with figures' style
    ("qmadrc.studies.campaign.plots", "qmadrc.figures.figstyle"),
    ("qmadrc.studies.landing", "qmadrc.figures.figstyle"),
    ("qmadrc.studies.landing", "qmadrc.figures.plots"),
}


def _layer(module):
    parts = module.split(".")
    return LAYERS.index(parts[1]) if len(parts) > 1 and parts[1] in LAYERS else -1  # -1: the top level


def test_from_sim_up_a_folder_imports_only_the_folders_below_it():
    graph, _ = _imports(_modules())
    sim = LAYERS.index("sim")
    up = {(m, t) for m, targets in graph.items() for t in targets
          if _layer(m) >= sim and _layer(t) > _layer(m)}
    assert up <= UPWARD_ALLOWED, f"imports up the layers: {sorted(up - UPWARD_ALLOWED)}"
    assert not UPWARD_ALLOWED - up, f"allowed upward imports that are gone: {sorted(UPWARD_ALLOWED - up)}"
    tops = {m for m in _modules() if _layer(m) < 0}
    assert tops == {"qmadrc", "qmadrc.__main__", "qmadrc.errors", "qmadrc._cache", "qmadrc._machine",
                    "qmadrc._output", "qmadrc.speedups"}
    # The top level serves every layer and imports none (the program's entry points at app).
    assert all(_layer(t) < 0 for m in tops - {"qmadrc.__main__"} for t in graph[m])


def test_the_package_imports_its_modules_by_their_new_names():
    # An old name inside the package would import (an alias) but hide its edge from the checks above.
    mods, bad = _modules(), []
    for m, (f, init) in mods.items():
        here = m.split(".") if init else m.split(".")[:-1]
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if isinstance(node, ast.ImportFrom):
                owner = (".".join(here[:len(here) - node.level + 1] + ([node.module] if node.module else []))
                         if node.level else node.module)
                names = [owner] if owner.split(".")[0] == "qmadrc" else []
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names if a.name.split(".")[0] == "qmadrc"]
            else:
                continue
            bad += [f"{m}:{node.lineno} imports {n}" for n in names if n not in mods]
    assert not bad, "imports of names that are not the package's modules (old names?):\n" + "\n".join(bad)
