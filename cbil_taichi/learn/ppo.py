"""PPO with one policy shared by every agent of a vectorised fish-school environment.

Written after cleanrl's ``ppo_continuous_action.py`` (one readable file) with rsl_rl's split into
``act`` / ``process_env_step`` / ``compute_returns`` / ``update() -> metrics``. All ``M = E * N``
fish of all ``E`` environments are agents of one batch: the rollout buffer holds
``[num_steps, M]`` transitions and every transition trains the same actor-critic.

Environment interface (implemented over the Taichi simulator elsewhere; ``tests/test_ppo.py`` has
a tiny torch stand-in)::

    env.num_agents: int                  # M, every agent driven by the same policy
    env.obs_dim: int
    env.act_dim: int                     # 3: change of speed, yaw, pitch, each in [-1, 1]
    env.reset(seed: int) -> obs          # float32 [M, obs_dim]
    env.step(actions float32 [M, act_dim])
        -> obs [M, obs_dim], rewards [M], terminated bool [M], truncated bool [M], info: dict

Auto-reset is per agent: where ``terminated | truncated``, ``obs`` is already the first observation
of the agent's next episode and ``info["final_obs"]`` [M, obs_dim] holds the last observation of
the episode that ended. A truncation (time limit) is bootstrapped with ``V(final_obs)``; a
termination (collision) is not. ``info["reward_terms"]`` (optional: name -> [M]) is logged.

One iteration (``rollout`` does the first three)::

    for t in range(cfg.num_steps):
        actions = ppo.act(obs)                                  # stores obs, raw action, logp, V
        obs, r, term, trunc, info = env.step(actions)
        ppo.process_env_step(r, term, trunc, info.get("final_obs"), info.get("reward_terms"))
    ppo.compute_returns(obs)                                    # GAE
    metrics = ppo.update()                                      # dict of floats

Conventions: ``dones[t]`` is true when the transition at step t ended an episode, so GAE does not
look past it; ``rewards[t]`` already includes ``gamma * V(final_obs)`` where step t was a
truncation and not a termination (the standard trick, cf. rsl_rl / SB3), which makes a truncated
step's target ``r + gamma * V(s_final)`` while its ``done`` still stops the advantage from leaking
into the next episode.

Defaults follow the paper and the authors' ML-Agents settings where they are stated (the trainer
configs ``configs/*.yaml`` of their public code, github littlecobber/CBIL at ff721ee7): lr 3e-4
(task; 2e-4 for imitation), clip 0.2, gamma 0.99, entropy 5e-4, 3 epochs, horizon 64, 4x128 actor
and critic.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from ..errors import UserError
from ..weights import read_state, write_state
from .networks import ActorCritic, clip_action
from .normalize import ReturnScaler, RunningMeanStd

CHECKPOINT_FORMAT = "cbil-ppo-checkpoint"
CHECKPOINT_VERSION = 3  # 2: the weights format (hash in place of a token); 3: named state trees


@dataclass(frozen=True)
class PPOConfig:
    """PPO hyper-parameters. One rollout is ``num_steps * num_agents`` transitions."""

    num_steps: int = 64
    """Horizon: environment steps per agent per rollout (ML-Agents ``time_horizon`` 64)."""
    gamma: float = 0.99
    """Discount factor (paper: 0.99)."""
    gae_lambda: float = 0.95
    """GAE lambda. 0.95 is cleanrl's / rsl_rl's; the paper and the authors' config use 0.99."""
    clip_coef: float = 0.2
    """PPO ratio clip epsilon (paper: 0.2); also the value-clip range when ``clip_vloss``."""
    learning_rate: float = 3e-4
    """Adam learning rate (paper: 3e-4 for tasks, 2e-4 for imitation)."""
    anneal_lr: bool = False
    """Decay the learning rate linearly to 0 over ``total_updates`` updates (ML-Agents: linear)."""
    total_updates: int = 0
    """Number of updates the run will make; required (> 0) when ``anneal_lr``."""
    update_epochs: int = 3
    """Passes over each rollout per update (authors' config: 3; cleanrl: 10)."""
    num_minibatches: int = 4
    """Minibatches per epoch; the minibatch is ``num_steps * num_agents // num_minibatches``."""
    ent_coef: float = 5e-4
    """Entropy bonus coefficient (authors' beta 5e-4; the paper prints "5x10^4", a typo)."""
    vf_coef: float = 0.5
    """Weight of the value loss in the total loss."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip."""
    target_kl: float | None = None
    """Stop the update early once a minibatch's approximate KL exceeds this (None: never)."""
    norm_adv: bool = True
    """Normalise advantages to zero mean, unit std within each minibatch."""
    clip_vloss: bool = True
    """Clip the value update around the rollout's values (cleanrl's / PPO2's value clipping)."""
    normalize_obs: bool = True
    """Normalise observations with a running mean/std (saved with the policy and the prior)."""
    normalize_rewards: bool = False
    """Scale rewards by the running std of the discounted return (gym ``NormalizeReward``)."""
    obs_clip: float = 10.0
    """Clip normalised observations (and scaled rewards) to +-this."""
    hidden: tuple[int, ...] = (128, 128, 128, 128)
    """Hidden sizes of the actor and of the critic (paper: 4 layers of 128 each)."""
    activation: str = "tanh"
    """Hidden activation: "tanh" or "elu"."""
    init_log_std: float = -0.5
    """Initial log standard deviation of the Gaussian policy (std ~ 0.61)."""
    adam_eps: float = 1e-5
    """Adam epsilon (cleanrl's 1e-5 rather than torch's 1e-8)."""
    teacher_coef: float = 0.0
    """Weight of a teacher-imitation loss ``mean |mu(s) - a_teacher(s)|^2`` on the rollout's own
    states (kickstarting, Schmitt et al. 2018): keeps the policy near a rule controller while PPO
    improves on it. Needs ``record_teacher`` every step; 0 turns it off."""
    teacher_loss: str = "mse"
    """"mse": on the raw mean, as behaviour cloning fits it; "executed": on the action the school
    executes, i.e. no loss where the teacher's action is saturated at +-1 and the mean lies beyond
    it on the same side (clipping makes them equal). The second suits a PPO-trained prior, whose
    means often lie far outside [-1, 1]."""

    residual: bool = False
    """Residual policy: the mean is a base controller's action plus the actor's output (``act``,
    ``act_deterministic`` and ``rollout`` then take the base actions); the actor's output layer
    starts at zero, so learning starts from the base controller itself."""

    def __post_init__(self) -> None:
        problems = []
        if self.num_steps < 1:
            problems.append("num_steps must be >= 1")
        if not 0.0 <= self.gamma <= 1.0 or not 0.0 <= self.gae_lambda <= 1.0:
            problems.append("gamma and gae_lambda must be in [0, 1]")
        if self.update_epochs < 1 or self.num_minibatches < 1:
            problems.append("update_epochs and num_minibatches must be >= 1")
        if self.anneal_lr and self.total_updates < 1:
            problems.append("anneal_lr needs total_updates > 0")
        if self.learning_rate < 0:
            problems.append("learning_rate must be >= 0")
        if self.teacher_coef < 0:
            problems.append("teacher_coef must be >= 0")
        if self.teacher_loss not in ("mse", "executed"):
            problems.append("teacher_loss must be 'mse' or 'executed'")
        if problems:
            raise ValueError("; ".join(problems))
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))


def compute_gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    dones: torch.Tensor,
    last_value: torch.Tensor,
    gamma: float,
    lam: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimation over a rollout of T steps.

    ``rewards``, ``values``, ``dones``: [T, ...]; ``dones[t]`` true when step t ended an episode.
    ``last_value``: [...] the value of the observation after the last step. Returns
    ``(advantages, returns)`` [T, ...] with ``returns = advantages + values``::

        delta_t = r_t + gamma * V_{t+1} * (1 - done_t) - V_t
        A_t     = delta_t + gamma * lam * (1 - done_t) * A_{t+1}
    """
    not_done = 1.0 - dones.to(values.dtype)
    advantages = torch.zeros_like(values)
    next_adv = torch.zeros_like(last_value, dtype=values.dtype)
    next_value = last_value.to(values.dtype)
    for t in reversed(range(values.shape[0])):
        delta = rewards[t] + gamma * next_value * not_done[t] - values[t]
        next_adv = delta + gamma * lam * not_done[t] * next_adv
        advantages[t] = next_adv
        next_value = values[t]
    return advantages, advantages + values


def teacher_imitation_loss(mean: torch.Tensor, teacher: torch.Tensor, kind: str = "mse") -> torch.Tensor:
    """Mean squared difference between the policy's mean actions and a teacher's (see
    PPOConfig.teacher_loss for ``kind``)."""
    diff = mean - teacher
    if kind == "executed":
        agree = ((teacher >= 1.0) & (mean > 1.0)) | ((teacher <= -1.0) & (mean < -1.0))
        diff = torch.where(agree, torch.zeros_like(diff), diff)
    return diff.square().mean()


def explained_variance(pred: torch.Tensor, target: torch.Tensor) -> float:
    """``1 - Var(target - pred) / Var(target)``; nan when the target is constant."""
    var = target.var(unbiased=False)
    if var.item() == 0.0:
        return float("nan")
    return float(1.0 - (target - pred).var(unbiased=False) / var)


class RolloutBuffer:
    """[num_steps, M] transitions: normalised obs, raw actions, log-probs, values, rewards, dones."""

    def __init__(self, num_steps: int, num_agents: int, obs_dim: int, act_dim: int, device,
                 with_teacher: bool = False, with_base: bool = False) -> None:
        shape = (num_steps, num_agents)
        self.num_steps = num_steps
        self.obs = torch.zeros(*shape, obs_dim, device=device)
        self.actions = torch.zeros(*shape, act_dim, device=device)
        # a teacher's actions in the same states, for PPOConfig.teacher_coef
        self.teacher_actions = torch.zeros(*shape, act_dim, device=device) if with_teacher else None
        self.teacher_recorded = torch.zeros(num_steps, dtype=torch.bool, device=device)
        # a residual policy's base actions, part of its mean
        self.base_actions = torch.zeros(*shape, act_dim, device=device) if with_base else None
        self.logp = torch.zeros(shape, device=device)
        self.values = torch.zeros(shape, device=device)
        self.rewards = torch.zeros(shape, device=device)
        self.raw_rewards = torch.zeros(shape, device=device)  # before scaling and bootstrapping
        self.dones = torch.zeros(shape, dtype=torch.bool, device=device)
        self.advantages = torch.zeros(shape, device=device)
        self.returns = torch.zeros(shape, device=device)
        self.step = 0           # next step to fill
        self.acted = False      # act() stored the first half of step `step`
        self.ready = False      # compute_returns() ran on a full buffer


class PPO:
    """The learner: a shared ``ActorCritic``, its Adam optimiser, normalisers and a rollout buffer."""

    def __init__(self, obs_dim: int, act_dim: int, num_agents: int, config: PPOConfig = PPOConfig(),
                 device: str | torch.device = "cpu", seed: int = 0) -> None:
        self.cfg = config
        self.obs_dim, self.act_dim, self.num_agents = int(obs_dim), int(act_dim), int(num_agents)
        self.device = torch.device(device)
        with torch.random.fork_rng(devices=[]):  # seeded initialisation, global RNG untouched
            torch.manual_seed(seed)
            self.model = ActorCritic(obs_dim, act_dim, config.hidden, config.activation,
                                     config.init_log_std).to(self.device)
            if config.residual:
                self.model.zero_actor_output()
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=config.learning_rate,
                                          eps=config.adam_eps)
        self.generator = torch.Generator(self.device).manual_seed(seed)  # action noise, minibatches
        self.obs_rms = RunningMeanStd((obs_dim,), clip=config.obs_clip, device=self.device)
        self.reward_scaler = (ReturnScaler(num_agents, config.gamma, clip=config.obs_clip,
                                           device=self.device)
                              if config.normalize_rewards else None)
        self.buffer = RolloutBuffer(config.num_steps, num_agents, obs_dim, act_dim, self.device,
                                    with_teacher=config.teacher_coef > 0, with_base=config.residual)
        self.num_updates = 0
        self.global_step = 0    # environment steps summed over agents
        # episode bookkeeping for logging (raw rewards)
        self._ep_return = torch.zeros(num_agents, device=self.device)
        self._ep_length = torch.zeros(num_agents, dtype=torch.long, device=self.device)
        self._finished_returns: list[torch.Tensor] = []
        self._finished_lengths: list[torch.Tensor] = []
        self._term_sums: dict[str, float] = {}
        self._term_count = 0

    @classmethod
    def for_env(cls, env, config: PPOConfig = PPOConfig(), device="cpu", seed: int = 0) -> "PPO":
        return cls(env.obs_dim, env.act_dim, env.num_agents, config, device, seed)

    # -- acting -------------------------------------------------------------------------------

    def normalize(self, obs: torch.Tensor) -> torch.Tensor:
        """Observations as the network sees them (no statistics update)."""
        return self.obs_rms.normalize(obs) if self.cfg.normalize_obs else obs

    def _base(self, base: torch.Tensor | None) -> torch.Tensor | None:
        if self.cfg.residual != (base is not None):
            raise ValueError("a residual policy needs the base controller's actions, a plain one takes none"
                             if self.cfg.residual else "base actions given to a policy that is not residual")
        return None if base is None else base.to(self.device, torch.float32)

    @torch.no_grad()
    def act(self, obs: torch.Tensor, base: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sample actions for obs [M, obs_dim] and record the step's first half in the buffer.
        ``base`` [M, act_dim]: the base controller's actions (a residual policy only).

        Returns ``(actions, logp, value)``: actions [M, act_dim] clipped to [-1, 1] (what the env
        gets), log-probabilities [M] of the raw unclipped sample (what is stored), values [M].
        Updates the observation normaliser with ``obs``.
        """
        buf = self.buffer
        if buf.acted:
            raise RuntimeError("act() called twice without process_env_step()")
        if buf.step >= buf.num_steps:
            raise RuntimeError("rollout buffer is full: call compute_returns() and update()")
        base = self._base(base)
        obs = obs.to(self.device, torch.float32)
        if self.cfg.normalize_obs:
            self.obs_rms.update(obs)
        nobs = self.normalize(obs)
        raw, logp, value = self.model.act(nobs, self.generator, base)
        t = buf.step
        buf.obs[t], buf.actions[t], buf.logp[t], buf.values[t] = nobs, raw, logp, value
        if base is not None:
            buf.base_actions[t] = base
        buf.acted = True
        return clip_action(raw), logp, value

    @torch.no_grad()
    def record_teacher(self, actions: torch.Tensor) -> None:
        """Store a teacher's actions [M, act_dim] for the step whose ``act()`` just ran (only
        with ``teacher_coef > 0``): the targets of the teacher-imitation loss."""
        buf = self.buffer
        if buf.teacher_actions is None:
            raise RuntimeError("record_teacher() needs PPOConfig.teacher_coef > 0")
        if not buf.acted:
            raise RuntimeError("record_teacher() without a preceding act()")
        buf.teacher_actions[buf.step] = actions.to(self.device, torch.float32)
        buf.teacher_recorded[buf.step] = True

    @torch.no_grad()
    def act_deterministic(self, obs: torch.Tensor, base: torch.Tensor | None = None) -> torch.Tensor:
        """Mean action clipped to [-1, 1], for evaluation; records and updates nothing."""
        return self.model.act_deterministic(self.normalize(obs.to(self.device, torch.float32)), self._base(base))

    @torch.no_grad()
    def process_env_step(self, rewards: torch.Tensor, terminated: torch.Tensor, truncated: torch.Tensor,
                         final_obs: torch.Tensor | None = None,
                         reward_terms: dict[str, torch.Tensor] | None = None) -> None:
        """Record the step's rewards [M] and episode ends; bootstrap truncations with V(final_obs).

        Where ``truncated & ~terminated`` the stored reward becomes ``r + gamma * V(final_obs)``
        (``final_obs`` [M, obs_dim] is required when any agent is truncated; only those rows are
        read). A termination, or a step both terminated and truncated, is not bootstrapped.
        """
        buf = self.buffer
        if not buf.acted:
            raise RuntimeError("process_env_step() without a preceding act()")
        rewards = rewards.to(self.device, torch.float32)
        terminated = terminated.to(self.device, torch.bool)
        truncated = truncated.to(self.device, torch.bool)
        done = terminated | truncated
        t = buf.step
        buf.raw_rewards[t] = rewards
        stored = self.reward_scaler(rewards, done) if self.reward_scaler is not None else rewards.clone()
        boot = truncated & ~terminated
        if bool(boot.any()):
            if final_obs is None:
                raise ValueError("truncated agents need info['final_obs'] to bootstrap their value")
            idx = boot.nonzero(as_tuple=True)[0]
            fobs = self.normalize(final_obs.to(self.device, torch.float32)[idx])
            stored[idx] += self.cfg.gamma * self.model.value(fobs)
        buf.rewards[t] = stored
        buf.dones[t] = done
        buf.step += 1
        buf.acted = False
        self.global_step += self.num_agents
        # logging
        self._ep_return += rewards
        self._ep_length += 1
        if bool(done.any()):
            self._finished_returns.append(self._ep_return[done].cpu())
            self._finished_lengths.append(self._ep_length[done].cpu())
            self._ep_return[done] = 0.0
            self._ep_length[done] = 0
        if reward_terms:
            for name, value in reward_terms.items():
                self._term_sums[name] = self._term_sums.get(name, 0.0) + float(value.float().mean())
            self._term_count += 1

    @torch.no_grad()
    def compute_returns(self, last_obs: torch.Tensor) -> None:
        """GAE over the full buffer, bootstrapping the last step with V(last_obs)."""
        buf = self.buffer
        if buf.step != buf.num_steps or buf.acted:
            raise RuntimeError(f"compute_returns() needs a full buffer ({buf.step}/{buf.num_steps} steps)")
        last_value = self.model.value(self.normalize(last_obs.to(self.device, torch.float32)))
        buf.advantages, buf.returns = compute_gae(buf.rewards, buf.values, buf.dones, last_value,
                                                  self.cfg.gamma, self.cfg.gae_lambda)
        buf.ready = True

    # -- learning -----------------------------------------------------------------------------

    def _set_learning_rate(self) -> float:
        lr = self.cfg.learning_rate
        if self.cfg.anneal_lr:
            lr *= max(0.0, 1.0 - self.num_updates / self.cfg.total_updates)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        return lr

    def update(self, value_only: bool = False) -> dict[str, float]:
        """PPO epochs over the buffer; returns metrics and empties the buffer.

        ``value_only`` trains the critic alone (the policy stays as it is): the warm-up of a run
        that starts from a motion prior's actor, whose critic is still untrained.

        Metrics: policy_loss, value_loss, entropy, approx_kl (k3 estimator), old_approx_kl,
        clip_fraction, teacher_loss (means over the minibatch steps taken), explained_variance, learning_rate,
        action_std, minibatch_steps, early_stopped, rollout_reward (mean raw reward per agent step),
        episode_return / episode_length (episodes finished in this rollout; nan if none) and
        ``reward/<name>`` for each reward term seen.
        """
        buf, cfg = self.buffer, self.cfg
        if not buf.ready:
            raise RuntimeError("update() before compute_returns()")
        lr = self._set_learning_rate()
        b_obs = buf.obs.reshape(-1, self.obs_dim)
        b_actions = buf.actions.reshape(-1, self.act_dim)
        b_logp, b_values = buf.logp.reshape(-1), buf.values.reshape(-1)
        b_adv, b_returns = buf.advantages.reshape(-1), buf.returns.reshape(-1)
        batch = b_obs.shape[0]
        mb_size = max(1, batch // cfg.num_minibatches)
        b_teacher = None
        if buf.teacher_actions is not None:
            if not bool(buf.teacher_recorded.all()):
                raise RuntimeError("teacher_coef > 0 needs record_teacher() at every rollout step")
            b_teacher = buf.teacher_actions.reshape(-1, self.act_dim)
        b_base = buf.base_actions.reshape(-1, self.act_dim) if buf.base_actions is not None else None

        sums = dict(policy_loss=0.0, value_loss=0.0, entropy=0.0, approx_kl=0.0, old_approx_kl=0.0,
                    clip_fraction=0.0, teacher_loss=0.0)
        steps, early_stopped = 0, False
        for _epoch in range(cfg.update_epochs):
            perm = torch.randperm(batch, generator=self.generator, device=self.device)
            for start in range(0, mb_size * cfg.num_minibatches, mb_size):
                mb = perm[start:start + mb_size]
                new_logp, entropy, new_value, new_mean = self.model.evaluate(
                    b_obs[mb], b_actions[mb], None if b_base is None else b_base[mb])
                log_ratio = new_logp - b_logp[mb]
                ratio = log_ratio.exp()
                with torch.no_grad():
                    old_approx_kl = (-log_ratio).mean()
                    approx_kl = ((ratio - 1.0) - log_ratio).mean()
                    clip_frac = ((ratio - 1.0).abs() > cfg.clip_coef).float().mean()

                adv = b_adv[mb]
                if cfg.norm_adv and adv.numel() > 1:
                    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                pg_loss = torch.max(-adv * ratio,
                                    -adv * ratio.clamp(1.0 - cfg.clip_coef, 1.0 + cfg.clip_coef)).mean()

                if cfg.clip_vloss:
                    v_clipped = b_values[mb] + (new_value - b_values[mb]).clamp(-cfg.clip_coef, cfg.clip_coef)
                    v_loss = 0.5 * torch.max((new_value - b_returns[mb]).square(),
                                             (v_clipped - b_returns[mb]).square()).mean()
                else:
                    v_loss = 0.5 * (new_value - b_returns[mb]).square().mean()
                ent = entropy.mean()
                loss = cfg.vf_coef * v_loss if value_only else pg_loss - cfg.ent_coef * ent + cfg.vf_coef * v_loss
                teacher_loss = torch.zeros(())
                if b_teacher is not None:
                    teacher_loss = teacher_imitation_loss(new_mean, b_teacher[mb], cfg.teacher_loss)
                    if not value_only:
                        loss = loss + cfg.teacher_coef * teacher_loss

                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                nn.utils.clip_grad_norm_(self.model.parameters(), cfg.max_grad_norm)
                self.optimizer.step()

                steps += 1
                for key, val in (("policy_loss", pg_loss), ("value_loss", v_loss), ("entropy", ent),
                                 ("approx_kl", approx_kl), ("old_approx_kl", old_approx_kl),
                                 ("clip_fraction", clip_frac), ("teacher_loss", teacher_loss)):
                    sums[key] += float(val.detach())
                if cfg.target_kl is not None and float(approx_kl) > cfg.target_kl:
                    early_stopped = True
                    break
            if early_stopped:
                break

        metrics = {k: v / steps for k, v in sums.items()}
        metrics.update(
            explained_variance=explained_variance(b_values, b_returns),
            learning_rate=lr,
            action_std=float(self.model.log_std.detach().exp().mean()),
            minibatch_steps=float(steps),
            early_stopped=float(early_stopped),
            rollout_reward=float(buf.raw_rewards.mean()),
            global_step=float(self.global_step),
        )
        if self._finished_returns:
            metrics["episode_return"] = float(torch.cat(self._finished_returns).mean())
            metrics["episode_length"] = float(torch.cat(self._finished_lengths).float().mean())
        else:
            metrics["episode_return"] = metrics["episode_length"] = float("nan")
        for name, total in self._term_sums.items():
            metrics[f"reward/{name}"] = total / max(1, self._term_count)
        self._finished_returns, self._finished_lengths = [], []
        self._term_sums, self._term_count = {}, 0

        self.num_updates += 1
        buf.step, buf.ready = 0, False
        buf.teacher_recorded.zero_()
        return metrics

    # -- state --------------------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume: model, optimiser, normalisers, counters, RNG, config."""
        state: dict[str, Any] = {
            "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "obs_rms": self.obs_rms.state_dict(),
            "num_updates": self.num_updates,
            "global_step": self.global_step,
            "generator": self.generator.get_state(),
            "ep_return": self._ep_return.clone(),
            "ep_length": self._ep_length.clone(),
            "config": dataclasses.asdict(self.cfg),
            "dims": {"obs_dim": self.obs_dim, "act_dim": self.act_dim, "num_agents": self.num_agents},
        }
        if self.reward_scaler is not None:
            state["reward_scaler"] = self.reward_scaler.state_dict()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore ``state_dict()``; the network sizes must match (ValueError otherwise).

        A rollout in progress is discarded: resume at the start of a rollout.
        """
        dims = state["dims"]
        mine = {"obs_dim": self.obs_dim, "act_dim": self.act_dim, "num_agents": self.num_agents}
        if dict(dims) != mine:
            raise ValueError(f"checkpoint is for {dict(dims)}, this learner is {mine}")
        try:
            self.model.load_state_dict(state["model"])
        except RuntimeError as exc:  # shape mismatch: other hidden sizes
            raise ValueError(str(exc).splitlines()[0]) from None
        self.optimizer.load_state_dict(state["optimizer"])
        self.obs_rms.load_state_dict(state["obs_rms"])
        if self.reward_scaler is not None:
            if "reward_scaler" not in state:
                raise ValueError("checkpoint has no reward normaliser but normalize_rewards is on")
            self.reward_scaler.load_state_dict(state["reward_scaler"])
        self.num_updates = int(state["num_updates"])
        self.global_step = int(state["global_step"])
        self.generator.set_state(torch.as_tensor(state["generator"], dtype=torch.uint8).cpu())
        self._ep_return = torch.as_tensor(state["ep_return"], device=self.device).float().clone()
        self._ep_length = torch.as_tensor(state["ep_length"], device=self.device).long().clone()
        self.buffer.step, self.buffer.acted, self.buffer.ready = 0, False, False
        self.buffer.teacher_recorded.zero_()


@torch.no_grad()
def rollout(env, ppo: PPO, obs: torch.Tensor, teacher=None, base=None) -> torch.Tensor:
    """Collect ``num_steps`` steps from ``env`` into ``ppo`` and compute returns; returns the next obs.

    ``teacher(env, obs) -> actions [M, act_dim]``, given with ``teacher_coef > 0``, labels every
    state the policy visits (evaluated before the step, so it sees the same state). ``base(env,
    obs)`` in the same form gives a residual policy's base actions."""
    for _ in range(ppo.cfg.num_steps):
        base_actions = None if base is None else torch.as_tensor(base(env, obs), dtype=torch.float32)
        actions, _, _ = ppo.act(obs, base_actions)
        if teacher is not None:
            ppo.record_teacher(torch.as_tensor(teacher(env, obs), dtype=torch.float32))
        obs, rewards, terminated, truncated, info = env.step(actions)
        ppo.process_env_step(rewards, terminated, truncated, info.get("final_obs"),
                             info.get("reward_terms"))
    ppo.compute_returns(obs)
    return obs


# -- checkpoints: the project's weights format, state trees by weights.write_state ------------------

def save_checkpoint(path: str | Path, ppo: PPO, extra: dict | None = None, states: dict | None = None) -> Path:
    """Write the learner's :meth:`PPO.state_dict` to ``path`` (.npz) and its .json in the project's weights
    format (``cbil_taichi/weights.py``: each file atomic, the .json carrying the .npz's hash, so a pair torn by
    a crash between the two renames is caught on load).

    ``extra`` must be JSON-serialisable; ``states`` are other learners' state trees (say the discriminator's
    ``state_dict()``) saved in the same pair, so that they can never be from another save than the policy's.
    """
    path = Path(path)
    if path.suffix != ".npz":
        raise UserError(f"checkpoint path {path} must end in .npz")
    if "ppo" in (states or {}):
        raise ValueError("'ppo' is the policy's own state; name the other states otherwise")
    write_state(path, {"ppo": ppo.state_dict(), **(states or {})}, {"extra": extra or {}}, format=CHECKPOINT_FORMAT,
                version=CHECKPOINT_VERSION, allow_nan=True)
    return path


def load_checkpoint(path: str | Path, ppo: PPO) -> tuple[dict, dict]:
    """Restore ``ppo`` from :func:`save_checkpoint` files; returns (``extra``, the other ``states``).
    Problems: UserError."""
    path = Path(path)
    states, meta = read_state(path, format=CHECKPOINT_FORMAT, version=CHECKPOINT_VERSION, what="checkpoint",
                              fix="start the run again without --resume (checkpoints of other versions are not read)")
    try:
        ppo.load_state_dict(states.pop("ppo"))
    except (KeyError, ValueError, TypeError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise UserError(f"checkpoint {path} does not fit this learner ({msg}); "
                        f"use the same observation/action sizes and network config") from None
    return meta.get("extra", {}), states


__all__ = ["PPOConfig", "PPO", "RolloutBuffer", "compute_gae", "explained_variance", "rollout",
           "teacher_imitation_loss",
           "save_checkpoint", "load_checkpoint"]
