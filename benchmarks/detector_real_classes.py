"""What the detector's abnormal classes pick out in real footage that has no such labels: the tracked speed of
the fish behind each class's boxes on test_B.

    python benchmarks/detector_real_classes.py [--detector zebrafish_tank] [--every 10]

Boxes of `cbil detect` on every ``--every``-th frame (the detector's own threshold) are matched to the nearest
tracked fish within half a body length of the box's centre; a fish's speed is its tracked displacement over
+-0.5 s. Printed per class: boxes, median speed and interquartile range in body lengths a second.
"""

import argparse

import numpy as np

from cbil_taichi.detect.inputs import open_source
from cbil_taichi.detect.model import load_detector, resolve_detector
from cbil_taichi.detect.predict import detect_frames, input_scale
from cbil_taichi.video.tracks import load_tracks

from reference_data import data_root

BODY_LENGTH_PX = 58.0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--detector", default="zebrafish_tank")
    p.add_argument("--every", type=int, default=10)
    args = p.parse_args()
    folder = data_root() / "idtrackerai_zebrafish8"
    tracks = load_tracks(folder / "test_trajectories_idtrackerai.npy")
    pos, fps = tracks.positions, tracks.fps
    half = int(round(0.5 * fps))
    det = load_detector(resolve_detector(args.detector))
    speeds: dict[str, list[float]] = {c: [] for c in det.config.classes}
    unmatched = 0
    source = open_source(folder / "test_B.avi")
    for t, _, d in detect_frames(det, source, input_scale(det, BODY_LENGTH_PX), args.every, det.score_threshold):
        for b, c in zip(d["boxes"], d["classes"]):
            centre = b[:2] + b[2:] / 2
            dist = np.linalg.norm(pos[t] - centre, axis=1)
            if np.all(np.isnan(dist)) or np.nanmin(dist) > BODY_LENGTH_PX / 2:
                unmatched += 1
                continue
            i, lo, hi = int(np.nanargmin(dist)), max(0, t - half), min(len(pos) - 1, t + half)
            s = np.linalg.norm(pos[hi, i] - pos[lo, i]) / (hi - lo) * fps / BODY_LENGTH_PX
            if np.isfinite(s):
                speeds[det.config.classes[int(c)]].append(float(s))
    for name, v in speeds.items():
        if v:
            q1, med, q3 = np.percentile(v, [25, 50, 75])
            print(f"{name}: {len(v)} boxes, tracked speed median {med:.2f} BL/s (interquartile {q1:.2f}-{q3:.2f})")
        else:
            print(f"{name}: no boxes")
    print(f"{unmatched} boxes with no tracked fish within 0.5 BL")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
