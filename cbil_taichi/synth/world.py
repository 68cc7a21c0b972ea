"""The world a dataset films: a reference scene (its species, tank and the recording's framing) or a species in
its own cage, seen from straight above by an orthographic camera with square pixels."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..config import CageConfig, SpeciesConfig, TaskConfig, TASKS, default_cage, load_species
from ..controllers.registry import SHOT_CONTROLLERS, shot_controller
from ..errors import UserError
from ..render.cameras import TopDownCamera
from .spec import MIN_FISH_PX, SynthSpec

DEFAULT_SPECIES_SIZE = (512, 512)
CAGE_MARGIN = 1.08
"""Without a scene the camera frames the cage's bounding box and this much more."""


@dataclasses.dataclass(frozen=True)
class SynthWorld:
    """Species, cage, behaviour and camera of a dataset (``camera``: the image, ``width`` x ``height``)."""

    species: SpeciesConfig
    cage: CageConfig
    task: TaskConfig
    controller: str
    fish: int
    camera: TopDownCamera
    scene_name: str | None = None
    length_scale: float = 1.0
    """The rule controllers' metre lengths are measured in this many metres (a scene: the species' body length)."""
    frame_size: tuple[int, int] | None = None
    """The recording's frame (a scene), which the image shows whole at ``scale``."""
    tank_px: tuple[float, float, float, float] | None = None
    """The scene's tank box in the recording's pixels."""
    recording_scale: float = 1.0
    """Image pixels per recording pixel (a scene)."""

    @property
    def width(self) -> int:
        return int(self.camera.width)

    @property
    def height(self) -> int:
        return int(self.camera.height)

    @property
    def px_per_m(self) -> float:
        return float(self.camera.width / self.camera.extent_x)

    @property
    def body_length_px(self) -> float:
        """The species' body length in image pixels."""
        return float(self.species.body_length) * self.px_per_m

    def to_image(self, points) -> np.ndarray:
        """World points [..., 3] -> image pixel coordinates (u, v) [..., 2] (pixel edges: pixel j spans [j, j+1))."""
        uv, _ = self.camera.project(points)
        return uv

    def tank_outline(self) -> dict:
        """The tank's walls in image pixels: {'shape': 'box', 'box': (u0, v0, u1, v1)} or {'shape': 'circle',
        'centre': (u, v), 'radius': r[, 'inner_radius': r]}."""
        if self.tank_px is not None:
            x0, y0, x1, y1 = self.tank_px
            return {"shape": "box", "box": tuple(float(v) for v in self._recording_to_image([x0, y0, x1, y1]))}
        hx, _, hz = self.cage.half_extents
        (u0, v0), (u1, v1) = self.to_image(np.array([[-hx, 0.0, -hz], [hx, 0.0, hz]]))
        if not self.cage.is_round:
            return {"shape": "box", "box": (float(u0), float(v0), float(u1), float(v1))}
        out = {"shape": "circle", "centre": (0.5 * float(u0 + u1), 0.5 * float(v0 + v1)), "radius": 0.5 * float(u1 - u0)}
        if self.cage.shape == "ring":
            out["inner_radius"] = self.cage.inner_radius * self.px_per_m
        return out

    def _recording_to_image(self, xyxy) -> list[float]:
        fw, fh = self.frame_size
        scale = self.recording_scale
        x0, y0, x1, y1 = xyxy
        return [0.5 * self.width + (x0 - 0.5 * fw) * scale, 0.5 * self.height + (y0 - 0.5 * fh) * scale,
                0.5 * self.width + (x1 - 0.5 * fw) * scale, 0.5 * self.height + (y1 - 0.5 * fh) * scale]

    def make_controller(self, seed: int):
        """An unbound controller of the world's kind (rules, Boids, or the shipped learned prior)."""
        prior = None
        if self.controller == "learned":
            from ..shot import load_shot_prior

            prior = load_shot_prior(None, self.task.name, self.species, self.scene_name)
        return shot_controller(self.controller, self.task, prior=prior, seed=seed, length_scale=self.length_scale)

    def describe_camera(self) -> dict:
        """The camera as plain numbers, for the dataset card."""
        return {"model": "orthographic top view", "width": self.width, "height": self.height,
                "centre_m": [float(c) for c in self.camera.center], "extent_m": [float(self.camera.extent_x),
                                                                               float(self.camera.extent_z)],
                "px_per_m": self.px_per_m, "body_length_px": self.body_length_px}


def build_world(spec: SynthSpec) -> SynthWorld:
    """The world of ``spec`` (UserError for an unknown scene, species, task or controller, or a size at which the
    fish would be under MIN_FISH_PX long)."""
    if spec.task not in TASKS:
        raise UserError(f"--task {spec.task}: unknown task; choose one of {', '.join(TASKS)}")
    if spec.controller is not None and spec.controller not in SHOT_CONTROLLERS:
        raise UserError(f"--controller {spec.controller}: choose one of {', '.join(SHOT_CONTROLLERS)}")
    task = TaskConfig(name=spec.task)
    controller = spec.controller
    if spec.scene is not None:
        from ..video.scene import load_scene

        scene = load_scene(spec.scene)
        species = scene.species_config
        fw, fh = scene.frame_size
        width, height = spec.size or (int(round(fw / 2)), int(round(fh / 2)))
        scale = min(width / fw, height / fh)  # image px per recording px: the whole frame, square pixels
        m = scene.metres_per_px
        cx, cy = scene.tank_center_px
        camera = TopDownCamera(center=((0.5 * fw - cx) * m, (0.5 * fh - cy) * m), extent_x=width * m / scale,
                               extent_z=height * m / scale, width=width, height=height, eye_y=1.0)
        world = SynthWorld(species=species, cage=scene.cage, task=task, controller=controller or "learned",
                           fish=spec.fish or scene.fish, camera=camera, scene_name=scene.name,
                           length_scale=float(species.body_length), frame_size=(fw, fh), tank_px=scene.tank_px,
                           recording_scale=scale)
    else:
        species = load_species(spec.species or "zebrafish")
        if species.kind != "fish":
            raise UserError(f"--species {species.name} is a {species.kind}; cbil synth films fish")
        fish = spec.fish or 8
        from ..shot import roomy_cage

        cage = roomy_cage(default_cage(species), fish)
        width, height = spec.size or DEFAULT_SPECIES_SIZE
        hx, _, hz = cage.half_extents
        ppm = min(width / (2 * hx * CAGE_MARGIN), height / (2 * hz * CAGE_MARGIN))
        camera = TopDownCamera(center=(0.0, 0.0), extent_x=width / ppm, extent_z=height / ppm, width=width,
                               height=height, eye_y=1.0)
        world = SynthWorld(species=species, cage=cage, task=task, controller=controller or "learned", fish=fish,
                           camera=camera)
    if world.body_length_px < MIN_FISH_PX:
        raise UserError(f"--size {world.width} {world.height}: a fish would be {world.body_length_px:.1f} px long, "
                        f"under {MIN_FISH_PX:g}; pass a larger --size, or a --scene that frames its tank closer")
    if controller is None and not _has_prior(world):
        world = dataclasses.replace(world, controller="boids")
    elif world.controller == "learned":
        world.make_controller(spec.seed)  # the prior loads and fits the species, or a one-line error now
    return world


def _has_prior(world: SynthWorld) -> bool:
    from ..shot import shipped_prior

    try:
        shipped_prior(world.task.name, world.species.name, world.scene_name)
    except UserError:
        return False
    return True
