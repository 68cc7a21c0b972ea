"""An MVAE training set for the ring scene: drawn clips of the training trials only (as recorded, and
played 0.67x and 1.5x as fast, so that reconstructing a clip needs its speed), and rule schools in the ring.

    python experiments/ring_clips.py --out runs/ring_clips.npz [--every 3] [--sim-seconds 600] [--seed 0]
    cbil train-mvae --data runs/ring_clips.npz --out runs/mvae_ring --minutes 15

No validation or test trial enters (the scene's `train` list is read). Findings: docs/ring.md.
"""

import argparse
import dataclasses
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
T = 10
SPEEDS = (1.0, 1.5, 1 / 1.5)
RULES = ("boids", "circling", "random", "rules")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--every", type=int, default=3, help="keep every k-th non-overlapping real clip")
    ap.add_argument("--sim-seconds", type=float, default=600.0, help="seconds of each rule controller")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT / "experiments"))
    from probe_ring_motion import rule_clips

    from cbil_taichi.runtime import init_taichi
    from cbil_taichi.video.clips import TEST, TRAIN, ClipSet
    from cbil_taichi.video.reference import draw_tracks
    from cbil_taichi.video.scene import load_scene
    from cbil_taichi.video.track_reference import load_track_reference

    init_taichi()
    scene = load_scene("zebrafish_ring")
    data = Path(os.environ.get("CBIL_DATA", ROOT.parent / "shared" / "data")) / "epfl_zebrafish_ring6"
    pieces = load_track_reference([data / f for f in scene.train], scene, splits=("train",), min_frames=150)
    rng = np.random.default_rng(args.seed)
    clips, sources, real = [], [], []
    for piece in pieces:
        for speed in SPEEDS:
            tracks = dataclasses.replace(piece.tracks, fps=piece.tracks.fps * speed).resample(30.0)
            for a in range(0, tracks.num_frames - T, 3000):
                frames = draw_tracks(tracks.slice(a, min(a + 3000, tracks.num_frames)), scene)
                n = len(frames) // T
                c = frames[:n * T].reshape(n, T, *frames.shape[1:])[::args.every]
                clips.append(c)
                sources += [f"{piece.file}@x{speed:.2f}"] * len(c)
                real += [speed == 1.0] * len(c)
        print(f"{piece.file}: drawn", flush=True)
    for name in RULES:
        c = rule_clips(scene, name, 8, args.sim_seconds / 8, seed=args.seed)
        c = c.reshape(-1, *c.shape[2:])
        clips.append(c)
        sources += [f"sim:{name}"] * len(c)
        real += [False] * len(c)
        print(f"{name}: {len(c)} clips", flush=True)
    clips = np.concatenate(clips).astype(bool)
    split = np.where(rng.random(len(clips)) < 0.1, TEST, TRAIN).astype(np.uint8)
    ClipSet(clips, split, np.asarray(sources, dtype=np.str_), 30.0).save(args.out)
    print(f"wrote {args.out}: {len(clips)} clips ({int(np.sum(real))} real as recorded), "
          f"foreground {100 * clips.mean():.2f} %")


if __name__ == "__main__":
    main()
