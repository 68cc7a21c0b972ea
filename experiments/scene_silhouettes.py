"""How should rendered fish look to match segmented ones? test_B's tracks drawn several ways against its video.

    python experiments/scene_silhouettes.py [--scene zebrafish_tank]

Every variant draws idtracker.ai's test_B trajectories in the scene's framing (scene_camera) and compares them
frame by frame with the segmented, letterboxed test_B.avi (both at the video's 28.07 fps, all 508 frames):
foreground fraction (ratio to the video's), mean per-frame IoU, and the mean and median absolute per-frame
difference of the foreground centroids (clip pixels). Variants: point sampling at the pixel centres
(SilhouetteRenderer) or "any" coverage (SupersampledRenderer, with ``grow_px``), the species' body width
(``width_ratio`` 0.13) or wider ones, and without moving the fish back onto the tracked blob centroid.
"""

import argparse
import sys
import dataclasses
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))  # its helpers
from reference_data import data_root  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DATA = data_root() / "idtrackerai_zebrafish8"
VIDEO_FPS = 28.07


def centroid(frames: np.ndarray) -> np.ndarray:
    v, u = np.mgrid[0:frames.shape[1], 0:frames.shape[2]] + 0.5
    m = frames.astype(np.float64)
    total = m.sum(axis=(1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.stack([(m * u).sum(axis=(1, 2)) / total, (m * v).sum(axis=(1, 2)) / total], axis=1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="zebrafish_tank")
    ap.add_argument("--data", default=str(DATA))
    args = ap.parse_args()
    from cbil_taichi.runtime import init_taichi

    init_taichi()
    from cbil_taichi.render.tracks import render_tracks
    from cbil_taichi.render import scene_renderer as sr
    from cbil_taichi.video import reference as ref
    from cbil_taichi.video.scene import load_scene
    from cbil_taichi.video.tracks import load_tracks

    data = Path(args.data)
    scene = load_scene(args.scene)
    video = ref.reference_windows(data / "test_B.avi", scene).frames
    cv = centroid(video)
    track_file = data / "test_trajectories_idtrackerai.npy"
    body = scene.species_config.rig.get("width_ratio")
    print(f"video: foreground {100 * video.mean():.3f} % of {len(video)} frames ({scene.name}, species body width "
          f"{body} BL, scene body width {scene.rig.get('width_ratio')} BL)")
    variants = [("point sampling, species body", dict(supersample=1, grow_px=0.0, rig={})),
                ("point sampling, width 0.2", dict(supersample=1, grow_px=0.0, rig={"width_ratio": 0.2})),
                ("any coverage, grow 0, species body", dict(grow_px=0.0, rig={})),
                ("any coverage, grow 0, width 0.2", dict(grow_px=0.0, rig={"width_ratio": 0.2})),
                ("any coverage, grow 0.055, species body", dict(grow_px=0.055, rig={})),
                ("any coverage, grow 0.055, width 0.2 (scene)", dict(grow_px=0.055, rig={"width_ratio": 0.2})),
                ("any coverage, grow 0.055, width 0.25", dict(grow_px=0.055, rig={"width_ratio": 0.25})),
                ("any coverage, grow 0.1, width 0.2", dict(grow_px=0.1, rig={"width_ratio": 0.2}))]
    rows = []
    for name, change in variants:
        s = dataclasses.replace(scene, **change)
        rows.append((name, ref.reference_windows(track_file, s, fps=VIDEO_FPS).frames))
    # the scene's look, fish centred on the tracked point instead of their silhouette centroid
    tracks = load_tracks(track_file, fps=VIDEO_FPS)
    renderer = sr.make_scene_renderer(scene, 32, 8)
    rows.append(("scene look, no centroid shift",
                 render_tracks(scene.px_to_world(tracks.positions + 0.5), tracks.fps,
                               tracks.body_length * scene.metres_per_px, camera=sr.scene_camera(scene),
                               renderer=renderer)))
    print(f"{'variant':>46} | fg ratio | IoU   | centroid diff mean (du, dv) | median |d|")
    for name, frames in rows:
        inter, union = (frames & video).sum(axis=(1, 2)), (frames | video).sum(axis=(1, 2))
        iou = np.mean(inter[union > 0] / union[union > 0])
        d = centroid(frames) - cv
        print(f"{name:>46} | {frames.mean() / video.mean():8.3f} | {iou:.3f} | ({np.nanmean(d[:, 0]):+.2f}, "
              f"{np.nanmean(d[:, 1]):+.2f}) px             | {np.nanmedian(np.abs(d)):.2f} px")


if __name__ == "__main__":
    main()
