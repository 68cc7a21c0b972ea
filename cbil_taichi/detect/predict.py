"""A detector on clips of footage: resize to the detector's scale, normalise, pad, run, decode, and boxes back in
the footage's pixels."""

from __future__ import annotations

import cv2
import numpy as np
import torch

from .decode import decode
from .model import Detector, normalise, pad_input


def input_scale(detector: Detector, body_length_px: float | None = None) -> float:
    """Footage px -> network-input px: the detector's input body length over the footage's (by default the body
    length of the footage it was trained on)."""
    footage = detector.train_body_length_px if body_length_px is None else float(body_length_px)
    return detector.config.input_body_length_px / footage


def resize_clips(clips: np.ndarray, scale: float) -> np.ndarray:
    """uint8 [B, K, H, W] clips resized by ``scale`` (area-averaged when shrinking)."""
    if abs(scale - 1.0) < 1e-9:
        return clips
    b, k, h, w = clips.shape
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    return np.stack([[cv2.resize(f, size, interpolation=interp) for f in clip] for clip in clips])


def predict(detector: Detector, clips: np.ndarray, scale: float, threshold: float = 0.05) -> list[dict]:
    """Detections per clip of uint8 ``clips`` [B, K, H, W]: ``boxes`` [n, 4] (x, y, w, h, footage px, inside the
    frame), ``scores``, ``classes`` (0-based into ``detector.config.classes``)."""
    clips = np.asarray(clips)
    return predict_resized(detector, resize_clips(clips, scale), (clips.shape[-1], clips.shape[-2]), threshold)


@torch.no_grad()
def predict_resized(detector: Detector, small: np.ndarray, footage_size: tuple[int, int],
                    threshold: float = 0.05) -> list[dict]:
    """:func:`predict` of clips already resized (by :func:`resize_clips`) from frames of ``footage_size``
    (width, height)."""
    w, h = footage_size
    sx, sy = small.shape[-1] / w, small.shape[-2] / h  # the rounding of the resize, per axis
    x = pad_input(torch.from_numpy(normalise(small)))
    found = decode(detector.model(x), detector.config.input_body_length_px, threshold)
    for d in found:
        b = d["boxes"]
        b[:, [0, 2]] /= sx
        b[:, [1, 3]] /= sy
        x0, y0 = np.clip(b[:, 0], 0, w), np.clip(b[:, 1], 0, h)
        x1, y1 = np.clip(b[:, 0] + b[:, 2], 0, w), np.clip(b[:, 1] + b[:, 3], 0, h)
        d["boxes"] = np.stack([x0, y0, x1 - x0, y1 - y0], axis=1)
    return found


def detect_frames(detector: Detector, source, scale: float, every: int = 1, threshold: float = 0.05,
                  max_frames: int | None = None):
    """(t, frame t, its detections) for every ``every``-th frame of a :class:`inputs.FrameSource`, each frame's
    clip of K frames spaced as the detector's dataset (inputs.py)."""
    from .inputs import frame_step, iter_clips, iter_frames

    step = frame_step(detector.frame_interval_s, source.fps)

    def shrink(frame):
        return resize_clips(frame[None, None], scale)[0, 0]

    for t, clip, frame in iter_clips(iter_frames(source, max_frames), detector.config.frames, step, every, shrink):
        yield t, frame, predict_resized(detector, clip[None], (source.width, source.height), threshold)[0]
