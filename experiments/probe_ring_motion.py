"""Do an MVAE's latents carry the ring fish's motion? Linear probes on z of drawn ring clips.

    python experiments/probe_ring_motion.py [--mvae M.npz] [--minutes 10] [--framing scene|camera]

Real clips: a validation trial of the EPFL ring (never a training one), drawn in the `zebrafish_ring` scene at
30 fps, non-overlapping 10-frame clips. Each probe is a logistic regression on z telling real clips from
one alternative, trained on the first 70 % of the time (and of the simulated schools) and tested on the rest:

* ``faster``: the same tracks played 1.5 times faster (speed and turning changed, positions and sizes not);
* ``boids``, ``circling``, ``random``: rule schools of 6 fish in the ring, drawn by the same renderer.

``--framing camera`` draws the camera's whole 1024 px frame (a body length is 2.1 clip pixels), ``scene``
the scene's own frame (the tank's box, 3.9 px). Accuracy near 0.5 means D cannot tell them apart either.
Findings: docs/ring.md ("What the MVAE sees").
"""

import argparse
import dataclasses
import os
import sys
from pathlib import Path

import numpy as np
from sklearn.linear_model import LogisticRegression
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

ROOT = Path(__file__).resolve().parents[1]
T = 10
STEP = 1  # frames between a clip's frames (set by --frame-step)


def data_root() -> Path:
    return Path(os.environ.get("CBIL_DATA", ROOT.parent / "shared" / "data"))


def camera_framing(scene):
    """The scene drawn in the camera's whole 1024 px frame instead of its tank's box."""
    ox, oy = scene.origin_px
    x0, y0, x1, y1 = scene.tank_px
    return dataclasses.replace(scene, origin_px=(0.0, 0.0), frame_size=(1024, 1024),
                               tank_px=(x0 + ox, y0 + oy, x1 + ox, y1 + oy))


def clips_of(frames: np.ndarray) -> np.ndarray:
    """Non-overlapping clips of T frames, STEP frames apart."""
    span = T * STEP
    n = len(frames) // span
    return frames[:n * span].reshape(n, T, STEP, *frames.shape[1:])[:, :, 0]


def real_clips(scene, minutes: float, speedup: float = 1.0) -> np.ndarray:
    from cbil_taichi.video.reference import draw_tracks
    from cbil_taichi.video.track_reference import load_track_reference

    path = data_root() / "epfl_zebrafish_ring6" / scene.validation[0]
    piece = max(load_track_reference([path], scene, splits=("validation",)), key=lambda p: p.tracks.num_frames)
    tracks = piece.tracks.slice(0, int(minutes * 60 * piece.tracks.fps))
    if speedup != 1.0:
        tracks = dataclasses.replace(tracks, fps=tracks.fps * speedup)
    tracks = tracks.resample(30.0)
    out = []
    for a in range(0, tracks.num_frames - T, 3000):
        out.append(clips_of(draw_tracks(tracks.slice(a, min(a + 3000, tracks.num_frames)), scene)))
    return np.concatenate(out)


def rule_clips(scene, name: str, envs: int, seconds: float, seed: int = 0) -> np.ndarray:
    from cbil_taichi.config import SimConfig
    from cbil_taichi.report.compare_run import make_controller
    from cbil_taichi.report.run import film_school
    from cbil_taichi.sim.school import School
    from cbil_taichi.render.scene_renderer import make_scene_renderer

    school = School(scene.species_config, scene.cage, SimConfig(num_agents=scene.fish, num_envs=envs, seed=seed))
    school.reset(seed)
    ctrl = make_controller(name, scene, seed=seed)
    ctrl.bind(school)
    renderer = make_scene_renderer(scene, envs, scene.fish)
    _, clips = film_school(school, ctrl, renderer, 5.0, seconds, T * STEP)
    clips = clips.reshape(envs, -1, T, STEP, *clips.shape[-2:])[:, :, :, 0]
    return clips  # [E, C, T, H, W]


def probe(z_real: np.ndarray, z_other: np.ndarray, other_order: np.ndarray) -> float:
    """Held-out accuracy: the first 70 % of each side's time (or schools) trains, the rest tests."""
    cut_r, cut_o = int(0.7 * len(z_real)), int(0.7 * len(z_other))
    x_train = np.concatenate([z_real[:cut_r], z_other[other_order[:cut_o]]])
    y_train = np.concatenate([np.zeros(cut_r), np.ones(cut_o)])
    x_test = np.concatenate([z_real[cut_r:], z_other[other_order[cut_o:]]])
    y_test = np.concatenate([np.zeros(len(z_real) - cut_r), np.ones(len(z_other) - cut_o)])
    clf = make_pipeline(StandardScaler(), LogisticRegression(max_iter=3000, C=0.5))
    clf.fit(x_train, y_train)
    # balanced accuracy: the two sides have different counts
    pred = clf.predict(x_test)
    return float(0.5 * ((pred[y_test == 0] == 0).mean() + (pred[y_test == 1] == 1).mean()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mvae", default=None)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--framing", choices=("scene", "camera"), default="scene")
    ap.add_argument("--envs", type=int, default=8)
    ap.add_argument("--frame-step", type=int, default=1, help="simulation frames between a clip's frames")
    args = ap.parse_args()
    global STEP
    STEP = args.frame_step
    sys.path.insert(0, str(ROOT))
    from cbil_taichi.mvae.checkpoint import load_frozen_mvae
    from cbil_taichi.runtime import init_taichi
    from cbil_taichi.video.scene import load_scene

    init_taichi()
    scene = load_scene("zebrafish_ring")
    if args.framing == "camera":
        scene = camera_framing(scene)
    mvae, path = load_frozen_mvae(args.mvae)
    enc = lambda c: mvae.encode(c.astype(np.float32))  # noqa: E731
    real = real_clips(scene, args.minutes)
    z_real = np.concatenate([enc(real[i:i + 512]) for i in range(0, len(real), 512)])
    fg = real.mean()
    print(f"MVAE {path.name}, framing {args.framing}, frame step {STEP}: {len(real)} real clips ({args.minutes:g} min of "
          f"{scene.validation[0]}), foreground {100 * fg:.2f} %")
    faster = real_clips(scene, args.minutes / 1.5, speedup=1.5)
    z_fast = np.concatenate([enc(faster[i:i + 512]) for i in range(0, len(faster), 512)])
    print(f"| alternative | held-out balanced accuracy |\n|---|---:|\n| faster (x1.5) | "
          f"{probe(z_real, z_fast, np.arange(len(z_fast))):.3f} |", flush=True)
    seconds = args.minutes * 60.0 / args.envs
    for name in ("boids", "circling", "random"):
        c = rule_clips(scene, name, args.envs, seconds)
        e, k = c.shape[:2]
        z = enc(c.reshape(e * k, *c.shape[2:]))
        order = np.arange(e * k)  # school by school: the last 30 % of the schools test
        print(f"| {name} | {probe(z_real, z, order):.3f} |", flush=True)


if __name__ == "__main__":
    main()
