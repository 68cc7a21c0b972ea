"""Loading one 31-minute EPFL ring trial as a reference (idTracker text -> Tracks, the ring fit, gap
splitting), against numpy's ``np.loadtxt`` of the same file in the same run (the peer: parsing alone).

    python benchmarks/bench_reference.py [--trial 1] [--seconds 5]
"""

import argparse

import numpy as np

from cbil_taichi.video.scene import load_scene
from cbil_taichi.video.track_reference import load_track_reference
from reference_data import data_root
from timing import calls_per_second


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trial", type=int, default=1)
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args()
    path = data_root() / "epfl_zebrafish_ring6" / f"trial_{args.trial}_trajectories_nogaps.txt"
    scene = load_scene("zebrafish_ring")
    pieces = load_track_reference([path], scene)
    frames = sum(p.tracks.num_frames for p in pieces)
    peer = calls_per_second(lambda: np.loadtxt(path, skiprows=1), args.seconds)
    ours = calls_per_second(lambda: load_track_reference([path], scene), args.seconds)
    print(f"{path.name}: {frames} frames ({frames / scene.fps / 60:.1f} min) in {len(pieces)} piece(s)")
    print(f"np.loadtxt alone: {1 / peer:.3f} s;  load_track_reference: {1 / ours:.3f} s "
          f"({peer / ours:.2f}x the time of parsing alone)")


if __name__ == "__main__":
    main()
