"""What a kernel variant is worth against the kernel with everything (``engine.ALL``).

    NUMBA_CACHE_DIR=$(mktemp -d) python benchmarks/kernel_variants.py MODE

MODE: ``plain`` / ``all`` (the paper's run on its own variant / on ``engine.ALL``, by replacing
``engine.features_for``), ``kinds_plain`` / ``kinds_all`` (the same with PID), ``tune_plain`` /
``tune_all`` (a tuner batch on ``tuning.PLAIN_LOOP`` / on the kernel with everything). Prints the
CPU seconds of the first run (numba's compile, on the empty cache the caller gives it) and the
CPU time of a warm run (best of 7; a tuner run's best of 5 batches of 20). Run each mode in a new
process with a new cache; docs/performance.md has what it measured.
"""

import json
import sys
import time

import numpy as np

from qmadrc import engine
from qmadrc.scenario import paper

mode = sys.argv[1]
if mode.endswith("_all"):
    engine.features_for = lambda P, C, metrics: engine.ALL
if mode.startswith("tune"):
    from qmadrc import tuning
    from qmadrc.requirements import Requirements

    if mode.endswith("_all"):
        tuning.takes_plain_loop = lambda P, C: False
    prob = tuning.Problem(paper().updated({"controller": tuning.GENERIC_START}), Requirements.load("paper"),
                          tuning.DesignSpace.make(), threads=1)
    t = time.process_time()
    prob.evaluate([prob.z0])
    first = time.process_time() - t
    rng = np.random.default_rng(0)
    best = np.inf
    for _ in range(5):
        Z = [prob.z0 + rng.normal(0, 0.01, len(prob.z0)) for _ in range(20)]
        t = time.process_time()
        prob.evaluate(Z)
        best = min(best, (time.process_time() - t) / 20)
    print(json.dumps({"mode": mode, "first_s": first, "per_run_ms": best * 1e3}))
    sys.exit()
s = paper() if not mode.startswith("kinds") else paper().updated({"controller": {"kind": "pid"}})
cp = s.compile()
t = time.process_time()
engine.run(cp, s)
first = time.process_time() - t
best = np.inf
for _ in range(7):
    t = time.process_time()
    engine.run(cp, s)
    best = min(best, time.process_time() - t)
print(json.dumps({"mode": mode, "first_s": first, "us_per_step": best / (cp.n_steps * cp.n_sub) * 1e6}))
