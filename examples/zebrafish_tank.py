"""Eight zebrafish free swimming in their lab tank, driven by the prior learned from a real video.

    python examples/zebrafish_tank.py --out shot.usda [--fish 8] [--seconds 10] [--seed 0]
                                      [--controller learned|rules|boids]

The shipped prior (cbil_taichi/priors/zebrafish_none.npz) was trained with CBIL on idtracker.ai's
test_B recording of 8 adult zebrafish (the `zebrafish_tank` scene: the tank and camera of that
recording); its .json holds the training command and the video time blocks it saw.
"""

import sys

from cbil_taichi.cli_support import ArgumentParser, run_cli
from cbil_taichi.commands import simulate


def main(argv=None) -> int:
    parser = ArgumentParser(prog="zebrafish_tank.py", description=__doc__.splitlines()[0])
    simulate.add_arguments(parser, task="none", species="zebrafish", fish=8, scene="zebrafish_tank")
    return simulate.run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(run_cli(main))
