"""Frequency analysis (qmadrc.analysis) against closed forms, the stepped observer and the
full nonlinear engine."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

control = pytest.importorskip("control", reason="python-control is a dependency of qmadrc analyze")

from qmadrc import analysis, engine  # noqa: E402
from qmadrc.adrc import eso_correct, eso_predict  # noqa: E402
from qmadrc.cli import main  # noqa: E402
from qmadrc.errors import ScenarioError  # noqa: E402
from qmadrc.scenario import paper  # noqa: E402

QUIET = {"drag": False, "ground_effect": False, "wind": False, "com_coupling": False}


@pytest.mark.parametrize("b, kp, kd", [(25.0, 90.0, 19.6), (1.0, 4.0, 1.0), (0.5, 10.0, 9.0)])
def test_margins_of_a_continuous_pd_on_a_double_integrator_equal_the_closed_form(b, kp, kd):
    L = control.tf([b * kd, b * kp], [1.0, 0.0, 0.0])
    one = control.tf([1.0], [1.0])
    loop = analysis.Loop("test", 1e-4, b, b, None, None, L, control.feedback(one, L), control.feedback(L, one),
                         control.feedback(one, L), control.feedback(one, L))
    m = analysis.margins(loop)
    # |L(jw)| = 1: w^4 = b^2 (kp^2 + kd^2 w^2); phase margin = atan(kd wc / kp).
    wc = math.sqrt((b * b * kd * kd + math.sqrt(b**4 * kd**4 + 4 * b * b * kp * kp)) / 2.0)
    assert m["crossover_rad_s"] == pytest.approx(wc, rel=1e-6)
    assert m["phase_margin_deg"] == pytest.approx(math.degrees(math.atan(kd * wc / kp)), rel=1e-6)
    assert m["delay_margin_s"] == pytest.approx(math.atan(kd * wc / kp) / wc, rel=1e-6)
    assert m["gain_margin_db"] is None  # the phase never reaches -180 again above 0


def _pd_pid_loop(b, bm, kp, kd, ki, Tc):
    """L(z) of the engine's PD (ki = 0) or PID on b / s^2 behind a zero-order hold, from the hold's
    z-transforms (position b Tc^2 (z + 1) / (2 (z - 1)^2), rate b Tc / (z - 1)) and the forward-Euler
    integral Tc ki / (z - 1): (numerator, denominator), numpy polynomials in z."""
    g = b / bm
    if ki == 0.0:
        return g * np.polyadd(kp * Tc**2 / 2 * np.array([1.0, 1.0]), kd * Tc * np.array([1.0, -1.0])), np.poly([1, 1])
    num = np.polyadd(np.polyadd(kp * Tc**2 / 2 * np.poly([-1, 1]), ki * Tc**3 / 2 * np.array([1.0, 1.0])),
                     kd * Tc * np.poly([1, 1]))
    return g * num, np.poly([1, 1, 1])


def _closed_form_margins(num, den, Tc):
    from scipy.optimize import brentq

    def L(w):
        z = np.exp(1j * w * Tc)
        return np.polyval(num, z) / np.polyval(den, z)

    w = np.geomspace(1e-2, math.pi / Tc * (1 - 1e-9), 400_001)
    Lw = L(w)
    gc = [brentq(lambda x: abs(L(x)) - 1.0, w[k], w[k + 1], xtol=1e-13)
          for k in np.flatnonzero(np.diff(np.sign(np.abs(Lw) - 1.0)) != 0)]
    pc = [brentq(lambda x: L(x).imag, w[k], w[k + 1], xtol=1e-13)
          for k in np.flatnonzero((np.diff(np.sign(Lw.imag)) != 0) & (Lw.real[:-1] < 0))]
    gms = [1.0 / abs(L(x)) for x in pc] + ([-1.0 / L(math.pi / Tc).real] if L(math.pi / Tc).real < 0 else [])
    up = [g for g in gms if g > 1.0]
    pms = [180.0 + math.degrees(np.angle(L(x))) for x in gc]
    return {"crossover_rad_s": max(gc), "phase_margin_deg": min((p + 180.0) % 360.0 - 180.0 for p in pms),
            "gain_margin_db": 20 * math.log10(min(up)) if up else None}


@pytest.mark.parametrize("kind", ["pd", "pid"])
def test_pd_and_pid_margins_equal_a_closed_form_of_the_discrete_loop(kind):
    # The controller believes a lighter roll inertia (b != b_true) and a heavier vehicle.
    s = paper().updated({"controller": {"kind": kind, "model": {"Ixx": 0.012, "mass": 2.3}}})
    lps = analysis.loops(s)
    c = s.controller
    assert lps["roll"].b_true == pytest.approx(0.45 / 0.018) and lps["roll"].b == pytest.approx(0.45 / 0.012)
    for ch in ("roll", "yaw", "altitude"):
        lp = lps[ch]
        ki = c.ki[ch] if kind == "pid" else 0.0
        num, den = _pd_pid_loop(lp.b_true, lp.b, c.kp[ch], c.kd[ch], ki, lp.Tc)
        want = _closed_form_margins(num, den, lp.Tc)
        got = analysis.margins(lp)
        assert got["crossover_rad_s"] == pytest.approx(want["crossover_rad_s"], rel=1e-7), ch
        assert got["phase_margin_deg"] == pytest.approx(want["phase_margin_deg"], rel=1e-6), ch
        assert got["gain_margin_db"] == pytest.approx(want["gain_margin_db"], rel=1e-9), ch
        # The gain margin is where the closed loop den + K num loses stability.
        K = 10 ** (got["gain_margin_db"] / 20)
        radius = [np.abs(np.roots(np.polyadd(den, k * num))).max() for k in (0.99 * K, K, 1.01 * K)]
        assert radius[0] < 1.0 < radius[2] and radius[1] == pytest.approx(1.0, abs=1e-9), ch


def test_the_equivalent_controller_equals_the_observer_and_law_stepped_in_time():
    s = paper().updated({"controller": {"eso_bandwidth": 40.0}})
    b, _, cp = analysis.gains_at_hover(s)
    rng = np.random.default_rng(3)
    n = 400
    y = np.cumsum(rng.normal(size=n)) * 1e-3
    r = np.where(np.arange(n) > 50, 0.1, 0.0)
    for i, ch in enumerate(("roll", "altitude")):
        ctrl = analysis.controller_ss(s, ch, cp, b[i * 3])
        u_ss = np.asarray(control.forced_response(ctrl, np.arange(n) * cp.Tc, np.vstack([y, r])).outputs).ravel()
        # The engine's own observer kernels, stepped: correct, law (Eq. 21), predict with b u.
        k = i * 3
        xh = np.zeros((4, 3))
        kp, kd = s.controller.kp[ch], s.controller.kd[ch]
        u = np.empty(n)
        for j in range(n):
            eso_correct(xh, cp.Gam, k, y[j])
            u[j] = (kp * (r[j] - xh[k, 0]) + kd * (0.0 - xh[k, 1]) - xh[k, 2]) / b[k]
            eso_predict(xh, cp.Phi, cp.Gam, k, b[k] * u[j], y[j])
        assert np.allclose(u_ss, u, rtol=1e-9, atol=1e-9 * np.abs(u).max())


@pytest.mark.slow
@pytest.mark.parametrize("kind", analysis.kinds())
def test_the_disturbance_response_matches_a_sine_sweep_through_the_nonlinear_engine(kind):
    # A small sinusoidal roll acceleration (Eq. 4's wind on roll only) at hover with everything
    # else off: the roll angle's amplitude and phase against S / (j w)^2 of the analysed loop.
    base = paper().updated({"controller": {"kind": kind},
                            "disturbances": {**QUIET, "wind": True, "wind_alpha": 0.0,
                                             "wind_beta": [0.5, 0, 0, 0, 0, 0], "wind_phase": 0.0},
                            "reference": {"roll_deg": 0.0, "pitch_deg": 0.0, "yaw_deg": 0.0, "altitude": 5.0},
                            "initial": {"z": 5.0}, "simulation": {"duration": 14.0}})
    lp = analysis.loops(base)["roll"]
    m = analysis.margins(lp)
    wc = m["crossover_rad_s"]
    for w in np.geomspace(0.3 * wc, 3.0 * wc, 7):
        s = base.updated({"disturbances": {"wind_frequency": float(w)}})
        r = engine.run(s.compile(), s)
        t, phi = r.t, r["phi"]
        sel = t > 7.0
        A = np.column_stack([np.sin(w * t[sel]), np.cos(w * t[sel]), np.ones(sel.sum())])
        cs, cc, _ = np.linalg.lstsq(A, phi[sel], rcond=None)[0]
        measured = complex(cs, cc) / 0.5  # phi = Im(H e^{jwt}) for w = sin(wt): H = cs + j cc
        Sw = np.asarray(control.frequency_response(lp.S, [w]).complex).ravel()[0]
        expected = Sw / (1j * w) ** 2
        assert abs(20 * math.log10(abs(measured) / abs(expected))) < 1.0, w
        dphase = math.degrees(np.angle(measured / expected))
        assert abs(dphase) < 5.0, w


def test_table2_margins_are_the_documented_ones():
    m = analysis.all_margins(paper())
    assert m["roll"]["phase_margin_deg"] == pytest.approx(58.4, abs=0.1)
    assert m["roll"]["gain_margin_db"] == pytest.approx(8.31, abs=0.02)
    assert m["altitude"]["phase_margin_deg"] == pytest.approx(71.9, abs=0.1)
    for v in m.values():
        assert 1.0 < v["sensitivity_peak"] < 2.0 and v["crossover_rad_s"] > 5.0


@pytest.mark.slow
def test_design_margins_agree_with_the_full_analysis_and_see_instability():
    s = paper()
    cp = s.compile(log_every=0)
    full = analysis.all_margins(s)
    for ch in ("roll", "altitude"):
        d = analysis.design_margins(s, ch, cp)
        assert d["gain_margin_db"] == pytest.approx(full[ch]["gain_margin_db"], rel=1e-3)
        assert d["phase_margin_deg"] == pytest.approx(full[ch]["phase_margin_deg"], rel=1e-3)
        assert d["sensitivity_peak"] == pytest.approx(full[ch]["sensitivity_peak"], rel=2e-3)
    # A derivative gain of 1 instead of 19.6 leaves less phase and a higher sensitivity peak.
    weak = analysis.design_margins(s, "roll", cp, {"kd": 1.0})
    assert weak["phase_margin_deg"] < full["roll"]["phase_margin_deg"] - 10
    assert weak["sensitivity_peak"] > full["roll"]["sensitivity_peak"]
    bad = analysis.design_margins(s, "roll", cp, {"kp": 1e5})
    assert bad["gain_margin_db"] == -math.inf


@pytest.mark.slow
def test_a_model_mismatch_shows_in_the_margins():
    # The controller believing half the true roll inertia applies twice the gain it thinks.
    nominal = analysis.all_margins(paper())["roll"]
    s = paper().updated({"controller": {"model": {"Ixx": 0.009}}})
    lp = analysis.loops(s)["roll"]
    assert lp.b == pytest.approx(2.0 * lp.b_true)
    m = analysis.margins(lp)
    assert m["gain_margin_db"] == pytest.approx(nominal["gain_margin_db"] + 20 * math.log10(2.0), abs=0.05)


@pytest.mark.slow
def test_the_gyroscopic_stability_limit_is_near_107_rad_s_and_scales_with_1_over_Jr():
    lim = analysis.gyro_stability_limit(paper())
    assert 100.0 < lim < 115.0
    small = analysis.gyro_stability_limit(paper().updated({"vehicle": {"Jr": 6e-5}}))
    assert small / lim == pytest.approx(100.0, rel=0.02)


def test_the_nonlinear_engine_loses_roll_and_pitch_past_the_gyroscopic_limit():
    # A constant yaw disturbance makes the yaw loop hold a torque, hence a rotor-speed sum
    # Omega_r; a small roll kick then decays below the limit and grows above it.
    lim = analysis.gyro_stability_limit(paper())
    out = {}
    for alpha in (0.9, 1.4):
        s = paper().updated({"disturbances": {**QUIET, "wind": True, "wind_beta": 0.0,
                                              "wind_alpha": [0, 0, alpha, 0, 0, 0]},
                             "reference": {"roll_deg": 0.0, "pitch_deg": 0.0, "yaw_deg": 0.0, "altitude": 5.0},
                             "initial": {"z": 5.0, "dphi": 0.05}, "simulation": {"duration": 6.0}})
        try:
            r = engine.run(s.compile(), s)
        except Exception:  # diverged
            out[alpha] = (None, math.inf)
            continue
        wr = -r["omega1"] + r["omega2"] - r["omega3"] + r["omega4"]
        late = r.t > 4.0
        out[alpha] = (float(np.mean(np.abs(wr[late]))), float(np.max(np.abs(r["phi"][late]))))
    below, above = out[0.9], out[1.4]
    assert below[0] < lim and below[1] < 1e-3
    assert above[1] > 10 * below[1] + 1e-3


@pytest.mark.slow
def test_analyze_writes_margins_and_figures_and_refuses_bad_input(tmp_path, capsys):
    out = tmp_path / "an"
    assert main(["analyze", "--out", str(out)]) == 0
    m = json.loads((out / "margins.json").read_text())
    assert set(m["channels"]) == {"roll", "pitch", "yaw", "altitude"}
    assert set(m["channels"]["roll"]) == set(analysis.MARGIN_KEYS)
    assert 100 < m["roll_pitch_gyro"]["omega_r_limit_rad_s"] < 115
    for f in ("loop_roll.png", "nyquist.png", "gyro_coupling.png"):
        assert (out / "figures" / f).stat().st_size > 10_000
    assert m["operating_point"]["time_s"] == 0.0 and m["operating_point"]["payloads_held"] == []
    assert main(["analyze", "--set", "controller.kind=off", "--out", str(tmp_path / "x")]) == 2
    assert "frequency analysis does not support controller.kind = 'off'" in capsys.readouterr().err
    assert main(["analyze", "--delay", "-1", "--out", str(tmp_path / "y")]) == 2
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


@pytest.mark.slow
def test_the_loops_at_a_time_are_those_of_the_vehicle_frozen_as_it_is_then():
    # pick_and_place at 15 s: the arm out at 0.6 m holding 0.4 kg at 2 m, the controller's model
    # still the vehicle at t = 0. The same as a scenario without arm or profile whose vehicle is
    # that one, with that model, at that altitude.
    from dataclasses import replace

    from qmadrc import arm
    from qmadrc.scenario import pick_and_place

    s = pick_and_place()
    op = analysis.operating_point(s, 15.0)
    assert op == {"time_s": 15.0, "altitude_m": 2.0, "mass_kg": pytest.approx(2.4), "Ixx": op["Ixx"],
                  "Iyy": op["Iyy"], "Izz": op["Izz"], "model_mass_kg": 2.0, "arm_extension_m": pytest.approx(0.6),
                  "payload_kg": 0.4, "payloads_held": [0], "mission": False, "mission_leg": None}
    frozen = replace(s, vehicle=arm.vehicle_at(s, s.compile().P, 15.0), arm=None, payloads=(),
                     controller=replace(s.controller, model=s.model),
                     reference=replace(s.reference, altitude_profile=None, altitude=2.0))
    assert frozen.vehicle.Ixx == pytest.approx(op["Ixx"]) and frozen.vehicle.Ixx > s.vehicle.Ixx
    at15, same, at0 = analysis.all_margins(s, at=15.0), analysis.all_margins(frozen), analysis.all_margins(s)
    for ch in at15:
        assert {k for k, v in at15[ch].items() if v is None} == {k for k, v in same[ch].items() if v is None}
        assert ({k: v for k, v in at15[ch].items() if v is not None}
                == pytest.approx({k: v for k, v in same[ch].items() if v is not None}, rel=1e-9)), ch
    # t = 0 is another state: 15 times the roll inertia at 15 s leaves 5.7 deg of phase margin.
    assert at0["roll"]["phase_margin_deg"] > 50.0 > 10.0 > at15["roll"]["phase_margin_deg"]
    assert analysis.operating_point(s, 0.0)["altitude_m"] == 0.0  # on the ground, where the profile starts
    with pytest.raises(ScenarioError, match=r"at = 49.0: the time to analyse must be within the run, 0 <= at <= "
                                            r"simulation.duration = 48 s"):
        analysis.loops(s, at=49.0)


@pytest.mark.slow
def test_analyze_at_says_what_it_analysed_and_refuses_a_time_outside_the_run(tmp_path, capsys):
    out = tmp_path / "an"
    assert main(["analyze", "--preset", "mission_square", "--at", "12", "--out", str(out), "--no-figures"]) == 0
    cap = capsys.readouterr()
    op = json.loads((out / "margins.json").read_text())["operating_point"]
    assert op["time_s"] == 12.0 and op["mission"] and op["mission_leg"] == "waypoints[2]" and op["altitude_m"] == 3.0
    line = ("t = 12 s, level hover at the altitude set-point z = 3 m; mass 2 kg (the controller's model: 2 kg); "
            "no payload held; mission leg waypoints[2] (its position loop is outside the analysis)")
    assert op["description"] == line and f"operating point: {line}" in cap.out and line in cap.err
    for bad in ("41", "-0.5", "nan", "inf"):
        assert main(["analyze", "--preset", "mission_square", "--at", bad, "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err
        assert "--at = " in err and "0 <= --at <= simulation.duration = 40 s" in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
def test_margin_requirements_are_met_by_the_tuner_as_the_full_analysis_measures_them():
    from qmadrc.requirements import Requirements
    from qmadrc.tuning import tune

    req = Requirements.from_dict({"objective": {"iae": {"roll": 1.0}},
                                  "margin": [{"channel": "roll", "gain_margin_db": 10.0, "phase_margin_deg": 60.0}]})
    base = paper().updated({"simulation": {"duration": 3.0}, "disturbances": {"wind": False}})
    assert analysis.all_margins(base)["roll"]["gain_margin_db"] < 10.0  # Table 2 misses it
    res = tune(base, req, free=["kp_roll", "kd_roll"], maxiter=30)
    assert res.final.feasible
    names = dict(res.margins())
    assert "margin roll: gain margin >= 10 dB" in names and "margin roll: phase margin >= 60 deg" in names
    m = analysis.all_margins(res.scenario)["roll"]
    assert m["gain_margin_db"] >= 10.0 - 1e-3 and m["phase_margin_deg"] >= 60.0 - 1e-2
    # The margins bind: without them the same search ends with less gain margin.
    free = tune(base, Requirements.from_dict({"objective": {"iae": {"roll": 1.0}}}), free=["kp_roll", "kd_roll"],
                maxiter=30)
    assert analysis.all_margins(free.scenario)["roll"]["gain_margin_db"] < 10.0


@pytest.mark.parametrize("margin, needle", [
    ({"gain_margin_db": 6.0}, "margin[0].channel"),
    ({"channel": "roll"}, "margin[0] needs at least one of"),
    ({"channel": "rol", "gain_margin_db": 6.0}, "margin[0].channel"),
    ({"channel": "roll", "phase_margin_deg": 200.0}, "margin[0].phase_margin_deg"),
    ({"channel": "roll", "sensitivity_peak": 0.5}, "margin[0].sensitivity_peak"),
    ({"channel": "roll", "delay": 0.1}, "margin[0].delay"),
])
def test_bad_margin_requirements_are_refused_by_name(margin, needle):
    from qmadrc.errors import ScenarioError
    from qmadrc.requirements import Requirements

    with pytest.raises(ScenarioError) as e:
        Requirements.from_dict({"objective": {"iae": 1.0}, "margin": [margin]})
    assert needle in str(e.value)


@pytest.mark.slow
def test_an_unstable_loop_has_no_delay_margin_and_the_engine_linearisation_says_what_flies(tmp_path, capsys):
    # pick_and_place's PID at 15 s: on the double integrator l / Ixx (Ixx 15 times t = 0's) the
    # loop's phase margin is negative and its closed loop unstable; the engine's own equations
    # add the CoM coupling of the payload 0.6 m below (a restoring stiffness) and stay stable,
    # as a run that is disturbed at the grasp shows.
    from qmadrc.cli_shared import load_scenario

    s = load_scenario(None, "pick_and_place", ["controller.kind=pid"])
    m = analysis.all_margins(s, at=15.0)["roll"]
    # The closed loop by hand: ZOH double integrator x+ = Ad x + Bd u, u = -(kp phi + kd dphi + I) / b,
    # I+ = I + Tc ki phi.
    lp = analysis.loops(s, at=15.0)["roll"]
    Tc, b, bt, c = lp.Tc, lp.b, lp.b_true, s.controller
    kp, kd, ki = c.kp["roll"], c.kd["roll"], c.ki["roll"]
    Ad = np.array([[1.0, Tc], [0.0, 1.0]])
    Bd = np.array([[bt * Tc * Tc / 2.0], [bt * Tc]])
    Acl = np.block([[Ad - Bd @ np.array([[kp, kd]]) / b, -Bd / b], [np.array([[Tc * ki, 0.0, 1.0]])]])
    pole = np.max(np.abs(np.linalg.eigvals(Acl)))
    assert pole > 1.0 and m["closed_loop_pole_max"] == pytest.approx(pole, rel=1e-9)
    assert m["phase_margin_deg"] < 0.0 and not m["closed_loop_stable"] and m["delay_margin_s"] is None
    assert m["engine_closed_loop_stable"] and m["engine_closed_loop_pole_max"] < 1.0
    assert all(v["closed_loop_stable"] for v in analysis.all_margins(s, at=0.0).values())

    out = tmp_path / "an"
    assert main(["analyze", "--preset", "pick_and_place", "--at", "15", "--set", "controller.kind=pid",
                 "--out", str(out), "--no-figures"]) == 0
    lines = {ln.split()[0]: ln for ln in capsys.readouterr().out.splitlines() if ln.split()}
    assert "unstable" in lines["roll"] and "inf" not in lines["roll"] and "unstable" not in lines["yaw"]
    assert "roll:" in lines and "is stable" in lines["roll:"]
    saved = json.loads((out / "margins.json").read_text())["channels"]["roll"]
    assert saved["delay_margin_s"] is None and saved["closed_loop_stable"] is False

    # The engine: a 2 deg roll set-point, the grasp at 10 s kicks the loop; the error decays
    # (the double integrator's pole would grow it about 4-fold from 13 to 19 s; the climb at 20 s
    # kicks it again).
    run = tmp_path / "run"
    assert main(["simulate", "--preset", "pick_and_place", "--set", "controller.kind=pid", "--set",
                 "reference.roll_deg=2", "--set", "simulation.duration=20", "--out", str(run), "--no-figures"]) == 0
    d = np.genfromtxt(run / "timeseries.csv", delimiter=",", names=True)
    e = np.abs(d["phi"] - d["phi_ref"])
    early, late = e[(d["t"] >= 11) & (d["t"] < 13)].max(), e[(d["t"] >= 17) & (d["t"] < 20)].max()
    assert late < 0.5 * early


# --- the actuator in the loop, and the margins measured through the nonlinear loop -------------

LAGGED = {"actuators": {"motor_time_constant": 0.03, "delay_periods": 1}}


@pytest.mark.parametrize("extra", [{}, LAGGED], ids=["instant rotors", "30 ms lag, 1 period delay"])
@pytest.mark.parametrize("channel", ["roll", "altitude"])
def test_sine_injection_through_the_nonlinear_loop_measures_the_predicted_margins(extra, channel):
    """A sine added between the controller and the rotors of the nonlinear loop (mixer, motor lag
    and delay as states of the plant, drag, CoM coupling, G(z)) gives L = -U / (U + D): its phase
    at the predicted crossover and its gain at the predicted phase crossover are the engine
    linearisation's margins (measured within 0.07 deg and 0.03 dB; the issue asks 2 deg, 0.5 dB)."""
    from qmadrc.scenario import paper_corrected

    s = paper_corrected().updated(extra)
    v = analysis.verify_margins(s, channel)
    _, pm_engine, pm_meas = v["phase_margin_deg"]
    _, gm_engine, gm_meas = v["gain_margin_db"]
    assert abs(pm_meas - pm_engine) < 0.25
    assert abs(gm_meas - gm_engine) < 0.1


def test_the_motor_lag_and_the_delay_cost_the_margins_the_tuner_sees_too():
    from qmadrc.scenario import paper_corrected

    base, lagged = paper_corrected(), paper_corrected().updated(LAGGED)
    m0 = analysis.margins(analysis.loops(base)["roll"])
    m1 = analysis.margins(analysis.loops(lagged)["roll"])
    assert m1["phase_margin_deg"] < m0["phase_margin_deg"] - 20.0  # 58.4 -> 30.6 deg
    assert m1["gain_margin_db"] < m0["gain_margin_db"] - 1.0
    # the tuner's fast margins (analysis.design_margins) see the same loop
    d = analysis.design_margins(lagged, "roll")
    assert d["phase_margin_deg"] == pytest.approx(m1["phase_margin_deg"], abs=0.1)
    assert d["gain_margin_db"] == pytest.approx(m1["gain_margin_db"], abs=0.05)
    # an extra --delay of one period and delay_periods = 1 are the same loop
    mA = analysis.margins(analysis.loops(paper_corrected(), delay=0.001)["roll"])
    mB = analysis.margins(analysis.loops(paper_corrected().updated({"actuators": {"delay_periods": 1}}))["roll"])
    assert mA["phase_margin_deg"] == pytest.approx(mB["phase_margin_deg"], abs=1e-9)


def test_cli_verify_prints_the_measured_margins_and_refuses_a_delay(tmp_path, capsys):
    out = tmp_path / "v"
    assert main(["analyze", "--preset", "paper-corrected", "--verify", "--no-figures", "--out", str(out)]) == 0
    report = json.loads((out / "margins.json").read_text())
    assert set(report["verified"]) == {"note", "roll", "pitch", "yaw", "altitude"}
    assert "measured by sine injection" in capsys.readouterr().out
    bad = tmp_path / "bad"
    assert main(["analyze", "--verify", "--delay", "0.002", "--no-figures", "--out", str(bad)]) == 2
    assert not bad.exists()
