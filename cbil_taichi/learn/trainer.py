"""The training run: SchoolEnv + PPO, logs, atomic checkpoints, resume, and the exported prior.

A run folder holds::

    run.json          what the run is (task, species, sizes, seed, PPO config, layout): checked on --resume
    log.csv           one row per PPO update: steps, seconds, rewards and every reward term, losses
    checkpoint.npz    PPO state (+ .json; the weights format of cbil_taichi/weights.py), written atomically
                      every ``checkpoint_seconds``; with --method cbil|amp it also holds D, its optimiser
                      and replay buffer (under extra/), so that learner and discriminator are one save
    reference.npz     with --method cbil|amp: the reference transitions and the clusters (reused on --resume),
    reference.json    in the project's weights format
    imitation.json    with --method cbil|amp: references and their time blocks, K, frequencies, centres
    prior.npz/.json   the exported motion prior (weights, normalisation, metadata), at the end
"""

import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np
import torch

from ..atomic import atomic_path
from ..config import CageConfig, SpeciesConfig, TaskConfig
from ..env.vec_env import HEADING_SPREAD_DEG, W_BIO, SchoolEnv
from ..errors import UserError
from ..progress import progress_bar
from ..rundir import CheckpointTimer, CsvLog
from ..sim.observe import OBS_LAYOUT, OBS_LAYOUT_VERSION
from ..weights import read_weights, write_weights
from .ppo import PPO, PPOConfig, load_checkpoint, rollout, save_checkpoint

TRAIN_PPO = {"update_epochs": 5, "num_minibatches": 8, "init_log_std": -1.0}
"""PPO settings of `cbil train` where they differ from PPOConfig's defaults: 800 agents x 64 steps
give 51,200 transitions per update, so more, smaller minibatch steps than ML-Agents' 3 x 4 are
needed to learn in minutes; a smaller initial action noise (std 0.37) keeps a school from
colliding while it learns."""

CRITIC_WARMUP_UPDATES = 4
"""Updates that train only the critic when a run starts from a prior, a cloned controller or a
residual on a rule controller: none brings a critic, and advantages from an untrained one would
first unlearn the policy."""
REFERENCE_FORMAT = "cbil-imitation-reference"
"""The weights format of a run's reference.npz / .json (the reference transitions and clusters)."""

LOG_FIELDS = ["update", "agent_steps", "seconds", "agent_steps_per_s", "reward", "task_return",
              "collisions_per_agent_step"]


START_KINDS = ("scratch", "prior", "clone", "residual")


@dataclasses.dataclass(frozen=True)
class Start:
    """Where a run's policy starts (the Trainer's one branch point, :meth:`Trainer._start_policy`):

    * ``scratch``: a fresh network;
    * ``prior``: a motion prior's actor, log-std and observation normalisation (fine-tuning), ``prior`` its
      file and ``prior_sha256`` its weights' hash (so --resume finds the same starting point); a residual
      prior keeps its base, ``controller`` and ``params``;
    * ``clone``: a behaviour-cloned copy of the rule controller ``controller`` ('rules' or 'boids') with
      ``params`` (GoalRuleParams or BoidsParams overrides), from ``clone_steps`` environment steps of its data;
    * ``residual``: the rule controller ``controller`` with ``params`` plus a learned correction that starts at
      zero (PPOConfig.residual).
    """

    kind: str = "scratch"
    prior: str | None = None
    prior_sha256: str | None = None
    controller: str | None = None
    params: dict = dataclasses.field(default_factory=dict)
    clone_steps: int = 600

    def __post_init__(self):
        if self.kind not in START_KINDS:
            raise ValueError(f"start kind {self.kind!r}: choose one of {', '.join(START_KINDS)}")
        if (self.kind == "prior") != (self.prior is not None):
            raise ValueError("a 'prior' start names its prior, and only it does")
        if self.kind in ("clone", "residual") and self.controller is None:
            raise ValueError(f"a {self.kind!r} start names its rule controller")
        if self.kind == "scratch" and (self.controller is not None or self.params):
            raise ValueError("a 'scratch' start has no controller")

    def residual_base(self) -> tuple[str, dict] | None:
        """The rule controller a residual policy adds its correction to (a residual start, or a residual
        prior fine-tuned), else None."""
        if self.kind in ("residual", "prior") and self.controller is not None:
            return self.controller, dict(self.params)
        return None


def _start_from_older_run(run: dict) -> dict:
    """A run.json ``run`` written before :class:`Start` (separate init_prior, init_controller, residual_on
    fields), in today's layout, so that such a run still resumes."""
    if "start" in run or not any(k in run for k in ("init_prior", "init_controller", "residual_on")):
        return run
    run = dict(run)
    prior, sha = run.pop("init_prior", None), run.pop("init_prior_sha256", None)
    clone, steps = run.pop("init_controller", None), run.pop("clone_steps", 600)
    base, base_params = run.pop("residual_on", None), run.pop("residual_params", {})
    if prior is not None:
        start = Start("prior", prior=prior, prior_sha256=sha, controller=base, params=base_params)
    elif clone is not None:
        start = Start("clone", controller=clone, params=run.get("teacher_params", {}), clone_steps=steps)
    elif base is not None:
        start = Start("residual", controller=base, params=base_params)
    else:
        start = Start()
    run["start"] = json.loads(json.dumps(dataclasses.asdict(start)))
    return run


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """One training run (everything --resume must find unchanged)."""

    task: str
    species: str
    envs: int = 16
    fish: int = 50
    seed: int = 0
    episode_seconds: float = 20.0
    direction: str = "both"
    """Circling direction drawn per environment ('both' trains one prior for either direction)."""
    ppo: dict = dataclasses.field(default_factory=lambda: dict(TRAIN_PPO))
    """PPOConfig overrides (default TRAIN_PPO)."""
    heading_spread_deg: float = HEADING_SPREAD_DEG
    """Initial headings within +-this of a per-environment direction (see SchoolEnv)."""
    train_task: dict = dataclasses.field(default_factory=dict)
    """TaskConfig fields that differ while training only (feeding: food_per_env, feed_reach_bl:
    more and easier food makes the sparse feeding reward frequent enough to learn from);
    evaluation and the exported prior's task keep the defaults."""
    start: Start = dataclasses.field(default_factory=Start)
    """Where the policy starts: scratch, a prior, a cloned rule controller, or a residual on one (:class:`Start`)."""
    teacher: str | None = None
    """The rule controller ('rules' or 'boids', with teacher_params) that PPOConfig.teacher_coef
    imitates: the cloned one, or any other while fine-tuning."""
    teacher_params: dict = dataclasses.field(default_factory=dict)
    """The teacher's parameter overrides (GoalRuleParams or BoidsParams fields)."""
    bio_weight: float = W_BIO
    """W_B of the training reward (the paper's 0.1; W_H stays 0.5). Evaluation scores r^H alone."""
    method: str = "task"
    """'task' (bio + task rewards), 'amp' (+ the style reward of D, every transition weighing 1) or
    'cbil' (+ the style reward weighted by the implicit-state clusters); learn/imitation.py."""
    references: tuple = ()
    """Reference videos or track files of --method cbil|amp (their training time blocks only)."""
    reference_sha256: tuple = ()
    """Their sha256, so --resume finds the same references."""
    scene: str | None = None
    """The ReferenceScene (name or .toml) the references were filmed in and the school is filmed with."""
    mvae: str | None = None
    """The frozen MVAE (.npz); None: the shipped default."""
    disc: dict = dataclasses.field(default_factory=dict)
    """DiscriminatorConfig overrides (e.g. w_gp)."""
    style_weight: float = 0.4
    """W_S of the training reward (the paper's 0.4)."""
    style_input: str = "latents"
    """What D sees of a clip: 'latents' (the paper) or 'latents+motion' (learn/motion_features.py)."""
    obstacles: int = 0
    """Random rocks in the training cage (env/rocks.py), placed from ``seed`` and shared by every environment;
    0: an empty cage. Evaluation stays in the empty cage (comparable with every other prior)."""
    action_std: float | None = None
    """Reset the Gaussian policy's std to this at the start (None: the prior's, the clone's or
    TRAIN_PPO's). A prior trained long from scratch can end with std ~1 on actions clipped to
    [-1, 1]; its mean is then tuned for noisy, mostly saturated actions rather than for the
    deterministic ones it runs with. A small std lets PPO tune those (measured on the circling
    prior: no gain in task return; docs/priors.md)."""


class Trainer:
    """Runs PPO on a SchoolEnv for a number of agent-steps; see the module docstring."""

    def __init__(self, run: RunConfig, out: Path, species: SpeciesConfig, cage: CageConfig = CageConfig(),
                 checkpoint_seconds: float = 60.0, command: str = ""):
        self.run, self.out, self.species, self.cage = run, Path(out), species, cage
        self.checkpoint_seconds = checkpoint_seconds
        self.command = command
        self.eval_task = TaskConfig(name=run.task, direction=run.direction if run.task == "circling"
                                    else "clockwise")
        self.task = dataclasses.replace(self.eval_task, **run.train_task)
        self.imitation = None
        if run.method != "task":
            from ..video.scene import load_scene
            from .imitation import build_imitation

            saved = None
            ref_path = self.out / "reference.npz"
            if ref_path.is_file() and (self.out / "run.json").is_file():
                saved, _ = read_weights(ref_path, format=REFERENCE_FORMAT, version=1, what="imitation reference",
                                        fix="start the run again without --resume")
            self.imitation = build_imitation(run.method, list(run.references), load_scene(run.scene), run.envs,
                                             run.fish, run.mvae, run.disc, run.seed, saved=saved,
                                             style_input=run.style_input)
        from ..env.rocks import training_obstacles

        self.env = SchoolEnv(species, cage, self.task, num_envs=run.envs, agents_per_env=run.fish,
                             episode_seconds=run.episode_seconds, seed=run.seed,
                             heading_spread_deg=run.heading_spread_deg, bio_weight=run.bio_weight,
                             style_reward=None if self.imitation is None else self.imitation.style,
                             style_weight=run.style_weight,
                             obstacles=training_obstacles(cage, species, run.obstacles, run.seed))
        base = run.start.residual_base()
        cfg = PPOConfig(**{**run.ppo, "residual": base is not None})
        self.ppo = PPO.for_env(self.env, cfg, seed=run.seed)
        self.log_path = self.out / "log.csv"
        self.checkpoint_path = self.out / "checkpoint.npz"
        self.log = CsvLog(self.log_path, LOG_FIELDS, extra=True)
        self.elapsed = 0.0
        self.teacher = None
        self.base = None
        if base is not None:
            from ..env.evaluation import controller_policy

            self.base = controller_policy(*base)
        if cfg.teacher_coef > 0:
            if run.teacher is None:
                raise UserError("a teacher-imitation loss (--teacher-coef) needs a teacher: "
                                "--init-controller or --teacher rules|boids")
            from ..env.evaluation import controller_policy

            self.teacher = controller_policy(run.teacher, run.teacher_params)

    # ------------------------------------------------------------------ run folder
    def _run_json(self) -> dict:
        return {"run": dataclasses.asdict(self.run), "species": dataclasses.asdict(self.species),
                "cage": dataclasses.asdict(self.cage), "obs_layout": OBS_LAYOUT,
                "obs_layout_version": OBS_LAYOUT_VERSION, "obs_dim": self.env.obs_dim,
                "obs_wall_scale": self.env.observer.wall_scale}

    def start(self, resume: bool) -> None:
        """Create the run folder, or check it and restore the last checkpoint with ``resume``."""
        meta_path = self.out / "run.json"
        if resume:
            if not meta_path.is_file() or not self.checkpoint_path.is_file():
                raise UserError(f"--resume: {self.out} holds no run with a checkpoint; start it without --resume")
            try:
                saved = json.loads(meta_path.read_text())
            except json.JSONDecodeError as exc:
                raise UserError(f"--resume: {meta_path} is not valid JSON ({exc}); start a new run") from exc
            mine = json.loads(json.dumps(self._run_json()))
            if isinstance(saved.get("run"), dict):
                # fields added to RunConfig since the run started take their defaults there
                defaults = json.loads(json.dumps(dataclasses.asdict(RunConfig(task="", species=""))))
                saved["run"] = {**{k: v for k, v in defaults.items() if k not in ("task", "species")},
                                **_start_from_older_run(saved["run"])}
            diffs = [k for k in mine if saved.get(k) != mine[k]]
            if diffs:
                raise UserError(f"--resume: the run in {self.out} differs in {', '.join(diffs)}; "
                                "resume it with its own settings or choose another --out")
            extra, states = load_checkpoint(self.checkpoint_path, self.ppo)
            if self.imitation is not None:
                if "discriminator" not in states:
                    raise UserError(f"--resume: {self.checkpoint_path} holds no discriminator; start a new run")
                try:
                    self.imitation.learner.load_state_dict(states["discriminator"])
                except (KeyError, ValueError) as exc:
                    raise UserError(f"--resume: {self.checkpoint_path}'s discriminator does not fit this run ({exc}); "
                                    "start a new run") from None
            self.elapsed = float(extra.get("seconds", 0.0))
            self.log.truncate("update", int(extra.get("update", 0)))
            self.env.rng = np.random.default_rng([self.run.seed, int(extra.get("update", 0))])
        else:
            if meta_path.exists():
                raise UserError(f"{self.out} already holds a run; pass --resume to continue it or choose "
                                "another --out")
            self.out.mkdir(parents=True, exist_ok=True)
            self._start_policy()
            if self.imitation is not None:
                write_weights(self.out / "reference.npz", self.imitation.arrays(), {"method": self.run.method},
                              format=REFERENCE_FORMAT, version=1)
                with atomic_path(self.out / "imitation.json") as tmp:
                    tmp.write_text(json.dumps(self.imitation.summary(), indent=1))
            with atomic_path(meta_path) as tmp:
                tmp.write_text(json.dumps(self._run_json(), indent=1))

    def _start_policy(self) -> None:
        """The one branch point of a run's start (:class:`Start`): load a prior, clone a rule controller, or
        keep the fresh network (a residual's correction starts at zero); then the policy's std."""
        start = self.run.start
        if start.kind == "prior":
            self._warm_start()
        elif start.kind == "clone":
            from .clone import clone_controller

            report = clone_controller(self.env, self.ppo, start.controller, start.clone_steps, self.run.seed,
                                      start.params)
            with atomic_path(self.out / "clone.json") as tmp:
                tmp.write_text(json.dumps(report, indent=1))
        std = self.run.action_std
        if std is None and start.kind == "residual":
            from .clone import CLONE_LOG_STD

            std = math.exp(CLONE_LOG_STD)  # as after cloning: first rollouts behave like the base
        if std is not None:
            with torch.no_grad():
                self.ppo.model.log_std.fill_(math.log(std))

    def _warm_start(self) -> None:
        """Copy a motion prior's actor, log-std and observation normalisation into the learner."""
        from .prior import load_prior

        start = self.run.start
        prior = load_prior(start.prior)
        prior.check_compatible(OBS_LAYOUT, OBS_LAYOUT_VERSION, self.species.name)
        if prior.metadata["npz_sha256"] != start.prior_sha256:
            raise UserError(f"--init-prior {start.prior} changed while the run was being set up; "
                            "start the run again")
        model = self.ppo.model
        layers = model.actor_linears()
        arrays = prior.actor_arrays()
        if [tuple(layer.weight.shape) for layer in layers] != [w.shape for w, _ in arrays]:
            raise UserError(f"--init-prior {start.prior} has actor layers {prior.metadata['hidden']}, "
                            f"this run trains {list(model.hidden)}; start from scratch or match the sizes")
        with torch.no_grad():
            for layer, (w, b) in zip(layers, arrays):
                layer.weight.copy_(torch.from_numpy(w))
                layer.bias.copy_(torch.from_numpy(b))
            model.log_std.copy_(torch.from_numpy(prior.log_std))
        # a large count keeps the prior's statistics: the actor's weights were fitted to them
        self.ppo.obs_rms.load_state_dict({"mean": prior.obs_mean, "var": prior.obs_var, "count": 1e7})

    # ------------------------------------------------------------------ loop
    def train(self, total_agent_steps: int, progress: bool = True, on_log=None) -> dict:
        """Train until ``total_agent_steps`` (summed over agents); returns the last log row. ``on_log(row)`` is
        called with every row written to log.csv (a sweep reports them to Ray Tune)."""
        env, ppo = self.env, self.ppo
        obs = env.reset(int(np.random.default_rng([self.run.seed, ppo.num_updates]).integers(2**31)))
        started = time.perf_counter() - self.elapsed
        timer = CheckpointTimer(self.checkpoint_seconds)
        bar = progress_bar(total_agent_steps, progress, unit="step", unit_scale=True, initial=ppo.global_step)
        row: dict = {}
        while ppo.global_step < total_agent_steps:
            t0 = time.perf_counter()
            obs = rollout(env, ppo, obs, self.teacher, self.base).clone()
            style_metrics = self.imitation.style.update() if self.imitation is not None else {}
            warm_started = self.run.start.kind != "scratch"
            warming_up = warm_started and ppo.num_updates < CRITIC_WARMUP_UPDATES
            metrics = ppo.update(value_only=warming_up)
            now = time.perf_counter()
            steps = ppo.cfg.num_steps * env.num_agents
            row = {"update": ppo.num_updates, "agent_steps": ppo.global_step, "seconds": now - started,
                   "agent_steps_per_s": steps / (now - t0),
                   "reward": metrics.get("reward/total", metrics.get("rollout_reward")),
                   "task_return": metrics.get("reward/task"),
                   "collisions_per_agent_step": metrics.get("reward/collisions", float("nan"))}
            row.update({k: v for k, v in metrics.items() if k not in row})
            row.update(style_metrics)
            self.log.write(row)
            if on_log is not None:
                on_log(row)
            bar.update(min(ppo.global_step, total_agent_steps) - bar.n)
            bar.set_postfix_str(f"task {row['task_return']:.3f}, {row['agent_steps_per_s'] / 1e3:.1f}k steps/s",
                                refresh=False)
            if timer.due():
                self.save_checkpoint(now - started)
                timer.reset()
        bar.close()
        self.elapsed = time.perf_counter() - started
        self.save_checkpoint(self.elapsed)
        return row

    # ------------------------------------------------------------------ the prior
    def evaluate(self, seconds: float = 20.0) -> dict:
        """The final evaluation of the policy: `cbil evaluate`'s task return and collisions (2 episodes, seed
        + 1); ``seconds`` 0 skips it (both figures None)."""
        from ..env.evaluation import evaluate_prior_object

        if seconds <= 0:
            return {"task_return": None, "collisions_per_fish_minute": None}
        return evaluate_prior_object(self.ppo, self.eval_task, self.species, episodes=2, seed=self.run.seed + 1,
                                     base=self.base, cage=self.cage, fish=self.run.fish, seconds=seconds)

    def prior_metadata(self, evaluation: dict, eval_seconds: float) -> dict:
        """The prior's .json fields: what was trained, how, on what, and its final evaluation."""
        from .curves import read_training_curve

        run = self.run
        rounded = lambda x: None if x is None else round(float(x), 4)  # noqa: E731
        meta = {"task": run.task, "species": self.species.name, "obs_layout": OBS_LAYOUT,
                "obs_layout_version": OBS_LAYOUT_VERSION, "obs_wall_scale": self.env.observer.wall_scale,
                "training_command": self.command, "steps": int(self.ppo.global_step),
                "final_task_return": rounded(evaluation["task_return"]),
                "final_collisions_per_fish_minute": rounded(evaluation["collisions_per_fish_minute"]),
                "final_eval_seconds": eval_seconds, "direction": run.direction if run.task == "circling" else None,
                "training_seconds": round(self.elapsed, 1), "envs": run.envs, "fish": run.fish,
                "heading_spread_deg": run.heading_spread_deg, "training_task_overrides": dict(run.train_task)}
        if run.action_std is not None:
            meta["initial_action_std"] = run.action_std
        if run.obstacles:
            meta["training_obstacles"] = {"rocks": run.obstacles, "seed": run.seed}
        meta["bio_weight"] = run.bio_weight
        meta["method"] = run.method
        if self.cage != CageConfig():
            meta["cage"] = dataclasses.asdict(self.cage)
        if self.imitation is not None:
            from ..video.scene import load_scene

            scene = load_scene(run.scene)
            meta["imitation"] = {**self.imitation.summary(), "scene": run.scene, "style_weight": run.style_weight}
            if scene.train or scene.validation or scene.test:
                meta["imitation"]["splits"] = {"train": list(scene.train), "validation": list(scene.validation),
                                               "test": list(scene.test)}
        meta["episode_seconds"] = run.episode_seconds
        # the curve travels with the prior: the report's task-return figure needs no run folder
        meta["training_curve"] = read_training_curve(self.log_path)
        base = run.start.residual_base()
        if base is not None:
            meta["residual_on"] = {"controller": base[0], "params": base[1]}
        if run.start.kind == "prior":
            from .prior import load_prior

            start = load_prior(run.start.prior).metadata
            meta["fine_tuned_from"] = {k: start.get(k) for k in ("training_command", "steps", "training_seconds",
                                                                 "npz_sha256", "fine_tuned_from")}
        if run.start.kind == "clone":
            meta["cloned_from"] = {"controller": run.start.controller, "teacher_params": dict(run.start.params),
                                   "clone_steps": run.start.clone_steps}
        if run.teacher is not None:
            meta["imitated_teacher"] = {"controller": run.teacher, "teacher_params": dict(run.teacher_params),
                                        "teacher_coef": self.ppo.cfg.teacher_coef,
                                        "teacher_loss": run.ppo.get("teacher_loss") or "mse"}
        return meta

    def export_prior(self, path: str | Path, evaluation: dict, eval_seconds: float) -> Path:
        """Write the trained policy as a motion prior (``path`` .npz and its .json; learn/prior.py)."""
        from .prior import export_prior

        return export_prior(path, self.ppo, None, self.prior_metadata(evaluation, eval_seconds))

    def save_checkpoint(self, seconds: float) -> None:
        states = {} if self.imitation is None else {"discriminator": self.imitation.learner.state_dict()}
        save_checkpoint(self.checkpoint_path, self.ppo, {"update": self.ppo.num_updates, "seconds": seconds,
                                                         "agent_steps": self.ppo.global_step}, states=states)

