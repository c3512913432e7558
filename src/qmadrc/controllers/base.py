"""The controller contract and the controller vector's common part.

A controller kind is one module in this package with:

- ``NAME`` (its ``controller.kind``) and ``CODE`` (a small integer, unique);
- ``KEYS``: its own ``[controller]`` keys (:class:`qmadrc.fields.Key`), merged into the
  ``[controller]`` table; keys shared by several kinds (``kp``, ``kd``) live in :data:`GAIN_KEYS`;
- ``pack(controller, C)``: writes its parameters into the block ``C[C_K:C_K + K_SIZE]``;
- ``command(C, XC, xh, y, x, r, dr, ib, Pn, Tc, U)`` (compiled): the commanded U1..U4 into
  ``U`` from the measurements ``y`` (phi, theta, psi, z), the true state ``x`` (for the rates,
  read as gyros and a vertical-speed sensor), the observer estimates ``xh`` (4, 3), the
  references ``r`` and their slopes ``dr``, the inverse input gains ``ib`` of its model of
  the vehicle and that model's packed parameters ``Pn``;
- optionally ``after(C, XC, y, r, dr, x, U, Ua, b, Tc)`` (compiled): its state update once
  the applied inputs ``Ua`` are known (integrators with anti-windup); ``XC`` (4, NXC) is its
  state, zero at the start;
- ``COLUMNS``: its extra logged columns (at most NEXTRA names) and, if any, ``log(XC, out)``
  writing them into ``out``.

:mod:`qmadrc.controllers` registers the modules; :mod:`qmadrc.controllers._dispatch` is the one
place that switches on the kind inside the compiled loop.
"""

from __future__ import annotations

from .. import adrc as eso
from ..adrc import MAX_BANDWIDTH, MIN_BANDWIDTH, PAPER_PD, pd_from_bandwidth
from ..channels import NAMES
from .._layout import Slot, indices
from ..errors import ParameterError, ScenarioError
from ..fields import Key, channel_table, choice, flag, number, numbers, per_channel, per_channel_numbers

# The controller block ``C`` (the engine's, for every kind), declared once: the index constants
# C_KIND, C_USE_G, ... and C_SIZE follow from the order (qmadrc._layout.Slot; no renumbering).
K_SIZE = 16
CONTROL: tuple = (
    Slot("KIND", type="count", doc="the kind's CODE (qmadrc.controllers.REGISTRY)"),
    Slot("USE_G", type="switch", doc="the altitude input gain includes G(z) of the model"),
    Slot("BSCALE", 4, doc="input-gain multipliers per channel (1 = the model's gain)"),
    Slot("K", K_SIZE, doc="the kind's own block (its pack writes it)"),
    # The position outer loop of a mission (qmadrc.controllers.position, qmadrc.missions).
    Slot("MIS_ON", type="switch", doc="the position loop flies a mission"),
    Slot("MIS_KP", unit="1/s^2", doc="position loop's kp"),
    Slot("MIS_KD", unit="1/s", doc="position loop's kd"),
    Slot("MIS_TILT", unit="rad", doc="largest tilt the position loop asks for"),
    Slot("MIS_ESO", type="switch", doc="1: an extended state observer per axis (ADRC), 0: PD on the measured position"),
    Slot("MIS_PHI", 9, doc="the x/y observer's discrete Phi (row-major)"),
    Slot("MIS_GAM", 9, doc="the x/y observer's discrete Gam (row-major)"),
)
CONTROL_INDEX = indices(CONTROL)
globals().update({f"C_{name}": i for name, i in CONTROL_INDEX.items()})  # C_KIND = 0, ..., C_SIZE
C_MIS = C_MIS_ON  # noqa: F821 - the mission's block starts at its switch
NXC = 2  # controller state per channel
NEXTRA = 4  # extra logged columns a kind may have

# kp and kd, shared by the kinds that have them (Table 2 by default), first in their blocks.
GAIN_LIMITS = (0.0, 1e8, True)
K_KP = C_K  # 4 gains, engine channel order
K_KD = C_K + 4


def pack_gains(c, C) -> None:
    """kp and kd of every channel into C[K_KP:K_KP + 4] and C[K_KD:K_KD + 4]."""
    for i, ch in enumerate(NAMES):
        C[K_KP + i] = c.kp[ch]
        C[K_KD + i] = c.kd[ch]


def _pd_from_bandwidth(key, v, cur):
    wc = per_channel(key, v, lambda k, x: number(k, x, MIN_BANDWIDTH, MAX_BANDWIDTH))
    gains = {ch: pd_from_bandwidth(w, f"{key}.{ch}") for ch, w in wc.items()}
    return {"kp": {**cur["kp"], **{ch: g[0] for ch, g in gains.items()}},
            "kd": {**cur["kd"], **{ch: g[1] for ch, g in gains.items()}}}


GAIN_KEYS = [
    Key("kp", lambda: {ch: g[0] for ch, g in PAPER_PD.items()}, **per_channel_numbers(*GAIN_LIMITS),
        doc="proportional gain per channel (Table 2)"),
    Key("kd", lambda: {ch: g[1] for ch, g in PAPER_PD.items()}, **per_channel_numbers(*GAIN_LIMITS),
        doc="derivative gain per channel (Table 2)"),
    Key("controller_bandwidth", None, _pd_from_bandwidth, writes=("kp", "kd"), excludes=("kp", "kd"),
        example=10.0, doc="instead of kp and kd: both closed-loop poles at -w rad/s (kp = w^2, kd = 2 w); "
                          "a number or a per-channel table"),
]


# The extended state observer runs for every kind (its estimates and the total disturbance are
# logged whatever controls the vehicle); ADRC is the kind that uses them.
def _gains(key, v, cur):
    return {**cur, **per_channel(key, v, lambda k, x: tuple(numbers(k, x, 3)))}


def _check_gains(key, d):
    def one(k, v):
        try:
            eso.check_eso_gains(v, k)
        except ParameterError as e:
            raise ScenarioError(str(e)) from None

    channel_table(key, d, one)


def _dump_gains(d):
    g = [list(d[ch]) for ch in d]
    return g[0] if all(x == g[0] for x in g) else {ch: list(v) for ch, v in d.items()}


def _from_bandwidth(key, v, cur):
    wo = per_channel(key, v, lambda k, x: number(k, x, MIN_BANDWIDTH, MAX_BANDWIDTH))
    return {**cur, **{ch: eso.gains_from_bandwidth(w, f"{key}.{ch}") for ch, w in wo.items()}}


OBSERVER_KEYS = [
    Key("discretisation", "zoh", lambda k, v, cur: choice(k, v, eso.DISCRETISATIONS),
        check=lambda k, v: choice(k, v, eso.DISCRETISATIONS),
        doc="observer discretisation: 'zoh' (exact, stable at any rate) or 'euler'"),
    Key("eso_gains", lambda: {ch: eso.PAPER_ESO_GAINS for ch in NAMES}, _gains,
        check=_check_gains, dump=_dump_gains,
        doc="observer gains [p1, p2, p3] (Table 2), for all channels or per channel"),
    Key("eso_bandwidth", None, _from_bandwidth, writes="eso_gains", excludes=("eso_gains",), example=60.0,
        doc="instead of eso_gains: all three observer poles at -w rad/s (3 w, 3 w^2, w^3); "
            "a number or a per-channel table"),
]


def _rate(k, v, cur=None):
    return number(k, v, 1.0, 1e6)


def _bhat_scale():
    return {ch: 1.0 for ch in NAMES}


# Keys of every kind (besides kind and model, handled by the scenario layer).
COMMON_KEYS = [
    Key("rate_hz", 1000.0, _rate, check=_rate, doc="control rate, Hz"),
    Key("bhat_ground_effect", True, lambda k, v, cur: flag(k, v), check=flag,
        doc="the altitude input gain includes the model's ground-effect gain G(z)"),
    Key("bhat_scale", _bhat_scale, **per_channel_numbers(1e-3, 1e3),
        doc="multiplier of the model's input gain per channel (1: the model as it is)"),
] + OBSERVER_KEYS
