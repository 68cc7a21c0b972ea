"""How close do `cbil synth`'s zebrafish-tank images look to the recording test_B.avi? (docs/synth.md)

    python experiments/synth_look.py --data ds/ [--video PATH] [--every 10]

The same measurements on both, at the dataset's image size (the video's frames resized to it with area
averaging): the tank floor's grey level (median inside the tank box), its spread over the tank (5th to 95th
percentile), the frame-to-frame noise of the floor (std of a frame difference over sqrt 2, away from fish),
and per fish blob (pixels at least 25 grey levels darker than a 31-px median filter of the frame: the fish
removed), its length and width (cv2.minAreaRect) in body lengths, its area in BL^2 and its darkness (the 90th
percentile of (floor - pixel) / floor). The synthetic blobs are the same threshold on the same filter, so that
blur, noise and compression count alike; only blobs of 0.01 to 0.2 BL^2 are kept (single fish). Then, per class
of the dataset, the nearest other fish, the speed and the share of occluded fish.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

THRESHOLD = 25


def frame_stats(frame: np.ndarray, tank: tuple, bl_px: float) -> tuple[dict, list[dict]]:
    f = frame.astype(np.float32)
    floor = cv2.medianBlur(frame, 31).astype(np.float32)
    u0, v0, u1, v1 = (int(round(v)) for v in tank)
    inside = floor[v0 + 3:v1 - 3, u0 + 3:u1 - 3]
    d = floor - f
    mask = (d > THRESHOLD).astype(np.uint8)
    n, lab, st, _ = cv2.connectedComponentsWithStats(mask)
    blobs = []
    for i in range(1, n):
        area = st[i, cv2.CC_STAT_AREA] / bl_px ** 2
        if not 0.01 < area < 0.2:
            continue
        ys, xs = np.nonzero(lab == i)
        (_, _), (w, h), _ = cv2.minAreaRect(np.column_stack([xs, ys]).astype(np.float32))
        dark = d[ys, xs] / np.maximum(floor[ys, xs], 1.0)
        blobs.append({"length": max(w, h) / bl_px, "width": min(w, h) / bl_px, "area": area,
                      "darkness": float(np.percentile(dark, 90))})
    return {"floor": float(np.median(inside)), "spread": float(np.percentile(inside, 95) - np.percentile(inside, 5))}, \
        blobs


def noise(a: np.ndarray, b: np.ndarray) -> float:
    """Frame-to-frame noise of the floor: std of a - b over sqrt 2, where neither frame has a fish nearby."""
    fa, fb = a.astype(np.float32), b.astype(np.float32)
    quiet = (cv2.medianBlur(a, 31).astype(np.float32) - fa < 8) & (cv2.medianBlur(b, 31).astype(np.float32) - fb < 8)
    quiet = cv2.erode(quiet.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
    return float(np.std((fa - fb)[quiet]) / np.sqrt(2))


def summary(frames: list[dict], blobs: list[dict], noises: list[float]) -> dict:
    def pct(values):
        return np.percentile(values, [10, 50, 90]) if len(values) else np.full(3, np.nan)

    return {"floor": pct([f["floor"] for f in frames]), "spread": pct([f["spread"] for f in frames]),
            "noise": pct(noises), "length": pct([b["length"] for b in blobs]),
            "width": pct([b["width"] for b in blobs]), "area": pct([b["area"] for b in blobs]),
            "darkness": pct([b["darkness"] for b in blobs]), "blobs": len(blobs)}


def main(argv=None) -> int:
    from reference_data import data_root

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, help="a dataset folder written by cbil synth --scene zebrafish_tank")
    parser.add_argument("--video", default=str(data_root() / "idtrackerai_zebrafish8" / "test_B.avi"))
    parser.add_argument("--every", type=int, default=10, help="use every n-th video frame (default 10)")
    args = parser.parse_args(argv)

    from cbil_taichi.synth.spec import SynthSpec
    from cbil_taichi.synth.world import build_world
    from cbil_taichi.video.io import iter_video

    ds = Path(args.data)
    card = json.loads((ds / "card.json").read_text())
    width, height = card["image_size"]
    world = build_world(SynthSpec(out=ds, images=1, scene=card["scene"], size=(width, height), controller="boids"))
    tank = world.tank_outline()["box"]
    bl_px = card["body_length_px"]

    real_frames, real_blobs, real_noise, previous = [], [], [], None
    for i, frame in enumerate(iter_video(args.video)):
        small = cv2.resize(frame, (width, height), interpolation=cv2.INTER_AREA)
        if previous is not None and i % args.every == 1:
            real_noise.append(noise(previous, small))
        if i % args.every == 0:
            stats, blobs = frame_stats(small, tank, bl_px)
            real_frames.append(stats)
            real_blobs += blobs
        previous = small

    syn_frames, syn_blobs, syn_noise = [], [], []
    coco = json.loads((ds / "annotations" / "train.json").read_text())
    for image in coco["images"]:
        files = [cv2.imread(str(ds / "images" / "train" / f), cv2.IMREAD_GRAYSCALE) for f in image["clip_files"]]
        stats, blobs = frame_stats(files[-1], tank, bl_px)
        syn_frames.append(stats)
        syn_blobs += blobs
        if len(files) > 1:
            syn_noise.append(noise(files[-2], files[-1]))
    real, syn = summary(real_frames, real_blobs, real_noise), summary(syn_frames, syn_blobs, syn_noise)
    print(f"{len(real_frames)} real frames of {Path(args.video).name} and {len(syn_frames)} synthetic clips of {ds}, "
          f"at {width} x {height} px ({bl_px:.1f} px a body length); 10th / 50th / 90th percentiles")
    print("| measure | test_B.avi | cbil synth |\n|---|---|---|")
    for key, what in (("floor", "floor grey level"), ("spread", "floor 5-95 % spread, grey levels"),
                      ("noise", "frame-to-frame noise, grey levels"), ("length", "blob length, BL"),
                      ("width", "blob width, BL"), ("area", "blob area, BL^2"), ("darkness", "fish darkness")):
        fmt = "{:.2f}" if key in ("length", "width", "darkness", "noise") else "{:.3f}" if key == "area" else "{:.0f}"
        print(f"| {what} | " + " / ".join(fmt.format(v) for v in real[key]) + " | "
              + " / ".join(fmt.format(v) for v in syn[key]) + " |")
    print(f"| single-fish blobs | {real['blobs']} | {syn['blobs']} |")
    print("\nThe classes in the training split's annotations (nearest_fish_bl, speed_bl_s, occlusion):")
    print("| class | fish | nearest other fish, median BL | farther than 4 BL | speed, median BL/s | occluded |")
    print("|---|---|---|---|---|---|")
    for category in coco["categories"]:
        anns = [a for a in coco["annotations"] if a["category_id"] == category["id"]]
        if not anns:
            continue
        nnd = np.array([a["nearest_fish_bl"] for a in anns if a["nearest_fish_bl"] is not None])
        print(f"| {category['name']} | {len(anns)} | {np.median(nnd):.2f} | {100 * np.mean(nnd > 4):.0f} % | "
              f"{np.median([a['speed_bl_s'] for a in anns]):.2f} | "
              f"{100 * np.mean([a['occlusion'] > 0 for a in anns]):.0f} % |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
