"""Six zebrafish circling their ring corridor, driven by the prior learned from 2.6 hours of real tracks.

    python examples/zebrafish_ring.py --out shot.usda [--fish 6] [--seconds 10] [--seed 0]
                                      [--controller learned|rules|boids]

The shipped prior (cbil_taichi/priors/zebrafish_ring.npz) was trained with CBIL on five trials of the EPFL ring
set (6 adult zebrafish in an annular corridor 10 cm wide, idTracker tracks drawn with the scene renderer; the
`zebrafish_ring` scene); its .json holds the training command and the trials it saw. How close it swims to the
held-out trials, beside the rule controllers: docs/ring.md.
"""

import sys

from cbil_taichi.cli_support import ArgumentParser, run_cli
from cbil_taichi.commands import simulate


def main(argv=None) -> int:
    parser = ArgumentParser(prog="zebrafish_ring.py", description=__doc__.splitlines()[0])
    simulate.add_arguments(parser, task="none", species="zebrafish", fish=6, scene="zebrafish_ring")
    return simulate.run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(run_cli(main))
