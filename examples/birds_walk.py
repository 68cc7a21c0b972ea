"""Jackdaws walking on the ground (the paper's ground scenario for birds): the same species in walk mode,
a 2D flock at walking speed, feet on the ground, heads bobbing, written to USD.

    python examples/birds_walk.py --out walk.usda [--birds 24] [--seconds 6] [--fps 30] [--seed 0]
                                  [--species jackdaw|starling|PATH.toml] [--controller rules|boids]

The walkers gather as a loose group (the aggregation rules; there is no walking prior); every bird gets
its own size, colour and stride phase from the seed.
"""

import sys
from pathlib import Path

from cbil_taichi.cli_support import ArgumentParser, positive_int, run_cli
from cbil_taichi.commands import simulate
from cbil_taichi.shot import ShotSettings, run_shot


def main(argv=None) -> int:
    parser = ArgumentParser(prog="birds_walk.py", description=__doc__.splitlines()[0])
    simulate.add_arguments(parser, task="aggregation", species="jackdaw", fish=24)
    parser.add_argument("--birds", type=positive_int, dest="fish", metavar="N", help="number of birds (default 24; --fish too)")
    parser.set_defaults(controller="rules", seconds=6.0)
    args = parser.parse_args(argv)
    if args.controller == "learned":
        parser.error("--controller learned: there is no walking prior; use rules or boids")
    run_shot(ShotSettings(
        out=Path(args.out), fish=args.fish, seconds=args.seconds, fps=args.fps, seed=args.seed, task="aggregation",
        species=args.species, controller=args.controller, start="training" if args.start == "shot" else args.start,
        mode="walk", preview=None if args.preview is None else Path(args.preview)))
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
