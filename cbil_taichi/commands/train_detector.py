"""`cbil train-detector`: train the fish detector on a `cbil synth` dataset (docs/detector.md)."""

from __future__ import annotations

import shlex
from pathlib import Path

from ..cli_support import positive_float, positive_int

HELP = "train the fish detector (CenterNet-style, K frames as channels) on a `cbil synth` dataset"


def add_arguments(parser) -> None:
    parser.add_argument("--data", required=True, metavar="DS", help="dataset folder written by `cbil synth`")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="run folder: run.json, log.csv, checkpoint.*, and detector.npz/.json at the end")
    parser.add_argument("--epochs", type=positive_int, default=30, help="epochs to train (default 30)")
    parser.add_argument("--resume", action="store_true", help="continue the run in DIR after its last checkpoint")
    parser.add_argument("--batch", type=positive_int, default=8, help="crops per step (default 8)")
    parser.add_argument("--crop", type=positive_int, default=256,
                        help="training crop side in network-input px, a multiple of 32 (default 256)")
    parser.add_argument("--steps-per-epoch", type=positive_int, default=None,
                        help="steps an epoch (default: one pass over the training clips)")
    parser.add_argument("--lr", type=positive_float, default=2e-3, help="peak AdamW learning rate (default 2e-3)")
    parser.add_argument("--width", type=positive_int, default=16,
                        help="network width: channels of the first layer (default 16: 0.4 M parameters)")
    parser.add_argument("--input-body-length", type=positive_float, default=24.0, metavar="PX",
                        help="a fish's length in the network's input: frames are resized to it (default 24)")
    parser.add_argument("--symmetry", choices=("d4", "flip", "none"), default="d4",
                        help="random symmetries of the training crops: d4 (mirror and quarter turns, top views; "
                             "default), flip (mirror only, side views), none")
    parser.add_argument("--camera-motion", type=float, default=0.0, metavar="BL",
                        help="train for a moving camera: clips pan by up to this many body lengths a frame "
                             "(default 0: a fixed camera)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--threads", type=positive_int, default=None, help="torch CPU threads (default: torch's)")


def command_line(args) -> str:
    """The command as it could be retyped."""
    words = ["cbil", "train-detector", "--data", args.data, "--out", args.out]
    for flag in ("epochs", "batch", "crop", "steps_per_epoch", "lr", "width", "input_body_length", "symmetry",
                 "camera_motion", "seed", "threads"):
        value = getattr(args, flag)
        if value is not None:
            words += ["--" + flag.replace("_", "-"), str(value)]
    return shlex.join(words + (["--resume"] if args.resume else []))


def run(args) -> int:
    from ..errors import UserError
    from ..detect.train import TrainSettings, train

    if args.seed < 0:
        raise UserError(f"--seed {args.seed}: use a seed >= 0")
    settings = TrainSettings(data=Path(args.data), out=Path(args.out), epochs=args.epochs, batch=args.batch,
                             lr=args.lr, crop=args.crop, width=args.width, input_body_length_px=args.input_body_length,
                             symmetry=args.symmetry, camera_motion_bl=args.camera_motion,
                             steps_per_epoch=args.steps_per_epoch, seed=args.seed, resume=args.resume, threads=args.threads, command=command_line(args),
                             progress=not args.quiet)
    train(settings)
    return 0
