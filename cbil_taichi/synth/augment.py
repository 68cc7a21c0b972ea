"""Camera effects on the rendered frames, drawn per clip (the same lens and camera for the K frames of a clip,
fresh sensor noise in each), so that a detector trained on them transfers to real footage. Why each one:

* defocus blur (Gaussian): real fish edges fade over 2 to 3 px (focus, the water, the lens), ours are sharp;
* motion blur (a short line kernel at a random angle): fast fish and a long exposure smear;
* brightness, contrast and gamma: cameras and lighting differ; the detector must not key on a grey level;
* sensor noise (Gaussian, per frame) and flicker (a per-frame brightness jitter): test_B's background varies
  by 3.5 grey levels from frame to frame;
* JPEG compression at a random quality: real recordings are compressed (test_B's 8 x 8 blocks show).
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

RANGES = {
    "blur_sigma": (0.3, 1.1),
    "motion_px": (0.0, 2.5),
    "brightness": (-14.0, 14.0),
    "contrast": (0.8, 1.2),
    "gamma": (0.85, 1.15),
    "noise_sigma": (0.8, 4.5),
    "flicker": (0.0, 1.5),
    "jpeg_quality": (35, 95),
}
"""Each drawn uniformly per clip; grey levels of 255, pixels of the image."""
MOTION_BLUR_SHARE = 0.35
JPEG_SHARE = 0.7


@dataclasses.dataclass(frozen=True)
class Augment:
    blur_sigma: float
    motion_px: float
    motion_angle: float
    brightness: float
    contrast: float
    gamma: float
    noise_sigma: float
    flicker: float
    jpeg_quality: int
    """0: no compression."""


NONE = Augment(0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0)
"""The identity (``--no-augment``)."""


def draw_augment(rng: np.random.Generator) -> Augment:
    """A random set of camera effects (RANGES; motion blur in MOTION_BLUR_SHARE of clips, JPEG in JPEG_SHARE)."""
    u = {k: float(rng.uniform(*v)) for k, v in RANGES.items()}
    motion = u["motion_px"] if rng.random() < MOTION_BLUR_SHARE else 0.0
    jpeg = int(round(u["jpeg_quality"])) if rng.random() < JPEG_SHARE else 0
    return Augment(blur_sigma=u["blur_sigma"], motion_px=motion, motion_angle=float(rng.uniform(0, np.pi)),
                   brightness=u["brightness"], contrast=u["contrast"], gamma=u["gamma"],
                   noise_sigma=u["noise_sigma"], flicker=u["flicker"], jpeg_quality=jpeg)


def _motion_kernel(length: float, angle: float) -> np.ndarray:
    size = int(np.ceil(length)) * 2 + 1
    kernel = np.zeros((size, size), np.float32)
    c = size // 2
    dx, dy = 0.5 * length * np.cos(angle), 0.5 * length * np.sin(angle)
    cv2.line(kernel, (int(round(c - dx)), int(round(c - dy))), (int(round(c + dx)), int(round(c + dy))), 1.0, 1)
    return kernel / kernel.sum()


def apply(image: np.ndarray, aug: Augment, rng: np.random.Generator) -> np.ndarray:
    """One frame (float grey levels [H, W] or RGB [H, W, 3], 0 to 255) through the camera: uint8 of the same
    shape. Optics, then the camera's response, then the sensor, then compression."""
    x = image.astype(np.float32)
    if aug.blur_sigma > 0:
        x = cv2.GaussianBlur(x, (0, 0), aug.blur_sigma)
    if aug.motion_px >= 1.0:
        x = cv2.filter2D(x, -1, _motion_kernel(aug.motion_px, aug.motion_angle), borderType=cv2.BORDER_REFLECT)
    if (aug.contrast, aug.gamma, aug.brightness) != (1.0, 1.0, 0.0):
        x = 255.0 * (np.clip(x, 0.0, 255.0) / 255.0) ** aug.gamma
        x = 128.0 + aug.contrast * (x - 128.0) + aug.brightness
    if aug.flicker > 0:
        x = x + aug.flicker * float(rng.standard_normal())
    if aug.noise_sigma > 0:
        x = x + aug.noise_sigma * rng.standard_normal(x.shape).astype(np.float32)
    out = np.clip(np.rint(x), 0, 255).astype(np.uint8)
    if aug.jpeg_quality:  # RGB in, OpenCV's codec works in BGR
        colour = out.ndim == 3
        ok, buf = cv2.imencode(".jpg", out[..., ::-1] if colour else out, [cv2.IMWRITE_JPEG_QUALITY, aug.jpeg_quality])
        out = cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1].copy() if colour else cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
    return out
