"""The working tree against a release, side by side in one run: closed-loop step time (full log and
metrics only; ADRC, PID, a moving arm, a mission, a noisy run), batch throughput and peak memory.

    python benchmarks/release_compare.py [--release b47cde3] [--repeat 5]

The release is extracted with ``git archive`` into a temporary folder; each measurement runs in a
fresh process on one tree, then the other, alternating, ``--repeat`` times, and the best is kept
(the least time, the most runs per second, the least memory): a shared VM's noise only ever adds
time, so the best of many alternating runs is what each tree can do, and both get the same chances. Prints a table and writes
benchmarks/release_compare.json. (Issue 27's bar: a step at most 1.05x the release's; batch
throughput not lower; memory not higher.)
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

SNIPPET = r"""
import json, resource, sys, time
import numpy as np
from qmadrc import engine
from qmadrc.scenario import paper, pick_and_place, mission_square
from qmadrc.batch import simulate_batch

def best(fn, n=10):
    out = []
    for _ in range(n):
        t = time.perf_counter(); fn(); out.append(time.perf_counter() - t)
    return min(out)  # (n=10 below)

res = {}
cases = {
    "paper": paper(),
    "noisy": paper().updated({"sensors": {"noise_phi": 0.002, "noise_theta": 0.002, "noise_psi": 0.003,
                                          "noise_z": 0.01, "seed": 7}}),
    "pid": paper().updated({"controller": {"kind": "pid"}}),
    "arm": pick_and_place(),
    "mission": mission_square(),
}
for name, s in cases.items():
    cp = s.compile()
    engine.run(cp, s)  # compile or load
    steps = cp.n_steps * cp.n_sub
    res[f"{name} full log [us/step]"] = best(lambda: engine.run(cp, s)) / steps * 1e6
    cm = s.compile(log_every=0)
    engine.run(cm, s)
    res[f"{name} metrics only [us/step]"] = best(lambda: engine.run(cm, s)) / steps * 1e6
members = [paper().updated({"vehicle": {"mass": 1.8 + 0.6 * i / 199}, "simulation": {"duration": 5.0}})
           for i in range(200)]
simulate_batch(members[:2])
t = time.perf_counter(); simulate_batch(members, log="metrics"); dt = time.perf_counter() - t
res["batch 200 x 5 s, metrics [runs/s]"] = 200 / dt
res["peak memory [MB]"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps(res))
"""


def measure(src: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(src / "src"), NUMBA_CACHE_DIR=str(src / ".numba-cache"))
    r = subprocess.run([sys.executable, "-c", SNIPPET], env=env, capture_output=True, text=True)
    if r.returncode:
        raise SystemExit(f"{src}: {r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--release", default="b47cde3")
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        rel = Path(tmp) / "release"
        rel.mkdir()
        arch = subprocess.run(["git", "-C", str(ROOT), "archive", a.release], capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(rel)], input=arch, check=True)
        now = Path(tmp) / "now"
        now.mkdir()
        files = subprocess.run(["git", "-C", str(ROOT), "ls-files", "src"], capture_output=True, text=True,
                               check=True).stdout.split()
        for f in files:  # the working tree as it is (uncommitted edits included)
            (now / f).parent.mkdir(parents=True, exist_ok=True)
            (now / f).write_bytes((ROOT / f).read_bytes())
        runs = {"release": [], "now": []}
        for i in range(a.repeat):
            for name, src in (("release", rel), ("now", now)):
                runs[name].append(measure(src))
                print(f"run {i + 1}/{a.repeat}: {name} done", file=sys.stderr, flush=True)
    keys = list(runs["now"][0])
    def best(k, vals):
        return max(vals) if "runs/s" in k else min(vals)

    med = {n: {k: best(k, [r[k] for r in runs[n]]) for k in keys} for n in runs}
    print(f"{'':44} {'release':>10} {'now':>10} {'now/release':>12}")
    for k in keys:
        print(f"{k:44} {med['release'][k]:10.4g} {med['now'][k]:10.4g} {med['now'][k] / med['release'][k]:12.3f}")
    out = {"release": a.release, "repeat": a.repeat, "best": med, "runs": runs}
    (HERE / "release_compare.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
