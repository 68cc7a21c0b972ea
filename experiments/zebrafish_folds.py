"""Does the held-out block decide the latent JS? Each fifth of test_B against the rest, and every controller.

    python experiments/zebrafish_folds.py [--prior NAME=PATH ...] [--folds 5] [--episodes 8] [--seconds 20]

The recording (idtracker.ai's test_B, ../shared/data/idtrackerai_zebrafish8) is cut into ``--folds``
equal time blocks. For each block: the latent JS of the real clips of the other blocks to this block's
(the floor: how far the fish's own behaviour in the rest of the video is from it), and of each
controller's clips to it (8 schools x 20 s, as benchmarks/zebrafish_imitation.py simulates them). All
clips under the tank's 8 symmetries, transitions that straddle two blocks dropped. Without --prior it
compares the shipped cbil prior (cbil_taichi/priors/zebrafish_none) with Boids and the random walk.
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import zebrafish_imitation as zi  # noqa: E402  (its scene, controllers and simulation)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--prior", action="append", default=[], metavar="NAME=PATH")
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if not zi.DATA.is_dir():
        print(f"error: {zi.DATA} not found: this benchmark needs the idtracker.ai zebrafish recording", file=sys.stderr)
        return 2
    if args.folds < 2:
        print(f"error: --folds {args.folds}: use 2 or more", file=sys.stderr)
        return 2
    priors = {"cbil": zi.ROOT / "cbil_taichi" / "priors" / "zebrafish_none.npz"}
    for item in args.prior:
        name, _, path = item.partition("=")
        if not path:
            print(f"error: --prior {item}: give NAME=PATH", file=sys.stderr)
            return 2
        priors[name] = Path(path)

    from cbil_taichi.mvae.checkpoint import load_frozen_mvae
    from cbil_taichi.metrics import js_divergence
    from cbil_taichi.runtime import init_taichi
    from cbil_taichi.video.scene import load_scene
    from cbil_taichi.video.reference import reference_windows
    from cbil_taichi.video.symmetry import symmetric_copies

    init_taichi()
    t0 = time.perf_counter()
    scene = load_scene("zebrafish_tank")
    mvae, _ = load_frozen_mvae(None)
    windows = reference_windows(zi.DATA / "test_B.avi", scene, T=int(mvae.config.clip_shape[0]), stride=1,
                                test_fraction=0.0)
    starts = windows.source_starts
    num_source = int(len(windows.frames))
    z = np.stack([mvae.encode(c.astype(np.float32)) for c in symmetric_copies(windows.clips.clips, scene)])
    edges = np.linspace(0, num_source, args.folds + 1)
    block = np.searchsorted(edges, starts, side="right") - 1
    t = int(mvae.config.clip_shape[0])
    last = starts + 2 * t - 1  # the last frame of a transition's second clip
    whole = block == np.searchsorted(edges, last, side="right") - 1  # both clips of a transition in the block

    factories = zi.controllers(scene.species_config, priors)
    names = [*priors, "boids", "random walk"]
    generated = {}
    for name in names:
        _, clips = zi.simulate(scene, factories[name], args.episodes, args.seconds, args.seed)
        generated[name] = mvae.encode(clips.astype(np.float32))

    print(f"test_B, {num_source} source frames in {args.folds} blocks; latent JS to each block")
    print("| block (source frames) | real, other blocks | " + " | ".join(names) + " |")
    print("|---|" + "---:|" * (len(names) + 1))
    for k in range(args.folds):
        held = whole & (block == k)
        rest = whole & (block != k)
        z_held = z[:, held].reshape(-1, z.shape[-1])
        z_rest = z[:, rest][:, ::3].reshape(-1, z.shape[-1])
        row = [js_divergence(z_rest, z_held, seed=0)] + [js_divergence(generated[n], z_held, seed=0) for n in names]
        print(f"| {k + 1} ({int(edges[k])}-{int(edges[k + 1])}) | " + " | ".join(f"{v:.3f}" for v in row) + " |")
    print(f"({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
