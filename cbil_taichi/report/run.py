"""`cbil report` in code: every method on every reference of references.toml, measured as the paper does.

For each entry (a task with its reference, :mod:`cbil_taichi.report.references`) and each method:

* **cbil**, **amp**, **task**: the shipped prior :func:`find_prior` names (``<prior>_<method>.npz``, or
  ``<prior>.npz`` when its .json says it was trained with that method; no ``method`` there means task
  only); a method with no prior is a row "not trained";
* **boids**, **rules** (the task's goal-following rules): no training.

Measured (settings in :class:`ReportSettings`; docs/report.md has the definitions):

* from ``episodes`` schools of the scene's fish count in the scene's cage (animation mode, the training
  start: random layout, headings within 45 degrees of one direction), ``seconds`` after ``settle_s``,
  filmed by the scene's renderer: the JS divergence of MVAE latents of their 10-frame clips to the
  held-out reference clips' (``latent_js``, the paper's main table), the Frechet distance between them,
  and the five collective statistics as JS divergences to the held-out tracks';
* APD: ``apd_trajectories`` trajectories of ``apd_frames`` frames from one initial state (positions of
  every fish in body lengths), the same small Gaussian noise added to every controller's actions (the
  simulator and the priors are deterministic); mean and std over ``apd_states`` initial states;
* normalised task return (mean, std over episodes) and collisions per fish-minute: ``cbil evaluate``'s
  evaluation (:func:`cbil_taichi.env.evaluation.evaluate`) in the scene's cage; not for the task 'none'.

Beside the methods, one row ``real`` per entry: the recording's own training block measured against its
held-out block as every method is (latent JS, Frechet, the five statistics), the floor below which the
column cannot tell a method from real fish.

The held-out entries (recordings minutes long, on their scene's held-out split: report/held_out.py) are
measured as `cbil compare` measures a scene; their ``real`` row is the leave-one-out floor.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

import numpy as np

from ..errors import UserError

LEARNED = ("cbil", "amp", "task")
NOCLUST = "cbil_noclust"
"""The clustering ablation when it is shipped as its own prior (``<prior>_noclust.npz``)."""
RULES = ("boids", "rules")
METHODS = LEARNED + RULES
REAL = "real"
"""The row of the recording's own training block against its held-out block: how close real fish come."""
STATS = ("polarisation", "milling", "nearest_neighbour_distance", "speed", "turning_rate")
COLUMNS = ("entry", "task", "direction", "scene", "method", "prior", "status", "latent_js", "latent_js_std",
           "frechet", *(f"js_{k}" for k in STATS), "js_mean5", "js_wall_distance", "js_mean6", "js_mean6_low",
           "js_mean6_high", "reversal_rate", "one_way_fraction", "apd", "apd_std", "task_return", "task_return_std",
           "collisions_per_fish_minute", "training_steps")
"""The columns of report.csv, in order (empty where a value does not apply; see docs/report.md)."""


@dataclasses.dataclass(frozen=True)
class ReportSettings:
    """How much of everything the report runs (defaults: the full report; :meth:`quick`: a test's)."""

    episodes: int = 4
    seconds: float = 20.0
    settle_s: float = 3.0
    max_fish: int | None = None
    eval_episodes: int = 10
    eval_fish: int = 50
    eval_seconds: float = 20.0
    apd_trajectories: int = 50
    apd_frames: int = 50
    apd_states: int = 3
    apd_noise: float = 0.1
    reference_stride: int = 1
    tsne_points: int = 300
    tsne_iterations: int = 1000
    held_out_schools: int = 4
    held_out_seconds: float = 120.0
    held_out_bootstrap: int = 200
    held_out_reference_s: float | None = None
    """Held-out entries (report/held_out.py): schools x seconds per row, bootstrap draws, and the seconds of
    each piece of the recording read (None: all of it)."""
    seed: int = 0

    @classmethod
    def quick(cls) -> "ReportSettings":
        return cls(episodes=1, seconds=2.0, settle_s=0.5, max_fish=10, eval_episodes=2, eval_fish=8,
                   eval_seconds=1.0, apd_trajectories=4, apd_frames=10, apd_states=2, reference_stride=5,
                   tsne_points=40, tsne_iterations=250, held_out_schools=2, held_out_seconds=10.0,
                   held_out_bootstrap=10, held_out_reference_s=30.0)


def priors_dir() -> Path:
    from importlib import resources

    return Path(str(resources.files("cbil_taichi.priors")))


def prior_method(path: Path) -> str:
    """The method a prior was trained with, from its .json ('task' when it does not say)."""
    meta = json.loads(path.with_suffix(".json").read_text())
    return str(meta.get("method") or "task")


def find_prior(folder: Path, stem: str, method: str) -> Path | None:
    """``<stem>_<method>.npz``, else ``<stem>.npz`` if it was trained with ``method``, else None."""
    own = Path(folder) / f"{stem}_{method}.npz"
    if own.is_file() and own.with_suffix(".json").is_file():
        return own
    bare = Path(folder) / f"{stem}.npz"
    if bare.is_file() and bare.with_suffix(".json").is_file() and prior_method(bare) == method:
        return bare
    return None


def find_ablation(folder: Path, stem: str) -> tuple[Path | None, str]:
    """The prior without cluster weights: ``<stem>_noclust.npz`` if shipped, else the amp prior (the same
    training here: amp is cbil with every transition weighing 1), with a word on which it is."""
    own = Path(folder) / f"{stem}_noclust.npz"
    if own.is_file() and own.with_suffix(".json").is_file():
        return own, own.name
    amp = find_prior(folder, stem, "amp")
    return amp, (f"{amp.name} (amp: cbil with every transition weighing 1)" if amp else "not trained")


# ------------------------------------------------------------------------ controllers


def make_controller(method: str, spec, prior=None, seed: int = 0):
    """An unbound controller of ``method`` for the entry (a loaded ``prior`` for learned methods)."""
    from ..controllers.learned import LearnedController
    from ..controllers.registry import WithTaskState, rule_controller

    task = spec.task_config()
    if method in LEARNED or method == NOCLUST:
        return LearnedController(prior, task, seed=seed, precision="float32")
    if method == "boids":
        return rule_controller("boids", length_scale=spec.rule_length_scale)
    return WithTaskState(task, "rules", length_scale=spec.rule_length_scale, seed=seed)


def _task_states(ctrl):
    for obj in (ctrl, getattr(ctrl, "inner", None)):
        if obj is not None and hasattr(obj, "tasks"):
            yield obj.tasks


def _same_goal(ctrl) -> None:
    """Give every environment environment 0's goal (direction, v*): one initial state for APD."""
    for tasks in _task_states(ctrl):
        for field in (tasks.direction_sign, tasks.target_speed):
            v = field.to_numpy()
            field.from_numpy(np.full_like(v, v[0]))


# ------------------------------------------------------------------------ measurements


def film_school(school, ctrl, renderer, settle_s: float, seconds: float, clip_frames: int):
    """Drive ``school`` with the bound ``ctrl`` for ``settle_s``, then film ``seconds`` more (whole clips of
    ``clip_frames``) with ``renderer``: positions [E, F, N, 3] and clips [E * C, T, H, W], each school's clips
    together, in time order (``renderer`` None: positions only, clips None)."""
    for _ in range(int(round(settle_s / school.dt))):
        school.step(ctrl.act(school))
    t = int(clip_frames)
    steps = max(t, int(round(seconds / school.dt)) // t * t)
    e, n = school.num_envs, school.agents_per_env
    pos = np.zeros((steps, e * n, 3), np.float32)
    frames = None if renderer is None else np.zeros((steps, e, renderer.height, renderer.width), bool)
    for k in range(steps):
        school.step(ctrl.act(school))
        pos[k] = school.pos.to_numpy()
        if frames is not None:
            frames[k] = renderer.render_school(school)
    pos = pos.reshape(steps, e, n, 3).transpose(1, 0, 2, 3)
    if frames is None:
        return pos, None
    res_v, res_u = frames.shape[2:]
    clips = frames.reshape(steps // t, t, e, res_v, res_u).transpose(2, 0, 1, 3, 4).reshape(-1, t, res_v, res_u)
    return pos, clips


class Runner:
    """Schools, renderer and MVAE for one entry, reused by every method."""

    def __init__(self, spec, scene, mvae, settings: ReportSettings):
        from ..config import SimConfig
        from ..sim.school import School
        from ..render.scene_renderer import make_scene_renderer

        self.spec, self.scene, self.mvae, self.s = spec, scene, mvae, settings
        self.fish = scene.fish if settings.max_fish is None else min(scene.fish, settings.max_fish)
        species, cage = scene.species_config, scene.cage
        self.species = species
        self.school = School(species, cage, SimConfig(num_agents=self.fish, num_envs=settings.episodes,
                                                      seed=settings.seed, mode="animation"))
        self.renderer = make_scene_renderer(scene, settings.episodes, self.fish)
        self.apd_school = School(species, cage, SimConfig(num_agents=self.fish, num_envs=settings.apd_trajectories,
                                                          seed=settings.seed, mode="animation"))
        self.eval_envs = {}  # one per observation layout version

    def rollout(self, factory) -> tuple[np.ndarray, np.ndarray]:
        """Positions [E, F, N, 3] and clips [E * C, T, H, W] of a controller from the training start."""
        s, school = self.s, self.school
        school.reset(s.seed, heading="spread", spread_deg=45.0)
        ctrl = factory()
        ctrl.bind(school)
        return film_school(school, ctrl, self.renderer, s.settle_s, s.seconds, int(self.mvae.config.clip_shape[0]))

    def apd(self, factory) -> tuple[float, float]:
        """Mean and std over initial states of the APD of noisy trajectories from each (module notes)."""
        from ..metrics import apd

        s, school = self.s, self.apd_school
        bl = float(self.species.body_length)
        values, ctrl = [], None
        for k in range(s.apd_states):
            school.reset(s.seed + 1000 + k, heading="spread", spread_deg=45.0)
            n = self.fish
            tile = lambda a: np.tile(a[:n], (s.apd_trajectories,) + (1,) * (a.ndim - 1))  # noqa: E731
            school.set_state(tile(school.pos.to_numpy()), tile(school.yaw.to_numpy()), tile(school.pitch.to_numpy()),
                             tile(school.speed.to_numpy()), tile(school.body_length.to_numpy()))
            if ctrl is None:
                ctrl = factory()
                ctrl.bind(school)
            else:  # as a new controller would start, without compiling its kernels again
                ctrl.reset()
            _same_goal(ctrl)
            rng = np.random.default_rng(s.seed + k)
            traj = np.zeros((s.apd_frames, school.num_agents, 3))
            for f in range(s.apd_frames):
                act = np.asarray(ctrl.act(school), np.float32)
                act = np.clip(act + rng.normal(0.0, s.apd_noise, act.shape), -1.0, 1.0).astype(np.float32)
                school.step(act)
                traj[f] = school.pos.to_numpy()
            traj = traj.reshape(s.apd_frames, s.apd_trajectories, n, 3).transpose(1, 0, 2, 3) / bl
            values.append(apd(traj))
        return float(np.mean(values)), float(np.std(values))

    def task_return(self, method: str, prior=None) -> dict | None:
        """``cbil evaluate``'s figures in the scene's cage (None for the task 'none')."""
        from ..env.evaluation import controller_policy, evaluation_env, obs_version_of, prior_policy

        if self.spec.task == "none":
            return None
        s = self.s
        policy = prior_policy(prior) if prior is not None else controller_policy(method)
        version = obs_version_of(policy)
        if version not in self.eval_envs:
            self.eval_envs[version] = evaluation_env(self.spec.task_config(), self.species, s.eval_episodes, s.seed,
                                                     s.eval_fish, s.eval_seconds, self.scene.cage, version)
        return evaluate_in(self.eval_envs[version], policy, s.seed, s.eval_seconds)


def evaluate_in(env, policy, seed: int, seconds: float) -> dict:
    """The task return and collisions of ``policy`` on a reused evaluation environment."""
    from ..env.evaluation import evaluate_in as _evaluate_in

    row = _evaluate_in(env, policy, seed, seconds)
    row.pop("per_episode")
    return row


def latent_row(z: np.ndarray, ref, groups: np.ndarray | None = None) -> dict:
    """Latent JS and Frechet distance of ``z`` to the held-out clips; with ``groups`` (the school of each
    row, at least 3 of them) also ``latent_js_std``, the leave-one-school-out jackknife's standard error."""
    from ..metrics import frechet_distance, js_divergence

    row = {"latent_js": float(js_divergence(z, ref.held_z, seed=0)), "frechet": float(frechet_distance(z, ref.held_z))}
    if groups is not None and len(np.unique(groups)) >= 3:
        ids = np.unique(groups)
        loo = np.array([js_divergence(z[groups != g], ref.held_z, seed=0) for g in ids])
        row["latent_js_std"] = float(np.sqrt((len(ids) - 1) / len(ids) * np.sum((loo - loo.mean()) ** 2)))
    return row


def real_row(ref) -> dict:
    """The recording's training block against its held-out block, measured as every method is."""
    return {**latent_row(ref.train_z, ref), **_stats_js(ref.train_stats, ref)}


def stats_row(pos: np.ndarray, ref, species) -> dict:
    from ..metrics import collective_statistics

    samples = {k: [] for k in STATS}
    for e in range(len(pos)):
        for k, v in collective_statistics(pos[e], 30.0, float(species.body_length)).items():
            samples[k].append(v)
    gen = {k: np.concatenate(v) for k, v in samples.items()}
    if any(len(v) == 0 for v in gen.values()):
        return {}
    return _stats_js(gen, ref)


def _stats_js(gen: dict, ref) -> dict:
    from ..metrics import compare_collective

    js = compare_collective(gen, ref.held_stats)
    out = {f"js_{k}": float(js[k]) for k in STATS}
    out["js_mean5"] = float(np.mean([js[k] for k in STATS]))
    return out


# ------------------------------------------------------------------------ training curves


def training_curve(prior_path: Path | None, root: Path) -> dict:
    """{'steps', 'task_return', 'source'} of a prior's training: its run's log.csv when the folder its
    training command wrote (``--out``, relative to ``root``) is here, else the curve its .json carries
    (``cbil train`` writes one), else only the final figures of its .json."""
    from ..learn.curves import read_training_curve

    if prior_path is None:
        return {}
    meta = json.loads(prior_path.with_suffix(".json").read_text())
    m = re.search(r"--out\s+(\S+)", str(meta.get("training_command", "")))
    if m:
        log = Path(root) / m.group(1) / "log.csv"
        curve = read_training_curve(log, most=None)
        if curve is not None:
            return {"steps": [float(v) for v in curve["agent_steps"]], "task_return": curve["task_return"],
                    "source": str(log)}
    carried = meta.get("training_curve")
    if carried and carried.get("agent_steps"):
        return {"steps": [float(v) for v in carried["agent_steps"]],
                "task_return": [float(v) for v in carried["task_return"]],
                "source": f"{prior_path.with_suffix('.json').name} (its training curve)"}
    if "steps" in meta and meta.get("final_task_return") is not None:  # null: trained with --eval-seconds 0
        return {"steps": [float(meta["steps"])], "task_return": [float(meta["final_task_return"])],
                "source": f"{prior_path.with_suffix('.json').name} (final only)"}
    return {}


# ------------------------------------------------------------------------ the whole report


def _fmt(v, digits=3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    return f"{v:.{digits}f}" if isinstance(v, float) else str(v)


def run_report(out: Path, entries: list, settings: ReportSettings, data: Path | None, priors: Path,
               mvae_path=None, progress: bool = True, root: Path = Path("."), log=print,
               command: str = "cbil report", held_out: list = ()) -> dict:
    """Measure every method on every entry and on every ``held_out`` entry (report/held_out.py) and write
    report.md, report.csv, report.json and the PNGs into ``out`` (which must exist and be writable); returns
    the results."""
    from threadpoolctl import threadpool_limits

    from ..runtime import torch_threads

    # one thread for torch and the BLAS / OpenMP pools while the report runs: the batches here are small,
    # and spinning worker threads cost far more than they give on a busy 2-core machine
    with torch_threads(1), threadpool_limits(1):
        return _measure_and_write(out, entries, settings, data, priors, mvae_path, progress, root, log, command,
                                  held_out)


def _measure_and_write(out, entries, settings, data, priors, mvae_path, progress, root, log, command,
                       held_out) -> dict:
    import time

    from ..mvae.checkpoint import load_frozen_mvae
    from ..progress import progress_bar
    from ..runtime import init_taichi
    from . import figures

    t0 = time.perf_counter()
    init_taichi()
    mvae, _ = load_frozen_mvae(mvae_path)
    drawn: dict = {}  # the recording drawn last, shared by the entries that cut it
    from .held_out import RULE_ROWS, held_out_rows

    jobs = sum(len(METHODS) + 1 for _ in entries) + len(held_out) * (len(LEARNED) + len(RULE_ROWS) + 2)
    bar = progress_bar(jobs, progress, unit="run", desc="cbil report")
    curves: dict = {}  # per prior stem (entries of one task share them), filled by the first entry of each
    results = [_measure_entry(spec, data, priors, mvae, settings, drawn, root, bar, log, curves) for spec in entries]
    rows = [row for r in results for row in r.rows]
    skipped = {r.spec.name: r.skipped for r in results if r.skipped}
    held_summaries = {}
    for spec in held_out:
        bar.set_postfix_str(f"{spec.name}: held-out split")
        done = bar.n
        try:
            held_rows, held_summaries[spec.name] = held_out_rows(spec, data, priors, mvae, settings, bar)
            rows += held_rows
        except UserError as exc:
            skipped[spec.name] = str(exc)
            log(f"skipped {spec.name}'s reference: {exc}")
        bar.update(done + len(LEARNED) + len(RULE_ROWS) + 2 - bar.n)  # rows of priors not shipped
    bar.close()
    refs = {r.spec.name: r.ref for r in results}
    latents = {r.spec.name: r.latents for r in results}
    clusters = {r.spec.name: r.clusters for r in results if r.clusters is not None}
    ablations = {r.spec.name: r.ablation for r in results}

    files = figures.write_figures(out, entries, refs, latents, curves, clusters, settings, log=log)
    result = {"command": command, "wall_s": time.perf_counter() - t0,
              "settings": dataclasses.asdict(settings), "rows": rows, "skipped": skipped,
              "ablation_source": ablations, "references": {k: _ref_summary(r) for k, r in refs.items() if r},
              "held_out": held_summaries,
              "curves": {k: {m: c.get("source", "none") for m, c in v.items()} for k, v in curves.items()},
              "figures": files}
    from .write import write_csv, write_json, write_markdown

    write_csv(out / "report.csv", rows)
    write_json(out / "report.json", result)
    write_markdown(out / "report.md", result, entries, held_out)
    return result


@dataclasses.dataclass
class EntryResult:
    """What one entry of references.toml gave: its reference (None: skipped, with the reason), one row per
    method and the real row, each method's latents, the clustering ablation's source and the cbil prior's
    clusters."""

    spec: object
    ref: object | None
    skipped: str | None
    rows: list
    latents: dict
    ablation: str
    clusters: dict | None


def _measure_entry(spec, data, priors, mvae, settings, drawn, root, bar, log, curves: dict) -> EntryResult:
    from .references import build_reference

    bar.set_postfix_str(f"{spec.name}: reference")
    skipped = None
    try:
        ref = build_reference(spec, data, mvae, stride=settings.reference_stride, drawn=drawn)
    except UserError as exc:
        skipped, ref = str(exc), None
        log(f"skipped {spec.name}'s reference: {exc}")
    bar.update(1)
    runner = Runner(spec, ref.scene if ref else _scene(spec), mvae, settings)
    ab_path, ab_label = find_ablation(priors, spec.prior)
    extra = (NOCLUST,) if ab_path is not None and ab_path.name.endswith("_noclust.npz") else ()
    rows, latents = [], {}
    for method in METHODS + extra:
        bar.set_postfix_str(f"{spec.name}: {method}")
        path = ab_path if method == NOCLUST else find_prior(priors, spec.prior, method) if method in LEARNED else None
        rows.append(method_row(spec, method, path, runner, ref, mvae, settings, latents))
        bar.update(1)
    if ref is not None:
        rows.append({**_row_head(spec, REAL), **real_row(ref)})
    cbil = find_prior(priors, spec.prior, "cbil")
    clusters = None
    if cbil is not None:
        clusters = (json.loads(cbil.with_suffix(".json").read_text()).get("imitation") or {}).get("clusters")
    if spec.task != "none" and spec.prior not in curves:
        curves[spec.prior] = {m: training_curve(find_prior(priors, spec.prior, m), root) for m in LEARNED}
    return EntryResult(spec, ref, skipped, rows, latents, ab_label, clusters)


def _row_head(spec, method: str) -> dict:
    return {"entry": spec.name, "task": spec.task, "direction": spec.direction or "", "scene": spec.scene,
            "method": method, "prior": "", "status": "ok"}


def method_row(spec, method: str, prior_path, runner, ref, mvae, settings, latents: dict) -> dict:
    """The report's one row of (entry, method): the learned method's prior (``prior_path``; None: "not
    trained") or the rule controller, filmed against the entry's reference (None: "no reference"), its APD
    and, for a task, its return; the method's latents go into ``latents``."""
    from ..learn.prior import load_prior

    row = _row_head(spec, method)
    prior = None
    if method in LEARNED or method == NOCLUST:
        if prior_path is None:
            return {**row, "status": "not trained", "prior": f"{spec.prior}_{method}.npz"}
        prior = load_prior(prior_path)
        row.update(prior=prior_path.name, training_steps=int(prior.metadata.get("steps", 0)))
    factory = (lambda m=method, p=prior: make_controller(m, spec, p, settings.seed))
    if ref is not None:
        pos, clips = runner.rollout(factory)
        z = mvae.encode(clips.astype(np.float32))
        latents[method] = z
        row.update(latent_row(z, ref, np.repeat(np.arange(len(pos)), len(z) // len(pos))))
        row.update(stats_row(pos, ref, runner.species))
    else:
        row["status"] = "no reference"
    row["apd"], row["apd_std"] = runner.apd(factory)
    tr = runner.task_return(method, prior)
    if tr is not None:
        row.update(task_return=tr["task_return"], task_return_std=tr["task_return_std"],
                   collisions_per_fish_minute=tr["collisions_per_fish_minute"])
    return row


def _scene(spec):
    from ..video.scene import load_scene

    return load_scene(spec.scene)


def _ref_summary(ref) -> dict:
    a, b = ref.spec.frames
    return {"recording": ref.spec.recording, "frames": [a, b], "train_frames": [a, ref.boundary],
            "held_out_frames": [ref.boundary, b], "held_out_clips": int(len(ref.held_z)),
            "symmetric_copies": ref.copies, "rotation": round(ref.rotation, 4),
            "held_out_medians": {k: round(float(np.median(v)), 4) for k, v in ref.held_stats.items()}}
