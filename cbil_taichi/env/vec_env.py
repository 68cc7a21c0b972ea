"""SchoolEnv: a vector environment over one training-mode School of E environments x N agents.

Every agent is an RL agent driven by the same policy (the paper's "multi-instance single policy").
Shapes, with M = E * N::

    reset(seed)        -> obs float32 [M, obs_dim]
    step(actions)      -> obs [M, obs_dim], rewards [M], terminated bool [M], truncated bool [M], info
        actions        float32 [M, 3] in [-1, 1]: change of speed, yaw, pitch
        info["final_obs"]     [M, obs_dim] the observation each agent saw when its episode ended
        info["reward_terms"]  name -> [M]: total, task, bio, the five bio terms, collisions (0/1),
                              style (with a style reward)

The returned tensors are the environment's own buffers, filled in place by Taichi kernels (zero
copy) and overwritten by the next step: copy what you keep. Episodes: a collision with a wall, the
surface or another fish terminates that agent's episode (the paper); it respawns at a free place
and its next observation starts a new episode. An environment starts from random positions and
headings "within a limited range" (the paper's training set-up): one random direction per
environment, each agent within +-``heading_spread_deg`` of it. Every environment is laid out
afresh after
``episode_seconds`` (its agents are truncated and bootstrapped); environments start staggered so
that resets spread over time.

Reward (paper, eq. total): r = (W_S r^S + W_B r^B + W_H r^H) / (W_S + W_B + W_H) with
(0.4, 0.1, 0.5), which sum to 1. Without a style reward W_S = 0 (r = (0.1 r^B + 0.5 r^H) / 0.6);
the task 'none' (free swimming) has W_H = 0. A style reward plugs in through ``style_reward`` (a
callable ``style_reward(env) -> [M]`` in [0, 1], called once per step after the simulation step and
before resets; learn/style.py) and brings W_S back; an object with a ``reset()`` method is told when
every environment is laid out afresh. ``bio_weight`` replaces W_B = 0.1 for training experiments
(`cbil train --bio-weight`); a collision still ends the agent's episode whatever the weight.

``obstacles`` (a sim/obstacles.ObstacleField, e.g. env/rocks.py's random rocks) are shared by every
environment: touching one is a collision, as touching a wall is, and observation version 2 and the bio
reward's wall term see the nearest of every wall and obstacle.
"""

import numpy as np
import taichi as ti
import torch

from ..config import CageConfig, SimConfig, SpeciesConfig, TaskConfig
from ..sim.bio import BIO_TERMS, NUM_BIO_TERMS, BioReward, BioRewardConfig
from ..sim.observe import OBS_LAYOUT_VERSION, Observer
from ..sim.school import School
from ..sim.tasks import TaskState

W_STYLE, W_BIO, W_TASK = 0.4, 0.1, 0.5
HEADING_SPREAD_DEG = 45.0
"""Initial headings lie within +-45 degrees of a per-environment direction (the paper's "limited
range", which it does not quantify)."""


@ti.data_oriented
class SchoolEnv:
    """Training environment; see the module docstring for shapes and episode rules."""

    act_dim = 3

    def __init__(self, species: SpeciesConfig, cage: CageConfig, task: TaskConfig, num_envs: int = 16,
                 agents_per_env: int = 50, episode_seconds: float = 20.0, seed: int = 0,
                 bio: BioRewardConfig = BioRewardConfig(), style_reward=None, stagger: bool = True,
                 heading_spread_deg: float = HEADING_SPREAD_DEG, bio_weight: float = W_BIO,
                 style_weight: float = W_STYLE, obs_version: int = OBS_LAYOUT_VERSION, obstacles=None):
        if not bio_weight >= 0.0:
            raise ValueError(f"bio_weight must be >= 0, got {bio_weight}")
        if not style_weight >= 0.0:
            raise ValueError(f"style_weight must be >= 0, got {style_weight}")
        self.bio_weight = float(bio_weight)
        self.task_weight = 0.0 if task.name == "none" else W_TASK
        self.style_weight = float(style_weight) if style_reward is not None else 0.0
        if self.bio_weight + self.task_weight + self.style_weight <= 0.0:
            raise ValueError("every reward weight is 0: give the task, the bio or the style reward a weight")
        sim = SimConfig(num_agents=agents_per_env, num_envs=num_envs, mode="training", seed=seed)
        self.school = School(species, cage, sim, neighbour_radius=max(species.neighbour_radius, task.radius),
                             obstacles=obstacles)
        self.task = task
        self.tasks = TaskState(self.school, task)
        self.observer = Observer(self.school, self.tasks, obs_version)
        self.bio = BioReward(self.school, bio)
        self.num_envs, self.agents_per_env = num_envs, agents_per_env
        self.num_agents = self.school.num_agents
        self.obs_dim = self.observer.size
        self.episode_steps = max(1, int(round(episode_seconds / self.school.dt)))
        self.style_reward = style_reward
        self.stagger = stagger
        self.heading_spread_deg = float(heading_spread_deg)
        m = self.num_agents
        self.obs = torch.zeros(m, self.obs_dim)
        self.rewards = torch.zeros(m)
        self.task_reward = torch.zeros(m)
        self.bio_terms = torch.zeros(m, NUM_BIO_TERMS)
        self.collided = torch.zeros(m, dtype=torch.int32)
        self.style = torch.zeros(m)
        self.env_steps = np.zeros(num_envs, np.int64)
        self.rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None) -> torch.Tensor:
        """Lay out every environment and draw its task state; returns the first observations."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.school.reset(int(self.rng.integers(2**31)), heading="spread", spread_deg=self.heading_spread_deg)
        if hasattr(self.style_reward, "reset"):
            self.style_reward.reset()
        self.tasks.reset(self.rng)
        # stagger the time limits so environments do not all reset on the same step
        self.env_steps = (np.arange(self.num_envs) * self.episode_steps) // self.num_envs if self.stagger \
            else np.zeros(self.num_envs, np.int64)
        self._evaluate(self.obs, self.rewards, self.task_reward, self.bio_terms, self.collided)
        return self.obs

    def step(self, actions: torch.Tensor):
        """Advance every agent one dt; see the module docstring."""
        self.school.step(actions.detach().contiguous())
        self._evaluate(self.obs, self.rewards, self.task_reward, self.bio_terms, self.collided)
        if self.style_reward is not None:
            self.style = torch.as_tensor(self.style_reward(self), dtype=torch.float32)
            plain = self.bio_weight + self.task_weight
            self.rewards.mul_(plain).add_(self.style_weight * self.style).div_(plain + self.style_weight)
        terminated = self.collided.bool()
        self.env_steps += 1
        ended = self.env_steps >= self.episode_steps
        truncated = torch.from_numpy(np.repeat(ended, self.agents_per_env)) & ~terminated
        final_obs = self.obs
        done_envs = np.nonzero(ended)[0]
        dead = np.nonzero(terminated.numpy())[0]
        if len(done_envs) or len(dead):
            final_obs = self.obs.clone()
            dead = dead[~np.isin(dead // self.agents_per_env, done_envs)]
            self.school.respawn(dead, self.rng)
            if len(done_envs):
                self.school.reset_envs(done_envs, self.rng, heading="spread", spread_deg=self.heading_spread_deg)
                self.tasks.reset(self.rng, done_envs)
                self.env_steps[done_envs] = 0
            else:
                self.school.refresh_neighbours()
            self._observe_only(self.obs)
        info = {"final_obs": final_obs, "reward_terms": self.reward_terms()}
        return self.obs, self.rewards, terminated, truncated, info

    def reward_terms(self) -> dict[str, torch.Tensor]:
        """The reward and its parts for the last step, name -> [M]."""
        terms = {"total": self.rewards, "task": self.task_reward,
                 "bio": self.bio_terms.mean(dim=1), "collisions": self.collided.float()}
        for k, name in enumerate(BIO_TERMS):
            terms[f"bio/{name}"] = self.bio_terms[:, k]
        if self.style_reward is not None:
            terms["style"] = self.style
        return terms

    @ti.kernel
    def _evaluate(self, obs: ti.types.ndarray(), rewards: ti.types.ndarray(), task_r: ti.types.ndarray(),
                  bio: ti.types.ndarray(), collided: ti.types.ndarray()):
        """Observations, task and bio rewards and collision flags of every agent: one launch."""
        if ti.static(self.task.name == "feeding"):
            self.tasks.feed()
        for i in self.school.pos:
            self.observer.write(i, obs)
            r_task = self.tasks.task_reward(i)
            terms = self.bio.terms(i)
            r_bio = 0.0
            for k in ti.static(range(NUM_BIO_TERMS)):
                bio[i, k] = terms[k]
                r_bio += terms[k]
            r_bio /= NUM_BIO_TERMS
            task_r[i] = r_task
            rewards[i] = (self.bio_weight * r_bio + self.task_weight * r_task) / ti.max(
                self.bio_weight + self.task_weight, 1e-9)
            collided[i] = self.school.collided[i]

    @ti.kernel
    def _observe_only(self, obs: ti.types.ndarray()):
        for i in self.school.pos:
            self.observer.write(i, obs)
