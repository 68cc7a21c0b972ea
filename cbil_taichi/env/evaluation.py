"""`cbil evaluate` in code: a policy on the training-mode School, the paper's task return.

An evaluation runs ``episodes`` environments of ``fish`` agents for ``seconds`` each (side by side,
not staggered) from seeded random layouts (random positions; headings within +-45 degrees of one
random direction per episode, the paper's "random states ... within a limited range") and reports:

* normalised task return: the mean scaled task reward r^H in [0, 1] over agents and steps
  (mean and std over episodes; the paper's Table "normalized task return", CBIL 0.78 to 0.96);
* collisions per fish-minute: collisions with walls, surface or fish (each ends that fish's
  episode and respawns it) per fish and minute of simulated time;
* mean speed, m/s;
* both of the first two per episode (``per_episode``): episode k starts from the same layout for
  every controller evaluated with the same seed, so controllers can be compared pairwise.
"""

import numpy as np
import torch

from ..config import CageConfig, SpeciesConfig, TaskConfig
from ..controllers.registry import rule_controller, rule_params
from ..sim.observe import OBS_LAYOUT_VERSION
from .vec_env import SchoolEnv

EVAL_SECONDS = 20.0
EVAL_FISH = 50


def evaluation_env(task: TaskConfig, species: SpeciesConfig, episodes: int = 10, seed: int = 0,
                   fish: int = EVAL_FISH, seconds: float = EVAL_SECONDS, cage: CageConfig = CageConfig(),
                   obs_version: int = OBS_LAYOUT_VERSION) -> SchoolEnv:
    """The environment :func:`evaluate` runs: one episode per environment, all started together and
    none reset within ``seconds``."""
    return SchoolEnv(species, cage, task, num_envs=episodes, agents_per_env=fish, episode_seconds=seconds + 1.0,
                     seed=seed, stagger=False, obs_version=obs_version)


def evaluate(policy, task: TaskConfig, species: SpeciesConfig, episodes: int = 10, seed: int = 0,
             fish: int = EVAL_FISH, seconds: float = EVAL_SECONDS, cage: CageConfig = CageConfig(),
             bar=None) -> dict:
    """Evaluate ``policy(env, obs) -> actions [M, 3]``; see the module docstring. The environment builds
    the observation layout ``policy.obs_version`` (a prior's own, set by :func:`prior_policy`), else the
    current one. ``bar`` (a progress bar) advances once per simulated step."""
    env = evaluation_env(task, species, episodes, seed, fish, seconds, cage, obs_version_of(policy))
    return {"task": task.name, "episodes": episodes, "fish": fish, "seconds": seconds,
            **evaluate_in(env, policy, seed, seconds, bar=bar)}


def obs_version_of(policy) -> int:
    """The observation layout a policy reads: a prior's own (:func:`prior_policy`), else the current one."""
    return int(getattr(policy, "obs_version", OBS_LAYOUT_VERSION))


def evaluate_in(env, policy, seed: int, seconds: float, bar=None) -> dict:
    """:func:`evaluate` on an environment made by :func:`evaluation_env`, reset here (a caller that
    evaluates several controllers reuses one: a new environment compiles its kernels anew)."""
    if obs_version_of(policy) != env.observer.version:
        raise ValueError(f"the policy reads observation layout v{obs_version_of(policy)}, the environment "
                         f"builds v{env.observer.version}: make the environment with obs_version_of(policy)")
    episodes, fish = env.num_envs, env.agents_per_env
    obs = env.reset(seed)
    steps = int(round(seconds / env.school.dt))
    task_sum = torch.zeros(episodes)
    collisions = torch.zeros(episodes)
    speed_sum = 0.0
    for _ in range(steps):
        actions = policy(env, obs)
        obs, _, terminated, _, info = env.step(torch.as_tensor(actions, dtype=torch.float32))
        task_sum += info["reward_terms"]["task"].view(episodes, fish).mean(dim=1)
        collisions += terminated.view(episodes, fish).float().sum(dim=1)
        speed_sum += float(env.school.speed.to_numpy().mean())
        if bar is not None:
            bar.update(1)
    per_episode = (task_sum / steps).numpy()
    fish_minutes = fish * seconds / 60.0
    return {"task_return": float(per_episode.mean()), "task_return_std": float(per_episode.std()),
            "collisions_per_fish_minute": float(collisions.sum() / (episodes * fish_minutes)),
            "mean_speed": speed_sum / steps,
            "per_episode": {"task_return": [float(x) for x in per_episode],
                            "collisions_per_fish_minute": [float(x) / fish_minutes for x in collisions]}}


def prior_policy(prior, precision: str = "float32"):
    """A policy for :func:`evaluate` from a loaded prior (deterministic; ``precision`` as in Prior.act;
    a residual prior runs its base controller on the environment's task state)."""
    residual = prior.residual_on
    base = None if residual is None else controller_policy(residual["controller"], residual["params"])

    def policy(env, obs):
        return prior.act(obs.numpy(), precision, None if base is None else base(env, obs))
    policy.obs_version = prior.obs_version  # evaluate() builds the layout the prior was trained on
    return policy


def ppo_policy(ppo, base=None):
    """A policy for :func:`evaluate` from a PPO learner (its deterministic mean action); ``base``:
    a residual learner's base controller, a policy in the same form."""
    def policy(env, obs):
        base_actions = None if base is None else torch.as_tensor(base(env, obs), dtype=torch.float32)
        return ppo.act_deterministic(obs, base_actions)
    return policy


def controller_policy(name: str, params: dict | None = None):
    """A rule controller of the registry ('rules': the task's goal-following rules; 'boids', ...) as a
    policy for :func:`evaluate`, bound to the environment's school and task state on first use;
    ``params`` overrides fields of its parameters."""
    rule_params(name, params or {})  # a bad name or field fails here, before any environment
    state = {}

    def policy(env, obs):
        if state.get("env") is not env:  # bound to one environment's school and task state
            state["ctrl"] = rule_controller(name, env.tasks, params or {})
            state["ctrl"].bind(env.school)
            state["env"] = env
        return np.array(state["ctrl"].act(env.school))
    return policy


def evaluate_prior_object(ppo, task: TaskConfig, species: SpeciesConfig, episodes: int = 2, seed: int = 1,
                          base=None, cage: CageConfig = CageConfig(), fish: int = EVAL_FISH,
                          seconds: float = EVAL_SECONDS) -> dict:
    """Evaluate a PPO learner the way `cbil evaluate` evaluates its exported prior (``base``: a
    residual learner's base controller, as from :func:`controller_policy`)."""
    return evaluate(ppo_policy(ppo, base), task, species, episodes=episodes, seed=seed, cage=cage, fish=fish,
                    seconds=seconds)


COLLISION_KINDS = ("side wall", "surface", "bottom", "fish")


def collision_kinds(school, agents) -> list[str]:
    """What each agent of ``agents`` hit, from where it is, for agents whose episode just ended (before they
    respawn): 'side wall' (a ring's inner wall included), 'surface', 'bottom' or, inside every margin, 'fish'."""
    from ..sim.school import WALL_MARGIN_BL

    cage = school.cage  # the geometry: top and bottom where the species' kind puts them
    pos = school.pos.to_numpy()[agents]
    margin = WALL_MARGIN_BL * school.body_length.to_numpy()[agents] + 1e-3
    side = school.cage_config.side_clearance(pos)
    return ["side wall" if s < m else "surface" if t < m else "bottom" if b < m else "fish"
            for s, t, b, m in zip(side, cage.top - pos[:, 1], pos[:, 1] - cage.bottom, margin)]
