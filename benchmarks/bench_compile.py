"""What CBIL_FAST_COMPILE=1 (Taichi opt_level 0, set by the test suite) costs and saves.

    python benchmarks/bench_compile.py [--fish 2000] [--steps 200] [--rounds 2]

Each round runs one fresh process per setting, alternating, each with an empty offline kernel cache:
the time to the first finished School step (building the School and compiling its kernels) and the
time of ``--steps`` more steps of ``--fish`` tuna with zero actions. Prints each setting's medians and
the ratio fast / default (timings drift on shared machines: compare the ratio, not the seconds).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile

CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
from cbil_taichi.runtime import init_taichi
init_taichi()
import numpy as np
from cbil_taichi.config import CageConfig, SimConfig, load_species
from cbil_taichi.sim.school import School
fish, steps = int(sys.argv[1]), int(sys.argv[2])
t1 = time.perf_counter()
school = School(load_species("tuna"), CageConfig(), SimConfig(num_agents=fish, seed=0))
school.reset(0)
actions = np.zeros((fish, 3), np.float32)
school.step(actions)
t2 = time.perf_counter()
for _ in range(steps):
    school.step(actions)
t3 = time.perf_counter()
print(json.dumps({"first_step_s": t2 - t1, "steps_s": t3 - t2}))
"""


def run(fast: bool, fish: int, steps: int) -> dict:
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, CBIL_FAST_COMPILE="1" if fast else "0", TI_OFFLINE_CACHE_FILE_PATH=cache)
        out = subprocess.run([sys.executable, "-c", CHILD, str(fish), str(steps)], env=env, capture_output=True,
                             text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fish", type=int, default=2000)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    results = {False: [], True: []}
    for _ in range(args.rounds):
        for fast in (False, True):
            results[fast].append(run(fast, args.fish, args.steps))

    def median(fast, key):
        values = sorted(r[key] for r in results[fast])
        return values[len(values) // 2]

    for key, label in (("first_step_s", "School + kernel compile + first step"), ("steps_s", f"{args.steps} steps")):
        d, f = median(False, key), median(True, key)
        print(f"{label:>38}: default {d:6.2f} s, fast compile {f:6.2f} s, ratio {f / d:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
