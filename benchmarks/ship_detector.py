"""Copy a trained detector into cbil_taichi/detectors/ with the figures measured on it.

    python benchmarks/ship_detector.py RUN/detector.npz EVAL.json [--name zebrafish_tank]

EVAL.json is `cbil evaluate-detector --out`'s file; its rows (method, data, class, precision, recall, mAP50,
mAP50-95 with intervals) and command go under ``measured`` in the shipped .json, beside what the training wrote
(image size, epochs, seconds, the dataset's command and card, validation figures). The .npz is copied as it is:
its hash in the .json still matches.
"""

import argparse
import json
import shutil
from pathlib import Path

from cbil_taichi.detect.model import load_detector
from cbil_taichi.weights import weight_paths

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("detector")
    p.add_argument("evaluation")
    p.add_argument("--name", default="zebrafish_tank")
    args = p.parse_args()
    load_detector(args.detector)  # a readable, consistent pair
    npz, js = weight_paths(args.detector)
    meta = json.loads(js.read_text())
    ev = json.loads(Path(args.evaluation).read_text())
    keep = ("method", "data", "category", "images", "instances", "detections", "score_threshold", "precision",
            "recall", "mAP50", "mAP50_95", "ci95")
    meta["measured"] = {"command": ev.get("command"), "real_ground_truth": ev.get("real_ground_truth"),
                        "rows": [{k: r.get(k) for k in keep} for r in ev["rows"]]}
    out_npz, out_js = weight_paths(ROOT / "cbil_taichi" / "detectors" / args.name)
    shutil.copyfile(npz, out_npz)
    out_js.write_text(json.dumps(meta, indent=1) + "\n")
    load_detector(out_npz)
    print(f"wrote {out_npz} ({out_npz.stat().st_size / 1e6:.2f} MB) and {out_js}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
