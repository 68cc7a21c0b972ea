"""`cbil compare`: how close does each controller's school swim to a real recording?"""

import json
import math
from pathlib import Path

from ..cli_support import non_negative_int, positive_int
from ..errors import UserError

HELP = "compare controllers' schools with a real recording (JS divergence of collective statistics)"
PRIOR_METHODS = {"cbil": "", "amp": "_amp", "task": "_task"}
"""Controller names that stand for the scene's shipped priors: <scene><suffix>.npz."""


def add_arguments(parser) -> None:
    parser.add_argument("--scene", required=True, help="a built-in scene (zebrafish_ring, ...) or a scene .toml")
    parser.add_argument("--reference", nargs="+", required=True, metavar="FILE",
                        help="track files of the recording (idTracker .txt, .npy, .csv); any number")
    parser.add_argument("--controllers", default="boids,circling,rules,random",
                        help="comma-separated: boids, circling, rules, random, zeros, and cbil / amp / task "
                             "(the scene's shipped priors)")
    parser.add_argument("--rule", action="append", default=[], metavar="NAME=JSON",
                        help="also a rule controller with other parameters, as a row of its own, e.g. "
                             "'random={\"persistence_s\": 3}' (lengths in metres for 1 m tuna, scaled to the "
                             "species as the built-in rows are); repeatable")
    parser.add_argument("--prior", action="append", default=[], metavar="P.npz",
                        help="a motion prior to compare as well (repeatable)")
    parser.add_argument("--split", default=None, choices=("train", "validation", "test"),
                        help="only the blocks of the references that the scene puts in this split (a file the "
                             "scene does not name is used whole), e.g. the open tank's held-out block")
    parser.add_argument("--fish", type=positive_int, default=None, help="fish per school (default: the scene's)")
    parser.add_argument("--seconds", type=float, default=60.0, help="seconds filmed per school (after 5 s)")
    parser.add_argument("--schools", type=positive_int, default=4, help="schools per controller")
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--bootstrap", type=non_negative_int, default=200, help="bootstrap draws per figure")
    parser.add_argument("--mvae", action="append", default=[], metavar="M.npz",
                        help="an MVAE whose latents are compared too (repeatable; default: the shipped one); "
                             "score with one the priors were not trained on")
    parser.add_argument("--no-latents", action="store_true", help="collective statistics only (faster)")
    parser.add_argument("--json", default=None, metavar="OUT.json", help="also write the table as JSON")


def _controller_names(text: str) -> list[str]:
    from ..report.compare import CONTROLLERS

    names = [n.strip() for n in text.split(",") if n.strip()]
    known = CONTROLLERS + tuple(PRIOR_METHODS)
    bad = [n for n in names if n not in known]
    if bad:
        raise UserError(f"--controllers: unknown controller {bad[0]!r}; choose from {', '.join(known)}")
    if len(set(names)) != len(names):
        raise UserError("--controllers names a controller twice; name each once")
    return names


def _rule_variants(texts: list[str]) -> dict[str, tuple[str, dict]]:
    """Rows of --rule NAME=JSON: row name -> (rule controller, parameter overrides), checked before any work."""
    from ..controllers.registry import rule_params
    from ..report.compare import CONTROLLERS

    variants = {}
    for text in texts:
        name, sep, params = text.partition("=")
        name = name.strip()
        if not sep or name not in CONTROLLERS or name == "zeros":
            raise UserError(f"--rule {text}: give NAME=JSON with NAME one of boids, circling, rules, random, "
                            "e.g. 'random={\"persistence_s\": 3}'")
        try:
            overrides = json.loads(params)
        except json.JSONDecodeError as exc:
            raise UserError(f"--rule {text}: the parameters are not valid JSON ({exc.msg})") from None
        if not isinstance(overrides, dict):
            raise UserError(f"--rule {text}: the parameters must be a JSON object")
        rule_params("random_walk" if name == "random" else name, overrides)
        row = f"{name}(" + ", ".join(f"{k}={v}" for k, v in sorted(overrides.items())) + ")"
        if row in variants:
            raise UserError(f"--rule {text} is given twice; give each variant once")
        variants[row] = (name, overrides)
    return variants


def run(args) -> int:
    if not (args.seconds > 0 and math.isfinite(args.seconds)):
        raise UserError(f"--seconds {args.seconds} must be a positive number of seconds")
    names = _controller_names(args.controllers)
    variants = _rule_variants(args.rule)
    if not names and not args.prior and not variants:
        raise UserError("nothing to compare: give --controllers or --prior")
    out = None
    if args.json:
        from ..cli_support import prepare_output

        out = prepare_output(args.json, (".json",), "--json")
    from ..learn.prior import load_prior, shipped_prior_path
    from ..video.scene import load_scene

    scene = load_scene(args.scene)
    species = scene.species_config
    priors = {}
    for name in names:
        if name in PRIOR_METHODS:
            path = shipped_prior_path(scene.name + PRIOR_METHODS[name])
            if path is None:
                raise UserError(f"--controllers {name}: no shipped prior {scene.name}{PRIOR_METHODS[name]}.npz for "
                                f"scene '{scene.name}'; train one (cbil train --scene {scene.name} ...) and pass "
                                f"--prior")
            priors[name] = load_prior(path)
    stems = [Path(p).stem for p in args.prior]
    for path in args.prior:
        # a row is named by the file's stem, or by its path where two priors share a stem (run/prior.npz)
        name = Path(path).stem if stems.count(Path(path).stem) == 1 else str(Path(path).with_suffix(""))
        if name in priors:
            raise UserError(f"--prior {path} is given twice (or names a shipped prior already compared); "
                            f"give each prior once")
        priors[name] = load_prior(path)
    for name, prior in priors.items():
        if prior.metadata["species"] != species.name:
            raise UserError(f"prior {prior.path.name} is for {prior.metadata['species']}, scene '{scene.name}' "
                            f"films {species.name}; pass a prior trained in this scene")
    from ..report.held_out import reference_pieces

    pieces = reference_pieces(args.reference, scene, args.split)
    from ..runtime import init_taichi

    init_taichi()
    from ..report.compare_run import compare_scene
    from ..progress import progress_bar

    mvaes, mvae_names = [], []
    if not args.no_latents:
        from ..mvae.checkpoint import load_frozen_mvae

        for path in args.mvae or [None]:
            model, resolved = load_frozen_mvae(path)
            if tuple(model.config.clip_shape[1:]) != (scene.res, scene.res):
                raise UserError(f"--mvae {resolved}: it encodes {model.config.clip_shape[1]} px clips, scene "
                                f"'{scene.name}' films {scene.res} px; pass an MVAE made for this scene")
            mvaes.append(model)
            mvae_names.append(Path(resolved).stem)
    rows = [n for n in names if n not in PRIOR_METHODS]
    bar = progress_bar(len(rows) + len(variants) + len(priors) + 2, enabled=not args.quiet,
                       unit="row")
    table = compare_scene(scene, pieces, rows, priors, fish=args.fish or scene.fish, seconds=args.seconds,
                          schools=args.schools, seed=args.seed, bootstrap=args.bootstrap, mvaes=mvaes,
                          variants=variants, bar=bar)
    bar.close()
    from ..report.compare_run import format_table

    print(format_table(table, scene, pieces, mvae_names))
    if out is not None:
        from ..atomic import atomic_path

        with atomic_path(out) as tmp:
            tmp.write_text(json.dumps({"scene": scene.name, "references": sorted({p.sha256 for p in pieces}),
                                       "mvaes": mvae_names, "rows": table}, indent=1, default=float))
        print(f"wrote {out}")
    return 0
