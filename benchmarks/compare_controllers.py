"""A motion prior against rule controllers on the same layouts: paired differences with their error.

    python benchmarks/compare_controllers.py --prior cbil_taichi/priors/circling.npz --seeds 0 1 2 \\
        --rules '{}' '{"wall_brake": 5, "wall_turn": 1.5}'

Every controller runs `cbil evaluate`'s episodes (10 of 50 fish x 20 s per seed) for each seed and,
on circling, each direction. Episode k of a seed starts from the same layout for every controller,
so the difference prior - controller is taken episode by episode; the table gives its mean over
all episodes and the standard error of that mean (std / sqrt(n)): a difference within about two
standard errors of 0 is a tie at this many episodes. The first rule object is the comparison
baseline (`{}`: the default rule controller).

For a residual prior it also prints the size of the learned correction (prior action - base
action, per action component, over every fish and step of the first seed's episodes) beside the
size of the base actions.
"""

import argparse
import json

import numpy as np

from cbil_taichi.config import TaskConfig, load_species
from cbil_taichi.env.evaluation import controller_policy, evaluate, prior_policy
from cbil_taichi.learn.prior import load_prior
from cbil_taichi.runtime import init_taichi


def per_episode(policy_factory, task, species, seeds, episodes):
    """Task returns and collisions per fish-minute of every episode over ``seeds``."""
    ret, col = [], []
    for seed in seeds:
        r = evaluate(policy_factory(), task, species, episodes=episodes, seed=seed)["per_episode"]
        ret += r["task_return"]
        col += r["collisions_per_fish_minute"]
    return np.array(ret), np.array(col)


def correction_size(prior, task, species, seed, episodes):
    """Mean |prior - base| and mean |base| per action component, and the share of components the
    correction moves by more than 0.05, over one seed's evaluation."""
    residual = prior.residual_on
    base = controller_policy(residual["controller"], residual["params"])
    sums = {"correction": 0.0, "base": 0.0, "moved": 0.0, "n": 0}

    def policy(env, obs):
        b = base(env, obs)
        a = prior.act(obs.numpy(), "float32", b)
        diff = np.abs(a - np.clip(b, -1.0, 1.0))
        sums["correction"] += float(diff.sum())
        sums["base"] += float(np.abs(b).sum())
        sums["moved"] += float((diff > 0.05).sum())
        sums["n"] += diff.size
        return a
    policy.obs_version = prior.obs_version
    evaluate(policy, task, species, episodes=episodes, seed=seed)
    n = sums["n"]
    return sums["correction"] / n, sums["base"] / n, sums["moved"] / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--prior", required=True)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--rules", nargs="+", default=["{}"], help="JSON objects of rule-controller overrides")
    args = ap.parse_args()
    init_taichi()
    prior = load_prior(args.prior)
    species = load_species(prior.metadata["species"])
    name = prior.metadata["task"]
    directions = ["clockwise", "counterclockwise"] if name == "circling" else ["clockwise"]
    print(f"{args.prior} on {name}: seeds {args.seeds}, {args.episodes} episodes each")
    print("| direction | controller | task return | collisions / fish-min | prior - it: return | "
          "prior - it: collisions |")
    print("|---|---|---:|---:|---:|---:|")
    for direction in directions:
        task = TaskConfig(name=name, direction=direction)
        p_ret, p_col = per_episode(lambda: prior_policy(prior), task, species, args.seeds, args.episodes)
        print(f"| {direction} | prior | {p_ret.mean():.4f} | {p_col.mean():.3f} | | |", flush=True)
        if prior.residual_on is not None:
            corr, size, moved = correction_size(prior, task, species, args.seeds[0], args.episodes)
            print(f"|   | (residual: mean correction {corr:.4f} beside mean base action {size:.4f}; "
                  f"{100 * moved:.1f} % of components moved by > 0.05) | | | | |", flush=True)
        for params in args.rules:
            overrides = json.loads(params)
            r_ret, r_col = per_episode(lambda: controller_policy("rules", overrides), task, species,
                                       args.seeds, args.episodes)
            d_ret, d_col = p_ret - r_ret, p_col - r_col
            n = len(d_ret)
            print(f"| {direction} | rules `{params}` | {r_ret.mean():.4f} | {r_col.mean():.3f} | "
                  f"{d_ret.mean():+.4f} +- {d_ret.std(ddof=1) / np.sqrt(n):.4f} | "
                  f"{d_col.mean():+.3f} +- {d_col.std(ddof=1) / np.sqrt(n):.3f} |", flush=True)


if __name__ == "__main__":
    main()
