"""The reference of every task of `cbil report`: which recording, which frames, which scene, which split.

The table is ``cbil_taichi/scenes/references.toml`` (one ``[entry]`` per row of the report; the choice and
the measured order parameters are in docs/report.md). A reference is a segment ``frames = [a, b)`` of a
track file under the data folder (``--data DIR`` or the ``CBIL_DATA`` environment variable; without one,
or with a file missing, the report skips that entry's reference with one line). The segment's last ``test_fraction`` is the held-out
block, cut exactly as ``cbil train --reference`` cuts a whole file (``video.windows.split_windows``), so a
prior trained on the segment file that :func:`write_segment` writes never sees the held-out frames.

For the circling entries the direction matters to the latents (a clockwise mill mirrored is a
counterclockwise one): of the scene's tank symmetries only those that keep the recording's turning
sense (rotations) are used for the entry whose direction the recording shows, and only the mirror
images for the other direction. The five collective statistics do not change under either.

Run ``python -m cbil_taichi.report.references [--data DIR]`` to print the sliding-window order
parameters the choice was made from, or ``--write-segment ENTRY OUT.npy`` to cut a segment for training.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
from importlib import resources
from pathlib import Path

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from ..errors import UserError

DATA_ENV = "CBIL_DATA"
"""Environment variable naming the folder of the reference recordings when ``--data`` is not given."""


def data_folder(arg: str | None) -> Path | None:
    """The folder of the reference recordings: ``arg``, else ``$CBIL_DATA``, else None (no references)."""
    value = arg or os.environ.get(DATA_ENV)
    return Path(value) if value else None
DIRECTIONS = ("clockwise", "counterclockwise")


@dataclasses.dataclass(frozen=True)
class ReferenceSpec:
    """One row of references.toml (see the module notes)."""

    name: str
    task: str
    prior: str
    """Stem of the shipped priors: ``<prior>.npz`` and ``<prior>_<method>.npz`` in cbil_taichi/priors."""
    scene: str
    recording: str
    """Path of the track file relative to the data folder."""
    frames: tuple[int, int]
    fps: float
    test_fraction: float = 0.2
    direction: str | None = None
    rule_length_scale: float = 1.0
    """``length_scale`` of the rule controllers (their metre lengths are tuned on 1 m tuna)."""
    behaviour: str = ""

    def __post_init__(self):
        from ..config import TASKS

        where = f"references.toml [{self.name}]"
        if self.task not in TASKS:
            raise UserError(f"{where}: task '{self.task}' must be one of {', '.join(TASKS)}")
        a, b = (int(v) for v in self.frames)
        if not 0 <= a < b:
            raise UserError(f"{where}: frames {list(self.frames)} must be [start, end) with 0 <= start < end")
        object.__setattr__(self, "frames", (a, b))
        if not (self.fps > 0 and math.isfinite(self.fps)):
            raise UserError(f"{where}: fps {self.fps} must be a positive number")
        if not 0.0 < self.test_fraction < 1.0:
            raise UserError(f"{where}: test_fraction {self.test_fraction} must be in (0, 1)")
        if self.direction is not None and self.direction not in DIRECTIONS:
            raise UserError(f"{where}: direction '{self.direction}' must be one of {', '.join(DIRECTIONS)}")
        if self.task == "circling" and self.direction is None:
            raise UserError(f"{where}: a circling entry needs direction = clockwise or counterclockwise")

    def path(self, data: Path) -> Path:
        return Path(data) / self.recording

    def task_config(self):
        from ..config import TaskConfig

        return TaskConfig(name=self.task, **({"direction": self.direction} if self.direction else {}))


def load_table(file_name: str, text: str | None = None) -> dict:
    """One of the report's TOML tables beside the scenes (``file_name`` in cbil_taichi/scenes, or ``text``)."""
    if text is None:
        text = resources.files("cbil_taichi.scenes").joinpath(file_name).read_text()
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{file_name} is not valid TOML ({exc}); fix the syntax") from exc


def load_references(text: str | None = None) -> dict[str, ReferenceSpec]:
    """The entries of references.toml (or of ``text``), in file order."""
    data = load_table("references.toml", text)
    fields = {f.name for f in dataclasses.fields(ReferenceSpec)} - {"name"}
    out = {}
    for name, row in data.items():
        if not isinstance(row, dict):
            raise UserError(f"references.toml: '{name}' must be a table [{name}]")
        unknown = sorted(set(row) - fields)
        if unknown:
            raise UserError(f"references.toml [{name}]: unknown field(s) {', '.join(unknown)}")
        try:
            out[name] = ReferenceSpec(name=name, **{**row, "frames": tuple(row.get("frames", ()))})
        except TypeError as exc:
            raise UserError(f"references.toml [{name}]: {exc}") from None
    return out


# ------------------------------------------------------------------------ order parameters


def tank_area_px(scene) -> float:
    """Area of the scene's tank in recording pixels (a cylinder's bounding box holds its circle; a ring's
    less its inner wall's disc)."""
    x0, y0, x1, y1 = scene.tank_px
    if scene.cage.is_round:
        return math.pi * 0.25 * ((x1 - x0) * (y1 - y0) - scene.inner_diameter_px ** 2)
    return (x1 - x0) * (y1 - y0)


def signed_rotation(positions: np.ndarray, fps: float, centre=None) -> np.ndarray:
    """Per frame, mean over fish of (r x u) . Y, r the unit vector from ``centre`` ((x, y) of the tank in
    the tracks' pixels; default the group centroid) and u the heading, with 2D tracks lifted as the
    metrics lift them (track x -> world X, track y -> world Z): negative = clockwise, the simulator's
    convention (negative angular momentum about +Y)."""
    from ..metrics.collective import world_positions, smoothed_velocities

    pos = world_positions(positions)
    v = smoothed_velocities(pos, fps, 0.0)
    if centre is None:
        present = ~np.isnan(pos).any(axis=2)
        r = pos - np.nanmean(np.where(present[..., None], pos, np.nan), axis=1)[:, None, :]
    else:
        r = pos - np.array([centre[0], 0.0, centre[1]])
    with np.errstate(invalid="ignore", divide="ignore"):
        r /= np.linalg.norm(r[..., [0, 2]], axis=2, keepdims=True)
        u = v / np.linalg.norm(v[..., [0, 2]], axis=2, keepdims=True)
    m = r[..., 2] * u[..., 0] - r[..., 0] * u[..., 2]
    return np.nanmean(m, axis=1)


def grouping_index(positions: np.ndarray, area_px: float) -> np.ndarray:
    """Clark & Evans' aggregation index per frame: the mean nearest-neighbour distance over the one
    expected of as many fish spread at random over the tank, 0.5 sqrt(area / n) (1 = random, lower =
    grouped)."""
    from ..metrics import nearest_neighbour_distance

    nnd = nearest_neighbour_distance(positions, 1.0)
    n = np.isfinite(positions).all(axis=2).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.nanmean(nnd, axis=1) / (0.5 * np.sqrt(area_px / np.maximum(n, 1)))


def order_parameters(positions: np.ndarray, fps: float, scene) -> dict[str, np.ndarray]:
    """Per-frame polarisation, milling (about the centroid), signed rotation about the tank's centre
    and grouping index of pixel tracks of ``scene``'s recording."""
    from ..metrics import milling, polarisation

    return {"polarisation": polarisation(positions, fps, 1.0), "milling": milling(positions, fps, 1.0),
            "rotation": signed_rotation(positions - 0.5, fps, scene.tank_center_px),
            "grouping": grouping_index(positions, tank_area_px(scene))}


def window_table(positions: np.ndarray, fps: float, scene, window: int, step: int) -> list[dict]:
    """Means of :func:`order_parameters` over sliding windows of ``window`` frames every ``step``."""
    per_frame = order_parameters(positions, fps, scene)
    rows = []
    for a in range(0, max(1, len(positions) - window + 1), step):
        rows.append({"frames": (a, a + window),
                     **{k: float(np.nanmean(v[a:a + window])) for k, v in per_frame.items()}})
    return rows


# ------------------------------------------------------------------------ the reference of an entry


def load_segment(spec: ReferenceSpec, data: Path):
    """The entry's tracks (``Tracks``) cut to its frames, or a UserError naming a missing file."""
    from ..video.tracks import load_tracks

    if data is None:
        raise UserError(f"no folder of reference recordings (pass --data DIR or set {DATA_ENV})")
    path = spec.path(data)
    if not path.is_file():
        raise UserError(f"{path} not found")
    tracks = load_tracks(path, fps=spec.fps)
    a, b = spec.frames
    if b > tracks.num_frames:
        raise UserError(f"references.toml [{spec.name}]: frames {a}-{b} but {path} has {tracks.num_frames}")
    return dataclasses.replace(tracks, positions=tracks.positions[a:b])


def write_segment(spec: ReferenceSpec, data: Path, out: Path) -> Path:
    """Write the entry's segment as a plain ``[F, N, 2]`` pixel .npy (what ``cbil train --reference``
    takes; its rate is then the loader's default, 30 fps, which must be the entry's)."""
    from ..atomic import atomic_path
    from ..video.tracks import DEFAULT_NPY_FPS

    if abs(spec.fps - DEFAULT_NPY_FPS) > 1e-9:
        raise UserError(f"[{spec.name}] runs at {spec.fps} fps but a plain .npy is read at {DEFAULT_NPY_FPS}")
    seg = load_segment(spec, data)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out, suffix=".npy") as tmp:
        with open(tmp, "wb") as fh:
            np.save(fh, seg.positions)
    return out


def copy_parities(scene) -> np.ndarray:
    """+1 / -1 for each of ``symmetric_copies(clips, scene)``: whether it keeps or mirrors the sense of
    rotation (found by mapping three marked pixels about the tank's centre)."""
    from ..video.symmetry import symmetric_copies

    u0, v0, u1, v1 = scene.tank_image_box
    cu, cv = int(0.5 * (u0 + u1)), int(0.5 * (v0 + v1))
    marks = [(cv, cu), (cv, cu + 6), (cv + 3, cu)]  # (row, col), an asymmetric right triangle
    clips = np.zeros((3, 1, scene.res, scene.res), bool)
    for k, (r, c) in enumerate(marks):
        clips[k, 0, r, c] = True
    out = []
    for copy in symmetric_copies(clips, scene):
        pts = [np.argwhere(copy[k, 0])[0] for k in range(3)]
        (r0, c0), (r1, c1), (r2, c2) = pts
        out.append(np.sign((c1 - c0) * (r2 - r0) - (r1 - r0) * (c2 - c0)))
    return np.asarray(out, np.int64) * int(out[0])


@dataclasses.dataclass
class Reference:
    """What the report compares with: the held-out statistics and latents, and the training block."""

    spec: ReferenceSpec
    scene: object
    held_stats: dict
    train_stats: dict
    """The five statistics of the training block's tracks: the recording against its own held-out block."""
    held_z: np.ndarray
    train_z: np.ndarray
    train_transitions: np.ndarray
    boundary: int
    """First source frame of the held-out block, counted in the recording (not the segment)."""
    rotation: float
    """Mean signed rotation of the whole segment about the tank's centre (negative: clockwise)."""
    copies: int


def _drawn(spec: ReferenceSpec, data: Path, scene, drawn: dict | None):
    """The recording drawn in the scene up to the segment's end; ``drawn`` (the caller's, one report run's)
    keeps the last recording for the next entry that shares it."""
    from ..video.reference import draw_track_frames

    path = spec.path(data)
    key = (str(path.resolve()), scene, spec.fps)
    got = None if drawn is None else drawn.get(key)
    if got is None or len(got[0]) < spec.frames[1]:
        got = draw_track_frames(path, scene, fps=spec.fps, max_frames=spec.frames[1])
        if drawn is not None:
            drawn.clear()  # one recording at a time: a drawn 64 x 64 sequence is small, but not free
            drawn[key] = got
    return got


def build_reference(spec: ReferenceSpec, data: Path, mvae, stride: int = 1, scene=None,
                    drawn: dict | None = None) -> Reference:
    """Draw the entry's segment in its scene (or in ``scene``, a ReferenceScene), split it, encode its
    clips (under the symmetries that suit the entry) and measure its held-out and training statistics
    (positions in metres of the scene's world); ``drawn``: a dict the caller keeps across entries, so that
    entries of one recording draw it once."""
    from ..metrics import collective_statistics
    from ..video.clips import TEST, TRAIN
    from ..video.scene import load_scene
    from ..video.symmetry import symmetric_copies
    from ..video.windows import TARGET_FPS, resample_indices, split_windows

    scene = load_scene(spec.scene) if scene is None else scene
    seg = load_segment(spec, data)
    a, _ = spec.frames
    frames, rate = _drawn(spec, data, scene, drawn)
    frames = frames[a:spec.frames[1]]
    t = int(mvae.config.clip_shape[0])
    src = resample_indices(len(frames), rate, TARGET_FPS)
    starts, split = split_windows(src, t, int(stride), spec.test_fraction, num_source=len(frames))
    if not (split == TEST).any() or not (split == TRAIN).any():
        raise UserError(f"references.toml [{spec.name}]: frames {spec.frames} are too short for a training and a "
                        f"held-out block of {t}-frame clips")
    clips = frames[src[starts[:, None] + np.arange(t)[None, :]]]
    boundary = int(src[starts[split == TEST].min()])
    rotation = float(np.nanmean(signed_rotation(seg.positions - 0.5, seg.fps, scene.tank_center_px)))
    parity = copy_parities(scene)
    keep = np.ones(len(parity), bool)
    if spec.direction is not None:
        shown = "clockwise" if rotation < 0 else "counterclockwise"
        keep = parity == (1 if spec.direction == shown else -1)

    def encode(c):
        copies = [x for x, k in zip(symmetric_copies(c, scene), keep) if k]
        return mvae.encode(np.concatenate(copies).astype(np.float32))

    held_z = encode(clips[split == TEST])
    train_clips = clips[split == TRAIN]
    train_z = encode(train_clips)
    # consecutive non-overlapping pairs of the training block (the discriminator's transitions)
    tr_starts = starts[split == TRAIN]
    index = {int(s): i for i, s in enumerate(tr_starts)}
    pairs = [(i, index[int(s) + t]) for i, s in enumerate(tr_starts) if int(s) + t in index]
    n_train = len(train_clips)
    trans = np.zeros((0, 2 * train_z.shape[1]), np.float32)
    if pairs:
        p = np.asarray(pairs)
        per_copy = [train_z[k * n_train:(k + 1) * n_train] for k in range(len(train_z) // n_train)]
        trans = np.concatenate([np.concatenate([z[p[:, 0]], z[p[:, 1]]], axis=1) for z in per_copy])
    bl = scene.species_config.body_length
    held = collective_statistics(scene.px_to_world(seg.positions[boundary:] + 0.5), seg.fps, bl)
    train = collective_statistics(scene.px_to_world(seg.positions[:boundary] + 0.5), seg.fps, bl)
    return Reference(spec, scene, held, train, held_z, train_z, trans, a + boundary, rotation, int(keep.sum()))


def main(argv=None) -> int:
    import argparse

    from ..video.scene import load_scene

    ap = argparse.ArgumentParser(description="order parameters of the reference recordings over sliding windows")
    ap.add_argument("--data", default=None, help=f"folder of the recordings (default ${DATA_ENV})")
    ap.add_argument("--window", type=float, default=5.0, help="window, seconds")
    ap.add_argument("--write-segment", nargs=2, metavar=("ENTRY", "OUT.npy"), default=None)
    args = ap.parse_args(argv)
    data = data_folder(args.data)
    if data is None:
        raise SystemExit(f"error: no folder of reference recordings; pass --data DIR or set {DATA_ENV}")
    specs = load_references()
    if args.write_segment:
        name, out = args.write_segment
        if name not in specs:
            raise SystemExit(f"unknown entry {name}; known: {', '.join(specs)}")
        print(write_segment(specs[name], data, Path(out)))
        return 0
    seen = set()
    for spec in specs.values():
        if spec.recording in seen:
            continue
        seen.add(spec.recording)
        from ..video.tracks import load_tracks

        path = spec.path(data)
        if not path.is_file():
            print(f"{path}: not found, skipped")
            continue
        seg = load_tracks(path, fps=spec.fps)
        scene = load_scene(spec.scene)
        w = max(10, int(round(args.window * seg.fps)))
        print(f"{spec.recording} ({seg.num_frames} frames at {seg.fps:g} fps, scene {spec.scene}), "
              f"windows of {w} frames:")
        print("  frames    polarisation  milling  rotation  grouping")
        for row in window_table(seg.positions, seg.fps, scene, w, max(1, w // 5)):
            print(f"  {row['frames'][0]:>3}-{row['frames'][1]:<4}  {row['polarisation']:.3f}         "
                  f"{row['milling']:.3f}    {row['rotation']:+.3f}    {row['grouping']:.3f}")
        whole = order_parameters(seg.positions, seg.fps, scene)
        print("  whole     " + "  ".join(f"{k} {np.nanmean(v):+.3f}" for k, v in whole.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
