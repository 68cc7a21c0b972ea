"""Ground-truth boxes of a real tracked video (idtracker.ai's test_B), made from the tracks alone, never from the
segmentation that the baseline uses.

Each fish is an ellipse of the scene's body length and the body width below, centred a little behind its tracked
point, along the heading of the track's velocity; its axis-aligned box is the exact box of that ellipse
(half-sizes ``sqrt((L/2 cos a)^2 + (W/2 sin a)^2)`` and ``sqrt((L/2 sin a)^2 + (W/2 cos a)^2)``). An ellipse, not a
rectangle: a fish's outline reaches farthest along its axis (snout and tail tip), so a rectangle's corners
overstate a turned fish's box by up to W / sqrt(2).

Body measurements on test_B (benchmarks/measure_zebrafish_body.py: darkness profiles against the temporal-median
background across and along 49 lone, swimming fish in 12 frames, no segmentation): full width at half the
peak darkness 9.0 px (interquartile 8.5-9.2) = 0.155 body lengths; length at half darkness 57 px (the track
file's body length is 58); the body's half-darkness centre lies 6.5 px (0.11 BL) behind the tracked point
(idtracker.ai tracks the blob's centroid, which the wide, dark head pulls forward).

Headings come from the velocity over +-``HEADING_FRAMES`` frames; where the fish moves slower than
``MIN_SPEED_BL_S`` (resting: no reliable heading) the nearest reliable heading of the same fish is kept. Frames
where any fish's position is missing are left out of the evaluation (their ground truth is incomplete).
"""

from __future__ import annotations

import numpy as np

from .isolation import DISTANCE_BL, MIN_SECONDS, isolated_mask

BODY_WIDTH_BL = 0.155
CENTRE_BEHIND_BL = 0.11
HEADING_FRAMES = 3
MIN_SPEED_BL_S = 0.5


def headings(tracks: np.ndarray, fps: float, body_length_px: float, frames: int = HEADING_FRAMES,
             min_speed_bl_s: float = MIN_SPEED_BL_S) -> np.ndarray:
    """float [F, N] heading angles (radians, image axes: x right, y down) from the velocity over +-``frames``
    frames; slow or missing stretches take the nearest reliable heading of the same fish (0 where none is)."""
    tracks = np.asarray(tracks, float)
    f = len(tracks)
    lo, hi = np.clip(np.arange(f) - frames, 0, f - 1), np.clip(np.arange(f) + frames, 0, f - 1)
    v = (tracks[hi] - tracks[lo]) / np.maximum(hi - lo, 1)[:, None, None]
    speed = np.linalg.norm(v, axis=-1) * fps / body_length_px
    angle = np.arctan2(v[..., 1], v[..., 0])
    ok = np.isfinite(speed) & (speed >= min_speed_bl_s)
    out = np.zeros(angle.shape)
    for i in range(angle.shape[1]):
        good = np.nonzero(ok[:, i])[0]
        if len(good):
            nearest = good[np.abs(np.arange(f)[:, None] - good[None]).argmin(axis=1)]
            out[:, i] = angle[nearest, i]
    return out


def ellipse_box(x: np.ndarray, y: np.ndarray, heading: np.ndarray, length: float, width: float) -> np.ndarray:
    """float [..., 4] boxes (x, y, w, h) of ellipses centred at (x, y) with axes ``length`` along ``heading``
    and ``width`` across."""
    c, s = np.abs(np.cos(heading)), np.abs(np.sin(heading))
    a, b = length / 2.0, width / 2.0
    hx, hy = np.sqrt((a * c) ** 2 + (b * s) ** 2), np.sqrt((a * s) ** 2 + (b * c) ** 2)
    return np.stack([x - hx, y - hy, 2 * hx, 2 * hy], axis=-1)


def clip_boxes(boxes: np.ndarray, width: int, height: int) -> np.ndarray:
    """Boxes (x, y, w, h) cut to the image [0, width] x [0, height]."""
    x0, y0 = np.clip(boxes[..., 0], 0, width), np.clip(boxes[..., 1], 0, height)
    x1 = np.clip(boxes[..., 0] + boxes[..., 2], 0, width)
    y1 = np.clip(boxes[..., 1] + boxes[..., 3], 0, height)
    return np.stack([x0, y0, x1 - x0, y1 - y0], axis=-1)


def fish_boxes(tracks: np.ndarray, fps: float, body_length_px: float, frame_size: tuple[int, int],
               width_bl: float = BODY_WIDTH_BL, behind_bl: float = CENTRE_BEHIND_BL) -> np.ndarray:
    """float [F, N, 4]: every tracked fish's box (x, y, w, h, px, inside the frame; NaN where missing)."""
    tracks = np.asarray(tracks, float)
    a = headings(tracks, fps, body_length_px)
    cx = tracks[..., 0] - behind_bl * body_length_px * np.cos(a)
    cy = tracks[..., 1] - behind_bl * body_length_px * np.sin(a)
    boxes = ellipse_box(cx, cy, a, body_length_px, width_bl * body_length_px)
    return clip_boxes(boxes, *frame_size)


def real_ground_truth(tracks: np.ndarray, fps: float, body_length_px: float, frame_size: tuple[int, int],
                      every: int = 10, categories=("normal", "isolated"), width_bl: float = BODY_WIDTH_BL,
                      behind_bl: float = CENTRE_BEHIND_BL, distance_bl: float = DISTANCE_BL,
                      min_seconds: float = MIN_SECONDS) -> dict:
    """A COCO ground truth (dict) of every ``every``-th frame of a tracked video: image id = frame index, one
    box per fish, category 'isolated' where :func:`isolation.isolated_mask` says so, else 'normal'. Frames with a
    missing fish are left out and listed under ``info.excluded_frames``."""
    tracks = np.asarray(tracks, float)
    boxes = fish_boxes(tracks, fps, body_length_px, frame_size, width_bl, behind_bl)
    iso = isolated_mask(tracks, body_length_px, fps, distance_bl, min_seconds)
    cats = [{"id": k + 1, "name": name} for k, name in enumerate(categories)]
    cat_id = {c["name"]: c["id"] for c in cats}
    images, anns, excluded = [], [], []
    for f in range(0, len(tracks), every):
        if np.isnan(tracks[f]).any():
            excluded.append(f)
            continue
        images.append({"id": f, "frame": f, "width": int(frame_size[0]), "height": int(frame_size[1]),
                       "file_name": f"frame_{f:06d}"})
        for i, box in enumerate(boxes[f]):
            anns.append({"id": len(anns) + 1, "image_id": f, "track_id": i, "iscrowd": 0,
                         "category_id": cat_id["isolated" if iso[f, i] else "normal"],
                         "bbox": [float(v) for v in box], "area": float(box[2] * box[3])})
    info = {"every": every, "excluded_frames": excluded, "body_length_px": body_length_px,
            "body_width_px": width_bl * body_length_px, "centre_behind_px": behind_bl * body_length_px,
            "isolation_rule": f"nearest other fish farther than {distance_bl:g} body lengths for at least "
                              f"{min_seconds:g} s", "isolated_fish_frames": int(iso[[im['id'] for im in images]].sum())
            if images else 0}
    return {"info": info, "images": images, "annotations": anns, "categories": cats}
