"""The School: E environments x N agents in Taichi fields, stepped by actions.

State per agent is the paper's (section 3.2): forward direction d, position p, rotation q and
forward speed v, kept as yaw / pitch angles from which d and q are derived (no roll). An action
(a0, a1, a2) in [-1, 1]^3 changes speed, yaw and pitch by at most the species' limits per step:

    v   <- clamp(v + a0 * max_acceleration * dt, min_speed, max_speed)
    psi <- psi + a1 * max_yaw                 theta <- clamp(theta + a2 * max_pitch, +-pitch_limit)
    p   <- p + v * d(psi, theta) * dt

Birds (species ``kind = "bird"``) live over the ground plane y = 0 (cage.py). Flying (``mode =
"fly"``), the speed feels gravity, v <- v + a0 max_dv - g sin(theta) dt, and never drops below the
stall speed min_speed; the climb is limited to climb_limit (none at all at the stall speed, full
from a quarter of the speed range above it) and the dive to pitch_limit; and the bird banks into
turns, roll phi -> -atan(yaw rate x v / g) (a coordinated turn; clipped to max_bank, eased in over
BANK_TIME), carried in the orientation q. Walking (``mode = "walk"``) keeps the agents on the ground
at walk speeds with no pitch or roll: a 2D school.

After the move the grid is rebuilt and every agent's K nearest neighbours found (ready for the next
controller call). Collisions then depend on the mode: 'animation' projects overlapping agents apart
and back inside the cage; 'training' leaves positions alone and flags each agent that touched a wall
or another agent in ``collided`` (the paper ends that agent's episode).
"""


import dataclasses
import math

import numpy as np
import taichi as ti

from ..config import CageConfig, SimConfig, SpeciesConfig
from ..errors import UserError
from .cage import CageGeometry
from .grid import SpatialGrid
from .orientation import forward_from_angles, quat_from_angles, quat_from_angles_roll, wrap_angle

WALL_MARGIN_BL = 0.3
"""Closest an agent's centre may come to a wall, in body lengths (keeps the body inside the net)."""

SETTLED_FRACTION = 0.9
"""Another projection pass runs only while some pair is closer than this fraction of the collision
distance: the last few percent of an overlap are left to the next step instead of costing more
passes (a pass costs as much as a third of the step at 10,000 agents)."""

HEADINGS = ("random", "clockwise", "counterclockwise", "aligned", "spread")

GRAVITY = 9.81
"""m/s^2: what a flying bird trades speed against when it climbs, and banks against in a turn."""
BANK_TIME = 0.2
"""Seconds over which a bird's bank follows its turn rate (a roll is not instantaneous)."""
STALL_BAND = 0.25
"""Fraction of the flight speed range above the stall speed over which the climb limit grows to full."""


@dataclasses.dataclass(frozen=True)
class AgentVariation:
    """Per-agent look and size, drawn from the seed: [E*N] arrays."""

    body_lengths: np.ndarray
    colors: np.ndarray
    phase_offsets: np.ndarray
    speed_scales: np.ndarray | None = None
    """Each agent's speed range over the species' (birds with speed_jitter; None: all 1)."""


@ti.data_oriented
class School:
    """Fields for ``sim.num_envs * sim.num_agents`` agents; agent i lives in env i // num_agents."""

    def __init__(self, species: SpeciesConfig, cage: CageConfig, sim: SimConfig,
                 neighbour_radius: float | None = None, obstacles=None):
        """``neighbour_radius`` overrides the species' perception radius (a task may look further); ``obstacles``
        (a sim/obstacles.ObstacleField) are meshes inside the cage that every fish's body keeps out of."""
        self.species = species
        self.cage_config = cage
        self.glancing_sin = float(math.sin(math.radians(cage.glancing_deg)))
        self.sim = sim
        if species.kind == "fish" and not cage.surface:
            raise UserError(f"cage: surface = false (open sky) is for birds; {species.name} is a fish, "
                            "set surface = true")
        self.bird = species.kind == "bird"
        self.flying = species.flying
        self.walking = species.walking
        self.cage = CageGeometry(cage, species.kind, planar=self.walking, obstacles=obstacles)
        self.num_envs = sim.num_envs
        self.agents_per_env = sim.num_agents
        self.num_agents = sim.num_envs * sim.num_agents
        self.dt = float(sim.dt)
        self.training = sim.mode == "training"
        m = self.num_agents

        self.pos = ti.Vector.field(3, ti.f32, m)
        self.fwd = ti.Vector.field(3, ti.f32, m)
        self.quat = ti.Vector.field(4, ti.f32, m)
        self.yaw = ti.field(ti.f32, m)
        self.pitch = ti.field(ti.f32, m)
        self.speed = ti.field(ti.f32, m)
        self.turn_rate = ti.field(ti.f32, m)
        self.roll = ti.field(ti.f32, m)
        self.speed_scale = ti.field(ti.f32, m)
        self.body_length = ti.field(ti.f32, m)
        self.collided = ti.field(ti.i32, m)
        self._delta = ti.Vector.field(3, ti.f32, m)
        self._violations = ti.field(ti.i32, ())

        self.min_speed, self.max_speed = (float(v) for v in species.speed_range)
        self.climb_limit = float(species.climb_limit_rad)
        self.max_bank = float(species.max_bank_rad)
        self.stall_band = float(max(STALL_BAND * (self.max_speed - self.min_speed), 1e-3))
        self.bank_alpha = float(min(1.0, sim.dt / BANK_TIME))
        self.max_dv = float(species.max_acceleration * sim.dt)
        self.max_yaw = float(species.max_yaw_rad)
        self.max_pitch = float(species.max_pitch_rad)
        self.pitch_limit = float(species.pitch_limit_rad)
        self.collision_bl = float(species.collision_distance)
        self.neighbour_radius = float(neighbour_radius or species.neighbour_radius)
        lo, hi = self.cage.bounds
        self.grid = SpatialGrid(self.num_envs, self.agents_per_env, lo, hi,
                                max_radius=self.neighbour_radius,
                                max_neighbours=species.num_neighbours)
        self.variation: AgentVariation | None = None
        self.step_count = 0

    @property
    def preferred_y(self) -> float:
        """World y the species prefers: preferred_depth below the surface (fish), that height above
        the ground (flying birds; capped at the volume's top), the ground itself (walking)."""
        s, depth = self.species, self.cage_config.depth
        if self.walking:
            return 0.0
        if self.bird:
            return float(min(s.preferred_depth, depth))
        return -min(s.preferred_depth, depth)

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | None = None, heading: str = "random", spread_deg: float = 45.0) -> None:
        """Place every agent without overlap inside the cage, facing by ``heading``.

        ``heading``: 'random' (uniform yaw), 'clockwise' / 'counterclockwise' (tangent to the cage
        axis, seen from above, with a little noise), 'aligned' (all along +X, with noise) or
        'spread' (a random direction per environment, each agent within +-``spread_deg`` of it:
        the paper's "rotation ... within a limited range").
        """
        if heading not in HEADINGS:
            raise UserError(f"heading '{heading}' must be one of {', '.join(HEADINGS)}")
        seed = self.sim.seed if seed is None else seed
        rng = np.random.default_rng(seed)
        s = self.species
        n, e = self.agents_per_env, self.num_envs
        lengths = s.body_length * np.clip(1.0 + s.body_length_jitter * rng.standard_normal(e * n), 0.7, 1.3)
        colors = np.clip(np.asarray(s.color) + s.color_jitter * rng.standard_normal((e * n, 3)), 0.0, 1.0)
        phases = rng.uniform(0.0, 2.0 * np.pi, e * n)
        scales = np.ones(e * n, np.float32)
        if s.speed_jitter > 0:  # a stream of its own: the draws above stay those of a species without it
            extra = np.random.default_rng([seed, 12])
            scales = np.clip(1.0 + s.speed_jitter * extra.standard_normal(e * n), 0.7, 1.3).astype(np.float32)
        self.variation = AgentVariation(lengths.astype(np.float32), colors.astype(np.float32),
                                        phases.astype(np.float32), scales)
        self.body_length.from_numpy(lengths.astype(np.float32))
        self.speed_scale.from_numpy(scales)
        self.step_count = 0
        self.reset_envs(np.arange(e), rng, heading, spread_deg)

    def reset_envs(self, envs, rng: np.random.Generator, heading: str = "random",
                   spread_deg: float = 45.0) -> None:
        """Lay out the agents of environments ``envs`` afresh (positions, headings, speeds),
        keeping their sizes and looks; the neighbour lists are refreshed."""
        s, n = self.species, self.agents_per_env
        envs = np.asarray(envs, np.int64)
        lengths = self.variation.body_lengths
        pos = np.concatenate([self._spawn_positions(rng, lengths[k * n:(k + 1) * n]) for k in envs])
        count = len(pos)
        yaw = rng.uniform(-np.pi, np.pi, count)
        if heading in ("clockwise", "counterclockwise"):
            sign = 1.0 if heading == "clockwise" else -1.0
            # tangent d* = up x (c - p) for clockwise seen from above (paper, circling task)
            tangent = sign * np.stack([-pos[:, 2], np.zeros(count), pos[:, 0]], axis=1)
            yaw = np.arctan2(-tangent[:, 2], tangent[:, 0]) + rng.normal(0.0, 0.15, count)
        elif heading == "aligned":
            yaw = rng.normal(0.0, 0.15, count)
        elif heading == "spread":
            base = np.repeat(rng.uniform(-np.pi, np.pi, len(envs)), n)
            yaw = base + np.radians(spread_deg) * rng.uniform(-1.0, 1.0, count)
        pitch = rng.uniform(-0.1, 0.1, count)
        lo_v, hi_v = s.speed_range
        speed = rng.uniform(lo_v, lo_v + 0.5 * (hi_v - lo_v), count)
        if self.walking:
            pitch[:] = 0.0
        ids = (envs[:, None] * n + np.arange(n)[None, :]).reshape(-1)
        self._write_rows(ids.astype(np.int32), pos.astype(np.float32), yaw.astype(np.float32),
                         pitch.astype(np.float32), speed.astype(np.float32))
        self._find_neighbours()

    def place(self, positions: np.ndarray, yaw: np.ndarray, pitch: np.ndarray, speeds: np.ndarray) -> None:
        """Move every agent to ``positions`` [M, 3] facing ``yaw`` and ``pitch`` [M] at ``speeds`` [M], keeping
        their sizes and looks (a shot's own layout: a school at the start of its path)."""
        m = self.num_agents
        self._write_rows(np.arange(m, dtype=np.int32), np.asarray(positions, np.float32).reshape(m, 3),
                         np.asarray(yaw, np.float32).reshape(m), np.asarray(pitch, np.float32).reshape(m),
                         np.asarray(speeds, np.float32).reshape(m))
        self._find_neighbours()

    def respawn(self, agents, rng: np.random.Generator, tries: int = 64) -> None:
        """Move ``agents`` to free random places in their environment, with random headings (the
        paper's collision ends the agent's episode; it starts again elsewhere). Call
        :meth:`refresh_neighbours` after the last respawn of a step."""
        agents = np.asarray(agents, np.int64)
        if len(agents) == 0:
            return
        all_pos = self.pos.to_numpy()
        lengths = self.variation.body_lengths
        lo, hi = (np.asarray(b, float) for b in self.cage.bounds)
        new_pos = np.zeros((len(agents), 3), np.float32)
        for k, i in enumerate(agents):
            env = i // self.agents_per_env
            others = np.delete(np.arange(env * self.agents_per_env, (env + 1) * self.agents_per_env),
                               i - env * self.agents_per_env)
            # half a metre from the walls in a sea cage, two body lengths in a small tank
            pad = lengths[i] * max(WALL_MARGIN_BL, 0.5) + min(0.5, 2.0 * lengths[i])
            pad = np.minimum(pad, 0.45 * (hi - lo))
            c_lo, c_hi = lo + pad, hi - pad
            if self.bird and len(others):
                # a bird rejoins its flock (a sky-sized volume is mostly empty)
                reach = 2.0 * s_comfort(self.species, lengths[i])
                c_lo = np.clip(all_pos[others].min(axis=0) - reach, c_lo, c_hi)
                c_hi = np.clip(all_pos[others].max(axis=0) + reach, c_lo, c_hi)
            cand = rng.uniform(c_lo, c_hi, (tries, 3))
            if self.walking:
                cand[:, 1] = self.cage.bottom
            if self.cage.is_cylinder and self.bird and len(others):
                # near the flock, pulled inside the cylinder
                r = np.hypot(cand[:, 0], cand[:, 2])
                pad_r = min(float(pad[0]), 0.45 * (self.cage.radius - self.cage.inner_radius))
                scale = np.clip(r, self.cage.inner_radius + pad_r, self.cage.radius - pad_r) / np.maximum(r, 1e-9)
                cand[:, 0] *= scale
                cand[:, 2] *= scale
            elif self.cage.is_cylinder:
                cand[:, [0, 2]] = self._annulus_samples(rng, tries, float(pad[0]))
            gaps = np.linalg.norm(cand[:, None, :] - all_pos[others][None, :, :], axis=2).min(axis=1) \
                if len(others) else np.full(tries, np.inf)
            if self.cage.has_obstacles:  # not inside a rock (should every try be: it collides and comes back)
                gaps = np.where(self.cage.obstacles.sample(cand)[0] > float(pad.min()), gaps, -1.0)
            best = cand[int(np.argmax(gaps))]
            new_pos[k] = best
            all_pos[i] = best
        count = len(agents)
        s = self.species
        pitch = rng.uniform(-0.1, 0.1, count).astype(np.float32)
        self._write_rows(agents.astype(np.int32), new_pos, rng.uniform(-np.pi, np.pi, count).astype(np.float32),
                         pitch * (0.0 if self.walking else 1.0),
                         rng.uniform(*s.speed_range, count).astype(np.float32))

    def _annulus_samples(self, rng: np.random.Generator, count: int, pad: float) -> np.ndarray:
        """``count`` (x, z) points uniform over the round cage's floor kept ``pad`` from its walls; the pad is
        at most 0.3 of the corridor's width, so a ring a few body lengths wide still leaves a band between
        its walls (a respawn clamped onto one radius would sit inside the inner wall's margin)."""
        r_in, r_out = self.cage.inner_radius, self.cage.radius
        pad = min(pad, 0.3 * (r_out - r_in))
        r = np.sqrt(rng.uniform((r_in + pad) ** 2, (r_out - pad) ** 2, count))
        theta = rng.uniform(-np.pi, np.pi, count)
        return np.stack([r * np.cos(theta), r * np.sin(theta)], axis=1)

    def refresh_neighbours(self) -> None:
        """Rebuild the grid and neighbour lists after positions were set from outside a step."""
        self._find_neighbours()

    @ti.kernel
    def _write_rows(self, ids: ti.types.ndarray(), pos: ti.types.ndarray(), yaw: ti.types.ndarray(),
                    pitch: ti.types.ndarray(), speed: ti.types.ndarray()):
        for k in range(ids.shape[0]):
            i = ids[k]
            self.pos[i] = ti.Vector([pos[k, 0], pos[k, 1], pos[k, 2]])
            self.yaw[i] = yaw[k]
            self.pitch[i] = pitch[k]
            self.speed[i] = speed[k]
            self.fwd[i] = forward_from_angles(yaw[k], pitch[k])
            self.quat[i] = quat_from_angles(yaw[k], pitch[k])
            self.turn_rate[i] = 0.0
            self.roll[i] = 0.0
            self.collided[i] = 0

    def _spawn_positions(self, rng: np.random.Generator, lengths: np.ndarray) -> np.ndarray:
        """Jittered-lattice sample of len(lengths) points, pairwise apart by the collision distance."""
        n = len(lengths)
        lo, hi = (np.asarray(b, float) for b in self.cage.bounds)
        pad = lengths.max() * max(WALL_MARGIN_BL, 0.5)
        lo, hi = lo + pad, hi - pad
        min_gap = self.collision_bl * lengths.max() * 1.05
        if self.bird:
            return self._spawn_flock(rng, lengths, lo, hi, min_gap)
        if np.any(hi <= lo):
            raise UserError(f"the cage is too small for {self.species.name} of {lengths.max():.2f} m; "
                            "make the cage larger")
        spacing = (np.prod(hi - lo) / n) ** (1.0 / 3.0)
        while True:
            if spacing < min_gap:
                raise UserError(f"{n} {self.species.name} do not fit in the cage without touching; "
                                "use fewer agents or a larger cage")
            axes = [np.arange(l + spacing / 2, h, spacing) for l, h in zip(lo, hi)]
            pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
            pts = pts[self.cage.inside_horizontal(pts, pad)]
            if self.cage.has_obstacles:
                pts = pts[self.cage.obstacles.sample(pts)[0] > pad + min_gap]
            if len(pts) >= n:
                break
            spacing *= 0.93
        chosen = pts[rng.choice(len(pts), n, replace=False)]
        jitter = max(0.0, (spacing - min_gap) / 2) * 0.95
        placed = chosen + rng.uniform(-jitter, jitter, chosen.shape)
        if self.cage.has_obstacles:  # a jitter into a rock is undone (the lattice point is clear of it)
            placed = np.where((self.cage.obstacles.sample(placed)[0] > pad)[:, None], placed, chosen)
        return placed

    def _spawn_flock(self, rng, lengths, lo, hi, min_gap) -> np.ndarray:
        """Birds start as one flock at the preferred height, on a jittered lattice at the middle of
        the comfortable spacing (a flat one for walkers), not spread over the whole sky."""
        n = len(lengths)
        spacing = max(s_comfort(self.species, float(lengths.mean())), min_gap * 1.2)
        dims = 2 if self.walking else 3
        side = spacing * math.ceil(n ** (1.0 / dims) - 1e-9)
        centre = np.array([0.0, self.preferred_y, 0.0])
        half = np.full(3, side / 2)
        if self.walking:
            half[1] = 0.0
        else:
            half[1] = min(half[1], 0.25 * side)  # flocks are flatter than they are wide
        box_lo, box_hi = np.maximum(centre - half, lo), np.minimum(centre + half, hi)
        if self.walking:
            box_lo[1] = box_hi[1] = self.cage.bottom
        extent = np.maximum(box_hi - box_lo, 0.0)
        if dims == 2 and extent[0] * extent[2] < n * min_gap ** 2 or \
                dims == 3 and np.prod(extent) < n * min_gap ** 3:
            raise UserError(f"{n} {self.species.name} do not fit in the cage without touching; "
                            "use fewer agents or a larger cage")
        while True:
            axes = [np.arange(l + spacing / 2, h, spacing) if h - l > spacing else np.array([(l + h) / 2])
                    for l, h in zip(box_lo, box_hi)]
            pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
            if self.cage.is_cylinder:
                pts = pts[self.cage.inside_horizontal(pts, lengths.max())]
            if len(pts) >= n:
                break
            spacing *= 0.93
            if spacing < min_gap:
                raise UserError(f"{n} {self.species.name} do not fit in the cage without touching; "
                                "use fewer agents or a larger cage")
        chosen = pts[rng.choice(len(pts), n, replace=False)]
        jitter = np.full(3, max(0.0, (spacing - min_gap) / 2) * 0.95)
        if self.walking:
            jitter[1] = 0.0
        return chosen + rng.uniform(-jitter, jitter, chosen.shape)

    # ------------------------------------------------------------------ step
    def step(self, actions: np.ndarray) -> None:
        """Advance one dt with ``actions`` [E*N, 3] float32 in [-1, 1] (speed, yaw, pitch): a numpy
        array or a CPU torch tensor, read in place."""
        if tuple(actions.shape) != (self.num_agents, 3) or str(actions.dtype) not in ("float32", "torch.float32"):
            raise ValueError(f"actions must be float32 [{self.num_agents}, 3], got {actions.dtype} {actions.shape}")
        if self.cage.obstacles.moving:  # animated obstacles at the step's end time: the clamp keeps fish out
            self.cage.obstacles.advance(self.dt)
        overlaps = self._advance(actions, self.neighbour_radius)
        for _ in range(self.sim.collision_iterations - 1):
            if overlaps == 0:
                break
            overlaps = self._separate()
        self.step_count += 1

    @ti.kernel
    def _advance(self, actions: ti.types.ndarray(), radius: ti.f32) -> ti.i32:
        """Integrate, rebuild the grid, find neighbours, then flag (training) or make one
        separation pass (animation), in one kernel launch. Returns the overlaps found."""
        self._integrate(actions)
        self.grid.build_func(self.pos)
        self.grid.knn_func(radius)
        overlaps = 0
        if ti.static(self.training):
            self._flag_collisions()
        else:
            overlaps = self._separate_pass()
        return overlaps

    def _find_neighbours(self) -> None:
        self.grid.build(self.pos)
        self.grid.knn(self.neighbour_radius)

    @ti.kernel
    def _derive_orientation(self):
        for i in self.yaw:
            self.fwd[i] = forward_from_angles(self.yaw[i], self.pitch[i])
            self.quat[i] = quat_from_angles(self.yaw[i], self.pitch[i])
            self.roll[i] = 0.0

    @ti.func
    def _integrate(self, actions: ti.template()):
        if ti.static(self.bird):
            self._integrate_bird(actions)
        else:
            self._integrate_fish(actions)

    @ti.func
    def _integrate_bird(self, actions: ti.template()):
        for i in self.yaw:
            a0 = ti.min(ti.max(actions[i, 0], -1.0), 1.0)
            a1 = ti.min(ti.max(actions[i, 1], -1.0), 1.0)
            a2 = ti.min(ti.max(actions[i, 2], -1.0), 1.0)
            yaw = wrap_angle(self.yaw[i] + a1 * self.max_yaw)
            turn = a1 * self.max_yaw / self.dt
            v = 0.0
            pitch = 0.0
            roll = 0.0
            v_min = self.min_speed * self.speed_scale[i]
            v_max = self.max_speed * self.speed_scale[i]
            if ti.static(self.walking):
                v = ti.min(ti.max(self.speed[i] + a0 * self.max_dv, v_min), v_max)
            else:
                old_pitch = self.pitch[i]
                v = self.speed[i] + a0 * self.max_dv - GRAVITY * ti.sin(old_pitch) * self.dt
                v = ti.min(ti.max(v, v_min), v_max)
                climb = self.climb_limit * ti.min(ti.max((v - v_min) / (self.stall_band * self.speed_scale[i]),
                                                         0.0), 1.0)
                pitch = ti.min(ti.max(old_pitch + a2 * self.max_pitch, -self.pitch_limit), self.pitch_limit)
                if pitch > climb:  # near the stall the nose drops, by at most max_pitch a step
                    pitch = ti.max(climb, ti.min(pitch, old_pitch) - self.max_pitch)
                bank = -ti.atan2(turn * v, GRAVITY)
                bank = ti.min(ti.max(bank, -self.max_bank), self.max_bank)
                roll = self.roll[i] + self.bank_alpha * (bank - self.roll[i])
            self.turn_rate[i] = turn
            self.speed[i] = v
            self.yaw[i] = yaw
            self.pitch[i] = pitch
            self.roll[i] = roll
            f = forward_from_angles(yaw, pitch)
            self.fwd[i] = f
            self.quat[i] = quat_from_angles_roll(yaw, pitch, roll)
            p = self.pos[i] + v * self.dt * f
            if ti.static(not self.training):
                p = self.cage.clamp_inside(p, WALL_MARGIN_BL * self.body_length[i])
            elif ti.static(self.walking):
                p[1] = self.cage.bottom
            self.pos[i] = p

    @ti.func
    def _integrate_fish(self, actions: ti.template()):
        for i in self.yaw:
            a0 = ti.min(ti.max(actions[i, 0], -1.0), 1.0)
            a1 = ti.min(ti.max(actions[i, 1], -1.0), 1.0)
            a2 = ti.min(ti.max(actions[i, 2], -1.0), 1.0)
            # a fish's speed scale is 1 (fish share one range) but for one the behaviour layer slows (lethargic)
            v = ti.min(ti.max(self.speed[i] + a0 * self.max_dv, self.min_speed * self.speed_scale[i]),
                       self.max_speed * self.speed_scale[i])
            yaw = wrap_angle(self.yaw[i] + a1 * self.max_yaw)
            pitch = ti.min(ti.max(self.pitch[i] + a2 * self.max_pitch, -self.pitch_limit), self.pitch_limit)
            self.turn_rate[i] = a1 * self.max_yaw / self.dt
            self.speed[i] = v
            self.yaw[i] = yaw
            self.pitch[i] = pitch
            f = forward_from_angles(yaw, pitch)
            self.fwd[i] = f
            self.quat[i] = quat_from_angles(yaw, pitch)
            p = self.pos[i] + v * self.dt * f
            if ti.static(not self.training):
                margin = WALL_MARGIN_BL * self.body_length[i]
                if ti.static(self.cage.has_obstacles):  # head and tail too, not only the centre
                    for end in ti.static((0.5, -0.5)):
                        d, n = self.cage.obstacles.distance(p + end * self.body_length[i] * f)
                        if d < margin:
                            p += (margin - d) * n
                p = self.cage.clamp_inside(p, margin)
            self.pos[i] = p

    @ti.func
    def _min_distance(self, i, j):
        return self.collision_bl * 0.5 * (self.body_length[i] + self.body_length[j])

    @ti.func
    def _flag_collisions(self):
        for i in self.pos:
            hit = 0
            clearance, normal = self.cage.clearance(self.pos[i])
            margin = WALL_MARGIN_BL * self.body_length[i]
            if clearance < margin:
                hit = 1
                if ti.static(self.glancing_sin > 0.0):
                    # heading nearly along the wall: a glide, held at the margin (CageConfig.glancing_deg)
                    if -self.fwd[i].dot(normal) < self.glancing_sin:
                        hit = 0
                        self.pos[i] = self.cage.clamp_inside(self.pos[i], margin)
            for k in range(self.grid.nbr_count[i]):
                j = self.grid.nbr_ids[i, k]
                if self.grid.nbr_d2[i, k] < self._min_distance(i, j) ** 2:
                    hit = 1
            self.collided[i] = hit

    @ti.func
    def _separate_pass(self):
        self._violations[None] = 0
        for i in self.pos:
            push = ti.Vector([0.0, 0.0, 0.0])
            for k in range(self.grid.nbr_count[i]):
                j = self.grid.nbr_ids[i, k]
                r = self.pos[i] - self.pos[j]
                dist = r.norm()
                d_min = self._min_distance(i, j)
                if dist < d_min:
                    n = ti.Vector([1.0 if i > j else -1.0, 0.0, 0.0])
                    if dist > 1e-6:
                        n = r / dist
                    # each of the pair moves half the overlap, a little more to settle in few passes
                    push += 0.5 * 1.05 * (d_min - dist) * n
                    if dist < SETTLED_FRACTION * d_min:
                        self._violations[None] += 1
            self._delta[i] = push
        for i in self.pos:
            self.pos[i] = self.cage.clamp_inside(self.pos[i] + self._delta[i],
                                                 WALL_MARGIN_BL * self.body_length[i])
        return self._violations[None]

    @ti.kernel
    def _separate_kernel(self) -> ti.i32:
        return self._separate_pass()

    def _separate(self) -> int:
        """One projection pass over overlapping neighbour pairs; returns how many pairs still overlap
        by more than 1 - SETTLED_FRACTION of the collision distance."""
        return int(self._separate_kernel())

    # ------------------------------------------------------------------ read-out
    def state_numpy(self) -> dict[str, np.ndarray]:
        """Copies of the state: positions [M,3], orientations [M,4], forward [M,3], speeds [M],
        turn_rates [M], rolls [M] (bank, rad; 0 for fish and walkers), collided [M]."""
        return {
            "positions": self.pos.to_numpy(),
            "orientations": self.quat.to_numpy(),
            "forward": self.fwd.to_numpy(),
            "speeds": self.speed.to_numpy(),
            "turn_rates": self.turn_rate.to_numpy(),
            "rolls": self.roll.to_numpy(),
            "collided": self.collided.to_numpy(),
        }

    def set_state(self, positions: np.ndarray, yaw: np.ndarray, pitch: np.ndarray, speeds: np.ndarray,
                  body_lengths: np.ndarray | None = None) -> None:
        """Overwrite the state with given arrays ([M,3] and [M]); used by tests and scripted shots."""
        m = self.num_agents
        lengths = np.full(m, self.species.body_length) if body_lengths is None else body_lengths
        if self.variation is None:
            self.variation = AgentVariation(np.asarray(lengths, np.float32),
                                            np.tile(np.asarray(self.species.color, np.float32), (m, 1)),
                                            np.zeros(m, np.float32))
        self.body_length.from_numpy(np.asarray(lengths, np.float32))
        self.speed_scale.fill(1.0)
        self.pos.from_numpy(np.asarray(positions, np.float32).reshape(m, 3))
        self.yaw.from_numpy(np.asarray(yaw, np.float32).reshape(m))
        self.pitch.from_numpy(np.asarray(pitch, np.float32).reshape(m))
        self.speed.from_numpy(np.asarray(speeds, np.float32).reshape(m))
        self._derive_orientation()
        self.turn_rate.fill(0.0)
        self.collided.fill(0)
        self._find_neighbours()



def s_comfort(species: SpeciesConfig, body_length: float) -> float:
    """The middle of the species' comfortable nearest-neighbour band, metres, for this body length."""
    lo, hi = species.comfort_distance_bl
    return 0.5 * (lo + hi) * float(body_length)
