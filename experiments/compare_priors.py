"""Learned priors against the rules on held-out data: one `cbil compare` run over every prior of a seed grid
(experiments/train_ring_priors.sh, experiments/train_open_tank_priors.sh) and the rule controllers, then the
mean and spread over seeds per method.

    python experiments/compare_priors.py --split validation|test [--scene zebrafish_ring|zebrafish_open_tank]
        [--tag motion] [--rule 'random={"persistence_s": 3}' ...] [--tune-rules] [--controllers boids,...]
        [--out runs/compare_<scene>_<tag>_<split>.json]

--tag picks the grid's run folders runs/<ring|open>_<tag>_<method>_s<seed>/ (the training scripts' TAG); --rule
and --tune-rules add rule variants (the tuning of the rule baselines on the validation split). Scored under the shipped MVAE,
fitted independently of the priors' training MVAE (runs/mvae_ring.npz). Findings: docs/ring.md.
"""

import argparse
import glob
import json
import os
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
KEYS = ("polarisation", "milling", "nearest_neighbour_distance", "speed", "turning_rate", "wall_distance", "mean")
GRIDS = {"zebrafish_ring": "ring", "zebrafish_open_tank": "open"}
RULE_TRIES = [
    # the rule baselines' tuning budget on the validation split (--tune-rules): the random walk, the strongest,
    # 9 tries with its defaults, as many as the priors' settings had; the others 3
    'random={"persistence_s": 0.75}', 'random={"persistence_s": 3.0}', 'random={"persistence_s": 5.0}',
    'random={"wall_look": 0.75}', 'random={"wall_look": 3.0}', 'random={"persistence_s": 3.0, "wall_look": 0.75}',
    'random={"persistence_s": 3.0, "wall_look": 3.0}', 'random={"persistence_s": 2.0, "wall_look": 1.0}',
    'boids={"cruise_speed_fraction": 0.25}', 'boids={"cruise_speed_fraction": 0.6}',
    'circling={"ring_radius_fraction": 0.83, "ring_band_fraction": 0.15}',
    'circling={"ring_radius_fraction": 0.83, "ring_band_fraction": 0.15, "alignment": 1.0}',
    'rules={"cruise_speed_fraction": 0.25}', 'rules={"cruise_speed_fraction": 0.6}',
]


def references(scene, split: str, data: Path) -> tuple[list[str], list[str]]:
    """The reference files of a split and the extra `cbil compare` flags that pick it."""
    if scene.name == "zebrafish_ring":
        return [str(data / "epfl_zebrafish_ring6" / f) for f in getattr(scene, split)], []
    return [str(data / "tracktor_zebrafish5" / "trajectories.txt")], ["--split", split]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--split", choices=("validation", "test"), required=True)
    ap.add_argument("--out", default=None)
    ap.add_argument("--tag", default="motion", help="the grid's TAG (runs/<ring|open>_<tag>_<method>_s<seed>); several: a,b")
    ap.add_argument("--scene", default="zebrafish_ring", choices=tuple(GRIDS))
    ap.add_argument("--rule", action="append", default=[], help="a rule variant NAME=JSON (cbil compare --rule)")
    ap.add_argument("--tune-rules", action="store_true", help="add the rule variants of RULE_TRIES (the tuning budget)")
    ap.add_argument("--controllers", default="boids,circling,rules,random,zeros", help="rule rows (cbil compare)")
    ap.add_argument("--seconds", type=float, default=120.0)
    ap.add_argument("--schools", type=int, default=4)
    args = ap.parse_args()
    out = Path(args.out or ROOT / "runs" / f"compare_{args.scene}_{args.tag.replace(',', '+')}_{args.split}.json")
    sys.path.insert(0, str(ROOT))
    from cbil_taichi.video.scene import load_scene

    scene = load_scene(args.scene)
    refs, split_flags = references(scene, args.split, Path(os.environ.get("CBIL_DATA", ROOT.parent / "shared" / "data")))
    grid = GRIDS[args.scene]
    priors = sorted(p for tag in args.tag.split(",") for p in glob.glob(str(ROOT / "runs" / f"{grid}_{tag}_*_s*" / "prior.npz")))
    mvaes = [str(ROOT / "cbil_taichi" / "priors" / "mvae.npz")]  # scoring only: the priors trained on another
    cmd = [sys.executable, "-m", "cbil_taichi.cli", "compare", "--scene", args.scene, "--reference", *refs, *split_flags,
           "--controllers", args.controllers, "--seconds", str(args.seconds), "--schools",
           str(args.schools), "--json", str(out), "--quiet"]
    for p in priors:
        cmd += ["--prior", p]
    for r in args.rule + (RULE_TRIES if args.tune_rules else []):
        cmd += ["--rule", r]
    for m in mvaes:
        cmd += ["--mvae", m]
    subprocess.run(cmd, check=True, cwd=ROOT)
    table = json.loads(out.read_text())
    groups = defaultdict(list)
    for row in table["rows"]:
        name = row["controller"]
        method = Path(name).parent.name.rsplit("_s", 1)[0] if "/" in name else name
        groups[method].append(row)
    lines = ["| controller | seeds | " + " | ".join(KEYS) + " | latent JS (scoring MVAE) | reversals / min | "
             "one-way |", "|---|---:|" + "---:|" * (len(KEYS) + 3)]
    for method, rows in groups.items():
        def stat(get):
            v = np.array([get(r) for r in rows], float)
            return f"{v.mean():.3f}" + (f" +- {v.std(ddof=1):.3f}" if len(v) > 1 else "")
        cells = [stat(lambda r, k=k: r[k][0]) for k in KEYS]
        cells.append(stat(lambda r: r["latent_0"]["latent_js"][0]) if "latent_0" in rows[0] else "-")
        ring = "ring" in rows[0]
        cells.append(stat(lambda r: r["ring"]["reversal_rate"]) if ring else "-")
        cells.append(stat(lambda r: r["ring"]["one_way_fraction"]) if ring else "-")
        lines.append(f"| {method} | {len(rows)} | " + " | ".join(cells) + " |")
    lines += ["", "Every row (each seed):", "", "| row | mean JS | 90 % interval | latent JS | reversals / min | one-way |",
              "|---|---:|---|---:|---:|---:|"]
    for row in table["rows"]:
        name = row["controller"]
        name = Path(name).parent.name if "/" in name else name
        lat = f"{row['latent_0']['latent_js'][0]:.3f}" if "latent_0" in row else "-"
        ring = row.get("ring") or {}
        rev = f"{ring['reversal_rate']:.2f}" if "reversal_rate" in ring else "-"
        one = f"{ring['one_way_fraction']:.2f}" if "one_way_fraction" in ring else "-"
        lines.append(f"| {name} | {row['mean'][0]:.3f} | {row['mean'][1]:.3f}-{row['mean'][2]:.3f} | {lat} | {rev} | {one} |")
    print("\n".join(lines))
    (out.with_suffix(".md")).write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
