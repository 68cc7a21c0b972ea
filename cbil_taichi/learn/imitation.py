"""Imitation set-up of a training run: references -> MVAE latents -> transitions, clusters, D, r^S.

``cbil train --method cbil|amp|task``:

* ``task``: bio + task rewards only (W_S = 0), what every earlier prior was trained with;
* ``amp``: the discriminator on the same video features, every transition weighing 1 (the
  paper's fair AMP baseline: AMP's discriminator on implicit states, without clustering);
* ``cbil``: the same, with the cluster weights of the implicit-state groups (learn/clustering.py).

The references are videos or track files (``--reference``, repeatable), clipped in a
:class:`~cbil_taichi.video.reference.ReferenceScene`'s framing, which is also the camera the
training school is filmed with. Only the training time block of each reference (the first 80 %
of its frames; ``ReferenceWindows``) enters the discriminator; the run records which source
frames each block covers, and the held-out block is what `benchmarks/zebrafish_imitation.py`
evaluates against. Reference transitions are pairs of consecutive non-overlapping T-frame clips
of one block, taken at every start frame (stride 1), so a short recording still gives hundreds,
under each of the tank's symmetries that the scene allows (``ReferenceScene.symmetry``: a square
tank's mirror images and quarter turns, about the tank's centre).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from ..errors import UserError
from ..mvae.checkpoint import default_mvae_path, load_frozen_mvae
from ..video.track_reference import file_sha256
from .clustering import ImplicitStateClusters
from .discriminator import DiscriminatorConfig, DiscriminatorLearner
from .style import StyleReward

METHODS = ("task", "cbil", "amp")
STYLE_INPUTS = ("latents", "latents+motion")
"""What D sees of a clip: its MVAE latent (the paper), or the latent and six group motion features
(learn/motion_features.py: the latents carry no speed)."""


def reference_transitions(path: str | Path, scene, mvae, split: int | None = None) -> tuple[np.ndarray, dict]:
    """Transitions (z_t, z_t+T) [P, 2 * latent] of one reference in ``scene`` (``split``: TRAIN, TEST
    or None for both) and a JSON description of its time blocks."""
    from ..video.clips import TEST, TRAIN
    from ..video.reference import reference_windows
    from ..video.symmetry import symmetric_copies

    t = mvae.config.clip_shape[0]
    windows = reference_windows(path, scene, T=t, stride=1, clip_shape=tuple(mvae.config.clip_shape))
    clips = windows.clips
    if not clips.clips.any():
        raise UserError(f"reference {path}: no fish in any clip; check that it is the scene '{scene.name}''s recording")
    pairs = windows.consecutive_pairs()
    if len(pairs) == 0:
        raise UserError(f"reference {path}: too short for two consecutive {t}-frame clips in one time block")
    if split is not None:
        pairs = pairs[clips.split[pairs[:, 0]] == split]
        if len(pairs) == 0:
            raise UserError(f"reference {path}: its training time block is too short for two consecutive "
                            f"{t}-frame clips; give a longer recording")
    used = np.unique(pairs)
    parts = []
    copies = symmetric_copies(clips.clips[used], scene)  # the tank's symmetries (scene.symmetry)
    for copy in copies:
        z = np.zeros((clips.num_clips, mvae.config.latent_dim), np.float32)
        z[used] = mvae.encode(copy.astype(np.float32))
        parts.append(np.concatenate([z[pairs[:, 0]], z[pairs[:, 1]]], axis=1))
    trans = np.concatenate(parts).astype(np.float32)
    blocks = {}
    test_starts = windows.source_starts[clips.split == TEST]
    boundary = int(test_starts.min()) if len(test_starts) else int(len(windows.frames))
    if (clips.split == TRAIN).any():
        blocks["train_source_frames"] = [int(windows.source_starts[clips.split == TRAIN].min()), boundary]
    if len(test_starts):
        blocks["test_source_frames"] = [boundary, int(len(windows.frames))]
    info = {"path": str(path), "sha256": file_sha256(path), "kind": windows.kind, "fps": windows.fps,
            "source_frames": int(len(windows.frames)), **blocks, "symmetry": scene.symmetry,
            "symmetric_copies": len(copies)}
    return trans, info


def split_track_transitions(paths, scene, mvae, mvae_sha256: str, motion: bool = False) -> tuple[np.ndarray, list[dict]]:
    """Transitions of the training blocks of track files in a scene that names its splits (every piece drawn at
    30 fps, a start every 10 frames, latents cached: learn/track_transitions.py), and one JSON entry a file;
    ``motion``: each row followed by the motion features of its two clips."""
    from ..video.track_reference import load_track_reference
    from .motion_features import PAIR_WIDTH
    from .track_transitions import DEFAULT_STRIDE, piece_motion, piece_transitions

    t = int(mvae.config.clip_shape[0])
    fps = float(scene.fps) if scene.fps else 30.0
    pieces = load_track_reference(paths, scene, splits=("train",), min_frames=int(np.ceil(2 * t * fps / 30.0)) + 1)
    parts, infos = [], {}
    for piece in pieces:
        trans, cached = piece_transitions(piece, scene, mvae, mvae_sha256, DEFAULT_STRIDE)
        if motion:
            m = piece_motion(piece, scene, t, DEFAULT_STRIDE)
            trans = np.concatenate([trans, np.tile(m, (len(trans) // max(len(m), 1), 1))], axis=1) if len(m) \
                else np.zeros((0, trans.shape[1] + PAIR_WIDTH), np.float32)
        parts.append(trans)
        info = infos.setdefault(piece.sha256, {"path": piece.file, "sha256": piece.sha256, "kind": "tracks",
                                               "fps": piece.tracks.fps, "split": piece.split, "pieces": [],
                                               "stride": DEFAULT_STRIDE, "symmetry": scene.symmetry,
                                               "cached_pieces": 0})
        info["pieces"].append([piece.tracks.start_frame, piece.tracks.start_frame + piece.tracks.num_frames])
        info["cached_pieces"] += int(cached)
    width = 2 * mvae.config.latent_dim + (PAIR_WIDTH if motion else 0)
    trans = np.concatenate(parts) if parts else np.zeros((0, width), np.float32)
    return trans, list(infos.values())


@dataclasses.dataclass
class Imitation:
    """What a cbil / amp run adds to PPO: the reference, its clusters, D and the style reward."""

    method: str
    reference: np.ndarray
    clusters: ImplicitStateClusters | None
    learner: DiscriminatorLearner
    style: StyleReward
    references: list
    mvae_path: str
    mvae_sha256: str
    style_input: str = "latents"

    def summary(self) -> dict:
        """JSON metadata for run.json's sidecar and the exported prior."""
        from .motion_features import MOTION_FEATURES

        out = {"method": self.method, "references": self.references, "reference_transitions": len(self.reference),
               "mvae": {"path": self.mvae_path, "sha256": self.mvae_sha256}, "style_input": self.style_input,
               **({"motion_features": list(MOTION_FEATURES)} if self.style_input == "latents+motion" else {}),
               "discriminator": dataclasses.asdict(self.learner.cfg)}
        if self.clusters is not None:
            out["clusters"] = {**self.clusters.summary(),
                               "centres": np.round(self.clusters.centres, 5).tolist()}
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        """Reference transitions and clusters (saved beside the run as reference.npz)."""
        out = {"reference": self.reference}
        if self.clusters is not None:
            out.update({f"clusters.{k}": v for k, v in self.clusters.arrays().items()})
        return out


def build_imitation(method: str, references: list[str], scene, num_envs: int, agents_per_env: int,
                    mvae_path: str | None = None, disc: dict | None = None, seed: int = 0,
                    saved: dict | None = None, style_input: str = "latents") -> Imitation:
    """Encode the references' training blocks, cluster them (cbil), and make D and the style reward
    (``style_input``: one of STYLE_INPUTS).

    ``saved`` (arrays of :meth:`Imitation.arrays`) reuses a run's stored reference and clusters on
    --resume instead of recomputing them."""
    if method not in ("cbil", "amp"):
        raise ValueError(f"method must be cbil or amp for imitation, got {method!r}")
    if not references:
        raise UserError(f"--method {method} learns from reference videos: pass --reference VIDEO_OR_TRACKS")
    from ..video.clips import TRAIN
    from ..render.scene_renderer import make_scene_renderer

    from ..video.reference import TRACK_SUFFIXES

    if style_input not in STYLE_INPUTS:
        raise UserError(f"--style-input {style_input}: choose one of {', '.join(STYLE_INPUTS)}")
    motion = style_input == "latents+motion"
    mvae, path = load_frozen_mvae(mvae_path)
    infos, parts = [], []
    split_tracks = [r for r in references if scene.train and Path(r).suffix.lower() in TRACK_SUFFIXES]
    if motion and len(split_tracks) < len(references):
        raise UserError("--style-input latents+motion needs track references in a scene that names its splits "
                        f"(zebrafish_ring, zebrafish_open_tank), not {scene.name}'s; use --style-input latents")
    for ref in references:
        if ref not in split_tracks:
            trans, info = reference_transitions(ref, scene, mvae, split=TRAIN)
            parts.append(trans)
            infos.append(info)
    if split_tracks:
        trans, track_infos = split_track_transitions(split_tracks, scene, mvae, file_sha256(path), motion)
        parts.append(trans)
        infos += track_infos
    if saved is not None:
        reference = np.asarray(saved["reference"], np.float32)
    else:
        reference = np.concatenate(parts)
    if len(reference) < 8:
        raise UserError(f"the references give only {len(reference)} training transitions; give longer recordings")
    clusters = None
    if method == "cbil":
        if saved is not None and "clusters.centres" in saved:
            clusters = ImplicitStateClusters.from_arrays({k[len("clusters."):]: v for k, v in saved.items()
                                                          if k.startswith("clusters.")})
        else:
            clusters = ImplicitStateClusters.fit(reference[:, :2 * mvae.config.latent_dim], seed=seed)
    try:
        cfg = DiscriminatorConfig(**(disc or {}))
    except (TypeError, ValueError) as exc:
        raise UserError(f"--disc-params: {exc}") from None
    learner = DiscriminatorLearner(reference, cfg, seed=seed)
    renderer = make_scene_renderer(scene, num_envs, agents_per_env)
    motion_of = None
    if motion:
        from ..video.windows import TARGET_FPS
        from .motion_features import clip_motion_features

        bl, cage = float(scene.species_config.body_length), scene.cage

        def motion_of(positions):
            return clip_motion_features(positions, TARGET_FPS, bl, cage)
    style = StyleReward(mvae, learner, renderer, num_envs, agents_per_env, clusters=clusters,
                        frames=mvae.config.clip_shape[0], motion=motion_of)
    shown = "cbil_taichi/priors/mvae.npz (shipped)" if path.resolve() == default_mvae_path().resolve() else str(path)
    return Imitation(method, reference, clusters, learner, style, infos, shown, file_sha256(path), style_input)
