"""Where the detector's real boxes miss test_B's ground truth: each fish's best IoU with the boxes the detector
reports (its threshold, inside the tank), and the error of the matched box's centre along and across the fish's
heading.

    python benchmarks/detector_misses.py [--detector zebrafish_tank]

Ground truth as `cbil evaluate-detector` makes it (cbil_taichi/detect/real_truth.py, every 10th frame). Printed:
how many fish have a best IoU of 0, (0, 0.3), [0.3, 0.5) and >= 0.5, and for the fish matched at IoU >= 0.2 the
median centre error along the heading (positive: towards the head) and across it, in px.
"""

import argparse

import numpy as np

from cbil_taichi.detect.inputs import open_source
from cbil_taichi.detect.model import load_detector, resolve_detector
from cbil_taichi.detect.predict import detect_frames, input_scale
from cbil_taichi.detect.real_truth import headings, real_ground_truth
from cbil_taichi.video.scene import load_scene
from cbil_taichi.video.tracks import load_tracks

from reference_data import data_root


def iou(a, b) -> float:
    ix = max(0.0, min(a[0] + a[2], b[0] + b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[1] + a[3], b[1] + b[3]) - max(a[1], b[1]))
    return ix * iy / (a[2] * a[3] + b[2] * b[3] - ix * iy)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--detector", default="zebrafish_tank")
    args = p.parse_args()
    folder = data_root() / "idtrackerai_zebrafish8"
    scene = load_scene("zebrafish_tank")
    tracks = load_tracks(folder / "test_trajectories_idtrackerai.npy")
    gt = real_ground_truth(tracks.positions, tracks.fps, scene.body_length_px, scene.frame_size, 10)
    heading = headings(tracks.positions, tracks.fps, scene.body_length_px)
    keep = {im["id"] for im in gt["images"]}
    det = load_detector(resolve_detector(args.detector))
    x0, y0, x1, y1 = scene.tank_px
    best, along, across = [], [], []
    source = open_source(folder / "test_B.avi")
    for t, _, d in detect_frames(det, source, input_scale(det, scene.body_length_px), 10, det.score_threshold):
        if t not in keep:
            continue
        boxes = [b for b in d["boxes"] if x0 <= b[0] + b[2] / 2 <= x1 and y0 <= b[1] + b[3] / 2 <= y1]
        for a in (a for a in gt["annotations"] if a["image_id"] == t):
            g = a["bbox"]
            ious = [iou(g, b) for b in boxes]
            best.append(max(ious, default=0.0))
            if best[-1] >= 0.2:
                b = boxes[int(np.argmax(ious))]
                h = heading[t, a["track_id"]]
                dc = np.array([b[0] + b[2] / 2 - g[0] - g[2] / 2, b[1] + b[3] / 2 - g[1] - g[3] / 2])
                along.append(dc @ [np.cos(h), np.sin(h)])
                across.append(dc @ [-np.sin(h), np.cos(h)])
    best = np.array(best)
    print(f"{len(best)} fish: best IoU 0: {(best == 0).sum()}, (0, 0.3): {((best > 0) & (best < 0.3)).sum()}, "
          f"[0.3, 0.5): {((best >= 0.3) & (best < 0.5)).sum()}, >= 0.5: {(best >= 0.5).sum()}")
    print(f"matched boxes' centres: median {np.median(along):+.1f} px along the heading, {np.median(across):+.1f} px "
          f"across it ({len(along)} fish)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
