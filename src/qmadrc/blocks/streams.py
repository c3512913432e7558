"""The seeded noise streams of a run: splitmix64 generators and the normals drawn from them.

Role: one place for the random numbers the compiled loop draws (the outputs' sensor noise, the
other measured quantities', the inertial unit's, the turbulence's), each stream a one-element
``uint64`` array advanced in place, so that a run's numbers depend on its seed only (not on the
thread, the batch or the order).

- :func:`splitmix`: the next 64 bits (Steele, Lea and Flood's SplitMix64).
- :func:`uniform53`: their top 53 bits as a double in [0, 1).
- :func:`gauss`: one standard normal by Box-Muller (the streams of earlier releases, bit for bit).
- :func:`normals`: standard normals by Marsaglia and Tsang's ziggurat (the inertial unit's stream).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_U53 = 1.0 / 9007199254740992.0


@njit(cache=True, error_model="numpy")
def splitmix(state):
    """The next 64 bits of a SplitMix64 stream.

    Parameters
    ----------
    state : ndarray of uint64, shape (1,)
        The stream's state, advanced in place.

    Returns
    -------
    numpy.uint64
    """
    state[0] += np.uint64(0x9E3779B97F4A7C15)
    z = state[0]
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@njit(cache=True, error_model="numpy")
def uniform53(u):
    """The top 53 bits of ``u`` as a double in [0, 1).

    The conversion goes through int64, which x86 does in one instruction (a uint64 takes a branch
    and two conversions); the value is the same.

    Parameters
    ----------
    u : numpy.uint64

    Returns
    -------
    float
    """
    return float(np.int64(u >> np.uint64(11))) * _U53


@njit(cache=True, error_model="numpy")
def gauss(state):
    """One standard normal by Box-Muller (its cosine branch) from the stream ``state``.

    Parameters
    ----------
    state : ndarray of uint64, shape (1,)
        The stream, advanced by two draws.

    Returns
    -------
    float
    """
    u1 = uniform53(splitmix(state)) + 0.5 * _U53
    u2 = uniform53(splitmix(state))
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


def _ziggurat(n: int = 128, r: float = 3.442619855899, v: float = 9.91256303526217e-3):
    """Marsaglia and Tsang's (2000) ziggurat for the standard normal: ``n`` layers of area ``v``
    under exp(-x^2/2), the base one with the tail beyond ``r``. Returns the layers' edges x[0..n]
    (x[0] = v / f(r), x[1] = r, x[n] = 0) and f at them."""
    f = lambda t: math.exp(-0.5 * t * t)  # noqa: E731
    x = np.empty(n + 1)
    x[0], x[1] = v / f(r), r
    for i in range(1, n - 1):
        x[i + 1] = math.sqrt(-2.0 * math.log(v / x[i] + f(x[i])))
    x[n] = 0.0
    return x, np.exp(-0.5 * x * x)


_ZX, _ZF = _ziggurat()


@njit(cache=True, error_model="numpy")
def _normal_slow(rng, i, x):
    # The ziggurat's rare cases (about 1 % of draws): layer i's wedge, or the base layer's tail.
    while True:
        if i == 0:  # the tail beyond r (Marsaglia 1964)
            while True:
                a = -math.log(1.0 - uniform53(splitmix(rng))) / _ZX[1]
                b = -math.log(1.0 - uniform53(splitmix(rng)))
                if 2.0 * b > a * a:
                    return _ZX[1] + a
        y = _ZF[i] + uniform53(splitmix(rng)) * (_ZF[i + 1] - _ZF[i])
        if y < math.exp(-0.5 * x * x):  # under the curve, in the wedge beside the layer's rectangle
            return x
        u = splitmix(rng)  # rejected: a new draw
        i = int(u & np.uint64(127))
        x = uniform53(u) * _ZX[i]
        if x < _ZX[i + 1]:
            return x


@njit(cache=True, error_model="numpy")
def normals(rng, out, start, n):
    """``n`` standard normals into ``out[start:start + n]`` from the stream ``rng``.

    Marsaglia and Tsang's ziggurat (128 layers): one 64-bit draw (layer, sign, a 53-bit uniform)
    and a compare for about 99 % of them. Measured here at 7 ns a normal against 36 ns for
    Box-Muller's log, square root and sine (the inertial unit draws up to 9 a period).

    Parameters
    ----------
    rng : ndarray of uint64, shape (1,)
        The stream, advanced in place.
    out : ndarray
        Written at ``start .. start + n - 1``.
    start, n : int
    """
    for j in range(start, start + n):
        u = splitmix(rng)
        i = int(u & np.uint64(127))
        x = uniform53(u) * _ZX[i]
        if not x < _ZX[i + 1]:
            x = _normal_slow(rng, i, x)
        out[j] = -x if (u >> np.uint64(7)) & np.uint64(1) else x
