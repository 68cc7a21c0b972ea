"""`cbil sweep`: run a grid of `cbil train` trainings and their evaluations on Ray Tune."""

import json
import shlex
import sys
from pathlib import Path

from ..cli_support import positive_int
from ..errors import UserError

HELP = "train a grid of priors (seeds, methods, settings) on Ray Tune, locally or on a cluster"


def add_arguments(parser) -> None:
    parser.add_argument("sweep", help="sweep file (.toml; docs/sweep.md), e.g. examples/sweeps/tiny.toml")
    parser.add_argument("--out", required=True, help="sweep folder: a run folder per trial, the tables, the plots")
    parser.add_argument("--address", default=None,
                        help="a running Ray cluster (ray start --head prints it); default: a local Ray instance "
                             "of the sweep's own, ended with it")
    parser.add_argument("--cpus", type=positive_int, default=None,
                        help="CPUs of the local Ray instance (default: all of this machine's)")
    parser.add_argument("--resume", action="store_true",
                        help="continue the sweep in --out: finished trials are kept, started ones continue from "
                             "their checkpoints, failed ones are tried again")
    parser.add_argument("--dry-run", action="store_true", help="print the trials and their command lines; run nothing")
    parser.add_argument("--status", action="store_true", help="print each trial's state in --out; run nothing")


def run(args) -> int:
    from .spec import check_trials, format_value, load_sweep, option_argv, train_parser

    spec = load_sweep(args.sweep)
    trials = spec.expand()
    out = Path(args.out).resolve()  # the trials run in Ray workers whose working folder is Tune's, not ours
    if args.dry_run:
        parser = train_parser()
        print(f"sweep {spec.name}: {len(trials)} trials, each {spec.cpus:g} CPU and {spec.threads} thread(s)"
              + ("" if spec.max_concurrent is None else f", at most {spec.max_concurrent} at once"))
        for t in trials:
            settings = ", ".join(f"{k}={format_value(v)}" for k, v in t.settings.items())
            line = shlex.join(option_argv(parser, t.options))
            print(f"{t.id}  {settings}\n      cbil train {line} --out {out / 'trials' / t.id} --threads {spec.threads}")
        return 0
    if args.status:
        from .results import status_text

        if not (out / "sweep.json").is_file():
            raise UserError(f"--status: {out} holds no sweep; run it first")
        print(status_text(spec, trials, out))
        return 0
    check_trials(trials)
    if args.address is None:
        import os

        have = args.cpus or os.cpu_count() or 1
        if spec.cpus > have:
            raise UserError(f"[resources] cpus = {spec.cpus:g}: a trial would never start on the local Ray instance's "
                            f"{have} CPUs; lower it, raise --cpus, or pass --address of a bigger cluster")
    saved_path = out / "sweep.json"
    listed = [{"id": t.id, "settings": t.settings, "options": t.options} for t in trials]
    listed = json.loads(json.dumps(listed))
    if saved_path.is_file():
        if not args.resume:
            raise UserError(f"{out} already holds a sweep; pass --resume to continue it or choose another --out")
        saved = json.loads(saved_path.read_text())
        if saved.get("trials") != listed:
            raise UserError(f"--resume: the trials of {args.sweep} differ from those of the sweep in {out}; resume "
                            "with the sweep file it was started with or choose another --out")
    elif args.resume:
        raise UserError(f"--resume: {out} holds no sweep; start it without --resume")
    from .ray_runner import import_ray

    import_ray()  # one line on how to install it, before anything is written
    from ..progress import progress_bar
    from ..rundir import read_log
    from .ray_runner import run_trials
    from .results import provenance, trial_status, write_results
    from .trial import write_json

    if not saved_path.is_file():
        out.mkdir(parents=True, exist_ok=True)
        write_json(saved_path, {"name": spec.name, "file": str(spec.path), "trials": listed,
                                "provenance": provenance()})
    pending = [t for t in trials if trial_status(out / "trials" / t.id) not in ("finished", "stopped")]
    steps = {t.id: int(t.options.get("steps", 4_000_000)) for t in trials}
    seen = {}
    for t in pending:
        log = read_log(out / "trials" / t.id / "log.csv")
        seen[t.id] = log[-1]["agent_steps"] if log else 0
    kept = len(trials) - len(pending)
    print(f"sweep {spec.name}: {len(pending)} of {len(trials)} trials to run"
          + (f" ({kept} finished before)" if kept else "")
          + ("" if args.address is None else f" on the Ray cluster at {args.address}"))
    bar = progress_bar(sum(steps[t.id] for t in pending), unit="step", unit_scale=True,
                       initial=sum(seen.values()), desc="sweep")
    try:
        status = run_trials(spec, pending, out, address=args.address, cpus=args.cpus, bar=bar, seen=seen)
    except KeyboardInterrupt:
        bar.close()
        write_results(spec, trials, out)
        print(f"interrupted: the finished trials are kept; `cbil sweep {args.sweep} --out {out} --resume` "
              "continues the others from their checkpoints", file=sys.stderr)
        return 130
    bar.close()
    written = write_results(spec, trials, out)
    failed = [t for t, s in status.items() if s == "failed"]
    counts = {}
    for row in written["rows"]:
        counts[row["status"]] = counts.get(row["status"], 0) + 1
    print("trials: " + ", ".join(f"{n} {s}" for s, n in counts.items()))
    for key in ("csv", "md", "groups", "curves"):
        if written[key] is not None:
            print(f"wrote {Path(written[key]).resolve()}")
    for path in written["best"]:
        print(f"wrote {path.resolve()}")
    if failed:
        print(f"failed: {', '.join(failed)} (their trial.log says why; --resume tries them again)")
        return 1
    return 0
