"""The detector's training run: a run folder with its settings, log and checkpoint, resumable after a kill.

``--out runs/det`` holds (the run-folder conventions of cbil_taichi/rundir.py, shared with `cbil train`)::

    run.json          what the run is (data, network, sampling, optimiser, seed): checked on --resume
    log.csv           one row per epoch: epoch, step, seconds, the loss terms, validation precision, recall, mAP50
    checkpoint.npz    model, AdamW moments, the numpy and torch RNG states, epoch, step (+ .json; weights.write_state),
                      written atomically at every epoch's end, after its log row
    detector.npz      the trained detector (+ .json: classes, scale, frame spacing, the dataset's command, the
                      validation figures and the score threshold chosen on them), at the end

An epoch is ``steps_per_epoch`` steps (default: one pass over the training clips) of ``batch`` random crops.
--resume starts again at the epoch after the checkpoint (a killed epoch is done again from its start, with the
same random draws: the RNG states are the checkpoint's) and cuts log.csv back to the checkpoint's epochs;
--epochs may then be larger than the run's first (the learning rate's cosine follows the current --epochs).
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from ..atomic import atomic_path
from ..errors import UserError
from ..progress import progress_bar
from ..rundir import CsvLog
from ..weights import generator_state, read_state, set_generator_state, write_state
from . import targets as tg
from .dataset import SYMMETRIES, Augment, ClipSplit, dataset_card, load_split
from .evaluate import best_threshold, evaluate
from .model import CenterNet, DetectorConfig, normalise, parameter_count, save_detector
from .predict import input_scale, predict

CHECKPOINT_FORMAT = "cbil-detector-train"
LOG_FIELDS = ["epoch", "step", "seconds", "loss", "heat", "size", "offset", "val_precision", "val_recall",
              "val_mAP50"]
VAL_CLIPS = 40  # validation clips scored at each epoch's end (the final figures use all)
WARMUP_STEPS = 100
DEFAULT_THRESHOLD = 0.3


@dataclasses.dataclass(frozen=True)
class TrainSettings:
    data: Path
    out: Path
    epochs: int = 30
    batch: int = 8
    lr: float = 2e-3
    weight_decay: float = 1e-4
    crop: int = 256
    width: int = 16
    input_body_length_px: float = 24.0
    symmetry: str = "d4"
    camera_motion_bl: float = 0.0
    steps_per_epoch: int | None = None
    seed: int = 0
    resume: bool = False
    threads: int | None = None
    command: str = ""
    progress: bool = True

    def identity(self) -> dict[str, Any]:
        """What --resume must find unchanged."""
        return {k: getattr(self, k) for k in ("batch", "lr", "weight_decay", "crop", "width", "input_body_length_px",
                                              "symmetry", "camera_motion_bl", "steps_per_epoch", "seed")}


def validate(s: TrainSettings) -> None:
    """Argument checks that need no files."""
    if s.epochs < 1:
        raise UserError(f"--epochs {s.epochs}: train for at least 1 epoch")
    if s.batch < 1:
        raise UserError(f"--batch {s.batch}: use at least 1 clip a step")
    if not (s.lr > 0 and math.isfinite(s.lr)):
        raise UserError(f"--lr {s.lr}: give a positive learning rate such as 2e-3")
    if s.crop < 32 or s.crop % 32:
        raise UserError(f"--crop {s.crop}: use a multiple of 32 px, at least 32 (256 is the default)")
    if s.width < 4:
        raise UserError(f"--width {s.width}: use at least 4 channels (16 is the default)")
    if not s.input_body_length_px > 0:
        raise UserError(f"--input-body-length {s.input_body_length_px}: give a positive length in px such as 24")
    if s.symmetry not in SYMMETRIES:
        raise UserError(f"--symmetry {s.symmetry}: choose one of {', '.join(SYMMETRIES)}")
    if not (0.0 <= s.camera_motion_bl < 10.0):
        raise UserError(f"--camera-motion {s.camera_motion_bl}: give a drift in body lengths per frame, 0 to 10")
    if s.steps_per_epoch is not None and s.steps_per_epoch < 1:
        raise UserError(f"--steps-per-epoch {s.steps_per_epoch}: use at least 1")


def lr_at(s: TrainSettings, step: int, total: int) -> float:
    """Linear warm-up over WARMUP_STEPS, then cosine decay to 5 % at ``total`` steps."""
    if step < WARMUP_STEPS:
        return s.lr * (step + 1) / WARMUP_STEPS
    frac = min(1.0, (step - WARMUP_STEPS) / max(1, total - WARMUP_STEPS))
    return s.lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * frac)))


def batch_tensors(samples: list[tuple[np.ndarray, np.ndarray, np.ndarray]], num_classes: int,
                  body_length_px: float) -> dict[str, torch.Tensor]:
    """A training batch (network input and targets) of augmented samples."""
    clips = np.stack([s[0] for s in samples])
    h, w = clips.shape[-2:]
    enc = [tg.encode(b, c, num_classes, h, w, body_length_px) for _, b, c in samples]
    out = {k: torch.from_numpy(np.stack([e[k] for e in enc])) for k in enc[0]}
    out["x"] = torch.from_numpy(normalise(clips))
    return out


def ground_truth(split: ClipSplit, indices: np.ndarray) -> dict:
    """COCO ground truth of some clips of a split (their last frames), categories as the split's."""
    images, anns = [], []
    for i in indices:
        im = split.images[int(i)]
        images.append({"id": int(i), "width": split.width, "height": split.height, "file_name": im["file_name"]})
        for b, c in zip(split.boxes[int(i)], split.classes[int(i)]):
            anns.append({"id": len(anns) + 1, "image_id": int(i), "category_id": int(c) + 1, "iscrowd": 0,
                         "bbox": [float(v) for v in b], "area": float(b[2] * b[3])})
    cats = [{"id": k + 1, "name": n} for k, n in enumerate(split.categories)]
    return {"images": images, "annotations": anns, "categories": cats}


def detect_split(detector, split: ClipSplit, indices: np.ndarray, batch: int = 4) -> list[dict]:
    """COCO results of a detector on some clips of a split (image ids = clip indices)."""
    scale = input_scale(detector, split.body_length_px)
    out = []
    for start in range(0, len(indices), batch):
        idx = indices[start:start + batch]
        found = predict(detector, np.stack([split.clip(int(i)) for i in idx]), scale)
        for i, d in zip(idx, found):
            for b, s, c in zip(d["boxes"], d["scores"], d["classes"]):
                out.append({"image_id": int(i), "category_id": int(c) + 1, "bbox": [float(v) for v in b],
                            "score": float(s)})
    return out


class _Live:
    """The model in training as a Detector for :func:`predict` (eval mode while it predicts)."""

    def __init__(self, model: CenterNet, train_bl: float, interval: float):
        self.model, self.config = model, model.config
        self.train_body_length_px, self.frame_interval_s = train_bl, interval


def train(s: TrainSettings, log: Callable[[str], None] = lambda m: print(m, file=sys.stderr)) -> dict[str, Any]:
    """Train (or resume) a detector; returns the detector's metadata. Bad input raises UserError first."""
    validate(s)
    out = Path(s.out)
    train_split = load_split(s.data, "train")
    val_split = None
    val_path = Path(s.data) / "annotations" / "val.json"
    if val_path.is_file() and _lists_images(val_path):  # `cbil synth --val 0` (or a few clips) writes an empty one
        val_split = load_split(s.data, "val")
        if val_split.categories != train_split.categories or val_split.frames != train_split.frames:
            raise UserError(f"{s.data}: the val split's categories or frame count differ from the train split's; "
                            f"write both splits with one `cbil synth` run")
    config = DetectorConfig(classes=tuple(train_split.categories), frames=train_split.frames, width=s.width,
                            input_body_length_px=s.input_body_length_px)
    fingerprint = {"train": train_split.fingerprint, "val": val_split.fingerprint if val_split else None}
    run_json = {"settings": s.identity(), "config": config.to_dict(), "data": str(Path(s.data).resolve()),
                "data_fingerprint": fingerprint, "body_length_px": train_split.body_length_px,
                "frame_interval_s": train_split.frame_interval_s}
    meta_path, ckpt = out / "run.json", out / "checkpoint"
    run_log = CsvLog(out / "log.csv", LOG_FIELDS)
    if s.resume:
        if not meta_path.is_file() or not (out / "checkpoint.json").is_file():
            raise UserError(f"--resume: {out} holds no run with a checkpoint; start it without --resume")
        try:
            saved = json.loads(meta_path.read_text())
        except ValueError as exc:
            raise UserError(f"--resume: {meta_path} is not valid JSON ({exc}); start a new run") from None
        diffs = [k for k in run_json if k != "data" and saved.get(k) != json.loads(json.dumps(run_json[k]))]
        if diffs:
            raise UserError(f"--resume: the run in {out} differs in {', '.join(diffs)}; resume it with its own "
                            f"settings and data, or choose another --out")
    elif meta_path.exists() and (out / "checkpoint.json").is_file():
        raise UserError(f"{out} already holds a run; pass --resume to continue it or choose another --out")
    # a run.json without a checkpoint: a run stopped in its first epoch, started again from scratch here
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create {out} ({exc.strerror or exc}); choose another --out") from None

    if s.threads:
        torch.set_num_threads(s.threads)
    torch.manual_seed(s.seed)
    model = CenterNet(config)
    opt = torch.optim.AdamW(model.parameters(), lr=s.lr, weight_decay=s.weight_decay)
    rng = np.random.default_rng(s.seed)
    epoch = step = 0
    seconds_before = 0.0
    if s.resume:
        state, meta = read_state(ckpt, format=CHECKPOINT_FORMAT, version=1, what="detector checkpoint",
                                 fix="start a new run with another --out")
        try:
            model.load_state_dict(state["model"])
            opt.load_state_dict(state["optimizer"])
            set_generator_state(rng, state["numpy_rng"])
            torch.set_rng_state(state["torch_rng"])
        except (KeyError, ValueError, RuntimeError) as exc:
            raise UserError(f"--resume: {ckpt}.npz does not fit this run ({str(exc).splitlines()[0]}); start a new "
                            f"run with another --out") from None
        epoch, step, seconds_before = int(meta["epoch"]), int(meta["step"]), float(meta["seconds"])
        if epoch >= s.epochs:
            raise UserError(f"--resume: the run in {out} already trained {epoch} epochs; pass a larger --epochs")
        run_log.truncate("epoch", epoch)
        log(f"resuming {out} after epoch {epoch} (step {step})")
    else:
        with atomic_path(meta_path) as tmp:
            tmp.write_text(json.dumps(run_json, indent=1))
        run_log.start()

    n = len(train_split)
    steps_per_epoch = s.steps_per_epoch or max(1, n // s.batch)
    total = s.epochs * steps_per_epoch
    augment = Augment(scale=s.input_body_length_px / train_split.body_length_px, crop=s.crop, symmetry=s.symmetry,
                      camera_motion=s.camera_motion_bl * train_split.body_length_px)
    live = _Live(model, train_split.body_length_px, train_split.frame_interval_s)
    val_idx = np.linspace(0, len(val_split) - 1, min(VAL_CLIPS, len(val_split))).round().astype(int) \
        if val_split else None
    t0 = time.monotonic()
    log(f"training a detector of {parameter_count(model) / 1e3:.0f} k parameters on {n} clips "
        f"({len(val_split) if val_split else 0} val) of {train_split.width}x{train_split.height} px, classes "
        f"{', '.join(config.classes)}; {steps_per_epoch} steps of {s.batch} crops of {s.crop} px an epoch, "
        f"epochs {epoch + 1}-{s.epochs}")
    bar = progress_bar(total, s.progress, unit="step", initial=step, desc="train-detector")
    while epoch < s.epochs:
        model.train()
        sums, order, pos = np.zeros(4), rng.permutation(n), 0
        for _ in range(steps_per_epoch):
            if pos + s.batch > n:
                order, pos = rng.permutation(n), 0
            idx = order[pos:pos + s.batch] if n >= s.batch else rng.integers(0, n, s.batch)
            pos += s.batch
            samples = [augment(train_split.clip(int(i)), train_split.boxes[int(i)], train_split.classes[int(i)], rng)
                       for i in idx]
            batch = batch_tensors(samples, len(config.classes), s.input_body_length_px)
            for g in opt.param_groups:
                g["lr"] = lr_at(s, step, total)
            terms = tg.losses(model(batch["x"]), batch)
            if not torch.isfinite(terms["total"]):
                raise UserError(f"training diverged at step {step} (loss {terms['total'].item()}); retry with a "
                                f"lower --lr than {s.lr:g}")
            opt.zero_grad(set_to_none=True)
            terms["total"].backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
            opt.step()
            step += 1
            sums += [terms[k].item() for k in ("total", "heat", "size", "offset")]
            bar.update(1)
            bar.set_postfix_str(f"epoch {epoch + 1}/{s.epochs} loss {terms['total'].item():.3f}", refresh=False)
        epoch += 1
        mean = sums / steps_per_epoch
        row = {"epoch": epoch, "step": step, "seconds": round(seconds_before + time.monotonic() - t0, 1),
               "loss": float(mean[0]), "heat": float(mean[1]), "size": float(mean[2]), "offset": float(mean[3])}
        if val_split is not None:
            model.eval()
            m = evaluate(ground_truth(val_split, val_idx), detect_split(live, val_split, val_idx), DEFAULT_THRESHOLD,
                         bootstrap=0)
            row.update(val_precision=m["precision"], val_recall=m["recall"], val_mAP50=m["mAP50"])
        run_log.write({k: (float("nan") if v is None else v) for k, v in row.items()})
        write_state(ckpt, {"model": model.state_dict(), "optimizer": opt.state_dict(),
                           "numpy_rng": generator_state(rng), "torch_rng": torch.get_rng_state()},
                    {"epoch": epoch, "step": step, "seconds": row["seconds"]}, format=CHECKPOINT_FORMAT, version=1,
                    allow_nan=True)
    bar.close()
    model.eval()
    seconds = seconds_before + time.monotonic() - t0
    meta: dict[str, Any] = {"train_body_length_px": train_split.body_length_px,
                            "category_ids": train_split.category_ids,
                            "frame_interval_s": train_split.frame_interval_s, "score_threshold": DEFAULT_THRESHOLD,
                            "training": {"epochs": epoch, "steps": step, "seconds": round(seconds, 1),
                                         "seconds_per_epoch": round(seconds / max(epoch, 1), 1),
                                         "threads": torch.get_num_threads(), "command": s.command,
                                         "settings": s.identity(), "train_clips": n,
                                         "image_size": [train_split.width, train_split.height]},
                            "dataset": {"path": str(Path(s.data)), "info": train_split.info,
                                        "card": dataset_card(s.data)}}
    if val_split is not None:
        every = np.arange(len(val_split))
        gt, dets = ground_truth(val_split, every), detect_split(live, val_split, every)
        meta["score_threshold"] = best_threshold(gt, dets)
        meta["validation"] = {"fish": evaluate(gt, dets, meta["score_threshold"], bootstrap=200)}
        for name in val_split.categories[1:]:
            if any(a["category_id"] == val_split.categories.index(name) + 1 for a in gt["annotations"]):
                meta["validation"][name] = evaluate(gt, dets, meta["score_threshold"], category=name, bootstrap=200)
    save_detector(out / "detector", model, meta)
    v = meta.get("validation", {}).get("fish")
    log(f"wrote {out / 'detector.npz'}: {epoch} epochs in {seconds / 60:.1f} min"
        + (f"; val (fish, IoU 0.5, score >= {meta['score_threshold']:g}): precision {v['precision'] or 0:.3f}, "
           f"recall {v['recall'] or 0:.3f}, mAP50 {v['mAP50'] or 0:.3f}" if v else ""))
    return meta


def _lists_images(path: Path) -> bool:
    """Whether the COCO file at ``path`` lists any image (an unreadable one counts: load_split says why)."""
    try:
        return bool(json.loads(path.read_text()).get("images"))
    except (OSError, ValueError, AttributeError):
        return True
