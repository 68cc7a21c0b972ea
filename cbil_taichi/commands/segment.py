"""`cbil segment`: a video of a fish school -> binary silhouette clips (a ClipSet .npz) and a contact sheet.

Two passes over the video, so long videos never sit in memory at full resolution: the first decodes every
frame, counts them and keeps an evenly spread sample for the background model; the second segments the
frames in chunks and keeps only their letterboxed ``--size`` masks. Then the masks are resampled to
30 fps, cut into 10-frame clips and split 4:1 into train and test by time (see cbil_taichi.video.windows).
Every check on the arguments and the video comes before anything is written, and nothing is left behind
on failure.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np

from ..cli_support import non_negative_int, number_type, positive_float, positive_int, prepare_output
from ..errors import UserError

HELP = "segment a video of a school into binary silhouette clips (.npz) for the MVAE"

CLIP_FRAMES = 10  # T of the paper
CHUNK = 32  # frames segmented at a time in the second pass
BACKGROUND_FRAMES = 50


_grey_levels = number_type(int, 1, 255, what="'auto' or a whole number of grey levels 1-255")
_fraction = number_type(float, 0.0, 1.0, high_open=True, what="a fraction >= 0 and < 1, such as 0.2")


def _threshold(text: str):
    return "auto" if text == "auto" else _grey_levels(text)


def parse_crop(text: str | None) -> tuple[int, int, int, int] | None:
    """'x0,y0,x1,y1' (pixels, x1/y1 exclusive) -> a tuple; a bad one is a UserError."""
    if text is None:
        return None
    parts = [p.strip() for p in text.split(",")]
    try:
        values = tuple(int(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 4:
        raise UserError(f"--crop '{text}' must be four whole numbers x0,y0,x1,y1 (pixels), e.g. --crop 100,50,900,650")
    x0, y0, x1, y1 = values
    if min(values) < 0 or x1 <= x0 or y1 <= y0:
        raise UserError(f"--crop {text}: need 0 <= x0 < x1 and 0 <= y0 < y1 (left,top,right,bottom in pixels)")
    return values


def add_arguments(parser) -> None:
    parser.add_argument("video", help="video file (.mp4, .avi, .mov, .mkv, .gif, ...) from a fixed camera")
    parser.add_argument("--out", required=True, help="clip set to write (.npz)")
    parser.add_argument("--size", type=positive_int, default=64, help="clip resolution, square (default 64)")
    parser.add_argument("--stride", type=positive_int, default=5, help="frames between clip starts (default 5)")
    parser.add_argument("--method", choices=("median", "mog2"), default="median",
                        help="background model: temporal median (default) or OpenCV MOG2")
    parser.add_argument("--crop", help="x0,y0,x1,y1: use only this rectangle of the frame (pixels)")
    parser.add_argument("--sheet", help="contact sheet to write (.png; default: <out>_sheet.png beside --out)")
    parser.add_argument("--max-frames", type=positive_int, help="use at most this many frames from the start")
    parser.add_argument("--fps", type=positive_float,
                        help="the video's frame rate, when the file's is wrong or missing")
    parser.add_argument("--threshold", type=_threshold, default="auto",
                        help="foreground threshold: 'auto' (Otsu with a noise floor, default) or grey levels 1-255")
    parser.add_argument("--min-area", type=non_negative_int, default=20,
                        help="drop blobs smaller than this many pixels (full resolution, default 20)")
    parser.add_argument("--polarity", choices=("both", "dark", "bright"), default="both",
                        help="fish darker or brighter than the background, or both (default)")
    parser.add_argument("--tank", choices=("none", "auto"), default="none",
                        help="'auto': ignore everything outside the tank's uniform floor (default none)")
    parser.add_argument("--resize-rule", choices=("any", "half"), default="any",
                        help="a clip pixel is foreground if any (default) or half of its footprint is")
    parser.add_argument("--test-fraction", type=_fraction, default=0.2,
                        help="last fraction of the video used for test clips (default 0.2)")


def _sample_frames(video: str, max_frames: int | None) -> tuple[np.ndarray, int]:
    """First pass: (evenly spread sample of at most 2 * BACKGROUND_FRAMES frames, number of frames)."""
    from ..video.io import iter_video

    sample, every, count = [], 1, 0
    for i, frame in enumerate(iter_video(video, max_frames=max_frames)):
        count += 1
        if i % every == 0:
            sample.append(frame)
            if len(sample) > 2 * BACKGROUND_FRAMES:
                sample, every = sample[::2], every * 2
    return np.stack(sample), count


def run(args) -> int:
    from ..video.contact_sheet import write_contact_sheet
    from ..video.io import iter_video, probe_video, require_frames
    from ..video.segment import BackgroundSegmenter, resize_keep_aspect
    from ..video.windows import windows_to_clipset

    # arguments first, before the video is decoded
    if Path(args.out).suffix.lower() != ".npz":
        raise UserError(f"--out {args.out}: a clip set is an .npz file; use e.g. --out clips.npz")
    crop = parse_crop(args.crop)
    sheet = Path(args.sheet) if args.sheet else Path(args.out).with_name(Path(args.out).stem + "_sheet.png")
    if sheet.suffix.lower() != ".png":
        raise UserError(f"--sheet {sheet}: a contact sheet is a .png file")
    if sheet.resolve() == Path(args.out).resolve():
        raise UserError("--sheet and --out name the same file; give them different names")

    for path in (Path(args.out), sheet):  # an unwritable existing folder fails now, not after decoding
        if path.parent.is_dir():
            prepare_output(str(path), [path.suffix.lower()])

    info = probe_video(args.video)
    fps = args.fps or info.fps
    if not fps:
        raise UserError(f"{args.video} does not state its frame rate; pass it with --fps N")
    if crop and info.width and info.height and (crop[2] > info.width or crop[3] > info.height):
        raise UserError(f"--crop {args.crop} reaches outside the {info.width}x{info.height} frame; "
                        f"use x1 <= {info.width} and y1 <= {info.height}")
    segmenter = BackgroundSegmenter(method=args.method, threshold=args.threshold, min_area_px=args.min_area,
                                    crop=crop, tank_mask=None if args.tank == "none" else "auto",
                                    polarity=args.polarity, background_frames=BACKGROUND_FRAMES)

    sample, count = _sample_frames(args.video, args.max_frames)
    require_frames(count, CLIP_FRAMES, str(args.video))
    segmenter.fit(sample)
    del sample

    small, fg_pixels, all_pixels, chunk = [], 0, 0, []

    def flush():
        nonlocal fg_pixels, all_pixels
        masks = segmenter.apply(np.stack(chunk))
        fg_pixels += int(masks.sum())
        all_pixels += masks.size
        small.append(resize_keep_aspect(masks, args.size, args.resize_rule))
        chunk.clear()

    from ..progress import progress_bar

    bar = progress_bar(count, enabled=not args.quiet, unit="frame", desc="segment")
    for frame in iter_video(args.video, max_frames=args.max_frames):
        chunk.append(frame)
        bar.update(1)
        if len(chunk) == CHUNK:
            flush()
    if chunk:
        flush()
    bar.close()
    masks = np.concatenate(small)
    if fg_pixels == 0:
        lower = max(1, int(segmenter.threshold_ // 2))
        hint = "lower --threshold" if args.threshold != "auto" else f"try --threshold {lower}"
        raise UserError(f"no foreground found in {args.video} (threshold {segmenter.threshold_:.0f}): nothing moves "
                        f"against the background; {hint}, --min-area 0, or another --method")
    if not masks.any():
        raise UserError(f"the foreground of {args.video} vanishes at {args.size}x{args.size}; use --resize-rule any "
                        f"or a larger --size")

    clips = windows_to_clipset(masks, fps, Path(args.video).name, T=CLIP_FRAMES, stride=args.stride,
                               test_fraction=args.test_fraction)
    out = prepare_output(args.out, [".npz"])
    prepare_output(str(sheet), [".png"])
    existed = {p: p.exists() for p in (out, sheet)}
    try:
        clips.save(out)
        pick = np.unique(np.linspace(0, clips.num_clips - 1, min(5, clips.num_clips)).round().astype(int))
        write_contact_sheet(sheet, clips.clips[pick], columns=CLIP_FRAMES, max_frames=5 * CLIP_FRAMES)
    except BaseException:
        for path, was in existed.items():
            if not was:
                with contextlib.suppress(OSError):
                    path.unlink()
        raise

    train, test = int((clips.split == 0).sum()), int((clips.split == 1).sum())
    print(f"wrote {out}: {clips.num_clips} clips ({train} train, {test} test) of {CLIP_FRAMES} frames at "
          f"{args.size}x{args.size}, {clips.fps:g} fps, from {count} frames at {fps:g} fps "
          f"({info.width}x{info.height}{' cropped to ' + args.crop if crop else ''})")
    print(f"foreground: {100.0 * fg_pixels / max(all_pixels, 1):.2f}% of pixels at full resolution, "
          f"{100.0 * clips.clips.mean():.2f}% in the clips (threshold {segmenter.threshold_:.0f}, "
          f"method {args.method})")
    print(f"wrote {sheet}: contact sheet of {len(pick)} clips (one per row)")
    return 0
