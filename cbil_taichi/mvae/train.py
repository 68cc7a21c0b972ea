"""Training loop of the MVAE: AdamW, warm-up + cosine LR, resumable checkpoints, test-split metrics.

Files under ``--out priors/mvae`` (all arrays in ``.npz``, metadata in ``.json``; no pickles):

``priors/mvae.npz`` + ``priors/mvae.json``
    the final model, written once at the end; the JSON holds the config, the data files and their
    sources, the command line, the training summary and ``metrics`` on the TEST split.
``priors/mvae.ckpt.npz`` + ``priors/mvae.ckpt.json``
    the training checkpoint (model, AdamW moments, torch and numpy RNG states, epoch order and
    position, step), rewritten atomically every ``checkpoint_seconds`` and at every epoch end.
    ``--resume`` continues from it; a fresh run refuses to start over an unfinished one.
``priors/mvae.log.csv``
    one row per epoch: epoch, step, train_loss, train_recon, train_kl, test_recon_bce,
    test_mse, active_dims, active_units, lr, seconds.

Test metrics (the posterior mean of unmasked test clips, decoded): per-pixel BCE and per-pixel
squared error of the probabilities (Brier), each also divided by the same number for the
baseline that predicts every pixel (t, y, x) as its mean over the training clips
(``bce_ratio``, ``mse_ratio``; target <= 0.5), the BCE of masked test clips, and the active latent
dims (mean KL per dim over the test clips > 0.01; target >= 10 of 100) and, stricter, the
active units (dims whose posterior mean has variance > 0.01 over the test clips).

If the data has no test clips (split 1), a fixed 10 % of the training clips is held out instead
and the metrics say so.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from ..errors import UserError
from ..precision import resolve
from ..progress import progress_bar
from ..rundir import CheckpointTimer, CsvLog
from ..video.clips import TEST, TRAIN, ClipSet
from ..weights import generator_state, set_generator_state, weight_paths
from . import checkpoint as ckpt
from .model import MaskedVideoAutoEncoder, MVAEConfig, active_dimensions, active_units

TARGET_BCE_RATIO = 0.5
TARGET_ACTIVE_DIMS = 10
EVAL_CLIPS = 512  # test clips scored at each epoch end (the final metrics use all of them)


@dataclasses.dataclass(frozen=True)
class TrainSettings:
    data: tuple[Path, ...]
    out: Path
    config: MVAEConfig = MVAEConfig()
    epochs: int | None = None  # None: DEFAULT_EPOCHS unless a time budget is given
    minutes: float | None = None  # wall-clock budget of this invocation
    batch: int = 64
    lr: float = 1e-3
    weight_decay: float = 0.05
    warmup_steps: int = 100
    seed: int = 0
    resume: bool = False
    checkpoint_seconds: float = 120.0
    threads: int | None = None
    precision: str = "auto"  # matrix products in bfloat16 autocast ("auto": where the CPU has it)
    real_weight: int = 1  # each real (non-rendered) training clip appears this many times per epoch
    augment: bool = False  # random symmetries of each training clip (see augment_clips)
    command: str = ""
    progress: bool = True


DEFAULT_EPOCHS = 30


def augment_clips(clips: np.ndarray, real: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Random symmetries of a batch of clips [B, T, H, W]: every clip is mirrored left-right with
    probability 1/2; real clips (top-down tank recordings, where no direction is special) are also
    turned by a random multiple of 90 degrees when frames are square, so each of the 8 symmetries
    of the square is equally likely. Rendered clips keep their up (a side view has a surface).
    Time is never reversed: that would turn a school's motion backwards."""
    out = clips.copy()
    flip = rng.random(len(out)) < 0.5
    out[flip] = out[flip][..., ::-1]
    if out.shape[2] == out.shape[3]:
        turns = np.where(real, rng.integers(0, 4, len(out)), 0)
        for k in (1, 2, 3):
            sel = turns == k
            if sel.any():
                out[sel] = np.rot90(out[sel], k, axes=(2, 3))
    return out


def out_paths(out: Path) -> dict[str, Path]:
    out = Path(out)
    stem = out.with_suffix("") if out.suffix in (".npz", ".json") else out
    return {"final": stem, "ckpt": stem.with_name(stem.name + ".ckpt"),
            "log": stem.with_name(stem.name + ".log.csv")}


def validate(s: TrainSettings) -> None:
    """Argument checks that need no files."""
    if s.epochs is not None and s.epochs < 1:
        raise UserError(f"--epochs {s.epochs}: train for at least 1 epoch")
    if s.minutes is not None and not (s.minutes > 0 and math.isfinite(s.minutes)):
        raise UserError(f"--minutes {s.minutes}: give a positive time budget such as 20")
    if s.batch < 2:
        raise UserError(f"--batch {s.batch}: use a batch of at least 2 clips (64 is a good default)")
    if not (s.lr > 0 and math.isfinite(s.lr)):
        raise UserError(f"--lr {s.lr}: give a positive learning rate such as 1e-3")
    if s.seed < 0:
        raise UserError(f"--seed {s.seed}: use a seed >= 0")
    if s.real_weight < 1:
        raise UserError(f"--real-weight {s.real_weight}: use 1 (no extra weight) or more")
    if not s.data:
        raise UserError("no --data clip files given")


def load_data(paths: tuple[Path, ...], config: MVAEConfig) -> tuple[ClipSet, np.ndarray, list[dict]]:
    """Load and join clip files; returns (clips, file index per clip, per-file summaries)."""
    sets, summaries = [], []
    for p in paths:
        cs = ClipSet.load(p)
        if cs.clips.shape[1:] != config.clip_shape:
            t, h, w = config.clip_shape
            raise UserError(f"{p}: clips are {cs.frames_per_clip} frames of {cs.resolution[0]} x "
                            f"{cs.resolution[1]}, the MVAE takes {t} frames of {h} x {w}; remake the clips "
                            "or pass a matching --config-json")
        if cs.num_clips == 0:
            raise UserError(f"{p} holds no clips")
        sets.append(cs)
        summaries.append({"path": os.fspath(p), "clips": cs.num_clips,
                          "train": int((cs.split == TRAIN).sum()), "test": int((cs.split == TEST).sum()),
                          "sources": sorted({str(x) for x in cs.source})[:20]})
    file_index = np.concatenate([np.full(s.num_clips, i) for i, s in enumerate(sets)])
    return ClipSet.concatenate(sets), file_index, summaries


def data_fingerprint(clips: ClipSet) -> str:
    h = hashlib.sha256()
    h.update(np.packbits(clips.clips).tobytes())
    h.update(clips.split.astype(np.uint8).tobytes())
    return h.hexdigest()


def split_indices(clips: ClipSet, seed: int) -> tuple[np.ndarray, np.ndarray, str]:
    train = np.flatnonzero(clips.split == TRAIN)
    test = np.flatnonzero(clips.split == TEST)
    if len(test):
        if len(train) < 2:
            raise UserError(f"only {len(train)} training clips; the MVAE needs at least 2 (split 0)")
        return train, test, "test split (split 1)"
    if len(train) < 10:
        raise UserError(f"only {len(train)} clips and no test split; give at least 10 clips")
    rng = np.random.default_rng(seed + 7919)
    order = rng.permutation(train)
    n_test = max(1, len(train) // 10)
    return np.sort(order[n_test:]), np.sort(order[:n_test]), "10 % of the training clips (the data has no test split)"


def lr_at(s: TrainSettings, step: int, frac: float) -> float:
    """Linear warm-up, then cosine from lr to lr / 20 over the run's progress ``frac`` in [0, 1]."""
    warm = min(1.0, (step + 1) / max(1, s.warmup_steps))
    frac = min(max(frac, 0.0), 1.0)
    return s.lr * warm * (0.05 + 0.95 * 0.5 * (1.0 + math.cos(math.pi * frac)))


# -- evaluation ---------------------------------------------------------------------------------------


def pixel_baseline(train_clips: np.ndarray) -> np.ndarray:
    """Per-pixel (t, y, x) foreground rate over the training clips, clipped away from 0 and 1."""
    return np.clip(train_clips.mean(axis=0, dtype=np.float64), 1e-4, 1 - 1e-4)


def evaluate(model: MaskedVideoAutoEncoder, clips: np.ndarray, baseline: np.ndarray,
             batch: int = 128, masked_too: bool = False, seed: int = 0) -> dict[str, Any]:
    """Reconstruction of unmasked clips from their posterior mean, vs the per-pixel-mean baseline."""
    was = model.training
    model.eval()
    bce_sum = se_sum = bce_masked = base_bce_sum = base_se_sum = 0.0
    n_pix = 0
    base = torch.from_numpy(np.asarray(baseline, dtype=np.float64))
    gen = torch.Generator().manual_seed(seed)
    try:
        with torch.inference_mode():
            for i in range(0, len(clips), batch):
                x = torch.from_numpy(clips[i:i + batch]).float()
                mu, _ = model.encode_stats(x)
                logits = model.decode_logits(mu)
                bce_sum += float(torch.nn.functional.binary_cross_entropy_with_logits(logits, x, reduction="sum"))
                xb = x.double()
                base_bce_sum += float(torch.nn.functional.binary_cross_entropy(base.expand_as(xb), xb, reduction="sum"))
                base_se_sum += float((base - xb).square().sum())
                se_sum += float((torch.sigmoid(logits) - x).square().sum())
                n_pix += x.numel()
                if masked_too and model.config.num_masked:
                    mask = model.random_mask(x.shape[0], gen)
                    mu_m, _ = model.encode_stats(x, mask)
                    bce_masked += float(torch.nn.functional.binary_cross_entropy_with_logits(
                        model.decode_logits(mu_m), x, reduction="sum"))
    finally:
        model.train(was)
    base_bce, base_mse = base_bce_sum / n_pix, base_se_sum / n_pix
    out = {"clips": int(len(clips)), "recon_bce": bce_sum / n_pix, "recon_mse": se_sum / n_pix,
           "baseline_bce": base_bce, "baseline_mse": base_mse,
           "bce_ratio": (bce_sum / n_pix) / base_bce if base_bce > 0 else float("nan"),
           "mse_ratio": (se_sum / n_pix) / base_mse if base_mse > 0 else float("nan"),
           "active_dims": active_dimensions(model, clips), "active_units": active_units(model, clips)}
    if masked_too and model.config.num_masked:
        out["recon_bce_masked_input"] = bce_masked / n_pix
    return out


# -- the loop -----------------------------------------------------------------------------------------


LOG_FIELDS = ["epoch", "step", "train_loss", "train_recon", "train_kl", "test_recon_bce", "test_mse",
              "active_dims", "active_units", "lr", "seconds"]


def train(s: TrainSettings, log: Callable[[str], None] = lambda m: print(m, file=sys.stderr)) -> dict[str, Any]:
    """Train (or resume) an MVAE; returns the final JSON metadata. Bad input raises UserError first."""
    validate(s)
    paths = out_paths(s.out)
    final_npz, final_json = weight_paths(paths["final"])
    ckpt_npz, ckpt_json = weight_paths(paths["ckpt"])
    folder = final_npz.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create folder {folder} ({exc.strerror or exc}); choose another --out") from exc
    if not os.access(folder, os.W_OK):
        raise UserError(f"cannot write to folder {folder}; choose another --out")

    clipset, file_index, summaries = load_data(tuple(Path(p) for p in s.data), s.config)
    train_idx, test_idx, test_desc = split_indices(clipset, s.seed)
    fingerprint = data_fingerprint(clipset)
    all_clips = clipset.clips  # bool [N, T, H, W]

    run_log = CsvLog(paths["log"], LOG_FIELDS)
    resume_state: dict[str, Any] | None = None
    resume_meta: dict[str, Any] = {}
    if s.resume:
        if not ckpt_json.is_file():
            raise UserError(f"--resume: no checkpoint {ckpt_json} to resume; start without --resume")
        resume_state, resume_meta = ckpt.read_training_state(paths["ckpt"])
        stored = ckpt.read_config(resume_meta, ckpt_json)
        if stored != s.config:
            diff = {k: [v, getattr(s.config, k)] for k, v in stored.to_dict().items() if getattr(s.config, k) != v}
            raise UserError(f"--resume: {ckpt_json} was trained with another MVAE config (stored, now: {diff}); "
                            "pass the same --config-json or start a fresh run with another --out")
        if resume_meta.get("data_fingerprint") != fingerprint:
            raise UserError(f"--resume: {ckpt_json} was trained on other clips ({resume_meta.get('data')}); "
                            "pass the same --data files or start a fresh run with another --out")
        if resume_meta.get("finished") and s.epochs is not None and resume_meta.get("epoch", 0) >= s.epochs \
                and s.minutes is None:
            raise UserError(f"--resume: the run in {ckpt_json} already finished {resume_meta['epoch']} epochs; "
                            "pass a larger --epochs to train on")
    elif ckpt_json.is_file():
        try:
            old = json.loads(ckpt_json.read_text())
        except (OSError, ValueError):
            old = {}
        if not old.get("finished", False):
            raise UserError(f"{ckpt_json} holds an unfinished run; pass --resume to continue it, or delete "
                            f"{ckpt_npz.name} and {ckpt_json.name} to start over")

    if s.threads:
        torch.set_num_threads(s.threads)
    epochs = s.epochs if s.epochs is not None else (None if s.minutes is not None else DEFAULT_EPOCHS)
    real = ~np.char.startswith(clipset.source.astype(str), "sim:")
    # the epoch's sampling list: real clips repeated real_weight times, so that the few real
    # recordings are not drowned by the many rendered clips
    epoch_idx = np.sort(np.concatenate([train_idx] + [train_idx[real[train_idx]]] * (s.real_weight - 1)))
    steps_per_epoch = max(1, len(epoch_idx) // s.batch)
    batch = min(s.batch, len(train_idx))

    torch.manual_seed(s.seed)
    model = MaskedVideoAutoEncoder(s.config)
    opt = torch.optim.AdamW(model.parameters(), lr=s.lr, weight_decay=s.weight_decay, betas=(0.9, 0.95))
    gen = torch.Generator().manual_seed(s.seed)
    rng = np.random.default_rng(s.seed)
    baseline = pixel_baseline(all_clips[train_idx])
    step = epoch = pos = 0
    elapsed_before = 0.0
    perm = rng.permutation(epoch_idx)
    if resume_state is not None:
        try:
            ckpt.load_state(model, {f"model/{k}": v.numpy() for k, v in resume_state["model"].items()}, ckpt_npz)
            opt.load_state_dict(resume_state["optimizer"])
            gen.set_state(resume_state["torch_rng"])
            set_generator_state(rng, resume_state["numpy_rng"])
            perm = np.asarray(resume_state["perm"], dtype=np.int64)
        except (KeyError, ValueError, RuntimeError) as exc:
            raise UserError(f"--resume: {ckpt_npz} does not fit this run ({str(exc).splitlines()[0]}); start a "
                            f"fresh run with another --out") from None
        step, epoch, pos = int(resume_meta["step"]), int(resume_meta["epoch"]), int(resume_meta["position"])
        elapsed_before = float(resume_meta.get("seconds", 0.0))
        log(f"resuming {ckpt_npz} at epoch {epoch}, step {step}")
        run_log.truncate("step", step)
    else:
        model.set_output_bias(float(all_clips[train_idx].mean()))
        run_log.start()

    common_meta = {"data": summaries, "data_fingerprint": fingerprint, "command": s.command,
                   "settings": {"batch": batch, "lr": s.lr, "weight_decay": s.weight_decay,
                                "warmup_steps": s.warmup_steps, "seed": s.seed, "epochs": epochs,
                                "minutes": s.minutes, "threads": torch.get_num_threads(),
                                "precision": s.precision, "real_weight": s.real_weight,
                                "augment": s.augment},
                   "test_set": test_desc, "train_clips": int(len(train_idx)), "test_clips": int(len(test_idx))}
    eval_idx = test_idx[np.linspace(0, len(test_idx) - 1, min(EVAL_CLIPS, len(test_idx))).astype(int)]

    def save_checkpoint(finished: bool) -> None:
        state = {"model": model.state_dict(), "optimizer": opt.state_dict(), "torch_rng": gen.get_state(),
                 "numpy_rng": generator_state(rng), "perm": perm}
        ckpt.write_training_state(paths["ckpt"], state, {**common_meta, "kind": "mvae-train",
                                                         "config": s.config.to_dict(), "step": step, "epoch": epoch,
                                                         "position": pos, "seconds": elapsed_now(),
                                                         "finished": finished})

    t_start = time.monotonic()

    def elapsed_now() -> float:
        return elapsed_before + time.monotonic() - t_start

    budget = s.minutes * 60.0 if s.minutes is not None else None
    total_steps = epochs * steps_per_epoch if epochs is not None else None
    bar = progress_bar(100.0, s.progress, unit="%")
    timer = CheckpointTimer(s.checkpoint_seconds)

    def progress(text: str, frac: float) -> None:
        bar.set_postfix_str(text, refresh=False)
        bar.update(round(100.0 * min(max(frac, 0.0), 1.0), 2) - bar.n)
    out_of_time = False
    model.train()
    half = resolve(s.precision, batch, 1) == "bfloat16"
    log(f"training MVAE on {len(train_idx)} clips ({len(test_idx)} test, {test_desc}); "
        f"{sum(p.numel() for p in model.parameters()) / 1e6:.2f} M parameters, batch {batch}, "
        f"{steps_per_epoch} steps/epoch, " + (f"{epochs} epochs" if epochs else "") +
        (f" within {s.minutes:g} min" if budget else ""))
    while (epochs is None or epoch < epochs) and not out_of_time:
        sums = np.zeros(3)
        n_steps = 0
        while pos + batch <= len(perm):
            idx = np.sort(perm[pos:pos + batch])
            batch_clips = all_clips[idx]
            if s.augment:
                batch_clips = augment_clips(batch_clips, real[idx], rng)
            x = torch.from_numpy(np.ascontiguousarray(batch_clips)).float()
            frac_steps = step / total_steps if total_steps else 0.0
            frac_time = (time.monotonic() - t_start) / budget if budget else 0.0
            frac = max(frac_steps, frac_time)
            lr = lr_at(s, step, frac)
            for g in opt.param_groups:
                g["lr"] = lr
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=half):
                out = model.loss(x, generator=gen)
            if not torch.isfinite(out["total"]):
                raise UserError(f"training diverged at step {step} (loss {out['total'].item()}); "
                                f"retry with a lower --lr than {s.lr:g}")
            opt.zero_grad(set_to_none=True)
            out["total"].backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
            opt.step()
            step += 1
            pos += batch
            n_steps += 1
            sums += [out["total"].item(), out["recon"].item(), out["kl"].item()]
            progress(f"epoch {epoch + 1}{'/' + str(epochs) if epochs else ''} step {step} "
                     f"loss {out['total'].item():.1f} recon {out['recon'].item():.1f} "
                     f"kl {out['kl'].item():.1f} active {int(out['active_dims'])} lr {lr:.1e}", frac)
            if budget is not None and time.monotonic() - t_start >= budget:
                out_of_time = True
                break
            if timer.due():
                save_checkpoint(False)
                timer.reset()
        if pos + batch > len(perm):  # epoch complete
            epoch += 1
            pos = 0
            perm = rng.permutation(epoch_idx)
            ev = evaluate(model, all_clips[eval_idx], baseline)
            mean = sums / max(n_steps, 1)
            row = {"epoch": epoch, "step": step, "train_loss": f"{mean[0]:.4f}", "train_recon": f"{mean[1]:.4f}",
                   "train_kl": f"{mean[2]:.4f}", "test_recon_bce": f"{ev['recon_bce']:.5f}",
                   "test_mse": f"{ev['recon_mse']:.5f}", "active_dims": ev["active_dims"],
                   "active_units": ev["active_units"],
                   "lr": f"{opt.param_groups[0]['lr']:.3e}", "seconds": f"{elapsed_now():.1f}"}
            save_checkpoint(False)
            timer.reset()
            run_log.write(row)
            progress(f"epoch {epoch} done: test BCE {ev['recon_bce']:.4f} "
                     f"(ratio {ev['bce_ratio']:.2f}), active dims {ev['active_dims']}",
                     max(step / total_steps if total_steps else 0.0,
                         (time.monotonic() - t_start) / budget if budget else 0.0))
    bar.close()
    if step == 0:
        raise UserError("the time budget ended before the first step; give more --minutes")

    metrics = evaluate(model, all_clips[test_idx], baseline, masked_too=True, seed=s.seed)
    real_test, real_train = test_idx[real[test_idx]], train_idx[real[train_idx]]
    gate = metrics
    if len(real_test) and len(real_train):
        # the target is on held-out real clips, against the mean of the real training clips
        metrics["real"] = gate = evaluate(model, all_clips[real_test], pixel_baseline(all_clips[real_train]))
    metrics["targets"] = {"bce_ratio_max": TARGET_BCE_RATIO, "active_dims_min": TARGET_ACTIVE_DIMS,
                          "on": "real test clips" if gate is not metrics else "all test clips",
                          "met": bool(gate["bce_ratio"] <= TARGET_BCE_RATIO
                                      and metrics["active_dims"] >= TARGET_ACTIVE_DIMS)}
    model.eval()
    meta = {**common_meta, "metrics": metrics, "training": {"epochs": epoch, "steps": step,
                                                            "seconds": elapsed_now(), "stopped_by_budget": out_of_time}}
    save_checkpoint(True)
    ckpt.save_mvae(paths["final"], model, **meta)
    log(f"wrote {final_npz} and {final_json}: test BCE {metrics['recon_bce']:.4f} vs per-pixel-mean baseline "
        f"{metrics['baseline_bce']:.4f} (ratio {metrics['bce_ratio']:.3f}, MSE ratio {metrics['mse_ratio']:.3f}), "
        f"active dims {metrics['active_dims']} of {s.config.latent_dim} "
        f"({metrics['active_units']} with a mean that varies over the clips)"
        + (f"; real test clips: ratio {metrics['real']['bce_ratio']:.3f}" if "real" in metrics else "")
        + ("" if metrics["targets"]["met"] else
           f"; below target (ratio <= {TARGET_BCE_RATIO}, active >= {TARGET_ACTIVE_DIMS}): train longer"))
    return ckpt.read_pair(paths["final"])[1]
