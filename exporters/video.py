"""The one video writer of the project: frames (uint8 BGR, as OpenCV draws them) to an H.264 .mp4.

H.264 in an .mp4 with yuv420p pixels and the index at the front (``+faststart``) is what browsers, players
and editors open. The encoder is the ffmpeg that the ``imageio-ffmpeg`` wheel ships, so nothing is needed
from the system. Where it cannot run, :func:`write_video` writes the frames as numbered PNGs into a folder
beside the asked-for file instead and says so in the :class:`VideoResult`.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import cv2
import numpy as np

from cbil_taichi.atomic import atomic_path
from cbil_taichi.errors import UserError

CODEC = "libx264"


@dataclass(frozen=True)
class VideoResult:
    """What :func:`write_video` wrote: the .mp4, or a folder of PNG frames with the reason."""

    path: Path
    fallback_reason: str | None = None


def write_video(path: str | os.PathLike, frames: Iterable[np.ndarray], fps: float, size: tuple[int, int]) -> VideoResult:
    """Encode ``frames`` (each uint8 [height, width, 3], BGR) at ``fps`` into the H.264 file ``path``
    (``size`` = (width, height), both even), atomically; see the module notes for the fallback."""
    path = Path(path)
    if path.suffix.lower() != ".mp4":
        raise UserError(f"video {path}: use a .mp4 file name")
    width, height = size
    if width % 2 or height % 2:
        raise ValueError(f"H.264 needs an even frame size, got {width} x {height}")
    frames = iter(frames)
    try:
        import imageio_ffmpeg

        imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError) as exc:
        return _png_frames(path, frames, f"no H.264 encoder ({type(exc).__name__}: {exc})")
    with atomic_path(path) as tmp:
        writer = imageio_ffmpeg.write_frames(str(tmp), (width, height), fps=float(fps), codec=CODEC,
                                             pix_fmt_in="rgb24", pix_fmt_out="yuv420p", macro_block_size=2,
                                             ffmpeg_log_level="error", output_params=["-movflags", "+faststart"])
        writer.send(None)
        try:
            for frame in frames:
                writer.send(np.ascontiguousarray(frame[..., ::-1]))
        finally:
            writer.close()
    return VideoResult(path)


def _png_frames(path: Path, frames, reason: str) -> VideoResult:
    """The frames as ``<stem>_frames/frame_00000.png`` ...; the folder is complete or absent."""
    folder = path.with_name(path.stem + "_frames")
    tmp = folder.with_name(folder.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        for k, frame in enumerate(frames):
            if not cv2.imwrite(str(tmp / f"frame_{k:05d}.png"), frame):
                raise UserError(f"could not write the preview frames into {folder}; check the folder")
        shutil.rmtree(folder, ignore_errors=True)
        tmp.rename(folder)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return VideoResult(folder, reason)
