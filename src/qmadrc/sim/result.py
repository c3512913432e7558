"""Simulation results: the logged signals, by name, with CSV output."""

from __future__ import annotations

import contextlib
import csv
import os
import signal
import sys
from pathlib import Path

import numpy as np


class Result:
    """Logged closed-loop signals. ``result["z"]`` is a column; ``result.t`` the time.

    Parameters
    ----------
    data : numpy.ndarray
        (n, m) samples, one row per logged instant, one column per signal (SI units: rad, m, s,
        N).
    columns : iterable of str
        The m signal names, in column order (``"t"`` among them).
    scenario : qmadrc.scenario.Scenario or None, default None
        The scenario that was run, kept as ``scenario``.
    metrics : numpy.ndarray or None, default None
        (4, NMET) channel metrics accumulated online at every period (:mod:`qmadrc.metrics`),
        kept as ``online_metrics``; None for a fully logged run.
    warnings : iterable, default ()
        What the run warned of (e.g. leaving the model's validity range), kept as ``warnings``.
    """

    def __init__(self, data: np.ndarray, columns, scenario=None, metrics=None, warnings=()):
        self.data = data
        self.warnings = list(warnings)  # what engine.run warned of (e.g. leaving the model's validity range)
        self.online_metrics = metrics  # (4, NMET) accumulated at full rate, or None
        self.columns = tuple(columns)
        self._index = {c: i for i, c in enumerate(self.columns)}
        self.scenario = scenario

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.data[:, self._index[name]]
        except KeyError:
            raise KeyError(f"no signal {name!r}; signals are: {', '.join(self.columns)}") from None

    def __contains__(self, name: str) -> bool:
        return name in self._index

    def __len__(self) -> int:
        return self.data.shape[0]

    @property
    def t(self) -> np.ndarray:
        """The time column, s."""
        return self["t"]

    def to_csv(self, path, processes: int = 1) -> None:
        """Write the signals as CSV: the column names, then one row per sample, floats as their
        repr (exact).

        ``processes`` > 1 formats the rows in that many processes at once, forked (Linux; one
        process elsewhere); the file is the same bytes.

        Parameters
        ----------
        path : str or os.PathLike
            The file to write (replaced).
        processes : int, default 1
            Processes formatting the rows (a positive integer; fewer are used for short logs).
        """
        path = Path(path)
        chunks = _chunks(len(self.data), _processes(processes))
        children = []
        try:
            for a, b in chunks[1:]:
                children.append(_fork_rows(self.data[a:b]))
            mine = _rows(self.data[slice(*chunks[0])])
            with path.open("w", newline="") as f:
                csv.writer(f).writerow(self.columns)
                f.write(mine)
                del mine
                for (a, b), child in zip(chunks[1:], children):
                    part = child.rows()
                    if part is None:  # the child failed: its part is formatted here
                        f.write(_rows(self.data[a:b]))
                    else:
                        f.flush()
                        f.buffer.write(part)
        finally:
            for child in children:
                child.stop()

    @classmethod
    def read_csv(cls, path) -> "Result":
        """A Result from a CSV file written by :meth:`to_csv` (no scenario, no online metrics).

        Parameters
        ----------
        path : str or os.PathLike
            The CSV file: a header of column names, then rows of numbers.

        Returns
        -------
        Result
        """
        with Path(path).open() as f:
            header = next(csv.reader(f))
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        return cls(data, header)


def _rows(data: np.ndarray) -> str:
    # repr-exact floats keep the file a faithful record of the run; tolist() and one join per
    # row write the same bytes as csv.writer in two thirds of the time. float repr is most of
    # the cost, hence the processes.
    return "".join([",".join(map(repr, row)) + "\r\n" for row in data.tolist()])


def _processes(n) -> int:
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise ValueError(f"processes must be a positive integer, got {n!r}")
    return n if n == 1 or hasattr(os, "fork") and sys.platform.startswith("linux") else 1


def _chunks(m: int, n: int) -> list:
    """``n`` contiguous (start, stop) row ranges covering ``m`` rows (fewer if rows are few)."""
    n = max(1, min(n, m // 1000))  # for fewer rows per process a fork saves next to nothing
    edges = [m * k // n for k in range(n + 1)]
    return list(zip(edges[:-1], edges[1:]))


class _Child:
    """A forked process formatting rows into a pipe."""

    def __init__(self, pid: int, fd: int):
        self.pid, self.fd = pid, fd

    def rows(self) -> bytes | None:
        """Its rows (ASCII), or None if it failed."""
        with os.fdopen(self.fd, "rb") as f:
            self.fd = None
            data = f.read()
        _, status = os.waitpid(self.pid, 0)
        self.pid = None
        return data if status == 0 else None

    def stop(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None
        if self.pid is not None:
            with contextlib.suppress(OSError):
                os.kill(self.pid, signal.SIGKILL)
                os.waitpid(self.pid, 0)
            self.pid = None


def _fork_rows(data: np.ndarray) -> _Child:
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: its text into the pipe, and out without any of the parent's exit work
        code = 1
        try:
            os.close(r)
            with os.fdopen(w, "wb") as f:
                f.write(_rows(data).encode())
            code = 0
        finally:
            os._exit(code)
    os.close(w)
    return _Child(pid, r)
