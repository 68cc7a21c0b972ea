"""A sweep file: a base `cbil train` configuration, the axes to vary, a trial's resources and the evaluations
of each finished prior; read, validated and expanded into a fixed list of trials here (no Ray).

    [sweep]                  name, max_concurrent, retries, group_by, best = {metric, mode}, import_runs
    [resources]              cpus (Ray's resource a trial holds), threads (Taichi and torch threads)
    [train]                  every `cbil train` option by its flag name: task = "none", envs = 4, ...
    [grid] or [[grid]]       axes: option = [values]; every combination, in the file's order (several
                             [[grid]] tables: the union of their combinations, e.g. methods with other options)
    [random]                 count, seed, and option = {uniform | loguniform | randint | choice = [...]}
    [scheduler]              kind = "asha", metric, mode, grace_updates, reduction_factor (optional)
    [[evaluate]]             command = "evaluate" | "compare" and that command's options

Relative paths (references, scenes, priors, MVAEs, import_runs) are relative to the sweep file, after
``$VAR`` environment variables (``$CBIL_DATA``, the data folder) are expanded (a path that starts from one
is where it points, relative to the working folder as in a shell). The
expansion is deterministic: grid points in order, each with ``count`` random draws from ``seed``; trial ``i``
is ``t{i:03d}``. docs/sweep.md documents every field.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
from pathlib import Path

import numpy as np

from ..errors import UserError

SECTIONS = ("sweep", "resources", "train", "grid", "random", "scheduler", "evaluate")
SWEEP_FIELDS = ("name", "max_concurrent", "retries", "group_by", "best", "import_runs")
PATH_OPTIONS = ("reference", "scene", "mvae", "init-prior", "species", "import_runs")
"""Options whose values are files: resolved against the sweep file's folder (a scene or species only when
it looks like a path, not a built-in name)."""
NAMED_OPTIONS = ("scene", "species")
SET_BY_SWEEP = {
    "out": "the sweep gives each trial its own folder under --out",
    "resume": "pass --resume to `cbil sweep`",
    "threads": "set [resources] threads",
    "export": "the sweep copies each group's best prior to --out/best",
    "progress": "the sweep shows one progress display", "progress-json": "the sweep shows one progress display",
    "quiet": "the sweep shows one progress display",
}
JSON_OPTIONS = ("disc-params", "teacher-params", "residual-params")
DISTRIBUTIONS = ("uniform", "loguniform", "randint", "choice")
EVALUATIONS = ("evaluate", "compare")
EVALUATION_SET_BY_SWEEP = ("prior", "json", "controller", "quiet", "progress", "progress-json")


@dataclasses.dataclass(frozen=True)
class Trial:
    """One training of a sweep: its id, every `cbil train` option, and the values its axes took."""

    id: str
    options: dict
    settings: dict


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """A command run on each finished prior: `cbil evaluate` or `cbil compare`, with its options."""

    command: str
    options: dict


@dataclasses.dataclass(frozen=True)
class Scheduler:
    """Early stopping by Ray Tune's ASHA on ``metric`` (a log.csv column), in PPO updates."""

    metric: str
    mode: str = "max"
    grace_updates: int = 4
    reduction_factor: int = 2


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """A validated sweep file (module docstring)."""

    path: Path
    name: str
    train: dict
    grids: tuple
    """Each [[grid]] table's axes (option -> values); the trials are the union of their products."""
    random: dict
    random_count: int
    random_seed: int
    cpus: float
    threads: int
    max_concurrent: int | None
    retries: int
    group_by: tuple
    best_metric: str
    best_mode: str
    scheduler: Scheduler | None
    evaluations: tuple
    import_runs: tuple

    @property
    def axes(self) -> tuple:
        return tuple(dict.fromkeys(k for g in self.grids for k in g)) + tuple(self.random)

    def expand(self) -> list[Trial]:
        """Every trial of the sweep, in order (module docstring); the same file always gives the same list."""
        points = [dict(zip(g, values)) for g in self.grids for values in itertools.product(*g.values())]
        rng = np.random.default_rng(self.random_seed)
        draws = [{k: _draw(rng, k, dist) for k, dist in self.random.items()} for _ in range(self.random_count)]
        trials = []
        for point in points:
            for draw in draws or [{}]:
                settings = {**point, **draw}
                i = len(trials)
                trials.append(Trial(f"t{i:03d}", {**self.train, **settings}, settings))
        return trials

    def group_of(self, trial_settings: dict) -> str:
        """The name of a trial's group: its values of ``group_by`` ("all" where the sweep groups nothing)."""
        if not self.group_by:
            return "all"
        return ",".join(f"{k}={format_value(trial_settings.get(k, self.train.get(k)))}" for k in self.group_by)


def format_value(value) -> str:
    """A setting as a short string (tables, group names)."""
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, (list, tuple)):
        return "+".join(Path(str(v)).name for v in value)
    if isinstance(value, dict):
        return json.dumps(value, sort_keys=True, separators=(",", ":"))
    return str(value)


def load_sweep(path: str | os.PathLike) -> SweepSpec:
    """Read and check a sweep file; a UserError names the field and the fix."""
    from ..config import read_toml

    path = Path(path)
    if not path.is_file():
        raise UserError(f"sweep file {path} does not exist; give a .toml such as examples/sweeps/tiny.toml")
    where = f"sweep file {path}"
    data = read_toml(path.read_bytes(), where)
    unknown = [k for k in data if k not in SECTIONS]
    if unknown:
        raise UserError(f"{where}: unknown section [{unknown[0]}]; sections are {', '.join(SECTIONS)}")
    for key in SECTIONS:
        if key not in ("evaluate", "grid") and not isinstance(data.get(key, {}), dict):
            raise UserError(f"{where}: [{key}] must be a table")
    base = path.parent
    sweep = data.get("sweep", {})
    _unknown_fields(sweep, SWEEP_FIELDS, f"{where} [sweep]")
    train = {k: _resolve(k, v, base, where) for k, v in data.get("train", {}).items()}
    grids = data.get("grid", {})
    grids = [grids] if isinstance(grids, dict) else grids
    if not isinstance(grids, list) or not all(isinstance(g, dict) for g in grids):
        raise UserError(f"{where}: write the axes as one [grid] table or several [[grid]] tables")
    grids = [_grid(g, where, base) for g in grids] or [{}]
    axes_of_grids = list(dict.fromkeys(k for g in grids for k in g))
    if "task" not in train and any("task" not in g for g in grids):
        raise UserError(f"{where}: [train] has no task; add task = \"circling\" (or another cbil train task)")
    random, count, seed = _random_axes(data.get("random", {}), where, base)
    for key in axes_of_grids + list(random):
        if key in train:
            raise UserError(f"{where}: {key} is set in [train] and varied as an axis; drop one of them")
    if set(axes_of_grids) & set(random):
        raise UserError(f"{where}: {sorted(set(axes_of_grids) & set(random))[0]} is both a [grid] and a [random] axis")
    _check_train_options(list(train) + axes_of_grids + list(random), where)
    cpus, threads = _resources(data.get("resources", {}), where)
    max_concurrent = sweep.get("max_concurrent")
    if max_concurrent is not None and (not isinstance(max_concurrent, int) or isinstance(max_concurrent, bool)
                                       or max_concurrent < 1):
        raise UserError(f"{where} [sweep] max_concurrent = {max_concurrent!r}: give a whole number of trials >= 1")
    retries = sweep.get("retries", 1)
    if not isinstance(retries, int) or isinstance(retries, bool) or retries < 0:
        raise UserError(f"{where} [sweep] retries = {retries!r}: give a whole number >= 0")
    axes = axes_of_grids + list(random)
    group_by = sweep.get("group_by", [a for a in axes if a != "seed"])
    if not isinstance(group_by, list) or any(g not in axes for g in group_by):
        raise UserError(f"{where} [sweep] group_by = {group_by!r}: give a list of the axes ({', '.join(axes)})")
    best = sweep.get("best", {})
    if not isinstance(best, dict) or set(best) - {"metric", "mode"}:
        raise UserError(f"{where} [sweep] best: give {{metric = \"task_return\", mode = \"max\"}}")
    best_mode = best.get("mode", "max")
    if best_mode not in ("max", "min"):
        raise UserError(f"{where} [sweep] best.mode = {best_mode!r}: give \"max\" or \"min\"")
    imports = sweep.get("import_runs", [])
    if not isinstance(imports, list) or not all(isinstance(p, str) for p in imports):
        raise UserError(f"{where} [sweep] import_runs: give a list of `cbil train` run folders")
    import_runs = tuple(_resolve("import_runs", p, base, where) for p in imports)
    for run in import_runs:
        if not (Path(run) / "run.json").is_file():
            raise UserError(f"{where} [sweep] import_runs: {run} holds no `cbil train` run (no run.json)")
    scheduler = _scheduler(data.get("scheduler"), where)
    evaluations = _evaluations(data.get("evaluate", []), where, base)
    name = sweep.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise UserError(f"{where} [sweep] name: give a non-empty string")
    spec = SweepSpec(path=path.resolve(), name=name, train=train, grids=tuple(grids), random=random, random_count=count,
                     random_seed=seed, cpus=cpus, threads=threads, max_concurrent=max_concurrent, retries=retries,
                     group_by=tuple(group_by), best_metric=best.get("metric", "task_return"), best_mode=best_mode,
                     scheduler=scheduler, evaluations=evaluations, import_runs=import_runs)
    return spec


def _unknown_fields(table: dict, known, where: str) -> None:
    unknown = [k for k in table if k not in known]
    if unknown:
        raise UserError(f"{where}: unknown field {unknown[0]!r}; known: {', '.join(known)}")


def _grid(table: dict, where: str, base: Path) -> dict:
    grid = {}
    for key, values in table.items():
        if not isinstance(values, list):
            raise UserError(f"{where} [grid] {key}: give a list of values, e.g. {key} = [0, 1]")
        if not values:
            raise UserError(f"{where} [grid] {key} is empty; give at least one value or drop the axis")
        grid[key] = [_resolve(key, v, base, where) for v in values]
    return grid


def _expand(text: str, where: str) -> str:
    """``$VAR`` and ``${VAR}`` in a path from the environment (such as ``$CBIL_DATA``, the data folder)."""
    expanded = os.path.expandvars(text)
    if "$" in expanded:
        name = expanded[expanded.index("$"):].split("/")[0].strip("${}")
        raise UserError(f"{where}: {text} names the environment variable {name}, which is not set; "
                        f"export {name}=... (e.g. the folder of the reference recordings)")
    return expanded


def _resolve(key: str, value, base: Path, where: str = "sweep file"):
    """A path option's value against the sweep file's folder (environment variables expanded); others
    unchanged (lists element by element)."""
    if key not in PATH_OPTIONS:
        return value
    if isinstance(value, list):
        return [_resolve(key, v, base, where) for v in value]
    if not isinstance(value, str):
        return value
    if key in NAMED_OPTIONS and not (value.endswith(".toml") or "/" in value or os.sep in value):
        return value  # a built-in scene or species
    expanded = _expand(value, where)
    # a path built on a variable is where the variable points (relative to the working folder, as in a shell)
    return str((Path(expanded) if expanded != value else base / value).resolve())


def _random_axes(table: dict, where: str, base: Path) -> tuple[dict, int, int]:
    axes = {k: v for k, v in table.items() if k not in ("count", "seed")}
    if not axes:
        if table:
            raise UserError(f"{where} [random] varies nothing; add an axis such as learning-rate = "
                            "{loguniform = [1e-5, 1e-3]} or drop the section")
        return {}, 0, 0
    count = table.get("count")
    if not isinstance(count, int) or isinstance(count, bool) or count < 1:
        raise UserError(f"{where} [random] count = {count!r}: give the number of draws, a whole number >= 1")
    seed = table.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise UserError(f"{where} [random] seed = {seed!r}: give a whole number >= 0")
    for key, dist in axes.items():
        if not isinstance(dist, dict) or len(dist) != 1 or next(iter(dist)) not in DISTRIBUTIONS:
            raise UserError(f"{where} [random] {key}: give one of {', '.join(DISTRIBUTIONS)}, e.g. "
                            f"{key} = {{uniform = [0.1, 0.5]}}")
        (kind, args), = dist.items()
        if not isinstance(args, list) or not args:
            raise UserError(f"{where} [random] {key}.{kind}: give a list")
        if kind != "choice":
            if len(args) != 2 or not all(isinstance(a, (int, float)) and not isinstance(a, bool) for a in args) \
                    or not args[0] < args[1]:
                raise UserError(f"{where} [random] {key}.{kind} = {args}: give [low, high] with low < high")
            if kind == "loguniform" and args[0] <= 0:
                raise UserError(f"{where} [random] {key}.loguniform = {args}: the bounds must be positive")
            if kind == "randint" and not all(isinstance(a, int) for a in args):
                raise UserError(f"{where} [random] {key}.randint = {args}: give whole numbers")
        else:
            dist = {kind: [_resolve(key, v, base, where) for v in args]}
        axes[key] = dist
    return axes, count, seed


def _draw(rng: np.random.Generator, key: str, dist: dict):
    (kind, args), = dist.items()
    if kind == "choice":
        return args[int(rng.integers(len(args)))]
    if kind == "randint":
        return int(rng.integers(args[0], args[1]))
    low, high = float(args[0]), float(args[1])
    value = rng.uniform(low, high) if kind == "uniform" else math.exp(rng.uniform(math.log(low), math.log(high)))
    return float(f"{value:.6g}")  # six digits: the trial's command line is the value it trained with


def _check_train_options(keys, where: str) -> None:
    parser = train_parser()
    known = option_names(parser)
    for key in keys:
        if key in SET_BY_SWEEP:
            raise UserError(f"{where}: {key} cannot be set in a sweep ({SET_BY_SWEEP[key]})")
        if key not in known:
            raise UserError(f"{where}: unknown cbil train option {key!r}; see `cbil train --help` (without the --)")


def _resources(table: dict, where: str) -> tuple[float, int]:
    _unknown_fields(table, ("cpus", "threads"), f"{where} [resources]")
    cpus = table.get("cpus", 1)
    if not isinstance(cpus, (int, float)) or isinstance(cpus, bool) or not cpus > 0:
        raise UserError(f"{where} [resources] cpus = {cpus!r}: give the CPUs one trial holds, a number > 0")
    threads = table.get("threads", max(1, int(cpus)))
    if not isinstance(threads, int) or isinstance(threads, bool) or threads < 1:
        raise UserError(f"{where} [resources] threads = {threads!r}: give a whole number of threads >= 1")
    return float(cpus), threads


def _scheduler(table, where: str) -> Scheduler | None:
    if table is None:
        return None
    _unknown_fields(table, ("kind", "metric", "mode", "grace_updates", "reduction_factor"), f"{where} [scheduler]")
    if table.get("kind", "asha") != "asha":
        raise UserError(f"{where} [scheduler] kind = {table.get('kind')!r}: the one scheduler is \"asha\"")
    metric = table.get("metric")
    if not isinstance(metric, str) or not metric:
        raise UserError(f"{where} [scheduler] metric: name a log.csv column such as \"task_return\"")
    mode = table.get("mode", "max")
    if mode not in ("max", "min"):
        raise UserError(f"{where} [scheduler] mode = {mode!r}: give \"max\" or \"min\"")
    grace, factor = table.get("grace_updates", 4), table.get("reduction_factor", 2)
    if not isinstance(grace, int) or grace < 1 or not isinstance(factor, int) or factor < 2:
        raise UserError(f"{where} [scheduler]: grace_updates must be >= 1 and reduction_factor >= 2 (whole numbers)")
    return Scheduler(metric, mode, grace, factor)


def _evaluations(items, where: str, base: Path) -> tuple:
    if not isinstance(items, list):
        raise UserError(f"{where}: write evaluations as [[evaluate]] tables")
    out = []
    for i, item in enumerate(items):
        label = f"{where} [[evaluate]] #{i + 1}"
        if not isinstance(item, dict):
            raise UserError(f"{label}: give a table with command = \"evaluate\" or \"compare\"")
        command = item.get("command")
        if command not in EVALUATIONS:
            raise UserError(f"{label}: command = {command!r}; give one of {', '.join(EVALUATIONS)}")
        options = {k: _resolve(k, v, base, label) for k, v in item.items() if k != "command"}
        parser = command_parser(command)
        known = option_names(parser)
        for key, value in options.items():
            if key in EVALUATION_SET_BY_SWEEP:
                raise UserError(f"{label}: {key} is set by the sweep (the trial's prior); drop it")
            if key not in known:
                raise UserError(f"{label}: unknown cbil {command} option {key!r}; see `cbil {command} --help`")
            if key in PATH_OPTIONS:
                for p in value if isinstance(value, list) else [value]:
                    if isinstance(p, str) and os.path.isabs(p) and not Path(p).is_file():
                        raise UserError(f"{label}: {key} {p} does not exist; check the path (relative paths are "
                                        "relative to the sweep file)")
        parse_options(parser, options, label)  # the values' types and ranges
        out.append(Evaluation(command, options))
    return tuple(out)


# ---------------------------------------------------------------------------------------------- command lines
def command_parser(command: str):
    """The argparse parser of a `cbil` subcommand, raising ValueError instead of exiting on bad arguments."""
    import argparse
    import importlib

    from ..progress import add_progress_arguments

    class Parser(argparse.ArgumentParser):
        def error(self, message):
            raise ValueError(message)

    module = importlib.import_module(f"cbil_taichi.commands.{command.replace('-', '_')}")
    parser = Parser(prog=f"cbil {command}", add_help=False)
    module.add_arguments(parser)
    if "--quiet" not in parser._option_string_actions:
        add_progress_arguments(parser)
    return parser


def train_parser():
    return command_parser("train")


def option_names(parser) -> set:
    """The long option names of ``parser`` without their dashes."""
    return {s[2:] for s in parser._option_string_actions if s.startswith("--")}


def option_argv(parser, options: dict) -> list[str]:
    """``options`` (flag name -> TOML value) as a command line: lists repeat an extend option's values,
    tables become JSON, true switches a flag on."""
    argv = []
    for key, value in options.items():
        action = parser._option_string_actions[f"--{key}"]
        flag = f"--{key}"
        if action.nargs == 0:
            if not isinstance(value, bool):
                raise ValueError(f"{key} is a switch; give true or false")
            if value:
                argv.append(flag)
        elif isinstance(value, dict):
            argv += [flag, json.dumps(value)]
        elif isinstance(value, list):
            if action.nargs not in ("+", "*"):
                raise ValueError(f"{key} takes one value, not a list")
            argv += [flag, *(str(v) for v in value)]
        else:
            argv += [flag, str(value).lower() if isinstance(value, bool) else str(value)]
    return argv


def parse_options(parser, options: dict, label: str, extra: list[str] = ()):
    """``options`` parsed by ``parser`` as its command would; a UserError with ``label`` on a bad value."""
    try:
        return parser.parse_args(option_argv(parser, options) + list(extra))
    except ValueError as exc:
        raise UserError(f"{label}: {exc}") from None


def trial_args(trial: Trial, out: Path, threads: int):
    """The `cbil train` arguments of ``trial`` training in ``out`` with ``threads`` threads (quiet)."""
    parser = train_parser()
    args = parse_options(parser, trial.options, f"trial {trial.id}",
                         ["--out", str(out), "--threads", str(threads), "--quiet"])
    args.argv = ["train", *option_argv(parser, trial.options), "--out", str(out), "--threads", str(threads)]
    return args


def check_trials(trials: list[Trial]) -> None:
    """Every trial's `cbil train` command line checked as `cbil train` would before its work (files, scene,
    flag combinations); the first bad one raises a UserError naming the trial."""
    from ..commands.train import check_arguments

    for trial in trials:
        args = trial_args(trial, Path("unused"), 1)
        try:
            check_arguments(args)
        except UserError as exc:
            raise UserError(f"trial {trial.id} ({', '.join(f'{k}={format_value(v)}' for k, v in trial.settings.items())}): "
                            f"{exc}") from None
