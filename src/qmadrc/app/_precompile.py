"""Compile a run's callees in a second process while the first compiles the kernel.

On a cold cache the first run waits for numba to compile the closed-loop kernel, one function
after the other on one core. ``python -m qmadrc._precompile`` compiles the kernel's callees
into the on-disk cache, in the reverse of the order the kernel's compilation reaches them, so
that the two processes meet in the middle: the kernel then loads each callee that is already
on disk instead of compiling it. The CLI starts it (:func:`start`) when the cache lacks them:
forked from the CLI's process where that is safe (one thread, numba's workers not started), so
that it shares the imports and numba's registries, else a new interpreter that imports the
package while the CLI reads its scenario. It compiles the callees of the variant the run needs
once told (:func:`tell`: a plain run's or ``engine.closed_loop``'s). What it compiles is
numba's own record of a first run of each variant (:func:`generate`); a test checks that the
kernel finds every entry on disk, so a stale one is caught. ``QMADRC_SPEEDUPS=0`` switches it
off (:mod:`qmadrc.speedups`). Nothing here changes a result.
"""

from __future__ import annotations

import contextlib
import gc
import os
import signal
import subprocess
import sys
from pathlib import Path

from .._machine import cores

VARIANTS = ("plain", "kinds", "all", "tune")
_LIST = Path(__file__).resolve().parents[1] / "config" / "data" / "precompile.json"


def variant_of(features) -> str:
    """The name :func:`callees` knows a kernel variant by (``engine.features_for``'s answer).

    Parameters
    ----------
    features : qmadrc.engine.Features
        The kernel variant a run needs (``problem.features(...)``, ``engine.features_for``'s
        answer): ``engine.ALL`` or one with a ``kinds`` flag.

    Returns
    -------
    str
        ``"all"`` for ``engine.ALL``, ``"kinds"`` if ``features.kinds``, else ``"plain"``
        (never ``"tune"``: the tuner names its variant itself).
    """
    from ..sim import engine

    return "all" if features == engine.ALL else "kinds" if features.kinds else "plain"


def callees(variant: str = "plain") -> list:
    """What a kernel variant's first run compiles besides the kernel, in the order this process
    compiles it: what the kernel's compile reaches, the last first, then what the command needs
    after the run (the offline metrics). The list is numba's own record of a first run
    (``config/data/precompile.json``, written by :func:`generate`), not typed by hand.

    Parameters
    ----------
    variant : str
        "plain", a plain run of the paper's kinds (``engine.features_for``); "kinds", a plain
        run of another kind; "all", ``engine.closed_loop``'s; "tune", the tuner kernel's on the
        plain loop (``tuning.PLAIN_LOOP``).

    Returns
    -------
    list
        (dispatcher, signature as a tuple of numba types) pairs.
    """
    import importlib
    import json

    from numba.core import types

    names = {k: getattr(types, k) for k in dir(types)}
    out = []
    for module, attr, sig in json.loads(_LIST.read_text())[variant]:
        fn = getattr(importlib.import_module(f"qmadrc.{module}"), attr)
        out.append((fn, tuple(eval(t, names) for t in sig)))  # noqa: S307 - numba's own reprs, from our file
    return out


_RECORD = """
import json, sys
from numba.core import sigutils
from numba.core.dispatcher import Dispatcher
KERNELS = ("closed_loop", "tune_kernel")
done, cuts, active = [], [0], []
compile_ = Dispatcher.compile
def compile(self, sig):  # every compile, in the order each ends (a callee before its caller)
    # What a kernel calls directly, or what Python calls: a kernel's compile loads that from the
    # cache as a whole, with whatever it calls in turn.
    wanted = not active or active[-1].py_func.__qualname__.startswith(KERNELS)
    active.append(self)
    try:
        out = compile_(self, sig)
    finally:
        active.pop()
    if self.py_func.__qualname__.startswith(KERNELS):
        cuts.append(len(done))  # a kernel (the command's own process compiles it): what follows comes after
    elif wanted:
        done.append((self, sig))
    return out
Dispatcher.compile = compile
from qmadrc import _precompile
_precompile._workload(sys.argv[1])
where = {}
for m, mod in list(sys.modules.items()):  # each function by the module that defines it, where it can
    if m.startswith("qmadrc."):
        for k, v in vars(mod).items():
            if isinstance(v, Dispatcher) and (id(v) not in where or v.py_func.__module__ == m):
                where[id(v)] = (m[len("qmadrc."):], k)
rows = []
for fn, sig in done[:cuts[-1]][::-1] + done[cuts[-1]:]:
    if id(fn) not in where:  # a function the package does not name (numba's own, an inner closure)
        print("unnamed:", fn.py_func.__module__, fn.py_func.__qualname__, file=sys.stderr)
        continue
    row = [*where[id(fn)], [repr(t) for t in sigutils.normalize_signature(sig)[0]]]
    if row not in rows:
        rows.append(row)
print(json.dumps(rows))
"""


def _workload(variant: str) -> None:
    """What a first command of ``variant`` runs (the recording of :func:`generate`)."""
    from ..sim import engine
    from ..sim.metrics import channel_metrics
    from ..config.scenario import paper, pick_and_place

    if variant == "tune":
        from ..studies import tuning
        from ..studies.requirements import Requirements

        prob = tuning.Problem(paper().updated({"controller": tuning.GENERIC_START}), Requirements.load("paper"),
                              tuning.DesignSpace.make())
        prob.evaluate([prob.z0])
        return
    s = {"plain": paper(), "kinds": paper().updated({"controller": {"kind": "pid"}}), "all": pick_and_place()}[variant]
    channel_metrics(engine.run(s.compile(), s))


def generate(path=_LIST) -> dict:
    """Record, for every variant, what its first run compiles besides the kernel (a new
    interpreter each, on an empty cache) and write it to ``path``
    (``python -m qmadrc._precompile --generate``, after a change to the kernel's callees).

    Parameters
    ----------
    path : path-like
        The file to write (default: the package's ``config/data/precompile.json``).

    Returns
    -------
    dict
        Variant -> list of (module, function, signature as numba's type reprs).
    """
    import json
    import tempfile

    out = {}
    for variant in VARIANTS:
        with tempfile.TemporaryDirectory() as d:
            r = subprocess.run([sys.executable, "-c", _RECORD, variant], env=dict(os.environ, NUMBA_CACHE_DIR=d),
                               capture_output=True, text=True, check=True)
        # Only what can be compiled ahead from its reprs: a callee taking one of the loop's named
        # blocks (a NamedTuple type has no evaluable repr) is left to the kernel's own compile.
        out[variant] = [row for row in json.loads(r.stdout.strip().splitlines()[-1]) if _evaluable(row[2])]
    Path(path).write_text("{\n" + ",\n".join(  # one function a line: a change reads as one
        f"{json.dumps(v)}: [\n" + ",\n".join(f"  {json.dumps(row)}" for row in rows) + "\n]"
        for v, rows in out.items()) + "\n}\n")
    return out


def _evaluable(sig) -> bool:
    from numba.core import types

    names = {k: getattr(types, k) for k in dir(types)}
    try:
        return all(repr(eval(t, names)) == t for t in sig)  # noqa: S307 - numba's own reprs
    except Exception:  # noqa: BLE001 - a repr that is not an expression
        return False


def needed() -> bool:
    """Whether the cache lacks the kernel's callees (a first run after an install or an update,
    or an empty ``NUMBA_CACHE_DIR``); call after ``_cache.ensure_fresh_cache``."""
    from ..sim import engine

    try:
        return not any(Path(engine.bhat.stats.cache_path).glob("engine.bhat-*.nbi"))
    except (AttributeError, OSError, TypeError):
        return False


class _Forked:
    """The compiling process forked from this one: it shares this process's imports and numba's
    registries instead of loading its own (about 1 s of CPU on a machine busy compiling)."""

    def __init__(self, pid: int, w: int):
        self.pid, self._w = pid, w

    def tell(self, variant: str) -> None:
        if self._w is not None:
            with contextlib.suppress(OSError):
                os.write(self._w, variant.encode() + b"\n")
            os.close(self._w)
            self._w = None

    def stop(self) -> None:
        if self._w is not None:
            os.close(self._w)
            self._w = None
        if self.pid is None:
            return
        with contextlib.suppress(ProcessLookupError, ChildProcessError):  # (ended, or reaped already)
            if os.waitpid(self.pid, os.WNOHANG) == (0, 0):
                os.kill(self.pid, signal.SIGTERM)
                os.waitpid(self.pid, 0)
        self.pid = None


def _refresh() -> None:
    try:  # numba loads its typing and lowering registries on a first compile (0.5 s)
        from numba.core.registry import cpu_target

        cpu_target.typing_context.refresh()
        cpu_target.target_context.refresh()
    except Exception:  # noqa: BLE001 - an internal of numba's; the first compile would load them anyway
        pass


def _fork():
    """The forked compiling process, or None where :func:`qmadrc.speedups.fork` forks none."""
    from .. import speedups

    if not speedups.fork_safe():
        return None
    _refresh()  # loaded once, for both processes: this one needs them for its own compile anyway
    r, w = os.pipe()
    pid = speedups.fork()
    if pid is None:
        os.close(r)
        os.close(w)
        return None
    if pid == 0:  # the child: compile the variant's callees, then exit without running this process's exit code
        code = 1
        try:
            os.close(w)
            gc.freeze()  # the inherited heap stays shared: no collection writes to it
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C: this process's parent stops it
            null = os.open(os.devnull, os.O_RDWR)
            for fd in (0, 1, 2):
                os.dup2(null, fd)
            with os.fdopen(r, "rb") as f:
                variant = f.readline().decode().strip()
            for fn, sig in callees(variant) if variant in VARIANTS else ():
                fn.compile(sig)
            code = 0
        finally:
            os._exit(code)
    os.close(r)
    return _Forked(pid, w)


def start():
    """Start the compiling process (None where it cannot help: a single core, or switched off
    by ``QMADRC_SPEEDUPS=0``): forked from this one where that is safe
    (:func:`qmadrc.speedups.fork_safe`), else a new interpreter that imports the package
    meanwhile. It waits for :func:`tell` to name the variant.

    Returns
    -------
    object or subprocess.Popen or None
        The handle :func:`tell` and :func:`stop` take: a forked process's, a
        ``subprocess.Popen`` (``python -m qmadrc.app._precompile``, told on its stdin), or None
        (fewer than 2 cores, switched off, or the interpreter could not be started).
    """
    from .. import speedups

    if cores() < 2 or not speedups.enabled():
        return None
    forked = _fork()
    if forked is not None:
        return forked
    try:
        return subprocess.Popen([sys.executable, "-m", "qmadrc.app._precompile"], stdin=subprocess.PIPE,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, text=True)
    except OSError:
        return None


def tell(proc, variant: str) -> None:
    """Name the variant the run needs (one of :data:`VARIANTS`).

    Only the first call counts (the process reads one line); an unknown name compiles nothing.

    Parameters
    ----------
    proc : object or subprocess.Popen or None
        What :func:`start` returned (None: nothing to tell; a process already ended is left
        alone).
    variant : str
        ``"plain"``, ``"kinds"``, ``"all"`` or ``"tune"`` (:func:`callees`).
    """
    if isinstance(proc, _Forked):
        proc.tell(variant)
    elif proc is not None and proc.poll() is None and not proc.stdin.closed:  # told once
        try:
            proc.stdin.write(variant + "\n")
            proc.stdin.close()
        except (OSError, ValueError):
            pass


def stop(proc) -> None:
    """End it once the kernel runs: whatever it has not compiled yet, the kernel did.

    SIGTERM, then a wait (a new interpreter gets 5 s before SIGKILL). Safe to call more than
    once.

    Parameters
    ----------
    proc : object or subprocess.Popen or None
        What :func:`start` returned (None: nothing to do).
    """
    if proc is None:
        return
    if isinstance(proc, _Forked):
        proc.stop()
        return
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    if proc.stdin is not None and not proc.stdin.closed:
        try:
            proc.stdin.close()
        except OSError:
            pass


def main(variant: str | None = None) -> None:
    """The compiling process's program (``python -m qmadrc.app._precompile [VARIANT]``).

    Loads every variant's list of callees first (the imports compiling needs, while the CLI
    reads its scenario), checks the cache (:func:`qmadrc._cache.ensure_fresh_cache`), then
    compiles the named variant's callees into the on-disk cache, in :func:`callees`' order.
    ``python -m qmadrc.app._precompile --generate`` runs :func:`generate` instead.

    Parameters
    ----------
    variant : str or None, default None
        One of :data:`VARIANTS`; None: read it as one line from stdin (what :func:`tell`
        writes). An unknown name (or an empty line: the CLI stopped first) compiles nothing.
    """
    from .._cache import ensure_fresh_cache

    todo = {v: callees(v) for v in VARIANTS}  # imports what compiling needs, while the CLI loads its scenario
    ensure_fresh_cache()  # a no-op after the CLI's own check; first, when run by hand
    _refresh()  # now, while waiting
    if variant is None:
        variant = sys.stdin.readline().strip()
    for fn, sig in todo.get(variant, ()):
        fn.compile(sig)


if __name__ == "__main__":
    if sys.argv[1:] == ["--generate"]:
        generate()
    else:
        main(sys.argv[1] if len(sys.argv) > 1 else None)
