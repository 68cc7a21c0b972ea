"""Reference scenes: the recording's framing and the simulated world filmed like it.

CBIL's discriminator compares MVAE latents of rendered simulated clips with latents of segmented real clips.
That only measures motion when both kinds of clip look alike: same tank in the same pixels, same fish size and
silhouette thickness, same number of fish. A :class:`ReferenceScene` pins that down for one recording:

* the recording's frame (``frame_size``, the video's width x height in pixels), the tank's inner box in it
  (``tank_px``) and the fish's body length in it (``body_length_px``);
* the simulated world: ``species`` (a built-in or a .toml), ``cage`` (centred on x = z = 0, as always) and
  ``fish`` per environment;
* the clip resolution ``res`` and how fish are drawn (``supersample``, ``grow_px``, ``min_width_px``, ``rig``);
* for track recordings, the frame rate, gaps, estimated positions and the train / validation / test splits.

Every clip of the scene, real or rendered, is the recording's frame letterboxed into ``res x res`` exactly as
:func:`cbil_taichi.video.segment.resize_keep_aspect` does it (:attr:`ReferenceScene.letterbox`). How the
references are turned into clips: :mod:`cbil_taichi.video.reference`; how a school is drawn in the scene:
:mod:`cbil_taichi.render.scene_renderer`; the tank's symmetries: :mod:`cbil_taichi.video.symmetry`.

Built-in scenes are the TOML files of ``cbil_taichi/scenes`` (:func:`builtin_scenes`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..config import CageConfig, SpeciesConfig, load_species, read_toml
from ..errors import UserError
from .segment import letterbox_geometry

SYMMETRIES = ("none", "mirror", "d4")
CAGE_TOLERANCE = 0.05
"""Largest relative difference allowed between the cage's size in body lengths and the tank's in tank_px."""


@dataclasses.dataclass(frozen=True)
class ReferenceScene:
    """A recording's framing and the simulated world that is filmed like it (see the module notes).

    Pixel coordinates are the recording's, x to the right, y down, pixel-edge convention (pixel column i
    spans [i, i + 1)); ``tank_px`` is the inner box of the tank (for a round tank, its bounding box).
    """

    name: str
    species: str
    """Built-in species name (or a species .toml path)."""
    cage: CageConfig
    """The simulated tank; its horizontal size in body lengths must match ``tank_px / body_length_px``."""
    fish: int
    """Fish per environment (the recording's count)."""
    frame_size: tuple[int, int]
    """(width, height) of the recording's frames, pixels."""
    tank_px: tuple[float, float, float, float]
    """(x0, y0, x1, y1): the tank's inner box in the recording, pixels (x1, y1 exclusive edges)."""
    body_length_px: float
    """One body length in the recording's pixels."""
    res: int = 64
    """Clip resolution (square)."""
    supersample: int = 8
    """Sub-pixels per output pixel and axis of the scene renderer (1 = point sampling at ``res``)."""
    grow_px: float = 0.0
    """A clip pixel is fish when a fish meets its square grown by this many clip pixels on each side (see
    :class:`~cbil_taichi.render.supersample.SupersampledRenderer`)."""
    min_width_px: float = 0.0
    """Thinnest drawn body part, in the recording's pixels (segmentation blurs and closes blobs, so thin tails
    come out a few pixels wide); the renderer never goes below one of its own sub-pixels."""
    rig: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    """Overrides of the species' rig (FishRigParams fields) for the silhouettes of this scene only: the
    look of the segmented blobs, not anatomy (the species' rig stays what the USD export uses)."""
    symmetry: str = "none"
    """The tank's symmetries that imitation may apply to reference clips (about the tank's centre):
    'none', 'mirror' (left-right and up-down flips) or 'd4' (a square tank: flips and quarter turns).
    A school swimming in one corner of a square tank is as real in any other: a short recording
    whose fish kept to one part of the tank then does not teach a prior that part."""
    origin_px: tuple[float, float] = (0.0, 0.0)
    """Track-only recordings: the camera pixel that is this scene's pixel (0, 0); track positions are moved by
    minus this on loading, so that ``frame_size`` can be the tracks' bounding box plus a margin."""
    fps: float = 0.0
    """The recording's frame rate where its files do not state one (idTracker text files); 0: the files' own."""
    inner_diameter_px: float = 0.0
    """A ring tank's inner wall diameter, pixels (0 for other tanks); the cage's inner_width must match it."""
    fit_centre: bool = False
    """Fit each track file's ring centre (:func:`cbil_taichi.video.arena.fit_ring`) and shift its tracks so that
    it lies on the tank's centre (the camera or the tank moved a few pixels between trials)."""
    max_gap_s: float = 0.5
    """Track gaps up to this long are interpolated; a longer gap of any fish splits the recording there."""
    estimated: str = "keep"
    """What to do with positions the tracker estimated during occlusions: 'keep' or 'drop' (as gaps)."""
    train: tuple[str, ...] = ()
    """Reference files (names) that training and MVAE fits may use; empty: any."""
    validation: tuple[str, ...] = ()
    """Files held out for choosing settings (never trained on)."""
    test: tuple[str, ...] = ()
    """Files held out for the final comparison (never trained on, used once)."""
    description: str = ""

    def __post_init__(self):
        def bad(field: str, why: str):
            raise ValueError(f"scene '{self.name}': {field} = {getattr(self, field)!r} {why}")

        if self.symmetry not in SYMMETRIES:
            bad("symmetry", f"must be one of {', '.join(SYMMETRIES)}")
        origin = tuple(self.origin_px)
        if len(origin) != 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                                       for v in origin):
            bad("origin_px", "must be two numbers (x, y) in the camera's pixels")
        object.__setattr__(self, "origin_px", (float(origin[0]), float(origin[1])))
        if isinstance(self.fps, bool) or not isinstance(self.fps, (int, float)) or not (0 <= self.fps <= 10_000):
            bad("fps", "must be a frame rate in frames per second (0: the files' own)")
        if isinstance(self.max_gap_s, bool) or not isinstance(self.max_gap_s, (int, float)) \
                or not (0 <= self.max_gap_s <= 60):
            bad("max_gap_s", "must be a number of seconds in [0, 60]")
        if self.estimated not in ("keep", "drop"):
            bad("estimated", "must be 'keep' or 'drop'")
        if not isinstance(self.fit_centre, bool):
            bad("fit_centre", "must be true or false")
        for field in ("train", "validation", "test"):
            names = tuple(getattr(self, field))
            if not all(isinstance(n, str) and n for n in names):
                bad(field, "must be a list of file names")
            object.__setattr__(self, field, names)
        from .track_reference import parse_block

        blocks = [(split, *parse_block(e)) for split in ("train", "validation", "test") for e in getattr(self, split)]
        for i, (s1, n1, a1, b1) in enumerate(blocks):
            for s2, n2, a2, b2 in blocks[i + 1:]:
                if n1 == n2 and a1 < (b2 if b2 is not None else math.inf) and a2 < (b1 if b1 is not None else math.inf):
                    raise ValueError(f"scene '{self.name}': {n1} frames {a2}-{b1 if b1 is not None else 'end'} are "
                                     f"in two splits ({s1}, {s2}); each frame belongs to one split")

        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"scene name must be a non-empty string, got {self.name!r}")
        if not isinstance(self.species, str) or not self.species:
            bad("species", "must name a built-in species or a .toml file")
        try:
            species = load_species(self.species)
        except UserError as exc:
            raise ValueError(f"scene '{self.name}': species: {exc}") from None
        if not isinstance(self.cage, CageConfig):  # a CageConfig validated itself when it was made
            bad("cage", "must be a cbil_taichi.config.CageConfig")
        if isinstance(self.fish, bool) or not isinstance(self.fish, (int, np.integer)) or not 1 <= self.fish <= 10_000:
            bad("fish", "must be a whole number in [1, 10000]")
        if isinstance(self.res, bool) or not isinstance(self.res, (int, np.integer)) or not 8 <= self.res <= 1024:
            bad("res", "must be a whole number in [8, 1024]")
        if isinstance(self.supersample, bool) or not isinstance(self.supersample, (int, np.integer)) \
                or not 1 <= self.supersample <= 32:
            bad("supersample", "must be a whole number in [1, 32]")
        if isinstance(self.grow_px, bool) or not isinstance(self.grow_px, (int, float)) \
                or not (math.isfinite(self.grow_px) and 0.0 <= self.grow_px <= 1.0):
            bad("grow_px", "must be a number of clip pixels in [0, 1]")
        size = tuple(self.frame_size)
        if len(size) != 2 or not all(isinstance(v, (int, np.integer)) and 1 <= v <= 100_000 for v in size):
            bad("frame_size", "must be two whole numbers (width, height) in pixels")
        object.__setattr__(self, "frame_size", (int(size[0]), int(size[1])))
        box = tuple(float(v) for v in self.tank_px) if len(tuple(self.tank_px)) == 4 else ()
        if len(box) != 4 or not all(math.isfinite(v) for v in box):
            bad("tank_px", "must be four numbers x0, y0, x1, y1 in pixels")
        x0, y0, x1, y1 = box
        w, h = self.frame_size
        if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
            bad("tank_px", f"must satisfy 0 <= x0 < x1 <= {w} and 0 <= y0 < y1 <= {h} (inside frame_size)")
        object.__setattr__(self, "tank_px", box)
        if isinstance(self.body_length_px, bool) or not isinstance(self.body_length_px, (int, float)) \
                or not (math.isfinite(self.body_length_px) and self.body_length_px > 0):
            bad("body_length_px", "must be a positive number of pixels")
        object.__setattr__(self, "body_length_px", float(self.body_length_px))
        if isinstance(self.min_width_px, bool) or not isinstance(self.min_width_px, (int, float)) \
                or not (math.isfinite(self.min_width_px) and 0 <= self.min_width_px <= self.body_length_px):
            bad("min_width_px", f"must be a number of pixels in [0, body_length_px = {self.body_length_px}]")
        if not isinstance(self.rig, Mapping):
            bad("rig", "must be a table of FishRigParams fields")
        try:
            self.rig_params
        except (TypeError, ValueError) as exc:
            raise ValueError(f"scene '{self.name}': rig: {exc}") from None
        # the cage must be the tank: its size in body lengths against the tank box's
        tank_bl = ((x1 - x0) / self.body_length_px, (y1 - y0) / self.body_length_px)
        hx, _, hz = self.cage.half_extents
        cage_bl = (2 * hx / species.body_length, 2 * hz / species.body_length)
        checks = [("x (cage width)", tank_bl[0], cage_bl[0]), ("z (cage length)", tank_bl[1], cage_bl[1])]
        if self.cage.shape == "ring" or self.inner_diameter_px:
            if self.cage.shape != "ring":
                bad("inner_diameter_px", "is for a ring cage only (cage shape = 'ring')")
            checks.append(("the inner wall (cage inner_width)", self.inner_diameter_px / self.body_length_px,
                           self.cage.inner_width / species.body_length))
        for axis, t, c in checks:
            if not abs(c - t) <= CAGE_TOLERANCE * t:
                raise ValueError(f"scene '{self.name}': cage: along {axis} the cage is {c:.2f} body lengths "
                                 f"but the recording's tank spans {t:.2f} (tank_px, inner_diameter_px over "
                                 f"body_length_px = {self.body_length_px} px); make them agree within "
                                 f"{100 * CAGE_TOLERANCE:.0f} %")

    # -------------------------------------------------------------------- derived
    @functools.cached_property
    def species_config(self) -> SpeciesConfig:
        """The scene's species, read once per scene (its body length sets every pixel-to-metre map)."""
        return load_species(self.species)

    @property
    def rig_params(self):
        """The silhouette rig: the species' ``[rig]`` with the scene's ``rig`` overrides on top."""
        from ..rigs.fish import FishRigParams

        return FishRigParams(**{**dict(self.species_config.rig), **dict(self.rig)})

    def __hash__(self):
        return hash((self.name, self.species, self.cage, self.fish, self.frame_size, self.tank_px,
                     self.body_length_px, self.res, self.supersample, self.grow_px, self.min_width_px,
                     tuple(sorted(self.rig.items())), self.symmetry, self.fps, self.inner_diameter_px,
                     self.fit_centre, self.max_gap_s, self.estimated, self.train, self.validation, self.test,
                     self.origin_px))

    @property
    def metres_per_px(self) -> float:
        """Metres of the simulated world per pixel of the recording."""
        return float(self.species_config.body_length) / self.body_length_px

    @property
    def tank_center_px(self) -> tuple[float, float]:
        """(x, y) of the tank's centre in the recording (pixel-edge coordinates): the world's x = z = 0."""
        x0, y0, x1, y1 = self.tank_px
        return 0.5 * (x0 + x1), 0.5 * (y0 + y1)

    @property
    def letterbox(self) -> tuple[float, float, int, int]:
        """(sx, sy, x_offset, y_offset): recording pixel (x, y) lands at (x sx + x_off, y sy + y_off) in a clip
        (``resize_keep_aspect`` resizes to the rounded size, so x and y scale by new_w / w and new_h / h)."""
        w, h = self.frame_size
        _, ox, oy, new_w, new_h = letterbox_geometry(h, w, self.res)
        return new_w / w, new_h / h, ox, oy

    @property
    def fish_px(self) -> float:
        """One body length in clip pixels (along x)."""
        return self.body_length_px * self.letterbox[0]

    def px_to_image(self, xy) -> np.ndarray:
        """Recording pixel-edge coordinates [..., 2] -> clip pixel coordinates (u, v) [..., 2]."""
        sx, sy, ox, oy = self.letterbox
        xy = np.asarray(xy, np.float64)
        return np.stack([xy[..., 0] * sx + ox, xy[..., 1] * sy + oy], axis=-1)

    def px_to_world(self, xy, y: float | None = None) -> np.ndarray:
        """Recording pixel-edge coordinates [..., 2] -> world points [..., 3] at height ``y`` (default: the
        species' preferred depth, inside the cage)."""
        xy = np.asarray(xy, np.float64)
        cx, cy = self.tank_center_px
        if y is None:
            y = -min(self.species_config.preferred_depth, 0.5 * self.cage.depth)
        m = self.metres_per_px
        return np.stack([(xy[..., 0] - cx) * m, np.full(xy.shape[:-1], float(y)), (xy[..., 1] - cy) * m], axis=-1)

    def world_to_px(self, points) -> np.ndarray:
        """World points [..., 3] -> recording pixel coordinates [..., 2] of a track file (pixel index, the
        inverse of ``px_to_world(xy + 0.5)``): how a simulated school is written as tracks of the recording."""
        points = np.asarray(points, np.float64)
        cx, cy = self.tank_center_px
        m = self.metres_per_px
        return np.stack([points[..., 0] / m + cx - 0.5, points[..., 2] / m + cy - 0.5], axis=-1)

    @property
    def tank_image_box(self) -> tuple[float, float, float, float]:
        """(u0, v0, u1, v1): the tank's box in clip pixels."""
        x0, y0, x1, y1 = self.tank_px
        (u0, v0), (u1, v1) = self.px_to_image([[x0, y0], [x1, y1]])
        return float(u0), float(v0), float(u1), float(v1)


REPORT_TABLES = ("references", "held_out")
"""TOML files beside the scenes that are tables of `cbil report`, not scenes."""


def builtin_scenes() -> list[str]:
    """Names of the scenes shipped in cbil_taichi/scenes/*.toml."""
    return sorted(p.name[:-5] for p in resources.files("cbil_taichi.scenes").iterdir()
                  if p.name.endswith(".toml") and p.name[:-5] not in REPORT_TABLES)


def scene_from_mapping(data: Mapping[str, Any], where: str = "scene") -> ReferenceScene:
    """A scene from a TOML-like mapping: keys of :class:`ReferenceScene` (``[scene]`` table or top level) and a
    ``[cage]`` table of :class:`CageConfig` fields; a cage without ``width`` / ``length`` gets them from
    ``tank_px / body_length_px`` times the species' body length."""
    data = dict(data)
    cage_data = dict(data.pop("cage", {}) or {})
    fields = dict(data.pop("scene", {}) or {})
    fields.update(data)
    names = {f.name for f in dataclasses.fields(ReferenceScene)} - {"cage"}
    unknown = sorted(set(fields) - names)
    if unknown:
        raise UserError(f"{where}: unknown field(s) {', '.join(unknown)}; known fields are "
                        f"{', '.join(sorted(names | {'cage'}))}")
    for key in ("name", "species", "fish", "frame_size", "tank_px", "body_length_px"):
        if key not in fields:
            raise UserError(f"{where}: missing field '{key}'")
    cage_names = {f.name for f in dataclasses.fields(CageConfig)}
    bad = sorted(set(cage_data) - cage_names)
    if bad:
        raise UserError(f"{where}: unknown cage field(s) {', '.join(bad)}; known are {', '.join(sorted(cage_names))}")
    try:
        species = load_species(fields["species"])
    except UserError as exc:
        raise UserError(f"{where}: {exc}") from None
    box, bl_px = fields["tank_px"], fields["body_length_px"]
    try:
        x0, y0, x1, y1 = (float(v) for v in box)
        scale = species.body_length / float(bl_px)
    except (TypeError, ValueError, ZeroDivisionError):
        raise UserError(f"{where}: tank_px {box!r} must be four numbers and body_length_px a positive number") from None
    shape = cage_data.get("shape", "cylinder")
    cage_data.setdefault("width", (x1 - x0) * scale)
    if shape == "box":
        cage_data.setdefault("length", (y1 - y0) * scale)
    if shape == "ring" and "inner_diameter_px" in fields:
        try:
            cage_data.setdefault("inner_width", float(fields["inner_diameter_px"]) * scale)
        except (TypeError, ValueError):
            raise UserError(f"{where}: inner_diameter_px {fields['inner_diameter_px']!r} must be a number") from None
    for key in ("frame_size", "tank_px", "train", "validation", "test", "origin_px"):
        if key in fields:
            fields[key] = tuple(fields[key])
    try:
        return ReferenceScene(cage=CageConfig(**cage_data), **fields)
    except (TypeError, ValueError, UserError) as exc:
        raise UserError(f"{where}: {exc}") from None


def load_scene(name_or_path: str | os.PathLike) -> ReferenceScene:
    """A built-in scene by name (e.g. 'zebrafish_tank') or a scene .toml file, validated."""
    text = str(name_or_path)
    if text.endswith(".toml") or "/" in text or os.sep in text or Path(text).is_file():
        path = Path(text)
        if not path.is_file():
            raise UserError(f"scene file {path} does not exist; pass a built-in scene "
                            f"({', '.join(builtin_scenes())}) or a scene .toml")
        raw, where = path.read_bytes(), f"scene file {path}"
    else:
        if text not in builtin_scenes():
            raise UserError(f"unknown scene '{text}'; choose one of {', '.join(builtin_scenes())} or pass a "
                            f"scene .toml")
        raw = resources.files("cbil_taichi.scenes").joinpath(f"{text}.toml").read_bytes()
        where = f"built-in scene {text}"
    return scene_from_mapping(read_toml(raw, where), where)
