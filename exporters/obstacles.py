"""The shot's obstacle meshes as the exporters take them (USD: exporters/usd.py ``write_obstacles``; glTF:
exporters/gltf.py). numpy only."""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["ObstacleMesh", "obstacle_names", "rigid_pose"]


@dataclasses.dataclass(frozen=True, eq=False)
class ObstacleMesh:
    """An obstacle of the shot for the export: a triangle mesh (closed; a floor's square), ``vertices`` [V, 3] (m), ``faces``
    [F, 3], in the world when ``matrices`` is None, else in its own frame placed at frame ``t`` by ``matrices[t]``
    (4x4, world from local, column vectors, a rotation and a translation; one per frame of the shot)."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    matrices: np.ndarray | None = None
    color: tuple = (0.45, 0.42, 0.38)

    def frame_matrices(self, frames: int) -> np.ndarray | None:
        """``matrices`` as float64 [frames, 4, 4] (None for a static obstacle); a ValueError for another count."""
        if self.matrices is None:
            return None
        matrices = np.asarray(self.matrices, np.float64)
        if matrices.shape != (frames, 4, 4):
            raise ValueError(f"obstacle {self.name}: matrices of shape {matrices.shape} for {frames} frames")
        return matrices


def obstacle_names(obstacles, identifier) -> list[str]:
    """Each obstacle's name made valid by ``identifier`` (the writer's own rule) and unique: rock, rock_1, ..."""
    names, used = [], set()
    for obstacle in obstacles:
        name = base = identifier(obstacle.name)
        k = 0
        while name in used:
            k += 1
            name = f"{base}_{k}"
        used.add(name)
        names.append(name)
    return names


def rigid_pose(matrices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Translations [T, 3] and rotations [T, 4] (w, x, y, z; consecutive ones in one hemisphere) of rigid 4x4
    matrices [T, 4, 4] (column vectors); a ValueError for a matrix that scales, shears or mirrors."""
    m = np.asarray(matrices, np.float64)
    r = m[:, :3, :3]
    if not (np.allclose(r @ r.transpose(0, 2, 1), np.eye(3), atol=1e-6) and np.all(np.linalg.det(r) > 0)):
        raise ValueError("an exported obstacle's motion must be rigid (a rotation and a translation)")
    # Shepperd's method: from the largest of the four squared components, so that no division is by a small one
    t = np.trace(r, axis1=1, axis2=2)
    cands = np.stack([1 + t, 1 + 2 * r[:, 0, 0] - t, 1 + 2 * r[:, 1, 1] - t, 1 + 2 * r[:, 2, 2] - t], axis=1)
    k = np.argmax(cands, axis=1)
    q = np.empty((len(m), 4))
    for i, (rot, big) in enumerate(zip(r, k)):
        s = 2.0 * np.sqrt(cands[i, big])
        if big == 0:
            q[i] = [s / 4, (rot[2, 1] - rot[1, 2]) / s, (rot[0, 2] - rot[2, 0]) / s, (rot[1, 0] - rot[0, 1]) / s]
        elif big == 1:
            q[i] = [(rot[2, 1] - rot[1, 2]) / s, s / 4, (rot[0, 1] + rot[1, 0]) / s, (rot[0, 2] + rot[2, 0]) / s]
        elif big == 2:
            q[i] = [(rot[0, 2] - rot[2, 0]) / s, (rot[0, 1] + rot[1, 0]) / s, s / 4, (rot[1, 2] + rot[2, 1]) / s]
        else:
            q[i] = [(rot[1, 0] - rot[0, 1]) / s, (rot[0, 2] + rot[2, 0]) / s, (rot[1, 2] + rot[2, 1]) / s, s / 4]
    for i in range(1, len(q)):
        if np.dot(q[i], q[i - 1]) < 0:
            q[i] = -q[i]
    return m[:, :3, 3].copy(), q
