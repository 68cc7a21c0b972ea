"""The bio-inspired rule reward r^B after DeepFoids (Ishiwaka et al. 2022), in [0, 1].

The mean of five terms, each in [0, 1]:

* collision: 0 on a collision with a wall, the surface or another fish, else 1;
* personal space: 1 while the nearest neighbour is in the species' comfortable band
  comfort_distance_bl = [lo, hi] body lengths, falling linearly to 0 at the collision distance below it
  and exponentially above it (0.5 with no neighbour in sight);
* wall and surface avoidance: clearance to the nearest wall, surface or bottom over wall_look_bl body
  lengths, clipped;
* preferred depth: a Gaussian of the depth's distance to the species' preferred depth (birds: the
  height above the ground; walkers are always on it);
* speed preference: a Gaussian of the speed's distance to the species' cruise speed (birds: their own,
  with the species' speed_jitter).
"""

import dataclasses

import taichi as ti


@dataclasses.dataclass(frozen=True)
class BioRewardConfig:
    """Constants of r^B (DeepFoids publishes the rules, not the constants; these are ours)."""

    wall_look_bl: float = 1.5
    """Clearance to walls, surface and bottom below which the avoidance term falls, in body lengths of
    the species (1.5 m for a 1 m tuna, 5.6 cm for a zebrafish; birds: at least wall_look_s of flight at
    the cruise speed). A look-ahead in metres asked a 3.7 cm zebrafish to keep 40 body lengths from every wall."""
    wall_look_s: float = 1.0
    """Birds: the avoidance term's look-ahead in seconds at the cruise speed."""
    depth_sigma_fraction: float = 0.3
    """Width of the preferred-depth Gaussian, as a fraction of the cage depth."""
    speed_sigma_fraction: float = 0.5
    """Width of the speed Gaussian, as a fraction of the species' speed range."""


NUM_BIO_TERMS = 5
BIO_TERMS = ("collision", "personal_space", "walls", "depth", "speed")


@ti.data_oriented
class BioReward:
    """r^B for every agent of a School in training mode (collision flags must be current)."""

    def __init__(self, school, config: BioRewardConfig = BioRewardConfig()):
        self.school = school
        self.config = config
        s = school.species
        lo, hi = s.speed_range
        self.cruise = float(lo + 0.4 * (hi - lo))
        self.speed_sigma = float(max(config.speed_sigma_fraction * (hi - lo), 1e-3))
        self.preferred_y = float(school.preferred_y)
        self.depth_sigma = float(config.depth_sigma_fraction * school.cage_config.depth)
        self.comfort_lo, self.comfort_hi = (float(b) for b in s.comfort_distance_bl)
        look = config.wall_look_bl * float(s.body_length)
        self.wall_look = float(max(look, config.wall_look_s * self.cruise) if school.bird else look)

    @ti.func
    def terms(self, i):
        """The five terms of agent i as a 5-vector."""
        s = self.school
        collision = 1.0 - ti.cast(s.collided[i], ti.f32)
        space = 0.5
        if s.grid.nbr_count[i] > 0:
            d = ti.sqrt(s.grid.nbr_d2[i, 0]) / s.body_length[i]
            lo, hi, col = self.comfort_lo, self.comfort_hi, s.collision_bl
            if d < lo:
                space = ti.max((d - col) / (lo - col), 0.0)
            elif d > hi:
                space = ti.exp(-(d - hi) / hi)
            else:
                space = 1.0
        clearance, _ = s.cage.clearance(s.pos[i])
        walls = ti.min(ti.max(clearance / self.wall_look, 0.0), 1.0)
        depth = ti.exp(-(((s.pos[i][1] - self.preferred_y) / self.depth_sigma) ** 2))
        cruise = self.cruise
        if ti.static(s.bird):
            cruise *= s.speed_scale[i]  # each bird's own cruise speed
        speed = ti.exp(-(((s.speed[i] - cruise) / self.speed_sigma) ** 2))
        return ti.Vector([collision, space, walls, depth, speed])
