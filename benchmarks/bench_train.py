"""Training and inference throughput on the same Taichi kernels.

    python benchmarks/bench_train.py [--envs 16] [--fish 50] [--updates 3] [--threads N]
        [--style-envs 64] [--agents 10000] [--rounds 7] [--round-steps 10] [--inference-only]
        [--imitation-scene zebrafish_tank|zebrafish_ring] [--style-input latents|latents+motion]

1. training: agent-steps/s of whole PPO iterations (simulation, observations, rewards, policy
   sampling and PPO updates together), next to the environment alone with random actions in the
   same run (the ratio says how much of the time learning takes), and the same for a residual
   policy (the rule controller's kernel runs every step for its base actions);
2. imitation: agent-steps/s of whole CBIL iterations in the zebrafish_tank scene (8 fish per
   environment, as the recording; --imitation-scene zebrafish_ring: 6 fish in the ring corridor, trained
   from ring trial 1, whose latents come from the cache after the first run): every step renders every
   environment, every 10 steps the frozen MVAE encodes the finished clips (and with --style-input
   latents+motion the clips' motion features are computed) and D scores them, D trains once per iteration;
   next to task-only iterations ('--method task') of the same environments in the same run;
3. inference: steps/s of a 10,000-agent animation-mode school driven by a policy (observation
   kernel, 4 x 128 policy forward pass, dynamics with collision resolution): the policy trained
   in part 1, plain and residual on the rule controller, and the shipped circling prior (exact
   float32, precision auto, and decision periods 2, 3, 5 and 8: the prior asked for 1/k of the fish
   each step, the others keeping their last output), each as a ratio to the same school driven
   by the Boids rule controller, in interleaved rounds (medians of steps/s, and of the process's
   CPU time per step, which other programs on the machine disturb less); the CPU's name and flags
   first.

    python benchmarks/bench_train.py --inference-only     # part 3 alone (an untrained policy)
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from reference_data import data_root  # noqa: E402
from machine import cpu_description  # noqa: E402

from cbil_taichi.config import CageConfig, SimConfig, TaskConfig, load_species
from cbil_taichi.runtime import init_taichi


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, default=16)
    ap.add_argument("--fish", type=int, default=50)
    ap.add_argument("--updates", type=int, default=3)
    ap.add_argument("--agents", type=int, default=10_000, help="inference school size")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--style-envs", type=int, default=64, help="environments of the imitation measurement")
    ap.add_argument("--rounds", type=int, default=7, help="interleaved rounds of the inference measurement")
    ap.add_argument("--round-steps", type=int, default=10, help="steps per controller and round")
    ap.add_argument("--inference-only", action="store_true", help="skip the training and imitation parts")
    ap.add_argument("--imitation-scene", default="zebrafish_tank", choices=("zebrafish_tank", "zebrafish_ring"))
    ap.add_argument("--style-input", default="latents", choices=("latents", "latents+motion"))
    args = ap.parse_args()
    init_taichi(threads=args.threads)
    if args.threads:
        torch.set_num_threads(args.threads)
    import taichi as ti

    from cbil_taichi.precision import fast_bf16
    from cbil_taichi.learn.ppo import PPO, PPOConfig
    from cbil_taichi.learn.prior import export_prior, load_prior
    from cbil_taichi.learn.trainer import TRAIN_PPO
    from cbil_taichi.env.vec_env import SchoolEnv
    from cbil_taichi.sim.observe import OBS_LAYOUT, OBS_LAYOUT_VERSION

    tuna = load_species("tuna")
    env = SchoolEnv(tuna, CageConfig(), TaskConfig(name="circling", direction="both"), num_envs=args.envs,
                    agents_per_env=args.fish)
    ppo = PPO.for_env(env, PPOConfig(**TRAIN_PPO))
    if not args.inference_only:
        training_and_imitation(args, env, ppo)

    with tempfile.TemporaryDirectory() as tmp:
        path = export_prior(Path(tmp) / "p.npz", ppo, None, {"task": "circling", "species": "tuna",
                                                             "obs_layout": OBS_LAYOUT,
                                                             "obs_layout_version": OBS_LAYOUT_VERSION})
        prior = load_prior(path)
        residual = load_prior(export_prior(Path(tmp) / "r.npz", ppo, None, {
            "task": "circling", "species": "tuna", "obs_layout": OBS_LAYOUT, "obs_layout_version": OBS_LAYOUT_VERSION,
            "residual_on": {"controller": "rules", "params": {}}}))
    print(cpu_description())
    print(f"torch {torch.__version__} ({torch.get_num_threads()} threads), taichi {ti.cfg.cpu_max_num_threads} threads")
    rates, cpu = inference_rates(args, prior, residual)
    print(f"inference: {args.agents:,} agents, animation mode (collisions resolved); median steps/s of "
          f"{args.rounds} interleaved rounds of {args.round_steps} steps, and the process's CPU time per step "
          "(all its threads; what the step costs whatever else runs), each as a ratio to the Boids rule step")
    print(f"  {'':<44} {'steps/s':>8} {'of Boids':>9} {'CPU ms':>8} {'of Boids':>9}")
    boids = rates["boids"]
    for name, label in INFERENCE_ROWS:
        print(f"  {label:<44} {rates[name]:8.1f} {rates[name] / boids:9.2f} {cpu[name] * 1e3:8.1f} "
              f"{cpu['boids'] / cpu[name]:9.2f}")
    print(f"  (precision auto here: {prior.mode('auto', args.agents)}; fast bfloat16 on this CPU: {fast_bf16()})")


def training_and_imitation(args, env, ppo) -> None:
    """Parts 1 and 2 of the module doc (prints them); trains ``ppo`` a few iterations."""
    from cbil_taichi.env.evaluation import controller_policy
    from cbil_taichi.learn.ppo import PPO, PPOConfig, rollout
    from cbil_taichi.learn.trainer import TRAIN_PPO

    obs = env.reset(0)
    actions = torch.zeros(env.num_agents, 3)
    for _ in range(5):
        env.step(actions)
    t0, n = time.perf_counter(), 200
    for _ in range(n):
        env.step(actions.uniform_(-1, 1))
    env_rate = n * env.num_agents / (time.perf_counter() - t0)

    def training_rate(ppo, obs, base=None):
        """Agent-steps/s of whole PPO iterations after one warm-up iteration; returns (rate, obs)."""
        obs = rollout(env, ppo, obs, base=base)
        ppo.update()
        t0 = time.perf_counter()
        for _ in range(args.updates):
            obs = rollout(env, ppo, obs, base=base).clone()
            ppo.update()
        return args.updates * ppo.cfg.num_steps * env.num_agents / (time.perf_counter() - t0), obs

    train_rate, obs = training_rate(ppo, obs)
    residual_ppo = PPO.for_env(env, PPOConfig(**{**TRAIN_PPO, "residual": True}))
    residual_rate, obs = training_rate(residual_ppo, obs, controller_policy("rules"))
    print(f"training: {args.envs} envs x {args.fish} fish, PPO {ppo.cfg.update_epochs} epochs x "
          f"{ppo.cfg.num_minibatches} minibatches per {ppo.cfg.num_steps * env.num_agents:,} transitions")
    print(f"  environment alone  {env_rate:10,.0f} agent-steps/s")
    print(f"  whole training     {train_rate:10,.0f} agent-steps/s   ({train_rate / env_rate:.2f} of the env rate)")
    print(f"  residual training  {residual_rate:10,.0f} agent-steps/s   ({residual_rate / env_rate:.2f} of the env rate)")

    style_rate, plain_rate, agents = imitation_rates(args)
    print(f"imitation: {args.imitation_scene} scene, style input {args.style_input}, {args.style_envs} envs x "
          f"{agents // args.style_envs} fish = {agents} agents")
    print(f"  task only          {plain_rate:10,.0f} agent-steps/s")
    print(f"  cbil (style)       {style_rate:10,.0f} agent-steps/s   ({style_rate / plain_rate:.2f} of task only; "
          "render + encode + D)")


INFERENCE_ROWS = [
    ("boids", "Boids rules"),
    ("policy", "trained policy, precision auto"),
    ("policy_fp32", "trained policy, float32"),
    ("residual", "residual on rules, precision auto"),
    ("shipped_fp32", "shipped circling prior, float32"),
    ("shipped", "shipped circling prior, precision auto"),
    ("shipped_k2", "shipped prior, auto, decision period 2"),
    ("shipped_k3", "shipped prior, auto, decision period 3"),
    ("shipped_k5", "shipped prior, auto, decision period 5"),
    ("shipped_k8", "shipped prior, auto, decision period 8"),
]


def inference_rates(args, prior, residual) -> dict:
    """Steps/s of a 10,000-agent animation school under each controller of INFERENCE_ROWS: every
    controller drives its own school; the rounds alternate between them (the machine is shared)
    and each rate is the median over rounds."""
    import numpy as np
    import taichi as ti

    from cbil_taichi.controllers.boids import BoidsController
    from cbil_taichi.controllers.learned import LearnedController
    from cbil_taichi.learn.prior import load_prior
    from cbil_taichi.sim.school import School

    tuna = load_species("tuna")
    shipped = load_prior(Path(__file__).resolve().parents[1] / "cbil_taichi" / "priors" / "circling.npz")
    side = 12 * (args.agents / 100) ** (1 / 3)
    cage = CageConfig(width=side, depth=9 * side / 12)
    circling = TaskConfig(name="circling")
    make = {
        "boids": lambda: BoidsController(),
        "policy": lambda: LearnedController(prior, circling),
        "policy_fp32": lambda: LearnedController(prior, circling, precision="float32"),
        "residual": lambda: LearnedController(residual, circling),
        "shipped_fp32": lambda: LearnedController(shipped, circling, precision="float32"),
        "shipped": lambda: LearnedController(shipped, circling),
        "shipped_k2": lambda: LearnedController(shipped, circling, decision_period=2),
        "shipped_k3": lambda: LearnedController(shipped, circling, decision_period=3),
        "shipped_k5": lambda: LearnedController(shipped, circling, decision_period=5),
        "shipped_k8": lambda: LearnedController(shipped, circling, decision_period=8),
    }
    runs = {}
    for name, build in make.items():
        school = School(tuna, cage, SimConfig(num_agents=args.agents))
        school.reset(0)
        ctrl = build()
        ctrl.bind(school)
        for _ in range(3):
            school.step(ctrl.act(school))
        runs[name] = (school, ctrl)
    ti.sync()
    samples = {name: [] for name in runs}
    cpu = {name: [] for name in runs}
    for _ in range(args.rounds):
        for name, (school, ctrl) in runs.items():
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(args.round_steps):
                school.step(ctrl.act(school))
            ti.sync()
            samples[name].append(args.round_steps / (time.perf_counter() - t0))
            cpu[name].append((time.process_time() - c0) / args.round_steps)
    return ({name: float(np.median(v)) for name, v in samples.items()},
            {name: float(np.median(v)) for name, v in cpu.items()})


def imitation_rates(args):
    """(cbil, task-only) agent-steps/s of whole PPO iterations in the imitation scene."""
    import tempfile
    from pathlib import Path

    import numpy as np

    from cbil_taichi.config import TaskConfig
    from cbil_taichi.learn.imitation import build_imitation
    from cbil_taichi.learn.ppo import PPO, PPOConfig, rollout
    from cbil_taichi.learn.trainer import TRAIN_PPO
    from cbil_taichi.env.vec_env import SchoolEnv
    from cbil_taichi.video.scene import load_scene

    scene = load_scene(args.imitation_scene)
    real = data_root() / "idtrackerai_zebrafish8" / "test_trajectories_idtrackerai.npy"
    if scene.name == "zebrafish_ring":
        real = data_root() / "epfl_zebrafish_ring6" / "trial_1_trajectories_nogaps.txt"
        if not real.is_file():
            sys.exit(f"the ring measurement needs {real} (set CBIL_DATA)")
    with tempfile.TemporaryDirectory() as tmp:
        ref = real
        if not real.is_file():  # synthetic fish milling in the tank, in the recording's pixels
            t = np.arange(300)[:, None] / 30.0
            ph = 2 * np.pi * np.arange(8)[None, :] / 8
            pos = np.stack([490 + 300 * np.cos(t + ph), 470 + 300 * np.sin(t + ph)], axis=-1)
            ref = Path(tmp) / "tracks.npy"
            np.save(ref, {"trajectories": pos, "frames_per_second": 30.0, "body_length": 58.0}, allow_pickle=True)
        imitation = build_imitation("cbil", [str(ref)], scene, args.style_envs, scene.fish,
                                    style_input=args.style_input)
    rates = []
    for style in (imitation.style, None):
        env = SchoolEnv(scene.species_config, scene.cage, TaskConfig(name="none"), num_envs=args.style_envs,
                        agents_per_env=scene.fish, style_reward=style)
        ppo = PPO.for_env(env, PPOConfig(**TRAIN_PPO))
        obs = env.reset(0)
        obs = rollout(env, ppo, obs)
        if style is not None:
            style.update()
        ppo.update()
        t0 = time.perf_counter()
        for _ in range(args.updates):
            obs = rollout(env, ppo, obs).clone()
            if style is not None:
                style.update()
            ppo.update()
        rates.append(args.updates * ppo.cfg.num_steps * env.num_agents / (time.perf_counter() - t0))
    return rates[0], rates[1], args.style_envs * scene.fish


if __name__ == "__main__":
    main()
