"""Training and inference throughput on the same Taichi kernels.

    python benchmarks/bench_train.py [--envs 16] [--fish 50] [--updates 3] [--threads N]

1. training: agent-steps/s of whole PPO iterations (simulation, observations, rewards, policy
   sampling and PPO updates together), next to the environment alone with random actions in the
   same run (the ratio says how much of the time learning takes), and the same for a residual
   policy (the rule controller's kernel runs every step for its base actions);
2. inference: steps/s of a 10,000-agent animation-mode school driven by a policy (observation
   kernel, 4 x 128 policy forward pass, dynamics with collision resolution), plain and residual
   on the rule controller, next to the same school driven by the Boids rule controller.
"""

import argparse
import time

import torch

from cbil_taichi.config import CageConfig, SimConfig, TaskConfig, load_species
from cbil_taichi.runtime import init_taichi


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, default=16)
    ap.add_argument("--fish", type=int, default=50)
    ap.add_argument("--updates", type=int, default=3)
    ap.add_argument("--agents", type=int, default=10_000, help="inference school size")
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args()
    init_taichi(threads=args.threads)
    if args.threads:
        torch.set_num_threads(args.threads)
    import taichi as ti

    from cbil_taichi.controllers.boids import BoidsController
    from cbil_taichi.controllers.learned import LearnedController
    from cbil_taichi.learn.precision import fast_bf16
    from cbil_taichi.learn.ppo import PPO, PPOConfig, rollout
    from cbil_taichi.learn.prior import export_prior, load_prior
    from cbil_taichi.learn.trainer import TRAIN_PPO
    from cbil_taichi.learn.vec_env import SchoolEnv
    from cbil_taichi.sim.observe import OBS_LAYOUT, OBS_LAYOUT_VERSION
    from cbil_taichi.sim.school import School

    tuna = load_species("tuna")
    env = SchoolEnv(tuna, CageConfig(), TaskConfig(name="circling", direction="both"), num_envs=args.envs,
                    agents_per_env=args.fish)
    obs = env.reset(0)
    actions = torch.zeros(env.num_agents, 3)
    for _ in range(5):
        env.step(actions)
    t0, n = time.perf_counter(), 200
    for _ in range(n):
        env.step(actions.uniform_(-1, 1))
    env_rate = n * env.num_agents / (time.perf_counter() - t0)

    from cbil_taichi.evaluation import controller_policy

    def training_rate(ppo, obs, base=None):
        """Agent-steps/s of whole PPO iterations after one warm-up iteration; returns (rate, obs)."""
        obs = rollout(env, ppo, obs, base=base)
        ppo.update()
        t0 = time.perf_counter()
        for _ in range(args.updates):
            obs = rollout(env, ppo, obs, base=base).clone()
            ppo.update()
        return args.updates * ppo.cfg.num_steps * env.num_agents / (time.perf_counter() - t0), obs

    ppo = PPO.for_env(env, PPOConfig(**TRAIN_PPO))
    train_rate, obs = training_rate(ppo, obs)
    residual_ppo = PPO.for_env(env, PPOConfig(**{**TRAIN_PPO, "residual": True}))
    residual_rate, obs = training_rate(residual_ppo, obs, controller_policy("rules"))
    print(f"training: {args.envs} envs x {args.fish} fish, PPO {ppo.cfg.update_epochs} epochs x "
          f"{ppo.cfg.num_minibatches} minibatches per {ppo.cfg.num_steps * env.num_agents:,} transitions")
    print(f"  environment alone  {env_rate:10,.0f} agent-steps/s")
    print(f"  whole training     {train_rate:10,.0f} agent-steps/s   ({train_rate / env_rate:.2f} of the env rate)")
    print(f"  residual training  {residual_rate:10,.0f} agent-steps/s   ({residual_rate / env_rate:.2f} of the env rate)")

    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        path = export_prior(Path(tmp) / "p.npz", ppo, None, {"task": "circling", "species": "tuna",
                                                             "obs_layout": OBS_LAYOUT,
                                                             "obs_layout_version": OBS_LAYOUT_VERSION})
        prior = load_prior(path)
        residual = load_prior(export_prior(Path(tmp) / "r.npz", ppo, None, {
            "task": "circling", "species": "tuna", "obs_layout": OBS_LAYOUT, "obs_layout_version": OBS_LAYOUT_VERSION,
            "residual_on": {"controller": "rules", "params": {}}}))
    side = 12 * (args.agents / 100) ** (1 / 3)
    cage = CageConfig(width=side, depth=9 * side / 12)
    rates = {}
    for name in ("policy", "policy_fp32", "residual", "boids"):
        school = School(tuna, cage, SimConfig(num_agents=args.agents))
        school.reset(0)
        if name == "boids":
            ctrl = BoidsController()
        else:  # the controller's default precision ("auto") and exact float32
            ctrl = LearnedController(residual if name == "residual" else prior, TaskConfig(name="circling"),
                                     precision="float32" if name == "policy_fp32" else "auto")
        ctrl.bind(school)
        for _ in range(3):
            school.step(ctrl.act(school))
        ti.sync()
        t0, n = time.perf_counter(), 30
        for _ in range(n):
            school.step(ctrl.act(school))
        ti.sync()
        rates[name] = n / (time.perf_counter() - t0)
    print(f"inference: {args.agents:,} agents, animation mode (collisions resolved)")
    print(f"  learned policy     {rates['policy']:10.1f} steps/s   (precision auto: "
          f"{'bfloat16' if fast_bf16() else 'float32'} on this CPU)")
    print(f"  policy, float32    {rates['policy_fp32']:10.1f} steps/s")
    print(f"  residual on rules  {rates['residual']:10.1f} steps/s   (precision auto)")
    print(f"  Boids rules        {rates['boids']:10.1f} steps/s   (policy / rules = {rates['policy'] / rates['boids']:.2f})")


if __name__ == "__main__":
    main()
