"""A school of tuna circling in a 12 m sea cage, driven by the learned circling prior, written to USD.

    python examples/tuna_circle.py --out tuna.usda [--fish 100] [--seconds 10] [--fps 30]
                                   [--seed 0] [--ccw] [--species tuna|PATH.toml] [--controller rules]
                                   [--start training]
"""

import sys

from cbil_taichi.cli_support import ArgumentParser, run_cli
from cbil_taichi.commands import simulate


def main(argv=None) -> int:
    parser = ArgumentParser(prog="tuna_circle.py", description=__doc__.splitlines()[0])
    simulate.add_arguments(parser, task="circling", species="tuna")
    return simulate.run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(run_cli(main))
