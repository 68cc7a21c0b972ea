"""`cbil report`: the paper's evaluation (JS divergence, Frechet distance, APD, task return, collective
statistics, the clustering ablation, training curves, cluster and latent pictures) in one command."""

from pathlib import Path

from ..cli_support import non_negative_int
from ..errors import UserError

QUICK_ENTRIES = ("circling_cw",)
"""What ``--quick`` runs when no --task picks: one entry with a cbil and a task prior shipped."""
HELP = "the paper's evaluation of every shipped prior and rule controller against held-out real references"


def add_arguments(parser) -> None:
    parser.add_argument("--out", required=True, metavar="DIR", help="folder for report.md, report.csv, report.json "
                        "and the PNGs (created)")
    parser.add_argument("--quick", action="store_true", help="a small run (seconds, not minutes, of the entry circling_cw unless --task picks): for tests")
    parser.add_argument("--task", action="append", default=None, metavar="ENTRY",
                        help="only this entry of references.toml or this task (repeatable; default all)")
    parser.add_argument("--data", default=None, metavar="DIR",
                        help="folder of the reference recordings (default $CBIL_DATA); without one, or where a "
                             "recording is absent, that entry has APD and task return only")
    parser.add_argument("--priors", default=None, metavar="DIR",
                        help="folder of the priors to compare (default the shipped cbil_taichi/priors)")
    parser.add_argument("--mvae", default=None, help="the MVAE that encodes the clips (default the shipped one)")
    parser.add_argument("--seed", type=non_negative_int, default=0)


def _out_dir(text: str) -> Path:
    import os
    import tempfile

    out = Path(text)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {text} is a file; give a folder such as report/")
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".cbil-write-test-", dir=out)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise UserError(f"cannot write to folder {out} ({exc.strerror or exc}); choose another --out") from exc
    return out


def run(args) -> int:
    import dataclasses
    import shlex

    from ..report.held_out import load_held_out
    from ..report.references import data_folder, load_references
    from ..report.run import ReportSettings, priors_dir, run_report

    specs = load_references()
    entries = list(specs.values())
    held_out = list(load_held_out().values())
    if args.task:
        known = sorted(set(specs) | {s.task for s in entries} | {h.name for h in held_out})
        unknown = [t for t in args.task if t not in known]
        if unknown:
            raise UserError(f"--task {unknown[0]}: unknown entry or task; choose from {', '.join(known)}")
        entries = [s for s in entries if s.name in args.task or s.task in args.task]
        held_out = [h for h in held_out if h.name in args.task or h.task in args.task]
    elif args.quick:
        entries = [s for s in entries if s.name in QUICK_ENTRIES]
        held_out = []
    priors = Path(args.priors) if args.priors else priors_dir()
    if not priors.is_dir():
        raise UserError(f"--priors {priors} is not a folder; give the folder that holds the .npz/.json priors")
    if args.mvae is not None and not Path(args.mvae).is_file():
        raise UserError(f"--mvae {args.mvae} does not exist; pass a model written by `cbil train-mvae`")
    data = data_folder(args.data)
    if data is not None and not data.is_dir():
        raise UserError(f"--data {data} is not a folder; give the folder of the reference recordings")
    out = _out_dir(args.out)
    settings = ReportSettings.quick() if args.quick else ReportSettings()
    settings = dataclasses.replace(settings, seed=args.seed)
    command = "cbil " + " ".join(shlex.quote(a) for a in getattr(args, "argv", []))
    result = run_report(out, entries, settings, data, priors, mvae_path=args.mvae, progress=not args.quiet,
                        command=command, held_out=held_out)
    trained = sum(r["status"] == "ok" for r in result["rows"])
    print(f"wrote {out / 'report.md'}, report.csv, report.json and {len(result['figures'])} figures "
          f"({trained} measured rows, {len(result['skipped'])} references skipped, {result['wall_s']:.0f} s)")
    return 0
