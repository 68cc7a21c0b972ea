"""Speed percentiles and median wall distance of priors and rule controllers in the ring, beside a real trial's.

    python experiments/ring_speeds.py [--trial 6] random runs/ring_final_cbil_s0/prior.npz ...

Each controller drives 4 rings of 6 zebrafish for 60 s after 5 s (animation mode), resampled to the recording's
15 fps; speeds in body lengths per second (5th, 25th, 50th, 75th, 95th percentiles), as `cbil compare` computes
them. Found: the priors of the second round's first tries swam at the species' minimum speed (docs/ring.md).
"""

import argparse
import os
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("controllers", nargs="+", help="rule controller names (random, boids, ...) or prior .npz files")
    ap.add_argument("--trial", type=int, default=6, help="the real ring trial to measure beside them")
    args = ap.parse_args()
    from cbil_taichi.runtime import init_taichi

    init_taichi()
    from cbil_taichi.config import SimConfig
    from cbil_taichi.learn.prior import load_prior
    from cbil_taichi.metrics.collective import speed
    from cbil_taichi.report.compare_run import make_controller
    from cbil_taichi.report.run import film_school
    from cbil_taichi.sim.school import School
    from cbil_taichi.video.scene import load_scene
    from cbil_taichi.video.track_reference import load_track_reference
    from cbil_taichi.video.tracks import Tracks

    scene = load_scene("zebrafish_ring")
    bl, cage = scene.species_config.body_length, scene.cage
    data = Path(os.environ.get("CBIL_DATA", ROOT.parent / "shared" / "data")) / "epfl_zebrafish_ring6"
    pieces = load_track_reference([data / f"trial_{args.trial}_trajectories_nogaps.txt"], scene, min_frames=150)
    world = [scene.px_to_world(p.tracks.positions + 0.5) for p in pieces]

    def show(name, positions, fps):
        v = np.concatenate([speed(p, fps, bl).ravel() for p in positions])
        wall = np.median(np.concatenate([cage.side_clearance(p).ravel() for p in positions])) / bl
        pct = ", ".join(f"{x:.2f}" for x in np.percentile(v[np.isfinite(v)], [5, 25, 50, 75, 95]))
        print(f"{name}: speed percentiles 5/25/50/75/95 {pct} BL/s; median wall distance {wall:.2f} BL")

    show(f"real trial {args.trial}", world, pieces[0].tracks.fps)
    for name in args.controllers:
        school = School(scene.species_config, cage, SimConfig(num_agents=6, num_envs=4, seed=0, mode="animation"))
        school.reset(0)
        prior = load_prior(name) if name.endswith(".npz") else None
        ctrl = make_controller(name, scene, prior)
        ctrl.bind(school)
        pos, _ = film_school(school, ctrl, None, 5.0, 60.0, 10)
        fps = pieces[0].tracks.fps
        show(name, [Tracks(pos[e].astype(np.float64), 1.0 / school.dt, units="m").resample(fps).positions
                    for e in range(4)], fps)


if __name__ == "__main__":
    main()
