"""Group motion features of a clip: what the discriminator sees beside the MVAE latents with
``cbil train --style-input latents+motion``.

Why: a linear probe on the MVAE's latents cannot tell real ring clips from the same tracks played 1.5x
faster (docs/ring.md, "What the MVAE sees"), so a discriminator on latents alone can reward grouping and
placement but never speed or turning, where the rule baselines and the latent-only priors are farthest
from the fish. These six numbers per clip are computed the same way from the reference's tracks (resampled
to 30 fps, in world metres) and from the simulated positions, in body lengths, and every one is unchanged
under the tank's mirror images and turns, so each symmetric copy of a reference clip shares them:

    speed          mean speed of the fish over the clip, BL/s
    speed_spread   std over the fish of each fish's mean speed, BL/s
    turning        mean |heading change| per second of fish faster than MIN_SPEED_BL, rad/s
    wall           mean distance to the nearest side wall, BL, capped at WALL_CAP_BL
    neighbour      mean distance to the nearest other fish, BL, capped at NEIGHBOUR_CAP_BL
    polarisation   mean over frames of |mean unit heading| of the moving fish

A step faster than TELEPORT_BL_S (a fish respawned after a collision in training) is not motion and is
left out of the speeds and headings. Not in the paper, whose D sees latents only.
"""

from __future__ import annotations

import numpy as np

MOTION_FEATURES = ("speed", "speed_spread", "turning", "wall", "neighbour", "polarisation")
PAIR_WIDTH = 2 * len(MOTION_FEATURES)
"""Columns a transition gains: the features of its first clip, then of its second."""
MIN_SPEED_BL = 0.5
WALL_CAP_BL = 5.0
NEIGHBOUR_CAP_BL = 10.0
TELEPORT_BL_S = 25.0


def clip_motion_features(positions: np.ndarray, fps: float, body_length: float, cage) -> np.ndarray:
    """Features [B, 6] (MOTION_FEATURES order, float32) of clips of world positions [B, T, N, 3] (metres,
    Y up, T >= 3) filmed at ``fps`` in ``cage`` (its ``side_clearance``)."""
    p = np.asarray(positions, np.float64)
    if p.ndim != 4 or p.shape[1] < 3 or p.shape[3] != 3:
        raise ValueError(f"positions must be [clips, T >= 3, fish, 3], got {p.shape}")
    b, t, n, _ = p.shape
    bl = float(body_length)
    step = np.diff(p[..., [0, 2]], axis=1)                       # [B, T-1, N, 2] horizontal motion
    v = np.linalg.norm(step, axis=-1) * fps / bl                  # BL/s
    real = np.isfinite(v) & (v < TELEPORT_BL_S)
    vv = np.where(real, v, 0.0)
    counts = real.sum(axis=1)                                     # [B, N]
    per_fish = vv.sum(axis=1) / np.maximum(counts, 1)
    has = counts > 0
    speed = np.where(has.any(1), (per_fish * has).sum(1) / np.maximum(has.sum(1), 1), 0.0)
    spread = np.sqrt(np.where(has, (per_fish - speed[:, None]) ** 2, 0.0).sum(1) / np.maximum(has.sum(1), 1))

    moving = real & (v > MIN_SPEED_BL)
    unit = step / np.maximum(np.linalg.norm(step, axis=-1, keepdims=True), 1e-12)
    unit = np.where(moving[..., None], unit, 0.0)
    cross = unit[:, 1:, :, 0] * unit[:, :-1, :, 1] - unit[:, 1:, :, 1] * unit[:, :-1, :, 0]
    dot = (unit[:, 1:] * unit[:, :-1]).sum(-1)
    both = moving[:, 1:] & moving[:, :-1]
    turn = np.abs(np.arctan2(cross, dot)) * fps
    turning = np.where(both, turn, 0.0).sum((1, 2)) / np.maximum(both.sum((1, 2)), 1)

    pol_frames = np.linalg.norm(unit.sum(2), axis=-1) / np.maximum(moving.sum(2), 1)   # [B, T-1]
    frame_ok = moving.sum(2) >= 2
    polarisation = np.where(frame_ok, pol_frames, 0.0).sum(1) / np.maximum(frame_ok.sum(1), 1)

    flat = p.reshape(-1, 3)
    wall = np.asarray(cage.side_clearance(np.nan_to_num(flat)), np.float64).reshape(b, t, n) / bl
    wall = np.where(np.isfinite(p[..., 0]), np.minimum(wall, WALL_CAP_BL), np.nan)
    wall = np.nan_to_num(np.nanmean(wall.reshape(b, -1), axis=1), nan=WALL_CAP_BL)

    if n >= 2:
        d = np.linalg.norm(p[:, :, :, None, :] - p[:, :, None, :, :], axis=-1)
        d[:, :, np.arange(n), np.arange(n)] = np.inf
        nn = np.minimum(np.nanmin(np.where(np.isfinite(d), d, np.inf), axis=-1) / bl, NEIGHBOUR_CAP_BL)
        neighbour = nn.reshape(b, -1).mean(1)
    else:
        neighbour = np.full(b, NEIGHBOUR_CAP_BL)
    return np.stack([speed, spread, turning, wall, neighbour, polarisation], axis=1).astype(np.float32)


def motion_pair_features(features: np.ndarray, first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """The motion part of transitions: features of the first and the second clip side by side [P, PAIR_WIDTH]."""
    return np.concatenate([features[first], features[second]], axis=1).astype(np.float32)
