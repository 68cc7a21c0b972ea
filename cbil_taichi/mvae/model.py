"""Masked Video AutoEncoder (MVAE), CBIL section 3.1: binary clips -> 100-d implicit states.

The paper's MVAE (section 3.1, "Video Representation Learning"):

* input: SAM-segmented binary clips of T = 10 consecutive frames, resized (here 64 x 64);
* 50 % of the *patches* are masked at random before the encoder ("it learns to reconstruct the
  missing pixels in each segmented frame");
* a temporal ViT encoder gives the mean and log-variance of a J = 100 dimensional latent;
* loss ``L_R + beta * D_KL`` with beta = 0.5 and the analytic Gaussian KL summed over j = 1..J.

Choices made here, and where they depart from the paper or the authors' public code
(its python server, github littlecobber/CBIL at ff721ee7):

Tokens
    Tubelets of 2 frames x 8 x 8 pixels: 5 x 8 x 8 = 320 tokens of 128 binary pixels each, embedded
    by one Linear layer (the same as a Conv3d with kernel = stride = tubelet) plus fixed 3-D
    sinusoidal positional embeddings (separable in t, y, x; no parameters, so any checkpoint keeps
    them exact).

Masking (MAE style, tokens *dropped*)
    In training exactly ``round(N * mask_ratio)`` = 160 of the 320 tokens of every clip are chosen
    uniformly at random (a fresh permutation per clip) and removed before the encoder, as in MAE
    (He et al. 2022, which the paper cites). Dropping rather than replacing by a mask token halves
    the encoder cost of a training step and keeps the encoder free of a "mask" input it never sees
    at inference. The public code masks 50 % of the *pixels* and also at inference; the paper masks
    patches, and :meth:`MaskedVideoAutoEncoder.encode` uses no mask at all (the encoder then sees
    all 320 tokens; the mean pooling makes the two regimes alike).

Encoder
    Pre-norm transformer blocks (LayerNorm -> multi-head self-attention -> residual, LayerNorm ->
    GELU MLP -> residual), then a LayerNorm, pooling of the (visible) tokens and a Linear to
    ``2 * latent_dim`` (mean, log-variance). The log-variance is clamped to [-12, 8] for numerical
    safety only. That is ``pool="mean"``; the default, ``pool="spatial"``, pools over time only,
    at each of the 8 x 8 patch positions, and reads z from that flattened map (+0.8 M
    parameters), so where the fish are, and which way they move there, reaches z by a linear map
    rather than through a global average. Measured with the same 18-minute training command (one
    decoder block, windows every 5 frames): held-out real clips' BCE ratio 0.502 against 0.62 with
    the mean, and the clockwise / counterclockwise probe 0.94 against 0.81.

Decoder (reconstructs every pixel of every frame, masked or not)
    z -> one Linear to ``num_tokens * decoder_dim`` (a separate projection of z for every token
    position) + the sinusoidal positions -> ``decoder_depth`` pre-norm transformer blocks ->
    LayerNorm -> Linear to the 128 pixel logits of each tubelet -> un-patchify to [B, T, H, W].
    ``decoder="conv"`` replaces the blocks by transposed 3-D convolutions (:class:`ConvDecoder`);
    measured against the default after 8 minutes of training each under the same load, its
    real-clip reconstruction ratio was worse (0.878 against 0.815), so it is an option, not the default.

Loss
    ``total = recon + beta * kl``.

    * ``recon`` is the paper's L_R = (1/T) sum_t ||o_t - o^_t||^2 with its normalisation kept: the
      per-pixel loss is **summed over the H x W pixels of a frame and averaged over the T frames**
      (and over the batch). By default the per-pixel loss is the binary cross-entropy with logits
      (``recon_loss="bce"``), the Bernoulli likelihood of a binary silhouette; the paper's formula
      is a squared error, available as ``recon_loss="mse"`` (on the sigmoid probabilities).
      ``pos_weight`` (default 1, i.e. none) multiplies the BCE of foreground pixels; > 1 helps
      when fish cover a very small share of the frame.
    * ``kl`` is the paper's D_KL = 1/2 sum_j (mu_j^2 + sigma_j^2 - log sigma_j^2 - 1) **summed over
      the J = 100 latent dims and averaged over the batch**.

    These two normalisations set the balance with beta = 0.5. Averaging L_R over pixels instead
    (``recon_reduction="pixel_mean"``, kept for experiments; not measured here) makes the whole
    reconstruction term about 0.1 while every nat of information in z costs 0.5, which pushes the
    posterior towards the prior (few active dimensions). With the per-frame sum a 64 x 64 frame is
    worth 4,096 pixel terms and z carries the motion.

    The loss dict also reports ``recon_bce`` and ``recon_mse`` (per-pixel means, the numbers to
    compare with a baseline) and ``active_dims`` (dims of this batch with mean KL > 0.01).

Default size (:class:`MVAEConfig`), chosen for a 2-core CPU
    embed 64, depth 2, 2 heads (head dim 32), MLP ratio 2; decoder 64 wide x 2 blocks; 3.0 M
    parameters with the spatial pool (2.2 M with the mean pool), ~0.1 GFLOP per clip through the
    encoder (320 tokens; attention over 320 tokens is half of it). Encoding does not run the decoder.
    The size suggested in the brief (embed 128, depth 4, 4 heads) costs ~0.7 GFLOP per clip, about
    seven times more, and the imitation stage encodes every simulated clip of every PPO rollout. A
    GPU run can use a larger config through ``--config-json``. Measured speeds, the choice of the
    second decoder block and the synthetic-clip checks: docs/mvae.md.

Initialisation
    The log-variance head starts at -4 (sigma = e^-2), so from the first step the decoder sees the
    encoder's signal rather than prior noise and learns to use z (with a near-zero mean head the
    tiny-model direction probe stayed near chance after 150 steps). The pixel-logit bias starts at
    the training foreground rate (:meth:`MaskedVideoAutoEncoder.set_output_bias`).
"""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from ..errors import UserError
from ..precision import resolve

LOGVAR_MIN, LOGVAR_MAX = -12.0, 8.0
ACTIVE_KL_THRESHOLD = 0.01
INIT_LOGVAR = -4.0


@dataclasses.dataclass(frozen=True)
class MVAEConfig:
    """Shape and size of an MVAE; see the module docstring for the reasons behind the defaults."""

    frames: int = 10
    height: int = 64
    width: int = 64
    tubelet: int = 2  # frames per token
    patch: int = 8  # pixels per token side
    embed_dim: int = 64
    depth: int = 2
    heads: int = 2
    mlp_ratio: float = 2.0
    latent_dim: int = 100
    mask_ratio: float = 0.5
    beta: float = 0.5
    decoder_dim: int = 64
    decoder_depth: int = 2
    decoder_heads: int = 2
    decoder: str = "transformer"  # "transformer" (token blocks) or "conv" (transposed 3-D convolutions)
    pool: str = "spatial"  # "spatial": mean over time per patch position, kept in place; or "mean" over tokens
    recon_loss: str = "bce"  # "bce" (default) or "mse" (the paper's formula)
    recon_reduction: str = "frame_sum"  # "frame_sum" (the paper's L_R) or "pixel_mean"
    pos_weight: float = 1.0  # BCE weight of foreground pixels (1 = plain BCE)

    def __post_init__(self):
        problems = []
        for name in ("frames", "height", "width", "tubelet", "patch", "embed_dim", "depth", "heads",
                     "latent_dim", "decoder_dim", "decoder_heads"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                problems.append(f"{name} must be a positive integer (got {value!r})")
        if not isinstance(self.decoder_depth, int) or self.decoder_depth < 0:
            problems.append(f"decoder_depth must be an integer >= 0 (got {self.decoder_depth!r})")
        if not problems:
            if self.frames % self.tubelet:
                problems.append(f"frames {self.frames} is not a multiple of tubelet {self.tubelet}")
            if self.height % self.patch or self.width % self.patch:
                problems.append(f"{self.height} x {self.width} is not a multiple of patch {self.patch}")
            if self.embed_dim % self.heads:
                problems.append(f"embed_dim {self.embed_dim} is not a multiple of heads {self.heads}")
            if self.decoder_dim % self.decoder_heads:
                problems.append(f"decoder_dim {self.decoder_dim} is not a multiple of decoder_heads "
                                f"{self.decoder_heads}")
        if not (0.0 <= float(self.mask_ratio) < 1.0):
            problems.append(f"mask_ratio must be in [0, 1) (got {self.mask_ratio!r})")
        if not (float(self.beta) >= 0.0 and math.isfinite(self.beta)):
            problems.append(f"beta must be >= 0 (got {self.beta!r})")
        if not (float(self.mlp_ratio) > 0):
            problems.append(f"mlp_ratio must be > 0 (got {self.mlp_ratio!r})")
        if not (float(self.pos_weight) > 0 and math.isfinite(self.pos_weight)):
            problems.append(f"pos_weight must be > 0 (got {self.pos_weight!r})")
        if self.pool not in ("mean", "spatial"):
            problems.append(f"pool must be 'mean' or 'spatial' (got {self.pool!r})")
        if self.decoder not in ("transformer", "conv"):
            problems.append(f"decoder must be 'transformer' or 'conv' (got {self.decoder!r})")
        elif self.decoder == "conv" and (self.patch & (self.patch - 1) or self.decoder_dim < 2 ** (
                self.patch.bit_length() - 1)):
            problems.append(f"a conv decoder needs patch a power of 2 and decoder_dim >= patch "
                            f"(got patch {self.patch}, decoder_dim {self.decoder_dim})")
        if self.recon_loss not in ("bce", "mse"):
            problems.append(f"recon_loss must be 'bce' or 'mse' (got {self.recon_loss!r})")
        if self.recon_reduction not in ("frame_sum", "pixel_mean"):
            problems.append(f"recon_reduction must be 'frame_sum' or 'pixel_mean' (got {self.recon_reduction!r})")
        if problems:
            raise UserError("bad MVAE config: " + "; ".join(problems))

    @property
    def grid(self) -> tuple[int, int, int]:
        """Tokens along t, y, x."""
        return self.frames // self.tubelet, self.height // self.patch, self.width // self.patch

    @property
    def num_tokens(self) -> int:
        gt, gh, gw = self.grid
        return gt * gh * gw

    @property
    def patch_dim(self) -> int:
        return self.tubelet * self.patch * self.patch

    @property
    def pooled_dim(self) -> int:
        """Width of the pooled encoder output that the latent head reads (see ``pool``)."""
        _, gh, gw = self.grid
        return self.embed_dim * (gh * gw if self.pool == "spatial" else 1)

    @property
    def num_masked(self) -> int:
        """Tokens removed from every training clip."""
        return int(round(self.num_tokens * self.mask_ratio))

    @property
    def clip_shape(self) -> tuple[int, int, int]:
        return self.frames, self.height, self.width

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "MVAEConfig":
        """Build a config from a dict (JSON); unknown keys or bad values are a UserError. A
        stored config without "pool" predates that field: its model pooled by the mean."""
        if not isinstance(data, dict):
            raise UserError(f"an MVAE config must be a JSON object, got {type(data).__name__}")
        data = {"pool": "mean", **data}
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise UserError(f"unknown MVAE config keys {unknown}; known keys: {sorted(known)}")
        try:
            return cls(**data)
        except TypeError as exc:
            raise UserError(f"bad MVAE config: {exc}") from exc

    @classmethod
    def from_json(cls, text: str, base: "MVAEConfig | None" = None) -> "MVAEConfig":
        """Parse a JSON object of overrides on top of ``base`` (default: the defaults)."""
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise UserError(f"MVAE config is not valid JSON ({exc.msg} at column {exc.colno})") from exc
        merged = (base or cls()).to_dict()
        if not isinstance(data, dict):
            raise UserError("MVAE config JSON must be an object such as {\"embed_dim\": 64}")
        merged.update(data)
        return cls.from_dict(merged)


# ---------------------------------------------------------------------------------------------
# building blocks


def sincos_1d(n: int, dim: int) -> torch.Tensor:
    """[n, dim] sinusoidal embedding of positions 0..n-1 (dim even)."""
    half = dim // 2
    freq = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float64) / max(half, 1))
    angle = torch.arange(n, dtype=torch.float64)[:, None] * freq[None, :]
    emb = torch.cat([torch.sin(angle), torch.cos(angle)], dim=1)
    if emb.shape[1] < dim:
        emb = torch.cat([emb, torch.zeros(n, dim - emb.shape[1], dtype=torch.float64)], dim=1)
    return emb


def sincos_3d(grid: tuple[int, int, int], dim: int) -> torch.Tensor:
    """[gt * gh * gw, dim] fixed positional embedding, separable in t, y, x (order t, y, x)."""
    gt, gh, gw = grid
    dt = 2 * ((dim // 3) // 2)
    dy = 2 * ((dim - dt) // 4)
    dx = dim - dt - dy
    et = sincos_1d(gt, dt)[:, None, None, :].expand(gt, gh, gw, dt)
    ey = sincos_1d(gh, dy)[None, :, None, :].expand(gt, gh, gw, dy)
    ex = sincos_1d(gw, dx)[None, None, :, :].expand(gt, gh, gw, dx)
    return torch.cat([et, ey, ex], dim=-1).reshape(gt * gh * gw, dim).float()


class Block(nn.Module):
    """Pre-norm transformer block: x + MHSA(LN(x)), then x + MLP(LN(x))."""

    def __init__(self, dim: int, heads: int, mlp_ratio: float):
        super().__init__()
        self.heads = heads
        self.norm1 = nn.LayerNorm(dim)
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)
        self.norm2 = nn.LayerNorm(dim)
        hidden = max(1, int(round(dim * mlp_ratio)))
        self.fc1 = nn.Linear(dim, hidden)
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        qkv = self.qkv(self.norm1(x)).reshape(b, n, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        att = F.scaled_dot_product_attention(qkv[0], qkv[1], qkv[2])
        x = x + self.proj(att.transpose(1, 2).reshape(b, n, d))
        return x + self.fc2(F.gelu(self.fc1(self.norm2(x))))


class ConvDecoder(nn.Module):
    """Token grid [B, N, C] -> pixel logits [B, T, H, W] by transposed 3-D convolutions: each
    stage doubles the resolution in y and x and halves the channels (log2(patch) stages, kernel 3
    in time so neighbouring tubelets mix), then one layer spreads each tubelet over its frames."""

    def __init__(self, cfg: "MVAEConfig"):
        super().__init__()
        self.cfg = cfg
        layers: list[nn.Module] = []
        c = cfg.decoder_dim
        for _ in range(cfg.patch.bit_length() - 1):
            layers += [nn.ConvTranspose3d(c, c // 2, (3, 4, 4), (1, 2, 2), (1, 1, 1)), nn.GELU()]
            c //= 2
        self.up = nn.Sequential(*layers)
        self.out = nn.ConvTranspose3d(c, 1, (cfg.tubelet, 3, 3), (cfg.tubelet, 1, 1), (0, 1, 1))

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        gt, gh, gw = self.cfg.grid
        x = tokens.transpose(1, 2).reshape(tokens.shape[0], -1, gt, gh, gw)
        return self.out(self.up(x))[:, 0]


def kl_per_dim(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, exp(logvar)) || N(0, 1)) of every latent dimension: 1/2 (mu^2 + sigma^2 - log sigma^2 - 1)."""
    mu, logvar = mu.float(), logvar.float()  # float32 even under bfloat16 autocast
    return 0.5 * (mu.square() + logvar.exp() - logvar - 1.0)


def _as_tensor(clips) -> torch.Tensor:
    if isinstance(clips, torch.Tensor):
        return clips.float()
    return torch.from_numpy(np.ascontiguousarray(clips)).float()


class MaskedVideoAutoEncoder(nn.Module):
    """MVAE on binary clips [B, T, H, W] (float in {0, 1}); see the module docstring."""

    def __init__(self, config: MVAEConfig | None = None):
        super().__init__()
        self.config = cfg = config or MVAEConfig()
        d, dd, n = cfg.embed_dim, cfg.decoder_dim, cfg.num_tokens
        self.patch_embed = nn.Linear(cfg.patch_dim, d)
        self.register_buffer("pos_enc", sincos_3d(cfg.grid, d), persistent=False)
        self.blocks = nn.ModuleList(Block(d, cfg.heads, cfg.mlp_ratio) for _ in range(cfg.depth))
        self.norm = nn.LayerNorm(d)
        self.to_latent = nn.Linear(cfg.pooled_dim, 2 * cfg.latent_dim)
        self.from_latent = nn.Linear(cfg.latent_dim, n * dd)
        self.register_buffer("pos_dec", sincos_3d(cfg.grid, dd), persistent=False)
        if cfg.decoder == "conv":
            self.conv_decoder = ConvDecoder(cfg)
        else:
            self.dec_blocks = nn.ModuleList(Block(dd, cfg.decoder_heads, cfg.mlp_ratio)
                                            for _ in range(cfg.decoder_depth))
            self.dec_norm = nn.LayerNorm(dd)
            self.to_pixels = nn.Linear(dd, cfg.patch_dim)
        self._init_weights()

    def _init_weights(self) -> None:
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)
        # a narrow posterior at the start (sigma = e^-2): the decoder sees the encoder's signal rather
        # than prior noise from step 1, so z is used early instead of being learned around (measured:
        # a near-zero initial head left the direction probe at chance after 150 tiny-model steps)
        with torch.no_grad():
            self.to_latent.bias[self.config.latent_dim:] = INIT_LOGVAR
        nn.init.normal_(self.from_latent.weight, std=1.0 / math.sqrt(self.config.latent_dim))

    def set_output_bias(self, foreground_rate: float) -> None:
        """Start the decoder at the data's foreground rate (logit of the mean pixel), not at 0.5."""
        p = float(np.clip(foreground_rate, 1e-4, 1 - 1e-4))
        out = self.conv_decoder.out if self.config.decoder == "conv" else self.to_pixels
        with torch.no_grad():
            out.bias.fill_(math.log(p / (1 - p)))

    # -- tokens -------------------------------------------------------------------------------

    def patchify(self, clips: torch.Tensor) -> torch.Tensor:
        """[B, T, H, W] -> [B, N, tubelet * patch * patch], tokens in t, y, x order."""
        cfg = self.config
        gt, gh, gw = cfg.grid
        b = clips.shape[0]
        x = clips.reshape(b, gt, cfg.tubelet, gh, cfg.patch, gw, cfg.patch)
        return x.permute(0, 1, 3, 5, 2, 4, 6).reshape(b, gt * gh * gw, cfg.patch_dim)

    def unpatchify(self, tokens: torch.Tensor) -> torch.Tensor:
        """Inverse of :meth:`patchify`."""
        cfg = self.config
        gt, gh, gw = cfg.grid
        b = tokens.shape[0]
        x = tokens.reshape(b, gt, gh, gw, cfg.tubelet, cfg.patch, cfg.patch)
        return x.permute(0, 1, 4, 2, 5, 3, 6).reshape(b, cfg.frames, cfg.height, cfg.width)

    def random_mask(self, batch: int, generator: torch.Generator | None = None,
                    device: torch.device | str = "cpu") -> torch.Tensor:
        """Bool [B, N], True = masked; exactly ``config.num_masked`` tokens per clip."""
        n = self.config.num_tokens
        noise = torch.rand(batch, n, generator=generator, device=device)
        order = noise.argsort(dim=1)
        mask = torch.zeros(batch, n, dtype=torch.bool, device=device)
        mask.scatter_(1, order[:, : self.config.num_masked], True)
        return mask

    def mask_pixels(self, mask: torch.Tensor) -> torch.Tensor:
        """Token mask [B, N] -> pixel mask [B, T, H, W] (True = hidden from the encoder)."""
        cfg = self.config
        tok = mask[:, :, None].expand(-1, -1, cfg.patch_dim).float()
        return self.unpatchify(tok) > 0.5

    # -- networks -----------------------------------------------------------------------------

    def _check(self, clips: torch.Tensor) -> None:
        if clips.ndim != 4 or tuple(clips.shape[1:]) != self.config.clip_shape:
            t, h, w = self.config.clip_shape
            raise UserError(f"clips have shape {tuple(clips.shape)}; this MVAE takes [N, {t}, {h}, {w}]")

    def encode_stats(self, clips: torch.Tensor, mask: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and log-variance [B, J]; ``mask`` [B, N] (True = dropped, same count per clip) or None."""
        self._check(clips)
        x = self.patch_embed(self.patchify(clips)) + self.pos_enc
        b, n, d = x.shape
        idx = None
        if mask is not None:
            keep = n - int(mask[0].sum())
            # stable order of the visible tokens (positions are in the embeddings anyway)
            idx = (~mask).float().argsort(dim=1, descending=True, stable=True)[:, :keep]
            x = x.gather(1, idx[:, :, None].expand(-1, -1, d))
        for blk in self.blocks:
            x = blk(x)
        x = self.norm(x)
        if self.config.pool == "spatial":
            stats = self.to_latent(self._spatial_pool(x, idx).flatten(1))
        else:
            stats = self.to_latent(x.mean(dim=1))
        mu, logvar = stats.chunk(2, dim=1)
        return mu, logvar.clamp(LOGVAR_MIN, LOGVAR_MAX)

    def _spatial_pool(self, x: torch.Tensor, idx: torch.Tensor | None) -> torch.Tensor:
        """Tokens [B, K, d] (at token indices ``idx`` [B, K], or all N in order) -> [B, gh * gw, d]:
        the mean over time of the visible tokens at each patch position (0 where none is visible),
        so z is read from a map that keeps where things are."""
        _, gh, gw = self.config.grid
        b, k, d = x.shape
        where = (torch.arange(k, device=x.device).expand(b, k) if idx is None else idx) % (gh * gw)
        sums = x.new_zeros(b, gh * gw, d).scatter_add_(1, where[:, :, None].expand(-1, -1, d), x)
        counts = x.new_zeros(b, gh * gw).scatter_add_(1, where, x.new_ones(b, k))
        return sums / counts.clamp(min=1.0)[:, :, None]

    def decode_logits(self, z: torch.Tensor) -> torch.Tensor:
        """Latents [B, J] -> pixel logits [B, T, H, W] (every pixel of every frame)."""
        cfg = self.config
        x = self.from_latent(z).reshape(z.shape[0], cfg.num_tokens, cfg.decoder_dim) + self.pos_dec
        if cfg.decoder == "conv":
            return self.conv_decoder(x)
        for blk in self.dec_blocks:
            x = blk(x)
        return self.unpatchify(self.to_pixels(self.dec_norm(x)))

    def forward(self, clips: torch.Tensor, masked: bool | None = None,
                generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """Masked (training mode by default), reparameterised pass.

        Returns ``logits`` [B, T, H, W], ``mu``, ``logvar``, ``z`` [B, J] and ``mask`` [B, N] (or None).
        ``masked`` defaults to ``self.training``; z is sampled in training and the mean in eval.
        """
        clips = _as_tensor(clips)
        masked = self.training if masked is None else masked
        mask = self.random_mask(clips.shape[0], generator, clips.device) if masked and self.config.num_masked else None
        mu, logvar = self.encode_stats(clips, mask)
        if self.training:
            eps = torch.randn(mu.shape, generator=generator, device=mu.device)
            z = mu + eps * (0.5 * logvar).exp()
        else:
            z = mu
        return {"logits": self.decode_logits(z), "mu": mu, "logvar": logvar, "z": z, "mask": mask}

    def loss(self, clips, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """``total = recon + beta * kl`` of one batch (masked and sampled when in training mode).

        Keys: total, recon (L_R, see the module docstring for its normalisation), kl (summed over
        dims, mean over clips), recon_bce and recon_mse (per-pixel means), active_dims (dims of
        this batch with mean KL > 0.01; an int tensor), mask_fraction.
        """
        cfg = self.config
        clips = _as_tensor(clips)
        out = self(clips, generator=generator)
        logits = out["logits"]
        weight = None
        if cfg.pos_weight != 1.0:
            weight = torch.tensor(cfg.pos_weight, dtype=logits.dtype)
        bce = F.binary_cross_entropy_with_logits(logits, clips, reduction="none", pos_weight=weight)
        prob = torch.sigmoid(logits)
        se = (prob - clips).square()
        per_pixel = bce if cfg.recon_loss == "bce" else se
        if cfg.recon_reduction == "frame_sum":
            recon = per_pixel.sum(dim=(2, 3)).mean()
        else:
            recon = per_pixel.mean()
        kl_dims = kl_per_dim(out["mu"], out["logvar"])
        kl = kl_dims.sum(dim=1).mean()
        total = recon + cfg.beta * kl
        with torch.no_grad():
            active = (kl_dims.mean(dim=0) > ACTIVE_KL_THRESHOLD).sum()
            plain_bce = bce if cfg.pos_weight == 1.0 else F.binary_cross_entropy_with_logits(logits, clips, reduction="none")
            mask_fraction = (out["mask"].float().mean() if out["mask"] is not None
                             else torch.zeros(()))
        return {"total": total, "recon": recon, "kl": kl, "recon_bce": plain_bce.mean().detach(),
                "recon_mse": se.mean().detach(), "active_dims": active, "mask_fraction": mask_fraction}

    # -- inference ----------------------------------------------------------------------------

    def _batched(self, fn, data, batch_size: int, precision: str = "float32"):
        was_training = self.training
        self.eval()
        torch_in = isinstance(data, torch.Tensor)
        half = resolve(precision, len(data), BF16_MIN_CLIPS) == "bfloat16"
        try:
            outs = []
            with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=half):
                for i in range(0, len(data), batch_size):
                    outs.append(fn(_as_tensor(data[i:i + batch_size])).float())
                result = torch.cat(outs) if outs else None
        finally:
            self.train(was_training)
        if result is None:
            raise UserError("nothing to encode: no clips were given")
        return result.clone() if torch_in else result.numpy()

    def encode(self, clips, batch_size: int = 256, precision: str = "float32"):
        """Deterministic implicit states: the posterior mean of unmasked clips, eval mode, no grad.

        ``clips``: [N, T, H, W] numpy (bool or float) or torch. Returns float32 [N, J], a numpy
        array for numpy input and a tensor for tensor input. The model's train/eval mode is kept.
        ``precision`` "bfloat16" (or "auto" on a CPU with native bfloat16) runs under bfloat16
        autocast, faster on such CPUs (docs/mvae.md), with latents within 0.5 % (``cbil_taichi/precision.py``).
        """
        return self._batched(lambda x: self.encode_stats(x)[0], clips, batch_size, precision)

    def encode_with_logvar(self, clips, batch_size: int = 256, precision: str = "float32"):
        """Like :meth:`encode` but [N, 2J]: mean and log-variance side by side."""
        return self._batched(lambda x: torch.cat(self.encode_stats(x), dim=1), clips, batch_size, precision)

    def decode(self, z, batch_size: int = 256):
        """Latents [N, J] -> pixel probabilities [N, T, H, W] in [0, 1] (numpy in, numpy out)."""
        if isinstance(z, np.ndarray) and (z.ndim != 2 or z.shape[1] != self.config.latent_dim):
            raise UserError(f"latents have shape {z.shape}; this MVAE takes [N, {self.config.latent_dim}]")
        return self._batched(lambda x: torch.sigmoid(self.decode_logits(x)), z, batch_size)


BF16_MIN_CLIPS = 64
"""Below this many clips "auto" encodes in float32."""


def active_dimensions(model: MaskedVideoAutoEncoder, clips, threshold: float = ACTIVE_KL_THRESHOLD,
                      batch_size: int = 256) -> int:
    """Latent dims whose KL to the prior, averaged over ``clips`` (unmasked, eval), exceeds ``threshold``."""
    stats = torch.as_tensor(model.encode_with_logvar(clips, batch_size))
    j = model.config.latent_dim
    kl = kl_per_dim(stats[:, :j], stats[:, j:]).mean(dim=0)
    return int((kl > threshold).sum())


def active_units(model: MaskedVideoAutoEncoder, clips, threshold: float = ACTIVE_KL_THRESHOLD,
                 batch_size: int = 256) -> int:
    """Latent dims whose posterior mean varies over ``clips`` (variance > ``threshold``; Burda et al. 2016).

    A stricter companion of :func:`active_dimensions`: a dim whose mean is constant but whose
    posterior is narrower than the prior has KL > 0 without carrying information about the clip.
    """
    mu = np.asarray(model.encode(clips, batch_size))
    return int((mu.var(axis=0) > threshold).sum())
