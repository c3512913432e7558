"""What the vehicle-level models cost a closed-loop step (issue 29's bar: rotor dynamics and
realistic sensors on, at most 0.45 us on the developers' machine, 1.55 x its 0.29 us paper step).

    PYTHONPATH=src python benchmarks/vehicle_cost.py     # about a minute

Alternating rounds (the machine's speed drifts), best of 5 per round, the median ratio over the
rounds, each case against ``paper-corrected`` without them, on the kernel each run gets.
"""

from __future__ import annotations

import time

import numpy as np

from qmadrc.config.scenario import PRESETS
from qmadrc.sim import engine

IMU = {"gyro_noise_density": 8.7e-5, "gyro_bias_walk": 1e-5, "attitude": "complementary",
       "accel_noise_density": 3.9e-3}
LAG = {"motor_time_constant": 0.03, "delay_periods": 1}


def cases() -> dict:
    pc = PRESETS["paper-corrected"]()
    return {"paper-corrected": pc,
            "a sensor model that costs nothing (bias 1e-9)": pc.updated({"sensors": {"bias": {"dphi": 1e-9}}}),
            "gyro (noise density, bias walk)": pc.updated({"sensors": {k: IMU[k] for k in ("gyro_noise_density",
                                                                                         "gyro_bias_walk")}}),
            "gyro + complementary filter": pc.updated({"sensors": IMU}),
            "30 ms motor lag + 1 period": pc.updated({"actuators": LAG}),
            "both (issue 29's bar: <= 1.55)": pc.updated({"sensors": IMU, "actuators": LAG})}


def runner(cp):
    kern = engine.kernel(engine.features_for(cp.P, cp.C, False, cp.sensors))
    log = np.zeros((engine.log_rows(cp.n_steps, cp.log_every), len(cp.columns)))
    met, info = np.zeros((4, engine.NMET)), np.zeros(engine.INFO_SIZE)

    def go():
        kern(*cp.blocks(log, met, info, False), engine.scratch(len(cp.columns), None, cp.sensors.buffer))
    return go


def main(rounds: int = 6) -> dict:
    fns = {k: runner(s.compile()) for k, s in cases().items()}
    for f in fns.values():
        f()
    times = {k: [] for k in fns}
    for _ in range(rounds):
        for k, f in fns.items():
            best = 1e9
            for _ in range(5):
                t = time.perf_counter()
                f()
                best = min(best, time.perf_counter() - t)
            times[k].append(best)
    base = np.array(times["paper-corrected"])
    out = {k: float(np.median(np.array(v) / base)) for k, v in times.items()}
    print(f"paper-corrected step here: {np.min(base) / 10000 * 1e6:.3f} us")
    for k, v in out.items():
        print(f"{k:52s} {v:.3f} x")
    return out


if __name__ == "__main__":
    main()
