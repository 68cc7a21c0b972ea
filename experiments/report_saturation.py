"""Why does a column of `cbil report` saturate? Four measurements of one entry of references.toml.

    python experiments/report_saturation.py --entry aggregation [--method boids] [--data DIR]
        [--episodes 4] [--seconds 20] [--retime 2] [--depth-bl 3]

For the entry's reference and one controller (a rule controller, or a learned method's shipped prior):

1. **floor**: the latent JS of the recording's own training block to its held-out block (the `real` row of
   the report): how far the fish's own past is from the held-out seconds.
2. **as shipped**: the controller's latent JS to the held-out block, measured as the report measures it
   (``--episodes`` schools x ``--seconds`` after 3 s), with the leave-one-school-out spread.
3. **variants** of the comparison, each changing one thing: the recording retimed (``--retime F``: its
   tracks linearly interpolated to F times as many frames, so the real fish swim F times slower) and the
   cage made shallow (``--depth-bl D`` body lengths deep instead of the scene's depth, so the simulated school
   is nearly as flat as the filmed one). 0 skips either.
4. **is it the picture or the place?**: (a) the controller's own positions written as a pixel track file
   and drawn through the reference's path (``draw_track_frames``) against the same frames rendered from the
   School: JS 0 means the two drawing paths agree; (b) one school's first ``--seconds`` against its next
   ``--seconds``: how far the same controller is from itself once the school has moved in the frame.

The recordings are read from ``--data`` (default ``$CBIL_DATA``, else ../shared/data).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))  # its helpers
from reference_data import data_root  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def retimed_copy(spec, data: Path, factor: float, folder: Path):
    """The entry's recording with ``factor`` times as many frames (linear interpolation), under ``folder``
    at the same relative path, and the entry with its frames scaled to match."""
    from cbil_taichi.video.tracks import load_tracks

    tracks = load_tracks(spec.path(data), fps=spec.fps)
    src = tracks.positions
    t = np.arange(0.0, len(src) - 1 + 1e-9, 1.0 / factor)
    i0 = np.clip(np.floor(t).astype(int), 0, len(src) - 2)
    w = (t - i0)[:, None, None]
    out = folder / spec.recording
    out.parent.mkdir(parents=True, exist_ok=True)
    np.save(out, (1.0 - w) * src[i0] + w * src[i0 + 1])
    a, b = spec.frames
    return dataclasses.replace(spec, frames=(int(round(a * factor)), min(len(t), int(round(b * factor)))))


def main() -> int:
    from cbil_taichi.report.references import data_folder, load_references

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--entry", default="aggregation")
    ap.add_argument("--method", default="boids", help="boids, rules, or cbil / amp / task (the shipped prior)")
    ap.add_argument("--data", default=None)
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--retime", type=float, default=2.0)
    ap.add_argument("--depth-bl", type=float, default=3.0)
    args = ap.parse_args()
    specs = load_references()
    if args.entry not in specs:
        print(f"error: unknown --entry {args.entry}; known: {', '.join(specs)}", file=sys.stderr)
        return 2
    data = data_folder(args.data) or data_root()
    spec = specs[args.entry]
    if not spec.path(data).is_file():
        print(f"error: {spec.path(data)} not found; pass --data DIR (the folder of the recordings)", file=sys.stderr)
        return 2
    if args.episodes < 3 or args.seconds <= 0 or args.retime < 0 or args.depth_bl < 0:
        print("error: --episodes must be >= 3, --seconds > 0, --retime and --depth-bl >= 0", file=sys.stderr)
        return 2

    import torch

    from cbil_taichi.mvae.checkpoint import load_frozen_mvae
    from cbil_taichi.learn.prior import load_prior
    from cbil_taichi.metrics import js_divergence
    from cbil_taichi.report.references import build_reference
    from cbil_taichi.report.run import (LEARNED, ReportSettings, Runner, find_prior, latent_row, make_controller,
                                        priors_dir)
    from cbil_taichi.runtime import init_taichi
    from cbil_taichi.video.reference import draw_track_frames
    from cbil_taichi.video.scene import load_scene

    torch.set_num_threads(1)
    init_taichi()
    t0 = time.perf_counter()
    mvae, _ = load_frozen_mvae(None)
    prior = None
    if args.method in LEARNED:
        path = find_prior(priors_dir(), spec.prior, args.method)
        if path is None:
            print(f"error: no shipped {args.method} prior for {spec.prior}", file=sys.stderr)
            return 2
        prior = load_prior(path)
    factory = lambda: make_controller(args.method, spec, prior, 0)  # noqa: E731
    settings = ReportSettings(episodes=args.episodes, seconds=args.seconds)
    scene = load_scene(spec.scene)
    t = int(mvae.config.clip_shape[0])

    def measured(ref, scene_):
        runner = Runner(spec, scene_, mvae, settings)
        pos, clips = runner.rollout(factory)
        z = mvae.encode(clips.astype(np.float32))
        return latent_row(z, ref, np.repeat(np.arange(len(pos)), len(z) // len(pos))), pos, clips

    ref = build_reference(spec, data, mvae)
    print(f"{spec.name} ({spec.scene}), {args.method}, {args.episodes} schools x {args.seconds:g} s")
    print(f"1. floor: the recording's training block to its held-out block: "
          f"{js_divergence(ref.train_z, ref.held_z, seed=0):.3f}")
    row, pos, clips = measured(ref, scene)
    print(f"2. as shipped: {row['latent_js']:.3f} +- {row['latent_js_std']:.3f}")
    if args.retime:
        with tempfile.TemporaryDirectory() as tmp:
            slow = retimed_copy(spec, data, args.retime, Path(tmp))
            ref_slow = build_reference(slow, Path(tmp), mvae)
            row_slow, _, _ = measured(ref_slow, scene)
        print(f"3a. recording retimed x{args.retime:g} (real speed median {np.median(ref.held_stats['speed']):.2f} -> "
              f"{np.median(ref_slow.held_stats['speed']):.2f} BL/s): {row_slow['latent_js']:.3f} +- "
              f"{row_slow['latent_js_std']:.3f}")
    if args.depth_bl:
        depth = args.depth_bl * scene.species_config.body_length
        flat = dataclasses.replace(scene, cage=dataclasses.replace(scene.cage, depth=depth))
        row_flat, _, _ = measured(build_reference(spec, data, mvae, scene=flat), flat)
        print(f"3b. cage {depth:g} m deep ({args.depth_bl:g} body lengths) instead of {scene.cage.depth:g} m: "
              f"{row_flat['latent_js']:.3f} +- {row_flat['latent_js_std']:.3f}")
    # 4a: the first school's own positions, drawn as a reference is drawn
    px = scene.world_to_px(pos[0])
    fd, track = tempfile.mkstemp(suffix=".npy")
    os.close(fd)
    try:
        np.save(track, px)
        drawn, _ = draw_track_frames(track, scene, fps=30.0)
    finally:
        os.unlink(track)
    per_school = len(clips) // len(pos)
    direct = clips[:per_school]
    drawn = drawn[: per_school * t].reshape(per_school, t, *drawn.shape[1:])
    zd, zr = mvae.encode(drawn.astype(np.float32)), mvae.encode(direct.astype(np.float32))
    print(f"4a. one school drawn from its tracks against rendered from the School: {js_divergence(zd, zr, seed=0):.3f}")
    twice = dataclasses.replace(settings, episodes=1, seconds=2 * args.seconds)
    runner = Runner(spec, scene, mvae, twice)
    _, long_clips = runner.rollout(factory)
    z = mvae.encode(long_clips.astype(np.float32))
    h = len(z) // 2
    print(f"4b. one school's first {args.seconds:g} s against its next {args.seconds:g} s: "
          f"{js_divergence(z[:h], z[h:], seed=0):.3f}")
    print(f"({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
