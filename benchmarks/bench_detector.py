"""The fish detector's speed: `cbil detect` throughput on test_B at its own size, and training time per epoch.

    python benchmarks/bench_detector.py [--detector zebrafish_tank] [--frames 100] [--threads 1 2]
                                        [--data DS] [--steps 20] [--table]

* detect: frames per second of the whole path of `cbil detect` (decode, resize to the detector's scale, K-frame
  clip, network, peaks) over the first ``--frames`` frames of test_B.avi (1160 x 938), and of the network alone
  on those inputs; the peer in the same run is the detector-free baseline's per-frame work on the same frames
  (decoding, BackgroundSegmenter.apply, blob boxes; its background, fitted once beforehand, is not timed).
* training (with ``--data``, a `cbil synth` dataset): seconds per step of ``--batch`` crops (data loading and
  augmentation included) over ``--steps`` steps after a warm-up, and the epoch of the dataset that follows
  (one pass over its training clips); the peer is the same steps' forward passes alone.
* ``--table``: the evaluation behind docs/detector.md's table (`cbil evaluate-detector` on the dataset's val
  split and on test_B's real frames, with the baseline), run after the timings.

Each thread count is measured in turn; on a machine shared with other jobs the figures move with the load
(printed with the machine line).
"""

import argparse
import subprocess
import sys
import time

import numpy as np
import torch

from cbil_taichi.detect.baseline import blob_boxes, segmenter_sizes
from cbil_taichi.detect.inputs import open_source
from cbil_taichi.detect.model import load_detector, normalise, pad_input, resolve_detector
from cbil_taichi.detect.predict import detect_frames, input_scale, resize_clips
from cbil_taichi.video.io import iter_video
from cbil_taichi.video.segment import BackgroundSegmenter

from machine import cpu_description
from reference_data import data_root


def bench_detect(detector, video, frames: int) -> dict:
    source = open_source(video)
    scale = input_scale(detector, 58.0)
    list(detect_frames(detector, source, scale, max_frames=3))  # warm-up
    t0 = time.perf_counter()
    n = sum(1 for _ in detect_frames(detector, source, scale, threshold=detector.score_threshold, max_frames=frames))
    whole = n / (time.perf_counter() - t0)
    raw = np.stack(list(iter_video(video, max_frames=frames)))
    k = detector.config.frames
    small = resize_clips(raw[None], scale)[0]
    x = pad_input(torch.from_numpy(normalise(small[None, :k])))
    with torch.no_grad():
        detector.model(x)
        t0 = time.perf_counter()
        for _ in range(n):
            detector.model(x)
    net = n / (time.perf_counter() - t0)
    sizes = segmenter_sizes(58.0)
    seg = BackgroundSegmenter(**sizes).fit(raw[:: max(1, len(raw) // 50)])
    t0 = time.perf_counter()
    for f in iter_video(video, max_frames=frames):  # decoding included, as in the detector's path
        blob_boxes(seg.apply(f[None])[0], sizes["min_area_px"])
    base = len(raw) / (time.perf_counter() - t0)
    return {"frames": n, "detect_fps": whole, "network_fps": net, "baseline_fps": base,
            "input": f"{x.shape[-1]}x{x.shape[-2]}"}


def bench_train(data, steps: int, batch: int) -> dict:
    from cbil_taichi.detect import targets as tg
    from cbil_taichi.detect.dataset import Augment, load_split
    from cbil_taichi.detect.model import CenterNet, DetectorConfig
    from cbil_taichi.detect.train import batch_tensors

    split = load_split(data, "train")
    model = CenterNet(DetectorConfig(classes=tuple(split.categories), frames=split.frames))
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    aug = Augment(scale=24.0 / split.body_length_px)
    rng = np.random.default_rng(0)

    def step(train=True):
        idx = rng.integers(0, len(split), batch)
        b = batch_tensors([aug(split.clip(int(i)), split.boxes[int(i)], split.classes[int(i)], rng) for i in idx],
                          len(split.categories), 24.0)
        if not train:
            with torch.no_grad():
                model(b["x"])
            return
        loss = tg.losses(model(b["x"]), b)["total"]
        opt.zero_grad()
        loss.backward()
        opt.step()

    step()
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    per_step = (time.perf_counter() - t0) / steps
    t0 = time.perf_counter()
    for _ in range(steps):
        step(train=False)
    forward = (time.perf_counter() - t0) / steps
    per_epoch = max(1, len(split) // batch)
    return {"step_s": per_step, "forward_step_s": forward, "steps_per_epoch": per_epoch,
            "epoch_s": per_step * per_epoch, "clips": len(split)}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--detector", default="zebrafish_tank")
    p.add_argument("--frames", type=int, default=100)
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--data", default=None)
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--table", action="store_true")
    args = p.parse_args()
    video = data_root() / "idtrackerai_zebrafish8" / "test_B.avi"
    detector = load_detector(resolve_detector(args.detector))
    print(cpu_description())
    for threads in args.threads:
        torch.set_num_threads(threads)
        r = bench_detect(detector, video, args.frames)
        print(f"threads {threads}: cbil detect {r['detect_fps']:.1f} frames/s on {r['frames']} frames of test_B "
              f"(1160x938, network input {r['input']}); network alone {r['network_fps']:.1f} frames/s; peer "
              f"(background segmentation + blob boxes) {r['baseline_fps']:.1f} frames/s: "
              f"{r['detect_fps'] / r['baseline_fps']:.2f} x the peer's rate")
        if args.data:
            t = bench_train(args.data, args.steps, args.batch)
            print(f"threads {threads}: training {t['step_s']:.3f} s a step of {args.batch} crops ({t['forward_step_s']:.3f} "
                  f"s of it a forward pass with data: {t['step_s'] / t['forward_step_s']:.2f} x), "
                  f"{t['epoch_s']:.0f} s an epoch of {t['clips']} clips ({t['steps_per_epoch']} steps)")
    if args.table:
        for extra in ([["--data", args.data]] if args.data else []) + \
                [["--video", str(video), "--tracks", str(video.with_name("test_trajectories_idtrackerai.npy"))]]:
            cmd = ["cbil", "evaluate-detector", "--detector", args.detector, *extra, "--baseline", "--quiet"]
            print("$ " + " ".join(cmd), flush=True)
            subprocess.run([sys.executable, "-m", "cbil_taichi.cli", *cmd[1:]], check=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
