"""Network output -> boxes: the peaks of the heatmaps, one class per peak.

The class maps are first reduced to their maximum (a fish is one peak whatever its class: the `isolated` and
the `normal` map both firing on one fish would be a duplicate box), then a peak is a cell that is the largest
in its 3 x 3 neighbourhood (CenterNet's max-pool in place of NMS); its box is the size head's width and height
about the centre, the cell plus the offset head's sub-cell shift.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.nn import functional as F

from .model import STRIDE

MAX_DETECTIONS = 100


def decode(out: dict[str, torch.Tensor], body_length_px: float, threshold: float = 0.05,
           max_detections: int = MAX_DETECTIONS) -> list[dict[str, np.ndarray]]:
    """Per image of the batch: ``boxes`` [n, 4] (x, y, w, h in network-input px), ``scores`` [n],
    ``classes`` [n] (0-based), best first, scores >= ``threshold``."""
    prob = torch.sigmoid(out["heat"])
    score, cls = prob.max(dim=1)  # [B, h, w]
    peak = score == F.max_pool2d(score[:, None], 3, stride=1, padding=1)[:, 0]
    score = torch.where(peak, score, torch.zeros_like(score))
    b, h, w = score.shape
    k = min(max_detections, h * w)
    top, idx = score.reshape(b, -1).topk(k, dim=1)
    results = []
    for i in range(b):
        keep = top[i] >= threshold
        j = idx[i][keep]
        ys, xs = (j // w).float(), (j % w).float()
        off = out["offset"][i].reshape(2, -1)[:, j]
        size = torch.exp(out["size"][i].reshape(2, -1)[:, j].clamp(-6, 6)) * body_length_px
        cx, cy = (xs + off[0]) * STRIDE, (ys + off[1]) * STRIDE
        boxes = torch.stack([cx - size[0] / 2, cy - size[1] / 2, size[0], size[1]], dim=1)
        results.append({"boxes": boxes.numpy().astype(np.float64), "scores": top[i][keep].numpy().astype(np.float64),
                        "classes": cls[i].reshape(-1)[j].numpy().astype(np.int64)})
    return results
