"""Task return in tenths of an episode: where in the 20 s does a controller lose its return?

    python experiments/task_return_over_time.py --task alignment

Runs the rule controller, Boids and the shipped prior of the task as `cbil evaluate` does (10
episodes of 50 fish x 20 s, seed 0) and prints the mean scaled task reward over each 2 s tenth,
then over the whole episode (the evaluation's task return).
"""

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from cbil_taichi.config import TaskConfig, load_species
from cbil_taichi.env.evaluation import EVAL_SECONDS, controller_policy, evaluation_env, obs_version_of, prior_policy
from cbil_taichi.learn.prior import load_prior
from cbil_taichi.runtime import init_taichi
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))  # its helpers
from eval_priors import PRIORS  # noqa: E402


def curve(policy, task, species, episodes, seed, tenths=10):
    env = evaluation_env(task, species, episodes, seed, obs_version=obs_version_of(policy))
    obs = env.reset(seed)
    steps = int(round(EVAL_SECONDS / env.school.dt))
    rewards = []
    for _ in range(steps):
        obs, _, _, _, info = env.step(torch.as_tensor(policy(env, obs), dtype=torch.float32))
        rewards.append(float(info["reward_terms"]["task"].mean()))
    r = np.array(rewards)
    return [float(part.mean()) for part in np.array_split(r, tenths)], float(r.mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", required=True)
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    init_taichi()
    prior = load_prior(PRIORS / f"{args.task}.npz")
    species = load_species(prior.metadata["species"])
    task = TaskConfig(name=args.task)
    print(f"{args.task}, {species.name}: mean task reward over each 2 s of the 20 s episodes")
    for name, policy in (("rules", controller_policy("rules")), ("boids", controller_policy("boids")),
                         ("prior", prior_policy(prior))):
        parts, mean = curve(policy, task, species, args.episodes, args.seed)
        print(f"{name:>6}: " + " ".join(f"{p:.3f}" for p in parts) + f"   whole episode {mean:.4f}", flush=True)


if __name__ == "__main__":
    main()
