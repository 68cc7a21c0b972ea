"""`cbil detect`: boxes of fish in a video or in images, with a trained detector (docs/detector.md).

Every check (detector, classes, input, output paths) comes before the first frame is decoded; the boxes file and
the preview are written atomically, so a failure leaves neither behind.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ..cli_support import positive_float, positive_int, prepare_output
from ..errors import UserError
from ..synth.spec import ABNORMAL_RGB, NORMAL_RGB

HELP = "find fish in a video or images with a trained detector: COCO-style boxes (.json) and a preview (.mp4)"

NORMAL_BGR = NORMAL_RGB[::-1]  # OpenCV draws in BGR
ABNORMAL_BGR = ABNORMAL_RGB[::-1]


def add_arguments(parser) -> None:
    parser.add_argument("input", metavar="VIDEO_OR_IMAGES", help="a video file, an image, or a folder of frames "
                        "(.png, .jpg, ...; in name order)")
    parser.add_argument("--detector", required=True, metavar="D",
                        help="detector file (RUN/detector.npz) or a shipped detector's name (zebrafish_tank)")
    parser.add_argument("--out", required=True, metavar="BOXES.json", help="COCO-style results to write")
    parser.add_argument("--preview", metavar="OUT.mp4", help="also write the frames with their boxes drawn")
    parser.add_argument("--body-length-px", type=positive_float, default=None, metavar="PX",
                        help="a fish's length in the input's pixels, when it differs from the footage the detector "
                             "was trained on (frames are rescaled to the detector's scale)")
    parser.add_argument("--score", type=float, default=None,
                        help="keep boxes scored at least this (default: the detector's threshold, chosen on its "
                             "validation clips)")
    parser.add_argument("--every", type=positive_int, default=1, help="detect on every N-th frame (default 1)")
    parser.add_argument("--classes", default=None,
                        help="comma-separated classes to keep (default all the detector knows)")
    parser.add_argument("--fps", type=positive_float, default=None,
                        help="frame rate of the input (a video's own by default; images: one frame per the "
                             "detector's frame interval)")
    parser.add_argument("--max-frames", type=positive_int, default=None, help="read at most this many frames")
    parser.add_argument("--threads", type=positive_int, default=None, help="torch CPU threads (default: torch's)")


def draw_boxes(frame: np.ndarray, boxes: np.ndarray, classes: np.ndarray, scores: np.ndarray,
               names: tuple[str, ...]) -> np.ndarray:
    """A BGR copy of a grey frame with yellow boxes on normal fish and red ones on abnormal fish."""
    import cv2

    out = cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
    thick = max(1, round(max(frame.shape) / 600))
    for (x, y, w, h), c, s in zip(boxes, classes, scores):
        colour = NORMAL_BGR if names[int(c)] == "normal" else ABNORMAL_BGR
        p0, p1 = (int(round(x)), int(round(y))), (int(round(x + w)), int(round(y + h)))
        cv2.rectangle(out, p0, p1, colour, thick)
        if names[int(c)] != "normal":
            cv2.putText(out, f"{names[int(c)]} {s:.2f}", (p0[0], max(10, p0[1] - 3)), cv2.FONT_HERSHEY_SIMPLEX,
                        0.4 * thick, colour, 1, cv2.LINE_AA)
    return out


def footage_body_length(detector, width: int, height: int) -> tuple[float, str]:
    """The body length in px of footage of this size, and where it comes from: the scene the detector's dataset
    filmed when the footage has that scene's frame size (the scene's own video), else the body length of the
    detector's training images."""
    from ..video.scene import builtin_scenes, load_scene

    name = ((detector.meta.get("dataset") or {}).get("info") or {}).get("scene")
    if name in builtin_scenes():
        scene = load_scene(name)
        if tuple(scene.frame_size) == (width, height):
            return scene.body_length_px, f"scene {name}'s"
    return detector.train_body_length_px, "the training images'"


def _even(frame: np.ndarray) -> np.ndarray:
    h, w = frame.shape[:2]
    return frame[: h - h % 2, : w - w % 2]


def run(args) -> int:
    import torch

    from ..atomic import atomic_path
    from ..detect.inputs import frame_step, open_source
    from ..detect.model import load_detector, resolve_detector
    from ..detect.predict import detect_frames, input_scale
    from ..progress import progress_bar

    detector = load_detector(resolve_detector(args.detector))
    names = detector.config.classes
    keep = set(range(len(names)))
    if args.classes is not None:
        wanted = [c.strip() for c in args.classes.split(",") if c.strip()]
        unknown = [c for c in wanted if c not in names]
        if unknown or not wanted:
            raise UserError(f"--classes {args.classes}: {', '.join(unknown) or 'no class named'} is not a class the "
                            f"detector was trained on; it knows {', '.join(names)}")
        keep = {names.index(c) for c in wanted}
    score = detector.score_threshold if args.score is None else args.score
    if not 0.0 <= score <= 1.0:
        raise UserError(f"--score {args.score}: give a score in [0, 1], such as 0.3")
    out = prepare_output(args.out, [".json"])
    preview = prepare_output(args.preview, [".mp4"], flag="--preview") if args.preview else None
    if preview is not None and preview.resolve() == out.resolve():
        raise UserError("--preview and --out name the same file; give them different names")
    source = open_source(args.input, args.fps)
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.body_length_px is None:
        body, origin = footage_body_length(detector, source.width, source.height)
    else:
        body, origin = args.body_length_px, "--body-length-px"
    scale = input_scale(detector, body)
    step = frame_step(detector.frame_interval_s, source.fps)
    size = (max(1, round(source.width * scale)), max(1, round(source.height * scale)))

    results: list[dict] = []
    counts = np.zeros(len(names), int)
    total = source.frame_count and -(-min(source.frame_count, args.max_frames or source.frame_count) // args.every)
    bar = progress_bar(total or None, not args.quiet, unit="frame", desc="detect")
    processed, t0 = 0, time.monotonic()

    def frames_with_boxes():
        nonlocal processed
        for t, frame, d in detect_frames(detector, source, scale, args.every, score, args.max_frames):
            sel = np.array([int(c) in keep for c in d["classes"]], bool)
            boxes, scores, classes = d["boxes"][sel], d["scores"][sel], d["classes"][sel]
            for b, s, c in zip(boxes, scores, classes):
                entry = {"image_id": t, "frame": t, "category_id": detector.category_ids[int(c)],
                         "category": names[int(c)], "bbox": [round(float(v), 2) for v in b], "score": round(float(s), 4)}
                if source.kind == "images":
                    entry["file_name"] = source.files[t].name
                results.append(entry)
                counts[int(c)] += 1
            processed += 1
            bar.update(1)
            yield _even(draw_boxes(frame, boxes, classes, scores, names)) if preview is not None else None

    video_note = ""
    if preview is not None:
        from ..exporters.video import write_video

        even = (source.width - source.width % 2, source.height - source.height % 2)
        fps = (source.fps or 1.0 / detector.frame_interval_s) / args.every  # an image folder: one interval apart
        result = write_video(preview, frames_with_boxes(), fps, even)
        video_note = f"; wrote {result.path}" + (f" ({result.fallback_reason})" if result.fallback_reason else "")
    else:
        for _ in frames_with_boxes():
            pass
    bar.close()
    seconds = time.monotonic() - t0
    with atomic_path(out) as tmp:
        tmp.write_text(json.dumps(results, indent=None) + "\n")
    per_class = ", ".join(f"{n} {k}" for n, k in zip(names, counts) if k) or "none"
    print(f"wrote {out}: {len(results)} boxes in {processed} frames of {source.width}x{source.height} px "
          f"({per_class}; score >= {score:g}; fish {body:g} px long ({origin}), network input {size[0]}x{size[1]} "
          f"px, frames {step} apart) at "
          f"{processed / max(seconds, 1e-9):.1f} frames/s{video_note}")
    return 0
