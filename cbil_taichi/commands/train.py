"""`cbil train`: learn a motion prior for one task with PPO on the Taichi School."""

import dataclasses
import shlex
from pathlib import Path

from ..cli_support import non_negative_float, non_negative_int, positive_float, positive_int
from ..config import TASKS, load_species
from ..errors import UserError

HELP = "train a motion prior for a task (PPO on the same Taichi kernels)"


def add_arguments(parser) -> None:
    parser.add_argument("--task", required=True, help=f"one of {', '.join(TASKS)}")
    parser.add_argument("--method", default="task", choices=("task", "cbil", "amp"),
                        help="task: bio + task rewards (default); amp: + the style reward of a discriminator on "
                             "MVAE latents of --reference clips; cbil: the same weighted by implicit-state clusters")
    parser.add_argument("--reference", action="extend", nargs="+", default=[], metavar="VIDEO_OR_TRACKS",
                        help="with --method cbil|amp: reference videos (mp4, avi, gif) or track files (npy, txt, "
                             "csv, mat) of the --scene's recording (several, or repeated); only their training "
                             "block is used: the scene's train files or blocks where it names splits, else each "
                             "file's first 80 %%")
    parser.add_argument("--scene", default=None,
                        help="with --method cbil|amp: the reference scene (built-in name such as zebrafish_tank, "
                             "or a .toml) that sets the species, tank, fish count and camera")
    parser.add_argument("--mvae", default=None, help="with --method cbil|amp: the frozen MVAE (default: the shipped one)")
    parser.add_argument("--disc-params", default=None, metavar="JSON",
                        help="with --method cbil|amp: discriminator settings, e.g. '{\"w_gp\": 5, \"learning_rate\": 1e-4}'")
    parser.add_argument("--style-input", default="latents", choices=("latents", "latents+motion"),
                        help="with --method cbil|amp: what the discriminator sees of a clip: its MVAE latent (the "
                             "paper), or also six group motion features (speed, turning, walls, neighbours; "
                             "track references only)")
    parser.add_argument("--style-weight", type=non_negative_float, default=0.4,
                        help="with --method cbil|amp: W_S of the training reward (default 0.4, the paper's)")
    parser.add_argument("--species", default=None, help="built-in species name or a species .toml (default tuna, "
                                                         "or the --scene's)")
    parser.add_argument("--out", required=True, help="run folder (logs, checkpoints, the exported prior)")
    parser.add_argument("--steps", type=positive_int, default=4_000_000,
                        help="agent-steps to train (summed over all fish; default 4M, the paper's count)")
    parser.add_argument("--envs", type=positive_int, default=16, help="environments trained side by side")
    parser.add_argument("--fish", type=positive_int, default=None,
                        help="fish per environment (default 50, the paper's; with --scene, the scene's count)")
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--direction", default="both", choices=("clockwise", "counterclockwise", "both"),
                        help="circling: direction(s) to train; 'both' makes one prior for either")
    parser.add_argument("--food", type=positive_int, default=None,
                        help="feeding: food items per environment while training (default: the task's 4; "
                             "more makes the sparse reward easier to learn, evaluation keeps 4)")
    parser.add_argument("--feed-reach", type=positive_float, default=None,
                        help="feeding: reach in body lengths while training (default: the task's 0.3; "
                             "evaluation keeps 0.3)")
    parser.add_argument("--learning-rate", type=positive_float, default=None,
                        help="Adam learning rate (default 3e-4, the paper's; lower suits fine-tuning)")
    parser.add_argument("--anneal-lr", action="store_true",
                        help="decay the learning rate linearly to 0 by --steps (settles the final policy)")
    parser.add_argument("--init-prior", default=None,
                        help="fine-tune: start from this motion prior's policy (.npz) instead of from scratch")
    parser.add_argument("--init-controller", default=None, choices=("rules", "boids", "random_walk"),
                        help="start from a behaviour-cloned copy of this rule controller, then PPO (its metre "
                             "lengths as tuned on 1 m tuna: scale them with --teacher-params for small fish)")
    parser.add_argument("--clone-steps", type=positive_int, default=600,
                        help="with --init-controller: environment steps of teacher data (default 600)")
    parser.add_argument("--teacher-params", default=None, metavar="JSON",
                        help="with --init-controller or --teacher: override the rule controller's parameters, "
                             "e.g. '{\"cohesion\": 2.0}'")
    parser.add_argument("--residual-on", default=None, choices=("rules", "boids"),
                        help="train a residual policy: this rule controller's action plus the network's "
                             "correction (starts as the controller itself; residual policy learning)")
    parser.add_argument("--residual-params", default=None, metavar="JSON",
                        help="with --residual-on: override the base controller's parameters, "
                             "e.g. '{\"wall_brake\": 5}'")
    parser.add_argument("--action-std", type=positive_float, default=None,
                        help="start the policy's exploration std here (default: 0.37 from scratch, 0.22 after "
                             "--init-controller or with --residual-on, the prior's own with --init-prior); e.g. 0.2 to fine-tune a "
                             "prior whose std grew large, so PPO tunes the deterministic actions it runs with")
    parser.add_argument("--bio-weight", type=non_negative_float, default=0.1,
                        help="W_B, the weight of the bio-inspired reward beside W_H = 0.5 for the task "
                             "(default 0.1, the paper's); collisions end an episode whatever it is")
    parser.add_argument("--teacher-coef", type=positive_float, default=None,
                        help="keep imitating a rule controller during PPO with this weight on the visited "
                             "states (kickstarting; e.g. 1.0), so PPO improves on it rather than trading the "
                             "task for the bio-inspired reward; the teacher is --init-controller's or --teacher")
    parser.add_argument("--teacher-loss", default=None, choices=("mse", "executed"),
                        help="with --teacher-coef: mse (default) on the raw mean action, or executed: on the "
                             "clipped action the school performs (for fine-tuning a PPO-trained prior)")
    parser.add_argument("--teacher", default=None, choices=("rules", "boids"),
                        help="the rule controller --teacher-coef imitates when it is not cloned first "
                             "(e.g. while fine-tuning an --init-prior)")
    parser.add_argument("--episode-seconds", type=positive_float, default=20.0,
                        help="time limit of a training episode (default 20 s, as evaluation); shorter ones "
                             "spend more of the training on the start from the limited-range layout, where "
                             "the circling school loses its return and meets the walls")
    parser.add_argument("--eval-seconds", type=non_negative_float, default=20.0,
                        help="length of each of the 2 episodes of the final evaluation whose task return and "
                             "collisions go into the prior's .json (default 20 s, as `cbil evaluate`; 0 skips it "
                             "and records null)")
    parser.add_argument("--obstacles", type=non_negative_int, default=0, metavar="N",
                        help="N random rocks in the training cage, placed from --seed (a fish that touches one "
                             "collides, as at a wall): a prior that keeps off a shot's obstacles")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    parser.add_argument("--checkpoint-seconds", type=float, default=60.0, help="checkpoint interval")
    parser.add_argument("--export", default=None, help="also copy the prior to this .npz path")
    parser.add_argument("--threads", type=positive_int, default=None,
                        help="CPU threads for Taichi and torch (default: all cores; 1 is far faster when "
                             "another job shares the cores, as spinning thread pools then stall)")


@dataclasses.dataclass
class TrainPlan:
    """What :func:`check_arguments` found in a `cbil train` command line, before any work."""

    scene: object
    references: list
    disc: dict
    species: object
    cage: object
    fish: int
    train_task: dict
    teacher: str | None


def check_arguments(args) -> TrainPlan:
    """Every check of a `cbil train` command line that needs no Taichi (files, scene, species, flag
    combinations); a UserError names the problem. `cbil sweep` runs it for every trial before starting any."""
    if args.task not in TASKS:
        raise UserError(f"--task {args.task}: unknown task; choose one of {', '.join(TASKS)}")
    scene, references, disc = _imitation_arguments(args)
    if scene is not None:
        if args.species is not None and load_species(args.species).name != scene.species_config.name:
            raise UserError(f"--species {args.species} differs from the scene's {scene.species}; drop --species")
        if args.fish is not None and args.fish != scene.fish:
            raise UserError(f"--fish {args.fish}: the scene '{scene.name}' films {scene.fish} fish, and the "
                            "discriminator would tell the counts apart; drop --fish")
        from ..video.track_reference import check_training_files

        check_training_files(references, scene)  # validation and test recordings never reach training
        species, cage, fish = scene.species_config, scene.cage, scene.fish
    else:
        from ..config import default_cage

        species = load_species(args.species or "tuna")
        cage, fish = default_cage(species), args.fish or 50  # birds bring their own sky
    train_task = {k: v for k, v in (("food_per_env", args.food), ("feed_reach_bl", args.feed_reach))
                  if v is not None}
    if train_task and args.task != "feeding":
        raise UserError(f"--food and --feed-reach apply to --task feeding only, not {args.task}; drop them")
    teacher = _teacher(args)
    if args.obstacles:
        from ..env.rocks import place_rocks

        place_rocks(cage, species, args.obstacles, args.seed)  # they fit, or one line before any work
    if args.export is not None and not args.export.endswith(".npz"):
        raise UserError(f"--export {args.export}: the prior path must end in .npz")
    return TrainPlan(scene, references, disc, species, cage, fish, train_task, teacher)


def train(args, plan: TrainPlan, on_log=None) -> dict:
    """Train, evaluate and export as `cbil train` does; ``on_log(row)`` sees every log row. Returns the
    trainer, the last log row, the final evaluation and the paths written (prior, curve, export)."""
    species, fish = plan.species, plan.fish
    args.fish = fish
    from ..runtime import init_taichi

    init_taichi(threads=args.threads)
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    from ..learn.trainer import RunConfig, Start, Trainer
    from ..sim.observe import OBS_LAYOUT, OBS_LAYOUT_VERSION

    prior, init_sha, teacher_params = _starting_point(args, species.name, OBS_LAYOUT, OBS_LAYOUT_VERSION)
    residual_on, residual_params = _residual(args, prior)
    if prior is not None:  # a residual prior fine-tuned keeps its base
        start = Start("prior", prior=args.init_prior, prior_sha256=init_sha, controller=residual_on,
                      params=residual_params)
    elif args.init_controller is not None:
        start = Start("clone", controller=args.init_controller, params=teacher_params, clone_steps=args.clone_steps)
    elif residual_on is not None:
        start = Start("residual", controller=residual_on, params=residual_params)
    else:
        start = Start()
    ppo = _ppo_overrides(args)
    teacher = plan.teacher
    run = RunConfig(task=args.task, ppo=ppo, species=species.name, envs=args.envs, fish=fish, seed=args.seed,
                    direction=args.direction, start=start, train_task=plan.train_task, teacher=teacher,
                    teacher_params=teacher_params if teacher else {},
                    action_std=args.action_std, bio_weight=args.bio_weight,
                    episode_seconds=args.episode_seconds, method=args.method, references=tuple(plan.references),
                    reference_sha256=tuple(_sha(r) for r in plan.references),
                    scene=args.scene, mvae=args.mvae, disc=plan.disc, style_weight=args.style_weight,
                    style_input=args.style_input, obstacles=args.obstacles)
    command = "cbil " + " ".join(shlex.quote(a) for a in getattr(args, "argv", ["train"]))
    trainer = Trainer(run, Path(args.out), species, plan.cage, checkpoint_seconds=args.checkpoint_seconds,
                      command=command)
    trainer.start(resume=args.resume)
    row = trainer.train(args.steps, progress=not args.quiet, on_log=on_log)
    result = trainer.evaluate(args.eval_seconds)
    out = trainer.export_prior(Path(args.out) / "prior.npz", result, args.eval_seconds)
    from ..learn.curves import plot_training_log

    keys = ("reward",) if args.task == "none" else ("task_return", "reward")
    if args.method != "task":
        keys += ("style_reward", "disc_acc_policy")
    curve = plot_training_log(Path(args.out) / "log.csv", Path(args.out) / "training_curve.png", keys=keys,
                              target=None if args.task == "none" else 0.9,
                              title=f"{args.method}, {args.task}, {species.name}")
    exported = None
    if args.export is not None:
        exported = trainer.export_prior(args.export, result, args.eval_seconds)
    return {"trainer": trainer, "row": row, "evaluation": result, "prior": out, "curve": curve, "export": exported}


def run(args) -> int:
    done = train(args, check_arguments(args))
    trainer, row, result = done["trainer"], done["row"], done["evaluation"]
    final = "no final evaluation" if result["task_return"] is None else f"task return {result['task_return']:.3f}"
    print(f"trained {args.task} for {trainer.ppo.global_step:,} agent-steps in {trainer.elapsed / 60:.1f} min; "
          f"{final} (training log {row.get('task_return', float('nan')):.3f})")
    for key in ("prior", "curve", "export"):
        if done[key] is not None:
            print(f"wrote {Path(done[key]).resolve()}")
    return 0


def _sha(path: str) -> str:
    from ..video.track_reference import file_sha256

    return file_sha256(path)


def _imitation_arguments(args):
    """Check --method / --reference / --scene / --mvae / --disc-params before any work; returns the
    scene (or None), the reference paths and the discriminator overrides."""
    imitation_flags = [f for f, v in (("--reference", args.reference), ("--mvae", args.mvae),
                                      ("--disc-params", args.disc_params),
                                      ("--style-input", args.style_input != "latents")) if v]
    if args.method == "task":
        if imitation_flags:
            raise UserError(f"{imitation_flags[0]} applies to --method cbil|amp; add --method cbil or drop it")
        if args.scene is None:
            return None, [], {}
    elif not args.reference:
        raise UserError(f"--method {args.method} imitates reference videos: pass --reference VIDEO_OR_TRACKS")
    elif args.scene is None:
        raise UserError(f"--method {args.method} needs --scene (the recording's framing), e.g. --scene zebrafish_tank")
    from ..video.scene import load_scene

    scene = load_scene(args.scene)
    for ref in args.reference:
        path = Path(ref)
        if not path.exists():
            raise UserError(f"--reference {ref} does not exist; check the path")
        if not path.is_file():
            raise UserError(f"--reference {ref} is not a file; give a video or a track file")
    if args.mvae is not None and not Path(args.mvae).is_file():
        raise UserError(f"--mvae {args.mvae} does not exist; pass a model written by `cbil train-mvae`")
    disc = {}
    if args.disc_params is not None:
        import json

        try:
            disc = json.loads(args.disc_params)
        except json.JSONDecodeError as exc:
            raise UserError(f"--disc-params is not valid JSON ({exc.msg}); give an object such as '{{\"w_gp\": 5}}'") from None
        if not isinstance(disc, dict):
            raise UserError("--disc-params must be a JSON object such as '{\"w_gp\": 5}'")
        import dataclasses

        from ..learn.discriminator import DiscriminatorConfig

        known = {f.name for f in dataclasses.fields(DiscriminatorConfig)}
        unknown = sorted(set(disc) - known)
        if unknown:
            raise UserError(f"--disc-params: unknown {unknown}; known: {', '.join(sorted(known))}")
        try:
            DiscriminatorConfig(**disc)
        except (TypeError, ValueError) as exc:
            raise UserError(f"--disc-params: {exc}") from None
    return scene, list(args.reference), disc


def _json_params(flag: str, text: str, controller: str) -> dict:
    """A JSON object of rule-controller parameter overrides; a UserError names what is wrong."""
    import json

    try:
        params = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UserError(f"{flag} is not valid JSON ({exc.msg}); give an object such as "
                        "'{\"cohesion\": 2.0}'") from None
    if not isinstance(params, dict):
        raise UserError(f"{flag} must be a JSON object such as '{{\"cohesion\": 2.0}}'")
    from ..controllers.registry import rule_params

    rule_params(controller, params)  # names an unknown field
    return params


def _residual(args, start) -> tuple[str | None, dict]:
    """The base controller of a residual run and its parameters: --residual-on, or the residual
    --init-prior's own (a fine-tuned residual prior keeps its base)."""
    if args.residual_params is not None and args.residual_on is None:
        raise UserError("--residual-params needs --residual-on rules|boids")
    if args.residual_on is not None and args.init_controller is not None:
        raise UserError("--residual-on starts from its base controller and --init-controller from a clone; "
                        "pass one of them")
    mine = None
    if args.residual_on is not None:
        params = {} if args.residual_params is None else _json_params("--residual-params", args.residual_params,
                                                                      args.residual_on)
        mine = {"controller": args.residual_on, "params": params}
    if start is not None:
        theirs = start.residual_on
        if mine is not None and theirs != mine:
            raise UserError(f"--init-prior {args.init_prior} is "
                            + (f"residual on {theirs}" if theirs else "not residual")
                            + f", not on {mine}; drop --residual-on to fine-tune it as it is")
        mine = theirs
    return (None, {}) if mine is None else (mine["controller"], dict(mine["params"]))


def _teacher(args) -> str | None:
    """The rule controller --teacher-coef imitates (None without --teacher-coef)."""
    if args.teacher is not None and args.init_controller not in (None, args.teacher):
        raise UserError(f"--teacher {args.teacher} differs from --init-controller {args.init_controller}; "
                        "the cloned controller is the teacher, so drop --teacher")
    teacher = args.teacher or args.init_controller
    if args.teacher_coef is None:
        if args.teacher is not None or args.teacher_loss is not None:
            raise UserError("--teacher and --teacher-loss apply to --teacher-coef; pass --teacher-coef too")
        return None
    if teacher is None:
        raise UserError("--teacher-coef needs a teacher: --init-controller rules|boids or --teacher rules|boids")
    return teacher


def _starting_point(args, species: str, layout: str, layout_version: int):
    """Check --init-prior / --init-controller / --teacher-params before any work; returns the
    starting prior (or None), its weights' sha256 and the teacher's parameter overrides."""
    if args.init_prior is not None and args.init_controller is not None:
        raise UserError("--init-prior and --init-controller both set a starting policy; pass one of them")
    teacher_params = {}
    if args.teacher_params is not None:
        if args.init_controller is None and args.teacher is None:
            raise UserError("--teacher-params needs --init-controller rules|boids (or --teacher)")
        teacher_params = _json_params("--teacher-params", args.teacher_params, args.init_controller or args.teacher)
    if args.init_prior is None:
        return None, None, teacher_params
    from ..learn.prior import load_prior

    start = load_prior(args.init_prior)
    start.check_compatible(layout, layout_version, species)
    if start.metadata["task"] != args.task:
        raise UserError(f"--init-prior {args.init_prior} was trained for {start.metadata['task']!r}, "
                        f"not {args.task!r}; pass a {args.task} prior or start from scratch")
    return start, start.metadata["npz_sha256"], teacher_params


def _ppo_overrides(args) -> dict:
    """TRAIN_PPO with --learning-rate and --anneal-lr applied (annealing is fixed to --steps)."""
    from ..learn.ppo import PPOConfig
    from ..learn.trainer import TRAIN_PPO

    ppo = dict(TRAIN_PPO)
    if args.learning_rate is not None:
        ppo["learning_rate"] = args.learning_rate
    if args.teacher_coef is not None:
        ppo["teacher_coef"] = args.teacher_coef
    if args.teacher_loss is not None:
        ppo["teacher_loss"] = args.teacher_loss
    if args.anneal_lr:
        per_update = PPOConfig(**ppo).num_steps * args.envs * args.fish
        ppo.update(anneal_lr=True, total_updates=-(-args.steps // per_update))
    return ppo
