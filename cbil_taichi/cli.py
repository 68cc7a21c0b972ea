"""The `cbil` console command: one subcommand per module in cbil_taichi/commands/."""

import importlib
import sys

from .cli_support import ArgumentParser, run_cli
from .progress import add_progress_arguments, mode_from_args, set_mode

# subcommand name -> module under cbil_taichi.commands, or a full module path (`cbil sweep` sits above the
# commands it runs); each imported only when used: start-up stays fast
SUBCOMMANDS = {
    "simulate": "simulate",
    "segment": "segment",
    "clips": "clips",
    "train-mvae": "train_mvae",
    "latents": "latents",
    "train": "train",
    "evaluate": "evaluate",
    "report": "report",
    "compare": "compare",
    "info": "info",
    "blender-addon": "blender_addon",
    "train-detector": "train_detector",
    "detect": "detect",
    "evaluate-detector": "evaluate_detector",
    "synth": "synth",
    "sweep": "cbil_taichi.sweep.command",
}


def _main(argv=None) -> int:
    parser = ArgumentParser(prog="cbil", description="cbil-taichi: fish schools and bird flocks for animation")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    modules = {}
    for name, module_name in SUBCOMMANDS.items():
        module = importlib.import_module(module_name if "." in module_name else f"cbil_taichi.commands.{module_name}")
        modules[name] = module
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        p.error = lambda message, _p=p: _p.exit(2, f"{_p.prog}: error: {message}; see --help\n")
        module.add_arguments(p)
        if "--quiet" not in p._option_string_actions:  # the shot commands add the flags themselves
            add_progress_arguments(p)
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser.parse_args(argv)
    args.argv = argv  # the command line as typed, recorded by commands that write metadata
    set_mode(mode_from_args(args))
    return modules[args.command].run(args)


def main(argv=None) -> int:
    """Entry point of the `cbil` console script."""
    return run_cli(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
