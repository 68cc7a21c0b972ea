"""The appearance gap on test_B: can a linear probe on MVAE latents tell segmented video from rendering?

    python experiments/appearance_gap.py [--mvae cbil_taichi/priors/mvae.npz] [--scene zebrafish_tank]
        [--stride 2] [--sim-envs 16] [--sim-seconds 20] [--save-clips DIR] [--threads 1]

idtracker.ai's test_B.avi has both a video and tracks of the same 508 frames, so the same fish can be turned
into clips two ways (cbil_taichi.video.reference, in the scene's framing):

* ``video``: segmented (BackgroundSegmenter) and letterboxed to 64 x 64;
* ``tracks``: the trajectories drawn by the scene renderer through the scene camera.

Each path gives clips of 10 frames at 30 fps every ``--stride`` frames. The probe is StandardScaler +
LogisticRegression (as experiments/probe_mvae.py) on z = model.encode(clips), held out by time: the recording
is cut into ``--folds`` contiguous blocks, the probe trains on the clips of all blocks but one and is tested on
the left-out block (clips within one clip length of a block edge are dropped from training, so no training clip
shares a frame with a test clip); the accuracy is the mean over folds. 0.5 means the two are indistinguishable
(the target is <= 0.65). The same probe then compares video clips with simulated schools of the scene's species
in the scene's tank, rendered by the scene renderer: Boids (cbil_taichi/controllers/boids.py) and the random
walk (cbil_taichi/controllers/random_walk.py); there the folds split the simulated environments too.

Baselines (skip with ``--no-baselines``): the same probe against the tracks drawn the earlier way (``cbil clips``:
the automatic track_camera frames the tracks, not the video; point sampling at 64 x 64) and drawn in the scene
framing with point sampling and the species' own body. Printed besides: foreground fraction and foreground centroid statistics of every path, the per-clip centroid
difference and per-frame IoU of video against tracks. ``--save-clips DIR`` writes each path's clips as a clip
set (.npz) for `cbil latents` (the t-SNE figure).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))  # its helpers
from reference_data import data_root  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DATA = data_root() / "idtrackerai_zebrafish8"
VIDEO_FPS = 28.07  # test_B.avi's rate; its trajectory file rounds it to 28


def centroids(clips: np.ndarray) -> np.ndarray:
    """(u, v) foreground centroid of each clip [N, T, H, W] (pixel centres), NaN where empty."""
    n, _, h, w = clips.shape
    mass = clips.reshape(n, -1, h, w).sum(axis=(1,))
    total = mass.sum(axis=(1, 2)).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = (mass.sum(axis=1) * (np.arange(w) + 0.5)).sum(axis=1) / total
        v = (mass.sum(axis=2) * (np.arange(h) + 0.5)).sum(axis=1) / total
    return np.stack([u, v], axis=1)


def describe(name: str, clips: np.ndarray) -> str:
    fg = clips.any(axis=(0, 1))
    rows, cols = np.flatnonzero(fg.any(axis=1)), np.flatnonzero(fg.any(axis=0))
    c = centroids(clips)
    return (f"{name:>10}: {len(clips):4d} clips, foreground {100 * clips.mean():.2f} % (per clip sd "
            f"{100 * clips.mean(axis=(1, 2, 3)).std():.2f}), rows {rows.min()}-{rows.max()}, cols "
            f"{cols.min()}-{cols.max()}, centroid (u, v) mean ({np.nanmean(c[:, 0]):.1f}, {np.nanmean(c[:, 1]):.1f}) "
            f"sd ({np.nanstd(c[:, 0]):.1f}, {np.nanstd(c[:, 1]):.1f})")


def block_of(starts: np.ndarray, length: int, folds: int) -> np.ndarray:
    """Fold of each clip by its start frame: ``folds`` equal contiguous blocks of ``length`` frames."""
    return np.minimum((starts * folds) // max(length, 1), folds - 1)


def near_edge(starts: np.ndarray, length: int, folds: int, T: int) -> np.ndarray:
    """Clips that reach within T frames of a block edge (they share frames with the next block's clips)."""
    edges = (np.arange(1, folds) * length) // folds
    s = starts[:, None]
    return np.any((s + T > edges[None, :] - T) & (s < edges[None, :] + T), axis=1)


def probe(za, fa, ea, zb, fb, eb, folds: int) -> float:
    """Mean held-out accuracy of a linear probe telling a from b; f* the fold of each sample, e* True where a
    sample may be tested but never trained on (block edges)."""
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    x = np.concatenate([za, zb])
    y = np.concatenate([np.zeros(len(za)), np.ones(len(zb))])
    fold = np.concatenate([fa, fb])
    edge = np.concatenate([ea, eb])
    accs = []
    for k in range(folds):
        test = fold == k
        train = ~test & ~edge
        if len(np.unique(y[train])) < 2 or len(np.unique(y[test])) < 2:
            continue
        clf = make_pipeline(StandardScaler(), LogisticRegression(max_iter=3000, C=0.5))
        clf.fit(x[train], y[train])
        # balance the classes of the test block
        wa, wb = (y[test] == 0).mean(), (y[test] == 1).mean()
        ok = clf.predict(x[test]) == y[test]
        accs.append(0.5 * ok[y[test] == 0].mean() + 0.5 * ok[y[test] == 1].mean() if wa and wb else ok.mean())
    return float(np.mean(accs))


def simulate(scene, controller_name: str, envs: int, seconds: float, T: int, stride: int, seed: int):
    """Clips [N, T, res, res] of a simulated school in the scene and each clip's environment."""
    from cbil_taichi.config import SimConfig
    from cbil_taichi.controllers.registry import rule_controller
    from cbil_taichi.sim.school import School
    from cbil_taichi.render.scene_renderer import make_scene_renderer

    school = School(scene.species_config, scene.cage, SimConfig(num_agents=scene.fish, num_envs=envs, seed=seed))
    school.reset(seed)
    controller = rule_controller("boids" if controller_name == "boids" else "random_walk", seed=seed)
    controller.bind(school)
    renderer = make_scene_renderer(scene, envs, scene.fish)
    for _ in range(int(round(3.0 / school.dt))):  # warm-up
        school.step(controller.act(school))
    steps = int(round(seconds / school.dt))
    frames = np.empty((steps, envs, scene.res, scene.res), bool)
    t0 = time.perf_counter()
    for t in range(steps):
        school.step(controller.act(school))
        frames[t] = renderer.render_school(school)
    elapsed = time.perf_counter() - t0
    starts = np.arange(0, steps - T + 1, stride)
    clips = np.stack([frames[s:s + T] for s in starts], axis=0)  # [C, T, E, H, W]
    clips = clips.transpose(2, 0, 1, 3, 4).reshape(-1, T, scene.res, scene.res)
    env = np.repeat(np.arange(envs), len(starts))
    return clips, env, steps * envs / elapsed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mvae", default=str(ROOT / "cbil_taichi" / "priors" / "mvae.npz"))
    ap.add_argument("--scene", default="zebrafish_tank")
    ap.add_argument("--data", default=str(DATA), help="folder with test_B.avi and test_trajectories_idtrackerai.npy")
    ap.add_argument("--stride", type=int, default=2, help="frames between clip starts (default 2)")
    ap.add_argument("--folds", type=int, default=5, help="contiguous time blocks (default 5)")
    ap.add_argument("--sim-envs", type=int, default=16)
    ap.add_argument("--sim-seconds", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    ap.add_argument("--save-clips", default=None, metavar="DIR", help="write each path's clips as DIR/<path>.npz")
    ap.add_argument("--no-baselines", dest="baselines", action="store_false",
                    help="skip the probes of the earlier track drawings")
    args = ap.parse_args()

    import torch

    torch.set_num_threads(args.threads)
    from cbil_taichi.mvae.checkpoint import load_mvae
    from cbil_taichi.runtime import init_taichi
    from cbil_taichi.video.clips import ClipSet
    from cbil_taichi.video.scene import load_scene
    from cbil_taichi.video.reference import reference_windows

    init_taichi()
    data = Path(args.data)
    if not (data / "test_B.avi").is_file():
        raise SystemExit(f"test_B.avi not found in {data}; pass --data")
    scene = load_scene(args.scene)
    model, _ = load_mvae(args.mvae)
    T = model.config.frames
    t0 = time.perf_counter()
    video = reference_windows(data / "test_B.avi", scene, T=T, stride=args.stride, test_fraction=0.0)
    tracks = reference_windows(data / "test_trajectories_idtrackerai.npy", scene, T=T, stride=args.stride,
                               test_fraction=0.0, fps=VIDEO_FPS)
    assert np.array_equal(video.starts, tracks.starts)
    print(f"scene {scene.name}: {scene.fish} fish, cage {scene.cage.shape} {scene.cage.width:.3f} x "
          f"{scene.cage.length:.3f} x {scene.cage.depth:.2f} m, fish {scene.fish_px:.2f} px, tank in clip pixels "
          f"{tuple(round(v, 2) for v in scene.tank_image_box)}  ({time.perf_counter() - t0:.0f} s to make clips)")
    vc, tc = video.clips.clips, tracks.clips.clips
    print(describe("video", vc))
    print(describe("tracks", tc))
    d = centroids(tc) - centroids(vc)
    ratio = tc.mean(axis=(1, 2, 3)) / np.maximum(vc.mean(axis=(1, 2, 3)), 1e-9)
    vf, tf = video.frames, tracks.frames
    inter, union = (vf & tf).sum(axis=(1, 2)), (vf | tf).sum(axis=(1, 2))
    iou = inter[union > 0] / union[union > 0]
    print(f"tracks - video per clip: centroid difference |du| median {np.nanmedian(np.abs(d[:, 0])):.2f} max "
          f"{np.nanmax(np.abs(d[:, 0])):.2f}, |dv| median {np.nanmedian(np.abs(d[:, 1])):.2f} max "
          f"{np.nanmax(np.abs(d[:, 1])):.2f}, mean (du, dv) ({np.nanmean(d[:, 0]):+.2f}, {np.nanmean(d[:, 1]):+.2f}) px; "
          f"foreground ratio median {np.median(ratio):.2f} (5-95 % {np.percentile(ratio, 5):.2f}-"
          f"{np.percentile(ratio, 95):.2f}); per-frame IoU mean {iou.mean():.3f}")

    length = int(video.starts.max()) + T
    fold = block_of(video.starts, length, args.folds)
    edge = near_edge(video.starts, length, args.folds, T)
    zv = model.encode(vc.astype(np.float32))
    zt = model.encode(tc.astype(np.float32))
    acc = probe(zv, fold, edge, zt, fold, edge, args.folds)
    print(f"probe video vs tracks (same frames):        held-out accuracy {acc:.3f}  ({len(zv)} + {len(zt)} clips, "
          f"{args.folds} time blocks)")
    if args.baselines:
        import dataclasses

        from cbil_taichi.render.tracks import render_tracks
        from cbil_taichi.video.tracks import load_tracks
        from cbil_taichi.video.windows import windows_to_clipset

        raw = load_tracks(data / "test_trajectories_idtrackerai.npy", fps=VIDEO_FPS)
        frames = render_tracks(raw.positions, raw.fps, raw.body_length, res=scene.res)  # automatic track_camera
        old = windows_to_clipset(frames, raw.fps, "old", T=T, stride=args.stride, test_fraction=0.0).clips
        point = dataclasses.replace(scene, supersample=1, grow_px=0.0, rig={})
        plain = reference_windows(data / "test_trajectories_idtrackerai.npy", point, T=T, stride=args.stride,
                                  test_fraction=0.0, fps=VIDEO_FPS).clips.clips
        for name, clips in (("before: tracks framed by track_camera, point-sampled", old),
                            ("scene camera, point-sampled species body", plain)):
            print(describe("baseline", clips) + f"  [{name}]")
            zb = model.encode(clips.astype(np.float32))
            acc = probe(zv, fold, edge, zb, fold, edge, args.folds)
            print(f"probe video vs {name}: held-out accuracy {acc:.3f}")
    sets = {"test_B_video": vc, "test_B_tracks_scene": tc}
    for name in ("boids", "random_walk"):
        sc, env, fps = simulate(scene, "boids" if name == "boids" else "random", args.sim_envs, args.sim_seconds, T,
                                args.stride, args.seed)
        print(describe(name, sc) + f"  ({fps:.0f} rendered frames/s with the simulation)")
        zs = model.encode(sc.astype(np.float32))
        acc = probe(zv, fold, edge, zs, env % args.folds, np.zeros(len(zs), bool), args.folds)
        print(f"probe video vs {name + ' (scene)':<27} held-out accuracy {acc:.3f}  ({len(zv)} + {len(zs)} clips)")
        sets[f"sim_{name}_scene"] = sc
    if args.save_clips:
        out = Path(args.save_clips)
        out.mkdir(parents=True, exist_ok=True)
        for name, clips in sets.items():
            path = out / f"{name}.npz"
            ClipSet(clips, np.zeros(len(clips), np.uint8), np.full(len(clips), name)).save(path)
            print(f"wrote {path}")
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
