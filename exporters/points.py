"""Point cache export (the "Alembic-like" cache): the AnimationCache as a compressed ``.npz``.

This is the exchange format for custom importers (``--out shot.npz``): a plain numpy ``.npz``
(zip of ``.npy`` arrays, no pickles; ``numpy.load(path)`` reads it, any zip + npy reader does too).
World: metres, seconds, radians, right-handed with +Y up (USD's default). Body frame of each
fish: +X forward (towards the head), +Y dorsal (up), +Z to the fish's right. T frames, N fish.

==================  ==============  =======================================================
array               shape, dtype    meaning
==================  ==============  =======================================================
positions           [T, N, 3] f32   world position of each fish's body centre, m
orientations        [T, N, 4] f32   unit quaternion (w, x, y, z), body frame to world
speeds              [T, N] f32      forward speed, m/s
turn_rates          [T, N] f32      yaw rate about the body +Y axis, rad/s (positive: head
                                    turns towards -Z)
ids                 [N] i32         stable fish ids (column index into the [T, N] arrays)
body_lengths        [N] f32         body length of each fish, m (scale the rig by it)
colors              [N, 3] f32      linear RGB display colour in [0, 1]
phase_offsets       [N] f32         initial swim-cycle phase of each fish, rad
extra_points/NAME   [T, M, 3] f32   optional point sets (``food``: every pellet of the shot, one row
                                    each on every frame), m; NaN rows are points hidden at that
                                    frame (a pellet before its drop, eaten or dissolved)
fps                 () f64          frames per second; frame k is at time k / fps s
                                    (frame 0 is the first frame after the preroll)
species             () str          species name (the rig to attach)
format_version      () i32          1 (``cbil_taichi.cache.CACHE_FORMAT_VERSION``)
==================  ==============  =======================================================

A shot of S seconds at F fps has T = round(S * F) frames. The simulation steps at 30 Hz and is
resampled to F (positions linearly, orientations by normalised lerp). No swim-cycle skeleton is
stored: rebuild it from speeds, turn rates and phase offsets, or export USD for the rigged fish.
``cbil_taichi.cache.AnimationCache.load_npz`` reads a cache back into Python.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from cbil_taichi.errors import UserError

if TYPE_CHECKING:
    from cbil_taichi.cache import AnimationCache


def write_point_cache(path: str | os.PathLike, cache: "AnimationCache") -> Path:
    """Write ``cache`` to ``path`` (must end in ``.npz``) atomically; read it back with ``AnimationCache.load_npz``."""
    path = Path(path)
    if path.suffix.lower() != ".npz":
        raise UserError(f"{path}: a point cache is written as .npz; use that extension")
    if not path.parent.is_dir():
        raise UserError(f"{path}: folder {path.parent} does not exist; create it first")
    return cache.save_npz(path)


def held_points(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An extra point set [T, M, 3] as every exporter writes it, one point per row on every frame (a fixed count,
    as Alembic-like caches need): (positions with each hidden (NaN) row held at its last shown place, before its
    first at its first, 0 if never shown; ``shown`` [T, M] bool)."""
    pts = np.asarray(points, np.float32)
    shown = np.all(np.isfinite(pts), axis=2)
    t = np.arange(pts.shape[0])[:, None]
    last = np.maximum.accumulate(np.where(shown, t, -1), axis=0)  # [T, M] last shown frame, or -1
    first = np.argmax(shown, axis=0)  # first shown frame (0 when never shown)
    src = np.where(last >= 0, last, first[None, :])
    out = np.take_along_axis(pts, src[:, :, None], axis=0)
    return np.where(np.isfinite(out), out, 0.0).astype(np.float32), shown
