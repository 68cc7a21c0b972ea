"""Reference clips: a recording (a video, or a track file drawn) as clips of its scene's framing.

* a **video** is segmented (:class:`~cbil_taichi.video.segment.BackgroundSegmenter` with its defaults, fitted on
  frames spread over the video, as ``cbil segment`` does) and letterboxed; its frame size must be the scene's
  ``frame_size``;
* a **track file** in pixels of that frame is mapped into the world (recording pixel -> metres by
  ``species.body_length / body_length_px`` about the tank centre) and drawn by the scene renderer
  (:mod:`cbil_taichi.render.scene_renderer`), each fish moved back to put its silhouette's centroid on the
  tracked point;
* both are resampled to 30 fps and cut into clips, the last ``test_fraction`` of the time held out
  (:func:`reference_windows`). A simulated school is drawn by the same renderer and camera.

The scene itself (framing, tank, species, splits): :mod:`cbil_taichi.video.scene`.
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

import numpy as np

from ..errors import UserError
from ..render.scene_renderer import RendererPool, silhouette_centroid_bl
from .clips import ClipSet
from .scene import ReferenceScene
from .windows import TARGET_FPS, resample_indices, split_windows

VIDEO_SUFFIXES = (".mp4", ".avi", ".gif", ".mov", ".mkv", ".m4v", ".webm")
TRACK_SUFFIXES = (".npy", ".txt", ".csv", ".mat")
BACKGROUND_FRAMES = 50
CHUNK = 32
TRACK_RENDERERS = RendererPool()
"""The renderers :func:`draw_tracks` draws with (this module owns them; see :class:`RendererPool`)."""


@dataclasses.dataclass(frozen=True)
class ReferenceWindows:
    """Clips of one reference in a scene's framing, with where each clip came from.

    ``clips`` is the :class:`ClipSet` (train clips first, then test clips, each block in time order);
    ``starts`` [N] the index of each clip's first frame in the 30 fps sequence; ``source_starts`` [N] the
    recording's frame shown there; ``frames`` bool [F, res, res] the whole letterboxed sequence at the
    recording's ``fps`` (before resampling); ``kind`` 'video' or 'tracks'.
    """

    clips: ClipSet
    starts: np.ndarray
    source_starts: np.ndarray
    frames: np.ndarray
    fps: float
    kind: str

    def consecutive_pairs(self) -> np.ndarray:
        """int [P, 2]: clip indices (i, j) where clip j starts the frame after clip i ends, in one split block
        (pairs of consecutive non-overlapping clips, as the discriminator sees them)."""
        t = self.clips.frames_per_clip
        pairs = []
        for i in range(self.clips.num_clips):
            j = np.flatnonzero((self.starts == self.starts[i] + t) & (self.clips.split == self.clips.split[i]))
            if len(j):
                pairs.append((i, int(j[0])))
        return np.asarray(pairs, np.int64).reshape(-1, 2)


def _kind_of(path: Path) -> str:
    ext = path.suffix.lower()
    if ext in VIDEO_SUFFIXES:
        return "video"
    if ext in TRACK_SUFFIXES:
        return "tracks"
    raise UserError(f"{path}: unknown reference format '{ext or path.name}'; give a video "
                    f"({', '.join(VIDEO_SUFFIXES)}) or a track file ({', '.join(TRACK_SUFFIXES)})")


def segment_video_frames(path: str | os.PathLike, scene: ReferenceScene, fps: float | None = None,
                         max_frames: int | None = None) -> tuple[np.ndarray, float]:
    """A video -> (bool [F, res, res] letterboxed silhouettes, fps), streamed like ``cbil segment`` (the
    background is fitted on up to 100 frames spread over the video, or its first ``max_frames``)."""
    from .io import iter_video, probe_video
    from .segment import BackgroundSegmenter, resize_keep_aspect

    info = probe_video(path)
    rate = float(fps) if fps is not None else info.fps
    if not (rate and rate > 0):
        raise UserError(f"{path} does not state its frame rate; pass fps=")
    if (info.width, info.height) != scene.frame_size:
        w, h = scene.frame_size
        raise UserError(f"{path} is {info.width}x{info.height} but scene '{scene.name}' frames a {w}x{h} "
                        f"recording; use a scene made for this video (its frame_size and tank_px)")
    sample, every, count = [], 1, 0
    for i, frame in enumerate(iter_video(path, max_frames=max_frames)):
        count += 1
        if i % every == 0:
            sample.append(frame)
            if len(sample) > 2 * BACKGROUND_FRAMES:
                sample, every = sample[::2], every * 2
    if count == 0:  # pragma: no cover - iter_video raises first
        raise UserError(f"{path} has no frames; give a video with at least one clip of frames")
    segmenter = BackgroundSegmenter(background_frames=BACKGROUND_FRAMES).fit(np.stack(sample))
    del sample
    out, chunk, fg = [], [], 0

    def flush():
        nonlocal fg
        masks = segmenter.apply(np.stack(chunk))
        fg += int(masks.sum())
        out.append(resize_keep_aspect(masks, scene.res, "any"))
        chunk.clear()

    for frame in iter_video(path, max_frames=max_frames):
        chunk.append(frame)
        if len(chunk) == CHUNK:
            flush()
    if chunk:
        flush()
    if fg == 0:
        raise UserError(f"no foreground found in {path} (threshold {segmenter.threshold_:.0f}): nothing moves "
                        f"against its background; give a video of moving fish from a fixed camera")
    return np.concatenate(out), rate


def draw_track_frames(path: str | os.PathLike, scene: ReferenceScene, fps: float | None = None,
                      max_frames: int | None = None) -> tuple[np.ndarray, float]:
    """A track file -> (bool [F, res, res] drawn in the scene's framing, fps).

    Pixel tracks (idtracker.ai .npy, detection .csv) are positions in the recording's frame: they become world
    points through :meth:`ReferenceScene.px_to_world` (pixel centres, so index + 0.5) and are drawn with the
    scene renderer; metre tracks (.mat) are taken as world points of the scene as they are. The body length
    is the file's (pixels or metres), else the scene's ``body_length_px``.
    """
    from .tracks import load_tracks

    tracks = load_tracks(path, **({"fps": float(fps)} if fps is not None else {}))
    if max_frames is not None:
        tracks = dataclasses.replace(tracks, positions=tracks.positions[:max_frames])
    return draw_tracks(tracks, scene, str(path)), tracks.fps


def draw_tracks(tracks, scene: ReferenceScene, what: str = "tracks") -> np.ndarray:
    """:class:`~cbil_taichi.video.tracks.Tracks` -> bool [F, res, res] drawn in the scene's framing, one frame
    per track frame (see :func:`draw_track_frames`; ``what`` names them in errors)."""
    from ..rigs.skinning import quat_to_matrix
    from ..render.tracks import track_poses

    path = what
    if tracks.num_frames == 0 or not tracks.valid.any():
        raise UserError(f"{path} holds no tracked positions; give a track file with at least one clip of frames")
    if tracks.units == "px":
        if tracks.dims != 2:
            raise UserError(f"{path}: pixel tracks must be 2D (x, y), got {tracks.dims} coordinates")
        positions = scene.px_to_world(tracks.positions + 0.5)
        bl_px = tracks.body_length if math.isfinite(tracks.body_length) else scene.body_length_px
        body = bl_px * scene.metres_per_px
    else:
        positions = tracks.positions
        body = tracks.body_length if math.isfinite(tracks.body_length) else scene.species_config.body_length
    renderer = TRACK_RENDERERS.for_scene(scene, tracks.num_tracks)
    poses = track_poses(positions, tracks.fps, body)
    # the tracked point is the blob's centroid; the renderer's fish position is the body centre
    head = quat_to_matrix(poses["quats"])[..., 0, :]  # the body +X axis in the world
    shift = silhouette_centroid_bl(scene.rig_params) * poses["body_lengths"][None, :, None]
    frames = renderer.render_sequence(poses["positions"] - shift * head, poses["quats"], poses["body_lengths"],
                                      phases=poses["phases"], turn_rates=poses["turn_rates"], valid=poses["valid"],
                                      speeds=poses["speeds"])
    if not frames.any():
        raise UserError(f"{path}: no fish of these tracks lands in scene '{scene.name}' (zero foreground); "
                        f"are they in the pixels of its {scene.frame_size[0]}x{scene.frame_size[1]} recording?")
    return frames


def reference_windows(path: str | os.PathLike, scene: ReferenceScene, T: int = 10, stride: int = 10,
                      test_fraction: float = 0.2, fps: float | None = None,
                      clip_shape: tuple[int, int, int] | None = None,
                      max_frames: int | None = None) -> ReferenceWindows:
    """Clips of a video or track file in the scene's framing, with each clip's start frame.

    Frames are resampled to 30 fps and cut into clips of ``T`` frames every ``stride`` frames inside two
    contiguous time blocks (the last ``test_fraction`` of the recording is the test block), exactly as
    :func:`cbil_taichi.video.windows.windows_to_clipset` does; ``stride = T`` gives non-overlapping,
    consecutive clips. ``fps`` overrides the file's frame rate (idtracker.ai's test_B trajectories say 28 where
    the video runs at 28.07 fps: pass 28.07 to pair their frames with the video's). ``clip_shape`` (an MVAE's
    (T, H, W)) is checked against the clips; ``max_frames`` uses only the recording's first frames. Every bad
    input is a one-line UserError.
    """
    path = Path(path)
    if not path.exists():
        raise UserError(f"reference {path} does not exist; check the path")
    if not path.is_file():
        raise UserError(f"reference {path} is not a file; give a video or a track file")
    kind = _kind_of(path)
    if isinstance(T, bool) or not isinstance(T, (int, np.integer)) or T < 1:
        raise UserError(f"T = {T!r}: a clip needs a whole number of frames >= 1, such as 10")
    if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
        raise UserError(f"stride = {stride!r}: use a whole number of frames >= 1, such as {T}")
    if not 0.0 <= float(test_fraction) < 1.0:
        raise UserError(f"test_fraction = {test_fraction}: use a fraction >= 0 and < 1, such as 0.2")
    if clip_shape is not None and tuple(int(v) for v in clip_shape) != (int(T), scene.res, scene.res):
        raise UserError(f"scene '{scene.name}' makes clips of {(int(T), scene.res, scene.res)} (T, H, W) but "
                        f"{tuple(clip_shape)} are wanted; use T = {clip_shape[0]} and a scene with res = "
                        f"{clip_shape[1]}")
    if max_frames is not None and (isinstance(max_frames, bool) or not isinstance(max_frames, (int, np.integer))
                                   or max_frames < 1):
        raise UserError(f"max_frames = {max_frames!r}: use a whole number of frames >= 1 or None for all")
    if fps is None and scene.fps:
        fps = scene.fps
    if kind == "video":
        frames, rate = segment_video_frames(path, scene, fps, max_frames)
    else:
        frames, rate = draw_track_frames(path, scene, fps, max_frames)
    from .io import require_frames

    require_frames(len(frames), int(T), str(path))
    src = resample_indices(len(frames), rate, TARGET_FPS)
    require_frames(len(src), int(T), f"{path} at {TARGET_FPS:g} fps")
    starts, split = split_windows(src, int(T), int(stride), float(test_fraction), num_source=len(frames))
    if len(starts) == 0:
        raise UserError(f"{path}: no clip of {T} frames fits in its time blocks; give a longer recording or "
                        f"a smaller test_fraction")
    index = src[starts[:, None] + np.arange(int(T))[None, :]]
    clips = ClipSet(frames[index].astype(bool), split, np.array([path.name] * len(starts), dtype=np.str_),
                    float(TARGET_FPS))
    return ReferenceWindows(clips, starts.astype(np.int64), src[starts].astype(np.int64), frames, float(rate), kind)


def reference_clips(path: str | os.PathLike, scene: ReferenceScene, T: int = 10, stride: int = 10,
                    test_fraction: float = 0.2, fps: float | None = None,
                    clip_shape: tuple[int, int, int] | None = None, max_frames: int | None = None) -> ClipSet:
    """The :class:`ClipSet` of :func:`reference_windows` (use that for each clip's start frame)."""
    return reference_windows(path, scene, T, stride, test_fraction, fps, clip_shape, max_frames).clips
