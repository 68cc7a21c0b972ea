"""`cbil synth`: an annotated dataset of rendered clips of schools with abnormal fish (docs/synth.md)."""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

from ..cli_support import non_negative_int, number_type, positive_float, positive_int

HELP = "render an annotated dataset of fish-school clips with abnormal fish (COCO + YOLO labels)"

_share = number_type(float, 0.0, 1.0, high_open=True, what="a share >= 0 and < 1, such as 0.1")
_whole = number_type(int, -10**9, 10**9, what="a whole number of pixels")


def add_arguments(parser) -> None:
    from ..synth.spec import DEFAULT_ABNORMAL, DEFAULT_SCENE

    parser.add_argument("--out", required=True, help="dataset folder to write (new, or empty; see --overwrite)")
    parser.add_argument("--images", type=non_negative_int, required=True, metavar="N",
                        help="number of images: clips of --frames frames, each labelled on its last frame")
    parser.add_argument("--scene", default=None, help=f"reference scene to film (default {DEFAULT_SCENE}: "
                        "idtracker.ai's test_B tank, top view); excludes --species")
    parser.add_argument("--species", default=None, help="a species in its own cage, filmed from above, instead of a "
                        "scene (built-in name or .toml)")
    parser.add_argument("--task", default="none", help="the school's behaviour (default none: free swimming)")
    parser.add_argument("--controller", default=None, choices=("learned", "rules", "boids"),
                        help="what drives the school (default: the shipped prior of the scene or species and task "
                             "where there is one, else boids)")
    parser.add_argument("--fish", type=positive_int, default=None, help="fish per school (default: the scene's; 8)")
    parser.add_argument("--abnormal", default=DEFAULT_ABNORMAL,
                        help=f"fraction of the fish per abnormal behaviour, or 'none' (default {DEFAULT_ABNORMAL})")
    parser.add_argument("--isolation-bl", type=positive_float, default=6.0,
                        help="how far isolated fish are moved from their group's centre, body lengths (default 6)")
    parser.add_argument("--frames", type=positive_int, default=5, metavar="K", help="frames per clip (default 5)")
    parser.add_argument("--frame-interval", type=positive_float, default=0.2, metavar="S",
                        help="seconds between a clip's frames, a whole number of 1/30 s steps (default 0.2)")
    parser.add_argument("--size", type=_whole, nargs=2, default=None, metavar=("W", "H"),
                        help="image width and height in pixels (default: half the scene's frame, 580 x 469 for "
                             "zebrafish_tank; 512 x 512 without a scene)")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="random seed (default 0)")
    parser.add_argument("--val", type=_share, default=0.1, help="share of the clips in the validation split "
                        "(default 0.1)")
    parser.add_argument("--color", action="store_true", help="colour images (default greyscale)")
    parser.add_argument("--augment", action=argparse.BooleanOptionalAction, default=True,
                        help="camera effects: blur, noise, contrast, compression (default on)")
    parser.add_argument("--clips-per-school", type=positive_int, default=4,
                        help="clips cut from each simulated school, 1 s or more apart (default 4)")
    parser.add_argument("--overwrite", action="store_true", help="replace an --out folder that has files in it")


def spec_from_args(args):
    """The SynthSpec of parsed arguments (UserError on bad values; nothing written)."""
    from ..synth.spec import DEFAULT_SCENE, SynthSpec, parse_abnormal

    scene = args.scene if args.scene is not None or args.species is not None else DEFAULT_SCENE
    argv = getattr(args, "argv", None)
    command = "cbil synth " + shlex.join(argv[1:] if argv and argv[0] == "synth" else (argv or []))
    return SynthSpec(out=Path(args.out), images=args.images, scene=scene, species=args.species, task=args.task,
                     controller=args.controller, fish=args.fish, abnormal=parse_abnormal(args.abnormal),
                     frames=args.frames, frame_interval_s=args.frame_interval,
                     size=None if args.size is None else tuple(args.size), seed=args.seed, val=args.val,
                     color=args.color, augment=args.augment, clips_per_school=args.clips_per_school,
                     isolation_bl=args.isolation_bl, overwrite=args.overwrite, command=command)


def run(args) -> int:
    from ..synth.dataset import make_dataset

    make_dataset(spec_from_args(args))
    return 0
