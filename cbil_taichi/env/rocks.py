"""Random rocks for training episodes with obstacles (`cbil train --obstacles N`).

A prior trained in an empty cage has never met a rock: near one it leans on the clamp as a school that does
not steer does. With ``N`` rocks in the training cage, a fish that swims into one collides (its episode ends,
as at a wall) and observation version 2 shows it the rock as the nearest surface (sim/observe.py), so the
policy learns to keep off rocks as it keeps off walls.

The rocks are convex (the hull of a jittered ellipsoid), ``ROCK_SIZE_BL`` body lengths across, placed from the
run's seed anywhere in the cage with room for a fish between any two of them and between a rock and a wall.
Every environment of the run shares them: the environments share one volume (sim/school.py), and the
observation sees only the nearest surface's distance and normal, so the layout itself is not what is learned.
"""

from __future__ import annotations

import numpy as np

from ..config import CageConfig, SpeciesConfig
from ..errors import UserError
from ..sim.obstacles import ObstacleField, ObstacleSet, SignedDistanceGrid

ROCK_SIZE_BL = (1.5, 3.5)
"""A rock's longest extent, in body lengths of the species (rock_mill.toml's rock is 3.4 tuna lengths)."""
ROCK_GAP_BL = 1.5
"""Water kept between two rocks and between a rock and a wall, in body lengths: a school can pass."""
ROCK_POINTS = 48
PLACEMENT_TRIES = 200
ROCK_GRID_RESOLUTION = 96
"""Samples along the longest axis of the rocks' bounding box (about 0.1 m in the 12 m sea cage)."""


def random_rock(rng: np.random.Generator, size: float):
    """A closed convex ``trimesh.Trimesh`` about ``size`` metres across (its longest axis), centred on 0."""
    import trimesh

    axes = rng.uniform(0.45, 1.0, 3)
    axes /= axes.max()
    directions = rng.standard_normal((ROCK_POINTS, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    points = directions * axes * rng.uniform(0.8, 1.0, (ROCK_POINTS, 1)) * (size / 2.0)
    yaw = rng.uniform(-np.pi, np.pi)
    c, s = np.cos(yaw), np.sin(yaw)
    points = points @ np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])
    rock = trimesh.convex.convex_hull(points)
    rock.apply_translation(-rock.bounding_box.centroid)
    return rock


def place_rocks(cage: CageConfig, species: SpeciesConfig, count: int, seed: int) -> list:
    """``count`` rocks (trimesh meshes, in the simulation's frame) inside ``cage``, from ``seed``; a UserError
    when they do not fit with ``ROCK_GAP_BL`` of water around each."""
    if count <= 0:
        return []
    rng = np.random.default_rng([int(seed), 0x60C5])
    bl = float(species.body_length)
    gap = ROCK_GAP_BL * bl
    lo_y, hi_y = cage.bounds_y(species.kind)
    half = np.asarray(cage.half_extents, float)
    rocks, centres, extents = [], [], []
    for _ in range(count):
        for _ in range(PLACEMENT_TRIES):
            rock = random_rock(rng, rng.uniform(*ROCK_SIZE_BL) * bl)
            lo, hi = rock.bounds
            radius = float(np.max(np.linalg.norm(rock.vertices[:, [0, 2]], axis=1)))  # reach towards a wall
            extent = float(np.max(np.linalg.norm(rock.vertices, axis=1)))  # towards another rock
            reach = half[[0, 2]] - radius - gap
            y_lo, y_hi = lo_y - lo[1] + (0.0 if species.kind == "fish" else gap), hi_y - hi[1] - gap
            if np.any(reach <= 0) or y_hi <= y_lo:
                continue
            centre = np.array([rng.uniform(-reach[0], reach[0]), rng.uniform(y_lo, y_hi),
                               rng.uniform(-reach[1], reach[1])])
            if not cage.side_clearance(centre[None, :])[0] >= radius + gap:  # round cages, a ring's island
                continue
            if any(np.linalg.norm(centre - c) < extent + r + gap for c, r in zip(centres, extents)):
                continue
            rocks.append(rock.copy().apply_translation(centre))
            centres.append(centre)
            extents.append(extent)
            break
        else:
            raise UserError(f"--obstacles {count}: {count} rocks of {ROCK_SIZE_BL[0]}-{ROCK_SIZE_BL[1]} body lengths "
                            f"do not fit in this cage with {ROCK_GAP_BL:g} body lengths of water around each; "
                            "ask for fewer")
    return rocks


def training_obstacles(cage: CageConfig, species: SpeciesConfig, count: int, seed: int) -> ObstacleField | None:
    """The obstacle field of a training run with ``count`` rocks (None for 0): one static distance grid
    (built once and cached by content, sim/obstacles.py)."""
    rocks = place_rocks(cage, species, count, seed)
    if not rocks:
        return None
    grid = SignedDistanceGrid.from_meshes(rocks, resolution=ROCK_GRID_RESOLUTION)
    return ObstacleField(ObstacleSet(grid))
