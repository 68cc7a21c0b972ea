"""A flock of jackdaws flying aligned over open ground (the paper's 3D alignment scenario for birds),
driven by the bird prior trained on the jackdaw tracks, written to USD: one skinned bird per SkelRoot
with flapping wings, glides and banked turns.

    python examples/birds_flock.py --out flock.usda [--birds 60] [--seconds 5] [--fps 30] [--seed 0]
                                   [--species jackdaw|starling|PATH.toml] [--controller learned|rules|boids]

Every bird gets its own size, colour and wing-beat phase from the seed. The flock starts as one group
at the species' preferred height (25 m for jackdaws) in its own volume (400 m x 400 m of sky).
"""

import sys
from pathlib import Path

from cbil_taichi.cli_support import ArgumentParser, positive_int, run_cli
from cbil_taichi.commands import simulate
from cbil_taichi.shot import ShotSettings, run_shot


def main(argv=None) -> int:
    parser = ArgumentParser(prog="birds_flock.py", description=__doc__.splitlines()[0])
    simulate.add_arguments(parser, task="alignment", species="jackdaw", fish=60)
    parser.add_argument("--birds", type=positive_int, dest="fish", metavar="N", help="number of birds (default 60; --fish too)")
    args = parser.parse_args(argv)
    run_shot(ShotSettings(
        out=Path(args.out), fish=args.fish, seconds=args.seconds, fps=args.fps, seed=args.seed, task="alignment",
        species=args.species, controller=args.controller, prior=None if args.prior is None else Path(args.prior),
        start="training" if args.start == "shot" else args.start, mode="fly",
        preview=None if args.preview is None else Path(args.preview)))
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
