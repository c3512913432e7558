"""The arm's multibody cost on the rigid plant, split: a 2-link chain held still, moving the whole
run, and the benchmark's (moving 40 % of the run), against the paper and rigid plants' steps, in
alternating rounds (best of each; a shared VM's noise only adds time).

    PYTHONPATH=src python benchmarks/chain_cost.py [--rounds 15]

Prints us a closed-loop step (full logging) and the ratio to the paper run's step
(docs/performance.md, "The arm as a multibody").
"""

from __future__ import annotations

import argparse
import copy
import time

from run import chain_scenario


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=15)
    args = ap.parse_args(argv)
    from qmadrc import engine
    from qmadrc.scenario import paper

    s = paper()
    still = copy.deepcopy(chain_scenario(2))
    for lk in still["arm"]["link"]:
        lk["profile"] = [[0.0, 10.0]]
    moving = copy.deepcopy(chain_scenario(2))
    moving["arm"]["link"][0]["profile"] = [[0.0, 0.0], [10.0, 60.0]]
    moving["arm"]["link"][1]["profile"] = [[0.0, 0.0], [10.0, -45.0]]
    cases = {"paper": s, "rigid": s.updated({"plant": {"model": "rigid_body"}}),
             "chain2": s.updated(chain_scenario(2)), "chain2 held": s.updated(still),
             "chain2 moving": s.updated(moving), "chain4": s.updated(chain_scenario(4))}
    cps = {k: v.compile() for k, v in cases.items()}
    for k in cases:
        engine.run(cps[k], cases[k])
    best = {k: float("inf") for k in cases}
    for _ in range(args.rounds):
        for k in cases:
            t0 = time.perf_counter()
            engine.run(cps[k], cases[k])
            best[k] = min(best[k], (time.perf_counter() - t0) / cps[k].n_steps * 1e6)
    for k, v in best.items():
        print(f"{k:<14} {v:7.3f} us a step  {v / best['paper']:5.2f} x the paper step")


if __name__ == "__main__":
    main()
