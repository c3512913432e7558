"""Rotor dynamics between the mixer and the plant ([actuators]: motor lag, slew limit, command
delay, quantisation): checked against a tight solve_ivp run of the plant with the four rotor
speeds as states, and against the definitions of a delay line and a quantiser."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from qmadrc.blocks import _layout as L
from qmadrc.config.scenario import Scenario
from qmadrc.errors import ScenarioError, SimulationDiverged
from qmadrc.model.plant import rhs
from qmadrc.sim import engine

HOVER = {"reference": {"roll_deg": 2.0, "pitch_deg": -2.0, "yaw_deg": 3.0, "altitude": 5.5}, "initial": {"z": 5.0}}


def _run(extra, duration=1.0):
    s = Scenario.from_dict({**HOVER, "simulation": {"duration": duration}, **extra})
    cp = s.compile()
    return cp, engine.run(cp)


@pytest.mark.parametrize("key, value, words", [
    ("motor_time_constant", -0.01, ">= 0 and <= 1"),
    ("motor_time_constant", 2.0, ">= 0 and <= 1"),
    ("slew_rate", -1.0, "actuators.slew_rate"),
    ("delay_periods", 1.5, "an integer >= 0 and <= 100"),
    ("delay_periods", 101, "actuators.delay_periods"),
    ("resolution", -3, "actuators.resolution"),
    ("motor_lag", 0.02, "motor_time_constant"),
])
def test_bad_values_are_refused_by_name(key, value, words):
    with pytest.raises(ScenarioError) as e:
        Scenario.from_dict({"actuators": {key: value}})
    assert f"actuators.{key}" in str(e.value) or key in str(e.value)
    assert words in str(e.value)


def test_off_by_default_and_round_trip():
    s = Scenario()
    assert s.compile().P[L.ACT_ON] == 0.0
    s2 = Scenario.from_dict({"actuators": {"motor_time_constant": 0.03, "delay_periods": 2}})
    assert Scenario.from_dict(s2.to_dict()) == s2
    assert s2.compile().P[L.ACT_ON] == 1.0


def test_an_instant_motor_is_the_limit_of_a_fast_one():
    # Continuity: a 1e-7 s lag is the instant rotors to within the lag's own effect.
    _, r0 = _run({})
    _, r1 = _run({"actuators": {"motor_time_constant": 1e-7}})
    for c in ("phi", "theta", "psi", "z"):
        assert np.max(np.abs(r1[c] - r0[c])) < 1e-5
    assert "omega1_true" in r1.columns and "omega1_true" not in r0.columns


def _quantise(w, wmax, n):
    return np.floor(w / wmax * n + 0.5) * wmax / n if n else w


def test_delay_line_and_quantiser_match_their_definitions():
    d, n = 3, 400
    cp, r = _run({"actuators": {"delay_periods": d, "resolution": n}}, duration=0.5)
    wmax = cp.P[L.OMEGA_MAX]
    cmd = np.column_stack([r[f"omega{i}"] for i in range(1, 5)])  # the mixer's
    true = np.column_stack([r[f"omega{i}_true"] for i in range(1, 5)])  # what the rotors turn at
    q = _quantise(cmd, wmax, n)
    # No lag: the rotors turn at the command of d periods earlier (the first one before that).
    expect = np.vstack([np.repeat(q[:1], d, axis=0), q[:-d]])
    np.testing.assert_array_equal(true, expect)
    levels = true / (wmax / n)
    np.testing.assert_allclose(levels, np.round(levels), atol=1e-9)


def _reference(cp, r, tau, slew, d, n, t_end):
    """The plant with the rotor speeds as ODE states, DOP853 at rtol 1e-11, driven period by period by
    the kernel's logged mixer commands through an independent quantiser and delay line."""
    P = cp.P.copy()
    Tc = cp.Tc
    kf, km, wmax = P[L.KF], P[L.KM], P[L.OMEGA_MAX]
    cmd = np.column_stack([r[f"omega{i}"] for i in range(1, 5)])
    q = _quantise(cmd, wmax, n)
    wc_all = np.vstack([np.repeat(q[:1], d, axis=0), q[:-d]]) if d else q
    eff = np.ones(4)
    x = np.concatenate([cp.x0, wc_all[0]])
    dx, acc, u = np.empty(12), np.empty(6), np.empty(5)
    states, rotors = [x[:12].copy()], [x[12:].copy()]

    for k in range(int(round(t_end / Tc))):
        wc = wc_all[k]
        t0 = k * Tc
        # rotor faults: efficiency on w^2 within the window
        for i in range(4):
            eff[i] = P[L.ROTOR_EFF + i] if P[L.ROTOR_T0 + i] <= t0 < P[L.ROTOR_T1 + i] else 1.0

        def f(t, X):
            w = X[12:]
            w2 = eff * w * w
            u[0] = kf * w2.sum()
            u[1] = kf * (w2[3] - w2[1])
            u[2] = kf * (w2[0] - w2[2])
            u[3] = km * (w2[0] - w2[1] + w2[2] - w2[3])
            u[4] = -w[0] + w[1] - w[2] + w[3]
            rhs(t, X[:12], u, P, dx, acc)
            dw = (wc - w) / tau if tau > 0 else np.zeros(4)
            if slew > 0:
                dw = np.clip(dw, -slew, slew)
            return np.concatenate([dx, dw])

        sol = solve_ivp(f, (t0, t0 + Tc), x, method="DOP853", rtol=1e-11, atol=1e-11)
        x = sol.y[:, -1]
        states.append(x[:12].copy())
        rotors.append(x[12:].copy())
    return np.array(states), np.array(rotors)


@pytest.mark.slow
@pytest.mark.parametrize("tau, slew, d, n", [(0.03, 0.0, 0, 0), (0.02, 1500.0, 2, 1000)])
def test_against_solve_ivp_with_rotor_speeds_as_states(tau, slew, d, n):
    t_end = 0.4
    errors = []
    for substeps in (1, 2):
        extra = {"actuators": {"motor_time_constant": tau, "slew_rate": slew, "delay_periods": d, "resolution": n},
                 "fault": [{"kind": "rotor_efficiency", "rotor": 2, "efficiency": 0.8, "start": 0.1, "end": 0.3}]}
        s = Scenario.from_dict({**HOVER, "simulation": {"duration": t_end, "substeps": substeps}, **extra})
        cp = s.compile()
        r = engine.run(cp)
        X, Wr = _reference(cp, r, tau, slew, d, n, t_end)
        K = len(r["t"])
        x_kernel = np.column_stack([r[name] for name in L.STATE_NAMES])
        w_kernel = np.column_stack([r[f"omega{i}_true"] for i in range(1, 5)])
        ex = np.max(np.abs(x_kernel - X[:K]))
        ew = np.max(np.abs(w_kernel - Wr[:K]))
        print(f"tau {tau}, slew {slew}, substeps {substeps}: max state error {ex:.2e}, rotor speeds {ew:.2e} rad/s")
        # The rotor speeds are advanced exactly (round-off against DOP853's 1e-11).
        assert ew < 1e-9 * np.max(w_kernel)
        errors.append(ex)
        if slew:  # the slew limit was reached: the test covers the ramp
            rate = np.abs(np.diff(w_kernel, axis=0)) / cp.Tc
            assert rate.max() == pytest.approx(slew, rel=1e-6)
    # The body's RK4 holds each step's mean input, exact in impulse: second order in the step.
    # Measured 8.6e-4 and 2.2e-4 (rad/s, in the body rates, while the motors swing by up to 10
    # rad/s per period and a rotor loses 20 %) at 1 and 0.5 ms.
    assert errors[0] < 2e-3
    assert 3.0 < errors[0] / errors[1] < 5.0


def test_a_slower_motor_costs_phase_until_the_loop_goes():
    # The Table 2 design on the paper plant: each millisecond of lag adds overshoot; far enough, it
    # diverges (docs/model.md, the measured table).
    def paper(tau, duration):
        sc = Scenario.from_dict({"actuators": {"motor_time_constant": tau}, "simulation": {"duration": duration}})
        return engine.run(sc.compile())

    peaks = [np.max(paper(tau, 2.0)["theta"]) for tau in (0.0, 0.001, 0.002)]
    assert peaks[0] < peaks[1] < peaks[2]
    with pytest.raises(SimulationDiverged):
        paper(0.02, 10.0)


def test_rotor_reaction_becomes_a_torque_with_a_lag():
    # With instant rotors the spin-up reaction is an impulse every period and kicks PD's yaw rate to
    # about 1.9 rad/s on paper-corrected; a 20 ms motor spreads it into a torque (0.25 rad/s).
    base = {"base": "paper-corrected", "plant": {"model": "rigid_body", "rotor_reaction": True},
            "controller": {"kind": "pd"}, "simulation": {"duration": 3.0}}
    kicked = engine.run(Scenario.from_dict(base).compile())
    smooth = engine.run(Scenario.from_dict({**base, "actuators": {"motor_time_constant": 0.02}}).compile())
    assert np.max(np.abs(kicked["dpsi"])) > 1.0
    assert np.max(np.abs(smooth["dpsi"])) < 0.4
