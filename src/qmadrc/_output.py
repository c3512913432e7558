"""Output folders written whole or not at all, never merged with what was there.

A command writes into a hidden staging folder beside ``--out`` and, only when everything is
written, swaps it into place. Every output carries a marker listing the files qmadrc wrote,
so a previous output can be told from a user's folder: a previous output is replaced whole;
a folder holding anything else is refused (``--force`` replaces it anyway).

``--out`` a symbolic link (to an earlier output, or dangling) is resolved: the output is written
where the link points and the link itself stays, so a ``latest -> runs/r12`` link a user keeps
goes on pointing at the new output. Replacing the link by a real folder would lose it, and
refusing would make such links useless.

A staging folder carries a mark naming the process that made it (:data:`STAGING_MARK`): only a
folder with that mark, whose process is gone, is ever cleaned up; a user's folder of a similar
name is never touched.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

from .errors import ScenarioError

MARKER = ".qmadrc-output.json"
STAGING_MARK = ".qmadrc-staging.json"  # inside a staging folder while it is one: {"pid", "dest"}
_STAGE = ".qmadrc-stage-"
_OLD = ".qmadrc-old-"


def _files(root: Path) -> set[str]:
    return {p.relative_to(root).as_posix() for p in root.rglob("*") if not p.is_dir()}


def _dirs(root: Path) -> set[str]:
    return {p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_dir() and not p.is_symlink()}


def _foreign(out: Path) -> list[str]:
    """Files and folders in ``out`` that qmadrc did not write there (all of them without a
    marker). A folder counts too: an empty one of the user's would be lost with the output."""
    files = _files(out) - {MARKER}
    try:
        marker = json.loads((out / MARKER).read_text())
        ours = set(marker["files"])
        our_dirs = set(marker.get("dirs", ()))
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        ours, our_dirs = set(), set()
    our_dirs |= {parent.as_posix() for f in ours for parent in Path(f).parents if parent != Path(".")}
    return sorted((files - ours) | {f"{d}/" for d in _dirs(out) - our_dirs})


def check_out(out: str, force: bool = False) -> Path:
    """Refuse an unusable ``--out`` before any work is done; returns it as an absolute path.

    Parameters
    ----------
    out : str
        The output folder as the user gave it (``~`` expanded; a symbolic link is resolved to
        where it points).
    force : bool, default False
        Accept a folder holding files qmadrc did not write there (it will be replaced whole).

    Returns
    -------
    pathlib.Path
        The resolved absolute path.

    Raises
    ------
    qmadrc.errors.ScenarioError
        If ``out`` is empty, a loop of links, the current folder or one above it, an existing
        file, a folder holding foreign files (without ``force``), or cannot be created.
    """
    if not out or not out.strip():
        raise ScenarioError("--out is empty: give the output folder")
    try:
        p = Path(out).expanduser().resolve()  # a symbolic link: where it points (the module's docstring)
    except (RuntimeError, OSError) as e:  # a loop of links (RuntimeError before Python 3.13)
        raise ScenarioError(f"--out {out!r} cannot be resolved ({e}): it is a loop of symbolic links") from None
    cwd = Path.cwd().resolve()
    if p == cwd or p in cwd.parents or p.parent == p:
        raise ScenarioError(f"--out {out!r} is the current folder or one above it: give the output a folder "
                            f"of its own (it is replaced whole)")
    if p.exists() and not p.is_dir():
        raise ScenarioError(f"--out {out!r} exists and is not a folder")
    if p.is_dir() and not force:
        foreign = _foreign(p)
        if foreign:
            raise ScenarioError(
                f"--out {out!r} holds files qmadrc did not write there ({', '.join(foreign[:3])}"
                f"{', ...' if len(foreign) > 3 else ''}); an output folder is replaced whole, so choose a new "
                f"or empty folder, or pass --force to replace it")
    anc = p.parent
    while not anc.exists():
        anc = anc.parent
    if not anc.is_dir() or not os.access(anc, os.W_OK | os.X_OK):
        raise ScenarioError(f"--out {out!r}: cannot create it ({str(anc)!r} is not a writable folder)")
    return p


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists (one of another user's counts; a pid too large for the
    system is taken as alive, so that what it marks is never removed).

    Parameters
    ----------
    pid : int
        The process id to probe (with signal 0: nothing is sent).

    Returns
    -------
    bool
        False only when the system says there is no such process.
    """
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def _mark(folder: Path, dest: Path) -> None:
    (folder / STAGING_MARK).write_text(json.dumps({"pid": os.getpid(), "dest": dest.name}))


def clean_stale(folder: Path) -> None:
    """Remove staging folders left by qmadrc processes that were killed (SIGKILL cannot be caught).

    Only a folder named as qmadrc names them and holding its :data:`STAGING_MARK`, whose process
    is no longer alive, is touched. A previous output caught mid-swap (in a ``.qmadrc-old-``
    folder, its destination gone) is put back rather than deleted.

    Parameters
    ----------
    folder : pathlib.Path
        The folder whose ``.qmadrc-*`` children are examined (the parent of an output folder).
    """
    for d in folder.glob(".qmadrc-*"):
        if d.is_symlink() or not d.is_dir() or not d.name.startswith((_STAGE, _OLD)):
            continue
        try:
            mark = json.loads((d / STAGING_MARK).read_text())
            pid, dest = int(mark["pid"]), folder / str(mark["dest"])
        except (OSError, ValueError, KeyError, TypeError):
            continue  # not a folder qmadrc made: never touched
        if pid == os.getpid() or pid_alive(pid):
            continue
        if d.name.startswith(_OLD) and (d / "out").is_dir() and dest.parent == folder and not os.path.lexists(dest):
            with contextlib.suppress(OSError):
                os.rename(d / "out", dest)
        shutil.rmtree(d, ignore_errors=True)


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def staged(out: str, force: bool = False):
    """A scratch folder, swapped into place at ``out`` only if the block succeeds.

    A context manager: the ``with`` block writes into the folder it yields; on normal exit the
    folder gets its :data:`MARKER` and replaces ``out`` whole; on an exception it is removed and
    ``out`` is left as it was.

    Parameters
    ----------
    out : str
        The output folder (checked by :func:`check_out`, before and again after the block).
    force : bool, default False
        Replace a folder holding files qmadrc did not write.

    Yields
    ------
    pathlib.Path
        The staging folder, beside ``out`` in the same parent folder.
    """
    dest = check_out(out, force)
    dest.parent.mkdir(parents=True, exist_ok=True)
    clean_stale(dest.parent)
    tmp = Path(tempfile.mkdtemp(prefix=f"{_STAGE}{os.getpid()}-", dir=dest.parent))
    try:
        _mark(tmp, dest)
        yield tmp
        (tmp / STAGING_MARK).unlink(missing_ok=True)  # the output's own files only (a killed swap leaves tmp behind)
        (tmp / MARKER).write_text(json.dumps({"files": sorted(_files(tmp)), "dirs": sorted(_dirs(tmp))}, indent=1))
        tmp.chmod(0o777 & ~_umask())  # mkdtemp makes it 0700
        check_out(out, force)  # again: something may have appeared there meanwhile
        if dest.exists():
            old = Path(tempfile.mkdtemp(prefix=f"{_OLD}{os.getpid()}-", dir=dest.parent))
            _mark(old, dest)
            os.rename(dest, old / "out")
            os.rename(tmp, dest)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(tmp, dest)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
