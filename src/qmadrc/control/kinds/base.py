"""The controller contract, the keys common to every kind and the controller vector's common part.

To implement a controller kind, write a module (in this package, or a file of your own: see
``examples/controllers/my_pd.py``) that defines:

1. ``NAME``: a str, the ``controller.kind`` that selects it (``"adrc"``, ``"pd"``, ...).
2. ``CODE``: an int, the kind's number in the compiled loop. The built-ins have 0-3 and set it
   themselves; :func:`qmadrc.controllers.register` assigns a plug-in a unique one from 100 up
   (a plug-in does not set it).
3. ``KEYS``: a list of :class:`qmadrc.fields.Key`, the kind's OWN ``[controller]`` keys and
   only those (it may include :data:`GAIN_KEYS` for ``kp``, ``kd`` and ``controller_bandwidth``).
   The keys of every kind, :data:`COMMON_KEYS` (``rate_hz``, the observer's, ``bhat_*``), and
   ``kind``, ``model`` and ``plugin`` are not its to declare. A scenario of this kind accepts
   exactly these keys besides the common ones; a key of another kind is refused by name.
4. ``pack(config, C)``: writes the kind's parameters, read from the configuration object
   ``config`` (its keys as attributes: ``config.kp["roll"]``), into the block
   ``C[C_K:C_K + K_SIZE]`` (``K_SIZE`` = 16 floats) and nowhere else.
5. ``command(C, XC, xh, ym, r, dr, ib, Pn, Tc, U)``, compiled with ``numba.njit``: writes the
   commanded U1..U4 into ``U`` (4) from ``ym`` (12), the measurements in state order phi, dphi,
   theta, dtheta, psi, dpsi, z, dz, x, dx, y, dy, as the sensor block measures them (``channels.STATE[ch]`` is channel ``ch``'s
   output, ``+ 1`` its rate); ``xh`` (4, 3) the extended state observers' estimates (output,
   rate, total disturbance) per channel; ``r``, ``dr`` (4) the references and their slopes, in
   channel order roll, pitch, yaw, altitude; ``ib`` (4) the inverse input gains of the kind's
   model of the vehicle; ``Pn`` that model's packed parameters (``qmadrc._layout``: ``Pn[GRAV]``
   is its gravity); ``Tc`` the control period, s; ``C`` the controller vector and ``XC``
   (4, ``NXC`` = 2) the kind's state, zero at the start. ``channels.INPUT[ch]`` is the input
   U1..U4 of channel ``ch``. It receives no true state: it reads what the sensors measure.
6. Optionally ``after(C, XC, ym, r, dr, U, Ua, b, Tc)`` (njit): its state update once the
   applied (saturated) inputs ``Ua`` are known, beside the commanded ``U`` and the model's input
   gains ``b`` (integrators with anti-windup, as :mod:`.pid`).
7. ``COLUMNS``: a tuple of at most ``NEXTRA`` = 4 names of extra logged columns (``()`` for
   none), with, if there are any, ``log(XC, out)`` (njit) writing them into ``out``.
8. ``describe(config, channels) -> str``: what the figures' captions say of the controller
   ("ADRC (ZOH ESO, 1000 Hz); gains ..."), for the list of channel names a figure shows; and
   ``gains(config, channels) -> str``: the gain text of those channels ("" for a kind without
   gains). :func:`fmt`, :func:`same`, :func:`pd_text` and :func:`table2_pd` below help.
9. ``SUPPORTS``: a frozenset of the studies the kind supports, from ``{"tuning", "analysis"}``;
   a study refuses any other kind with an error naming the kind and what it supports.
   ``"tuning"`` (``qmadrc tune``: the observer gains with ``kp`` and ``kd``) needs the kind to
   have :data:`GAIN_KEYS`; ``"analysis"`` (``qmadrc analyze``: margins of the linearised loop)
   needs ``law(config, channel) -> dict``, the channel's law as the analysis models it:
   ``{"form": "observer", "kp": .., "kd": ..}`` (the ADRC's PD on the observer's estimates,
   disturbance cancelled) or ``{"form": "state", "kp": .., "kd": .., "ki": ..}`` (a PD, PID if
   ``ki`` > 0, on the measured output and rate).
10. Optionally ``CLOSED_LOOP = False`` for a kind that flies no references (``off``): missions
    refuse it, and the hover-thrust check and the caption's note on the controller's model skip it.

Compile its functions with plain ``@njit(cache=True, error_model="numpy")`` (see
:mod:`._dispatch` for why not ``inline="always"``). :mod:`qmadrc.controllers` registers the
built-in modules; :func:`qmadrc.controllers.register` checks a plug-in against 1-10 and registers
it; :mod:`._dispatch` is the one place that switches on a built-in kind inside the compiled loop.
"""

from __future__ import annotations

import math

from .. import adrc as eso
from ..adrc import MAX_BANDWIDTH, MIN_BANDWIDTH, PAPER_PD, pd_from_bandwidth
from ...blocks.channels import NAMES
from ...blocks._layout import CONTROL, K_SIZE, indices  # noqa: F401 (K_SIZE: the kinds' block size, re-exported)
from ...errors import ParameterError, ScenarioError
from ...config.fields import Key, channel_table, choice, flag, number, numbers, per_channel, per_channel_numbers

# The controller block ``C`` (the engine's, for every kind), declared once: the index constants
# C_KIND, C_USE_G, ... and C_SIZE follow from the order (qmadrc._layout.Slot; no renumbering).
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
    """kp and kd of every channel into C[K_KP:K_KP + 4] and C[K_KD:K_KD + 4].

    The ``pack`` of the kinds whose parameters are ``kp`` and ``kd`` only (contract item 4).

    Parameters
    ----------
    c : Controller
        A configuration with ``kp`` and ``kd`` (per channel).
    C : ndarray, shape (C_SIZE,)
        The controller vector, written in place.
    """
    for i, ch in enumerate(NAMES):
        C[K_KP + i] = c.kp[ch]
        C[K_KD + i] = c.kd[ch]


def fmt(v) -> str:
    """A gain as captions print it (6 significant digits).

    Parameters
    ----------
    v : float

    Returns
    -------
    str
    """
    return f"{float(v):.6g}"


def same(a, b) -> bool:
    """Whether two gain tuples are equal to 1e-9 (a gain read back from text is Table 2's).

    Parameters
    ----------
    a, b : sequence of float

    Returns
    -------
    bool
    """
    a, b = tuple(map(float, a)), tuple(map(float, b))
    return len(a) == len(b) and all(math.isclose(x, y, rel_tol=1e-9, abs_tol=1e-12) for x, y in zip(a, b))


def table2_pd(c, chans) -> bool:
    """Whether ``kp`` and ``kd`` of every channel in ``chans`` are Table 2's.

    Parameters
    ----------
    c : Controller
        A configuration with ``kp`` and ``kd``.
    chans : list of str

    Returns
    -------
    bool
    """
    return all(same((c.kp[ch], c.kd[ch]), PAPER_PD[ch]) for ch in chans)


def pd_text(c, chans) -> str:
    """``kp`` and ``kd`` of ``chans`` as captions print them.

    Parameters
    ----------
    c : Controller
        A configuration with ``kp`` and ``kd``.
    chans : list of str

    Returns
    -------
    str
    """
    if len(chans) == 1:
        ch = chans[0]
        return f"kp = {fmt(c.kp[ch])}, kd = {fmt(c.kd[ch])}"
    return "kp, kd: " + "; ".join(f"{ch} {fmt(c.kp[ch])}, {fmt(c.kd[ch])}" for ch in chans)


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
