"""Faults ([[fault]]) and wind additions ([[gust]], [turbulence]) against closed forms, a plain
Python replay of the observer, and the Dryden spectra's autocorrelations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qmadrc import _layout as L
from qmadrc import adrc, engine, wind
from qmadrc.errors import ScenarioError, SimulationDiverged
from qmadrc.params import Vehicle
from qmadrc.scenario import Scenario, paper

QUIET = {"drag": False, "ground_effect": False, "wind": False, "com_coupling": False, "ground_contact": False}
V = Vehicle()
HOVER = V.mass * V.g


def run(s: Scenario):
    return engine.run(s.compile(), s)


def hover(duration=1.0, **extra) -> Scenario:
    """Open loop at exactly the hover thrust, every disturbance off."""
    return paper().updated({"disturbances": QUIET, "controller": {"kind": "off", "open_loop_U": [HOVER, 0, 0, 0]},
                            "reference": {"altitude": 0.0, "roll_deg": 0.0, "pitch_deg": 0.0},
                            "simulation": {"duration": duration}, **extra})


# --- rotor efficiency ------------------------------------------------------------------------


def test_a_healthy_efficiency_leaves_the_run_bit_for_bit():
    s = paper().updated({"simulation": {"duration": 2.0}})
    r0 = run(s)
    r1 = run(s.updated({"fault": [{"kind": "rotor_efficiency", "rotor": 3, "efficiency": 1.0, "start": 0.5}]}))
    assert np.array_equal(r0.data, r1.data)


@pytest.mark.parametrize("plant", ["paper", "rigid_body"])
@pytest.mark.parametrize("rotor, e", [(2, 0.6), (4, 0.8)])
def test_a_weak_rotor_drops_and_rolls_the_hovering_vehicle_as_eq13_says(rotor, e, plant):
    t0, dt = 0.2, 0.01  # short enough that the roll's cos(phi) leaves the thrust (1e-5)
    r = run(hover(t0 + dt + 0.01, fault=[{"kind": "rotor_efficiency", "rotor": rotor, "efficiency": e,
                                          "start": t0}], plant={"model": plant}))
    k = int(round((t0 + dt) / 1e-3))
    assert abs(r["z"][int(round(t0 / 1e-3))]) < 1e-12  # hovering until the fault
    w2 = HOVER / (4 * V.kf)  # each rotor's squared speed at hover
    # Eq. 13 with rotor i's thrust e kf w^2: the lost thrust drops it, U2 = kf (w4 - w2) rolls it.
    az = -(1 - e) * V.kf * w2 / V.mass
    U2 = V.kf * w2 * ((1 - e) if rotor == 2 else -(1 - e))
    aphi = V.arm_length * U2 / V.Ixx
    assert r["dz"][k] == pytest.approx(az * dt, rel=1e-3)
    assert r["z"][k] == pytest.approx(0.5 * az * dt**2, rel=2e-3)
    assert r["phi"][k] == pytest.approx(0.5 * aphi * dt**2, rel=2e-3)
    assert abs(r["theta"][k]) < 1e-4 * abs(r["phi"][k])  # rotors 2 and 4 are the roll pair (theta: Eq. 11's coupling)
    # The controller keeps believing in what it commanded: the logged U1 stays the hover thrust.
    assert np.allclose(r["U1"], HOVER)


def test_a_divergence_after_a_fault_names_it_as_the_likely_cause():
    s = paper().updated({"fault": [{"kind": "rotor_efficiency", "rotor": 1, "efficiency": 0.5, "start": 3.0}]})
    with pytest.raises(SimulationDiverged, match=r"likely cause: rotor 1 at 50 % efficiency from 3 s"):
        run(s)


# --- sensor faults: a plain Python replay of the observer ------------------------------------


def replay(r, s: Scenario, ch: int, fault: str, t0: float, t1: float):
    """The roll observer fed as [[fault]] says, in plain Python; returns the corrected estimates."""
    c = s.controller
    Tc = 1.0 / c.rate_hz
    Phi, Gam = adrc.discretise(c.eso_gains["roll"], Tc, c.discretisation)
    b = V.arm_length / V.Ixx
    y_true, u = r["phi"], r["U2"]
    xh = np.array([y_true[0], 0.0, 0.0])
    last = y_true[0]
    out = np.empty((len(y_true), 3))
    for k, t in enumerate(r.t):
        y = y_true[k]
        if t0 <= t < t1:
            y = last if fault == "sensor_freeze" else xh[0]
        else:
            last = y
        xh = xh + Gam[:, 2] * (y - xh[0])
        out[k] = xh
        xh = Phi @ xh + Gam[:, 0] * (b * u[k]) + Gam[:, 1] * y
    return out


@pytest.mark.parametrize("fault", ["sensor_freeze", "sensor_dropout"])
def test_sensor_faults_feed_the_observer_what_they_say(fault):
    t0, t1 = 1.0, 1.3
    s = paper().updated({"simulation": {"duration": 2.0},
                         "fault": [{"kind": fault, "channel": "roll", "start": t0, "end": t1}]})
    r = run(s)
    ref = replay(r, s, 0, fault, t0, t1)
    assert np.allclose(r["phi_hat"], ref[:, 0], rtol=0, atol=1e-10)
    assert np.allclose(r["f_phi_hat"], ref[:, 2], rtol=0, atol=1e-6 * np.abs(ref[:, 2]).max())
    # and it matters: the healthy run's estimate differs inside the window
    healthy = run(paper().updated({"simulation": {"duration": 2.0}}))
    win = (r.t >= t0) & (r.t < t1)
    assert np.abs(r["phi_hat"][win] - healthy["phi_hat"][win]).max() > 1e-4


def test_fault_keys_are_checked_by_name():
    bad = [
        ({"kind": "rotor_efficiency", "rotor": 5, "efficiency": 0.5, "start": 1.0}, r"fault\[0\]\.rotor"),
        ({"kind": "rotor_efficiency", "rotor": 1, "efficiency": 1.5, "start": 1.0}, r"fault\[0\]\.efficiency"),
        ({"kind": "rotor_efficiency", "rotor": 1, "start": 1.0}, r"fault\[0\]\.efficiency is required"),
        ({"kind": "sensor_freeze", "channel": "roll", "rotor": 1, "start": 1.0}, r"fault\[0\]\.rotor does not apply"),
        ({"kind": "sensor_freeze", "channel": "x", "start": 1.0}, r"fault\[0\]\.channel"),
        ({"kind": "sensor_dropout", "channel": "roll", "start": 2.0, "end": 1.0}, r"fault\[0\]\.end = 1 s"),
        ({"kind": "stuck", "start": 1.0}, r"fault\[0\]\.kind"),
        ({"kind": "sensor_freeze", "channel": "roll"}, r"fault\[0\]\.start is required"),
        ({"kind": "sensor_freeze", "channel": "roll", "start": 1.0, "colour": 1}, r"fault\[0\]\.colour"),
    ]
    for d, msg in bad:
        with pytest.raises(ScenarioError, match=msg):
            paper().updated({"fault": [d]})
    with pytest.raises(ScenarioError, match=r"fault\[1\]\.rotor = 2: rotor 2 already has a fault"):
        paper().updated({"fault": [{"kind": "rotor_efficiency", "rotor": 2, "efficiency": 0.5, "start": 1.0}] * 2})


def test_faults_gusts_and_turbulence_round_trip_through_toml():
    s = paper().updated({"fault": [{"kind": "rotor_efficiency", "rotor": 2, "efficiency": 0.98, "start": 1.0},
                                   {"kind": "sensor_dropout", "channel": "altitude", "start": 2.0, "end": 2.5}],
                         "gust": [{"axis": "y", "amplitude": -3.0, "start": 1.0, "duration": 0.5}],
                         "turbulence": {"enabled": True, "seed": 7}})
    back = Scenario.from_toml(s.to_toml())
    assert back == s
    assert np.array_equal(run(back).data, run(s).data)


# --- gusts: the airspeed drag, exactly --------------------------------------------------------


@pytest.mark.parametrize("plant", ["paper", "rigid_body"])
@pytest.mark.parametrize("axis, col, k_index", [("x", "dx", 4), ("z", "dz", 3)])
def test_a_gust_pushes_through_the_drag_as_the_exact_recursion_says(axis, col, k_index, plant):
    k = 0.5
    drag_k = [0.0] * 6
    drag_k[k_index] = k
    A, t0, D = 4.0, 0.1, 0.4
    s = hover(0.8, disturbances={**QUIET, "drag": True, "drag_k": drag_k},
              gust=[{"axis": axis, "amplitude": A, "start": t0, "duration": D}], plant={"model": plant})
    r = run(s)
    Tc = 1e-3
    # dv/dt = -k (v - w_k) with w held over each period: v_{k+1} = w_k + (v_k - w_k) exp(-k Tc)
    v = 0.0
    ref = []
    for t in r.t:
        ref.append(v)
        sg = (t - t0) / D
        w = 0.5 * A * (1 - math.cos(2 * math.pi * sg)) if 0 <= sg <= 1 else 0.0
        v = w + (v - w) * math.exp(-k * Tc)
    assert np.allclose(r[col], ref, rtol=0, atol=1e-10)
    assert max(r[col]) > 0.2 * A * k * D  # pushed along +axis by a positive gust


def test_the_mil_f_8785c_gust_rises_as_half_a_1_cosine_and_holds():
    # MIL-F-8785C's discrete gust: (A/2)(1 - cos(pi s / d_m)) up to d_m, then A; the default
    # "1-cosine" is the full pulse (FAR/CS 25.341), back to 0 after D.
    k, A, t0, D = 0.5, 3.0, 0.1, 0.4
    base = dict(disturbances={**QUIET, "drag": True, "drag_k": [0.0, 0.0, 0.0, 0.0, k, 0.0]})
    r = run(hover(1.5, gust=[{"axis": "x", "amplitude": A, "start": t0, "duration": D, "shape": "mil-f-8785c"}],
                  **base))
    v, ref = 0.0, []
    for t in r.t:
        ref.append(v)
        sg = (t - t0) / D
        w = 0.0 if sg < 0 else A if sg > 1 else 0.5 * A * (1 - math.cos(math.pi * sg))
        v = w + (v - w) * math.exp(-k * 1e-3)
    assert np.allclose(r["dx"], ref, rtol=0, atol=1e-10)
    assert r["dx"][-1] > 0.3 * A  # still pushed at the end: the wind holds at A
    pulse = run(hover(1.5, gust=[{"axis": "x", "amplitude": A, "start": t0, "duration": D}], **base))
    assert pulse["dx"][-1] < 0.5 * r["dx"][-1]
    # The key round-trips, its default is left out of the TOML (older files unchanged), and a bad one is named.
    s = paper().updated({"gust": [{"axis": "y", "amplitude": 1.0, "start": 1.0, "duration": 0.5,
                                   "shape": "mil-f-8785c"}]})
    assert Scenario.from_toml(s.to_toml()) == s and 'shape = "mil-f-8785c"' in s.to_toml()
    assert "shape" not in paper().updated({"gust": [{"amplitude": 1.0, "start": 1.0, "duration": 0.5}]}).to_toml()
    with pytest.raises(ScenarioError, match=r"gust\[0\]\.shape.*'1-cosine', 'mil-f-8785c'"):
        paper().updated({"gust": [{"amplitude": 1.0, "start": 1.0, "duration": 0.5, "shape": "sine"}]})


def test_a_gust_on_an_axis_without_drag_is_refused_by_name():
    with pytest.raises(ScenarioError, match=r"gust\[0\] blows along z.*disturbances\.drag"):
        hover(gust=[{"axis": "z", "amplitude": 1.0, "start": 0.0, "duration": 1.0}]).compile()
    with pytest.raises(ScenarioError, match=r"gust\[0\]\.duration"):
        paper().updated({"gust": [{"axis": "x", "amplitude": 1.0, "start": 0.0, "duration": 0.0}]})


# --- Dryden turbulence -------------------------------------------------------------------------


def test_dryden_scale_lengths_and_intensities_of_the_low_altitude_model():
    t = wind.Turbulence(enabled=True, w20=15.4, altitude=304.8)  # 1000 ft: isotropic
    d = wind.dryden(t)
    assert d["x"][0] == pytest.approx(304.8, rel=1e-12) and d["z"][0] == pytest.approx(304.8, rel=1e-12)
    assert d["x"][1] == pytest.approx(1.54, rel=1e-12) and d["z"][1] == pytest.approx(1.54, rel=1e-12)
    low = wind.dryden(wind.Turbulence(enabled=True, w20=15.4, altitude=6.096))  # 20 ft
    # 20 / (0.177 + 0.000823 * 20)^1.2 ft and sigma_w / (...)^0.4
    assert low["x"][0] == pytest.approx(20 / 0.19346**1.2 * 0.3048, rel=1e-4)
    assert low["x"][1] == pytest.approx(1.54 / 0.19346**0.4, rel=1e-4)


@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_the_sampled_filters_have_drydens_variance_and_autocorrelation(axis):
    Ls, sigma, Vel, Tc = 60.0, 1.3, 50.0, 0.04
    tau = Ls / Vel
    Phi, lq, c, lp = wind.discrete(axis, Ls, sigma, Vel, Tc)
    P = np.zeros(L.SIZE)
    i = "xyz".index(axis)
    j = L.TURB + L.TURB_AXIS * i
    P[j:j + 4], P[j + 4:j + 7], P[j + 7:j + 9], P[j + 9:j + 12] = Phi.ravel(), lq, c, lp
    rng = np.random.default_rng(1)
    n_steps = 400_000
    S = np.zeros((3, 2))
    wind.turbulence_start(P, S, rng.standard_normal(6))
    out = np.empty(n_steps)
    w = np.zeros(3)
    noise = rng.standard_normal((n_steps, 6))
    for k in range(n_steps):
        w[:] = 0.0
        wind.turbulence_output(P, S, w)
        out[k] = w[i]
        wind.turbulence_advance(P, S, noise[k])
    assert np.var(out) == pytest.approx(sigma**2, rel=0.05)
    lag = int(round(tau / Tc))
    r = np.mean(out[:-lag] * out[lag:]) / sigma**2
    s = lag * Tc / tau
    # MIL-F-8785C: R_u = e^-s; R_v = R_w = (1 - s / 2) e^-s, s = V tau / L
    expect = math.exp(-s) if axis == "x" else (1 - s / 2) * math.exp(-s)
    assert r == pytest.approx(expect, abs=0.04)


def test_turbulence_is_seeded_and_its_own_stream():
    s = paper().updated({"simulation": {"duration": 2.0}, "turbulence": {"enabled": True, "seed": 3}})
    a, b = run(s), run(s)
    assert np.array_equal(a.data, b.data)
    c = run(s.updated({"turbulence": {"seed": 4}}))
    assert not np.array_equal(a["x"], c["x"])
    calm = run(paper().updated({"simulation": {"duration": 2.0}}))
    assert np.abs(a["x"] - calm["x"]).max() > 1e-3


# --- settings that have no effect: warned of, and the run is the same as without them --------

_RIGID = {"model": "rigid_body"}
_NOCOM = {"com_coupling": False}
# (the base, the base with the setting, the warning, the setting where it acts: no warning)
NO_EFFECT = [
    ({}, {"fault": [{"kind": "rotor_efficiency", "rotor": 1, "efficiency": 0.5, "start": 2.0}]},
     r"fault\[0\]\.start = 2 s is at or after the end of the run .* never acts",
     {"fault": [{"kind": "rotor_efficiency", "rotor": 1, "efficiency": 0.5, "start": 1.9}]}),
    ({}, {"fault": [{"kind": "sensor_dropout", "channel": "roll", "start": 2.5, "end": 3.0}]},
     r"fault\[0\]\.start = 2\.5 s .* the roll sensor never acts",
     {"fault": [{"kind": "sensor_dropout", "channel": "roll", "start": 1.5, "end": 3.0}]}),
    ({}, {"gust": [{"axis": "x", "amplitude": 2.0, "start": 2.0, "duration": 1.0}]},
     r"gust\[0\]\.start = 2 s is at or after the end of the run .* never blows",
     {"gust": [{"axis": "x", "amplitude": 2.0, "start": 1.5, "duration": 1.0}]}),
    ({}, {"plant": {"aero_at": "hub"}}, r"plant\.aero_at = 'hub' has no effect on plant\.model = 'paper'",
     {"plant": {**_RIGID, "aero_at": "hub"}}),
    ({"plant": _RIGID}, {"plant": {**_RIGID, "com_form": "printed"}},
     r"plant\.com_form = 'printed' has no effect on plant\.model = 'rigid_body'", {"plant": {"com_form": "printed"}}),
    ({"disturbances": _NOCOM}, {"disturbances": _NOCOM, "plant": {"com_form": "printed"}},
     r"plant\.com_form = 'printed' has no effect with disturbances\.com_coupling = false",
     {"plant": {"com_form": "printed"}}),
    ({"disturbances": _NOCOM, "plant": _RIGID}, {"disturbances": _NOCOM, "plant": {**_RIGID, "aero_at": "hub"}},
     r"plant\.aero_at = 'hub' has no effect with disturbances\.com_coupling = false",
     {"plant": {**_RIGID, "aero_at": "hub"}}),
]


@pytest.mark.parametrize("without, with_, message, acting", NO_EFFECT)
def test_a_setting_that_has_no_effect_warns_by_name_and_changes_nothing(without, with_, message, acting):
    import warnings

    from qmadrc.errors import ScenarioWarning

    base = paper().updated({"simulation": {"duration": 2.0}})
    a, b = base.updated(without), base.updated(with_)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ScenarioWarning)
        ra = run(a)
        base.updated(acting).compile()  # where it acts, no warning
    with pytest.warns(ScenarioWarning, match=message):
        rb = run(b)
    assert ra.columns == rb.columns and np.array_equal(ra.data, rb.data)
