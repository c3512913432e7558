"""The actuator block: the ``[actuators]`` keys and their slots of the plant block ``P``.

Role: the configuration side of :mod:`qmadrc.model.actuators` (the compiled rotor dynamics).
Every key is off by default, so a scenario without ``[actuators]`` runs as before, bit for bit:
the mixer's rotor speeds act on the plant at once.

Reads: the scenario's ``[actuators]`` section and the plant's RK4 step.
Writes: ``P[ACT_*]`` (:func:`pack`).
"""

from __future__ import annotations

import math

from . import _layout as L
from ..config.fields import Table, number_key, section_class
from ..model import actuators as _model
from ..model.actuators import MAX_DELAY_PERIODS

MAX_RESOLUTION = 2**24

ACTUATORS_TABLE = Table("actuators", [
    number_key("motor_time_constant", 0.0, "first-order motor lag per rotor, s (0: the rotors reach their "
               "commanded speed at once); 0.02-0.04 s is typical of 5-10 inch propellers", lo=0.0, hi=1.0),
    number_key("slew_rate", 0.0, "largest rate of change of a rotor's speed, rad/s^2 (0: no limit)",
               lo=0.0, hi=1e7),
    number_key("delay_periods", 0, "command delay, whole control periods (0: none)", lo=0,
               hi=MAX_DELAY_PERIODS, integer=True),
    number_key("resolution", 0, "command levels between zero and full speed (0: continuous; e.g. 2000 for "
               "DShot's 11-bit throttle)", lo=0, hi=MAX_RESOLUTION, integer=True),
])
Actuators = section_class("Actuators", ACTUATORS_TABLE, __name__,
                          "Rotor dynamics between the mixer and the plant: the keys of ACTUATORS_TABLE.")


def on(actuators) -> bool:
    """Whether any rotor dynamics is on.

    Parameters
    ----------
    actuators : Actuators

    Returns
    -------
    bool
    """
    return bool(actuators.motor_time_constant or actuators.slew_rate or actuators.delay_periods
                or actuators.resolution)


def pack(P, actuators, h: float) -> None:
    """Write ``[actuators]`` into the plant block's ``ACT_*`` slots.

    Parameters
    ----------
    P : numpy.ndarray
        The plant block, written in place.
    actuators : Actuators
        The ``[actuators]`` section.
    h : float
        The plant's RK4 step, s (``1 / controller.rate_hz / simulation.substeps``).
    """
    P[L.ACT_ON] = 1.0 if on(actuators) else 0.0
    P[L.ACT_TAU] = float(actuators.motor_time_constant)
    P[L.ACT_SLEW] = float(actuators.slew_rate)
    P[L.ACT_DELAY] = float(actuators.delay_periods)
    P[L.ACT_RES] = float(actuators.resolution)
    P[L.ACT_W:L.ACT_W + 4] = math.nan
    _model.derive(P, h)


def describe(actuators) -> str:
    """One line naming the rotor dynamics that are on ("instant rotors" when none).

    Parameters
    ----------
    actuators : Actuators

    Returns
    -------
    str
    """
    a = actuators
    parts = []
    if a.motor_time_constant:
        parts.append(f"motor lag {a.motor_time_constant * 1e3:g} ms")
    if a.slew_rate:
        parts.append(f"slew limit {a.slew_rate:g} rad/s^2")
    if a.delay_periods:
        parts.append(f"command delay {a.delay_periods} period(s)")
    if a.resolution:
        parts.append(f"{a.resolution} command levels")
    return ", ".join(parts) if parts else "instant rotors"
