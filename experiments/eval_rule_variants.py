"""Rule controllers with changed parameters on a task: which teacher is worth cloning?

    python experiments/eval_rule_variants.py --task aggregation --species sardine --controller boids \\
        '{}' '{"cohesion": 2.0}'

Each JSON object overrides fields of the controller's parameters (GoalRuleParams for "rules",
BoidsParams for "boids"; `cbil train --teacher-params` takes the same objects); each row is an
evaluation as in `cbil evaluate` (10 episodes of 50 fish x 20 s, seed 0).
"""

import argparse
import json

from cbil_taichi.config import TaskConfig, load_species
from cbil_taichi.env.evaluation import controller_policy, evaluate
from cbil_taichi.runtime import init_taichi


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", required=True)
    ap.add_argument("--species", default="tuna")
    ap.add_argument("--controller", default="rules", choices=("rules", "boids"))
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--direction", default="clockwise", choices=("clockwise", "counterclockwise"),
                    help="circling only")
    ap.add_argument("params", nargs="+", help="JSON objects of parameter overrides ('{}': the defaults)")
    args = ap.parse_args()
    init_taichi()
    task, species = TaskConfig(name=args.task, direction=args.direction), load_species(args.species)
    print(f"| {args.controller} parameters | task return | collisions / fish-min |")
    print("|---|---:|---:|")
    for text in args.params:
        r = evaluate(controller_policy(args.controller, json.loads(text)), task, species,
                     episodes=args.episodes, seed=args.seed)
        print(f"| `{text}` | {r['task_return']:.4f} | {r['collisions_per_fish_minute']:.2f} |", flush=True)


if __name__ == "__main__":
    main()
