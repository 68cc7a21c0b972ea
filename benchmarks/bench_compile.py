"""What CBIL_FAST_COMPILE=1 (set by the test suite) costs and saves.

    python benchmarks/bench_compile.py [--fish 2000] [--steps 200] [--schools 3] [--rounds 2]

It does two things (cbil_taichi/runtime.py): Taichi's opt_level 0, and Taichi's front end formats each
kernel line's source position once per process instead of once per kernel instantiation. Three settings:
default; opt_level 0 alone ("fast, no memo"); both ("fast"). Each round runs one fresh process per
setting, in turn, each with an empty offline kernel cache: the time to the first finished School step
(building the School and compiling its kernels), the mean time of each further School of another size
(``--schools`` in all: a new School is a new kernel instantiation, as in the tests) and the time of
``--steps`` more steps of ``--fish`` tuna with zero actions. Prints each setting's medians and the ratios
against the default (timings drift on shared machines: compare the ratios, not the seconds).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile

CHILD = r"""
import json, sys, time
import cbil_taichi.runtime as runtime
if sys.argv[4] == "0":
    runtime._memoise_source_positions = lambda: None
runtime.init_taichi()
import numpy as np
from cbil_taichi.config import CageConfig, SimConfig, load_species
from cbil_taichi.sim.school import School
fish, steps, schools = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])

def first_step(n):
    school = School(load_species("tuna"), CageConfig(), SimConfig(num_agents=n, seed=0))
    school.reset(0)
    actions = np.zeros((n, 3), np.float32)
    school.step(actions)
    return school, actions

t1 = time.perf_counter()
school, actions = first_step(fish)
t2 = time.perf_counter()
for _ in range(steps):
    school.step(actions)
t3 = time.perf_counter()
for k in range(1, schools):
    first_step(fish + k)
t4 = time.perf_counter()
print(json.dumps({"first_step_s": t2 - t1, "steps_s": t3 - t2, "next_school_s": (t4 - t3) / max(1, schools - 1)}))
"""


SETTINGS = {"default": ("0", "0"), "fast, no memo": ("1", "0"), "fast": ("1", "1")}
"""setting -> (CBIL_FAST_COMPILE, whether the source positions are memoised)"""


def run(setting: str, fish: int, steps: int, schools: int) -> dict:
    fast, memo = SETTINGS[setting]
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, CBIL_FAST_COMPILE=fast, TI_OFFLINE_CACHE_FILE_PATH=cache)
        out = subprocess.run([sys.executable, "-c", CHILD, str(fish), str(steps), str(schools), memo], env=env,
                             capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fish", type=int, default=2000)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--schools", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    if min(args.fish, args.steps, args.schools, args.rounds) < 1:
        print("error: --fish, --steps, --schools and --rounds must be positive", file=sys.stderr)
        return 2
    results = {k: [] for k in SETTINGS}
    for _ in range(args.rounds):
        for setting in SETTINGS:
            results[setting].append(run(setting, args.fish, args.steps, args.schools))

    def median(setting, key):
        values = sorted(r[key] for r in results[setting])
        return values[len(values) // 2]

    rows = [("first_step_s", "School + kernel compile + first step"), ("steps_s", f"{args.steps} steps")]
    if args.schools > 1:
        rows.append(("next_school_s", "each further School (+ first step)"))
    for key, label in rows:
        d = median("default", key)
        cells = ", ".join(f"{k} {median(k, key):6.2f} s ({median(k, key) / d:.2f})" for k in SETTINGS)
        print(f"{label:>38}: {cells}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
