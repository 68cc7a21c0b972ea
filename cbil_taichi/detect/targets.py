"""Training targets of the CenterNet heads and their losses.

Each box's centre gets an elliptical Gaussian in its class's heatmap, sigma = ``GAUSSIAN_ALPHA`` x (box width,
height) / 6 in output cells (TTFNet's shape-aware Gaussians: fish boxes are long and thin) but never below
``MIN_SIGMA`` cells; the size and offset heads are trained at the centre cell only. The heatmap loss is CenterNet's
penalty-reduced focal loss (alpha 2, beta 4), normalised by the number of boxes.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from .model import STRIDE

GAUSSIAN_ALPHA = 0.54
MIN_SIGMA = 0.5
MAX_OBJECTS = 128
SIZE_WEIGHT = 1.0
OFFSET_WEIGHT = 1.0


def encode(boxes: np.ndarray, classes: np.ndarray, num_classes: int, height: int, width: int,
           body_length_px: float) -> dict[str, np.ndarray]:
    """Targets of one image of ``height`` x ``width`` input px for ``boxes`` [n, 4] (x, y, w, h, input px) of
    ``classes`` [n] (0-based): heat [C, h, w], and per object (up to MAX_OBJECTS, padded) its centre cell
    ``index``, ``size`` (log w / L, log h / L), ``offset`` and ``mask``."""
    oh, ow = math.ceil(height / STRIDE), math.ceil(width / STRIDE)
    heat = np.zeros((num_classes, oh, ow), np.float32)
    index = np.zeros(MAX_OBJECTS, np.int64)
    size = np.zeros((MAX_OBJECTS, 2), np.float32)
    offset = np.zeros((MAX_OBJECTS, 2), np.float32)
    mask = np.zeros(MAX_OBJECTS, np.float32)
    ys, xs = np.arange(oh, dtype=np.float32)[:, None], np.arange(ow, dtype=np.float32)[None, :]
    k = 0
    for (x, y, w, h), c in zip(np.asarray(boxes, np.float32).reshape(-1, 4), np.asarray(classes).reshape(-1)):
        if w <= 0 or h <= 0 or k >= MAX_OBJECTS:
            continue
        cx, cy = (x + w / 2) / STRIDE, (y + h / 2) / STRIDE
        ix, iy = int(cx), int(cy)
        if not (0 <= ix < ow and 0 <= iy < oh):
            continue
        sx = max(MIN_SIGMA, GAUSSIAN_ALPHA * w / STRIDE / 6)
        sy = max(MIN_SIGMA, GAUSSIAN_ALPHA * h / STRIDE / 6)
        g = np.exp(-((xs - ix) ** 2) / (2 * sx * sx) - ((ys - iy) ** 2) / (2 * sy * sy))
        np.maximum(heat[int(c)], g, out=heat[int(c)])
        index[k] = iy * ow + ix
        size[k] = np.log(w / body_length_px), np.log(h / body_length_px)
        offset[k] = cx - ix, cy - iy
        mask[k] = 1.0
        k += 1
    return {"heat": heat, "index": index, "size": size, "offset": offset, "mask": mask}


def focal_loss(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """CenterNet's penalty-reduced focal loss summed over the batch and divided by the number of centres."""
    p = torch.sigmoid(logits).clamp(1e-4, 1 - 1e-4)
    pos = target.ge(0.999).float()
    pos_loss = -torch.log(p) * (1 - p) ** 2 * pos
    neg_loss = -torch.log(1 - p) * p ** 2 * (1 - target) ** 4 * (1 - pos)
    return (pos_loss.sum() + neg_loss.sum()) / pos.sum().clamp(min=1.0)


def _gather(feature: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """feature [B, C, h, w], index [B, M] -> [B, M, C]."""
    b, c = feature.shape[:2]
    flat = feature.reshape(b, c, -1).permute(0, 2, 1)
    return flat.gather(1, index.unsqueeze(-1).expand(-1, -1, c))


def losses(out: dict[str, torch.Tensor], batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The loss terms (heat, size, offset) and their weighted ``total``."""
    heat = focal_loss(out["heat"], batch["heat"])
    mask = batch["mask"].unsqueeze(-1)
    n = mask.sum().clamp(min=1.0)
    size = (torch.abs(_gather(out["size"], batch["index"]) - batch["size"]) * mask).sum() / n
    offset = (torch.abs(_gather(out["offset"], batch["index"]) - batch["offset"]) * mask).sum() / n
    total = heat + SIZE_WEIGHT * size + OFFSET_WEIGHT * offset
    return {"total": total, "heat": heat, "size": size, "offset": offset}
