"""Every fish drawn at image resolution from one geometry: the silhouette renderer's posed body
(render/body.py: the ellipsoid chain bending with the swim wave and into turns; seen from straight above the
vertical tail fin is edge-on and draws nothing), through the orthographic top-view camera of the image.

Each fish is drawn alone into a small crop around it, ``SUPERSAMPLE`` x the image resolution (the renderer
draws a school per frame; a fish per crop keeps each fish's own mask): it is moved by a whole number of image
pixels so that its crop lands on the image's pixel grid, which an orthographic camera draws exactly. The
crop's sub-pixels averaged give each image pixel's coverage in [0, 1]: the fish's alpha for shading, and its
mask where at least half a pixel is covered. Masks, tight boxes and occlusion all come from that coverage.

Depth order, seen from above: a higher fish (larger y) is nearer the camera and drawn over a lower one.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..render.body import build_body_model
from ..render.cameras import TopDownCamera

SUPERSAMPLE = 4
MASK_COVERAGE = 0.5
"""An image pixel belongs to a fish's mask when the fish covers at least this much of it."""
CROP_BODY_LENGTHS = 1.3
"""A crop spans this many body lengths (the body, bent into a turn and waving, stays inside)."""


@dataclasses.dataclass
class FishCrops:
    """Fish drawn into crops: ``coverage`` [F, C, C] in [0, 1] whose pixel (0, 0) is image pixel ``origin``
    [F, 2] (column, row); ``along`` [F, C, C] where each pixel lies along its fish, 0 at the tail end of the
    body axis and 1 at the snout; ``depth`` [F] the fish's height (larger: nearer the camera)."""

    coverage: np.ndarray
    origin: np.ndarray
    along: np.ndarray
    depth: np.ndarray

    @property
    def size(self) -> int:
        return int(self.coverage.shape[-1])

    def masks(self) -> np.ndarray:
        """bool [F, C, C]: the pixels each fish covers at least MASK_COVERAGE of."""
        return self.coverage >= MASK_COVERAGE


class FishRenderer:
    """Draws fish of at most ``max_body_length_px`` image pixels long through ``camera`` (a TopDownCamera of
    the image), ``batch`` fish per kernel launch. Needs :func:`cbil_taichi.runtime.init_taichi`."""

    def __init__(self, camera: TopDownCamera, max_body_length_px: float, rig, batch: int = 64,
                 supersample: int = SUPERSAMPLE):
        from ..render.silhouette import SilhouetteRenderer

        self.camera, self.rig, self.ss = camera, rig, int(supersample)
        self.ppm = float(camera.width / camera.extent_x)
        c = int(math.ceil(CROP_BODY_LENGTHS * max_body_length_px)) + 4
        self.crop = c + (c % 2)
        extent = self.crop / self.ppm
        self.crop_camera = TopDownCamera(center=(0.0, 0.0), extent_x=extent, extent_z=extent,
                                         width=self.crop * self.ss, height=self.crop * self.ss, eye_y=camera.eye_y)
        self.renderer = SilhouetteRenderer(batch, 1, self.crop_camera, width=self.crop * self.ss,
                                           height=self.crop * self.ss, rig=rig, min_width_px=1.0)

    def set_rig(self, rig) -> None:
        """Draw another body profile (width, height) from the next call on."""
        self.renderer.set_body(build_body_model(rig=rig))
        self.rig = rig

    def origins(self, positions) -> np.ndarray:
        """int [F, 2]: the image pixel (column, row) of each crop's top-left corner, the fish in its middle."""
        uv, _ = self.camera.project(np.asarray(positions, np.float64))
        return np.floor(uv).astype(np.int64) - self.crop // 2

    def draw(self, positions, orientations, body_lengths, phases=0.0, speeds=None, turn_rates=0.0,
             amplitudes=None) -> FishCrops:
        """Crops of fish [F] (positions [F, 3] m, orientations [F, 4] (w, x, y, z), body_lengths [F] m, swim
        phases [F] rad, speeds [F] m/s scaling the swim wave, turn_rates [F] rad/s bending the body;
        ``amplitudes`` sets the wave's factor directly, 0 = a straight fish)."""
        pos = np.asarray(positions, np.float64).reshape(-1, 3)
        f = len(pos)
        origin = self.origins(pos)
        # the crop centre's world point; the fish keeps its offset from it (sub-pixel position exact)
        centre_uv = origin + self.crop / 2.0
        cam = self.camera
        cx = cam.center[0] + (centre_uv[:, 0] - 0.5 * cam.width) / self.ppm
        cz = cam.center[1] + (centre_uv[:, 1] - 0.5 * cam.height) / self.ppm
        local = pos.copy()
        local[:, 0] -= cx
        local[:, 2] -= cz

        def per_fish(value):
            return None if value is None else np.broadcast_to(np.asarray(value, np.float64), (f,))[:, None]

        frames = self.renderer.render_arrays(local[:, None, :], np.asarray(orientations, np.float32).reshape(f, 1, 4),
                                             per_fish(body_lengths), per_fish(phases), per_fish(turn_rates),
                                             speeds=per_fish(speeds), amplitudes=per_fish(amplitudes))
        c, ss = self.crop, self.ss
        coverage = frames.reshape(f, c, ss, c, ss).mean(axis=(2, 4), dtype=np.float32)
        # along the body axis, seen from above: 0 at the body's tail end, 1 at the snout (for shading)
        q = np.asarray(orientations, np.float64).reshape(f, 4)
        fwd = np.stack([1 - 2 * (q[:, 2] ** 2 + q[:, 3] ** 2), 2 * (q[:, 1] * q[:, 3] - q[:, 0] * q[:, 2])], axis=1)
        fwd /= np.maximum(np.linalg.norm(fwd, axis=1, keepdims=True), 1e-9)
        grid = np.arange(c) + 0.5 - c / 2.0
        du = (grid[None, None, :] - (local[:, 0] * self.ppm)[:, None, None])
        dv = (grid[None, :, None] - (local[:, 2] * self.ppm)[:, None, None])
        bl_px = np.broadcast_to(np.asarray(body_lengths, np.float64), (f,)) * self.ppm
        along = (du * fwd[:, 0, None, None] + dv * fwd[:, 1, None, None]) / bl_px[:, None, None] + 0.5
        return FishCrops(coverage=coverage, origin=origin, along=np.clip(along, 0.0, 1.0).astype(np.float32),
                         depth=pos[:, 1].copy())


def place(crop: np.ndarray, origin, shape) -> tuple[tuple[slice, slice], tuple[slice, slice]]:
    """(image slices, crop slices) of a C x C crop whose pixel (0, 0) is image pixel ``origin`` (column, row),
    clipped to an image of ``shape`` (height, width); empty slices when it lies outside."""
    c = crop.shape[-1]
    u0, v0 = int(origin[0]), int(origin[1])
    h, w = shape
    iu0, iv0 = max(u0, 0), max(v0, 0)
    iu1, iv1 = min(u0 + c, w), min(v0 + c, h)
    iu1, iv1 = max(iu1, iu0), max(iv1, iv0)
    return (slice(iv0, iv1), slice(iu0, iu1)), (slice(iv0 - v0, iv1 - v0), slice(iu0 - u0, iu1 - u0))


@dataclasses.dataclass
class FishLabel:
    """A fish in an image: its whole drawn body's box [x, y, w, h] (pixel edges, clipped to the image), its
    visible mask (bool [H, W]: the body less what fish above it cover), its body's pixel count, and the
    fraction of its body hidden by fish above it."""

    index: int
    bbox: list
    visible: np.ndarray
    body_area: int
    occlusion: float


def label_fish(crops: FishCrops, shape) -> list[FishLabel]:
    """The labels of every fish with a pixel in the image, in input order; fish above (larger depth) cover fish
    below. A fish entirely covered by others, or outside the image, gets no label."""
    h, w = shape
    masks = crops.masks()
    order = np.argsort(-crops.depth, kind="stable")  # nearest the camera first
    covered = np.zeros((h, w), bool)
    labels = {}
    for i in order:
        (iv, iu), (cv, cu) = place(masks[i], crops.origin[i], shape)
        body = masks[i][cv, cu]
        total = int(masks[i].sum())
        if total == 0 or not body.any():
            covered[iv, iu] |= body
            continue
        hidden = body & covered[iv, iu]
        visible = np.zeros((h, w), bool)
        visible[iv, iu] = body & ~hidden
        covered[iv, iu] |= body
        if not visible.any():
            continue
        rows = np.flatnonzero(body.any(axis=1))
        cols = np.flatnonzero(body.any(axis=0))
        x0, y0 = iu.start + cols[0], iv.start + rows[0]
        x1, y1 = iu.start + cols[-1] + 1, iv.start + rows[-1] + 1
        # hidden counts the whole body, also any part beyond the image edge is not "hidden by fish"
        in_image = int(body.sum())
        labels[int(i)] = FishLabel(index=int(i), bbox=[int(x0), int(y0), int(x1 - x0), int(y1 - y0)],
                                   visible=visible, body_area=total,
                                   occlusion=float(hidden.sum()) / max(in_image, 1))
    return [labels[i] for i in sorted(labels)]
