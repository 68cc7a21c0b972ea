"""The body width (and length and centre) behind the real ground truth of test_B (cbil_taichi/detect/real_truth.py),
measured by hand on the video's pixels, not by the segmentation the baseline uses.

    python benchmarks/measure_zebrafish_body.py

For every 40th frame from frame 20 and every fish swimming (> 6 px over 6 frames) with no other fish within
70 px: the darkness (temporal-median background minus the frame) is sampled on a grid along and across the
track's heading about the tracked point (0.5 px along, 0.25 px across); at each position along the body the
width is how far across the darkness stays above half its peak, and the body's width is the largest of these;
its length and centre are where any such half-peak darkness is found along the axis. Printed: medians and
interquartile ranges in px and body lengths (58 px), and the darkness along the body (its largest across the
body at each point, over the fish's peak; the median over the fish) every 4 px back from the snout (where the
darkness first passes half its peak), for comparison with a renderer's tail-to-head darkness profile.
"""

import cv2
import numpy as np

from cbil_taichi.video.io import iter_video
from cbil_taichi.video.tracks import load_tracks

from reference_data import data_root

BODY_LENGTH_PX = 58.0


def main() -> int:
    folder = data_root() / "idtrackerai_zebrafish8"
    tracks = load_tracks(folder / "test_trajectories_idtrackerai.npy").positions
    frames = np.stack(list(iter_video(folder / "test_B.avi")))
    background = np.median(frames[::10], axis=0).astype(np.float32)
    along, across = np.arange(-45, 45.5, 0.5), np.arange(-12, 12.25, 0.25)
    widths, lengths, centres, profiles = [], [], [], []
    for f in range(20, len(frames) - 3, 40):
        darkness = background - frames[f].astype(np.float32)
        for i in range(tracks.shape[1]):
            if np.isnan(tracks[f - 3:f + 4, i]).any():
                continue
            v = tracks[f + 3, i] - tracks[f - 3, i]
            if np.linalg.norm(v) < 6:
                continue
            others = np.delete(tracks[f], i, axis=0)
            if np.nanmin(np.linalg.norm(others - tracks[f, i], axis=1)) < 70:
                continue
            u = v / np.linalg.norm(v)
            n = np.array([-u[1], u[0]])
            x = tracks[f, i, 0] + along[:, None] * u[0] + across[None] * n[0]
            y = tracks[f, i, 1] + along[:, None] * u[1] + across[None] * n[1]
            grid = cv2.remap(darkness, x.astype(np.float32), y.astype(np.float32), cv2.INTER_LINEAR)
            half = grid > 0.5 * grid.max()
            width = half.sum(axis=1) * 0.25
            body = np.nonzero(width > 0)[0]
            along_profile = grid.max(axis=1) / grid.max()
            snout = body[-1]
            back = snout - np.arange(0, 144, 8)  # every 4 px (0.5 px steps) back from the snout, to 68 px
            profiles.append(np.where(back >= 0, along_profile[np.clip(back, 0, None)], np.nan))
            widths.append(width.max())
            lengths.append((body[-1] - body[0]) * 0.5)
            centres.append(along[body[0]] / 2 + along[body[-1]] / 2)
    for name, v in (("width", widths), ("length", lengths), ("centre along the heading", centres)):
        q1, med, q3 = np.percentile(v, [25, 50, 75])
        print(f"{name}: median {med:.1f} px ({med / BODY_LENGTH_PX:.3f} BL), interquartile {q1:.1f} to {q3:.1f} px")
    prof = np.nanmedian(np.array(profiles), axis=0)
    print("darkness back from the snout: " + ", ".join(f"{4 * k} px {v:.2f}" for k, v in enumerate(prof)))
    print(f"from {len(widths)} fish in frames 20, 60, ... of test_B.avi")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
