"""`cbil train-mvae`: train the Masked Video AutoEncoder on binary clip files (CBIL section 3.1)."""

import shlex
from pathlib import Path

HELP = "train the MVAE (masked video autoencoder) on binary clip files"


def add_arguments(parser) -> None:
    parser.add_argument("--data", action="append", required=True, metavar="CLIPS.npz",
                        help="clip file from `cbil clips` / `cbil segment`; repeat for several (reference + rendered)")
    parser.add_argument("--out", required=True, metavar="PREFIX",
                        help="output prefix: writes PREFIX.npz + PREFIX.json (model), PREFIX.ckpt.* "
                             "(checkpoint) and PREFIX.log.csv")
    parser.add_argument("--epochs", type=int, default=None,
                        help="epochs to train (default 30, or unlimited within --minutes)")
    parser.add_argument("--minutes", type=float, default=None, help="wall-clock budget of this run in minutes")
    parser.add_argument("--batch", type=int, default=64, help="clips per step (default 64)")
    parser.add_argument("--lr", type=float, default=1e-3, help="peak AdamW learning rate (default 1e-3; cosine decay)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--resume", action="store_true", help="continue the run in PREFIX.ckpt.* (same config and data)")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)")
    parser.add_argument("--checkpoint-minutes", type=float, default=2.0,
                        help="checkpoint interval within an epoch (default 2; also at every epoch end)")
    parser.add_argument("--config-json", default=None, metavar="JSON|FILE",
                        help="MVAEConfig overrides as a JSON object or a .json file, e.g. "
                             "'{\"embed_dim\": 32, \"depth\": 1}' (tests use a tiny model this way)")
    parser.add_argument("--precision", default="auto", choices=("auto", "float32", "bfloat16"),
                        help="auto (default): bfloat16 autocast where the CPU has native bfloat16 "
                             "(AMX / AVX512-BF16; faster there), else float32")
    parser.add_argument("--real-weight", type=int, default=1,
                        help="times each real (not rendered) training clip is seen per epoch (default 1)")
    parser.add_argument("--augment", action="store_true",
                        help="train on random symmetries of the clips (mirror; real top-down clips also turned "
                             "by 90-degree steps): more real data, less overfitting on longer runs")


def parse_config(text):
    from ..errors import UserError
    from ..mvae.model import MVAEConfig

    if text is None:
        return MVAEConfig()
    if not text.lstrip().startswith("{"):
        path = Path(text)
        if not path.is_file():
            raise UserError(f"--config-json {text}: neither a JSON object nor an existing .json file")
        text = path.read_text()
    return MVAEConfig.from_json(text)


def command_line(args) -> str:
    """The command as it could be retyped (from the parsed arguments, not sys.argv)."""
    words = ["cbil", "train-mvae"]
    for p in args.data:
        words += ["--data", p]
    words += ["--out", args.out]
    for flag, value in (("--epochs", args.epochs), ("--minutes", args.minutes), ("--batch", args.batch),
                        ("--lr", args.lr), ("--seed", args.seed), ("--threads", args.threads),
                        ("--checkpoint-minutes", args.checkpoint_minutes), ("--config-json", args.config_json),
                        ("--precision", args.precision), ("--real-weight", args.real_weight)):
        if value is not None:
            words += [flag, str(value)]
    if args.augment:
        words.append("--augment")
    if args.resume:
        words.append("--resume")
    return shlex.join(words)


def run(args) -> int:
    from ..errors import UserError
    from ..mvae.train import TrainSettings, train

    if args.threads is not None and args.threads < 1:
        raise UserError(f"--threads {args.threads}: use at least 1")
    if not (args.checkpoint_minutes > 0):
        raise UserError(f"--checkpoint-minutes {args.checkpoint_minutes}: give a positive interval")
    settings = TrainSettings(data=tuple(Path(p) for p in args.data), out=Path(args.out),
                             config=parse_config(args.config_json), epochs=args.epochs, minutes=args.minutes,
                             batch=args.batch, lr=args.lr, seed=args.seed, resume=args.resume,
                             checkpoint_seconds=60.0 * args.checkpoint_minutes, threads=args.threads,
                             precision=args.precision, real_weight=args.real_weight,
                             augment=args.augment, command=command_line(args),
                             progress=not args.quiet)
    train(settings)
    return 0
