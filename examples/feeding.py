"""Tuna feeding on pellets dropped on the surface and sinking; the pellets are exported to USD as Points.

    python examples/feeding.py --out feeding.usda [--fish 60] [--seconds 10] [--seed 0] [--controller rules]

The feeding prior steers the school (it eats more pellets per minute than the feeding rules: docs/shots.md);
12 pellets are dropped every 2 s at a point drawn from the seed, sink at 0.1 m/s and are eaten when a fish's
mouth reaches them. Every pellet is a point on every frame, zero width before its drop and once eaten.
A shot file sets its own drops: examples/shots/feeding_frenzy.toml.
"""

import sys

from cbil_taichi.cli_support import ArgumentParser, run_cli
from cbil_taichi.commands import simulate


def main(argv=None) -> int:
    parser = ArgumentParser(prog="feeding.py", description=__doc__.splitlines()[0])
    simulate.add_arguments(parser, task="feeding", species="tuna", fish=60)
    return simulate.run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(run_cli(main))
