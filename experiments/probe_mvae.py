"""Does the MVAE's latent carry motion, not only appearance? Linear probes on z of rendered schools.

    python experiments/probe_mvae.py [--mvae cbil_taichi/priors/mvae.npz] [--envs 20] [--clips 10]

Two probes, each a logistic regression on z = encode(clip), trained on the clips of the first 3/4
of the environments and tested on the rest (no school is in both):

1. clockwise vs counterclockwise circling: same fish count, camera (top-down) and speed range,
   so only the direction of motion tells them apart;
2. polarised vs milling vs disordered schools (Boids with strong alignment, circling, random
   wandering), same fish count and camera.
"""

import argparse
import time

import numpy as np
from sklearn.linear_model import LogisticRegression
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler


def probe(model, groups, envs, clips, fish, seed, camera):
    from cbil_taichi.video.synthetic import render_behaviour_clips

    xs, ys, env_ids = [], [], []
    for label, behaviours in enumerate(groups):
        for k, behaviour in enumerate(behaviours):
            c = render_behaviour_clips(behaviour, camera, envs, fish, clips, seed=seed + 17 * label + k)
            xs.append(model.encode(c.astype(np.float32)))
            ys.append(np.full(len(c), label))
            env_ids.append(np.repeat(np.arange(envs), clips))
    x, y, env = np.concatenate(xs), np.concatenate(ys), np.concatenate(env_ids)
    train = env < int(0.75 * envs)
    clf = make_pipeline(StandardScaler(), LogisticRegression(max_iter=2000, C=0.5))
    clf.fit(x[train], y[train])
    return float(clf.score(x[~train], y[~train])), int((~train).sum())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mvae", default="cbil_taichi/priors/mvae.npz")
    ap.add_argument("--envs", type=int, default=20)
    ap.add_argument("--clips", type=int, default=10, help="clips per environment")
    ap.add_argument("--fish", type=int, default=50)
    ap.add_argument("--seed", type=int, default=1000, help="seeds unseen in training data")
    ap.add_argument("--cameras", nargs="+", default=["top", "side"], choices=["top", "side"])
    args = ap.parse_args()
    from cbil_taichi.mvae.checkpoint import load_mvae
    from cbil_taichi.runtime import init_taichi

    init_taichi()
    model, _ = load_mvae(args.mvae)
    t0 = time.perf_counter()
    for camera in args.cameras:
        acc, n = probe(model, [["clockwise"], ["counterclockwise"]], args.envs, args.clips, args.fish, args.seed,
                       camera)
        print(f"{camera:>4} camera  clockwise vs counterclockwise:           held-out accuracy {acc:.3f} ({n} clips)")
        acc, n = probe(model, [["polarised"], ["clockwise", "counterclockwise"], ["disordered"]], args.envs,
                       args.clips, args.fish, args.seed + 500, camera)
        print(f"{camera:>4} camera  polarised vs milling vs disordered:      held-out accuracy {acc:.3f} ({n} clips)")
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
