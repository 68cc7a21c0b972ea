"""Actor-critic networks for PPO: a Gaussian policy and a value function, each its own MLP.

Sizes follow the CBIL paper's training details: actor and critic are separate fully connected
networks of 4 hidden layers of 128 units. The policy is a diagonal Gaussian whose mean depends on
the observation and whose log standard deviation is one learned vector, independent of the state
(the paper: "a fixed diagonal covariance"; learning it is the usual PPO choice, cf. cleanrl).

Actions and clipping: the environment takes actions in [-1, 1]^act_dim. ``act`` samples from the
Gaussian *without* squashing and returns that raw sample together with its log-probability; the
caller clips it to [-1, 1] only when it is applied to the environment (``clip_action``). PPO's
ratio is therefore computed on the unclipped sample, which keeps the log-probabilities exact (no
tanh-Jacobian correction), at the cost of a small bias where the mean sits near the bounds. The
deterministic policy (what a shipped prior runs) is ``clip(mean, -1, 1)``.

Residual policies (``base`` given): the Gaussian mean is ``base + actor(obs)``, where ``base`` is
a rule controller's action in the same state (residual policy learning, Silver et al. 2018); the
actor then learns a correction to the rule rather than the whole action.

Initialisation is cleanrl's: orthogonal weights with gain sqrt(2) in the hidden layers, 0.01 on
the actor's output (near-zero initial mean) and 1.0 on the critic's output, zero biases.
"""

from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import nn

ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "elu": nn.ELU}


def _layer(n_in: int, n_out: int, gain: float) -> nn.Linear:
    layer = nn.Linear(n_in, n_out)
    nn.init.orthogonal_(layer.weight, gain)
    nn.init.zeros_(layer.bias)
    return layer


def mlp(n_in: int, hidden: Sequence[int], n_out: int, activation: str, out_gain: float) -> nn.Sequential:
    """``Linear -> act`` for each hidden size, then a linear output layer (no output activation)."""
    act = ACTIVATIONS[activation]
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [_layer(n_in, h, math.sqrt(2.0)), act()]
        n_in = h
    layers.append(_layer(n_in, n_out, out_gain))
    return nn.Sequential(*layers)


def clip_action(actions: torch.Tensor) -> torch.Tensor:
    """The actions the environment gets: the raw Gaussian sample clipped to [-1, 1]."""
    return actions.clamp(-1.0, 1.0)


class ActorCritic(nn.Module):
    """Separate actor (Gaussian mean) and critic (state value) MLPs plus a learned log-std.

    Inputs are observations already normalised by the caller (``RunningMeanStd``).
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden: Sequence[int] = (128, 128, 128, 128),
        activation: str = "tanh",
        init_log_std: float = -0.5,
    ) -> None:
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, not {activation!r}")
        if obs_dim < 1 or act_dim < 1 or not hidden or min(hidden) < 1:
            raise ValueError(f"bad sizes: obs_dim={obs_dim}, act_dim={act_dim}, hidden={tuple(hidden)}")
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        self.hidden = tuple(int(h) for h in hidden)
        self.activation = activation
        self.actor = mlp(obs_dim, self.hidden, act_dim, activation, out_gain=0.01)
        self.critic = mlp(obs_dim, self.hidden, 1, activation, out_gain=1.0)
        self.log_std = nn.Parameter(torch.full((act_dim,), float(init_log_std)))

    def actor_linears(self) -> list[nn.Linear]:
        """The actor's linear layers, input to output (what a motion prior stores)."""
        return [m for m in self.actor if isinstance(m, nn.Linear)]

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        """State value, shape [B]."""
        return self.critic(obs).squeeze(-1)

    def mean(self, obs: torch.Tensor, base: torch.Tensor | None = None) -> torch.Tensor:
        """The Gaussian mean [B, A]: the actor's output, plus ``base`` [B, A] for a residual policy."""
        out = self.actor(obs)
        return out if base is None else out + base

    def distribution(self, obs: torch.Tensor, base: torch.Tensor | None = None) -> torch.distributions.Normal:
        mean = self.mean(obs, base)
        return torch.distributions.Normal(mean, self.log_std.exp().expand_as(mean))

    def act(
        self, obs: torch.Tensor, generator: torch.Generator | None = None, base: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sample raw (unclipped) actions [B, A]; return them with their log-probs [B] and values [B]."""
        mean = self.mean(obs, base)
        std = self.log_std.exp()
        noise = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        actions = mean + std * noise
        logp = torch.distributions.Normal(mean, std.expand_as(mean)).log_prob(actions).sum(-1)
        return actions, logp, self.value(obs)

    def evaluate(
        self, obs: torch.Tensor, actions: torch.Tensor, base: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Log-probs [B] of given raw actions, policy entropy [B], values [B] and the policy mean
        [B, A] (for the PPO loss and a teacher-imitation loss on the same forward pass)."""
        dist = self.distribution(obs, base)
        return dist.log_prob(actions).sum(-1), dist.entropy().sum(-1), self.value(obs), dist.mean

    def act_deterministic(self, obs: torch.Tensor, base: torch.Tensor | None = None) -> torch.Tensor:
        """The policy mean clipped to [-1, 1], the deterministic action a motion prior applies."""
        return clip_action(self.mean(obs, base))

    def zero_actor_output(self) -> None:
        """Zero the actor's output layer: a residual policy then starts as its base controller."""
        with torch.no_grad():
            last = self.actor_linears()[-1]
            last.weight.zero_()
            last.bias.zero_()
