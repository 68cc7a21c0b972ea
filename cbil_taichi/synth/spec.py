"""What a `cbil synth` run makes, validated before anything is simulated or written."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from ..behaviour.abnormal import BEHAVIOURS
from ..errors import UserError

CATEGORIES = ({"id": 1, "name": "normal"}, {"id": 2, "name": "isolated"}, {"id": 3, "name": "lethargic"},
              {"id": 4, "name": "erratic"})
"""Every dataset declares all four, with these ids whatever its fractions, so that datasets agree."""
CATEGORY_ID = {c["name"]: c["id"] for c in CATEGORIES}
NORMAL_RGB = (255, 220, 0)
ABNORMAL_RGB = (230, 20, 20)
"""Box colours wherever boxes are drawn (the dataset's contact sheet, `cbil detect --preview`): yellow on normal
fish, red on abnormal ones, as in the paper's figure."""
DEFAULT_ABNORMAL = "isolated=0.1,lethargic=0.1,erratic=0.1"
DEFAULT_SCENE = "zebrafish_tank"
MIN_SIZE, MAX_SIZE = 32, 4096
MIN_FISH_PX = 6.0
"""A fish shorter than this many pixels in the image is refused (no detector sees it)."""
assert tuple(c["name"] for c in CATEGORIES[1:]) == BEHAVIOURS


def parse_abnormal(text: str) -> dict[str, float]:
    """'isolated=0.1,lethargic=0.05' -> {behaviour: fraction}; '' or 'none' -> {}. A UserError names an unknown
    behaviour, a fraction that is not a number in [0, 1], a behaviour given twice or fractions summing over 1."""
    text = (text or "").strip()
    if text.lower() in ("", "none"):
        return {}
    out: dict[str, float] = {}
    for item in text.split(","):
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep:
            raise UserError(f"--abnormal '{item}' must be behaviour=fraction, e.g. --abnormal {DEFAULT_ABNORMAL}")
        if name not in BEHAVIOURS:
            raise UserError(f"--abnormal: unknown behaviour '{name}'; choose among {', '.join(BEHAVIOURS)}")
        if name in out:
            raise UserError(f"--abnormal: {name} is given twice; give each behaviour once")
        try:
            fraction = float(value)
        except ValueError:
            fraction = math.nan
        if not (math.isfinite(fraction) and 0.0 <= fraction <= 1.0):
            raise UserError(f"--abnormal {name}={value.strip()}: a fraction must be a number in [0, 1]")
        out[name] = fraction
    if sum(out.values()) > 1.0 + 1e-9:
        raise UserError(f"--abnormal fractions sum to {sum(out.values()):g}: a fish has one behaviour, so they must "
                        "sum to at most 1")
    return {b: out[b] for b in BEHAVIOURS if b in out}


@dataclasses.dataclass(frozen=True)
class SynthSpec:
    """One dataset: ``images`` clips of ``frames`` frames, ``frame_interval_s`` apart, of schools of ``fish``."""

    out: Path
    images: int
    scene: str | None = DEFAULT_SCENE
    """A reference scene (its species, tank, camera and look), or None for ``species`` in its own cage."""
    species: str | None = None
    task: str = "none"
    controller: str | None = None
    """'learned', 'rules' or 'boids'; None: the shipped prior where there is one for the scene or species and
    task (the zebrafish tank's, learned from test_B), else Boids."""
    fish: int | None = None
    """Fish per school; None: the scene's count (8 in zebrafish_tank), 8 without a scene."""
    abnormal: dict = dataclasses.field(default_factory=lambda: parse_abnormal(DEFAULT_ABNORMAL))
    frames: int = 5
    frame_interval_s: float = 0.2
    size: tuple[int, int] | None = None
    """(width, height); None: half the scene's frame (580 x 469 for zebrafish_tank), 512 x 512 without one."""
    seed: int = 0
    val: float = 0.1
    color: bool = False
    augment: bool = True
    clips_per_school: int = 4
    isolation_bl: float = 6.0
    """How far isolated fish are moved from their group's centre, body lengths."""
    overwrite: bool = False
    command: str = ""

    def __post_init__(self):
        if isinstance(self.images, bool) or not isinstance(self.images, int) or self.images < 1:
            raise UserError(f"--images {self.images}: make at least one image (clip), e.g. --images 200")
        if self.scene is not None and self.species is not None:
            raise UserError("--scene and --species exclude each other: a scene brings its own species; pass one")
        if self.fish is not None and not 1 <= self.fish <= 1000:
            raise UserError(f"--fish {self.fish}: pass 1 to 1000 fish")
        if not 1 <= self.frames <= 64:
            raise UserError(f"--frames {self.frames}: a clip has 1 to 64 frames")
        if not (math.isfinite(self.frame_interval_s) and 0.0 < self.frame_interval_s <= 5.0):
            raise UserError(f"--frame-interval {self.frame_interval_s}: pass seconds in (0, 5]")
        if not (math.isfinite(self.val) and 0.0 <= self.val < 1.0):
            raise UserError(f"--val {self.val}: the validation share must be in [0, 1)")
        if self.size is not None:
            w, h = self.size
            if not (MIN_SIZE <= w <= MAX_SIZE and MIN_SIZE <= h <= MAX_SIZE):
                raise UserError(f"--size {w} {h}: width and height must be {MIN_SIZE} to {MAX_SIZE} pixels")
        if not (math.isfinite(self.isolation_bl) and 0.0 < self.isolation_bl <= 100.0):
            raise UserError(f"--isolation-bl {self.isolation_bl}: pass a distance in (0, 100] body lengths")
        if not 1 <= self.clips_per_school <= 1000:
            raise UserError(f"--clips-per-school {self.clips_per_school}: pass 1 to 1000")
        # the same checks as on the command line, for a dict made in code
        text = ",".join(f"{name}={value}" for name, value in dict(self.abnormal).items())
        object.__setattr__(self, "abnormal", parse_abnormal(text))

    @property
    def val_images(self) -> int:
        """Clips of the validation split (the rest are training clips)."""
        return int(round(self.val * self.images))
