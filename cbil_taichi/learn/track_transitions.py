"""Reference transitions of long track references: the pieces of a scene's training files, drawn and encoded
in chunks, with the latents cached on disk.

A piece (:class:`~cbil_taichi.video.track_reference.TrackPiece`) is resampled to the simulation's 30 fps by
interpolation (a 15 fps trial shows no pose twice), then cut into pairs of consecutive T-frame clips
(z_t, z_t+T) starting every ``stride`` frames, under each of the scene's symmetries. One 31-minute trial at
every start with 8 symmetric copies would be about 18 GB of clips; here the frames are drawn ``CHUNK_FRAMES``
at a time, and only the latents are kept.

The cache: ``$CBIL_CACHE_DIR/latents`` (default ``~/.cache/cbil-taichi/latents``), one file pair per piece in
the project's weights format, named by the SHA-256 of (file SHA-256, the piece's frames, the scene, the MVAE's
SHA-256, fps, stride, clip length): a changed file, scene or MVAE misses it, so a second training on the same
references starts in seconds. Motion features (``--style-input latents+motion``) are not cached: they take a
second a trial.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from pathlib import Path

import numpy as np

from ..video.windows import TARGET_FPS
from ..weights import read_weights, write_weights

CACHE_FORMAT = "cbil-latent-cache"
CACHE_VERSION = 1
CHUNK_FRAMES = 2000
DEFAULT_STRIDE = 10


def cache_dir() -> Path:
    """Where the latent cache lives."""
    root = os.environ.get("CBIL_CACHE_DIR")
    return (Path(root) if root else Path.home() / ".cache" / "cbil-taichi") / "latents"


def cache_key(piece, scene, mvae_sha256: str, stride: int, clip_frames: int) -> str:
    """The cache name of a piece's transitions (see the module notes)."""
    scene_fields = {k: v for k, v in dataclasses.asdict(scene).items() if k != "description"}
    # the training collision rule changes no drawn frame
    scene_fields["cage"] = {k: v for k, v in scene_fields["cage"].items() if k != "glancing_deg"}
    text = json.dumps({"file": piece.sha256, "start": piece.tracks.start_frame, "frames": piece.tracks.num_frames,
                       "source_fps": piece.tracks.fps, "scene": scene_fields, "mvae": mvae_sha256,
                       "fps": TARGET_FPS, "stride": int(stride), "T": int(clip_frames)},
                      sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def clip_pairs(num_frames: int, t: int, stride: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(clip starts, index of each pair's first clip, of its second) for pairs (s, s + t) starting every
    ``stride`` frames of ``num_frames``: the row order of a piece's transitions."""
    starts = np.arange(0, num_frames - 2 * t + 1, int(stride))
    clip_starts = np.unique(np.concatenate([starts, starts + t]))
    return clip_starts, np.searchsorted(clip_starts, starts), np.searchsorted(clip_starts, starts + t)


def encode_piece(piece, scene, mvae, stride: int = DEFAULT_STRIDE) -> np.ndarray:
    """Transitions [P * copies, 2 * latent] of one piece (no cache)."""
    from ..video.reference import draw_tracks
    from ..video.symmetry import symmetric_copies

    t = int(mvae.config.clip_shape[0])
    tracks = piece.tracks.resample(TARGET_FPS)
    clip_starts, first, second = clip_pairs(tracks.num_frames, t, stride)
    if len(first) == 0:
        return np.zeros((0, 2 * mvae.config.latent_dim), np.float32)
    z = None
    per_chunk = max(1, CHUNK_FRAMES // max(int(stride), 1))
    for c in range(0, len(clip_starts), per_chunk):
        chunk = clip_starts[c:c + per_chunk]
        a, b = int(chunk[0]), int(chunk[-1]) + t
        frames = draw_tracks(tracks.slice(a, b), scene, f"{piece.file} frames {a}-{b}")
        clips = frames[(chunk - a)[:, None] + np.arange(t)[None, :]]
        copies = symmetric_copies(clips, scene)
        if z is None:
            z = np.zeros((len(copies), len(clip_starts), mvae.config.latent_dim), np.float32)
        for k, copy in enumerate(copies):
            z[k, c:c + len(chunk)] = mvae.encode(copy.astype(np.float32))
    return np.concatenate([np.concatenate([zk[first], zk[second]], axis=1) for zk in z]).astype(np.float32)


def piece_transitions(piece, scene, mvae, mvae_sha256: str, stride: int = DEFAULT_STRIDE,
                      use_cache: bool = True) -> tuple[np.ndarray, bool]:
    """(transitions, whether they came from the cache) of one piece."""
    t = int(mvae.config.clip_shape[0])
    path = cache_dir() / cache_key(piece, scene, mvae_sha256, stride, t)
    if use_cache and path.with_suffix(".npz").is_file():
        arrays, _ = read_weights(path, format=CACHE_FORMAT, version=CACHE_VERSION, what="latent cache",
                                 fix="delete it; it is rebuilt on the next run")
        return arrays["transitions"], True
    trans = encode_piece(piece, scene, mvae, stride)
    if use_cache:
        write_weights(path, {"transitions": trans},
                      {"file": piece.file, "file_sha256": piece.sha256, "start_frame": piece.tracks.start_frame,
                       "frames": piece.tracks.num_frames, "scene": scene.name, "mvae_sha256": mvae_sha256,
                       "stride": int(stride), "T": t}, format=CACHE_FORMAT, version=CACHE_VERSION)
    return trans, False


def piece_motion(piece, scene, clip_frames: int, stride: int = DEFAULT_STRIDE) -> np.ndarray:
    """Motion parts [P, PAIR_WIDTH] of one piece's transitions, for one copy (the features are the same under every
    symmetry of the tank): rows in the order of :func:`encode_piece`'s first copy."""
    from .motion_features import PAIR_WIDTH, clip_motion_features, motion_pair_features

    t = int(clip_frames)
    tracks = piece.tracks.resample(TARGET_FPS)
    clip_starts, first, second = clip_pairs(tracks.num_frames, t, stride)
    if len(first) == 0:
        return np.zeros((0, PAIR_WIDTH), np.float32)
    world = scene.px_to_world(tracks.positions + 0.5)
    windows = world[clip_starts[:, None] + np.arange(t)[None, :]]
    features = clip_motion_features(windows, TARGET_FPS, float(scene.species_config.body_length), scene.cage)
    return motion_pair_features(features, first, second)
