"""The CBIL discriminator D(z, z') on MVAE latent transitions, its objective and replay buffer.

Paper (section 3.2 and its implementation details): D sees an implicit-state transition
phi = (z_t, z_t+1), two consecutive non-overlapping 10-frame clips of one environment encoded by
the frozen MVAE; an input layer of 128 units, 32 hidden units and one output, tanh activations;
trained with Adam on

    L_D = -E_ref[log D(phi)] - E_pi[log(1 - D(phi))] + w_gp E_ref[ |grad_phi D(phi)|^2 ]

Here D(phi) = sigmoid(logit(phi)): the log-loss needs a probability, so the last layer is a
logit; the tanh of the paper's text is on the hidden layers. The penalty is on the gradient of
the logit (as AMP computes it, Peng et al. 2021), on reference samples only, as the paper writes.
The input is standardised by the reference transitions' mean and std, frozen when the run starts
(MimicKit normalises its discriminator input the same way). Policy transitions go to a replay
buffer; each update draws as many of them as reference samples, half from the latest rollout and
half from the buffer, so D does not chase the latest policy alone.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
from torch import nn


@dataclasses.dataclass(frozen=True)
class DiscriminatorConfig:
    """Discriminator and its training (see the module docstring)."""

    hidden: tuple[int, ...] = (128, 32)
    """Hidden layer sizes (paper: an input layer of 128 units and 32 hidden units)."""
    learning_rate: float = 1e-4
    """Adam learning rate (paper: Adam; rate unstated; the authors' server uses 1e-4)."""
    w_gp: float = 5.0
    """Weight of the gradient penalty on reference samples (paper: w_gp, unstated; AMP uses 5)."""
    logit_reg: float = 0.01
    """Weight of the squared output-layer weights (AMP's logit regularisation)."""
    weight_decay: float = 1e-4
    """L2 weight decay on all weights (AMP: 1e-4)."""
    batch_size: int = 256
    """Reference samples (and as many policy samples) per discriminator step."""
    steps_per_update: int = 8
    """Discriminator steps per PPO iteration."""
    input_noise: float = 0.0
    """Std of Gaussian noise added to D's standardised inputs while it trains, on reference and policy
    samples alike (instance noise, Sonderby et al. 2017; not in the paper): D cannot separate samples much
    closer than this many reference stds, so a D that wins early leaves the style reward a gradient. On
    the zebrafish scene 0.5 and 1.0 did not stop D winning (docs/imitation.md). Rewards see no noise."""
    replay_size: int = 100_000
    """Capacity of the policy-transition replay buffer (policy transitions are per environment and
    clip, so a run makes about E / 10 per simulation step)."""

    def __post_init__(self):
        if not self.hidden or any(int(h) < 1 for h in self.hidden):
            raise ValueError(f"discriminator hidden sizes must be positive, got {self.hidden}")
        for name in ("learning_rate", "w_gp", "logit_reg", "weight_decay", "input_noise"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"discriminator {name} must be >= 0, got {getattr(self, name)}")
        for name in ("batch_size", "steps_per_update", "replay_size"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"discriminator {name} must be >= 1, got {getattr(self, name)}")
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))


class Discriminator(nn.Module):
    """MLP from a transition [B, 2 * latent_dim] to one logit [B]; tanh hidden layers."""

    def __init__(self, input_dim: int, hidden: tuple[int, ...] = (128, 32)):
        super().__init__()
        layers, last = [], input_dim
        for h in hidden:
            layers += [nn.Linear(last, h), nn.Tanh()]
            last = h
        self.trunk = nn.Sequential(*layers)
        self.head = nn.Linear(last, 1)
        self.input_dim = input_dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.trunk(x)).squeeze(-1)


def gradient_penalty(model: nn.Module, x: torch.Tensor) -> torch.Tensor:
    """Mean over the batch of |d logit / d x|^2 at the samples ``x`` [B, D] (a differentiable scalar)."""
    x = x.detach().requires_grad_(True)
    logits = model(x)
    (grad,) = torch.autograd.grad(logits.sum(), x, create_graph=True)
    return grad.square().sum(dim=-1).mean()


def discriminator_loss(model: Discriminator, reference: torch.Tensor, policy: torch.Tensor,
                       w_gp: float, logit_reg: float = 0.0) -> tuple[torch.Tensor, dict[str, float]]:
    """The paper's objective (module docstring) on normalised batches; returns (loss, metrics).

    Metrics: disc_loss (the log-loss part), disc_gp, disc_acc_reference (share of reference
    samples with D > 0.5), disc_acc_policy (share of policy samples with D < 0.5)."""
    bce = nn.functional.binary_cross_entropy_with_logits
    ref_logits, pol_logits = model(reference), model(policy)
    log_loss = bce(ref_logits, torch.ones_like(ref_logits)) + bce(pol_logits, torch.zeros_like(pol_logits))
    gp = gradient_penalty(model, reference) if w_gp > 0 else torch.zeros(())
    loss = log_loss + w_gp * gp
    if logit_reg > 0:
        loss = loss + logit_reg * model.head.weight.square().sum()
    with torch.no_grad():
        metrics = {"disc_loss": float(log_loss), "disc_gp": float(gp),
                   "disc_acc_reference": float((ref_logits > 0).float().mean()),
                   "disc_acc_policy": float((pol_logits < 0).float().mean())}
    return loss, metrics


class TransitionReplay:
    """A ring buffer of policy transitions [capacity, dim] (float32); oldest overwritten first."""

    def __init__(self, capacity: int, dim: int):
        self.data = np.zeros((int(capacity), int(dim)), np.float32)
        self.size = 0
        self.head = 0

    def push(self, x: np.ndarray) -> None:
        """Append rows [B, dim]; when full, the oldest rows are replaced."""
        x = np.asarray(x, np.float32).reshape(-1, self.data.shape[1])
        cap = len(self.data)
        if len(x) >= cap:
            x = x[-cap:]
        idx = (self.head + np.arange(len(x))) % cap
        self.data[idx] = x
        self.head = int((self.head + len(x)) % cap)
        self.size = int(min(cap, self.size + len(x)))

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` rows drawn uniformly with replacement (empty [0, dim] when the buffer is empty)."""
        if self.size == 0:
            return self.data[:0]
        return self.data[rng.integers(0, self.size, size=int(n))]

    def state(self) -> dict[str, np.ndarray]:
        return {"data": self.data[: self.size].copy(), "head": np.int64(self.head)}

    def load(self, state: dict[str, np.ndarray]) -> None:
        data = np.asarray(state["data"], np.float32)
        if data.ndim != 2 or data.shape[1] != self.data.shape[1] or len(data) > len(self.data):
            raise ValueError(f"replay state of shape {data.shape} does not fit a buffer {self.data.shape}")
        self.data[: len(data)] = data
        self.size = len(data)
        self.head = int(state["head"]) % len(self.data)


class DiscriminatorLearner:
    """D, its Adam optimiser, the frozen input normalisation and the replay buffer.

    ``reference`` [R, 2 * latent_dim] are the reference transitions it learns as real."""

    def __init__(self, reference: np.ndarray, config: DiscriminatorConfig = DiscriminatorConfig(), seed: int = 0):
        reference = np.asarray(reference, np.float32)
        if reference.ndim != 2 or len(reference) < 2:
            raise ValueError(f"reference transitions must be [R >= 2, D], got shape {reference.shape}")
        self.cfg = config
        self.reference = reference
        self.mean = reference.mean(axis=0)
        self.std = reference.std(axis=0) + 1e-4
        torch.manual_seed(seed)
        self.model = Discriminator(reference.shape[1], config.hidden)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=config.learning_rate,
                                          weight_decay=config.weight_decay)
        self.replay = TransitionReplay(config.replay_size, reference.shape[1])
        self.rng = np.random.default_rng(seed)
        self._noise = torch.Generator().manual_seed(int(seed))
        self._ref_t = self._norm(reference)
        self.num_updates = 0

    def _norm(self, x: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(((np.asarray(x, np.float32) - self.mean) / self.std).astype(np.float32))

    @torch.no_grad()
    def probability(self, transitions: np.ndarray) -> np.ndarray:
        """D(phi) in (0, 1) for transitions [B, 2 * latent_dim] (float64 [B])."""
        if len(transitions) == 0:
            return np.zeros(0)
        return torch.sigmoid(self.model(self._norm(transitions))).double().numpy()

    def update(self, recent: np.ndarray) -> dict[str, float]:
        """``steps_per_update`` Adam steps on the objective with the latest policy transitions
        ``recent`` [B, D] (pushed to the replay buffer afterwards); returns the mean metrics.
        With no policy transitions at all yet, it does nothing and returns {}."""
        recent = np.asarray(recent, np.float32).reshape(-1, self.reference.shape[1])
        if len(recent) == 0 and self.replay.size == 0:
            return {}
        cfg, sums = self.cfg, {}
        for _ in range(cfg.steps_per_update):
            ref = self._ref_t[torch.from_numpy(self.rng.integers(0, len(self.reference), cfg.batch_size))]
            half = cfg.batch_size // 2
            parts = []
            if len(recent):
                parts.append(recent[self.rng.integers(0, len(recent), half if self.replay.size else cfg.batch_size)])
            if self.replay.size:
                parts.append(self.replay.sample(cfg.batch_size - sum(len(p) for p in parts), self.rng))
            pol = self._norm(np.concatenate(parts))
            if cfg.input_noise > 0:
                ref = ref + cfg.input_noise * torch.randn(ref.shape, generator=self._noise)
                pol = pol + cfg.input_noise * torch.randn(pol.shape, generator=self._noise)
            loss, metrics = discriminator_loss(self.model, ref, pol, cfg.w_gp, cfg.logit_reg)
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.optimizer.step()
            for k, v in metrics.items():
                sums[k] = sums.get(k, 0.0) + v
        if len(recent):
            self.replay.push(recent)
        self.num_updates += 1
        return {k: v / cfg.steps_per_update for k, v in sums.items()}

    # -- state ---------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Everything to resume (a tree for :func:`cbil_taichi.weights.write_state`): D, Adam, the replay
        buffer, the input normalisation, the update count and both RNG states."""
        from ..weights import generator_state

        return {"model": self.model.state_dict(), "optimizer": self.optimizer.state_dict(),
                "replay": self.replay.state(), "norm": {"mean": self.mean, "std": self.std},
                "num_updates": int(self.num_updates), "rng": generator_state(self.rng),
                "noise_rng": self._noise.get_state()}

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`; ValueError when the shapes do not match this learner."""
        from ..weights import set_generator_state

        try:
            self.model.load_state_dict(state["model"])
            self.optimizer.load_state_dict(state["optimizer"])
        except (RuntimeError, ValueError) as exc:
            raise ValueError(str(exc).splitlines()[0]) from None
        self.replay.load(state["replay"])
        self.mean, self.std = np.array(state["norm"]["mean"]), np.array(state["norm"]["std"])
        self._ref_t = self._norm(self.reference)
        self.num_updates = int(state["num_updates"])
        set_generator_state(self.rng, state["rng"])
        self._noise.set_state(torch.as_tensor(state["noise_rng"], dtype=torch.uint8))
