"""Tiny datasets in the `cbil synth` contract (docs/detector.md), drawn here without the simulator, for the
detector's tests: dark elliptical fish on a light, slightly noisy background, K frames of straight swimming, a
school in the middle and, in some clips, one fish far from it labelled 'isolated'."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

CATEGORIES = [{"id": 1, "name": "normal"}, {"id": 2, "name": "isolated"}]


def draw_fish(img: np.ndarray, x: float, y: float, angle: float, length: float, width: float, level: int = 90) -> None:
    cv2.ellipse(img, (int(round(x * 16)), int(round(y * 16))), (int(length * 8), int(width * 8)),
                float(np.degrees(angle)), 0, 360, level, -1, cv2.LINE_AA, shift=4)


def fish_box(x, y, angle, length, width, w, h):
    a, b = length / 2, width / 2
    hx = np.hypot(a * np.cos(angle), b * np.sin(angle))
    hy = np.hypot(a * np.sin(angle), b * np.cos(angle))
    x0, y0, x1, y1 = max(0.0, x - hx), max(0.0, y - hy), min(float(w), x + hx), min(float(h), y + hy)
    return [x0, y0, x1 - x0, y1 - y0]


def write_dataset(root: Path, clips: dict[str, int] | None = None, size: tuple[int, int] = (96, 96), frames: int = 3,
                  body_length: float = 14.0, fish: int = 4, seed: int = 0, isolated_every: int = 2) -> Path:
    """Write a dataset at ``root`` with ``clips`` per split (default train 6, val 2); returns ``root``."""
    clips = clips or {"train": 6, "val": 2}
    rng = np.random.default_rng(seed)
    w, h = size
    width = 0.16 * body_length
    interval, fps = 0.1, 10.0
    n_clip = 0
    for split, count in clips.items():
        (root / "images" / split).mkdir(parents=True, exist_ok=True)
        (root / "labels" / split).mkdir(parents=True, exist_ok=True)
        (root / "annotations").mkdir(parents=True, exist_ok=True)
        images, anns = [], []
        for c in range(count):
            name = f"c{n_clip:06d}"
            n_clip += 1
            centre = np.array([w, h]) * 0.5 + rng.uniform(-0.1, 0.1, 2) * (w, h)
            pos = centre + rng.normal(0, body_length * 1.6, (fish, 2))
            cats = np.ones(fish, int)
            if isolated_every and c % isolated_every == 0:
                side = rng.choice([-1, 1], 2)
                pos[0] = np.clip(centre + side * np.array([w, h]) * 0.38, body_length, (w - body_length, h - body_length))
                cats[0] = 2
            angle = rng.uniform(-np.pi, np.pi, fish)
            vel = np.stack([np.cos(angle), np.sin(angle)], 1) * body_length * 1.0  # 1 BL/s
            bg = int(rng.integers(170, 210))
            files = []
            for k in range(frames):
                img = np.full((h, w), bg, np.uint8)
                t = (k - (frames - 1)) * interval
                for i in range(fish):
                    p = pos[i] + vel[i] * t
                    draw_fish(img, p[0], p[1], angle[i], body_length, width)
                noisy = np.clip(img + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8)
                files.append(f"{name}_{k}.png")
                cv2.imwrite(str(root / "images" / split / files[-1]), noisy)
            image_id = len(images) + 1
            images.append({"id": image_id, "file_name": files[-1], "width": w, "height": h, "clip_files": files})
            lines = []
            for i in range(fish):
                box = fish_box(pos[i][0], pos[i][1], angle[i], body_length, width, w, h)
                if box[2] <= 0 or box[3] <= 0:
                    continue
                anns.append({"id": len(anns) + 1, "image_id": image_id, "category_id": int(cats[i]), "bbox": box,
                             "area": float(box[2] * box[3]), "iscrowd": 0, "occlusion": 0.0, "track_id": i})
                lines.append(f"{cats[i] - 1} {(box[0] + box[2] / 2) / w:.6f} {(box[1] + box[3] / 2) / h:.6f} "
                             f"{box[2] / w:.6f} {box[3] / h:.6f}")
            (root / "labels" / split / f"{name}.txt").write_text("\n".join(lines) + "\n")
        info = {"generator": "tests/detector_data.py", "seed": seed, "frames": frames, "frame_interval_s": interval,
                "fps": fps, "body_length_px": body_length, "scene": None}
        (root / "annotations" / f"{split}.json").write_text(json.dumps(
            {"info": info, "images": images, "annotations": anns, "categories": CATEGORIES}))
    (root / "card.json").write_text(json.dumps({"generator": "tests/detector_data.py", "command": "write_dataset"}))
    return root
