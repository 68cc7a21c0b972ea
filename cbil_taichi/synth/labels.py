"""A dataset's labels: COCO detection JSON (pycocotools loads it; instance masks as RLE) and YOLO text, written
and read back. Boxes are [x, y, w, h] in pixels with pixel-edge coordinates (pixel column j spans [j, j + 1))."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from .spec import CATEGORIES


def encode_mask(mask: np.ndarray) -> dict:
    """COCO RLE of a bool [H, W] mask, its counts as text (JSON-ready)."""
    from pycocotools import mask as mask_utils

    rle = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
    return {"size": [int(v) for v in rle["size"]], "counts": rle["counts"].decode("ascii")}


def decode_mask(rle: dict) -> np.ndarray:
    """bool [H, W] of a COCO RLE (counts as text or bytes)."""
    from pycocotools import mask as mask_utils

    counts = rle["counts"]
    return mask_utils.decode({"size": rle["size"], "counts": counts.encode("ascii") if isinstance(counts, str)
                              else counts}).astype(bool)


def coco_document(info: dict, images: list[dict], annotations: list[dict]) -> dict:
    """The COCO detection document of one split, with all of CATEGORIES declared."""
    return {"info": info, "images": images, "annotations": annotations, "categories": [dict(c) for c in CATEGORIES],
            "licenses": []}


def write_json(path: Path, document: dict) -> Path:
    """``document`` as JSON, written atomically (same input, same bytes)."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(document, indent=1, sort_keys=False) + "\n")
    return Path(path)


def yolo_lines(annotations: list[dict], width: int, height: int) -> str:
    """YOLO text of one image: a line 'class cx cy w h' per box, normalised to [0, 1], class = category_id - 1."""
    lines = []
    for a in annotations:
        x, y, w, h = a["bbox"]
        lines.append(f"{a['category_id'] - 1} {(x + 0.5 * w) / width:.6f} {(y + 0.5 * h) / height:.6f} "
                     f"{w / width:.6f} {h / height:.6f}")
    return "".join(line + "\n" for line in lines)


def read_yolo(path, width: int, height: int) -> list[tuple[int, list[float]]]:
    """(category_id, [x, y, w, h] pixels) per line of a YOLO label file."""
    out = []
    for line in Path(path).read_text().splitlines():
        if not line.strip():
            continue
        c, cx, cy, w, h = line.split()
        w_px, h_px = float(w) * width, float(h) * height
        out.append((int(c) + 1, [float(cx) * width - 0.5 * w_px, float(cy) * height - 0.5 * h_px, w_px, h_px]))
    return out


def load_coco(path):
    """pycocotools' COCO of an annotation file (its own checks and index), quietly."""
    import contextlib
    import io

    from pycocotools.coco import COCO

    with contextlib.redirect_stdout(io.StringIO()):
        return COCO(str(path))
