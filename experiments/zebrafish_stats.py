"""Speed, turning rate, acceleration and nearest-neighbour distance of real zebrafish (the numbers behind
cbil_taichi/species/zebrafish.toml).

    python experiments/zebrafish_stats.py [--data ../shared/data] [--smooth-s 0.1]

Tracks: idtrackerai_zebrafish8/test_trajectories_idtrackerai.npy (idtracker.ai test video test_B.avi, 8 adult
zebrafish, 28 fps, body length 58 px; Polavieja lab, GPL-3.0, via trajectorytools 0.4.2) and
trajectorytools_zebrafish100/test_trajectories.npy (100 fish, 32 fps per the trajectorytools README, no body
length: its numbers are in pixels except the turning rates). Positions are gap-filled by linear interpolation
and smoothed with a Gaussian of ``--smooth-s`` seconds; velocity and acceleration are central differences;
the turning rate is the time derivative of the unwrapped heading, counted where a fish moves faster than
0.5 body lengths per second (per 1/30 s: the simulator's step).
"""

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))  # its helpers
from reference_data import data_root  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PCT = [5, 25, 50, 75, 95, 99]


def fill_gaps(t: np.ndarray) -> np.ndarray:
    t = t.copy()
    for i in range(t.shape[1]):
        for d in range(t.shape[2]):
            x = t[:, i, d]
            ok = np.isfinite(x)
            if 2 < ok.sum() < len(x):
                x[~ok] = np.interp(np.flatnonzero(~ok), np.flatnonzero(ok), x[ok])
    return t


def statistics(t: np.ndarray, fps: float, bl: float, smooth_s: float) -> dict:
    raw = t
    s = gaussian_filter1d(fill_gaps(t), smooth_s * fps, axis=0, mode="nearest")
    v = np.gradient(s, 1.0 / fps, axis=0)
    a = np.gradient(v, 1.0 / fps, axis=0)
    speed = np.linalg.norm(v, axis=-1)
    tangential = np.sum(a * v, axis=-1) / np.maximum(speed, 1e-9)
    heading = np.unwrap(np.arctan2(v[..., 1], v[..., 0]), axis=0)
    turn = np.degrees(np.abs(np.gradient(heading, 1.0 / fps, axis=0)))
    moving = speed > 0.5 * bl
    nn = []
    for frame in raw:
        p = frame[np.isfinite(frame).all(axis=1)]
        if len(p) > 1:
            nn.extend(cKDTree(p).query(p, k=2)[0][:, 1])
    return {"speed": speed.ravel() / bl, "turn_deg_s": turn[moving], "acc": np.abs(tangential).ravel() / bl,
            "nn": np.asarray(nn) / bl}


def show(name: str, st: dict, unit: str) -> None:
    print(f"== {name}  (percentiles {PCT})")
    print(f"  speed, {unit}/s:                 {np.round(np.percentile(st['speed'], PCT), 2)}")
    print(f"  |tangential acceleration|, {unit}/s^2: {np.round(np.percentile(st['acc'], PCT), 2)}")
    print(f"  |turning rate|, deg/s (moving):   {np.round(np.percentile(st['turn_deg_s'], PCT), 1)}")
    print(f"  |turning rate|, deg per 1/30 s:   {np.round(np.percentile(st['turn_deg_s'], PCT) / 30, 2)}")
    print(f"  nearest-neighbour distance, {unit}: {np.round(np.percentile(st['nn'], PCT), 2)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(data_root()))
    ap.add_argument("--smooth-s", type=float, default=0.1)
    args = ap.parse_args()
    data = Path(args.data)
    d = np.load(data / "idtrackerai_zebrafish8" / "test_trajectories_idtrackerai.npy", allow_pickle=True).item()
    fps, bl = float(d["frames_per_second"]), float(d["body_length"])
    show(f"zebrafish8 (test_B): {d['trajectories'].shape[1]} fish, {fps:g} fps, 1 BL = {bl:g} px",
         statistics(d["trajectories"], fps, bl, args.smooth_s), "BL")
    t = np.load(data / "trajectorytools_zebrafish100" / "test_trajectories.npy")
    # the 'moving' threshold needs a length: 0.5 BL/s with BL taken as 1/20 of the arena diameter
    p = t.reshape(-1, 2)[np.isfinite(t.reshape(-1, 2)).all(axis=1)]
    diameter = float(np.mean(p.max(axis=0) - p.min(axis=0)))
    st = statistics(t, 32.0, 1.0, args.smooth_s)
    st["turn_deg_s"] = statistics(t, 32.0, diameter / 20, args.smooth_s)["turn_deg_s"]
    show(f"zebrafish100: {t.shape[1]} fish, 32 fps, arena about {diameter:.0f} px across (lengths in px)", st, "px")


if __name__ == "__main__":
    main()
