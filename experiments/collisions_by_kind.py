"""Where and when controllers collide: side walls, surface, bottom or other fish, by time window.

    python experiments/collisions_by_kind.py --task circling [--direction counterclockwise] \\
        [--rules '{}' '{"wall_brake": 3}'] [--priors cbil_taichi/priors/circling.npz]

Runs each controller as `cbil evaluate` does (10 episodes of 50 fish x 20 s, seed 0) and counts
every collision (an agent's episode end) by what it hit, over the episode's seconds 0-1, 1-2, 2-4,
4-10 and 10-20. Rule controllers take GoalRuleParams overrides as JSON, as eval_rule_variants.py.
"""

import argparse
import json

import numpy as np
import torch

from cbil_taichi.config import TaskConfig, load_species
from cbil_taichi.env.evaluation import (COLLISION_KINDS as KINDS, EVAL_FISH, EVAL_SECONDS, collision_kinds,
                                        controller_policy, evaluation_env, obs_version_of, prior_policy)
from cbil_taichi.learn.prior import load_prior
from cbil_taichi.runtime import init_taichi

WINDOWS_S = (0, 1, 2, 4, 10, 20)


def count(policy, task, species, episodes, seed) -> np.ndarray:
    """Collisions [len(WINDOWS_S) - 1, len(KINDS)] over all episodes."""
    env = evaluation_env(task, species, episodes, seed, obs_version=obs_version_of(policy))
    table = np.zeros((len(WINDOWS_S) - 1, len(KINDS)), np.int64)
    respawn, clock = env.school.respawn, {"t": 0.0}

    def counting_respawn(agents, rng, **kw):
        window = min(np.searchsorted(WINDOWS_S, clock["t"], side="right") - 1, len(WINDOWS_S) - 2)
        for kind in collision_kinds(env.school, agents):
            table[window, KINDS.index(kind)] += 1
        return respawn(agents, rng, **kw)

    env.school.respawn = counting_respawn
    obs = env.reset(seed)
    for step in range(int(round(EVAL_SECONDS / env.school.dt))):
        clock["t"] = step * env.school.dt
        obs, *_ = env.step(torch.as_tensor(policy(env, obs), dtype=torch.float32))
    return table


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", required=True)
    ap.add_argument("--species", default="tuna")
    ap.add_argument("--direction", default="clockwise", choices=("clockwise", "counterclockwise"))
    ap.add_argument("--rules", nargs="*", default=["{}"], help="GoalRuleParams overrides, one JSON object each")
    ap.add_argument("--priors", nargs="*", default=[], help="motion priors (.npz)")
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    init_taichi()
    task, species = TaskConfig(name=args.task, direction=args.direction), load_species(args.species)
    runs = [(f"rules {p}", controller_policy("rules", json.loads(p))) for p in args.rules]
    runs += [(path, prior_policy(load_prior(path))) for path in args.priors]
    windows = [f"{a}-{b} s" for a, b in zip(WINDOWS_S[:-1], WINDOWS_S[1:])]
    print(f"{args.task} ({args.direction}), {args.episodes} episodes of {EVAL_FISH} fish: collisions by kind; "
          f"side-wall hits per window {', '.join(windows)}")
    print("| controller | " + " | ".join(KINDS) + " | side wall by window |\n|---|" + "---:|" * len(KINDS) + "---|")
    for name, policy in runs:
        t = count(policy, task, species, args.episodes, args.seed)
        by_kind = " | ".join(str(v) for v in t.sum(axis=0))
        print(f"| {name} | {by_kind} | {' / '.join(str(v) for v in t[:, 0])} |", flush=True)


if __name__ == "__main__":
    main()
