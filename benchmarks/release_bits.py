"""SHA-256 of the numbers a release produces for the cases architecture changes must keep bit
for bit: the paper run, a noisy run, pick_and_place, mission_square, the paper run on the rigid
plant (full logs), a small
campaign (its per-member metrics) and a short tune (its design and history).

    python benchmarks/release_bits.py > tests/data/release_bits.json

run at a release records what tests/test_release_bits.py compares the working tree with. The
cases are short versions (a few seconds of flight) so that the test stays in the fast tier.
"""

from __future__ import annotations

import hashlib
import json
import sys

import numpy as np


def _h(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(np.asarray(a, dtype=float))
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def cases() -> dict:
    from qmadrc import engine
    from qmadrc.scenario import mission_square, paper, pick_and_place

    return {
        "paper": paper().updated({"simulation": {"duration": 4.0}}),
        "noisy": paper().updated({"simulation": {"duration": 4.0},
                                  "sensors": {"noise_phi": 0.002, "noise_theta": 0.002, "noise_psi": 0.003,
                                              "noise_z": 0.01, "seed": 7}}),
        "pick_and_place": pick_and_place(),
        "mission_square": mission_square(),
        # The rigid-body plant without an arm (issue 28 kept it: the multibody and the rotor
        # reaction are off there).
        "rigid": paper().updated({"simulation": {"duration": 4.0}, "plant": {"model": "rigid_body"}}),
    }, engine


def runs_of(names=None) -> dict:
    sc, engine = cases()
    out = {}
    for name, s in sc.items():
        if names is not None and name not in names:
            continue
        r = engine.run(s.compile(), s)
        out[name] = {"columns": list(r.columns), "log": _h(r.data)}
    return out


def campaign() -> str:
    from qmadrc.campaign import Campaign, run

    c = Campaign.from_toml("""
[campaign]
name = "bits"
samples = 8
seed = 5
chunk = 4
[base]
simulation = { duration = 1.0 }
[[parameter]]
key = "vehicle.mass"
distribution = "uniform"
low = 1.8
high = 2.4
[[parameter]]
key = "sensors.noise_z"
distribution = "uniform"
low = 0.0
high = 0.01
""")
    res = run(c, workers=1)
    return _h(res.metrics)


def tune() -> str:
    from qmadrc import tuning
    from qmadrc.requirements import Requirements
    from qmadrc.scenario import paper

    s = paper().updated({"simulation": {"duration": 1.0}})
    req = Requirements.from_dict({"objective": {"disturbance_rmse": 1.0}})
    res = tuning.tune(s, req, solver="slsqp", maxiter=2)
    return _h(res.z, [r["objective"] for r in res.history])


def main() -> None:
    out = {"runs": runs_of(), "campaign": campaign(), "tune": tune()}
    json.dump(out, sys.stdout, indent=1)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
