"""A whole dataset: simulate, render, label and write every clip into a temporary folder beside ``--out``, then
rename it onto ``--out`` (atomic.atomic_folder): a failure or Ctrl-C leaves nothing behind, and a reader never
sees half a dataset. The clip with global index i draws its look and camera effects from (seed, i) alone."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .. import __version__
from ..errors import UserError
from ..metrics.collective import nearest_neighbour_distance
from .spec import CATEGORIES, SynthSpec

SPLITS = ("train", "val")
TOP_VIEW_SNOUT_POWER = 0.45
"""The head's rounding seen from above (rigs/fish.py snout_power; the rig's default 0.7 is a tuna's)."""
PNG_OPTIONS = [cv2.IMWRITE_PNG_COMPRESSION, 1]


def check_out(spec: SynthSpec) -> None:
    """Refuse an ``--out`` that is a file, or a folder with files in it (unless ``overwrite``), or that cannot be
    made; nothing is created."""
    out = Path(spec.out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out} is a file; a dataset is a folder: pass a new folder name")
    if out.is_dir() and any(out.iterdir()) and not spec.overwrite:
        raise UserError(f"--out {out} exists and is not empty; pass a new folder, or --overwrite to replace it")
    parent = out.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not _writable(parent):
        raise UserError(f"cannot write in {parent}; choose another --out")


def _writable(folder: Path) -> bool:
    import os

    return os.access(folder, os.W_OK | os.X_OK)


class ClipWriter:
    """Renders clips (clips.Clip) of ``world`` into image files and their labels."""

    def __init__(self, spec: SynthSpec, world, folder: Path):
        from ..rigs.fish import FishRigParams
        from .look import RANGES
        from .render import FishRenderer

        self.spec, self.world, self.folder = spec, world, folder
        self.base_rig = dict(world.species.rig)
        self.rig_type = FishRigParams
        longest = world.body_length_px * (1.0 + 3.0 * world.species.body_length_jitter) * RANGES["drawn_length"][1]
        self.renderer = FishRenderer(world.camera, longest, self._rig(1.0), batch=min(spec.frames * world.fish, 256))
        self.outline = world.tank_outline()
        self.body_lengths: list[np.ndarray] = []
        """Every written clip's fish body lengths (metres), for the dataset's median in pixels."""

    def _rig(self, width_scale: float):
        """The species' body seen from above, ``width_scale`` times as wide, its loft reaching back to the tail
        tip: the caudal fin is edge-on from above and the renderer draws it as nothing, where test_B's fish
        show a dark body a whole body length long; and a blunter snout (the eyes bulge sideways; docs/synth.md)."""
        from ..rigs.fish import TAIL_X

        rig = self.rig_type(**self.base_rig)
        tail = TAIL_X + 0.03
        fin = tail + 0.01 - TAIL_X
        return self.rig_type(**{**self.base_rig, "width_ratio": min(rig.width_ratio * width_scale, 1.0),
                                "tail_joint_x": tail, "caudal_fork_depth": 0.5 * fin,
                                "snout_power": min(rig.snout_power, TOP_VIEW_SNOUT_POWER)})

    def write(self, split: str, index: int, clip) -> tuple[dict, list[dict], np.ndarray]:
        """Write clip ``index``'s K frames and YOLO labels; returns its COCO image, its annotations (ids to be set
        by the caller) and its last frame."""
        from . import augment, look as looks
        from .labels import encode_mask, yolo_lines
        from .render import FishCrops, label_fish

        spec, world = self.spec, self.world
        rng = np.random.default_rng([spec.seed, 7, index])
        look = looks.draw_look(rng, spec.color)
        aug = augment.draw_augment(rng) if spec.augment else augment.NONE
        self.renderer.set_rig(self._rig(look.width_scale))
        k, n = clip.positions.shape[:2]
        self.body_lengths.append(clip.body_lengths)
        crops = self.renderer.draw(clip.positions.reshape(k * n, 3), clip.orientations.reshape(k * n, 4),
                                   np.tile(clip.body_lengths * look.drawn_length, k), clip.phases.reshape(k * n),
                                   clip.speeds.reshape(k * n), clip.turn_rates.reshape(k * n))
        shape = (world.height, world.width)
        floor = looks.background(look, self.outline, shape, rng, spec.color)
        darkness = looks.fish_darkness(look, n, rng)
        name = f"c{index:06d}"
        image_dir = self.folder / "images" / split
        files = []
        last = None
        for f in range(k):
            rows = slice(f * n, (f + 1) * n)
            sub = FishCrops(crops.coverage[rows], crops.origin[rows], crops.along[rows], crops.depth[rows])
            frame = augment.apply(looks.composite(floor, sub, darkness, clip.colours if spec.color else None), aug, rng)
            files.append(f"{name}_{f}.png")
            cv2.imwrite(str(image_dir / files[-1]), frame[..., ::-1] if frame.ndim == 3 else frame, PNG_OPTIONS)
            last = sub
        image = {"id": index + 1, "file_name": files[-1], "width": world.width, "height": world.height,
                 "clip_files": files}
        # horizontal, as the camera looks down: [1, N, (x, z)]; NaN for a fish alone
        nnd = nearest_neighbour_distance(clip.positions[-1][None, :, [0, 2]], clip.body_lengths)[0]
        annotations = []
        for label in label_fish(last, shape):
            i = label.index
            annotations.append({
                "image_id": index + 1, "category_id": int(clip.categories[i]), "bbox": label.bbox,
                "area": int(label.visible.sum()), "iscrowd": 0, "segmentation": encode_mask(label.visible),
                "occlusion": round(label.occlusion, 4), "track_id": int(i), "body_area": label.body_area,
                "nearest_fish_bl": round(float(nnd[i]), 3) if np.isfinite(nnd[i]) else None,
                "speed_bl_s": round(float(clip.speeds[-1, i] / clip.body_lengths[i]), 3)})
        (self.folder / "labels" / split / f"{name}.txt").write_text(yolo_lines(annotations, world.width, world.height))
        return image, annotations, frame


def make_dataset(spec: SynthSpec, log=print) -> Path:
    """Write the dataset of ``spec`` (every check before anything is made); returns ``spec.out``."""
    from ..atomic import atomic_folder
    from ..progress import progress_bar
    from ..runtime import init_taichi
    from .card import write_card, write_contact_sheet
    from .clips import ClipSimulator
    from .labels import coco_document, write_json
    from .augment import RANGES as AUGMENT_RANGES
    from .look import RANGES as LOOK_RANGES
    from .world import build_world

    check_out(spec)
    world = build_world(spec)
    out = Path(spec.out)
    init_taichi()
    made = [p for p in [out.absolute().parent, *out.absolute().parent.parents] if not p.exists()]
    out.absolute().parent.mkdir(parents=True, exist_ok=True)
    try:
        with atomic_folder(out, overwrite=spec.overwrite) as folder:
            for sub in ("images", "labels"):
                for split in SPLITS:
                    (folder / sub / split).mkdir(parents=True)
            (folder / "annotations").mkdir()
            simulator = ClipSimulator(world, spec.frames, spec.frame_interval_s, spec.abnormal, spec.seed,
                                      spec.clips_per_school, isolation_bl=spec.isolation_bl)
            writer = ClipWriter(spec, world, folder)
            counts = {"train": spec.images - spec.val_images, "val": spec.val_images}
            bar = progress_bar(spec.images, unit="clip", desc="synth")
            sheet_frames, sheet_labels, documents, class_counts = [], [], {}, {}
            index, annotation_id = 0, 1
            for s, split in enumerate(SPLITS):
                images, annotations = [], []
                run = 0
                while len(images) < counts[split]:
                    for clip in simulator.run(s, run)[:counts[split] - len(images)]:
                        image, anns, last = writer.write(split, index, clip)
                        for a in anns:
                            a["id"] = annotation_id
                            annotation_id += 1
                        images.append(image)
                        annotations.extend(anns)
                        if len(sheet_frames) < 16:
                            sheet_frames.append(last)
                            sheet_labels.append(anns)
                        index += 1
                        bar.update(1)
                    run += 1
                documents[split] = (images, annotations)
                class_counts[split] = {c["name"]: sum(a["category_id"] == c["id"] for a in annotations)
                                       for c in CATEGORIES}
            bar.close()
            info = {"generator": f"cbil synth {__version__}", "seed": spec.seed, "frames": spec.frames,
                    "frame_interval_s": simulator.frame_interval_s, "fps": 1.0 / simulator.frame_interval_s,
                    "body_length_px": round(float(np.median(np.concatenate(writer.body_lengths))) * world.px_per_m, 3),
                    "scene": world.scene_name}
            for split in SPLITS:
                images, annotations = documents[split]
                write_json(folder / "annotations" / f"{split}.json", coco_document(info, images, annotations))
            card = {
                "generator": info["generator"], "seed": spec.seed, "command": spec.command, "scene": world.scene_name,
                "species": world.species.name, "task": world.task.name, "controller": world.controller,
                "fish": world.fish, "camera": world.describe_camera(), "image_size": [world.width, world.height],
                "color": spec.color, "frames": spec.frames, "frame_interval_s": simulator.frame_interval_s,
                "body_length_px": info["body_length_px"], "abnormal": spec.abnormal,
                "isolation_bl": spec.isolation_bl, "clips_per_school": spec.clips_per_school,
                "clips": counts, "class_counts": class_counts, "augment": spec.augment,
                "look_ranges": {k: list(v) for k, v in LOOK_RANGES.items()},
                "augment_ranges": {k: list(v) for k, v in AUGMENT_RANGES.items()} if spec.augment else {},
                "categories": [dict(c) for c in CATEGORIES]}
            write_card(folder, card)
            write_contact_sheet(folder / "contact_sheet.png", sheet_frames, sheet_labels)
    except BaseException:
        for p in sorted(made, key=lambda p: len(p.parts), reverse=True):
            try:
                p.rmdir()
            except OSError:
                pass
        raise
    log(f"wrote {out}: {spec.images} clips ({counts['train']} train, {counts['val']} val) of {spec.frames} frames "
        f"{simulator.frame_interval_s:g} s apart at {world.width} x {world.height} px, "
        f"{sum(class_counts['train'].values()) + sum(class_counts['val'].values())} labelled fish; "
        f"contact sheet {out / 'contact_sheet.png'}")
    return out
