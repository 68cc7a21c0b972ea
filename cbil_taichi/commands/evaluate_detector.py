"""`cbil evaluate-detector`: a detector's precision, recall, mAP50 and mAP50-95 (pycocotools, bootstrap intervals
over images) on a dataset's held-out clips (--data) and / or on a tracked real video (--video and --tracks), with
the detector-free baseline beside it (--baseline). docs/detector.md explains the ground truth of real frames.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..cli_support import non_negative_int, positive_int, prepare_output
from ..errors import UserError

HELP = "evaluate a fish detector (and the background-segmentation baseline) on synthetic clips or a tracked video"


def add_arguments(parser) -> None:
    parser.add_argument("--detector", required=True, metavar="D", help="detector file or a shipped detector's name")
    parser.add_argument("--data", metavar="DS", help="a `cbil synth` dataset: evaluate on its --split")
    parser.add_argument("--split", default="val", help="the dataset's split (default val)")
    parser.add_argument("--video", help="a real video whose fish are tracked in --tracks")
    parser.add_argument("--tracks", help="its tracks (.npy of idtracker.ai, .txt, .csv): the ground truth")
    parser.add_argument("--scene", default="zebrafish_tank",
                        help="the video's scene (body length, frame, tank; default zebrafish_tank)")
    parser.add_argument("--every", type=positive_int, default=10, help="evaluate every N-th video frame (default 10)")
    parser.add_argument("--roi", choices=("tank", "frame"), default="tank",
                        help="tank (default): boxes whose centre lies outside the scene's tank are dropped, for "
                             "every method alike (reflections in the walls); frame: keep all")
    parser.add_argument("--baseline", action="store_true",
                        help="also evaluate background segmentation + blob boxes + the isolation rule")
    parser.add_argument("--score", type=float, default=None,
                        help="the detector's score threshold for precision and recall (default: its own)")
    parser.add_argument("--bootstrap", type=non_negative_int, default=1000,
                        help="bootstrap resamples of the images for the intervals (default 1000; 0: none)")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="bootstrap seed (default 0)")
    parser.add_argument("--out", help="write the figures as JSON")
    parser.add_argument("--table", help="write the table as Markdown")
    parser.add_argument("--max-frames", type=positive_int, default=None, help="read at most this many video frames")
    parser.add_argument("--threads", type=positive_int, default=None, help="torch CPU threads (default: torch's)")


def _fmt(value, ci) -> str:
    if value is None:
        return "-"
    return f"{value:.3f}" + (f" [{ci[0]:.3f}, {ci[1]:.3f}]" if ci else "")


def table(rows: list[dict]) -> str:
    """Markdown table of evaluation rows (each with method, data and an evaluate() result); ``found``: the boxes
    scored at least the threshold (for a class without ground truth, its false alarms)."""
    lines = ["| method | data | class | images | boxes | found | precision | recall | mAP50 | mAP50-95 |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ci = r.get("ci95") or {}
        lines.append(f"| {r['method']} | {r['data']} | {r['category']} | {r['images']} | {r['instances']} | "
                     f"{r['detections']} | "
                     + " | ".join(_fmt(r[k], ci.get(k)) for k in ("precision", "recall", "mAP50", "mAP50_95")) + " |")
    return "\n".join(lines) + "\n"


def _in_roi(dets: list[dict], box) -> list[dict]:
    x0, y0, x1, y1 = box
    return [d for d in dets if x0 <= d["bbox"][0] + d["bbox"][2] / 2 <= x1 and y0 <= d["bbox"][1] + d["bbox"][3] / 2 <= y1]


def _classes_present(gt: dict) -> list[str]:
    used = {a["category_id"] for a in gt["annotations"]}
    return [c["name"] for c in gt["categories"] if c["name"] != "normal" and c["id"] in used]


def _results(method: str, data: str, gt: dict, dets: list[dict], score: float, args, classes: list[str]) -> list[dict]:
    from ..detect.evaluate import evaluate

    rows = [{"method": method, "data": data, **evaluate(gt, dets, score, None, args.bootstrap, args.seed)}]
    for name in classes:
        rows.append({"method": method, "data": data, **evaluate(gt, dets, score, name, args.bootstrap, args.seed)})
    return rows


def evaluate_dataset(detector, args) -> list[dict]:
    from ..detect.baseline import clip_baseline
    from ..detect.dataset import load_split
    from ..detect.train import detect_split, ground_truth

    split = load_split(args.data, args.split).class_indices(detector.config.classes)
    idx = np.arange(len(split))
    gt = ground_truth(split, idx)
    score = detector.score_threshold if args.score is None else args.score
    data = f"{Path(args.data).name}/{args.split} (synthetic)"
    classes = _classes_present(gt)
    rows = _results("detector", data, gt, detect_split(detector, split, idx), score, args, classes)
    if args.baseline:
        ids = {c["name"]: c["id"] for c in gt["categories"]}
        dets = []
        for i in idx:
            boxes, iso = clip_baseline(split.clip(int(i)), split.body_length_px)
            for b, s in zip(boxes, iso):
                cat = ids["isolated"] if s and "isolated" in ids else ids["normal"]
                dets.append({"image_id": int(i), "category_id": cat, "bbox": [float(v) for v in b], "score": 1.0})
        rows += _results("background segmentation", data, gt, dets, 1.0, args, classes)
    return rows


def evaluate_video(detector, args) -> tuple[list[dict], dict]:
    from ..detect.baseline import video_baseline
    from ..detect.inputs import open_source
    from ..detect.predict import detect_frames, input_scale
    from ..detect.real_truth import real_ground_truth
    from ..progress import progress_bar
    from ..video.scene import load_scene
    from ..video.tracks import load_tracks

    scene = load_scene(args.scene)
    tracks = load_tracks(args.tracks)
    source = open_source(args.video)
    if (source.width, source.height) != tuple(scene.frame_size):
        raise UserError(f"{args.video} is {source.width}x{source.height} px, scene {scene.name} is "
                        f"{scene.frame_size[0]}x{scene.frame_size[1]}; pass the scene of this video with --scene")
    positions = tracks.positions[: args.max_frames] if args.max_frames else tracks.positions
    if source.frame_count and abs(len(tracks.positions) - source.frame_count) > 2:
        raise UserError(f"{args.tracks} has {len(tracks.positions)} frames, {args.video} {source.frame_count}: the "
                        f"tracks are not of this video")
    classes = ("normal", "isolated")
    gt = real_ground_truth(positions[..., :2], tracks.fps, scene.body_length_px, scene.frame_size, args.every, classes)
    if not gt["images"]:
        raise UserError(f"{args.tracks}: no frame with every fish tracked among every {args.every}-th frame")
    keep = {im["id"] for im in gt["images"]}
    roi = scene.tank_px if args.roi == "tank" else (0, 0, *scene.frame_size)
    ids = {name: k + 1 for k, name in enumerate(classes)}
    score = detector.score_threshold if args.score is None else args.score
    dets = []
    n = len(positions)
    bar = progress_bar(-(-n // args.every), not args.quiet, unit="frame", desc="detector")
    scale = input_scale(detector, scene.body_length_px)
    for t, _, d in detect_frames(detector, source, scale, args.every, 0.05, len(positions)):
        bar.update(1)
        if t not in keep:
            continue
        for b, s, c in zip(d["boxes"], d["scores"], d["classes"]):
            name = detector.config.classes[int(c)]
            # abnormal classes other than `isolated` have no real ground truth: they count as fish, not as a class
            dets.append({"image_id": t, "category_id": ids.get(name, ids["normal"]), "bbox": [float(v) for v in b],
                         "score": float(s), "class": name})
    bar.close()
    dets = _in_roi(dets, roi)
    data = f"{Path(args.video).name} every {args.every}th frame (real)"
    rows = _results("detector", data, gt, dets, score, args, ["isolated"])
    if args.baseline:
        bar = progress_bar(n, not args.quiet, unit="frame", desc="baseline")
        base = [d for d in video_baseline(args.video, args.every, scene.body_length_px, tracks.fps, classes,
                                          max_frames=len(positions), progress=bar) if d["image_id"] in keep]
        bar.close()
        rows += _results("background segmentation", data, gt, _in_roi(base, roi), 1.0, args, ["isolated"])
    return rows, gt["info"]


def run(args) -> int:
    import torch

    from ..atomic import atomic_path
    from ..detect.model import load_detector, resolve_detector

    if not args.data and not args.video:
        raise UserError("give --data DS (synthetic clips) and / or --video V --tracks T (a tracked real video)")
    if bool(args.video) != bool(args.tracks):
        raise UserError("--video and --tracks go together: the tracks are the video's ground truth")
    if args.score is not None and not 0.0 <= args.score <= 1.0:
        raise UserError(f"--score {args.score}: give a score in [0, 1]")
    out = prepare_output(args.out, [".json"]) if args.out else None
    md = prepare_output(args.table, [".md"], flag="--table") if args.table else None
    detector = load_detector(resolve_detector(args.detector))
    if args.threads:
        torch.set_num_threads(args.threads)
    rows, real_info = [], None
    if args.data:
        rows += evaluate_dataset(detector, args)
    if args.video:
        video_rows, real_info = evaluate_video(detector, args)
        rows += video_rows
    text = table(rows)
    print(text, end="")
    if real_info is not None:
        print(f"real ground truth: {real_info['isolated_fish_frames']} isolated fish-frames by the rule "
              f"({real_info['isolation_rule']}); frames left out (a fish untracked): {real_info['excluded_frames']}")
    if out is not None:
        with atomic_path(out) as tmp:
            tmp.write_text(json.dumps({"detector": args.detector, "command": getattr(args, "argv", None),
                                       "real_ground_truth": real_info, "rows": rows}, indent=1) + "\n")
    if md is not None:
        with atomic_path(md) as tmp:
            tmp.write_text(text)
    return 0
