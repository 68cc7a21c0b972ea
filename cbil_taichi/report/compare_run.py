"""The filming half of `cbil compare`: real samples from a track reference, schools driven by each
controller in the scene, and the printed table (the statistics: report/compare.py)."""

from __future__ import annotations

import math

import numpy as np

from ..config import SimConfig, TaskConfig
from .compare import COMPARED, Samples

SETTLE_S = 5.0


def real_samples(pieces, scene) -> tuple[Samples, list[tuple[Samples, Samples]]]:
    """The recording's samples, and the leave-one-out folds: (one file, the other files) per file, or for a
    single file (its first half of frames, its second half)."""
    bl = float(scene.species_config.body_length)
    centre = (0.0, 0.0) if scene.cage.shape == "ring" else None

    def samples(parts) -> Samples:
        s = Samples()
        for tracks in parts:
            s.add(scene.px_to_world(tracks.positions + 0.5), tracks.fps, bl, scene.cage, centre)
        return s

    every = [p.tracks for p in pieces]
    files = sorted({p.sha256 for p in pieces})
    if len(files) > 1:
        folds = [(samples([p.tracks for p in pieces if p.sha256 == f]),
                  samples([p.tracks for p in pieces if p.sha256 != f])) for f in files]
    else:
        total = sum(t.num_frames for t in every)
        first, second, seen = [], [], 0
        for t in every:
            cut = int(np.clip(total // 2 - seen, 0, t.num_frames))
            if cut > 1:
                first.append(t.slice(0, cut))
            if t.num_frames - cut > 1:
                second.append(t.slice(cut, t.num_frames))
            seen += t.num_frames
        folds = [(samples(first), samples(second)), (samples(second), samples(first))]
    return samples(every), folds


def make_controller(name: str, scene, prior=None, seed: int = 0, overrides: dict | None = None):
    """A controller of `cbil compare` by name (rule lengths scaled from 1 m tuna to the scene's species), with
    ``overrides`` of its rule parameters."""
    from ..controllers.base import ZeroController
    from ..controllers.registry import WithTaskState, rule_controller
    from ..controllers.learned import LearnedController

    scale = float(scene.species_config.body_length)
    task = TaskConfig(name="none")
    if prior is not None:
        return LearnedController(prior, task, seed=seed, precision="float32")
    if name == "zeros":
        return ZeroController()
    if name == "random":
        return rule_controller("random_walk", overrides=overrides, length_scale=scale, seed=seed)
    if name == "rules":
        return WithTaskState(task, "rules", overrides=overrides, length_scale=scale, seed=seed)
    return rule_controller(name, overrides=overrides, length_scale=scale)


def real_latents(pieces, scene, mvaes) -> list:
    """Per MVAE, :class:`~cbil_taichi.report.compare.Latents` of the recording: each piece drawn at 30 fps in
    the scene's framing, cut into non-overlapping clips, encoded (a bootstrap block is 10 s of one piece)."""
    from ..video.reference import draw_tracks
    from .compare import Latents

    out = [([], [], []) for _ in mvaes]
    block = 0
    for piece in pieces:
        tracks = piece.tracks.resample(30.0)
        for a in range(0, tracks.num_frames, 3000):
            part = tracks.slice(a, min(a + 3000, tracks.num_frames))
            clips = _clips(draw_tracks(part, scene, piece.file), mvaes[0].config.clip_shape[0])
            if len(clips) == 0:
                continue
            blocks = block + np.arange(len(clips)) * clips.shape[1] // int(BLOCK_CLIP_S * 30)
            block = int(blocks[-1]) + 1
            for k, mvae in enumerate(mvaes):
                out[k][0].append(mvae.encode(clips.astype(np.float32)))
                out[k][1].append(blocks)
                out[k][2].append(np.full(len(clips), piece.sha256))
    return [Latents(np.concatenate(z), np.concatenate(b), np.concatenate(g)) for z, b, g in out]


BLOCK_CLIP_S = 10.0


def _clips(frames: np.ndarray, t: int) -> np.ndarray:
    n = len(frames) // t
    return frames[:n * t].reshape(n, t, *frames.shape[1:])


def film_controllers(scene, names, priors, fish: int, seconds: float, schools: int, seed: int, fps: float,
                     bar=None, mvaes=(), variants=None) -> tuple[dict[str, Samples], list[dict]]:
    """Samples of each controller's ``schools`` schools (one School, reset to the same layouts for every
    controller), recorded at ``fps``; with ``mvaes``, also per MVAE the latents of the schools filmed in the
    scene's framing (name -> Latents). ``variants``: row name -> (rule controller, parameter overrides)."""
    from ..sim.school import School
    from ..render.scene_renderer import make_scene_renderer
    from ..video.tracks import Tracks
    from .compare import Latents
    from .run import film_school

    species, cage = scene.species_config, scene.cage
    school = School(species, cage, SimConfig(num_agents=fish, num_envs=schools, seed=seed, mode="animation"))
    bl = float(species.body_length)
    centre = (0.0, 0.0) if cage.shape == "ring" else None
    rows, latents = {}, [{} for _ in mvaes]
    renderer = make_scene_renderer(scene, schools, fish) if mvaes else None
    t = int(mvaes[0].config.clip_shape[0]) if mvaes else 1
    for name in names:
        base, overrides = (variants or {}).get(name, (name, None))
        ctrl = make_controller(base, scene, priors.get(name), seed, overrides)
        school.reset(seed)
        ctrl.bind(school)
        pos, clips = film_school(school, ctrl, renderer, SETTLE_S, seconds, t)
        if clips is not None:
            per_school = len(clips) // schools
            blocks = np.arange(len(clips)) // per_school * 10_000 + (np.arange(len(clips)) % per_school) * t \
                // int(BLOCK_CLIP_S * 30)
            for k, mvae in enumerate(mvaes):
                z = np.concatenate([mvae.encode(clips[i:i + 512].astype(np.float32)) for i in range(0, len(clips), 512)])
                latents[k][name] = Latents(z, blocks, np.arange(len(clips)) // per_school)
        s = Samples()
        for env in range(schools):
            tracks = Tracks(pos[env].astype(np.float64), 1.0 / school.dt, units="m").resample(fps)
            s.add(tracks.positions, fps, bl, cage, centre)
        rows[name] = s
        if bar is not None:
            bar.update(1)
    return rows, latents


def compare_scene(scene, pieces, names, priors, fish: int, seconds: float, schools: int, seed: int,
                  bootstrap: int, mvaes=(), variants=None, bar=None) -> list[dict]:
    """The rows of `cbil compare` (report/compare.py's :func:`compare_rows`, with ``latent_<k>`` figures per
    MVAE): every controller of ``names``, variant of ``variants`` and prior of ``priors`` (row name -> loaded
    prior) filmed in ``scene`` against the recording's ``pieces``; ``bar`` advances once per row and twice more."""
    from .compare import compare_rows, latent_figures

    real, folds = real_samples(pieces, scene)
    rows_to_run = [n for n in names if n not in priors] + list(variants or {}) + list(priors)
    rows, latents = film_controllers(scene, rows_to_run, priors, fish=fish, seconds=seconds, schools=schools,
                                     seed=seed, fps=pieces[0].tracks.fps, bar=bar, mvaes=mvaes, variants=variants)
    table = compare_rows(rows, real, folds, seed=seed, bootstrap=bootstrap)
    if bar is not None:
        bar.update(1)
    if mvaes:
        for k, real_z in enumerate(real_latents(pieces, scene, mvaes)):
            figures = latent_figures(latents[k], real_z, seed=seed, bootstrap=min(bootstrap, 50))
            for row in table:
                row[f"latent_{k}"] = figures[row["controller"]]
    if bar is not None:
        bar.update(1)
    return table


def format_table(table: list[dict], scene, pieces, mvae_names=()) -> str:
    """The comparison as a Markdown table (JS with its 90 % interval; ring scalars with ratios)."""
    minutes = sum(p.tracks.num_frames / p.tracks.fps for p in pieces) / 60.0
    files = len({p.sha256 for p in pieces})
    head = ["controller", *COMPARED, "mean"]
    latent_keys = [(k, f"latent_{i}") for i in range(len(mvae_names)) for k in ("latent_js", "frechet")]
    head += [f"{'latent JS' if k == 'latent_js' else 'Frechet'} ({mvae_names[int(key[7:])]})" for k, key in latent_keys]
    ring = "ring" in table[0]
    if ring:
        head += ["reversals / min (x real)", "one-way (- real)"]
    lines = [f"scene {scene.name}: {files} reference file(s), {minutes:.1f} min; JS divergence (0 = alike, "
             f"1 = disjoint) [90 % block-bootstrap interval]",
             "| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
    cell = lambda f: "-" if not math.isfinite(f[0]) else f"{f[0]:.3f} [{f[1]:.2f}, {f[2]:.2f}]"  # noqa: E731
    for row in table:
        cells = [row["controller"], *(cell(row[k]) for k in COMPARED), cell(row["mean"])]
        cells += [cell(row[key][k]) if key in row else "-" for k, key in latent_keys]
        if ring:
            r = row["ring"]
            cells += [f"{r['reversal_rate']:.2f} ({r['reversal_ratio']:.2f})",
                      f"{r['one_way_fraction']:.2f} ({r['one_way_difference']:+.2f})"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
