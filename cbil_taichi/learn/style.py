"""The style reward r^S of CBIL: every environment filmed, its clips encoded, D scoring transitions.

Per simulation step, :class:`StyleReward` (the ``SchoolEnv(style_reward=...)`` slot):

1. renders one silhouette frame of every environment (one Taichi launch for all of them) into a
   per-environment ring buffer of the last T = 10 frames;
2. every T steps (clip boundaries are global, so all environments finish a clip on the same
   step and are encoded in one batch) encodes each finished clip with the frozen MVAE into z;
   a clip that contains an environment reset is dropped;
3. scores each environment's transition (z_prev, z) with the discriminator and the cluster
   weight of its nearest reference group, and hands that reward to every fish of the environment
   on each of the next T steps (a group-level reward, as the paper's: one rendered video per
   environment; the authors' code also scores every 10 frames). Until an environment has its
   first transition after a reset it gets the mean of the others.

With ``motion`` (``cbil train --style-input latents+motion``, learn/motion_features.py) every environment's
fish positions are kept beside its frames and a transition is (z_prev, z, m_prev, m): D also sees six group
motion features of each clip; the clusters still group the latent part only.

The reward (paper, eq. r_style): r^S = -log(1 - w_i D(z, z')), with D in (0, 1) and the weight
w_i of the group i the transition falls in. Two departures, both because the printed form cannot
do what the text says:

* the paper divides W_i by sum W = 1, which makes every w_i < 1 and shrinks the reward's range K
  times (with K = 3 equal groups no transition could earn more than 0.2 after scaling); we divide
  by max W, so the most frequent group pays as AMP does and rarer groups proportionally less;
* the paper scales r^S to (0, 1) with 2 / (1 + exp(r^S)), which *falls* as D rises and would pay
  the policy for looking unlike the reference. We use its complement,
  1 - 2 / (1 + exp(r^S)) = tanh(r^S / 2) = w D / (2 - w D), which rises with D, is 0 at D = 0
  and 1 at w D = 1.
"""

from __future__ import annotations

import numpy as np
import torch

from .clustering import ImplicitStateClusters
from .discriminator import DiscriminatorLearner


def style_reward_map(d: np.ndarray, weight: np.ndarray | float = 1.0) -> np.ndarray:
    """Scaled style reward tanh(r^S / 2) = w d / (2 - w d), r^S = -log(1 - w d) (module docstring)."""
    wd = np.clip(np.asarray(weight, np.float64) * np.asarray(d, np.float64), 0.0, 1.0)
    return wd / (2.0 - wd)


class StyleReward:
    """Renders, encodes and scores every environment of a SchoolEnv (see the module docstring).

    ``renderer.render_school(school) -> bool [E, H, W]``; ``mvae.encode(clips float32 [B, T, H, W])
    -> z [B, latent]``; ``clusters`` weights each transition (``None``: one group, the AMP baseline);
    ``motion(positions [B, T, N, 3]) -> [B, F]`` adds each clip's motion features to its transitions.
    """

    def __init__(self, mvae, learner: DiscriminatorLearner, renderer, num_envs: int, agents_per_env: int,
                 clusters: ImplicitStateClusters | None = None, frames: int = 10, motion=None):
        self.mvae, self.learner, self.renderer = mvae, learner, renderer
        self.clusters = clusters
        self.num_envs, self.agents_per_env, self.frames = int(num_envs), int(agents_per_env), int(frames)
        self.buffer = None
        self.t = 0
        self.valid_frames = np.zeros(self.num_envs, np.int64)   # frames since the env's last reset
        self.prev_z = None
        self.prev_ok = np.zeros(self.num_envs, bool)
        self.held = np.zeros(self.num_envs, np.float64)
        self.pending: list[np.ndarray] = []
        self.scores: list[np.ndarray] = []
        self.fill = 0.0   # the reward of an environment still waiting for its first transition
        self.weights = (np.ones(1) if clusters is None else clusters.reward_weights)
        self.motion = motion
        self.positions = None
        self.prev_m = None
        self.latent_columns = None   # 2 * latent once the first clip is encoded: the part the clusters group

    def reset(self) -> None:
        """Every environment starts afresh (called by SchoolEnv.reset)."""
        self.valid_frames[:] = 0
        self.prev_ok[:] = False
        self.held[:] = self.fill

    def weight_of(self, transitions: np.ndarray) -> np.ndarray:
        """The reward weight w_i of each transition's nearest reference group."""
        if self.clusters is None:
            return np.ones(len(transitions))
        return self.weights[self.clusters.assign(transitions[:, :self.latent_columns])]

    def score(self, transitions: np.ndarray) -> np.ndarray:
        """Scaled style reward in (0, 1) of transitions [B, 2 * latent]."""
        return style_reward_map(self.learner.probability(transitions), self.weight_of(transitions))

    def __call__(self, env) -> torch.Tensor:
        """This step's style reward of every agent [M] (float32), rendering the step's frame."""
        frame = self.renderer.render_school(env.school)
        if self.buffer is None:
            self.buffer = np.zeros((self.num_envs, self.frames) + frame.shape[1:], bool)
        # an environment whose step counter is 0 was laid out afresh after the previous step
        fresh = np.asarray(env.env_steps) == 0
        if self.t > 0 and fresh.any():
            self.valid_frames[fresh] = 0
            self.prev_ok[fresh] = False
            self.held[fresh] = self.fill
        slot = self.t % self.frames
        self.buffer[:, slot] = frame
        if self.motion is not None:
            pos = env.school.pos.to_numpy().reshape(self.num_envs, self.agents_per_env, 3)
            if self.positions is None:
                self.positions = np.zeros((self.num_envs, self.frames) + pos.shape[1:], np.float32)
            self.positions[:, slot] = pos
        self.valid_frames += 1
        self.t += 1
        if slot == self.frames - 1:
            self._finish_clips()
        return torch.from_numpy(np.repeat(self.held, self.agents_per_env).astype(np.float32))

    def _finish_clips(self) -> None:
        done = self.valid_frames >= self.frames
        if not done.any():
            return
        z = self.mvae.encode(self.buffer[done].astype(np.float32))
        if self.prev_z is None:
            self.prev_z = np.zeros((self.num_envs, z.shape[1]), np.float32)
            self.latent_columns = 2 * z.shape[1]
        envs = np.nonzero(done)[0]
        m = None
        if self.motion is not None:
            m = self.motion(self.positions[done])
            if self.prev_m is None:
                self.prev_m = np.zeros((self.num_envs, m.shape[1]), np.float32)
        pair = self.prev_ok[envs]
        if pair.any():
            parts = [self.prev_z[envs[pair]], z[pair]]
            if m is not None:
                parts += [self.prev_m[envs[pair]], m[pair]]
            trans = np.concatenate(parts, axis=1).astype(np.float32)
            r = self.score(trans)
            self.held[envs[pair]] = r
            self.pending.append(trans)
            self.scores.append(r)
            self.fill = float(r.mean())
            waiting = np.setdiff1d(np.arange(self.num_envs), envs[pair])
            self.held[waiting] = self.fill
        self.prev_z[envs] = z
        if m is not None:
            self.prev_m[envs] = m
        self.prev_ok[:] = False
        self.prev_ok[envs] = True

    def update(self) -> dict[str, float]:
        """Train D on the transitions seen since the last call (inside the PPO iteration); returns
        disc_* metrics, style_reward and style_reward_std (the mean and spread of the scaled reward of
        those transitions: a spread near 0 means the reward tells the policy nothing)."""
        recent = np.concatenate(self.pending) if self.pending else np.zeros((0, self.learner.reference.shape[1]),
                                                                           np.float32)
        scores = np.concatenate(self.scores) if self.scores else np.zeros(0)
        self.pending, self.scores = [], []
        metrics = self.learner.update(recent)
        metrics["style_reward"] = float(scores.mean()) if len(scores) else float("nan")
        metrics["style_reward_std"] = float(scores.std()) if len(scores) else float("nan")
        metrics["style_transitions"] = float(len(recent))
        return metrics
