"""The four controlled channels: one table, used by the engine, scenario, metrics, requirements,
controllers and plots alike.

Each channel is a double integrator ``ydd = f + b u`` of one measured state: its index in the
state vector (the rate follows it), the input that drives it, and the nominal input-gain rule
``b`` the controllers take from their model of the vehicle (:mod:`qmadrc.controllers`).
Engine order: roll, pitch, yaw, altitude (the paper's figures run altitude first: ``figs``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from . import _layout as L


@dataclass(frozen=True)
class Channel:
    """One controlled channel: the double integrator ``ydd = f + b u`` of one measured state.

    Parameters
    ----------
    name : str
        The channel's name: ``"roll"``, ``"pitch"``, ``"yaw"`` or ``"altitude"``.
    symbol : str
        The measured state and the stem of the logged columns (``"phi"``: ``phi_hat``,
        ``f_phi_true``, ...).
    tex : str
        The symbol for figure labels (matplotlib mathtext, without the dollars).
    state : int
        Index of the measured state in the 12-state vector; its rate is ``state + 1``.
    input : int
        Index of the channel's input in U1..U4 (0 for U1).
    input_unit : str
        Unit of that input (``"N"`` or ``"N m"``).
    angle : bool
        True for an angle: rad internally, degrees in references and displays.
    unit : str
        SI unit of the state (``"rad"`` or ``"m"``).
    display_unit : str
        Unit shown in figures and reports (``"deg"`` or ``"m"``).
    noun : str
        The state in words (``"roll angle"``).
    reference : str
        The ``[reference]`` key of its set-point (``"roll_deg"``, ``"altitude"``).
    gain_rule : str
        The nominal input gain ``b`` in words (docs/model.md, section 10).
    disturbance_unit : str
        Unit of the total disturbance ``f`` (mathtext, e.g. ``"rad/s$^2$"``).
    figs : tuple of int
        The paper's figure numbers of this channel: state, total disturbance, control.
    """
    name: str  # "roll"
    symbol: str  # measured state and the stem of the logged columns ("phi": phi_hat, f_phi_true, ...)
    tex: str  # symbol for figure labels
    state: int  # index of the measured state in the 12-state vector; its rate is state + 1
    input: int  # index of the channel's input in U1..U4
    input_unit: str
    angle: bool  # rad internally, degrees in references and displays
    unit: str  # SI unit of the state
    display_unit: str
    noun: str
    reference: str  # the [reference] key of its set-point
    gain_rule: str  # nominal input gain b (docs/model.md, section 10)
    disturbance_unit: str
    figs: tuple  # paper figure numbers: state, total disturbance, control

    @property
    def input_name(self) -> str:
        """The input's name, ``"U1"`` to ``"U4"``."""
        return f"U{self.input + 1}"

    @property
    def display_scale(self) -> float:
        """SI to display units (rad -> deg)."""
        return 180.0 / math.pi if self.angle else 1.0


CHANNELS = (
    Channel("roll", "phi", r"\phi", L.PHI, 1, "N", True, "rad", "deg", "roll angle", "roll_deg",
            "l / Ixx", "rad/s$^2$", (9, 10, 11)),
    Channel("pitch", "theta", r"\theta", L.THETA, 2, "N", True, "rad", "deg", "pitch angle", "pitch_deg",
            "l / Iyy", "rad/s$^2$", (12, 13, 14)),
    Channel("yaw", "psi", r"\psi", L.PSI, 3, "N m", True, "rad", "deg", "yaw angle", "yaw_deg",
            "1 / Izz", "rad/s$^2$", (15, 16, 17)),
    Channel("altitude", "z", "z", L.Z, 0, "N", False, "m", "m", "altitude", "altitude",
            "G(z) cos(phi) cos(theta) / m", "m/s$^2$", (6, 7, 8)),
)
NAMES = tuple(c.name for c in CHANNELS)
BY_NAME = {c.name: c for c in CHANNELS}
SYMBOLS = tuple(c.symbol for c in CHANNELS)
REFERENCES = tuple(c.reference for c in CHANNELS)
# For the compiled kernels (numba freezes module-level tuples of ints).
STATE = tuple(c.state for c in CHANNELS)
INPUT = tuple(c.input for c in CHANNELS)
# The paper's figure order.
PAPER_ORDER = ("altitude", "roll", "pitch", "yaw")


def channel(name: str) -> Channel:
    """The channel called ``name``; a ValueError naming the channels otherwise.

    Parameters
    ----------
    name : str
        One of :data:`NAMES`.

    Returns
    -------
    Channel
    """
    try:
        return BY_NAME[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown channel {name!r}; channels are: {', '.join(NAMES)}") from None


# --- the log's columns, from the channel table (engine.columns assembles a run's) ---------------

# Every run's: time, the 12 states, per channel the estimates and the true total disturbance, the
# references, the applied and commanded inputs, the rotor speeds.
LOG_COLUMNS = (("t",) + L.STATE_NAMES
               + tuple(name for s in SYMBOLS for name in (f"{s}_hat", f"d{s}_hat", f"f_{s}_hat", f"f_{s}_true"))
               + tuple(f"{s}_ref" for s in SYMBOLS)
               + ("U1", "U2", "U3", "U4", "U1_cmd", "U2_cmd", "U3_cmd", "U4_cmd",
                  "omega1", "omega2", "omega3", "omega4"))
# With a moving arm or a payload (qmadrc.arm) these follow the common columns, before the kind's.
ARM_COLUMNS = ("d1", "mass", "z_G", "Ixx", "Iyy", "Izz", "payload")
# With a mission (qmadrc.missions) these follow.
MISSION_COLUMNS = ("x_ref", "y_ref", "mission_leg")
# With [sensors] log = true (qmadrc.sensors) the twelve measurements follow, before the kind's.
MEASURED_COLUMNS = tuple(f"{s}_meas" for s in L.STATE_NAMES)
# With rotor dynamics ([actuators], qmadrc.actuators) the rotors' true speeds follow the mission's
# (omega1..omega4 stay the mixer's command).
ROTOR_COLUMNS = ("omega1_true", "omega2_true", "omega3_true", "omega4_true")

