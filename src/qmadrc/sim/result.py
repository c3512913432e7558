"""Simulation results: the logged signals, by name, with CSV output."""

from __future__ import annotations

import csv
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

    def to_csv(self, path) -> None:
        """Write the signals as CSV: the column names, then one row per sample, floats as their
        repr (exact).

        Parameters
        ----------
        path : path-like
            The file to write (replaced if it exists).
        """
        with Path(path).open("w", newline="") as f:
            csv.writer(f).writerow(self.columns)
            f.write(_rows(self.data))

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
    # row write the same bytes as csv.writer in two thirds of the time.
    return "".join([",".join(map(repr, row)) + "\r\n" for row in data.tolist()])
