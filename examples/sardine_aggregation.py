"""A school of 500 sardines aggregating (the paper's aggregation task and gallery), driven by the learned prior.

    python examples/sardine_aggregation.py --out sardines.usdc [--fish 500] [--seconds 10] [--seed 0]
                                           [--controller learned|rules|boids]

Every sardine gets its own size, colour and tail-beat phase from the seed.
"""

import sys

from cbil_taichi.cli_support import ArgumentParser, run_cli
from cbil_taichi.commands import simulate


def main(argv=None) -> int:
    parser = ArgumentParser(prog="sardine_aggregation.py", description=__doc__.splitlines()[0])
    simulate.add_arguments(parser, task="aggregation", species="sardine", fish=500)
    return simulate.run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(run_cli(main))
