"""What a decision period costs a prior trained without one: `cbil evaluate` with held outputs.

    python experiments/decision_period.py [--prior cbil_taichi/priors/circling.npz] [--periods 1 2 3 4]
        [--episodes 10] [--seed 0]

Each row is the evaluation `cbil evaluate` runs (10 episodes of 50 fish x 20 s from seeded random
layouts; both directions for circling), with the prior asked for 1/k of the fish each step in turn
and the others keeping their last output, as ``LearnedController(decision_period=k)`` does in a
shot (a residual prior's held output is still added to its base rule's action of every step).
k = 1 is the prior's own row (as in the README). The same seed gives every k the same layouts.
"""

import argparse
from pathlib import Path

import numpy as np
import torch

from cbil_taichi.config import TaskConfig, load_species
from cbil_taichi.controllers.learned import decision_blocks, decision_rows
from cbil_taichi.env.evaluation import controller_policy, evaluate
from cbil_taichi.learn.prior import load_prior
from cbil_taichi.runtime import init_taichi

DEFAULT_PRIOR = Path(__file__).resolve().parents[1] / "cbil_taichi" / "priors" / "circling.npz"


def held_policy(prior, period: int, precision: str = "float32"):
    """A policy for ``evaluate``: the prior's output refreshed for one block of 1/period of the
    agents per call, in turn (all of them on the first call), clip(base + output) as in Prior.act."""
    residual = prior.residual_on
    base = None if residual is None else controller_policy(residual["controller"], residual["params"])
    state = {"calls": 0, "held": None, "blocks": None}

    def policy(env, obs):
        o = obs.numpy()
        if state["held"] is None:
            state["held"] = prior.output(o, precision)
            state["blocks"] = decision_blocks(len(o), period)
        else:  # the blocks LearnedController(decision_period=period) decides for, in the same order
            s, e = decision_rows(state["blocks"], state["calls"])
            prior.output(o[s:e], precision, out=state["held"][s:e])
        state["calls"] += 1
        held = state["held"]
        return np.clip(held if base is None else base(env, obs) + held, -1.0, 1.0)
    policy.obs_version = prior.obs_version
    return policy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--prior", default=str(DEFAULT_PRIOR))
    ap.add_argument("--periods", type=int, nargs="+", default=[1, 2, 3, 4])
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    init_taichi()
    torch.manual_seed(0)
    prior = load_prior(args.prior)
    species = load_species(prior.metadata["species"])
    task_name = prior.metadata["task"]
    directions = ["clockwise", "counterclockwise"] if task_name == "circling" else ["clockwise"]
    print(f"prior {Path(args.prior).name} ({task_name}, {species.name}); {args.episodes} episodes of 50 fish x 20 s")
    print(f"{'period':>6} {'direction':>17} {'task return':>17} {'collisions/fish-min':>20} {'speed':>6}")
    for period in args.periods:
        for direction in directions:
            task = TaskConfig(name=task_name, direction=direction)
            r = evaluate(held_policy(prior, period), task, species, episodes=args.episodes, seed=args.seed)
            print(f"{period:>6} {direction:>17} {r['task_return']:>8.4f} +- {r['task_return_std']:.4f} "
                  f"{r['collisions_per_fish_minute']:>20.2f} {r['mean_speed']:>6.2f}", flush=True)


if __name__ == "__main__":
    main()
