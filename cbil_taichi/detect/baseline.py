"""The detector-free baseline: background segmentation (video/segment.py's BackgroundSegmenter), one box per
blob, and the `isolated` rule (isolation.py) on the blobs' centroids.

On a video the background is the temporal median of frames spread over the whole video (as `cbil segment` fits
it), every frame is segmented, blob centroids are linked into tracks frame to frame (an optimal assignment,
links no longer than ``MAX_LINK_BL`` body lengths), and the rule runs on those tracks. On a synthetic clip the
background can only be the median of the clip's own K frames, and the rule, which needs 1 s, is cut to what a
clip shows: the nearest other blob of the last frame farther than 4 body lengths.

The segmenter's pixel sizes (opening, closing, smallest blob) are its defaults, tuned on test_B (fish 58 px
long), scaled to the footage's body length (:func:`segmenter_sizes`): at half that scale a 3 x 3 opening would
erase fish 4 px wide.

Blob boxes have no score: every one is scored 1, so their precision and recall are one point and their AP the
area under that point.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage
from scipy.optimize import linear_sum_assignment

from .isolation import DISTANCE_BL, isolated_mask, nearest_distances

MAX_LINK_BL = 1.0
BACKGROUND_FRAMES = 50
SPATIAL_BL = 0.5


def segmenter_sizes(body_length_px: float) -> dict[str, int]:
    """BackgroundSegmenter's open_px, close_px and min_area_px for fish ``body_length_px`` long (module notes)."""
    r = body_length_px / 58.0
    return {"open_px": int(r >= 0.7), "close_px": max(1, round(2 * r)), "min_area_px": max(2, round(20 * r * r))}


def blob_boxes(mask: np.ndarray, min_area_px: int) -> tuple[np.ndarray, np.ndarray]:
    """(boxes [n, 4] x, y, w, h px, centroids [n, 2]) of the 8-connected blobs of one mask."""
    from ..video.segment import blobs

    cents, _, labels = blobs(mask, min_area_px)
    slices = ndimage.find_objects(labels)
    boxes = np.array([[s[1].start, s[0].start, s[1].stop - s[1].start, s[0].stop - s[0].start] for s in slices if s],
                     float).reshape(-1, 4)
    return boxes, np.asarray(cents, float).reshape(-1, 2)


def link_tracks(centroids: list[np.ndarray], max_link_px: float) -> tuple[np.ndarray, list[np.ndarray]]:
    """Tracks [F, M, 2] (NaN where absent) of per-frame centroids, and each frame's track id per centroid."""
    ids: list[np.ndarray] = []
    prev, prev_ids, next_id = np.zeros((0, 2)), np.zeros(0, int), 0
    for c in centroids:
        mine = np.full(len(c), -1, int)
        if len(prev) and len(c):
            cost = np.linalg.norm(prev[:, None] - c[None], axis=-1)
            r, k = linear_sum_assignment(cost)
            ok = cost[r, k] <= max_link_px
            mine[k[ok]] = prev_ids[r[ok]]
        for j in np.nonzero(mine < 0)[0]:
            mine[j], next_id = next_id, next_id + 1
        ids.append(mine)
        prev, prev_ids = c, mine
    tracks = np.full((len(centroids), next_id, 2), np.nan)
    for t, (c, i) in enumerate(zip(centroids, ids)):
        tracks[t, i] = c
    return tracks, ids


def video_baseline(path, every: int, body_length_px: float, fps: float, classes: tuple[str, ...] = ("normal", "isolated"),
                   max_frames: int | None = None, progress=None) -> list[dict]:
    """COCO results of the baseline on every ``every``-th frame of a video (module notes)."""
    from ..video.io import iter_video
    from ..video.segment import BackgroundSegmenter

    sample, count = [], 0
    for i, frame in enumerate(iter_video(path, max_frames=max_frames)):
        count += 1
        if i % 4 == 0:
            sample.append(frame)
    sizes = segmenter_sizes(body_length_px)
    seg = BackgroundSegmenter(background_frames=BACKGROUND_FRAMES, **sizes).fit(np.stack(sample))
    del sample
    boxes, cents = [], []
    for frame in iter_video(path, max_frames=max_frames):
        b, c = blob_boxes(seg.apply(frame[None])[0], sizes["min_area_px"])
        boxes.append(b)
        cents.append(c)
        if progress is not None:
            progress.update(1)
    tracks, ids = link_tracks(cents, MAX_LINK_BL * body_length_px)
    iso = isolated_mask(tracks, body_length_px, fps)
    iso_id = classes.index("isolated") + 1 if "isolated" in classes else None
    out = []
    for t in range(0, len(boxes), every):
        for b, i in zip(boxes[t], ids[t]):
            cat = iso_id if iso_id is not None and iso[t, i] else classes.index("normal") + 1
            out.append({"image_id": t, "category_id": cat, "bbox": [float(v) for v in b], "score": 1.0})
    return out


def clip_baseline(clip: np.ndarray, body_length_px: float) -> tuple[np.ndarray, np.ndarray]:
    """(boxes [n, 4], isolated [n] bool) of the baseline on one synthetic clip's last frame (module notes)."""
    import cv2

    from ..video.segment import BackgroundSegmenter

    k = max(3, int(round(SPATIAL_BL * body_length_px)) | 1)
    sizes = segmenter_sizes(body_length_px)
    seg = BackgroundSegmenter(**sizes).fit(cv2.medianBlur(clip[-1], k)[None])
    boxes, cents = blob_boxes(seg.apply(clip[-1:])[0], sizes["min_area_px"])
    near = nearest_distances(cents[None])[0] if len(cents) else np.zeros(0)
    return boxes, near > DISTANCE_BL * body_length_px
