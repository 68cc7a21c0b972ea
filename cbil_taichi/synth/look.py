"""How a dataset's images look: the tank floor, its walls and lighting, and the fish's tone, drawn at random per
clip around what the idtracker.ai recording test_B.avi shows (measured in docs/synth.md): a light grey floor
(grey 170 to 190 of 255, brighter towards one side), dark fish (their darkest pixels 45 to 55 % below the
floor, fading towards the tail), bright thin tank wall lines, a few specks of dirt. Domain randomisation: every
number below is a range, so that a detector learns fish, not one tank.

Fish are shaded as backlit, translucent bodies: each multiplies the light behind it by 1 - alpha x darkness
(alpha its pixel coverage), so crossing fish darken each other and the order of drawing does not matter for
the pixels (it does for the labels: render.py).
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

ALONG = np.array([0.0, 0.06, 0.15, 0.25, 0.35, 0.45, 0.55, 0.65, 1.0])
"""Points along the body (0 tail end, 1 snout) of the darkness profile ..."""
ALONG_DARKNESS = np.array([0.4, 0.45, 0.6, 0.72, 0.8, 0.88, 0.96, 1.0, 1.0])
"""... and the darkness there over the fish's darkest (test_B's fish, tail to head, docs/synth.md)."""

RANGES = {
    "floor": (160.0, 195.0),
    "gradient": (0.0, 14.0),
    "vignette": (0.0, 0.12),
    "texture": (0.0, 4.0),
    "grain": (0.0, 1.5),
    "outside_offset": (-12.0, 22.0),
    "wall": (-6.0, 28.0),
    "wall_width": (1.0, 3.0),
    "specks": (0, 40),
    "fish_darkness": (0.40, 0.58),
    "fish_darkness_spread": (0.0, 0.05),
    "width_scale": (1.0, 1.4),
}
"""Each look parameter is drawn uniformly from its range, per clip (grey levels of 255; width_ratio: body width
over body length, test_B.s fish are 8 to 9 px wide at 58 px)."""


@dataclasses.dataclass(frozen=True)
class Look:
    floor: float
    gradient: float
    gradient_angle: float
    vignette: float
    texture: float
    grain: float
    outside_offset: float
    walls: tuple
    wall_width: float
    specks: int
    fish_darkness: float
    fish_darkness_spread: float
    width_scale: float
    tint: tuple = (1.0, 1.0, 1.0)


def draw_look(rng: np.random.Generator, color: bool = False) -> Look:
    """A random look (RANGES); ``color`` adds a slight tint of the floor."""
    u = {k: float(rng.uniform(*v)) for k, v in RANGES.items()}
    tint = tuple(float(t) for t in (1.0 + rng.normal(0.0, 0.03, 3))) if color else (1.0, 1.0, 1.0)
    return Look(floor=u["floor"], gradient=u["gradient"], gradient_angle=float(rng.uniform(0, 2 * np.pi)),
                vignette=u["vignette"], texture=u["texture"], grain=u["grain"], outside_offset=u["outside_offset"],
                walls=tuple(float(rng.uniform(*RANGES["wall"])) for _ in range(4)), wall_width=u["wall_width"],
                specks=int(u["specks"]), fish_darkness=u["fish_darkness"],
                fish_darkness_spread=u["fish_darkness_spread"], width_scale=u["width_scale"], tint=tint)


def _tank_mask(outline: dict, shape) -> np.ndarray:
    h, w = shape
    inside = np.zeros((h, w), np.uint8)
    if outline["shape"] == "box":
        u0, v0, u1, v1 = outline["box"]
        inside[max(int(round(v0)), 0):max(int(round(v1)), 0), max(int(round(u0)), 0):max(int(round(u1)), 0)] = 1
    else:
        (cu, cv), r = outline["centre"], outline["radius"]
        cv2.circle(inside, (int(round(cu)), int(round(cv))), int(round(r)), 1, -1)
    return inside.astype(bool)


def _walls(image: np.ndarray, outline: dict, look: Look) -> None:
    width = max(1, int(round(look.wall_width)))
    if outline["shape"] == "box":
        u0, v0, u1, v1 = (int(round(v)) for v in outline["box"])
        sides = (((u0, v0), (u0, v1)), ((u0, v0), (u1, v0)), ((u1, v0), (u1, v1)), ((u0, v1), (u1, v1)))
        for (a, b), gain in zip(sides, look.walls):
            line = np.zeros(image.shape[:2], np.float32)
            cv2.line(line, a, b, 1.0, width)
            image += line[..., None] * gain if image.ndim == 3 else line * gain
    else:
        (cu, cv), r = outline["centre"], outline["radius"]
        rings = [r] + ([outline["inner_radius"]] if outline.get("inner_radius") else [])
        for ring, gain in zip(rings, look.walls):
            line = np.zeros(image.shape[:2], np.float32)
            cv2.circle(line, (int(round(cu)), int(round(cv))), int(round(ring)), 1.0, width)
            image += line[..., None] * gain if image.ndim == 3 else line * gain


def background(look: Look, outline: dict, shape, rng: np.random.Generator, color: bool = False) -> np.ndarray:
    """The empty tank: float32 [H, W] grey levels (or [H, W, 3] RGB with ``color``), 0 to 255."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    xn, yn = (xx - 0.5 * w) / (0.5 * w), (yy - 0.5 * h) / (0.5 * h)
    image = look.floor + look.gradient * (np.cos(look.gradient_angle) * xn + np.sin(look.gradient_angle) * yn)
    image = image * (1.0 - look.vignette * 0.5 * (xn ** 2 + yn ** 2))
    coarse = rng.standard_normal((h // 24 + 2, w // 24 + 2)).astype(np.float32)
    image += look.texture * cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
    image += look.grain * cv2.GaussianBlur(rng.standard_normal((h, w)).astype(np.float32), (0, 0), 1.2)
    image = np.where(_tank_mask(outline, shape), image, image + look.outside_offset).astype(np.float32)
    for _ in range(look.specks):
        centre = (int(rng.integers(0, w)), int(rng.integers(0, h)))
        cv2.circle(image, centre, int(rng.integers(0, 2)), float(image[centre[1], centre[0]] - rng.uniform(6, 30)), -1)
    if color:
        image = image[..., None] * np.asarray(look.tint, np.float32)
    _walls(image, outline, look)
    return image


def fish_darkness(look: Look, count: int, rng: np.random.Generator) -> np.ndarray:
    """[count] darkness of each fish's darkest part (0: invisible, 1: black)."""
    return np.clip(look.fish_darkness + look.fish_darkness_spread * rng.standard_normal(count), 0.2, 0.8)


def composite(image: np.ndarray, crops, darkness: np.ndarray, colours: np.ndarray | None = None) -> np.ndarray:
    """``image`` with the fish of ``crops`` (render.FishCrops) over it, each transmitting 1 - alpha x darkness x
    its profile along the body; ``colours`` [F, 3] (with an RGB image) absorb less of the fish's own colour."""
    from .render import place

    out = image.copy()
    shape = image.shape[:2]
    profile = np.interp(crops.along, ALONG, ALONG_DARKNESS).astype(np.float32)
    for i in range(len(crops.coverage)):
        (iv, iu), (cv, cu) = place(crops.coverage[i], crops.origin[i], shape)
        alpha = (crops.coverage[i] * profile[i] * darkness[i])[cv, cu]
        if out.ndim == 3:
            chroma = np.ones(3, np.float32) if colours is None else \
                np.asarray(colours[i], np.float32) / max(float(np.mean(colours[i])), 1e-3)
            absorb = np.clip(2.0 - chroma, 0.5, 1.5)
            out[iv, iu] *= np.clip(1.0 - alpha[..., None] * absorb, 0.0, 1.0)
        else:
            out[iv, iu] *= 1.0 - alpha
    return out
