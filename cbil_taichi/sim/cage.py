"""Cage geometry as Taichi functions: clearance to the walls, projection inside, avoidance push, with the
obstacles inside the cage (sim/obstacles.py) in all three: one clearance for the clamp, the observation, the
bio reward and the rule controllers' avoidance. Without obstacles their code is compiled out.

Shapes: a box, a vertical cylinder, or a ring (a cylinder with a cylindrical island at its centre: an
annular corridor, whose inner wall counts as a side wall everywhere the outer one does).

Fish live under the water surface (top y = 0, bottom y = -depth); birds over the ground (bottom
y = 0, top y = depth). A top that is not a ``surface`` (open sky) is no wall: it is left out of the
clearance and the projection and kept only in the avoidance push, as a soft altitude band. Walking
agents (``planar``) stay on the bottom plane: only the side walls count.
"""


import taichi as ti

from ..config import CageConfig


@ti.data_oriented
class CageGeometry:
    """Box, vertical cylinder or ring, centred on x = z = 0, top at y = 0, bottom at y = -depth."""

    def __init__(self, cage: CageConfig, kind: str = "fish", planar: bool = False, obstacles=None):
        from .obstacles import ObstacleField

        self.config = cage
        self.obstacles = obstacles if obstacles is not None else ObstacleField.empty()
        self.has_obstacles = bool(self.obstacles.active)
        self.is_cylinder = cage.is_round  # the outer side wall is a circle (cylinder or ring)
        self.is_ring = cage.shape == "ring"
        hx, _, hz = cage.half_extents
        self.half_x = float(hx)
        self.half_z = float(hz)
        self.radius = float(cage.radius)
        self.inner_radius = float(cage.inner_radius)
        bottom, top = cage.bounds_y(kind)
        self.top = float(top)
        self.bottom = float(bottom)
        self.ceiling = bool(cage.surface)
        self.planar = bool(planar)

    @property
    def bounds(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Axis-aligned bounding box (lo, hi) of the cage."""
        return ((-self.half_x, self.bottom, -self.half_z), (self.half_x, self.top, self.half_z))

    def inside_horizontal(self, points, pad=0.0):
        """numpy: bool [...] whether each point [..., 3] is at least ``pad`` inside every side wall."""
        return self.config.side_clearance(points) >= pad

    @ti.func
    def side_clearance(self, p):
        """Horizontal distance to the side wall and the inward unit normal of the nearest side."""
        dist = 0.0
        normal = ti.Vector([0.0, 0.0, 0.0])
        if ti.static(self.is_cylinder):
            r = ti.sqrt(p[0] * p[0] + p[2] * p[2])
            radial = ti.Vector([1.0, 0.0, 0.0])  # outward from the axis
            if r > 1e-6:
                radial = ti.Vector([p[0] / r, 0.0, p[2] / r])
            dist = self.radius - r
            normal = -radial
            if ti.static(self.is_ring):
                if r - self.inner_radius < dist:
                    dist = r - self.inner_radius
                    normal = radial
        else:
            dx = self.half_x - ti.abs(p[0])
            dz = self.half_z - ti.abs(p[2])
            if dx < dz:
                dist = dx
                normal = ti.Vector([-1.0 if p[0] > 0 else 1.0, 0.0, 0.0])
            else:
                dist = dz
                normal = ti.Vector([0.0, 0.0, -1.0 if p[2] > 0 else 1.0])
        return dist, normal

    @ti.func
    def clearance(self, p):
        """Distance to the nearest wall, surface or bottom (negative outside), and its inward normal."""
        dist, normal = self.side_clearance(p)
        if ti.static(not self.planar):
            d_top = self.top - p[1]
            d_bottom = p[1] - self.bottom
            if ti.static(self.ceiling):
                if d_top < dist:
                    dist = d_top
                    normal = ti.Vector([0.0, -1.0, 0.0])
            if d_bottom < dist:
                dist = d_bottom
                normal = ti.Vector([0.0, 1.0, 0.0])
        if ti.static(self.has_obstacles):
            d_obs, n_obs = self.obstacles.distance(p)
            if d_obs < dist:
                dist = d_obs
                normal = n_obs
        return dist, normal

    @ti.func
    def clamp_inside(self, p, margin):
        """The point nearest to ``p`` that is at least ``margin`` inside every wall."""
        q = p
        if ti.static(self.planar):
            q[1] = self.bottom
        elif ti.static(self.ceiling):
            q[1] = ti.min(ti.max(q[1], self.bottom + margin), self.top - margin)
        else:
            q[1] = ti.max(q[1], self.bottom + margin)
        if ti.static(self.is_cylinder):
            r = ti.sqrt(q[0] * q[0] + q[2] * q[2])
            r_max = self.radius - margin
            if r > r_max:
                q[0] *= r_max / r
                q[2] *= r_max / r
            if ti.static(self.is_ring):
                r_min = ti.min(self.inner_radius + margin, r_max)
                if r < r_min:
                    if r > 1e-6:
                        q[0] *= r_min / r
                        q[2] *= r_min / r
                    else:
                        q[0] = r_min
        else:
            q[0] = ti.min(ti.max(q[0], -self.half_x + margin), self.half_x - margin)
            q[2] = ti.min(ti.max(q[2], -self.half_z + margin), self.half_z - margin)
        if ti.static(self.has_obstacles):
            q = self.obstacles.push_out(q, margin)
        return q

    @ti.func
    def avoidance(self, p, look):
        """Inward push from every wall closer than ``look``, growing quadratically as it nears."""
        push = ti.Vector([0.0, 0.0, 0.0])
        d_side, n_side = self.side_clearance(p)
        if ti.static(not self.is_cylinder):
            # a box has two side walls that can be near at once (corners)
            for axis in ti.static([0, 2]):
                half = self.half_x if axis == 0 else self.half_z
                d = half - ti.abs(p[axis])
                if d < look:
                    w = 1.0 - ti.max(d, 0.0) / look
                    push[axis] += (-1.0 if p[axis] > 0 else 1.0) * w * w
        elif ti.static(self.is_ring):
            # a narrow corridor has both walls near at once
            r = ti.sqrt(p[0] * p[0] + p[2] * p[2])
            radial = ti.Vector([1.0, 0.0, 0.0])
            if r > 1e-6:
                radial = ti.Vector([p[0] / r, 0.0, p[2] / r])
            d_out = self.radius - r
            if d_out < look:
                w = 1.0 - ti.max(d_out, 0.0) / look
                push -= radial * w * w
            d_in = r - self.inner_radius
            if d_in < look:
                w = 1.0 - ti.max(d_in, 0.0) / look
                push += radial * w * w
        else:
            if d_side < look:
                w = 1.0 - ti.max(d_side, 0.0) / look
                push += n_side * w * w
        if ti.static(not self.planar):
            d_top = self.top - p[1]
            if d_top < look:
                w = 1.0 - ti.max(d_top, 0.0) / look
                push[1] -= w * w
            d_bottom = p[1] - self.bottom
            if d_bottom < look:
                w = 1.0 - ti.max(d_bottom, 0.0) / look
                push[1] += w * w
        if ti.static(self.has_obstacles):
            push += self.obstacles.avoidance(p, look)
        return push
