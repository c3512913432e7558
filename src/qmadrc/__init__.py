"""qmadrc: quadrotor-manipulator simulation and Active Disturbance Rejection Control.

The package's folders say each module's role (docs/architecture.md, "Where things live"):
``config`` (keys, scenarios, parameters, preset files), ``blocks`` (the tables and layouts the
compiled loop reads), ``model`` (the physics), ``control`` (the ADRC, the controller kinds, the
mission and its position loop), ``sim`` (the compiled loop, batches, results, metrics),
``studies`` (requirements, tuning, analysis, campaigns), ``figures`` and ``app`` (the command
line, the web page and the program's start-up). ``errors``, ``_cache``, ``_machine``, ``_output``
and ``speedups`` (the start-up tricks' one switch and fork check) serve every layer and stay at
the top.

The modules' names from before the folders still import, as the same module object:
``import qmadrc.scenario`` is ``qmadrc.config.scenario``, ``qmadrc.controllers`` is
``qmadrc.control.kinds`` (scripts, the docs and pickled objects name them so). One table,
:data:`_MOVED`, says where each went; a finder at the front of ``sys.meta_path`` serves it, so
no module exists twice under two names.
"""

__version__ = "0.1.0"

import importlib
import importlib.abc
import importlib.machinery
import sys

# Role folder -> the modules (and subpackages) moved into it, under their old names.
_FOLDERS = {
    "config": ("fields", "scenario", "params"),
    "blocks": ("_layout", "channels", "sensors"),
    "model": ("plant", "rigid", "arm", "disturbances", "wind", "faults"),
    "control": ("adrc", "missions"),
    "sim": ("engine", "batch", "result", "metrics"),
    "studies": ("requirements", "tuning", "analysis", "validation", "landing", "campaign"),
    "figures": ("figstyle", "plots", "plots_arm", "plots_mission", "plots_analysis", "animate", "compare"),
    "app": ("cli", "cli_campaign", "cli_shared", "cli_tools", "cli_web", "_program", "_precompile", "_figproc",
            "_gcpolicy", "web"),
}

# Old dotted name -> new one. A submodule follows its package (qmadrc.campaign.spec is
# qmadrc.studies.campaign.spec) unless it has an entry of its own (the position loop left the
# controller kinds' package).
_MOVED = {f"{__name__}.{m}": f"{__name__}.{folder}.{m}" for folder, mods in _FOLDERS.items() for m in mods}
_MOVED.update({f"{__name__}.controllers": f"{__name__}.control.kinds",
               f"{__name__}.controllers.position": f"{__name__}.control.position"})


def _new_name(name):
    """Where the module ``name`` lives now, or None if that is not a name from before the folders."""
    head = name
    while "." in head:  # the longest moved prefix wins
        if head in _MOVED:
            return _MOVED[head] + name[len(head):]
        head = head.rpartition(".")[0]
    return None


class _OldNames(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Imports an old name as the module at its new place: the same object under both names."""

    def find_spec(self, name, path=None, target=None):
        if _new_name(name) is None:
            return None
        return importlib.machinery.ModuleSpec(name, self)

    def create_module(self, spec):
        module = importlib.import_module(_new_name(spec.name))
        spec.loader_state = module.__spec__
        # A submodule that left its package (qmadrc.controllers.position): ``from qmadrc.controllers
        # import position`` looks for it as the package's attribute, then under the package's new
        # name (qmadrc.control.kinds.position, which does not exist), never under the old one.
        for old, new in _MOVED.items():
            if old.rpartition(".")[0] == spec.name and new.rpartition(".")[0] != module.__name__:
                setattr(module, old.rpartition(".")[2], importlib.import_module(new))
        return module

    def exec_module(self, module):
        # The import system has just set the alias's spec on the module; its own spec goes back,
        # so that it keeps one name (reload, pickling by name and runpy see the new name).
        module.__spec__ = module.__spec__.loader_state

    def get_code(self, name):
        # ``python -m`` with an old name: run the module under its new name as the main module.
        return compile(f"import runpy\nrunpy.run_module({_new_name(name)!r}, run_name='__main__', alter_sys=True)\n",
                       f"<{name}>", "exec")


if not any(getattr(f, "_qmadrc_old_names", False) for f in sys.meta_path):
    _finder = _OldNames()
    _finder._qmadrc_old_names = True
    # First, before the path finder: it would find a moved package's submodule again through the
    # package's __path__ and load a second copy under the old name.
    sys.meta_path.insert(0, _finder)
