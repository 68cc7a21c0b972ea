"""The paper's detection metrics by pycocotools, with bootstrap intervals over images.

Matching is COCOeval's (greedy by score, IoU thresholds 0.50:0.05:0.95, at most 100 detections an image, area
range "all"). From its per-image matches:

* ``precision`` and ``recall`` at IoU 0.5 counting the detections scored at least ``score_threshold`` (the
  detector's operating point, chosen on synthetic validation clips, never on the real frames);
* ``mAP50`` and ``mAP50_95``: COCO's 101-point interpolated average precision (pycocotools' ``stats[1]`` and
  ``stats[0]``; :func:`average_precision` recomputes them from the matches, identically, so that a bootstrap
  resample with repeated images needs no new COCOeval);
* ``ci95``: the 2.5 and 97.5 percentiles of each over ``bootstrap`` resamples of the images with replacement.

``fish`` evaluation ignores classes (every box one category); a class evaluation keeps only that class's boxes
and detections.
"""

from __future__ import annotations

import contextlib
import copy
import io
import numpy as np

IOU_50 = 0
MAX_DETS = 100


def _quiet():
    return contextlib.redirect_stdout(io.StringIO())


def coco(ground_truth: dict):
    """A pycocotools COCO of a ground-truth dict, without its prints."""
    from pycocotools.coco import COCO

    gt = COCO()
    gt.dataset = copy.deepcopy(ground_truth)
    with _quiet():
        gt.createIndex()
    return gt


def _select(ground_truth: dict, detections: list[dict], category: str | None) -> tuple[dict, list[dict]]:
    """Ground truth and detections as one category 'fish' (``category`` None) or only ``category``'s."""
    gt = {k: v for k, v in ground_truth.items() if k != "annotations"}
    if category is None:
        gt["categories"] = [{"id": 1, "name": "fish"}]
        gt["annotations"] = [{**a, "category_id": 1} for a in ground_truth["annotations"]]
        return gt, [{**d, "category_id": 1} for d in detections]
    ids = [c["id"] for c in ground_truth["categories"] if c["name"] == category]
    if not ids:
        raise ValueError(f"no category {category!r} in the ground truth")
    gt["categories"] = [{"id": 1, "name": category}]
    gt["annotations"] = [{**a, "category_id": 1} for a in ground_truth["annotations"] if a["category_id"] == ids[0]]
    return gt, [{**d, "category_id": 1} for d in detections if d["category_id"] == ids[0]]


def match(ground_truth: dict, detections: list[dict], category: str | None = None) -> tuple[list[dict], dict]:
    """COCOeval's per-image matches (``dtScores``, ``dtMatches`` [10, D], ``dtIgnore``, ``gtIgnore``) of every
    image, in the ground truth's image order, and pycocotools' own summary (``mAP50``, ``mAP50_95``)."""
    from pycocotools.cocoeval import COCOeval

    gt_dict, dets = _select(ground_truth, detections, category)
    for i, a in enumerate(gt_dict["annotations"]):
        a.setdefault("area", float(a["bbox"][2] * a["bbox"][3]))
        a.setdefault("iscrowd", 0)
        a["id"] = i + 1
    gt = coco(gt_dict)
    image_ids = [im["id"] for im in gt_dict["images"]]
    with _quiet():
        dt = gt.loadRes(dets) if dets else coco({**gt_dict, "annotations": []})
        ev = COCOeval(gt, dt, "bbox")
        ev.params.imgIds = image_ids
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    empty = {"dtScores": np.zeros(0), "dtMatches": np.zeros((10, 0)), "dtIgnore": np.zeros((10, 0), bool),
             "gtIgnore": np.zeros(0, bool)}
    per_image = []
    n_img = len(image_ids)
    for i in range(n_img):
        e = ev.evalImgs[i]  # category 0, area range 'all', image i (maxDets 100)
        if e is None:
            per_image.append(empty)
            continue
        per_image.append({"dtScores": np.asarray(e["dtScores"][:MAX_DETS], float),
                          "dtMatches": np.asarray(e["dtMatches"][:, :MAX_DETS]),
                          "dtIgnore": np.asarray(e["dtIgnore"][:, :MAX_DETS], bool),
                          "gtIgnore": np.asarray(e["gtIgnore"], bool)})
    stats = ev.stats
    summary = {"mAP50": float(stats[1]) if stats[1] >= 0 else None,
               "mAP50_95": float(stats[0]) if stats[0] >= 0 else None}
    return per_image, summary


def average_precision(per_image: list[dict], iou_index: int) -> float | None:
    """COCO's 101-point interpolated AP at IoU threshold ``iou_index`` over these images (None without boxes)."""
    gt_ig = np.concatenate([e["gtIgnore"] for e in per_image]) if per_image else np.zeros(0, bool)
    npig = int(np.count_nonzero(~gt_ig))
    if npig == 0:
        return None
    scores = np.concatenate([e["dtScores"] for e in per_image])
    order = np.argsort(-scores, kind="mergesort")
    dtm = np.concatenate([e["dtMatches"][iou_index] for e in per_image])[order]
    dtig = np.concatenate([e["dtIgnore"][iou_index] for e in per_image])[order]
    tp = np.cumsum((dtm > 0) & ~dtig).astype(float)
    fp = np.cumsum((dtm == 0) & ~dtig).astype(float)
    rc = tp / npig
    pr = tp / (fp + tp + np.spacing(1))
    pr = np.maximum.accumulate(pr[::-1])[::-1] if len(pr) else pr
    idx = np.searchsorted(rc, np.linspace(0.0, 1.0, 101), side="left")
    q = np.zeros(len(idx))
    valid = idx < len(pr)
    q[valid] = pr[idx[valid]]
    return float(np.mean(q))


def _counts(per_image: list[dict], threshold: float) -> np.ndarray:
    """int [images, 3]: true positives, false positives (detections >= threshold) and boxes, at IoU 0.5."""
    out = np.zeros((len(per_image), 3), np.int64)
    for i, e in enumerate(per_image):
        keep = (e["dtScores"] >= threshold) & ~e["dtIgnore"][IOU_50]
        matched = e["dtMatches"][IOU_50] > 0
        out[i] = int((keep & matched).sum()), int((keep & ~matched).sum()), int((~e["gtIgnore"]).sum())
    return out


def _ratio(a: float, b: float) -> float | None:
    return float(a / b) if b else None


def _metrics(per_image: list[dict], counts: np.ndarray) -> dict:
    tp, fp, n = counts.sum(axis=0)
    return {"precision": _ratio(tp, tp + fp), "recall": _ratio(tp, n),
            "mAP50": average_precision(per_image, 0),
            "mAP50_95": None if average_precision(per_image, 0) is None else
            float(np.mean([average_precision(per_image, t) for t in range(10)]))}


def evaluate(ground_truth: dict, detections: list[dict], score_threshold: float, category: str | None = None,
             bootstrap: int = 1000, seed: int = 0) -> dict:
    """Metrics of the module notes for ``detections`` (COCO results: image_id, category_id, bbox, score)."""
    per_image, summary = match(ground_truth, detections, category)
    counts = _counts(per_image, score_threshold)
    point = _metrics(per_image, counts)
    tp, fp, n = (int(v) for v in counts.sum(axis=0))
    result = {"category": category or "fish (any class)", "images": len(per_image), "instances": n,
              "detections": tp + fp, "true_positives": tp, "false_positives": fp, "score_threshold": score_threshold,
              **point, "pycocotools": summary}
    if bootstrap and per_image:
        rng = np.random.default_rng(seed)
        samples = {k: [] for k in point}
        for _ in range(bootstrap):
            pick = rng.integers(0, len(per_image), len(per_image))
            m = _metrics([per_image[i] for i in pick], counts[pick])
            for k, v in m.items():
                if v is not None:
                    samples[k].append(v)
        result["ci95"] = {k: [float(np.percentile(v, 2.5)), float(np.percentile(v, 97.5))] if v and
                          point[k] is not None else None for k, v in samples.items()}
        result["bootstrap"] = {"resamples": bootstrap, "over": "images", "seed": seed}
    return result


def best_threshold(ground_truth: dict, detections: list[dict]) -> float:
    """The score threshold with the highest F1 at IoU 0.5 on these images (fish, any class)."""
    per_image, _ = match(ground_truth, detections, None)
    best, best_f1 = 0.3, -1.0
    for t in np.round(np.arange(0.05, 0.96, 0.05), 2):
        tp, fp, n = _counts(per_image, float(t)).sum(axis=0)
        f1 = 2 * tp / max(2 * tp + fp + (n - tp), 1)
        if f1 > best_f1 + 1e-12:
            best, best_f1 = float(t), f1
    return best
