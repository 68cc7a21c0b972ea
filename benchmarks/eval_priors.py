"""The priors table (README, docs/priors.md): every shipped motion prior against the rule controller and Boids on its task.

    python benchmarks/eval_priors.py [--episodes 10] [--seed 0] [--tasks T ...] [--precision bfloat16] [--priors-only]
                                     [--priors P.npz ...]

Each row is `cbil evaluate` (10 episodes of 50 fish x 20 s from seeded random layouts): the
normalised task return (mean +- std over episodes), collisions per fish-minute and mean speed.
Circling is evaluated in both directions with the one circling prior.
"""

import argparse
import json
from pathlib import Path

from cbil_taichi.config import TaskConfig, load_species
from cbil_taichi.env.evaluation import controller_policy, evaluate, prior_policy
from cbil_taichi.learn.prior import load_prior
from cbil_taichi.runtime import init_taichi

PRIORS = Path(__file__).resolve().parents[1] / "cbil_taichi" / "priors"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None, help="also write the rows to this JSON file")
    ap.add_argument("--tasks", nargs="+", default=None, help="only these tasks (default: every prior)")
    ap.add_argument("--precision", default="float32", choices=("float32", "bfloat16"),
                    help="the priors' precision (bfloat16: what large schools run on AMX CPUs)")
    ap.add_argument("--priors-only", action="store_true", help="skip the rule and Boids rows")
    ap.add_argument("--priors", nargs="+", type=Path, default=None, help="these prior files (default: every shipped one)")
    args = ap.parse_args()
    init_taichi()
    rows = []
    print("| task | species | controller | task return | collisions / fish-min | speed m/s |")
    print("|---|---|---|---:|---:|---:|")
    for path in args.priors or sorted(PRIORS.glob("*.npz")):
        if path.stem == "mvae":
            continue
        prior = load_prior(path)
        if args.tasks and prior.metadata["task"] not in args.tasks:
            continue
        species = load_species(prior.metadata["species"])
        directions = ["clockwise", "counterclockwise"] if prior.metadata["task"] == "circling" else ["clockwise"]
        for direction in directions:
            task = TaskConfig(name=prior.metadata["task"], direction=direction)
            label = task.name + (f" ({direction})" if task.name == "circling" else "")
            controllers = [(f"learned prior{'' if args.priors is None else ' ' + str(path)}",
                            prior_policy(prior, args.precision))]
            if not args.priors_only:
                controllers += [("rules", controller_policy("rules")), ("boids", controller_policy("boids"))]
            for name, policy in controllers:
                r = evaluate(policy, task, species, episodes=args.episodes, seed=args.seed)
                r.update(controller=name, label=label, species=species.name)
                rows.append(r)
                print(f"| {label} | {species.name} | {name} | {r['task_return']:.4f} +- {r['task_return_std']:.4f} | "
                      f"{r['collisions_per_fish_minute']:.2f} | {r['mean_speed']:.2f} |", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
