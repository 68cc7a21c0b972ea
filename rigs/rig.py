"""Rig: a skinned mesh plus joint chain in the body frame at unit body length."""

from __future__ import annotations

import dataclasses

import numpy as np

from .skinning import local_to_world

_WEIGHT_TOL = 1e-5
_BIND_TOL = 1e-6


@dataclasses.dataclass(frozen=True, eq=False)
class Rig:
    """A skinned rig in the body frame (+X head, +Y dorsal, +Z right) at body length 1, origin at the body centre.

    Matrices use USD's row-vector convention (translation in ``M[3, :3]``).
    Arrays are coerced to the documented dtypes and checked by :meth:`validate` on construction.
    """

    name: str
    points: np.ndarray
    """[V, 3] float32 rest vertex positions."""
    faces: np.ndarray
    """[F, 3] int32 triangles, counter-clockwise seen from outside."""
    normals: np.ndarray
    """[V, 3] float32 unit vertex normals."""
    joint_names: tuple[str, ...]
    """UsdSkel joint paths, parents before children, e.g. ("root", "root/spine1", ...)."""
    rest_local: np.ndarray
    """[J, 4, 4] float64 rest transform of each joint relative to its parent."""
    bind_world: np.ndarray
    """[J, 4, 4] float64 rig-space bind transform of each joint (rest_local composed along the chain)."""
    joint_x: np.ndarray
    """[J] float32 x of each joint along the body axis."""
    skin_indices: np.ndarray
    """[V, K<=4] int32 joint indices influencing each vertex."""
    skin_weights: np.ndarray
    """[V, K<=4] float32 weights >= 0, each row summing to 1."""
    parts: tuple[tuple[str, int, int], ...] = ()
    """Optional named vertex ranges (name, start, stop), e.g. ("caudal_fin", 900, 1180)."""
    agent: str = "fish"
    """What one instance of the rig is, as exports name each one: ``fish_0007``, ``bird_0007``."""
    stripes: int = 0
    """Dark horizontal stripes along the flank (rigs/shading.py draws them into the vertex colours)."""
    pattern: object = None
    """The rig's rigs.shading.ColorPattern (a back colour, spots, fin tips), None for countershading only."""

    def __post_init__(self) -> None:
        coerce = {
            "points": np.float32, "normals": np.float32, "faces": np.int32,
            "rest_local": np.float64, "bind_world": np.float64, "joint_x": np.float32,
            "skin_indices": np.int32, "skin_weights": np.float32,
        }
        for field, dtype in coerce.items():
            object.__setattr__(self, field, np.ascontiguousarray(getattr(self, field), dtype=dtype))
        object.__setattr__(self, "joint_names", tuple(str(n) for n in self.joint_names))
        object.__setattr__(self, "parts", tuple((str(n), int(a), int(b)) for n, a, b in self.parts))
        self.validate()

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    @property
    def num_points(self) -> int:
        return int(self.points.shape[0])

    @property
    def parent_indices(self) -> np.ndarray:
        """[J] int32 index of each joint's parent (-1 for the root), derived from the joint paths."""
        index = {name: i for i, name in enumerate(self.joint_names)}
        parents = [index.get(name.rpartition("/")[0], -1) if "/" in name else -1 for name in self.joint_names]
        return np.asarray(parents, dtype=np.int32)

    def part(self, name: str) -> slice:
        """Vertex slice of a named part; KeyError if the rig has no such part."""
        for part_name, start, stop in self.parts:
            if part_name == name:
                return slice(start, stop)
        raise KeyError(f"rig {self.name!r} has no part {name!r}; parts: {[p[0] for p in self.parts]}")

    def validate(self) -> None:
        """Raise ValueError if shapes, indices, weights or transforms are inconsistent."""
        v, j = self.points.shape[0] if self.points.ndim == 2 else -1, len(self.joint_names)

        def need(cond: bool, msg: str) -> None:
            if not cond:
                raise ValueError(f"Rig {self.name!r}: {msg}")

        need(self.agent.isidentifier(), f"agent must be a name usable in a prim path, got {self.agent!r}")
        need(self.points.ndim == 2 and self.points.shape[1] == 3 and v > 0, f"points must be [V, 3], got {self.points.shape}")
        need(self.normals.shape == (v, 3), f"normals must be {(v, 3)}, got {self.normals.shape}")
        need(self.faces.ndim == 2 and self.faces.shape[1] == 3 and self.faces.shape[0] > 0,
             f"faces must be [F, 3], got {self.faces.shape}")
        need(bool(np.all((self.faces >= 0) & (self.faces < v))), "faces index outside [0, V)")
        for name in ("points", "normals", "rest_local", "bind_world", "joint_x", "skin_weights"):
            need(bool(np.all(np.isfinite(getattr(self, name)))), f"{name} holds NaN or infinite values")

        need(j > 0, "needs at least one joint")
        need(len(set(self.joint_names)) == j, "joint names must be unique")
        parents = self.parent_indices
        for i, (name, parent) in enumerate(zip(self.joint_names, parents)):
            need(not name.startswith("/") and not name.endswith("/") and "" not in name.split("/"),
                 f"joint path {name!r} is malformed")
            need("/" not in name or 0 <= parent < i, f"joint {name!r} must come after its parent")
        need(self.rest_local.shape == (j, 4, 4), f"rest_local must be {(j, 4, 4)}, got {self.rest_local.shape}")
        need(self.bind_world.shape == (j, 4, 4), f"bind_world must be {(j, 4, 4)}, got {self.bind_world.shape}")
        need(self.joint_x.shape == (j,), f"joint_x must be {(j,)}, got {self.joint_x.shape}")
        composed = local_to_world(self.rest_local, parents)
        need(bool(np.allclose(composed, self.bind_world, atol=_BIND_TOL)),
             "bind_world is not rest_local composed along the chain")
        need(bool(np.allclose(self.bind_world[:, 3, 0], self.joint_x, atol=1e-5)),
             "joint_x does not match the bind translations")

        k = self.skin_indices.shape[1] if self.skin_indices.ndim == 2 else -1
        need(self.skin_indices.ndim == 2 and self.skin_indices.shape[0] == v and 1 <= k <= 4,
             f"skin_indices must be [V, K<=4], got {self.skin_indices.shape}")
        need(self.skin_weights.shape == self.skin_indices.shape,
             f"skin_weights shape {self.skin_weights.shape} != skin_indices shape {self.skin_indices.shape}")
        need(bool(np.all((self.skin_indices >= 0) & (self.skin_indices < j))), "skin_indices outside [0, J)")
        need(bool(np.all(self.skin_weights >= 0)), "skin_weights must be non-negative")
        need(bool(np.allclose(self.skin_weights.sum(axis=1), 1.0, atol=_WEIGHT_TOL)),
             "skin_weights rows must sum to 1")

        for name, start, stop in self.parts:
            need(0 <= start <= stop <= v, f"part {name!r} range [{start}, {stop}) outside [0, {v}]")
