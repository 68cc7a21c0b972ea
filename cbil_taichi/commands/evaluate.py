"""`cbil evaluate`: normalised task return, collisions per fish-minute and speed of a controller."""

import json

from ..cli_support import non_negative_int, positive_int
from ..config import TASKS, TaskConfig, load_species
from ..errors import UserError

HELP = "evaluate a motion prior or a rule controller on its task"


def add_arguments(parser) -> None:
    parser.add_argument("--prior", default=None, help="motion prior .npz (its .json beside it)")
    parser.add_argument("--controller", default=None, choices=("rules", "boids"),
                        help="evaluate a rule controller instead of a prior (needs --task)")
    parser.add_argument("--task", default=None, help=f"task ({', '.join(TASKS)}); default: the prior's")
    parser.add_argument("--species", default=None, help="species; default: the prior's, else tuna")
    parser.add_argument("--direction", default="clockwise", choices=("clockwise", "counterclockwise"),
                        help="circling direction to evaluate")
    parser.add_argument("--episodes", type=positive_int, default=10)
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--fish", type=positive_int, default=50)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args) -> int:
    if (args.prior is None) == (args.controller is None):
        raise UserError("pass exactly one of --prior PATH or --controller rules|boids")
    if args.seconds <= 0:
        raise UserError(f"--seconds {args.seconds} must be positive")
    prior = None
    if args.prior is not None:
        from ..learn.prior import load_prior

        prior = load_prior(args.prior)
    task_name = args.task or (prior.metadata["task"] if prior else None)
    if task_name is None:
        raise UserError("--controller needs --task")
    if task_name not in TASKS:
        raise UserError(f"--task {task_name}: unknown task; choose one of {', '.join(TASKS)}")
    species = load_species(args.species or (prior.metadata["species"] if prior else "tuna"))
    task = TaskConfig(name=task_name, direction=args.direction)
    from ..runtime import init_taichi

    init_taichi()
    from ..env.evaluation import controller_policy, evaluate, prior_policy
    from ..sim.observe import OBS_LAYOUT, OBS_LAYOUT_VERSIONS

    if prior is not None:
        prior.check_compatible(OBS_LAYOUT, OBS_LAYOUT_VERSIONS, species.name)
        if prior.metadata["task"] != task_name:
            raise UserError(f"prior {args.prior} was trained for {prior.metadata['task']}, not {task_name}")
        policy = prior_policy(prior)
    else:
        policy = controller_policy(args.controller)
    from ..config import default_cage

    from ..config import SimConfig
    from ..progress import progress_bar

    bar = progress_bar(int(round(args.seconds / SimConfig().dt)), enabled=not args.quiet, unit="step",
                       desc="evaluate")
    result = evaluate(policy, task, species, episodes=args.episodes, seed=args.seed, fish=args.fish,
                      seconds=args.seconds, cage=default_cage(species), bar=bar)  # a bird's sky, a fish's cage
    bar.close()
    result["controller"] = args.prior or args.controller
    if args.json:
        print(json.dumps(result))
    else:
        print(f"{result['controller']} on {task_name} ({species.name}, {args.episodes} episodes of "
              f"{args.fish} fish x {args.seconds:g} s): task return {result['task_return']:.3f} "
              f"+- {result['task_return_std']:.3f}, collisions/fish-min {result['collisions_per_fish_minute']:.3f}, "
              f"mean speed {result['mean_speed']:.2f} m/s")
    return 0
