"""`cbil simulate`: a school shot written to USD (examples/*.py are this command with fixed tasks)."""

import argparse
from pathlib import Path

from ..cli_support import non_negative_int, positive_float, positive_int
from ..config import TASKS
from ..controllers.registry import SHOT_CONTROLLERS
from ..errors import UserError
from ..shot import INSTANCING_THRESHOLD, STARTS, ShotSettings, run_shot
from .cage_options import add_cage_arguments, cage_from_args

HELP = "simulate a school and write it to USD"


def add_arguments(parser, task: str | None = None, species: str = "tuna", fish: int = 100,
                  scene: str | None = None) -> None:
    """The shot options; ``task`` fixes the behaviour (the examples), None adds --task; ``scene``
    fixes a reference scene (species and tank; no --species then). The help speaks of the species' kind
    (fish and schools, or birds and flocks)."""
    from ..config import load_species

    bird = load_species(species).kind == "bird"
    animals, group = ("birds", "flock") if bird else ("fish", "school")
    parser.add_argument("--out", required=True, help="file to write: .usda (text USD), .usdc / .usd (binary USD), "
                        f".glb (glTF 2.0, one skinned {'bird' if bird else 'fish'} each) or .npz (the point cache: "
                        "per-frame positions, orientations, speeds; see exporters/points.py)")
    parser.add_argument("--fish", type=positive_int, default=fish, metavar="N", help=f"number of {animals} (default {fish})")
    parser.add_argument("--seconds", type=positive_float, default=10.0, help="shot length (default 10)")
    parser.add_argument("--fps", type=positive_float, default=30.0, help="frames per second (default 30)")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="random seed (default 0)")
    if task is None:
        parser.add_argument("shot_file", nargs="?", default=None,
                            help="a shot file (.toml: groups' behaviour schedule, volume, predators; docs/shots.md); "
                                 "with one, only --out, --preview, --instancing and the progress flags apply")
        parser.add_argument("--task", default="circling", choices=TASKS, help="behaviour (default circling)")
    parser.set_defaults(task=task or "circling")
    if task in (None, "circling"):
        parser.add_argument("--ccw", action="store_true", help="circle counterclockwise seen from above")
        parser.add_argument("--speed", type=positive_float, default=1.1,
                            help="circling speed v*, m/s (default 1.1; the paper's range is 0.8 to 1.5)")
    parser.set_defaults(scene=scene)
    if scene is None:
        parser.add_argument("--species", default=species, help=f"built-in species name or a species .toml "
                                                                f"(default {species})")
    else:
        parser.set_defaults(species=species)
    parser.add_argument("--controller", choices=SHOT_CONTROLLERS, default="learned",
                        help="'learned': the shipped motion prior (default); 'rules': the rule controller; "
                             "'boids': plain flocking")
    parser.add_argument("--start", choices=STARTS, default="shot",
                        help=f"'shot': the shot's own start (a circling {group} already going round; default); "
                             "'training': random positions, headings within 45 degrees of one direction, as in "
                             "training")
    parser.add_argument("--prior", default=None, help="motion prior .npz to run instead of the shipped one")
    parser.add_argument("--decision-period", type=positive_int, default=1, metavar="K",
                        help=f"learned controller: decide for 1/K of the {animals} each step, in turn, the others "
                             "keeping their last action (default 1; 8 makes a 10,000-agent step about 2.5x faster)")
    parser.add_argument("--instancing", action=argparse.BooleanOptionalAction, default=None,
                        help=f"write USD as one PointInstancer over baked poses, with velocities: fast to "
                             f"write and open for big {group}s (10,000 {animals} x 300 frames export in 5 to 15 s "
                             f"here), where the default is a skinned SkelRoot per animal; on by default above "
                             f"{INSTANCING_THRESHOLD:,} {animals} (--no-instancing keeps them skinned); USD only")
    if scene is None:
        add_cage_arguments(parser)
    parser.add_argument("--preview", default=None,
                        help="also write a top and side view with trails: .png (last frame) or .mp4 (the shot)")
    from ..progress import add_progress_arguments

    add_progress_arguments(parser)


WITH_SHOT_FILE = ("--out", "--preview", "--instancing", "--no-instancing", "--progress", "--progress-json", "--quiet")
"""The flags that apply beside a shot file (the file sets everything else)."""


def run(args) -> int:
    from ..progress import mode_from_args, set_mode

    set_mode(mode_from_args(args))
    if getattr(args, "shot_file", None) is not None:
        given = [a.split("=")[0] for a in getattr(args, "argv", []) if a.startswith("--")]
        extra = [a for a in given if a not in WITH_SHOT_FILE]
        if extra:
            raise UserError(f"{extra[0]} does not apply with a shot file: set it in {args.shot_file} "
                            "(docs/shots.md), or drop the shot file")
        from ..shotfile import load_shot_file

        run_shot(load_shot_file(args.shot_file, Path(args.out), None if args.preview is None else Path(args.preview),
                                args.instancing))
        return 0
    cage = None
    if hasattr(args, "cage"):  # the scene examples film their scene's tank and take no cage options
        from ..config import default_cage, load_species

        cage = cage_from_args(args, default_cage(load_species(args.species)))
    run_shot(ShotSettings(
        out=Path(args.out), fish=args.fish, seconds=args.seconds, fps=args.fps, seed=args.seed,
        task=args.task, direction="counterclockwise" if getattr(args, "ccw", False) else "clockwise",
        target_speed=getattr(args, "speed", 1.1), species=args.species, controller=args.controller,
        prior=None if args.prior is None else Path(args.prior), start=args.start, scene=args.scene,
        decision_period=args.decision_period, instancing=args.instancing,
        preview=None if args.preview is None else Path(args.preview), **({} if cage is None else {"cage": cage})))
    return 0
