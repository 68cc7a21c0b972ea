"""Held-out reconstruction of an MVAE per real source: which recordings are hard to draw?

    python experiments/mvae_per_source.py --data runs/mvae/clips_s2.npz [--mvae cbil_taichi/priors/mvae.npz]

Uses the training run's split (the clip set's test block) and the same baseline as the shipped
metrics: every pixel's mean over the real training clips. Prints, per real source, the held-out
clips' BCE, the baseline's BCE and their ratio (the MVAE's target is on all real clips together).
"""

import argparse

import numpy as np
import torch

from cbil_taichi.mvae.checkpoint import load_mvae
from cbil_taichi.mvae.train import evaluate, pixel_baseline, split_indices
from cbil_taichi.video.clips import ClipSet


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mvae", default="cbil_taichi/priors/mvae.npz")
    ap.add_argument("--data", required=True, help="the clip set the MVAE was trained on")
    ap.add_argument("--seed", type=int, default=0, help="the training run's --seed")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    model, _ = load_mvae(args.mvae)
    clips = ClipSet.load(args.data)
    train, test, _ = split_indices(clips, args.seed)
    source = clips.source.astype(str)
    real = ~np.char.startswith(source, "sim:")
    baseline = pixel_baseline(clips.clips[train[real[train]]])
    print("| source | held-out clips | BCE | baseline BCE | ratio |\n|---|---:|---:|---:|---:|")
    for name in sorted(set(source[real])):
        idx = test[source[test] == name]
        if len(idx):
            r = evaluate(model, clips.clips[idx], baseline)
            print(f"| {name} | {len(idx)} | {r['recon_bce']:.4f} | {r['baseline_bce']:.4f} | {r['bce_ratio']:.3f} |")
    idx = test[real[test]]
    r = evaluate(model, clips.clips[idx], baseline)
    print(f"| all real | {len(idx)} | {r['recon_bce']:.4f} | {r['baseline_bce']:.4f} | {r['bce_ratio']:.3f} |")


if __name__ == "__main__":
    main()
