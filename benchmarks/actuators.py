"""The numbers of docs/model.md section 7b and the README's "rotor dynamics" paragraph.

    PYTHONPATH=src python benchmarks/actuators.py      # a few minutes; writes benchmarks/actuators_latest.json

(A) Table 2's design on the printed vehicle (`paper`) and on `paper-corrected` with a 20-40 ms motor
lag and 1-2 periods of command delay: the roll/pitch overshoot of the paper run, the roll and
altitude margins, whether it flies. (B) How much lag Table 2's design and the tuned design
(`qmadrc tune --requirements paper --start generic`) tolerate before instability: the analysis'
limit (the first tau at which a channel's loop around the engine linearisation loses stability)
against the simulation's (a hover with small steps, wind off, whose oscillation grows).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from qmadrc.config.scenario import PRESETS, Scenario
from qmadrc.errors import SimulationDiverged
from qmadrc.sim import engine
from qmadrc.sim.metrics import channel_metrics
from qmadrc.studies import analysis

HERE = Path(__file__).resolve().parent


def with_actuators(s: Scenario, tau: float, d: int = 0) -> Scenario:
    return s.updated({"actuators": {"motor_time_constant": tau, "delay_periods": d}})


def paper_run(s: Scenario) -> dict:
    try:
        r = engine.run(s.compile(), s)
    except SimulationDiverged as e:
        return {"flies": False, "diverged": str(e).split(":")[0]}
    m = channel_metrics(r)
    return {"flies": True, "roll_overshoot_pct": m["roll"]["overshoot_pct"],
            "pitch_overshoot_pct": m["pitch"]["overshoot_pct"]}


def margins(s: Scenario) -> dict:
    out = {}
    for ch, lp in analysis.loops(s).items():
        if ch in ("roll", "altitude"):
            m = analysis.margins(lp)
            out[ch] = {"pm_deg": m["engine_phase_margin_deg"], "gm_db": m["engine_gain_margin_db"],
                       "stable": m["engine_closed_loop_stable"]}
    return out


def analysis_stable(s: Scenario) -> bool:
    return all(analysis.margins(lp)["engine_closed_loop_stable"] for lp in analysis.loops(s).values())


def hover(s: Scenario) -> Scenario:
    """Small steps from hover, the wind off: the loop near the state the analysis linearises."""
    return s.updated({"reference": {"roll_deg": 0.5, "pitch_deg": 0.5, "yaw_deg": 0.5,
                                    "altitude": s.reference.altitude},
                      "initial": {"z": s.reference.altitude}, "disturbances": {"wind": False},
                      "simulation": {"duration": 12.0}})


def simulation_stable(s: Scenario) -> bool:
    """A hover whose deviation from the held set-points shrinks from 4-8 s to 8-12 s."""
    try:
        r = engine.run(s.compile(), s)
    except SimulationDiverged:
        return False
    t = r["t"]
    early, late = (t > 4) & (t <= 8), t > 8
    for c in ("phi", "theta", "psi", "z"):
        e = r[c] - r[f"{c}_ref"]
        if np.ptp(e[late]) > np.ptp(e[early]):
            return False
    return True


def limit(stable, lo=0.0, hi=0.2, tol=2e-4) -> float | None:
    """The smallest tau (s) at which ``stable(tau)`` turns false, by bisection (None: stable to hi)."""
    if stable(hi):
        return None
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return 0.5 * (lo + hi)


def tuned_design() -> Scenario:
    with tempfile.TemporaryDirectory() as d:
        subprocess.run([sys.executable, "-m", "qmadrc", "tune", "--requirements", "paper", "--start", "generic",
                        "--out", f"{d}/t"], check=True, capture_output=True)
        return Scenario.load(f"{d}/t/tuned.toml")


def main() -> None:
    out = {"A": {}, "B": {}}
    for preset in ("paper", "paper-corrected"):
        base = PRESETS[preset]()
        rows = {}
        for tau in (0.0, 0.02, 0.03, 0.04):
            for d in (0, 1, 2):
                s = with_actuators(base, tau, d)
                rows[f"tau={tau * 1e3:g}ms,d={d}"] = {**paper_run(s), "margins": margins(s)}
                print(preset, tau, d, rows[f"tau={tau * 1e3:g}ms,d={d}"], flush=True)
        out["A"][preset] = rows
    designs = {"Table 2 on paper-corrected": PRESETS["paper-corrected"](),
               "Table 2 on paper": PRESETS["paper"]()}
    tuned = tuned_design()
    designs["tuned (paper requirements) on paper-corrected"] = PRESETS["paper-corrected"]().updated(
        {"controller": {k: v for k, v in tuned.to_dict()["controller"].items() if k in ("eso_gains", "kp", "kd")}})
    for name, s in designs.items():
        a = limit(lambda tau: analysis_stable(with_actuators(s, tau)))
        sim = limit(lambda tau: simulation_stable(hover(with_actuators(s, tau))))
        out["B"][name] = {"analysis_tau_limit_s": a, "simulation_tau_limit_s": sim}
        print(name, out["B"][name], flush=True)
    (HERE / "actuators_latest.json").write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
