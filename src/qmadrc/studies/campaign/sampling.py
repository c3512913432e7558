"""Sampling plans: points of the unit hypercube (scipy.stats.qmc, or SALib's sensitivity
designs), mapped through each parameter's inverse CDF; per-member seeds."""

from __future__ import annotations

import warnings

import numpy as np

# Quantiles are kept inside (0, 1): an unbounded distribution's inverse CDF is infinite at
# the ends (and a random or Sobol point can be exactly 0).
U_EDGE = 1e-12


def unit_plan(plan: str, n: int, d: int, seed: int) -> np.ndarray:
    """(n, d) points in (0, 1): ``random`` (numpy's PCG64), ``lhs`` (Latin hypercube) or
    ``sobol`` (scrambled Sobol sequence; balanced for n a power of 2).

    Parameters
    ----------
    plan : {"random", "lhs", "sobol"}
        The design.
    n : int
        Number of points (members).
    d : int
        Number of dimensions (varied parameters).
    seed : int
        The design's seed.

    Returns
    -------
    numpy.ndarray
        (n, d), clipped to [U_EDGE, 1 - U_EDGE].
    """
    from scipy.stats import qmc

    if plan == "random":
        U = np.random.default_rng(seed).random((n, d))
    elif plan == "lhs":
        U = qmc.LatinHypercube(d, seed=np.random.default_rng(seed)).random(n)
    else:
        with warnings.catch_warnings():  # "balance properties ... n = 2^m": true, and documented
            warnings.simplefilter("ignore", UserWarning)
            U = qmc.Sobol(d, scramble=True, seed=np.random.default_rng(seed)).random(n)
    return np.clip(U, U_EDGE, 1.0 - U_EDGE)


def salib_problem(params) -> dict:
    """SALib's problem dict for the varied parameters, each on the unit interval (mapped later).

    Parameters
    ----------
    params : sequence
        The campaign's parameters (each with its ``key``).

    Returns
    -------
    dict
        ``num_vars``, ``names`` (the keys) and ``bounds`` ([0, 1] each).
    """
    return {"num_vars": len(params), "names": [p.key for p in params], "bounds": [[0.0, 1.0]] * len(params)}


def sensitivity_plan(sens, params, n: int, seed: int) -> np.ndarray:
    """SALib's design in the unit hypercube: Saltelli's (n (d + 2) points, first and total
    order) or Morris trajectories (n (d + 1) points on ``levels`` levels, moved to the middle
    of equal-probability bins so that unbounded distributions stay finite).

    Parameters
    ----------
    sens : object
        The campaign's ``[sensitivity]``: its ``method`` (``"sobol"`` or ``"morris"``) and, for
        Morris, ``levels``.
    params : sequence
        The varied parameters.
    n : int
        Base sample count (Saltelli) or number of trajectories (Morris).
    seed : int
        The design's seed.

    Returns
    -------
    numpy.ndarray
        (points, d), clipped to [U_EDGE, 1 - U_EDGE].
    """
    problem = salib_problem(params)
    if sens.method == "sobol":
        from SALib.sample import sobol

        U = sobol.sample(problem, n, calc_second_order=False, scramble=True, seed=seed)
    else:
        from SALib.sample import morris

        U = morris.sample(problem, n, num_levels=sens.levels, seed=seed)
        U = (U * (sens.levels - 1) + 0.5) / sens.levels
    return np.clip(U, U_EDGE, 1.0 - U_EDGE)


def values(params, U: np.ndarray) -> list:
    """Each parameter's column of values (a list for a choice of non-numbers).

    Parameters
    ----------
    params : sequence
        The varied parameters (each with its inverse CDF ``ppf``).
    U : numpy.ndarray
        (n, d) unit-hypercube points, column j for parameter j.

    Returns
    -------
    list
        One array (or list) of n values per parameter.
    """
    return [p.ppf(U[:, j]) for j, p in enumerate(params)]


def member_seeds(seed: int, n: int) -> np.ndarray:
    """One 53-bit seed per member from the campaign's seed: the same member gets the same
    noise and turbulence whatever the chunking, the backend or the order.

    Parameters
    ----------
    seed : int
        The campaign's seed.
    n : int
        Number of members.

    Returns
    -------
    numpy.ndarray
        (n,) int64, each in [0, 2**53).
    """
    ss = np.random.SeedSequence(seed)
    return (ss.generate_state(n, np.uint64) >> np.uint64(11)).astype(np.int64)
