"""Datasets in the `cbil synth` contract (docs/detector.md, "Dataset format"): reading and checking a split, and
the training samples drawn from it.

``ds/annotations/<split>.json`` is COCO detection JSON with one image per clip (its last frame) naming its
``clip_files`` under ``ds/images/<split>/``; :func:`load_split` checks everything before any training starts
(files present, PNG sizes as declared, every annotation on an image, inside it, of a declared category) and
raises one-line UserErrors. :class:`Augment` turns a clip and its boxes into a training sample at the network's
scale: a random crop, a random scale about the nominal one, the top view's symmetries, optionally a camera that
pans across the clip, and photometric changes (gain, level, noise, blur) so that a detector trained on rendered
clips meets real footage's contrast.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import struct
from pathlib import Path

import cv2
import numpy as np

from ..errors import UserError

SPLITS = ("train", "val")
SYMMETRIES = ("d4", "flip", "none")
_FIX = "write it with `cbil synth --out DIR` (docs/detector.md, dataset format)"


@dataclasses.dataclass
class ClipSplit:
    """One checked split: clips (their frame files), boxes (x, y, w, h px) and 0-based classes per clip."""

    root: Path
    split: str
    info: dict
    categories: list[str]
    """Category names by id order (id 1 first)."""
    images: list[dict]
    boxes: list[np.ndarray]
    classes: list[np.ndarray]
    width: int
    height: int
    fingerprint: str
    category_ids: list[int] = dataclasses.field(default_factory=list)
    """The COCO ids of ``categories`` (the contract fixes them: normal 1, isolated 2, lethargic 3, erratic 4)."""

    @property
    def frames(self) -> int:
        return int(self.info["frames"])

    @property
    def body_length_px(self) -> float:
        return float(self.info["body_length_px"])

    @property
    def frame_interval_s(self) -> float:
        return float(self.info["frame_interval_s"])

    def __len__(self) -> int:
        return len(self.images)

    def clip(self, i: int) -> np.ndarray:
        """uint8 [K, H, W] greyscale frames of clip ``i``, oldest first (colour PNGs turned grey)."""
        folder = self.root / "images" / self.split
        frames = []
        for name in self.images[i]["clip_files"]:
            img = cv2.imread(str(folder / name), cv2.IMREAD_GRAYSCALE)
            if img is None:
                raise UserError(f"{folder / name} cannot be read as an image; {_FIX}")
            frames.append(img)
        return np.stack(frames)

    def class_indices(self, classes: tuple[str, ...]) -> "ClipSplit":
        """This split with its classes renumbered into ``classes`` (a detector's); a category the detector does
        not know is a UserError."""
        unknown = [c for c in self.categories if c not in classes]
        used = {self.categories[int(k)] for cl in self.classes for k in cl}
        if unknown and used & set(unknown):
            raise UserError(f"{self.root} has the class{'es' if len(unknown) > 1 else ''} {', '.join(unknown)} "
                            f"that the detector was not trained on (it knows {', '.join(classes)}); use a detector "
                            f"trained on this kind of data, or data of its classes")
        remap = np.array([classes.index(c) if c in classes else -1 for c in self.categories], np.int64)
        return dataclasses.replace(self, categories=list(classes),
                                   classes=[remap[c] if len(c) else c for c in self.classes])


def png_size(path: Path) -> tuple[int, int] | None:
    """(width, height) from a PNG's header, without decoding it; None when it is not a PNG."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(24)
    except OSError:
        return None
    if len(head) < 24 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        return None
    return struct.unpack(">II", head[16:24])


def _read_json(path: Path) -> dict:
    if not path.is_file():
        raise UserError(f"{path} not found: a dataset split needs its COCO annotations; {_FIX}")
    try:
        data = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as exc:
        raise UserError(f"{path} is not valid JSON ({str(exc).splitlines()[0]}); {_FIX}") from None
    if not isinstance(data, dict) or not all(isinstance(data.get(k), list) for k in
                                             ("images", "annotations", "categories")):
        raise UserError(f"{path} is not COCO detection JSON (images, annotations and categories lists); {_FIX}")
    return data


def load_split(root: str | Path, split: str) -> ClipSplit:
    """The checked split ``split`` of the dataset folder ``root`` (module notes)."""
    root = Path(root)
    if not root.is_dir():
        raise UserError(f"dataset folder {root} does not exist; {_FIX}")
    ann_path = root / "annotations" / f"{split}.json"
    data = _read_json(ann_path)
    info = data.get("info") or {}
    for key in ("frames", "frame_interval_s", "body_length_px"):
        try:
            if not float(info[key]) > 0:
                raise ValueError
        except (KeyError, TypeError, ValueError):
            raise UserError(f"{ann_path}: info.{key} is missing or not a positive number; {_FIX}") from None
    k = int(info["frames"])
    try:
        return _read_split(data, info, k, ann_path, root, split)
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise UserError(f"{ann_path}: a category, image or annotation lacks a field or has a malformed one "
                        f"({type(exc).__name__}: {exc}); {_FIX}") from None


def _read_split(data: dict, info: dict, k: int, ann_path: Path, root: Path, split: str):
    """The body of load_split: the COCO file's images and boxes checked against the PNGs."""
    cats = sorted(data["categories"], key=lambda c: c["id"])
    cat_index = {c["id"]: i for i, c in enumerate(cats)}
    images = data["images"]
    folder = root / "images" / split
    if not images:
        raise UserError(f"{ann_path} lists no images (no clips in the {split} split); {_FIX}")
    if not folder.is_dir() or not any(folder.iterdir()):
        raise UserError(f"no images in {folder}: the {split} split's clips are missing; {_FIX}")
    size = None
    by_id = {}
    for im in images:
        files = im.get("clip_files")
        if not isinstance(files, list) or len(files) != k:
            raise UserError(f"{ann_path}: image {im.get('id')} names {len(files) if isinstance(files, list) else 'no'} "
                            f"clip_files, info.frames is {k}; {_FIX}")
        for name in files:
            got = png_size(folder / name)
            if got is None:
                raise UserError(f"{folder / name} (clip of image {im.get('id')}) is missing or not a PNG; {_FIX}")
            if got != (im.get("width"), im.get("height")):
                raise UserError(f"{folder / name} is {got[0]}x{got[1]} px but {ann_path} says image {im['id']} is "
                                f"{im.get('width')}x{im.get('height')}: the labels do not match their images; {_FIX}")
        if size is not None and got != size:
            raise UserError(f"{ann_path}: images of different sizes ({size[0]}x{size[1]} and {got[0]}x{got[1]}); "
                            f"a dataset's images are all of one size; {_FIX}")
        size = got
        by_id[im["id"]] = len(by_id)
    boxes = [[] for _ in images]
    classes = [[] for _ in images]
    w, h = size
    for a in data["annotations"]:
        if a.get("image_id") not in by_id:
            raise UserError(f"{ann_path}: annotation {a.get('id')} is on image {a.get('image_id')}, which the file "
                            f"does not list: the labels do not match their images; {_FIX}")
        if a.get("category_id") not in cat_index:
            raise UserError(f"{ann_path}: annotation {a.get('id')} has category {a.get('category_id')}, not one of "
                            f"the declared {sorted(cat_index)}; {_FIX}")
        x, y, bw, bh = (float(v) for v in a["bbox"])
        if bw <= 0 or bh <= 0 or x < -0.5 or y < -0.5 or x + bw > w + 0.5 or y + bh > h + 0.5:
            raise UserError(f"{ann_path}: annotation {a.get('id')}'s box {a['bbox']} is not inside its {w}x{h} "
                            f"image: the labels do not match their images; {_FIX}")
        i = by_id[a["image_id"]]
        boxes[i].append((x, y, bw, bh))
        classes[i].append(cat_index[a["category_id"]])
    digest = hashlib.sha256(ann_path.read_bytes()).hexdigest()
    return ClipSplit(root, split, info, [c["name"] for c in cats], images,
                     [np.asarray(b, np.float64).reshape(-1, 4) for b in boxes],
                     [np.asarray(c, np.int64) for c in classes], w, h, digest, [int(c["id"]) for c in cats])


def dataset_card(root: str | Path) -> dict:
    """ds/card.json (generator, command, ...) or {} where there is none."""
    path = Path(root) / "card.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


@dataclasses.dataclass
class Augment:
    """Random training samples of ``crop`` x ``crop`` network-input px (module notes); ``scale`` takes dataset px
    to input px."""

    scale: float
    crop: int = 256
    scale_jitter: float = 0.15
    symmetry: str = "d4"
    photometric: bool = True
    min_visible: float = 0.3
    camera_motion: float = 0.0
    """Largest drift of the camera between two frames of a clip, in dataset px (0: a fixed camera): each clip's
    earlier frames are shifted along a random straight pan ending at the last frame, so that the network does not
    learn that only fish move."""

    def __call__(self, clip: np.ndarray, boxes: np.ndarray, classes: np.ndarray,
                 rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(clip float32 [K, crop, crop] normalised-ready in [0, 1], boxes [n, 4] input px, classes [n])."""
        k, h, w = clip.shape
        s = self.scale * float(np.exp(rng.uniform(-self.scale_jitter, self.scale_jitter)))
        side = self.crop / s  # the crop in dataset px
        x0 = rng.uniform(min(0.0, w - side), max(0.0, w - side))
        y0 = rng.uniform(min(0.0, h - side), max(0.0, h - side))
        # crop and scale in one warp; outside the frame: the frame's median level
        pan = np.zeros(2)
        if self.camera_motion > 0:
            r, a = self.camera_motion * np.sqrt(rng.random()), rng.uniform(0, 2 * np.pi)
            pan = r * np.array([np.cos(a), np.sin(a)])
        fill = float(np.median(clip[-1, ::8, ::8]))
        frames = []
        for j, f in enumerate(clip):
            dx, dy = pan * (j - (k - 1))  # the last frame, the labelled one, stays where it is
            m = np.array([[s, 0, -(x0 + dx) * s], [0, s, -(y0 + dy) * s]], np.float32)
            frames.append(cv2.warpAffine(f, m, (self.crop, self.crop), flags=cv2.INTER_AREA if s < 1 else
                                         cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=fill))
        out = np.stack(frames).astype(np.float32) / 255.0
        b = np.asarray(boxes, np.float64).reshape(-1, 4).copy()
        b[:, :2] = (b[:, :2] - (x0, y0)) * s
        b[:, 2:] *= s
        x1, y1 = np.clip(b[:, 0] + b[:, 2], 0, self.crop), np.clip(b[:, 1] + b[:, 3], 0, self.crop)
        bx, by = np.clip(b[:, 0], 0, self.crop), np.clip(b[:, 1], 0, self.crop)
        clipped = np.stack([bx, by, x1 - bx, y1 - by], axis=1)
        visible = clipped[:, 2] * clipped[:, 3] / np.maximum(b[:, 2] * b[:, 3], 1e-9)
        keep = (visible >= self.min_visible) & (clipped[:, 2] >= 1) & (clipped[:, 3] >= 1)
        b, c = clipped[keep], np.asarray(classes)[keep]
        out, b = self._symmetry(out, b, rng)
        if self.photometric:
            out = self._photometric(out, rng)
        return out, b, c

    def _symmetry(self, clip, b, rng):
        n = self.crop
        if self.symmetry != "none" and rng.random() < 0.5:  # mirror left-right
            clip = clip[..., ::-1]
            b = np.stack([n - b[:, 0] - b[:, 2], b[:, 1], b[:, 2], b[:, 3]], axis=1)
        if self.symmetry == "d4":
            for _ in range(int(rng.integers(0, 4))):  # a quarter turn counter-clockwise (np.rot90)
                clip = np.rot90(clip, 1, axes=(1, 2))
                b = np.stack([b[:, 1], n - b[:, 0] - b[:, 2], b[:, 3], b[:, 2]], axis=1)
        return np.ascontiguousarray(clip), b

    @staticmethod
    def _photometric(clip, rng):
        level = float(np.median(clip[-1, ::8, ::8]))
        gain = float(np.exp(rng.uniform(np.log(0.6), np.log(1.6))))
        clip = level + (clip - level) * gain + rng.uniform(-0.15, 0.15)
        if rng.random() < 0.5:
            sigma = rng.uniform(0.3, 1.0)
            clip = np.stack([cv2.GaussianBlur(f, (0, 0), sigma) for f in clip])
        noise = rng.uniform(0.0, 0.03)
        if noise > 0:
            clip = clip + rng.normal(0.0, noise, clip.shape).astype(np.float32)
        return np.clip(clip, 0.0, 1.0).astype(np.float32)
