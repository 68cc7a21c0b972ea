"""What `cbil detect` reads: a video, one image, or a folder of images (frames in name order), and the clips of K
frames it cuts from them.

A clip for frame t is frames t - (K-1) s, ..., t with s = round(frame_interval_s x fps) (the dataset's spacing:
docs/detector.md); frames before the start repeat the first. Images are frames at ``fps`` (default: one frame
per frame interval, s = 1); a single image is a clip of one frame repeated, so it shows no motion.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from pathlib import Path
from typing import Callable, Iterator

import cv2
import numpy as np

from ..errors import UserError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


@dataclasses.dataclass(frozen=True)
class FrameSource:
    """A checked input: ``kind`` 'video' or 'images', its frame size, rate (None for images without --fps) and
    count (0 where a video does not say)."""

    path: Path
    kind: str
    width: int
    height: int
    fps: float | None
    frame_count: int
    files: tuple[Path, ...] = ()


def open_source(path: str | Path, fps: float | None = None) -> FrameSource:
    """Check ``path`` (a video file, an image or a folder of images) and say what it holds; UserError otherwise."""
    from ..video.io import probe_video

    path = Path(path)
    if path.is_dir():
        files = tuple(sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()))
        if not files:
            raise UserError(f"no images in {path} (looked for {', '.join(IMAGE_SUFFIXES)}); give a folder of frames, "
                            f"an image or a video")
    elif path.suffix.lower() in IMAGE_SUFFIXES:
        if not path.is_file():
            raise UserError(f"image {path} does not exist; check the path")
        files = (path,)
    else:
        info = probe_video(path)
        rate = fps or info.fps
        if not rate:
            raise UserError(f"{path} does not state its frame rate; pass it with --fps N")
        return FrameSource(path, "video", info.width, info.height, rate, info.frame_count)
    first = cv2.imread(str(files[0]), cv2.IMREAD_GRAYSCALE)
    if first is None:
        raise UserError(f"{files[0]} cannot be read as an image; give PNG or JPEG frames")
    return FrameSource(path, "images", first.shape[1], first.shape[0], fps, len(files), files)


def frame_step(frame_interval_s: float, fps: float | None) -> int:
    """s = round(frame_interval_s x fps), at least 1 (1 where the rate is unknown)."""
    return 1 if not fps else max(1, int(round(frame_interval_s * fps)))


def iter_frames(source: FrameSource, max_frames: int | None = None) -> Iterator[np.ndarray]:
    """uint8 [H, W] greyscale frames of ``source`` in order (UserError on an unreadable or mis-sized one)."""
    from ..video.io import iter_video

    if source.kind == "video":
        yield from iter_video(source.path, max_frames=max_frames)
        return
    for k, f in enumerate(source.files[:max_frames]):
        img = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise UserError(f"{f} cannot be read as an image; give PNG or JPEG frames")
        if img.shape != (source.height, source.width):
            raise UserError(f"{f} is {img.shape[1]}x{img.shape[0]} px, the first frame {source.width}x{source.height}: "
                            f"frames of one sequence must be of one size")
        yield img


def iter_clips(frames: Iterator[np.ndarray], k: int, step: int, every: int = 1,
               transform: Callable[[np.ndarray], np.ndarray] = lambda f: f
               ) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """(t, clip [K, h, w] of transformed frames, the untransformed frame t) for every ``every``-th frame t."""
    span = (k - 1) * step + 1
    recent: deque = deque(maxlen=span)
    first = None
    for t, frame in enumerate(frames):
        small = transform(frame)
        if first is None:
            first = small
        recent.append(small)
        if t % every:
            continue
        picks = [t - j * step for j in range(k - 1, -1, -1)]
        clip = [recent[len(recent) - 1 - (t - p)] if p >= 0 else first for p in picks]
        yield t, np.stack(clip), frame
