"""Configuration: frozen dataclasses loaded from TOML and validated on load.

Degrees appear only here, at the configuration surface; everything derived for the simulator is in
radians and SI units (``*_rad`` properties). Validation errors are :class:`UserError` with a message
that names the field, the value and the allowed range.
"""

from __future__ import annotations

import contextvars
import dataclasses
import math
import sys
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from .errors import UserError

_LOADING = contextvars.ContextVar("cbil_config_loading", default=False)
"""True while load_species builds a SpeciesConfig, which it then validates naming the file."""


def _validate_on_init(config) -> None:
    """Every config validates itself when made (``__post_init__``), so no invalid one exists."""
    if not _LOADING.get():
        config.validate()


@dataclasses.dataclass(frozen=True)
class SpeciesConfig:
    """What an agent is: size, speed, agility, perception and look."""

    name: str = "tuna"
    """Species name; also the name of the rig asset."""
    kind: str = "fish"
    """'fish' (swims in water under a surface) or 'bird' (flies; the cage top is open sky)."""
    body_length: float = 1.0
    """Mean body length, metres."""
    body_length_jitter: float = 0.08
    """Relative standard deviation of body length across agents (drawn from the seed)."""
    min_speed: float = 0.8
    """Slowest forward speed, m/s (the paper's circling range is [0.8, 1.5])."""
    max_speed: float = 1.5
    """Fastest forward speed, m/s."""
    max_acceleration: float = 1.0
    """Largest change of speed per second, m/s^2; action a0 = +-1 applies it for one step."""
    max_yaw_deg: float = 1.5
    """Largest yaw change per simulation step, degrees (action a1 = +-1)."""
    max_pitch_deg: float = 1.0
    """Largest pitch change per simulation step, degrees (action a2 = +-1)."""
    pitch_limit_deg: float = 35.0
    """Largest absolute pitch of the body, degrees; agents never swim straight up or down."""
    neighbour_radius: float = 3.0
    """Perception radius for neighbours, metres (the paper's alignment and cohesion use 3 m)."""
    num_neighbours: int = 8
    """K: how many nearest neighbours an agent attends to."""
    collision_distance: float = 0.35
    """Closest allowed distance between two agent centres, in body lengths."""
    preferred_depth: float = 4.5
    """Preferred depth below the surface, metres (fish), or height above ground (birds)."""
    color: tuple[float, float, float] = (0.32, 0.38, 0.48)
    """Base display colour, linear RGB in [0, 1]."""
    color_jitter: float = 0.035
    """Standard deviation of per-agent colour variation."""
    swim: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    """Overrides of the swim cycle (fields of rigs.swim.SwimParams: tail amplitude, body wavelength,
    envelope, tail-beat frequency limits); the shot's export reads them through ``swim_params``."""
    rig: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    """Overrides of the procedural rig's proportions (fields of rigs.fish.FishRigParams, or of
    rigs.bird.BirdRigParams for birds)."""
    mode: str = "swim"
    """How the agents move: 'swim' (fish), 'fly' (birds in 3D: stall speed, banking, gravity) or
    'walk' (birds on the ground plane in 2D at walk_min_speed..walk_max_speed, feet on the ground)."""
    climb_limit_deg: float = 20.0
    """Birds: steepest climb, degrees (pitch_limit_deg is then the steepest dive); at the stall speed
    min_speed a bird cannot climb at all."""
    max_bank_deg: float = 60.0
    """Birds: largest bank (roll) into a turn, degrees; the bank is atan(turn rate x speed / g)."""
    walk_min_speed: float = 0.2
    """Birds walking: slowest speed, m/s."""
    walk_max_speed: float = 1.2
    """Birds walking: fastest speed, m/s."""
    wingbeat_hz: float = 4.3
    """Birds: wing-beat frequency at the cruise speed, Hz."""
    wingbeat_speed_exponent: float = 0.13
    """Birds: the wing-beat frequency scales as (speed / cruise speed) ** this."""
    glide_fraction: float = 0.0
    """Birds: share of level flight spent gliding between flap bouts (descents are glided too)."""
    speed_jitter: float = 0.0
    """Relative standard deviation of each agent's own speed range (so of its preferred speed), drawn
    from the seed: the birds of a flock differ (jackdaws: 0.09). 0 for fish: one range for all."""
    comfort_distance_bl: tuple[float, float] = (0.8, 2.5)
    """Nearest-neighbour distance band the bio reward calls comfortable, body lengths (flocks are
    also laid out at its middle)."""
    cage: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    """This species' default volume (fields of CageConfig), used by shots and training unless a cage
    is given: a flock needs a patch of sky, not a sea cage."""

    @property
    def flying(self) -> bool:
        return self.mode == "fly"

    @property
    def walking(self) -> bool:
        return self.mode == "walk"

    @property
    def cruise_speed(self) -> float:
        """The speed the bio reward and the rule controllers aim at (0.4 of the way up the range)."""
        lo, hi = self.speed_range
        return lo + 0.4 * (hi - lo)

    @property
    def speed_range(self) -> tuple[float, float]:
        """(slowest, fastest) speed of the current mode, m/s."""
        if self.walking:
            return (self.walk_min_speed, self.walk_max_speed)
        return (self.min_speed, self.max_speed)

    @property
    def climb_limit_rad(self) -> float:
        return math.radians(self.climb_limit_deg)

    @property
    def max_bank_rad(self) -> float:
        return math.radians(self.max_bank_deg)

    @property
    def max_yaw_rad(self) -> float:
        return math.radians(self.max_yaw_deg)

    @property
    def max_pitch_rad(self) -> float:
        return math.radians(self.max_pitch_deg)

    @property
    def pitch_limit_rad(self) -> float:
        return math.radians(self.pitch_limit_deg)

    def swim_params(self):
        """The swim cycle of this species: rigs.swim.SwimParams with the ``[swim]`` overrides."""
        from .rigs.swim import SwimParams

        return SwimParams(**dict(self.swim))

    def __post_init__(self) -> None:
        _validate_on_init(self)

    def validate(self, where: str | None = None) -> "SpeciesConfig":
        """Check every field (UserError naming it); ``where`` names the source (default: the species)."""
        where = where or f"species '{self.name}'"
        if not isinstance(self.name, str) or not self.name.strip():
            raise UserError(f"{where}: name = {self.name!r} must be a non-empty string")
        _check_choice(where, "kind", self.kind, ("fish", "bird"))
        for field in ("body_length", "min_speed", "max_speed", "max_acceleration", "max_yaw_deg",
                      "max_pitch_deg", "neighbour_radius", "collision_distance"):
            _check_range(where, field, getattr(self, field), low=0.0, low_open=True)
        _check_range(where, "body_length_jitter", self.body_length_jitter, 0.0, 0.3)
        _check_range(where, "pitch_limit_deg", self.pitch_limit_deg, 0.0, 89.0, low_open=True)
        _check_range(where, "max_yaw_deg", self.max_yaw_deg, 0.0, 45.0, low_open=True)
        _check_range(where, "max_pitch_deg", self.max_pitch_deg, 0.0, 45.0, low_open=True)
        _check_range(where, "collision_distance", self.collision_distance, 0.0, 2.0, low_open=True)
        _check_range(where, "color_jitter", self.color_jitter, 0.0, 0.5)
        _check_range(where, "preferred_depth", self.preferred_depth, 0.0)
        if not isinstance(self.num_neighbours, int) or not 1 <= self.num_neighbours <= 32:
            raise UserError(f"{where}: num_neighbours = {self.num_neighbours!r} must be an integer in [1, 32]")
        if self.min_speed > self.max_speed:
            raise UserError(f"{where}: min_speed ({self.min_speed}) exceeds max_speed ({self.max_speed}); "
                            "set min_speed <= max_speed")
        if len(self.color) != 3 or not all(0.0 <= c <= 1.0 for c in self.color):
            raise UserError(f"{where}: color = {list(self.color)} must be three numbers in [0, 1]")
        _check_choice(where, "mode", self.mode, ("swim",) if self.kind == "fish" else ("fly", "walk"))
        if self.kind == "bird":  # fish swim with the symmetric pitch_limit_deg
            _check_range(where, "climb_limit_deg", self.climb_limit_deg, 0.0, self.pitch_limit_deg, low_open=True)
        _check_range(where, "max_bank_deg", self.max_bank_deg, 0.0, 85.0)
        _check_range(where, "walk_min_speed", self.walk_min_speed, low=0.0, low_open=True)
        _check_range(where, "walk_max_speed", self.walk_max_speed, low=self.walk_min_speed)
        _check_range(where, "wingbeat_hz", self.wingbeat_hz, 0.0, 60.0, low_open=True)
        _check_range(where, "wingbeat_speed_exponent", self.wingbeat_speed_exponent, -2.0, 2.0)
        _check_range(where, "glide_fraction", self.glide_fraction, 0.0, 0.9)
        _check_range(where, "speed_jitter", self.speed_jitter, 0.0, 0.3)
        if self.kind == "fish" and self.speed_jitter != 0.0:
            raise UserError(f"{where}: speed_jitter = {self.speed_jitter} is for birds; fish share one speed range")
        band = tuple(self.comfort_distance_bl)
        if (len(band) != 2 or not all(isinstance(b, (int, float)) and math.isfinite(b) for b in band)
                or not self.collision_distance < band[0] < band[1]):
            raise UserError(f"{where}: comfort_distance_bl = {list(band)} must be two numbers "
                            f"collision_distance ({self.collision_distance}) < low < high")
        if not isinstance(self.rig, Mapping) or not isinstance(self.cage, Mapping):
            raise UserError(f"{where}: rig and cage must be tables of fields")
        try:
            default_cage(self)
        except TypeError as exc:
            raise UserError(f"{where}: [cage] {exc}; known fields are "
                            f"{', '.join(f.name for f in dataclasses.fields(CageConfig))}") from exc
        return self

    def with_mode(self, mode: str) -> "SpeciesConfig":
        """This species moving in another mode (a scene option: the same birds walking)."""
        return dataclasses.replace(self, mode=mode)


@dataclasses.dataclass(frozen=True)
class CageConfig:
    """The volume agents live in: a net cage in the sea, a tank, or a patch of sky.

    World frame: +Y up, the cage centred on the vertical axis x = z = 0. Fish: its top at y = 0 (the
    water surface) and its bottom at y = -depth. Birds: the ground at y = 0 and the top at y = depth
    (see :meth:`bounds_y`).
    """

    shape: str = "cylinder"
    """'box', 'cylinder' (vertical axis) or 'ring' (an annular corridor: a cylinder with a cylindrical
    island of diameter ``inner_width`` at its centre, as in a ring tank)."""
    width: float = 12.0
    """Extent along x, metres (the cylinder's or the ring's outer diameter). The paper's sea cage is
    12 m x 12 m x 9 m."""
    length: float = 12.0
    """Extent along z, metres (ignored for a cylinder)."""
    depth: float = 9.0
    """Extent along y below the top, metres."""
    inner_width: float = 0.0
    """A ring's inner wall diameter, metres (0 < inner_width < width; the corridor is
    (width - inner_width) / 2 wide). 0 for the other shapes."""
    surface: bool = True
    """Whether the top is a hard ceiling (fish: the water surface). Birds may set False: open sky,
    where the top is only a soft altitude band (the rule controllers and the bio reward steer away
    from it; it is neither a collision nor a clamp)."""
    glancing_deg: float = 0.0
    """Training only: a fish that touches a wall, the surface or the bottom while heading within this many
    degrees of it glides along it (held at the wall margin) instead of colliding; 0: every touch is a
    collision, as in the paper. Fish in a lab corridor swim along its walls (the ring's median distance to
    a wall is half a body length), and a touch that ends the episode teaches a policy to crawl."""

    def bounds_y(self, kind: str = "fish") -> tuple[float, float]:
        """(bottom, top) in world y: fish live in [-depth, 0] under the surface at y = 0; birds in
        [0, depth] over the ground at y = 0."""
        return (0.0, self.depth) if kind == "bird" else (-self.depth, 0.0)

    @property
    def half_extents(self) -> tuple[float, float, float]:
        """Half sizes of the bounding box along x, y, z."""
        l = self.width if self.is_round else self.length
        return (self.width / 2, self.depth / 2, l / 2)

    @property
    def radius(self) -> float:
        """Horizontal radius of a cylinder cage, or a ring's outer wall (half the width)."""
        return self.width / 2

    @property
    def inner_radius(self) -> float:
        """A ring's inner wall radius (0 for the other shapes)."""
        return self.inner_width / 2 if self.shape == "ring" else 0.0

    @property
    def is_round(self) -> bool:
        """Whether the outer side wall is a circle (cylinder or ring)."""
        return self.shape in ("cylinder", "ring")

    def side_clearance(self, points) -> "np.ndarray":
        """numpy: horizontal distance from each world point [..., 3] to the nearest side wall (a ring's
        inner wall included), negative outside."""
        import numpy as np

        p = np.asarray(points, float)
        if self.shape == "box":
            return np.minimum(self.width / 2 - np.abs(p[..., 0]), self.length / 2 - np.abs(p[..., 2]))
        r = np.hypot(p[..., 0], p[..., 2])
        out = self.radius - r
        return np.minimum(out, r - self.inner_radius) if self.shape == "ring" else out

    @property
    def floor_area(self) -> float:
        """Horizontal area of the water (or the ground), square metres."""
        if self.shape == "box":
            return self.width * self.length
        return math.pi * (self.radius ** 2 - self.inner_radius ** 2)

    def __post_init__(self) -> None:
        _validate_on_init(self)

    def validate(self) -> "CageConfig":
        _check_choice("cage", "shape", self.shape, CAGE_SHAPES)
        # a floor of 1 cm, not 0.5 m: a zebrafish ring corridor is a few body lengths of 3.7 cm wide
        for field in ("width", "length", "depth"):
            _check_range("cage", field, getattr(self, field), low=MIN_CAGE_SIZE, high=10_000.0)
        _check_range("cage", "inner_width", self.inner_width, low=0.0)
        if self.shape == "ring":
            if not 0.0 < self.inner_width < self.width - 2 * MIN_CAGE_SIZE:
                raise UserError(f"cage: inner_width = {self.inner_width} must be > 0 and leave a corridor of at "
                                f"least {MIN_CAGE_SIZE} m inside width = {self.width} (a ring's inner wall)")
        elif self.inner_width != 0.0:
            raise UserError(f"cage: inner_width = {self.inner_width} is for shape = 'ring' only; "
                            f"remove it or set shape = 'ring'")
        if not isinstance(self.surface, bool):
            raise UserError(f"cage: surface = {self.surface!r} must be true or false")
        _check_range("cage", "glancing_deg", self.glancing_deg, low=0.0, high=90.0)
        return self


CAGE_SHAPES = ("box", "cylinder", "ring")
MIN_CAGE_SIZE = 0.01
"""Smallest cage width, length, depth or ring corridor, metres."""


def default_cage(species: SpeciesConfig) -> CageConfig:
    """The species' own volume (its [cage] table over CageConfig's defaults)."""
    return CageConfig(**dict(species.cage))


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """How the school is stepped."""

    dt: float = 1.0 / 30.0
    """Simulation step, seconds (the paper's reference videos run at 30 fps)."""
    num_agents: int = 100
    """Agents per environment."""
    num_envs: int = 1
    """Independent environments simulated side by side (training batches them)."""
    seed: int = 0
    """Seed of every random draw (initial states, per-agent size, colour and swim phase)."""
    mode: str = "animation"
    """'animation' resolves collisions (no agent leaves the cage or passes through another);
    'training' reports them per agent (the paper ends an episode on collision)."""
    collision_iterations: int = 8
    """Most projection passes per step to separate overlapping agents in animation mode."""

    def __post_init__(self) -> None:
        _validate_on_init(self)

    def validate(self) -> "SimConfig":
        _check_range("sim", "dt", self.dt, 1e-4, 1.0)
        if not isinstance(self.num_agents, int) or self.num_agents < 1:
            raise UserError(f"sim: num_agents = {self.num_agents!r} must be a positive integer")
        if not isinstance(self.num_envs, int) or self.num_envs < 1:
            raise UserError(f"sim: num_envs = {self.num_envs!r} must be a positive integer")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise UserError(f"sim: seed = {self.seed!r} must be a non-negative integer")
        _check_choice("sim", "mode", self.mode, ("animation", "training"))
        return self


TASKS = ("circling", "alignment", "aggregation", "cohesion", "chasing", "feeding", "none")
"""The paper's six tasks, and 'none': free swimming with no goal and no task reward (W_H = 0), for
priors learned from the style and bio rewards alone."""
DIRECTIONS = ("clockwise", "counterclockwise", "both")


@dataclasses.dataclass(frozen=True)
class TaskConfig:
    """A behaviour to learn or perform: the paper's task rewards r^H (section 3.3) and their goals.

    Weights and radii default to the paper's values; where the paper leaves a value open the
    docstring says what was chosen.
    """

    name: str = "circling"
    """One of circling, alignment, aggregation, cohesion, chasing, feeding, none (free swimming)."""
    direction: str = "clockwise"
    """Circling direction seen from above; 'both' draws one per environment and episode (training)."""
    min_target_speed: float = 0.8
    """Circling: lowest desired speed v*, m/s (the paper: v* in [0.8, 1.5] m/s)."""
    max_target_speed: float = 1.5
    """Circling: highest desired speed v*, m/s; v* is drawn per environment and episode."""
    w_circle_d: float = 10.0
    """Circling: weight of the direction term (paper: 10)."""
    w_circle_v: float = 10.0
    """Circling: weight of the speed term (paper: 10)."""
    align_radius: float = 3.0
    """Alignment: neighbourhood radius, metres (paper: 3 m)."""
    w_ali: float = 1.0
    """Alignment: weight (paper: 1)."""
    aggregate_radius: float = 5.0
    """Aggregation: neighbourhood radius, metres (paper: 5 m)."""
    w_agg: float = 5.0
    """Aggregation: weight (the authors' code uses 5)."""
    agg_a: float = 2.0
    """Aggregation: sigmoid steepness a (paper leaves it open)."""
    agg_b: float = 1.0
    """Aggregation: sigmoid offset b, metres (the authors' code uses 1)."""
    cohesion_radius: float = 3.0
    """Cohesion: neighbourhood radius, metres (paper: 3 m)."""
    w_coh: float = 5.0
    """Cohesion: weight (paper: 5); signed so that closer to the local centre is better."""
    w_dom: float = 8.0
    """Chasing: weight of the dominant fish's reward (paper: 8)."""
    w_sub: float = 1.0
    """Chasing: weight of the subordinate fish's reward (paper: 1)."""
    dominant_fraction: float = 0.2
    """Chasing: share of dominant fish (DeepFoids' social rank: 20 %)."""
    r_feed: float = 10.0
    """Feeding: reward for reaching food (paper: 10)."""
    feed_reach_bl: float = 0.3
    """Feeding: a fish feeds when its mouth is within this many body lengths of a food item. The
    paper's epsilon = 0.01 m is below one simulation step of travel (4 cm at 1.2 m/s); we measure
    from the mouth, with a reach a fish's head can cover."""
    food_per_env: int = 4
    """Feeding: food items per environment; an eaten item respawns at a random place in the cage."""

    def __post_init__(self) -> None:
        _validate_on_init(self)

    def validate(self) -> "TaskConfig":
        _check_choice("task", "name", self.name, TASKS)
        _check_choice("task", "direction", self.direction, DIRECTIONS)
        for field in ("min_target_speed", "max_target_speed", "align_radius", "aggregate_radius",
                      "cohesion_radius", "feed_reach_bl", "agg_a"):
            _check_range("task", field, getattr(self, field), low=0.0, low_open=True)
        if self.min_target_speed > self.max_target_speed:
            raise UserError(f"task: min_target_speed ({self.min_target_speed}) exceeds max_target_speed "
                            f"({self.max_target_speed}); set min <= max")
        _check_range("task", "dominant_fraction", self.dominant_fraction, 0.0, 1.0)
        if not isinstance(self.food_per_env, int) or not 1 <= self.food_per_env <= 64:
            raise UserError(f"task: food_per_env = {self.food_per_env!r} must be an integer in [1, 64]")
        return self

    @property
    def radius(self) -> float:
        """The neighbourhood radius this task's reward and goal look at (0 when it needs none)."""
        return {"alignment": self.align_radius, "aggregation": self.aggregate_radius,
                "cohesion": self.cohesion_radius}.get(self.name, 0.0)


def _check_range(where: str, field: str, value: Any, low: float | None = None, high: float | None = None,
                 low_open: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise UserError(f"{where}: {field} = {value!r} must be a finite number")
    if low is not None and (value < low or (low_open and value == low)):
        bound = f"> {low}" if low_open else f">= {low}"
        raise UserError(f"{where}: {field} = {value} must be {bound}")
    if high is not None and value > high:
        raise UserError(f"{where}: {field} = {value} must be <= {high}")


def _check_choice(where: str, field: str, value: Any, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise UserError(f"{where}: {field} = {value!r} must be one of {', '.join(choices)}")


def _from_mapping(cls, data: Mapping[str, Any], where: str):
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise UserError(f"{where}: unknown field(s) {', '.join(unknown)}; known fields are {', '.join(sorted(names))}")
    kwargs = dict(data)
    for key in ("color", "comfort_distance_bl"):
        if key in kwargs and isinstance(kwargs[key], (list, tuple)):
            kwargs[key] = tuple(float(c) for c in kwargs[key])
    return cls(**kwargs)


REQUIRED_SPECIES_FIELDS = ("name", "kind", "body_length", "min_speed", "max_speed", "max_acceleration",
                           "max_yaw_deg", "max_pitch_deg", "neighbour_radius", "collision_distance",
                           "preferred_depth", "color")
"""Fields every species file sets; the others have defaults that suit any species (docs/species.md)."""


def _check_species_types(data: Mapping[str, Any], where: str) -> None:
    """Types that the dataclass would take and validate() could not compare: the colour and the tables."""
    if "color" in data:
        color = data["color"]
        if not isinstance(color, (list, tuple)) or len(color) != 3 or not all(
                isinstance(c, (int, float)) and not isinstance(c, bool) for c in color):
            raise UserError(f"{where}: color = {color!r} must be a list of three numbers in [0, 1]")
    for table in ("rig", "swim", "cage"):
        if table in data and not isinstance(data[table], Mapping):
            raise UserError(f"{where}: {table} = {data[table]!r} must be a table ([{table}] with its fields)")


# Ranges of the [swim] fields (SwimParams' own checks are coarser and do not name one field).
_SWIM_RANGES = {"tail_amplitude": (0.0, 0.5), "wavelength": (0.2, 5.0), "head_amplitude_fraction": (0.0, 1.0),
                "envelope_power": (0.2, 10.0), "turn_bend_gain": (0.0, 10.0), "max_bend": (0.0, 3.0),
                "min_frequency": (0.01, 100.0), "max_frequency": (0.01, 100.0),
                "slow_amplitude_fraction": (0.0, 1.0), "full_amplitude_speed": (0.0, 20.0)}


def _check_fish_tables(species: SpeciesConfig, where: str) -> None:
    """A fish's [rig] and [swim] tables: known fields, and values that the rig and the swim cycle accept."""
    from .rigs.fish import FishRigParams
    from .rigs.swim import SwimParams

    for table, cls in (("rig", FishRigParams), ("swim", SwimParams)):
        values = dict(getattr(species, table))
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise UserError(f"{where}: unknown [{table}] field(s) {', '.join(unknown)}; "
                            f"known: {', '.join(sorted(known))}")
        for field, value in values.items():
            if table == "rig" and isinstance(value, list):
                continue  # a colour (back_color, ...): FishRigParams checks it below, naming the field
            low, high = _SWIM_RANGES.get(field, (None, None)) if table == "swim" else (None, None)
            _check_range(f"{where}: [{table}]", field, value, low, high)
        if table == "swim":
            lo = values.get("min_frequency", SwimParams.min_frequency)
            hi = values.get("max_frequency", SwimParams.max_frequency)
            if lo > hi:
                raise UserError(f"{where}: [swim]: min_frequency ({lo}) exceeds max_frequency ({hi}); "
                                "set min_frequency <= max_frequency")
        try:
            cls(**values)
        except (TypeError, ValueError) as exc:
            raise UserError(f"{where}: [{table}]: {exc}") from None


def builtin_species() -> list[str]:
    """Names of the species shipped in cbil_taichi/species/*.toml."""
    return sorted(p.name[:-5] for p in resources.files("cbil_taichi.species").iterdir()
                  if p.name.endswith(".toml"))


def read_toml(raw: bytes, where: str) -> dict:
    """The TOML document ``raw`` (the file named by ``where`` in the error: a species, scene or sweep file)."""
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise UserError(f"{where} is not valid TOML ({exc}); fix the syntax") from exc


def load_species(name_or_path: str | Path) -> SpeciesConfig:
    """Load a species by built-in name (e.g. 'tuna') or from a TOML file path, validated."""
    text_path = str(name_or_path)
    if text_path.endswith(".toml") or "/" in text_path or Path(text_path).is_file():
        path = Path(text_path)
        if not path.is_file():
            raise UserError(f"species file {path} does not exist; pass a built-in name "
                            f"({', '.join(builtin_species())}) or a TOML file")
        raw = path.read_bytes()
        where = f"species file {path}"
    else:
        if text_path not in builtin_species():
            raise UserError(f"unknown species '{text_path}'; choose one of {', '.join(builtin_species())} "
                            "or pass a path to a species .toml")
        raw = resources.files("cbil_taichi.species").joinpath(f"{text_path}.toml").read_bytes()
        where = f"built-in species {text_path}"
    data = read_toml(raw, where)
    data = data.get("species", data)
    _check_species_types(data, where)
    token = _LOADING.set(True)  # validated below, naming the file
    try:
        species = _from_mapping(SpeciesConfig, data, where)
    except TypeError as exc:
        raise UserError(f"{where}: {exc}") from exc
    finally:
        _LOADING.reset(token)
    # the values written are checked before what is missing, so that a typo is reported as itself
    species.validate(where)
    missing = [f for f in REQUIRED_SPECIES_FIELDS if f not in data]
    if missing:
        raise UserError(f"{where}: missing field(s) {', '.join(missing)}; a species file sets "
                        f"{', '.join(REQUIRED_SPECIES_FIELDS)} (see docs/species.md)")
    if species.kind == "fish":
        _check_fish_tables(species, where)
    else:
        _check_bird_tables(species, where)
    return species


def _check_bird_tables(species: SpeciesConfig, where: str) -> None:
    """A bird's [rig] table (rigs.bird.BirdRigParams fields and values); birds have no [swim] table."""
    from .rigs.bird import BirdRigParams

    if species.swim:
        raise UserError(f"{where}: [swim] is for fish; a bird's wing beat is wingbeat_hz, "
                        "wingbeat_speed_exponent and glide_fraction")
    values = dict(species.rig)
    known = {f.name for f in dataclasses.fields(BirdRigParams)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise UserError(f"{where}: unknown [rig] field(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    try:
        BirdRigParams(**values)
    except (TypeError, ValueError) as exc:
        raise UserError(f"{where}: [rig] {exc}") from None
