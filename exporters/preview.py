"""Quick looks at a shot without a DCC, drawn with OpenCV: top and side views with trails.

* ``.png`` (:func:`write_preview_png`): the last frame, each fish's trail over the last 2 s;
* ``.mp4`` (:func:`write_preview_video`): every frame of the shot at its fps, H.264 (exporters/video.py),
  each fish with its trail over the last 2 s drawn under it, and a frame and time counter.

Both draw the cache's extra points shown at the frame over the fish: food pellets as small brown dots,
other point sets (predators) as dark rings; and a shot's scenery under them (:class:`Scenery`: paths as blue
lines, obstacles as grey outlines).
"""

import dataclasses

import os
from pathlib import Path

import cv2
import numpy as np

from cbil_taichi.atomic import atomic_path
from cbil_taichi.errors import UserError
from cbil_taichi.rigs.skinning import quat_to_matrix

@dataclasses.dataclass(frozen=True)
class Scenery:
    """What a preview draws under the school: ``paths`` polylines [n, 3] and ``solids`` obstacle vertices [m, 3]
    (drawn as the outline of their projection in each view), world metres."""

    paths: tuple = ()
    solids: tuple = ()


def write_preview(path: str | os.PathLike, cache, cage_half_extents: tuple[float, float, float],
                  cylinder: bool = True, bottom_y: float | None = None, scenery: Scenery = Scenery()) -> Path:
    """The preview its extension asks for: .mp4 a video, anything else a PNG. ``bottom_y``: the world y of
    the volume's floor (default ``-2 * half height``: fish under a surface at y = 0; birds: 0, the ground)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".mp4":
        return write_preview_video(path, cache, cage_half_extents, cylinder, bottom_y=bottom_y, scenery=scenery)
    return write_preview_png(path, cache, cage_half_extents, cylinder, bottom_y=bottom_y, scenery=scenery)


def write_preview_png(path: str | os.PathLike, cache, cage_half_extents: tuple[float, float, float],
                      cylinder: bool = True, trail_seconds: float = 2.0, size: int = 480,
                      bottom_y: float | None = None, scenery: Scenery = Scenery()) -> Path:
    """Draw the last frame of ``cache`` seen from above (x right, z down) and from the side
    (x right, y up), with each fish's trail over the last ``trail_seconds``; write it atomically."""
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise UserError(f"preview {path}: use a .png file name")
    canvas = _Painter(cache, cage_half_extents, cylinder, trail_seconds, size, bottom_y, scenery).draw(cache.num_frames - 1)
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), canvas):
            raise UserError(f"could not write the preview {path}; check the folder")
    return path


def write_preview_video(path: str | os.PathLike, cache, cage_half_extents: tuple[float, float, float],
                        cylinder: bool = True, trail_seconds: float = 2.0, size: int = 480,
                        bottom_y: float | None = None, scenery: Scenery = Scenery()) -> Path:
    """Every frame of ``cache`` as an H.264 .mp4 at the cache's fps, ``2 * size`` x ``size`` pixels, top view
    left and side view right, each fish over its trail of the last ``trail_seconds``, with a frame and time
    counter; written atomically. Where no encoder runs, PNG frames in ``<stem>_frames/`` instead, with a line
    on standard error saying why."""
    import sys

    from .video import write_video

    path = Path(path)
    if path.suffix.lower() != ".mp4":
        raise UserError(f"preview {path}: use a .mp4 file name")
    painter = _Painter(cache, cage_half_extents, cylinder, trail_seconds, size, bottom_y, scenery)
    frames = (painter.draw(t, counter=True) for t in range(cache.num_frames))
    result = write_video(path, frames, cache.fps, (2 * size, size))
    if result.fallback_reason:
        print(f"preview: {result.fallback_reason}; wrote PNG frames to {result.path} instead of {path}",
              file=sys.stderr)
    return result.path


class _Painter:
    """Draws frame ``t`` of a cache: cage outline, trails up to ``t``, each fish as a body-length line, then the
    extra points shown at ``t``."""

    PAD = 0.08
    FOOD_BGR = (30, 80, 150)
    POINTS_BGR = (50, 50, 50)

    PATH_BGR = (200, 150, 90)
    SOLID_BGR = (120, 120, 120)

    def __init__(self, cache, cage_half_extents, cylinder: bool, trail_seconds: float, size: int,
                 bottom_y: float | None = None, scenery: Scenery = Scenery()):
        self.cache, self.cylinder, self.size, self.scenery = cache, cylinder, size, scenery
        self.half = cage_half_extents
        self.centre_y = (-2.0 * cage_half_extents[1] if bottom_y is None else float(bottom_y)) + cage_half_extents[1]
        self.trail = max(2, int(trail_seconds * cache.fps))
        self.colors = [tuple(int(255 * c) for c in col[::-1]) for col in np.clip(cache.colors * 1.3, 0, 1)]
        self.trail_colors = [tuple(int(0.5 * c + 120) for c in col) for col in self.colors]
        hx, hy, hz = cage_half_extents
        # (u axis, v axis, half u, half v, x offset, v sign): top view (x, z), side view (x, -y)
        self.views = ((0, 2, hx, hz, 0, +1), (0, 1, hx, hy, size, -1))
        self.background = self._background()

    def _to_px(self, u, v, half_u, half_v, x0):
        scale = (1 - 2 * self.PAD) * self.size / (2 * max(half_u, half_v))
        return np.stack([x0 + self.size / 2 + u * scale, self.size / 2 + v * scale], -1), scale

    def _background(self) -> np.ndarray:
        size, hx = self.size, self.half[0]
        canvas = np.full((size, 2 * size, 3), 250, np.uint8)
        for ua, va, half_u, half_v, x0, vsign in self.views:
            (c_px,), scale = self._to_px(np.array([0.0]), np.array([0.0]), half_u, half_v, x0)
            if va == 2 and self.cylinder:
                cv2.circle(canvas, tuple(int(round(c)) for c in c_px), int(round(hx * scale)), (150, 150, 150), 2,
                           cv2.LINE_AA)
            else:
                lo, _ = self._to_px(np.array([-half_u]), np.array([-half_v]), half_u, half_v, x0)
                hi, _ = self._to_px(np.array([half_u]), np.array([half_v]), half_u, half_v, x0)
                cv2.rectangle(canvas, tuple(lo[0].astype(int)), tuple(hi[0].astype(int)), (150, 150, 150), 2)
            centre_v = 0.0 if va == 2 else self.centre_y
            for solid in self.scenery.solids:
                v = np.asarray(solid, np.float64)
                px, _ = self._to_px(v[:, ua], vsign * (v[:, va] - centre_v), half_u, half_v, x0)
                hull = cv2.convexHull(np.round(px * 16).astype(np.int32))
                cv2.fillPoly(canvas, [hull], (225, 225, 225), cv2.LINE_AA, shift=4)
                cv2.polylines(canvas, [hull], True, self.SOLID_BGR, 2, cv2.LINE_AA, shift=4)
            for line in self.scenery.paths:
                v = np.asarray(line, np.float64)
                px, _ = self._to_px(v[:, ua], vsign * (v[:, va] - centre_v), half_u, half_v, x0)
                cv2.polylines(canvas, [np.round(px * 16).astype(np.int32)], False, self.PATH_BGR, 2, cv2.LINE_AA,
                              shift=4)
            label = "top view" if va == 2 else "side view"
            cv2.putText(canvas, label, (x0 + 10, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (60, 60, 60), 1, cv2.LINE_AA)
        return canvas

    def draw(self, t: int, counter: bool = False) -> np.ndarray:
        cache = self.cache
        canvas = self.background.copy()
        if counter:
            text = f"frame {t} / {cache.num_frames - 1}   {t / cache.fps:6.2f} s"
            cv2.putText(canvas, text, (2 * self.size - 250, self.size - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                        (60, 60, 60), 1, cv2.LINE_AA)
        pos = cache.positions[max(0, t + 1 - self.trail): t + 1]
        fwd = quat_to_matrix(cache.orientations[t])[:, 0, :]  # body +X in the world
        for ua, va, half_u, half_v, x0, vsign in self.views:
            centre_v = 0.0 if va == 2 else self.centre_y
            pts, scale = self._to_px(pos[..., ua], vsign * (pos[..., va] - centre_v), half_u, half_v, x0)
            if len(pts) > 1:
                for i in range(cache.num_agents):
                    cv2.polylines(canvas, [np.round(pts[:, i] * 16).astype(np.int32)], False,
                                  self.trail_colors[i], 1, cv2.LINE_AA, shift=4)
            half_body = np.stack([fwd[:, ua], vsign * fwd[:, va]], -1) * (0.5 * cache.body_lengths * scale)[:, None]
            heads = np.round((pts[-1] + half_body) * 16).astype(int)
            tails = np.round((pts[-1] - half_body) * 16).astype(int)
            for i in range(cache.num_agents):
                cv2.line(canvas, tuple(tails[i]), tuple(heads[i]), self.colors[i], 3, cv2.LINE_AA, shift=4)
            for key, points in cache.extra_points.items():
                p = np.asarray(points[t], np.float64)
                p = p[np.all(np.isfinite(p), axis=1)]
                px, _ = self._to_px(p[:, ua], vsign * (p[:, va] - centre_v), half_u, half_v, x0)
                food = key == "food"
                for c in np.round(px * 16).astype(int):
                    cv2.circle(canvas, tuple(c), (2 if food else 6) * 16, self.FOOD_BGR if food else self.POINTS_BGR,
                               -1 if food else 2, cv2.LINE_AA, shift=4)
        return canvas

