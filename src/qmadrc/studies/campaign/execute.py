"""Running a campaign's members in chunks: on this machine (the batch kernel across cores) or
on a Dask cluster (each worker runs the batch kernel on its chunks).

A chunk is a plain task (:class:`Chunk`: the base scenario as TOML, the parameters, the unit
points and the members' seeds) and :func:`evaluate_chunk` is a pure function of it, so a
member's numbers are the same bit for bit whatever the backend, the worker count, the chunk
size or the order. Finished chunks are kept in a partial folder beside ``--out`` as they come
in; Ctrl-C keeps them and ``--resume`` runs only the rest.
"""

from __future__ import annotations

import fnmatch
import hashlib
import json
import os
import re
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..._output import pid_alive
from ...errors import ParameterError, ScenarioError, SimulationDiverged
from ...sim.metrics import NMET
from . import sampling, spec

try:
    import fcntl
except ImportError:  # not on Windows: the partial folder is not locked there
    fcntl = None

# Member status codes (samples.csv writes the names).
OK, DIVERGED, REFUSED = 0, 1, 3
STATUS_NAMES = {OK: "ok", DIVERGED: "diverged", REFUSED: "refused"}
CONNECT_TIMEOUT = 10.0  # s, for a Dask scheduler
# Dask's address schemes that reach another process with nothing but an address ("inproc" lives
# inside one process; the others need what an address cannot carry: UNSUPPORTED says what).
SCHEMES = ("tcp", "ws")
UNSUPPORTED = {
    "tls": "needs a TLS security configuration (certificates and keys, distributed.Security), which an address "
           "cannot carry",
    "wss": "needs a TLS security configuration (certificates and keys, distributed.Security), which an address "
           "cannot carry",
    "ucx": "needs UCX (the ucx-py package) on the scheduler, the workers and here",
}
LOG_BUDGET = 256 * 1024**2  # bytes of time series held at once when criteria need a logged run


@dataclass
class Chunk:
    """One chunk of a campaign's members: a plain task, the same on any backend.

    Parameters
    ----------
    index : int
        The chunk's number (its file in the partial folder); -1 for the base's own run.
    start : int
        The first member's index in the campaign.
    base_toml : str
        The base scenario as TOML (:meth:`~qmadrc.scenario.Scenario.to_toml`).
    params : list of qmadrc.campaign.spec.Parameter
        The uncertain parameters.
    U : numpy.ndarray
        (m, d) the members' unit points, one column per parameter.
    seeds : numpy.ndarray or None
        (m,) the members' noise and turbulence seeds; None for the base's own seeds.
    threads : int or None, default None
        numba threads for the chunk's batch; None for numba's setting.
    requirements : tuple or None, default None
        ``(parsed requirements file, its name)``: every member's constraints are read too.
    extras : tuple of str, default ()
        Metrics read off a logged run (``mission.*``, ``landing.*``, ``events[i].*``).
    """

    index: int
    start: int  # the first member's index
    base_toml: str
    params: list
    U: np.ndarray  # (m, d) unit points
    seeds: np.ndarray | None  # (m,) or None (the base's own seeds for every member)
    threads: int | None = None
    requirements: tuple | None = None  # (parsed requirements file, its name), or None
    extras: tuple = ()  # metrics read off a logged run (mission.*, landing.*, events[i].*)


def evaluate_chunk(task: Chunk) -> dict:
    """Simulate a chunk's members, metrics only: ``metrics`` (m, 4, NMET), ``status`` (m,) and a
    message per member that did not run to the end (empty otherwise).

    Parameters
    ----------
    task : Chunk

    Returns
    -------
    dict
        ``index``, ``start``, ``metrics`` (NaN for a member that did not finish), ``status``
        (:data:`OK`, :data:`DIVERGED`, :data:`REFUSED`), ``messages``, ``steps`` (control
        periods run), ``seconds``; with requirements ``constraints`` (m, constraints), with
        extra metrics ``extras`` (m, len(task.extras)).
    """
    return simulate_prepared(task, prepare(task))


def prepare(task: Chunk) -> tuple:
    """The chunk's members built and compiled (Python only: the local backend prepares the next
    chunk while the kernel runs this one).

    Parameters
    ----------
    task : Chunk

    Returns
    -------
    tuple
        ``(base, problems, where, status, messages, seconds, scenarios)``: the base scenario,
        the compiled members that the scenario layer accepted and their indexes in the chunk,
        the status and message of each member (:data:`REFUSED` for the others), the time
        taken, and the accepted members' scenarios (only when extra metrics need them).
    """
    from ...config.scenario import Scenario

    t0 = time.perf_counter()
    base = Scenario.from_toml(task.base_toml)
    full = base.to_dict()
    cols = sampling.values(task.params, task.U)
    m = len(task.U)
    status = np.full(m, OK, dtype=np.int64)
    messages = [""] * m
    problems, where, scenarios = [], [], []
    for i in range(m):
        seed = None if task.seeds is None else int(task.seeds[i])
        try:
            s = spec.member(base, full, task.params, [c[i] for c in cols], seed)
            problems.append(s.compile(log_every=0))
            where.append(i)
            if task.extras:
                scenarios.append(s)
        except (ScenarioError, ParameterError) as e:
            status[i] = REFUSED
            messages[i] = str(e)
    return base, problems, where, status, messages, time.perf_counter() - t0, scenarios


def simulate_prepared(task: Chunk, prepared: tuple) -> dict:
    """Run the members :func:`prepare` built: the second half of :func:`evaluate_chunk`.

    Parameters
    ----------
    task : Chunk
    prepared : tuple
        :func:`prepare`'s result for ``task``.

    Returns
    -------
    dict
        As :func:`evaluate_chunk`.
    """
    from ...sim import engine
    from ...sim.batch import Stacked, simulate_batch

    base, problems, where, status, messages, t_prep, scenarios = prepared
    t0 = time.perf_counter() - t_prep
    m = len(task.U)
    metrics = np.full((m, 4, NMET), np.nan)
    extras = np.full((m, len(task.extras)), np.nan) if task.extras else None
    steps = 0
    cons = None
    if problems:
        st = Stacked.of(problems)
        ex = None
        if task.requirements is None and task.extras:  # one logged run gives both
            met, info, stat, ex = _logged(st, scenarios, task.extras, task.threads)
        elif task.requirements is None:
            out = simulate_batch(st, log="metrics", threads=task.threads)
            met, info, stat = out.metrics, out.info, out.status
        else:  # every requirement on every control sample, by the tuner's kernel
            met, info, stat, c, _ = _with_requirements(st, base, task.requirements, task.threads)
            cons = np.full((m, c.shape[1]), np.nan)
            if task.extras:
                ex = _logged(st, scenarios, task.extras, task.threads)[3]
        steps = int(info[:, 0].sum())
        for j, i in enumerate(where):
            metrics[i] = met[j]
            if cons is not None:
                cons[i] = c[j]
            if ex is not None:
                extras[i] = ex[j]
            if stat[j] != engine.OK:
                metrics[i] = np.nan
                if extras is not None:
                    extras[i] = np.nan
                status[i] = DIVERGED
                messages[i] = str(engine.diverged_error(info[j], problems[j].P, problems[j].sensors)).replace(
                    "; nothing was written", "")
    out = {"index": task.index, "start": task.start, "metrics": metrics, "status": status,
           "messages": messages, "steps": steps, "seconds": time.perf_counter() - t0}
    if task.requirements is not None:
        out["constraints"] = cons if cons is not None else np.full((m, len(requirement_names(base, task.requirements)[0])), np.nan)
    if extras is not None:
        out["extras"] = extras
    return out


def _logged(st, scenarios, names, threads) -> tuple:
    """(metrics, info, status, extras) of members run with their own log (simulation.log_every,
    as ``simulate`` runs them), a slice at a time so that the time series held stay within
    LOG_BUDGET; ``extras`` (members, len(names)) are the metrics.json values named."""
    from ...sim import engine
    from ...sim.batch import simulate_batch

    n = len(st)
    met = np.full((n, 4, NMET), np.nan)
    info = np.zeros((n, engine.INFO_SIZE))
    stat = np.zeros(n, dtype=np.int64)
    ex = np.full((n, len(names)), np.nan)
    every = np.array([s.simulation.log_every for s in scenarios])
    for e in np.unique(every):
        idx = np.flatnonzero(every == e)
        per = engine.log_rows(int(st.NS[idx].max()), int(e)) * 100 * 8  # about 100 columns at most
        size = max(1, LOG_BUDGET // max(per, 1))
        for a in range(0, len(idx), size):
            sel = idx[a:a + size]
            out = simulate_batch(st.take(sel), log="decimated", decimate=int(e), threads=threads)
            met[sel], info[sel], stat[sel] = out.metrics, out.info, out.status
            for j, i in enumerate(sel):
                if out.status[j] == engine.OK:
                    ex[i] = spec.extra_values(scenarios[i], member_result(out, j, scenarios[i]), names)
    return met, info, stat, ex


def member_result(out, j: int, scenario):
    """Member ``j``'s log in a logged batch's output, as a :class:`~qmadrc.result.Result`.

    Parameters
    ----------
    out : BatchResult
        :func:`qmadrc.batch.simulate_batch`'s output, run with a log.
    j : int
        The member's index in it.
    scenario : Scenario
        The member (the result carries it).

    Returns
    -------
    Result
        Its logged rows and the columns its controller kind, arm and mission log.
    """
    from ...sim import engine
    from ...sim.result import Result

    cols = out.columns(j)
    return Result(out.logs[j, : out.rows[j], : len(cols)], cols, scenario=scenario)


def check_base(c: "spec.Campaign", client=None) -> None:
    """Run the campaign's base scenario once (metrics only), before any member.

    Parameters
    ----------
    c : Campaign
        The campaign whose base is run.
    client : distributed.Client, optional
        Run it on this Dask cluster (as the members would be); here without one.

    Raises
    ------
    SimulationDiverged
        The base itself diverges: every member would start from a run that does not hold.
    ScenarioError
        The scenario layer refuses the base.
    """
    task = Chunk(-1, 0, c.base.to_toml(), [], np.zeros((1, 0)), None)
    r = evaluate_chunk(task) if client is None else client.submit(evaluate_chunk, task, pure=False).result()
    st, msg = int(r["status"][0]), str(r["messages"][0])
    if st == DIVERGED:
        m = re.search(r"at t = ([-+0-9.eE]+) s", msg)
        raise SimulationDiverged(f"campaign {c.name!r}: the base scenario itself diverges ({msg}); no member was "
                                 f"run: make the base hold first (its scenario file or "
                                 f"[base])", float(m.group(1)) if m else float("nan"))
    if st == REFUSED:
        raise ScenarioError(f"campaign {c.name!r}: the base scenario is refused ({msg}); no member was run")


def requirement_names(base, requirements: tuple) -> tuple[list, np.ndarray]:
    """The constraints' names and tolerances of a parsed requirements file on ``base``.

    Parameters
    ----------
    base : qmadrc.scenario.Scenario
        The campaign's base (its references and timing place the constraints).
    requirements : tuple
        ``(parsed requirements file, its name)``, as :attr:`Campaign.requirements
        <qmadrc.campaign.spec.Campaign>`.

    Returns
    -------
    names : list of str
    tolerances : numpy.ndarray
    """
    from ..requirements import Requirements

    req = Requirements.from_dict(*requirements)
    segs = req.segments(base)
    return [s.name for s in segs], np.array([s.tol for s in segs])


def _with_requirements(st, base, requirements: tuple, threads):
    """(metrics, info, status, constraints, tracking) of the members, read as the tuner reads them."""
    import warnings

    import numba

    from ...sim import engine
    from ...errors import ScenarioWarning
    from ..requirements import Requirements
    from ..tuning import run_stacked

    req = Requirements.from_dict(*requirements)
    with warnings.catch_warnings():  # said once, when the campaign file was read
        warnings.simplefilter("ignore", ScenarioWarning)
        segs = req.segments(base)
    names = req.columns(segs)
    col = {n: j for j, n in enumerate(names)}
    rows = engine.log_rows(int(st.NS.max()), 1)
    tl = np.arange(rows) * float(st.TC[0])
    tref = np.array([np.interp(tl, ts, vs) for _, ts, vs, _, _ in req.tracks]).reshape(-1, rows)
    tables = (np.array([engine.COL[n] for n in names], dtype=np.int64), req.table(segs, col),
              np.array([col[tr[0]] for tr in req.tracks], dtype=np.int64), tref, len(segs), len(req.tracks))
    old = numba.get_num_threads()
    try:
        if threads is not None:
            numba.set_num_threads(threads)
        return run_stacked(st, 1, tables)
    finally:
        numba.set_num_threads(old)


def plan(c: "spec.Campaign") -> tuple[np.ndarray, np.ndarray | None]:
    """The unit points (n, d) and the members' seeds of a campaign.

    Parameters
    ----------
    c : qmadrc.campaign.spec.Campaign

    Returns
    -------
    U : numpy.ndarray
        (n, d) points in (0, 1): the sampling plan's, or the sensitivity analysis' design.
    seeds : numpy.ndarray or None
        (n,) one seed per member, or None without ``per_member_seeds``.
    """
    if c.sensitivity is not None:
        U = sampling.sensitivity_plan(c.sensitivity, c.parameters, c.samples, c.seed)
    else:
        U = sampling.unit_plan(c.plan, c.samples, c.dimension, c.seed)
    seeds = sampling.member_seeds(c.seed, len(U)) if c.per_member_seeds else None
    return U, seeds


def chunks(c: "spec.Campaign", U, seeds, chunk: int | None = None, threads: int | None = None) -> list[Chunk]:
    """The campaign's members cut into tasks of ``chunk`` members, in order.

    Parameters
    ----------
    c : qmadrc.campaign.spec.Campaign
    U : numpy.ndarray
        (n, d) unit points (:func:`plan`).
    seeds : numpy.ndarray or None
        (n,) member seeds, or None.
    chunk : int or None, default None
        Members per chunk; None for ``c.chunk``.
    threads : int or None, default None
        numba threads per chunk.

    Returns
    -------
    list of Chunk
    """
    size = chunk or c.chunk
    base = c.base.to_toml()
    return [Chunk(k, a, base, c.parameters, U[a:a + size], None if seeds is None else seeds[a:a + size], threads,
                  c.requirements, tuple(c.extra_metrics)) for k, a in enumerate(range(0, len(U), size))]


# --- the partial folder ---------------------------------------------------------------------


class Store:
    """Finished chunks of one campaign, kept beside ``--out`` until the outputs are written.

    The folder is locked (``flock`` on its ``.lock``) for as long as this object holds it: a
    second campaign into the same ``--out`` is refused by name rather than running every chunk
    again beside the first and removing its files. :meth:`close` (or the end of the process,
    whatever the cause) releases it.

    Parameters
    ----------
    out : pathlib.Path
        The campaign's output folder; the partial folder is ``<out>.partial`` beside it.
    c : qmadrc.campaign.spec.Campaign
    U : numpy.ndarray
        The campaign's unit points: with the file's text, the base and ``size``, they make the
        key a ``--resume`` must match.
    size : int
        Members per chunk.
    resume : bool
        Continue an unfinished campaign found in the partial folder (else one is refused).

    Raises
    ------
    qmadrc.errors.ScenarioError
        If the partial folder is not one qmadrc made, is in use by another campaign, holds an
        unfinished campaign and ``resume`` is false, or holds a different campaign.
    """

    def __init__(self, out: Path, c: "spec.Campaign", U: np.ndarray, size: int, resume: bool):
        self.dir = out.parent / f"{out.name}.partial"
        self.damaged: list[str] = []
        self._lock = None
        key = hashlib.sha256(c.text.encode() + c.base.to_toml().encode() + U.tobytes()
                             + str(size).encode()).hexdigest()
        if not self.dir.exists() and self._create(key, c):
            return
        foreign = _foreign_entries(self.dir)
        if foreign is not None:  # a user's folder of that name: nothing is written into it
            raise ScenarioError(
                f"{self.dir} exists and is not a folder qmadrc made (it holds {', '.join(foreign[:3]) or 'nothing'}"
                f"{', ...' if len(foreign) > 3 else ''}); a campaign keeps its finished chunks there, so move that "
                f"folder or choose another --out")
        try:
            self._lock = _lock(self.dir)
            stamp = self.dir / "campaign.json"
            try:
                old, why = json.loads(stamp.read_text())["key"], None
            except (OSError, ValueError, KeyError, TypeError) as e:
                old, why = None, e
            if not resume:
                raise ScenarioError(f"{self.dir} holds an unfinished campaign: rerun with --resume to continue it, "
                                    f"or remove that folder to start again")
            if why is not None:
                raise ScenarioError(f"--resume: {stamp} is unreadable ({type(why).__name__}: {why}), so its chunks "
                                    f"cannot be matched to this campaign; remove {self.dir} to start again")
            if old != key:
                raise ScenarioError(f"--resume: {self.dir} holds a different campaign (another file, sample plan "
                                    f"or chunk size); remove it to start again")
        except BaseException:
            self.close()
            raise

    def _create(self, key: str, c) -> bool:
        """Make the folder whole (stamp and lock inside) under a temporary name, then rename it
        into place; False if another process made it first."""
        parent = self.dir.parent
        parent.mkdir(parents=True, exist_ok=True)
        for old in parent.glob(f".{self.dir.name}-new-*"):  # left by a process that was killed
            try:
                dead = not pid_alive(int(old.name.rsplit("-", 1)[1]))
            except ValueError:
                continue
            # only what _create makes there (a stamp and a lock): never a folder of the user's
            if dead and old.is_dir() and not old.is_symlink() and {p.name for p in old.iterdir()} <= _STAMP_FILES:
                shutil.rmtree(old, ignore_errors=True)
        tmp = parent / f".{self.dir.name}-new-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        try:
            self._lock = _lock(tmp)
            _write(tmp / "campaign.json", json.dumps({"key": key, "source": c.source}).encode())
            os.rename(tmp, self.dir)
        except OSError:
            if not self.dir.exists():
                raise
            self.close()
            shutil.rmtree(tmp, ignore_errors=True)
            return False
        _sync_dir(parent)
        return True

    def path(self, k: int) -> Path:
        """The file of chunk ``k`` in the partial folder.

        Parameters
        ----------
        k : int
            The chunk's index.

        Returns
        -------
        pathlib.Path
        """
        return self.dir / f"chunk_{k:06d}.npz"

    def done(self, tasks=None) -> dict:
        """The chunks kept so far, by index. A chunk that cannot be read whole, or whose content
        does not match its task (``tasks``: the campaign's chunks), is left out, and so run
        again; its name is added to :attr:`damaged`.

        Parameters
        ----------
        tasks : list of Chunk or None, default None
            The campaign's chunks, to match the kept ones against; None to take them as read.

        Returns
        -------
        dict
            {chunk index: :func:`evaluate_chunk`'s dict}.
        """
        want = None if tasks is None else {t.index: t for t in tasks}
        out = {}
        for p in sorted(self.dir.glob("chunk_*.npz")):
            try:
                r = _read_chunk(p)
                t = None if want is None else want.get(r["index"])
                if p != self.path(r["index"]) or (want is not None and (
                        t is None or r["start"] != t.start or len(r["status"]) != len(t.U)
                        or ("extras" in r) != bool(t.extras) or ("constraints" in r) != (t.requirements is not None))):
                    raise ValueError("its content is not the chunk its name says")
            except Exception:  # cut off, emptied or altered (zip, npy and digest errors): run it again
                self.damaged.append(p.name)
                continue
            out[r["index"]] = r
        return out

    def save(self, r: dict) -> None:
        """Keep a finished chunk: written whole, synced to the disk, then renamed into place.

        Parameters
        ----------
        r : dict
            :func:`evaluate_chunk`'s result (with a digest of its arrays, checked when read).
        """
        import io

        arrays = _arrays(r)
        buf = io.BytesIO()
        np.savez(buf, digest=np.array(_digest(arrays)), **arrays)
        tmp = self.dir / f".tmp_{r['index']:06d}.npz"
        _write(tmp, buf.getvalue(), then=self.path(r["index"]))

    def discard_if_empty(self) -> None:
        """Remove the folder if no chunk was kept in it (a run stopped before its first chunk
        leaves nothing behind to block the next one)."""
        if self._lock is not None and not any(self.dir.glob("chunk_*.npz")):
            shutil.rmtree(self.dir, ignore_errors=True)

    def close(self) -> None:
        """Release the folder's lock (the folder stays)."""
        if self._lock is not None:
            os.close(self._lock)
            self._lock = None

    def remove(self) -> None:
        """Remove the folder (the outputs are in place), then release its lock."""
        shutil.rmtree(self.dir, ignore_errors=True)
        self.close()


def _arrays(r: dict) -> dict:
    out = {"index": np.asarray(r["index"]), "start": np.asarray(r["start"]), "metrics": np.asarray(r["metrics"]),
           "status": np.asarray(r["status"]), "messages": np.array(r["messages"], dtype=str),
           "steps": np.asarray(r["steps"]), "seconds": np.asarray(r["seconds"])}
    for k in ("constraints", "extras"):
        if k in r:
            out[k] = np.asarray(r[k])
    return out


def _digest(arrays: dict) -> str:
    """SHA-256 of a chunk's arrays (names, dtypes, shapes and bytes), so that a byte changed
    anywhere in a kept chunk is found, whatever the zip format checks or not."""
    h = hashlib.sha256()
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(f"{k}:{a.dtype.str}:{a.shape};".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _read_chunk(p: Path) -> dict:
    with np.load(p, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k != "digest"}
        if "digest" not in z.files or str(z["digest"]) != _digest(arrays):
            raise ValueError("its digest does not match its content")
    r = {"index": int(arrays["index"]), "start": int(arrays["start"]), "metrics": arrays["metrics"],
         "status": arrays["status"], "messages": [str(m) for m in arrays["messages"]],
         "steps": int(arrays["steps"]), "seconds": float(arrays["seconds"])}
    if r["metrics"].shape != (len(r["status"]), 4, NMET) or len(r["messages"]) != len(r["status"]):
        raise ValueError("its arrays do not have one row per member")
    for k in ("constraints", "extras"):
        if k in arrays:
            if len(arrays[k]) != len(r["status"]):
                raise ValueError(f"its {k} do not have one row per member")
            r[k] = arrays[k]
    return r


_STAMP_FILES = {".lock", "campaign.json"}  # what a partial folder holds from its creation on


def _foreign_entries(folder: Path) -> list[str] | None:
    """None if ``folder`` is a partial folder qmadrc made (its stamp or lock, chunks and chunks
    being written, nothing else), else the names in it that qmadrc would not have put there."""
    if folder.is_symlink() or not folder.is_dir():
        return [folder.name]
    names = sorted(p.name for p in folder.iterdir())
    other = [n for n in names if n not in _STAMP_FILES and not fnmatch.fnmatch(n, "chunk_*.npz")
             and not fnmatch.fnmatch(n, ".tmp_*.npz")]
    return other if other or not _STAMP_FILES & set(names) else None


def _write(path: Path, data: bytes, then: Path | None = None) -> None:
    """Write ``data`` to ``path`` and fsync it; with ``then``, rename it there and fsync the
    folder, so that a kept file is whole on the disk even after a power cut."""
    with open(path, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    if then is not None:
        os.replace(path, then)
        _sync_dir(then.parent)


def _sync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # (a platform without folder descriptors)
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _lock(folder: Path) -> int | None:
    """Take ``folder/.lock`` for this process, or refuse naming the process that holds it."""
    if fcntl is None:
        return None
    fd = os.open(folder / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        try:
            pid = os.pread(fd, 32, 0).decode().strip() or "?"
        except OSError:
            pid = "?"
        os.close(fd)
        raise ScenarioError(f"{folder} is in use by another qmadrc campaign (process {pid}) writing the same --out: "
                            f"wait for it to finish, or stop it and rerun with --resume") from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, str(os.getpid()).encode(), 0)
    return fd


# --- progress ---------------------------------------------------------------------------------


class Progress:
    """The campaign's progress line on stderr, at most twice a second, with the time left.

    Parameters
    ----------
    total : int
        Members in the campaign.
    done : int, default 0
        Members already done (kept chunks of a resumed run); the rate counts only the others.
    quiet : bool, default False
        Print nothing.
    """

    def __init__(self, total: int, done: int = 0, quiet: bool = False):
        self.total, self.done, self.quiet = total, done, quiet
        self.t0 = time.perf_counter()
        self.start_done = done
        self.last = 0.0

    def update(self, n: int) -> None:
        """Count ``n`` more members done and print the line if it is due (always at the end).

        Parameters
        ----------
        n : int
        """
        self.done += n
        now = time.perf_counter()
        if self.quiet or (now - self.last < 0.5 and self.done < self.total):
            return
        self.last = now
        el = now - self.t0
        rate = (self.done - self.start_done) / el if el > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("inf")
        tail = "" if self.done >= self.total else f", about {eta:.0f} s left"
        print(f"campaign: {self.done:,} / {self.total:,} members ({100 * self.done / self.total:.0f} %), "
              f"{el:.1f} s{tail}", file=sys.stderr, flush=True)


# --- backends ---------------------------------------------------------------------------------


def run_local(tasks, store: Store | None, progress: Progress, threads: int | None) -> list[dict]:
    """Chunk after chunk through the batch kernel; the next chunk's members are built in a
    second thread meanwhile (the kernel releases the GIL), so the cores do not wait for Python.

    Parameters
    ----------
    tasks : list of Chunk
        The chunks to run (their ``threads`` is set here).
    store : Store or None
        Where each finished chunk is kept; None to keep none.
    progress : Progress
    threads : int or None
        numba threads for the batch kernel; None for numba's setting.

    Returns
    -------
    list of dict
        :func:`evaluate_chunk`'s results, in the order of ``tasks``.
    """
    from concurrent.futures import ThreadPoolExecutor

    out = []
    if not tasks:
        return out
    with ThreadPoolExecutor(1) as pool:
        nxt = pool.submit(prepare, tasks[0])
        for k, t in enumerate(tasks):
            t.threads = threads
            prepared = nxt.result()
            if k + 1 < len(tasks):
                nxt = pool.submit(prepare, tasks[k + 1])
            r = simulate_prepared(t, prepared)
            if store is not None:
                store.save(r)
            out.append(r)
            progress.update(len(t.U))
    return out


def check_scheduler(address) -> str:
    """Refuse a ``--scheduler`` that names no reachable kind of Dask scheduler, before anything
    starts (shared by ``qmadrc campaign`` and ``qmadrc tune``).

    Parameters
    ----------
    address : str
        ``local`` (a LocalCluster here) or ``SCHEME://HOST:PORT`` with SCHEME one of
        :data:`SCHEMES` and PORT from 1 to 65535.

    Returns
    -------
    str
        ``address`` unchanged.

    Raises
    ------
    ScenarioError
        Naming ``--scheduler`` and what it takes.
    """
    from urllib.parse import urlsplit

    form = "give 'local' or an address such as tcp://HOST:8786"
    if not isinstance(address, str) or not address.strip():
        raise ScenarioError(f"--scheduler is empty: {form}")
    if address == "local":
        return address
    scheme, sep, rest = address.partition("://")
    if not sep:
        raise ScenarioError(f"--scheduler {address!r}: {form}")
    if scheme in UNSUPPORTED:
        raise ScenarioError(f"--scheduler {address!r}: the {scheme}:// protocol {UNSUPPORTED[scheme]}; qmadrc "
                            f"connects over {' or '.join(s + '://' for s in SCHEMES)} (for a scheduler elsewhere, "
                            f"for example through an SSH tunnel to its tcp port)")
    if scheme not in SCHEMES:
        raise ScenarioError(f"--scheduler {address!r}: unknown protocol {scheme!r}; qmadrc connects over "
                            f"{' or '.join(s + '://' for s in SCHEMES)} ({form})")
    try:
        u = urlsplit(f"//{rest}")
        port = u.port
    except ValueError:
        u, port = None, None
    if u is None or not u.hostname or port is None or u.path or u.query or u.fragment or "@" in rest:
        raise ScenarioError(f"--scheduler {address!r}: needs a host and a port from 1 to 65535 ({form})")
    if not 1 <= port <= 65535:
        raise ScenarioError(f"--scheduler {address!r}: the port must be from 1 to 65535 ({form})")
    return address


def _quiet_dask() -> None:
    """Dask's own log lines (a nanny's "worker process still alive ... killing" at every close, a
    busy dashboard port) say nothing a campaign's user can act on: errors only."""
    import logging

    os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "error")  # the worker processes read it
    for name in ("distributed", "distributed.nanny", "distributed.scheduler", "distributed.worker"):
        logging.getLogger(name).setLevel(logging.ERROR)


def connect(scheduler: str, workers: int | None):
    """A Dask client: ``local`` starts a LocalCluster of ``workers`` processes (one thread each);
    an address must answer within CONNECT_TIMEOUT seconds.

    Parameters
    ----------
    scheduler : str
        ``local`` or ``SCHEME://HOST:PORT`` (:func:`check_scheduler`).
    workers : int or None
        Worker processes of a local cluster (None: one per core); unused with an address.

    Returns
    -------
    tuple
        ``(distributed.Client, LocalCluster or None)``.

    Raises
    ------
    qmadrc.errors.ScenarioError
        If Dask distributed is not installed, or no scheduler answers at the address.
    """
    check_scheduler(scheduler)
    try:
        from distributed import Client, LocalCluster
    except ImportError as e:
        raise ScenarioError(f"--scheduler needs Dask distributed ({e}): pip install 'qmadrc[dask]'") from None
    _quiet_dask()
    if scheduler == "local":
        # No dashboard; its HTTP server (Dask starts one regardless) on a free port, not 8787.
        cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                               dashboard_address=None, scheduler_kwargs={"dashboard_address": ":0"})
        return Client(cluster), cluster
    try:
        return Client(scheduler, timeout=CONNECT_TIMEOUT), None
    except (OSError, TimeoutError, ValueError) as e:
        raise ScenarioError(f"--scheduler {scheduler}: no Dask scheduler answered within {CONNECT_TIMEOUT:g} s "
                            f"({type(e).__name__}: {e}); nothing was written") from None
    except Exception as e:  # noqa: BLE001 - Dask's own refusal of an address (its types vary by protocol)
        raise ScenarioError(f"--scheduler {scheduler}: Dask could not connect ({type(e).__name__}: {e}); "
                            f"nothing was written") from None


def run_dask(tasks, store: Store | None, progress: Progress, client) -> list[dict]:
    """The chunks on a connected Dask ``client``, kept as they finish.

    Parameters
    ----------
    tasks : list of Chunk
        The chunks (each run on one numba thread of a worker).
    store : Store or None
        Where each finished chunk is kept; None to keep none.
    progress : Progress
    client : distributed.Client

    Returns
    -------
    list of dict
        :func:`evaluate_chunk`'s results, in the order they finished; the futures left are
        cancelled if this stops early (Ctrl-C, an error).
    """
    from distributed import as_completed

    futures = []
    try:
        for t in tasks:
            t.threads = 1
        futures = client.map(evaluate_chunk, tasks, pure=False)
        out = []
        for fut in as_completed(futures):
            r = fut.result()
            if store is not None:
                store.save(r)
            out.append(r)
            progress.update(len(r["status"]))
        return out
    finally:
        for f in futures:
            f.cancel()


# --- the tuner's batches on a cluster -------------------------------------------------------------


def tune_chunk(st, every: int, tables: tuple) -> tuple:
    """One slice of a tuning batch on a Dask worker, on one numba thread (the worker is one
    process of many): the tuner's own kernel, so the numbers are those of a local batch.

    Parameters
    ----------
    st : qmadrc.batch.Stacked
        The slice's members.
    every : int
        Read the requirements on every ``every``-th control period.
    tables : tuple
        The problem's tables (:func:`qmadrc.tuning.run_stacked`).

    Returns
    -------
    tuple of numpy.ndarray
        As :func:`qmadrc.tuning.run_stacked`.
    """
    import numba

    from ..tuning import run_stacked

    old = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        return run_stacked(st, every, tables)
    finally:
        numba.set_num_threads(old)


class TuneBackend:
    """``tuning.tune(..., backend=TuneBackend("local", 2))``: every batch of the search (the
    robust samples of each design, the finite-difference designs) split across the cluster's
    workers, each running the tuner's kernel on its slice.

    Parameters
    ----------
    scheduler : str
        ``local`` or a scheduler's address (:func:`connect`).
    workers : int or None, default None
        Worker processes of a local cluster (None: one per core).

    Raises
    ------
    qmadrc.errors.ScenarioError
        As :func:`connect`.
    """

    def __init__(self, scheduler: str, workers: int | None = None):
        self.client, self.cluster = connect(scheduler, workers)
        self.scheduler = scheduler
        self.workers = max(1, len(self.client.scheduler_info().get("workers", {})))

    def run(self, st, every: int, rows: int, ncol: int, tables: tuple) -> tuple:
        """A tuning batch split in one slice per worker (:func:`tune_chunk`), joined in order.

        Parameters
        ----------
        st : qmadrc.batch.Stacked
            The batch's members.
        every : int
            Read the requirements on every ``every``-th control period.
        rows : int
            Log rows per member (the local path's buffer size; each worker sizes its own).
        ncol : int
            Columns of the lean log (likewise unused here).
        tables : tuple
            The problem's tables (:func:`qmadrc.tuning.run_stacked`).

        Returns
        -------
        tuple of numpy.ndarray
            ``(MET, INFO, STATUS, CONS, ISE)`` of every member, as a local batch's.
        """
        n = len(st)
        k = min(n, self.workers)
        edges = np.linspace(0, n, k + 1).round().astype(int)
        futures = [self.client.submit(tune_chunk, st.take(slice(a, b)), every, tables, pure=False)
                   for a, b in zip(edges[:-1], edges[1:])]
        parts = self.client.gather(futures)
        return tuple(np.concatenate([p[j] for p in parts]) for j in range(5))

    def close(self) -> None:
        """Close the client, and the cluster if :func:`connect` started one."""
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
