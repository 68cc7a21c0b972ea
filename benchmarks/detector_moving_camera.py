"""Why a user would want the learned detector where background segmentation does as well on a fixed camera:
test_B filmed by a moving camera.

    python benchmarks/detector_moving_camera.py [--detector zebrafish_tank] [--amplitude 12] [--period 6]

Every frame of test_B.avi is shifted by a smooth pan (dx = A sin(2 pi t / T), dy = A/2 sin(4 pi t / T), A px,
T s: a hand-held or drifting camera; edges repeated), written to a temporary H.264 video with the tracks shifted
alike, and `cbil evaluate-detector --baseline --roi frame` runs on it (the tank moves, so no fixed tank region).
The temporal-median background of a moving camera is a blur of the tank, so its difference lights up every edge
that moves; the detector looks at each clip alone.
"""

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

from cbil_taichi.exporters.video import write_video
from cbil_taichi.video.io import iter_video

from reference_data import data_root


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--detector", default="zebrafish_tank")
    p.add_argument("--amplitude", type=float, default=12.0)
    p.add_argument("--period", type=float, default=6.0)
    p.add_argument("--bootstrap", type=int, default=1000)
    args = p.parse_args()
    folder = data_root() / "idtrackerai_zebrafish8"
    data = np.load(folder / "test_trajectories_idtrackerai.npy", allow_pickle=True).item()
    fps = float(data["frames_per_second"])
    frames = list(iter_video(folder / "test_B.avi"))
    t = np.arange(len(frames)) / fps
    shift = np.stack([args.amplitude * np.sin(2 * np.pi * t / args.period),
                      args.amplitude / 2 * np.sin(4 * np.pi * t / args.period)], axis=1)
    h, w = frames[0].shape

    def moved():
        for f, (dx, dy) in zip(frames, shift):
            m = np.float32([[1, 0, dx], [0, 1, dy]])
            g = cv2.warpAffine(f, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            yield cv2.cvtColor(g, cv2.COLOR_GRAY2BGR)

    with tempfile.TemporaryDirectory() as tmp:
        video, tracks = Path(tmp) / "test_B_moving.mp4", Path(tmp) / "tracks_moving.npy"
        write_video(video, moved(), fps, (w, h))
        np.save(tracks, {"trajectories": data["trajectories"] + shift[:, None, :], "frames_per_second": fps,
                         "body_length": data["body_length"]}, allow_pickle=True)
        cmd = [sys.executable, "-m", "cbil_taichi.cli", "evaluate-detector", "--detector", args.detector,
               "--video", str(video), "--tracks", str(tracks), "--baseline", "--roi", "frame",
               "--bootstrap", str(args.bootstrap), "--quiet"]
        print(f"test_B panned by up to {args.amplitude:g} px (period {args.period:g} s):", flush=True)
        subprocess.run(cmd, check=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
