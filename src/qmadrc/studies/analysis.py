"""Frequency-domain analysis of the loops as implemented, with python-control.

Per channel, the controller that runs in the engine at ``rate_hz`` is written as one discrete
linear system with inputs (y, r) and output u. For ``adrc`` it is the current-observer ESO
(correct with ``Gam[:, 2]``, predict with ``Phi``, ``Gam[:, :2]``, :mod:`qmadrc.adrc`) and the law
of Eq. 21. With the ESO's predicted state ``s`` (before the correction), ``K = [kp, kd, 1]``,
``Ac = I - Lc e1'``:

    xc = Ac s + Lc y,    u = (kp r - K xc) / b,    s+ = Phi xc + Gam0 b u + Gam1 y.

For ``pd``, u = (kp (r - y) - kd dy) / b on the measured output and rate; ``pid`` adds its
integral, I+ = I + Tc ki (r - y) (forward Euler, as ``controllers/pid.py`` steps it; the
back-calculation term is zero while the rotors do not saturate). The plant is the
nominal double integrator ``b_true / s^2`` of the channel with a zero-order hold at the same
rate (and an optional input delay of whole periods). ``b`` is the controller's model gain
(``Pn``, with ``bhat_scale``) and ``b_true`` the true vehicle's, so a model mismatch shows in
the margins. The reference slope term (``kd dr``) is left out: the prefilter is the response
to a held set-point.

The loops are linearised in level hover at one time ``at`` of the scenario (default 0, the
start): the vehicle's mass and inertias as its arm and payloads make them then, the
controller's model as it is then (it follows them with ``arm.feedforward``), and the altitude
gain's G(z) at the altitude set-point of that time (a profile's or a mission's).
:func:`operating_point` says what that state is. A mission's position loop is outside the
analysis: these are the inner loops it commands.

:func:`loops` returns, per channel, the loop ``L = C P`` (negative feedback, ``C = -G_uy``), the
sensitivity ``S``, the complementary sensitivity ``T``, the noise-to-input transfer ``C S`` and the
(acceleration) disturbance-to-output transfer ``(P / b_true) S``, as python-control objects.
:func:`margins` reads python-control's ``stability_margins`` and frequency responses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..blocks import _layout as L
from ..control import kinds as controllers
from ..blocks.channels import NAMES as CHANNELS
from ..errors import ScenarioError

MARGIN_KEYS = ("gain_margin_db", "phase_margin_deg", "delay_margin_s", "crossover_rad_s", "bandwidth_rad_s",
               "sensitivity_peak", "noise_gain", "closed_loop_stable", "closed_loop_pole_max",
               "engine_closed_loop_stable", "engine_closed_loop_pole_max", "engine_gain_margin_db",
               "engine_phase_margin_deg", "engine_crossover_rad_s")


def _ct():
    import control

    return control


@dataclass
class Loop:
    """One channel's loop as implemented (discrete, python-control systems, dt = Tc).

    Parameters
    ----------
    channel : str
        The channel's name.
    Tc : float
        The control period, s.
    b : float
        The controller's model input gain (rad/s^2 per N, rad/s^2 per N m, or m/s^2 per N).
    b_true : float
        The true plant's input gain, same unit.
    controller : control.StateSpace or None
        The ADRC controller, inputs (y, r), output u; None for ``pd`` and ``pid`` (their rate
        term needs the plant's state).
    plant : control.StateSpace
        ``b_true / s^2`` with a ZOH at ``Tc`` (and the input delay).
    L : control.StateSpace
        The loop gain ``C P`` (negative feedback).
    S : control.StateSpace
        The sensitivity ``1 / (1 + L)``.
    T : control.StateSpace
        The complementary sensitivity ``L / (1 + L)``.
    noise_to_input : control.StateSpace
        ``C S``: measurement noise to u.
    disturbance_to_output : control.StateSpace
        ``(P / b_true) S``: an acceleration disturbance to y.
    engine_loop : control.StateSpace or None, default None
        The same controller closed around the engine's own equations linearised at the
        operating point; None when not built.
    engine_L : control.StateSpace or None, default None
        Its loop gain (the controller in series with that linearised plant).
    """

    channel: str
    Tc: float
    b: float  # the controller's model gain
    b_true: float  # the true plant's gain
    controller: object  # StateSpace, inputs (y, r), output u
    plant: object  # b_true / s^2 with ZOH (and the delay)
    L: object
    S: object
    T: object
    noise_to_input: object  # C S: measurement noise to u
    disturbance_to_output: object  # (P / b_true) S: an acceleration disturbance to y
    # The same controller closed around the engine's own equations linearised at the operating
    # point (see :func:`engine_closed_loop`); None when not built.
    engine_loop: object = None
    engine_L: object = None


def gains_at_hover(scenario, at: float = 0.0, cp=None):
    """(model gains b, true gains b_true, the compiled scenario) per channel in level hover at
    time ``at`` of the scenario (see the module docstring), by the engine's own gain rule
    (``engine.bhat``) and the plant's parameters.

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario
        The scenario analysed.
    at : float, default 0.0
        The time, s, 0 <= at <= simulation.duration.
    cp : qmadrc.engine.Compiled or None, default None
        The scenario compiled (``scenario.compile(log_every=0)``), if the caller has it.

    Returns
    -------
    b : numpy.ndarray
        (4,) the controller's model input gains, engine order.
    b_true : numpy.ndarray
        (4,) the true vehicle's.
    cp : qmadrc.engine.Compiled
        The compiled scenario.
    """
    cp = scenario.compile(log_every=0) if cp is None else cp
    b, bt, _, _ = _hover(scenario, cp, at)
    return b, bt, cp


def _check_at(scenario, at: float) -> float:
    T = scenario.simulation.duration
    if not (isinstance(at, (int, float)) and not isinstance(at, bool) and math.isfinite(at) and 0.0 <= at <= T):
        raise ScenarioError(f"at = {at!r}: the time to analyse must be within the run, 0 <= at <= "
                            f"simulation.duration = {T:g} s")
    return float(at)


def _vehicle_at(cp, at: float):
    """The true vehicle ``P`` and the controller's model ``Pn`` at time ``at``, as the engine
    has them (qmadrc.engine: the arm's update, then the feed-forward of its changes)."""
    from ..model.plant import arm_update, derive_inertial

    P = cp.P.copy()
    Pn = cp.Pn.copy()
    if P[L.ARM_ON] != 0.0:
        P0 = P.copy()
        P0[L.ARM_T] = P[L.ARM_T] = math.nan
        arm_update(0.0, P0)
        arm_update(float(at), P)
        if P[L.ARM_FF] != 0.0:
            for k in (L.M, L.ZG_TRUE, L.IXX, L.IYY, L.IZZ):
                Pn[k] = Pn[k] + (P[k] - P0[k])
            derive_inertial(Pn)
    return P, Pn


def _altitude_at(cp, at: float) -> float:
    from ..sim import engine

    z, _ = engine.reference(3, float(at), cp.ref_t, cp.ref_v, cp.ref_n, np.zeros(engine.NREF, dtype=np.int64))
    return float(z)


def _hover(scenario, cp, at):
    """(b, b_true, P, Pn) at time ``at``. (The tuner's margin requirements keep their own rule,
    :func:`_gains_from`: the vehicle as packed, at ``reference.altitude``.)"""
    from ..sim import engine
    from ..model.disturbances import ground_effect_gain

    at = _check_at(scenario, at)
    P, Pn = _vehicle_at(cp, at)
    y = np.array([0.0, 0.0, 0.0, _altitude_at(cp, at)])
    b = np.array([engine.bhat(ch, y, Pn, cp.C) for ch in range(4)])
    bt = np.array([P[L.A1 + 5], P[L.A1 + 6], P[L.A1 + 7], ground_effect_gain(y[3], P) * P[L.INV_M]])
    return b, bt, P, Pn


def operating_point(scenario, at: float = 0.0, cp=None) -> dict:
    """The state the loops are linearised at, time ``at`` (s) of the scenario.

    Parameters
    ----------
    scenario : Scenario
        The scenario analysed.
    at : float
        The time, 0 <= at <= simulation.duration (a ScenarioError otherwise).
    cp : engine.Compiled, optional
        The scenario compiled (``scenario.compile(log_every=0)``), if the caller has it.

    Returns
    -------
    dict
        ``time_s``; ``altitude_m``, the altitude set-point at which G(z) is taken (level
        hover); ``mass_kg`` and ``Ixx``, ``Iyy``, ``Izz`` of the true vehicle then, and
        ``model_mass_kg``, the controller's model's; ``arm_extension_m`` (None without an arm or
        payloads); ``payload_kg`` and ``payloads_held`` (the indices of the payloads on the tip);
        ``mission`` (whether the scenario flies one) and ``mission_leg`` (the leg flown then:
        "takeoff", "waypoints[i]" (the leg to, and hold at, mission.waypoints[i]) or "land";
        None without a mission).
    """
    from ..model import arm as arm_
    from ..control import missions

    cp = scenario.compile(log_every=0) if cp is None else cp
    at = _check_at(scenario, at)
    P, Pn = _vehicle_at(cp, at)
    active = arm_.active(scenario)
    held = [i for i, p in enumerate(scenario.payloads)
            if p.grasp_time <= at < (math.inf if p.release_time is None else p.release_time)]
    leg = None
    if scenario.mission is not None:
        legs = missions.check(scenario).legs
        j = max(k for k, lg in enumerate(legs) if lg.t0 <= at + 1e-12)
        n = sum(1 for lg in legs[:j + 1] if lg.kind == "waypoint")
        leg = f"waypoints[{n - 1}]" if legs[j].kind == "waypoint" else legs[j].kind
    return {"time_s": at, "altitude_m": _altitude_at(cp, at), "mass_kg": float(P[L.M]),
            "Ixx": float(P[L.IXX]), "Iyy": float(P[L.IYY]), "Izz": float(P[L.IZZ]),
            "model_mass_kg": float(Pn[L.M]), "arm_extension_m": float(P[L.ARM_D1]) if active else None,
            "payload_kg": float(P[L.ARM_MP]) if active else 0.0, "payloads_held": held,
            "mission": scenario.mission is not None, "mission_leg": leg}


def describe(op: dict) -> str:
    """One line saying what :func:`operating_point` returned, for a report or a figure.

    Parameters
    ----------
    op : dict
        What :func:`operating_point` returned.

    Returns
    -------
    str
    """
    parts = [f"t = {op['time_s']:g} s, level hover at the altitude set-point z = {op['altitude_m']:g} m",
             f"mass {op['mass_kg']:.4g} kg (the controller's model: {op['model_mass_kg']:.4g} kg)"]
    if op["arm_extension_m"] is not None:
        parts.append(f"arm at d1 = {op['arm_extension_m']:.4g} m")
    held = op["payloads_held"]
    parts.append("no payload held" if not held else
                 ", ".join(f"payload[{i}]" for i in held) + f" held ({op['payload_kg']:.4g} kg)")
    parts.append("no mission" if not op["mission"] else
                 f"mission leg {op['mission_leg']} (its position loop is outside the analysis)")
    return "; ".join(parts)


def controller_ss(scenario, channel: str, cp=None, b=None):
    """The channel's discrete controller, inputs (y, r), output u (python-control StateSpace).

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario
        The scenario; ``controller.kind`` must be one of :data:`KINDS`.
    channel : str
        The channel's name.
    cp : qmadrc.engine.Compiled or None, default None
        The scenario compiled; with ``b``, reused (else the scenario is compiled, at t = 0).
    b : float or None, default None
        The channel's model input gain.

    Returns
    -------
    control.StateSpace or None
        None for ``pd`` and ``pid`` (:func:`loops` builds their loops on the plant's state).
    """
    c = scenario.controller
    check_kind(scenario)
    if channel not in CHANNELS:
        raise ScenarioError(f"unknown channel {channel!r}; channels are {list(CHANNELS)}")
    if cp is None or b is None:
        bb, _, cp = gains_at_hover(scenario)
        b = bb[CHANNELS.index(channel)]
    i = CHANNELS.index(channel)
    Tc = cp.Tc
    law = _law(c, channel)
    if law["form"] != "observer":  # a law on the measured rate needs the plant's state (built in loops)
        return None
    return _ss_of(cp.Phi[i], cp.Gam[i], law["kp"], law["kd"], b, Tc)


def kinds() -> list:
    """The registered controller kinds the frequency analysis covers (``"analysis"`` in their
    ``SUPPORTS``: each gives its linear law, ``law(config, channel)``).

    Returns
    -------
    list of str
    """
    return [name for name, m in controllers.REGISTRY.items() if "analysis" in m.SUPPORTS]


def _law(c, channel) -> dict:
    return controllers.get(c.kind).law(c, channel)


def observer_law(scenario) -> bool:
    """Whether the scenario's kind acts on the observer's estimates (the ADRC), so that the
    roll-pitch coupling analysis (:func:`gyro_stability_limit`) covers it.

    Parameters
    ----------
    scenario : Scenario

    Returns
    -------
    bool
    """
    c = scenario.controller
    return "analysis" in controllers.get(c.kind).SUPPORTS and _law(c, CHANNELS[0])["form"] == "observer"


def check_kind(scenario) -> None:
    """Refuse a scenario whose controller kind the frequency analysis does not cover.

    Parameters
    ----------
    scenario : Scenario
        The scenario to analyse.

    Raises
    ------
    ScenarioError
        Naming ``controller.kind`` and the kinds whose ``SUPPORTS`` include "analysis".
    """
    controllers.require(scenario.controller.kind, "analysis", "the frequency analysis")


def actuator(cp) -> tuple:
    """The rotor dynamics the linear loop includes: ``(tau, d)``, the motor time constant (s) and
    the command delay (control periods) of ``[actuators]`` (the slew limit and the quantiser are
    large-signal effects that a linearisation has no term for).

    Parameters
    ----------
    cp : qmadrc.engine.Compiled
        The scenario compiled.

    Returns
    -------
    tuple of (float, int)
    """
    P = cp.P
    if P[L.ACT_ON] == 0.0:
        return 0.0, 0
    return float(P[L.ACT_TAU]), int(P[L.ACT_DELAY])


def _lagged(A, B, tau: float):
    """(A, B) with a first-order lag of time constant ``tau`` on the input: about hover a rotor's
    speed lag is the same lag on its thrust and torque (both go with 2 Omega0 dOmega)."""
    if tau <= 0.0:
        return A, B
    n = A.shape[0]
    A2 = np.zeros((n + 1, n + 1))
    A2[:n, :n] = A
    A2[:n, n:] = B
    A2[n, n] = -1.0 / tau
    B2 = np.zeros((n + 1, 1))
    B2[n, 0] = 1.0 / tau
    return A2, B2


def _plant(b_true: float, Tc: float, delay_steps: int = 0, states: bool = False, tau: float = 0.0):
    ct = _ct()
    A, B = _lagged(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [b_true]]), tau)
    C = np.eye(A.shape[0])[:2] if states else np.eye(A.shape[0])[:1]
    D = np.zeros((C.shape[0], 1))
    P = ct.c2d(ct.ss(A, B, C, D), Tc, "zoh")
    if delay_steps:
        z = ct.tf([1.0], [1.0] + [0.0] * delay_steps, Tc)  # z^-d
        P = ct.series(ct.ss(z), P)
    return P


def loops(scenario, delay: float = 0.0, at: float = 0.0, cp=None) -> dict:
    """{channel: Loop} of the scenario's controller and vehicle in hover at time ``at`` (s, see
    :func:`operating_point`); ``delay`` (s, rounded to whole control periods) is an extra input
    delay; ``cp``: the scenario compiled, if the caller has it.

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario
        The scenario; ``controller.kind`` must be one of :data:`KINDS`.
    delay : float, default 0.0
        Extra input delay, s (>= 0, rounded to whole control periods).
    at : float, default 0.0
        The time of the operating point, s.
    cp : qmadrc.engine.Compiled or None, default None
        The scenario compiled.

    Returns
    -------
    dict
        {channel: Loop}, engine order.
    """
    ct = _ct()
    check_kind(scenario)
    if delay < 0 or not math.isfinite(delay):
        raise ScenarioError(f"delay = {delay!r}: must be a finite number of seconds >= 0")
    b, bt, cp = gains_at_hover(scenario, at, cp)
    Tc = cp.Tc
    tau, d_act = actuator(cp)
    d = int(round(delay / Tc)) + d_act
    out = {}
    for i, ch in enumerate(CHANNELS):
        c = scenario.controller
        law = _law(c, ch)
        if law["form"] == "state":
            # u = -(kp y + kd dy + I) / b + (kp r + I_r) / b: a gain on the plant's state, and
            # for the PID the integral I+ = I + Tc ki y (I_r likewise of r).
            kp, kd, bi = law["kp"], law["kd"], b[i]
            ki = law.get("ki", 0.0)
            Px = _plant(bt[i], Tc, d, states=True, tau=tau)
            if ki:
                Kfb = ct.ss([[1.0]], [[Tc * ki, 0.0]], [[1.0 / bi]], [[kp / bi, kd / bi]], Tc)
                ctrl = ct.ss([[1.0]], [[-Tc * ki, Tc * ki]], [[1.0 / bi]], [[-kp / bi, kp / bi]], Tc)
                Cy = ct.ss([[1.0]], [[Tc * ki]], [[1.0 / bi]], [[kp / bi]], Tc)
            else:
                Kfb = ct.ss([], [], [], [[kp / bi, kd / bi]], Tc)
                ctrl = ct.ss([], [], [], [[-kp / bi, kp / bi]], Tc)  # y-part ignores the rate
                Cy = ct.ss([], [], [], [[kp / bi]], Tc)
            Lsys = ct.series(Px, Kfb)
            P = _plant(bt[i], Tc, d, tau=tau)
            Cfb = None
        else:
            ctrl = controller_ss(scenario, ch, cp, b[i])
            P = _plant(bt[i], Tc, d, tau=tau)
            Cfb = -ctrl[0, 0]
            Lsys = ct.series(P, Cfb)
        S = ct.feedback(ct.ss([], [], [], [[1.0]], Tc), Lsys)
        T = ct.feedback(Lsys, ct.ss([], [], [], [[1.0]], Tc))
        # Noise to input: u = -C (y + n) -> C S (sign dropped); with the PD, the loop gain's
        # controller part acting on the measured output.
        N = ct.series(S, Cfb if Cfb is not None else Cy)
        Dist = ct.series(S, _plant(1.0, Tc, 0))  # an acceleration disturbance through 1/s^2 (sampled)
        eng = _engine_plant(cp, at, i, d, states=Cfb is None, tau=tau)
        E = ct.feedback(eng, Kfb if Cfb is None else Cfb)
        out[ch] = Loop(ch, Tc, float(b[i]), float(bt[i]), ctrl, P, Lsys, S, T, N, Dist, E,
                       ct.series(eng, Kfb if Cfb is None else Cfb))
    return out


# Per channel: the engine's state indices (angle or altitude, its rate), the acceleration it
# reads (plant.acceleration_tuple's order), the input U1..U4 driving it, and the translation
# velocity it is coupled to through the CoM shift (Eq. 6: roll with y, pitch with x).
_ENGINE_CHANNEL = {0: (L.PHI, L.DPHI, 0, 1, (L.DY, 5)), 1: (L.THETA, L.DTHETA, 1, 2, (L.DX, 4)),
                   2: (L.PSI, L.DPSI, 2, 3, None), 3: (L.Z, L.DZ, 3, 0, None)}


def _engine_plant(cp, at: float, i: int, delay_steps: int = 0, states: bool = False, tau: float = 0.0):
    """Channel ``i``'s plant as the engine flies it, linearised (central differences of
    ``plant.acceleration_tuple``) in level hover at time ``at``, ZOH at the control rate.

    Unlike :func:`_plant`'s double integrator it keeps what the engine adds there: the CoM
    coupling of Eq. 6 (a payload below the rotors gives the angle a restoring stiffness and
    lowers its input gain), the coupled translation, drag and dG/dz; and the motor lag ``tau``
    (s) on the input. Outputs: the channel's output, or (output, rate) with ``states``."""
    from ..model.disturbances import ground_effect_gain
    from ..model.plant import acceleration_tuple, arm_update

    ct = _ct()
    P = cp.P.copy()
    if P[L.ARM_ON] != 0.0:
        P[L.ARM_T] = math.nan
        arm_update(float(at), P)
    x0 = np.zeros(12)
    x0[L.Z] = _altitude_at(cp, at)
    u0 = np.zeros(5)
    u0[0] = P[L.M] * P[L.GRAV] / ground_effect_gain(x0[L.Z], P)
    pos, rate, acc, inp, coupled = _ENGINE_CHANNEL[i]
    idx = [pos, rate] + ([coupled[0]] if coupled else [])
    rows = [acc] + ([coupled[1]] if coupled else [])

    def acc_at(x, u):
        return np.array(acceleration_tuple(at, x, u, P))[rows]

    def d_state(k):
        h = 1e-6 * max(1.0, abs(x0[k]))
        e = np.zeros(12)
        e[k] = h
        return (acc_at(x0 + e, u0) - acc_at(x0 - e, u0)) / (2.0 * h)

    def d_input(k):
        h = 1e-6 * max(1.0, abs(u0[k]))
        e = np.zeros(5)
        e[k] = h
        return (acc_at(x0, u0 + e) - acc_at(x0, u0 - e)) / (2.0 * h)

    n = len(idx)
    A = np.zeros((n, n))
    A[0, 1] = 1.0
    for j, k in enumerate(idx):
        col = d_state(k)
        A[1, j] = col[0]
        if coupled:
            A[2, j] = col[1]
    bu = d_input(inp)
    B = np.zeros((n, 1))
    B[1, 0] = bu[0]
    if coupled:
        B[2, 0] = bu[1]
    A, B = _lagged(A, B, tau)
    C = np.eye(A.shape[0])[:2] if states else np.eye(A.shape[0])[:1]
    Pd = ct.c2d(ct.ss(A, B, C, np.zeros((C.shape[0], 1))), cp.Tc, "zoh")
    if delay_steps:
        Pd = ct.series(ct.ss(ct.tf([1.0], [1.0] + [0.0] * delay_steps, cp.Tc)), Pd)
    return Pd


def _pole_max(sys, Tc: float) -> float:
    """The largest |z| of the poles of ``sys`` (a continuous system's s mapped by z = exp(s Tc)),
    0 for a static one: below 1 the system is stable."""
    ct = _ct()
    sys = ct.ss(sys)
    A = np.asarray(sys.A)
    if not A.size:
        return 0.0
    p = np.linalg.eigvals(A)
    if not ct.isdtime(sys, strict=True):
        return float(np.max(np.exp(p.real * Tc)))
    return float(np.max(np.abs(p)))


def frequencies(Tc: float, n: int = 2000) -> np.ndarray:
    """A log grid from 1e-2 rad/s to just below the Nyquist frequency pi / Tc.

    Parameters
    ----------
    Tc : float
        The sample time, s.
    n : int, default 2000
        Number of points.

    Returns
    -------
    numpy.ndarray
        Frequencies, rad/s.
    """
    return np.logspace(-2, math.log10(0.999 * math.pi / Tc), n)


def _mag(sys, w) -> np.ndarray:
    ct = _ct()
    return np.abs(np.asarray(ct.frequency_response(sys, w).complex).ravel())


def margins(loop: Loop) -> dict:
    """Gain margin upward (dB, including a crossing at the Nyquist frequency), phase margin
    (deg, the smallest over the gain crossovers), delay
    margin (s, the phase margin over the highest crossover), crossover (rad/s), closed-loop
    bandwidth (|T| first below -3 dB, rad/s), sensitivity peak max |S| and noise gain max |C S|
    (input units per output unit) over the grid up to Nyquist. Infinite margins are None, and so
    is the delay margin of a loop already unstable (it has none).

    ``closed_loop_stable`` and ``closed_loop_pole_max`` (the largest |z| of the closed loop's
    poles) say whether the loop analysed is stable; with ``loop.engine_loop``,
    ``engine_closed_loop_stable`` and ``engine_closed_loop_pole_max`` say the same of the
    controller closed around the engine's own equations linearised at that state (its CoM
    coupling, drag), which the double-integrator model leaves out; with ``loop.engine_L``,
    ``engine_gain_margin_db``, ``engine_phase_margin_deg`` and ``engine_crossover_rad_s`` are that
    loop's margins (what a sine injection through the nonlinear loop measures,
    :func:`verify_margins`).

    Parameters
    ----------
    loop : Loop
        One channel's loop (:func:`loops`).

    Returns
    -------
    dict
        The keys of :data:`MARGIN_KEYS` (the ``engine_`` ones only with ``loop.engine_loop`` and
        ``loop.engine_L``).
    """
    import warnings

    ct = _ct()
    with warnings.catch_warnings():
        # python-control falls back from its polynomial to its frequency-response method for
        # high-order discrete loops and says so; either gives the margins read here.
        warnings.simplefilter("ignore", UserWarning)
        gms, pms, _, wpcs, wgcs, _ = ct.stability_margins(loop.L, returnall=True)
    # Its polynomial method also returns crossings that are not there when L has several poles
    # at z = 1 (the PID's integral on the double integrator: |L| = 25 at a "gain crossover"):
    # each is kept only if the frequency response confirms it.
    gms, wpcs, pms, wgcs = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (gms, wpcs, pms, wgcs))
    phase_ok = _confirmed(loop.L, wpcs, lambda r: abs(abs(math.degrees(np.angle(r))) - 180.0) < 0.5)
    gain_ok = _confirmed(loop.L, wgcs, lambda r: abs(abs(r) - 1.0) < 1e-3)
    # The gain margin upward (a loop with an integrator also has a lower one, below 1, at low
    # frequency); the phase margin at the highest gain crossover.
    up = [(g, w) for g, w, ok in zip(gms, wpcs, phase_ok) if ok and np.isfinite(g) and g > 1.0]
    # At the Nyquist frequency (z = -1) L is real: negative, the locus crosses -1 there once the
    # gain grows by -1 / L(-1) (a PD's rate term; the ADRC's L(-1) is 0), which
    # stability_margins leaves out.
    ln = complex(np.squeeze(ct.evalfr(loop.L, -1.0))).real if ct.isdtime(loop.L, strict=True) else 0.0
    if ln < 0.0 and -1.0 / ln > 1.0:
        up.append((-1.0 / ln, math.pi / loop.Tc))
    gm = min(up)[0] if up else None
    pm, wgc = (None, None)
    cross = [(w, p) for p, w, ok in zip(pms, wgcs, gain_ok) if ok and np.isfinite(w)]
    if cross:
        wgc, pm = max(cross)
        pm = min(p for _, p in cross)
    w = frequencies(loop.Tc)
    magT = _mag(loop.T, w)
    below = np.flatnonzero(magT < 10 ** (-3.0 / 20.0))
    bw = float(w[below[0]]) if below.size else None

    def fin(v):
        return float(v) if v is not None and np.isfinite(v) else None

    gm_db = 20.0 * math.log10(gm) if gm is not None else None
    pm_v = fin(pm)
    wgc_v = fin(wgc)
    # The margins are read from L's frequency response; whether the loop they describe is stable
    # is read from its closed-loop poles (a frequency response alone cannot tell a negative phase
    # margin of a stable loop, with open-loop unstable poles, from an unstable one).
    pole = _pole_max(loop.T, loop.Tc)
    stable = pole < 1.0
    delay = math.radians(pm_v) / wgc_v if pm_v is not None and wgc_v and pm_v > 0 and stable else None
    out = {"gain_margin_db": gm_db, "phase_margin_deg": pm_v, "delay_margin_s": delay,
           "crossover_rad_s": wgc_v, "bandwidth_rad_s": bw,
           "sensitivity_peak": float(_mag(loop.S, w).max()), "noise_gain": float(_mag(loop.noise_to_input, w).max()),
           "closed_loop_stable": bool(stable), "closed_loop_pole_max": pole}
    if loop.engine_loop is not None:
        ep = _pole_max(loop.engine_loop, loop.Tc)
        out["engine_closed_loop_stable"] = bool(ep < 1.0)
        out["engine_closed_loop_pole_max"] = ep
    if loop.engine_L is not None:
        em = margins(replace(loop, L=loop.engine_L, engine_loop=None, engine_L=None))
        for k in ("gain_margin_db", "phase_margin_deg", "crossover_rad_s"):
            out[f"engine_{k}"] = em[k]
    return out


def _confirmed(sys, w, test) -> list[bool]:
    """Whether ``test`` holds for the frequency response of ``sys`` at each finite w (False for
    the others)."""
    fin = np.isfinite(w)
    out = [False] * len(w)
    if fin.any():
        r = np.asarray(_ct().frequency_response(sys, w[fin]).complex).ravel()
        for k, v in zip(np.flatnonzero(fin), r):
            out[k] = bool(test(v))
    return out


def all_margins(scenario, delay: float = 0.0, at: float = 0.0) -> dict:
    """{channel: margins} for every channel (margins.json's "channels") at time ``at``.

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario
        The scenario analysed.
    delay : float, default 0.0
        Extra input delay, s.
    at : float, default 0.0
        The time of the operating point, s.

    Returns
    -------
    dict
        {channel: dict}, each as :func:`margins` returns.
    """
    return {ch: margins(lp) for ch, lp in loops(scenario, delay, at).items()}


# --- the roll-pitch coupling through the gyroscopic term ---------------------------------------


def _delayed(A, B, C, d: int):
    """A discrete system (A, B, C) behind a delay of ``d`` periods on each of its inputs: the
    delay line's states (the last ``d`` inputs, oldest first) appended to the state."""
    if d == 0:
        return A, B, C
    n, m = B.shape
    N = n + m * d
    A2 = np.zeros((N, N))
    A2[:n, :n] = A
    A2[:n, n:n + m] = B  # the oldest input drives the plant
    for j in range(d - 1):  # shift the line
        A2[n + m * j:n + m * (j + 1), n + m * (j + 1):n + m * (j + 2)] = np.eye(m)
    B2 = np.zeros((N, m))
    B2[n + m * (d - 1):, :] = np.eye(m)
    C2 = np.hstack([C, np.zeros((C.shape[0], m * d))])
    return A2, B2, C2


def roll_pitch_closed_loop(scenario, omega_r: float, at: float = 0.0, cp=None) -> np.ndarray:
    """The discrete closed-loop matrix of roll and pitch coupled through Omega_r (Eq. 11's
    -a2 dtheta Omega_r in roll and +a4 dphi Omega_r in pitch; linear drag as in the scenario),
    each with its controller as implemented, in hover at time ``at``.

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario
        The scenario; its controller kind must be ``adrc``.
    omega_r : float
        The rotor-speed sum Omega_r, rad/s.
    at : float, default 0.0
        The time of the operating point, s.
    cp : qmadrc.engine.Compiled or None, default None
        The scenario compiled.

    Returns
    -------
    numpy.ndarray
        The 4 plant states (phi, dphi, theta, dtheta), with ``[actuators]`` the motor lag's 2 and
        the command delay's 2 per period, then 3 observer states per channel ((10, 10) without).
    """
    ct = _ct()
    cp = scenario.compile(log_every=0) if cp is None else cp
    b, bt, P, _ = _hover(scenario, cp, at)
    a2, a4 = P[L.A1 + 1], P[L.A1 + 3]
    kphi, kth = P[L.DRAG], P[L.DRAG + 1]
    A = np.array([[0.0, 1.0, 0.0, 0.0],
                  [0.0, -kphi, 0.0, -a2 * omega_r],
                  [0.0, 0.0, 0.0, 1.0],
                  [0.0, a4 * omega_r, 0.0, -kth]])
    B = np.array([[0.0, 0.0], [bt[0], 0.0], [0.0, 0.0], [0.0, bt[1]]])
    tau, d = actuator(cp)
    if tau > 0.0:  # each input behind the motors' lag (as _lagged, for two inputs)
        A = np.block([[A, B], [np.zeros((2, 4)), -np.eye(2) / tau]])
        B = np.vstack([np.zeros((4, 2)), np.eye(2) / tau])
    C = np.zeros((2, A.shape[0]))
    C[0, 0] = C[1, 2] = 1.0
    Pd = ct.c2d(ct.ss(A, B, C, np.zeros((2, 2))), cp.Tc, "zoh")
    Ap, Bp, Cp = _delayed(*(np.asarray(m) for m in (Pd.A, Pd.B, Pd.C)), d)
    ctr = [controller_ss(scenario, ch, cp, b[i]) for i, ch in enumerate(("roll", "pitch"))]
    if any(c is None for c in ctr):
        raise ScenarioError(f"the roll-pitch coupling analysis covers the kinds whose law acts on the observer's "
                            f"estimates (the ADRC), not controller.kind = {scenario.controller.kind!r}")
    n = Ap.shape[0]
    Acl = np.zeros((n + 6, n + 6))
    Acl[:n, :n] = Ap
    for j, c in enumerate(ctr):
        Ac, By, Cc, Dy = (np.asarray(c.A), np.asarray(c.B)[:, 0:1], np.asarray(c.C), np.asarray(c.D)[0, 0])
        o = n + 3 * j
        # u_j = Cc s_j + Dy y_j, y_j = Cp[j] x
        Acl[:n, :n] += Bp[:, j:j + 1] * Dy @ Cp[j:j + 1]
        Acl[:n, o:o + 3] = Bp[:, j:j + 1] @ Cc
        Acl[o:o + 3, :n] = By @ Cp[j:j + 1]
        Acl[o:o + 3, o:o + 3] = Ac
    return Acl


def spectral_radius(scenario, omega_r: float, at: float = 0.0, cp=None) -> float:
    """The largest |eigenvalue| of :func:`roll_pitch_closed_loop`: below 1 the coupled loop is stable.

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario
        The scenario; its controller kind must be ``adrc``.
    omega_r : float
        The rotor-speed sum Omega_r, rad/s.
    at : float, default 0.0
        The time of the operating point, s.
    cp : qmadrc.engine.Compiled or None, default None
        The scenario compiled.

    Returns
    -------
    float
    """
    return float(np.max(np.abs(np.linalg.eigvals(roll_pitch_closed_loop(scenario, omega_r, at, cp)))))


def gyro_stability_limit(scenario, hi: float = 1e5, tol: float = 1e-3, at: float = 0.0) -> float | None:
    """The smallest |Omega_r| (rad/s) at which the coupled roll-pitch loop, in hover at time
    ``at``, loses stability, or None if it is stable up to ``hi`` (found by a scan then bisection
    on the spectral radius).

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario
        The scenario; its controller kind must be ``adrc``.
    hi : float, default 1e5
        The largest |Omega_r| scanned, rad/s.
    tol : float, default 1e-3
        Relative tolerance of the bisection.
    at : float, default 0.0
        The time of the operating point, s.

    Returns
    -------
    float or None
        rad/s; 0 if the loop is unstable already at Omega_r = 0.
    """
    cp = scenario.compile(log_every=0)

    def radius(w):
        return spectral_radius(scenario, w, at, cp)

    if radius(0.0) >= 1.0:
        return 0.0
    grid = np.concatenate([np.linspace(0.0, 1000.0, 201)[1:], np.geomspace(1000.0, hi, 60)[1:]])
    prev = 0.0
    for w in grid:
        if radius(w) >= 1.0 or radius(-w) >= 1.0:
            lo, up = prev, w
            while up - lo > tol * max(1.0, up):
                mid = 0.5 * (lo + up)
                if radius(mid) >= 1.0 or radius(-mid) >= 1.0:
                    up = mid
                else:
                    lo = mid
            return 0.5 * (lo + up)
        prev = w
    return None


# --- margins of candidate designs (the tuner's margin requirements) ---------------------------

_GRID_POINTS = 600


def design_margins(scenario, channel: str, cp=None, gains=None) -> dict:
    """Gain margin upward (dB), phase margin (deg) and sensitivity peak of one channel's loop
    for a candidate design, from python-control's frequency response on a fixed grid
    (``stability_margins`` on the FRD: within about 0.1 % of :func:`margins`, much faster).

    ``gains``: {"eso_gains": (p1, p2, p3), "kp": .., "kd": ..} for the channel (default: the
    scenario's); ``cp``: the scenario compiled once (its input gains and rate are reused).
    An unstable closed loop gives gain and phase margins of -inf.

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario
        The scenario (an ADRC controller); its vehicle as packed, at ``reference.altitude``.
    channel : str
        The channel's name.
    cp : qmadrc.engine.Compiled or None, default None
        The scenario compiled once.
    gains : dict or None, default None
        The candidate's ``eso_gains``, ``kp`` and ``kd`` (any missing: the scenario's).

    Returns
    -------
    dict
        ``gain_margin_db``, ``phase_margin_deg`` and ``sensitivity_peak`` (inf where there is no
        crossing).
    """
    import warnings

    from ..control.adrc import discretise

    ct = _ct()
    if cp is None:
        cp = scenario.compile(log_every=0)
    b, bt, _ = _gains_from(scenario, cp)
    i = CHANNELS.index(channel)
    c = scenario.controller
    g = gains or {}
    p = g.get("eso_gains", c.eso_gains[channel])
    kp = g.get("kp", c.kp[channel])
    kd = g.get("kd", c.kd[channel])
    Phi, Gam = discretise(tuple(p), cp.Tc, c.discretisation, f"controller.eso_gains.{channel}")
    ctrl = _ss_of(Phi, Gam, kp, kd, b[i], cp.Tc)
    tau, d = actuator(cp)
    Lsys = ct.series(_plant(bt[i], cp.Tc, d, tau=tau), -ctrl[0, 0])
    cl = ct.feedback(Lsys, ct.ss([], [], [], [[1.0]], cp.Tc))
    if np.max(np.abs(np.linalg.eigvals(np.asarray(cl.A)))) >= 1.0:
        return {"gain_margin_db": -math.inf, "phase_margin_deg": -math.inf, "sensitivity_peak": math.inf}
    w = np.logspace(-2, math.log10(0.999 * math.pi / cp.Tc), _GRID_POINTS)
    Lw = np.asarray(ct.frequency_response(Lsys, w).complex).ravel()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        gms, pms, _, wpcs, wgcs, _ = ct.stability_margins(ct.frd(Lw, w), returnall=True)
    up = [gm for gm in np.atleast_1d(gms) if np.isfinite(gm) and gm > 1.0]
    pm = [pv for pv, wv in zip(np.atleast_1d(pms), np.atleast_1d(wgcs)) if np.isfinite(wv)]
    return {"gain_margin_db": 20.0 * math.log10(min(up)) if up else math.inf,
            "phase_margin_deg": float(min(pm)) if pm else math.inf,
            "sensitivity_peak": float(np.max(np.abs(1.0 / (1.0 + Lw))))}


def _gains_from(scenario, cp):
    from ..sim import engine
    from ..model.disturbances import ground_effect_gain

    y = np.array([0.0, 0.0, 0.0, scenario.reference.altitude])
    b = np.array([engine.bhat(ch, y, cp.Pn, cp.C) for ch in range(4)])
    P = cp.P
    bt = np.array([P[L.A1 + 5], P[L.A1 + 6], P[L.A1 + 7], ground_effect_gain(y[3], P) * P[L.INV_M]])
    return b, bt, cp


def _ss_of(Phi, Gam, kp, kd, b, Tc):
    """The ESO and Eq. 21 as one discrete system, inputs (y, r), output u (module docstring)."""
    ct = _ct()
    Lc = Gam[:, 2:3]
    Ac = np.eye(3) - Lc @ np.array([[1.0, 0.0, 0.0]])
    K = np.array([[kp, kd, 1.0]])
    G0 = Gam[:, 0:1]
    G1 = Gam[:, 1:2]
    A = Phi @ Ac - G0 @ K @ Ac
    By = Phi @ Lc - G0 @ K @ Lc + G1
    return ct.ss(A, np.hstack([By, G0 * kp]), -(K @ Ac) / b, np.hstack([-(K @ Lc) / b, [[kp / b]]]), Tc)


# --- the margins measured through the nonlinear loop (sine injection) ---------------------------


def sine_injection(scenario, channel: str, omega: float, amplitude: float | None = None,
                   cycles: int = 12, settle: float = 6.0) -> complex:
    """The loop gain ``L(e^{j omega Tc})`` of one channel measured through the nonlinear closed loop,
    as a flight-test engineer measures it: a sine ``d`` added to the channel's input between the
    controller and the rotors (the controller does not know of it; its own command ``u`` stays
    what its observer is fed), the loop in hover at the scenario's altitude set-point, then
    ``L = -U / (U + D)`` from the discrete Fourier transforms at ``omega`` over whole cycles.

    Everything the scenario's plant has runs (the mixer, ``[actuators]``' lag, delay, slew limit and
    quantiser, the plant's couplings); its sinusoidal wind is switched off (the probe is the only
    sine) and the set-points are held (roll, pitch, yaw 0, the altitude's), so what the DFT
    sees at ``omega`` is the loop's answer to the probe.

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario
        The scenario (its vehicle, controller, sensors and actuators).
    channel : str
        One of roll, pitch, yaw, altitude.
    omega : float
        The probe's angular frequency, rad/s (below the Nyquist frequency ``pi rate_hz``).
    amplitude : float, optional
        The probe's amplitude, N (altitude) or N m; default 2 % of the channel's input at full
        differential speed, small enough for the rotors not to saturate.
    cycles : int, default 12
        Whole cycles in the DFT's window.
    settle : float, default 6.0
        Time before the window, s (the start's transient decays).

    Returns
    -------
    complex
        The measured ``L``.

    Raises
    ------
    ScenarioError
        For an unknown channel, a frequency beyond Nyquist or a run that diverges.
    """
    from ..errors import SimulationDiverged
    from ..blocks.channels import INPUT
    from ..sim import engine

    if channel not in CHANNELS:
        raise ScenarioError(f"channel = {channel!r}: must be one of {', '.join(CHANNELS)}")
    rate = scenario.controller.rate_hz
    if not (0.0 < omega < math.pi * rate):
        raise ScenarioError(f"omega = {omega!r} rad/s: must be > 0 and below the Nyquist frequency "
                            f"pi controller.rate_hz = {math.pi * rate:g} rad/s")
    i = CHANNELS.index(channel)
    z = float(scenario.reference.altitude)
    T = 2.0 * math.pi / omega
    Tc = 1.0 / rate
    n_win = int(round(cycles * T / Tc))  # whole periods of the window (the cycles end within a period)
    if scenario.mission is not None:
        raise ScenarioError("the sine injection measures the inner loops in hover: give a scenario without "
                            "[mission] (the position loop would move the roll and pitch set-points)")
    held = replace(scenario.reference, roll_deg=0.0, pitch_deg=0.0, yaw_deg=0.0, altitude=z, roll_deg_profile=None,
                   pitch_deg_profile=None, yaw_deg_profile=None, altitude_profile=None)
    s = replace(scenario, reference=held).updated({
        "initial": {"z": z}, "disturbances": {"wind": False},
        "simulation": {"duration": settle + n_win * Tc, "log_every": 1}})
    cp = s.compile()
    P = cp.P
    u_in = INPUT[i]
    if amplitude is None:  # U1..U3 are forces (kf W), U4 a torque (km W)
        amplitude = 0.02 * (P[L.KM] if u_in == 3 else P[L.KF]) * P[L.OMEGA_MAX] ** 2
    P[L.PROBE_ON] = 1.0
    P[L.PROBE_IN] = float(u_in)
    P[L.PROBE_AMP] = float(amplitude)
    P[L.PROBE_W] = float(omega)
    try:
        r = engine.run(cp)
    except SimulationDiverged as e:
        raise ScenarioError(f"the sine injection at {omega:g} rad/s on {channel} diverged: {e}") from None
    t = r["t"][-n_win:]
    u = r[f"U{u_in + 1}"][-n_win:]  # the controller's own command (what its observer is fed)
    d = amplitude * np.sin(omega * t)
    e = np.exp(-1j * omega * t)
    U = np.sum((u - u.mean()) * e)
    V = U + np.sum(d * e)
    return complex(-U / V)


def verify_margins(scenario, channel: str, **kw) -> dict:
    """The analysis' phase and gain margins of one channel against :func:`sine_injection` at the
    crossover and at the phase crossover of the loop around the engine's linearised plant (its
    drag, CoM coupling and dG/dz: what the nonlinear loop has beyond the double integrator).

    Parameters
    ----------
    scenario : qmadrc.scenario.Scenario
        The scenario.
    channel : str
        The channel.
    **kw
        Passed to :func:`sine_injection`.

    Returns
    -------
    dict
        ``phase_margin_deg`` and ``gain_margin_db``, each ``(double integrator's, engine
        linearisation's, measured)``, and the two frequencies used, rad/s (``gain_margin_db`` None
        without a phase crossover).
    """
    ct = _ct()
    loop = loops(scenario)[channel]
    m = margins(loop)
    wc = m["engine_crossover_rad_s"]
    out = {"crossover_rad_s": wc, "phase_margin_deg": None, "gain_margin_db": None, "phase_crossover_rad_s": None}
    if wc:
        Lm = sine_injection(scenario, channel, wc, **kw)
        out["phase_margin_deg"] = (m["phase_margin_deg"], m["engine_phase_margin_deg"],
                                   180.0 + math.degrees(np.angle(Lm)))
    w = frequencies(loop.Tc)
    Lw = np.asarray(ct.frequency_response(loop.engine_L, w).complex).ravel()
    # The phase crossovers: L real and negative, inside the unit circle; the gain margin is the
    # smallest -20 log|L| of them.
    k = np.flatnonzero((np.sign(Lw.imag[:-1]) != np.sign(Lw.imag[1:])) & (Lw.real[:-1] < 0.0)
                       & (np.abs(Lw[:-1]) < 1.0))
    if k.size and m["engine_gain_margin_db"] is not None:
        j = int(k[np.argmax(np.abs(Lw[k]))])
        w180 = float(w[j] - Lw.imag[j] * (w[j + 1] - w[j]) / (Lw.imag[j + 1] - Lw.imag[j]))
        Lm = sine_injection(scenario, channel, w180, **kw)
        out["phase_crossover_rad_s"] = w180
        out["gain_margin_db"] = (m["gain_margin_db"], m["engine_gain_margin_db"], -20.0 * math.log10(abs(Lm)))
    return out
