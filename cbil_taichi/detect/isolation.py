"""The `isolated` rule on tracks, fixed before any detector output was looked at:

a fish is isolated in a frame when its nearest other fish is farther than ``distance_bl`` body lengths (4) in
every frame of a run of at least ``min_seconds`` (1 s) that contains the frame.

The same rule labels the real ground truth (tracks of the recording) and the detector-free baseline (tracks
linked from blob centroids). Missing positions (NaN) are unknown: the distance is to the nearest other fish
present in that frame, and a frame where the fish itself is missing ends its run.
"""

from __future__ import annotations

import math

import numpy as np

DISTANCE_BL = 4.0
MIN_SECONDS = 1.0


def nearest_distances(tracks: np.ndarray) -> np.ndarray:
    """float [F, N]: each fish's distance to its nearest other fish present in the frame (px; NaN where the
    fish is missing, inf where no other fish is present)."""
    tracks = np.asarray(tracks, float)
    if tracks.ndim != 3 or tracks.shape[2] != 2:
        raise ValueError(f"tracks must be [frames, fish, 2], got shape {tracks.shape}")
    d = np.linalg.norm(tracks[:, :, None, :] - tracks[:, None, :, :], axis=-1)
    n = tracks.shape[1]
    d[:, np.arange(n), np.arange(n)] = np.inf
    d = np.where(np.isnan(d), np.inf, d)
    out = d.min(axis=2) if n else np.zeros((len(tracks), 0))
    out[np.isnan(tracks[..., 0])] = np.nan
    return out


def min_run_frames(fps: float, min_seconds: float = MIN_SECONDS) -> int:
    """Frames a run must last: ``min_seconds`` at ``fps``, rounded up (28 at 28 fps)."""
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    return max(1, math.ceil(min_seconds * fps - 1e-9))


def isolated_mask(tracks: np.ndarray, body_length_px: float, fps: float, distance_bl: float = DISTANCE_BL,
                  min_seconds: float = MIN_SECONDS) -> np.ndarray:
    """bool [F, N]: the rule of the module notes on ``tracks`` [F, N, 2] (px, NaN where missing)."""
    far = nearest_distances(tracks) > distance_bl * body_length_px  # NaN compares False
    need = min_run_frames(fps, min_seconds)
    out = np.zeros_like(far)
    for i in range(far.shape[1]):
        col = far[:, i]
        start = None
        for t in range(len(col) + 1):
            if t < len(col) and col[t]:
                if start is None:
                    start = t
            elif start is not None:
                if t - start >= need:
                    out[start:t, i] = True
                start = None
    return out
