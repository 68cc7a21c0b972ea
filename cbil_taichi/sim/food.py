"""Food pellets in the water, for the feeding task (``TaskState``) and for shots that drop food.

Two ways food comes, on the same fields and the same ``step`` (one Taichi function, run inside the
training environment's evaluation kernel or by ``Food.advance`` in a shot):

- **respawn** (training): ``per_env`` pellets per
  environment, each placed uniformly in the cage; an eaten pellet reappears at a new place at once;
- **drops** (a shot's ``[[food]]`` or a feeding shot's default drops, a ``PelletPlan``): every pellet the shot will ever have exists from the
  first frame, waiting; it enters the water at its drop time, sinks at its terminal speed, rests on the
  bottom for its ``bottom_seconds`` (then dissolves) and is gone once eaten. Nothing respawns.

A pellet is eaten when a fish's mouth (its centre plus half a body length along its heading) comes within
``reach_bl`` body lengths of it; several fish reaching one pellet in the same step eat it once. A pellet sinks
at a constant speed: a small pellet reaches its terminal speed within a few centimetres (Vassallo et al. 2006 measured
0.087 to 0.144 m/s for 3 to 6 mm sea bream and sea bass pellets in Mediterranean water), so its depth is
``y0 - sink (t - t_drop)``, held at the bottom. Pellets neither collide with obstacles nor drift.
"""

import dataclasses

import numpy as np
import taichi as ti

WAITING, LIVE, EATEN, GONE = 0, 1, 2, 3
"""A pellet's state: before its drop, in the water (or on the bottom) and edible, eaten, dissolved."""


@ti.func
def _hash01(a: ti.u32, b: ti.u32, c: ti.u32) -> ti.f32:
    """Deterministic uniform number in [0, 1) from three integers (PCG-style mixing)."""
    h = a * ti.u32(747796405) + b * ti.u32(2891336453) + c * ti.u32(277803737) + ti.u32(12345)
    h = ((h >> ((h >> ti.u32(28)) + ti.u32(4))) ^ h) * ti.u32(277803737)
    h = (h >> ti.u32(22)) ^ h
    return ti.cast(h >> ti.u32(8), ti.f32) / 16777216.0


@dataclasses.dataclass(frozen=True)
class PelletPlan:
    """Every pellet a shot drops: drop time (s from the first frame), where it enters the water (m), its sinking
    speed (m/s) and how long it rests on the bottom (s), one row per pellet in drop order."""

    times: np.ndarray
    positions: np.ndarray
    sink_speeds: np.ndarray
    bottom_seconds: np.ndarray

    @property
    def count(self) -> int:
        return len(self.times)


def scatter_drop(rng: np.random.Generator, cage, position, count: int, spread: float) -> np.ndarray:
    """``count`` points [count, 3] uniform over the horizontal disc of radius ``spread`` (m) around ``position``,
    at its depth, redrawn where they fall outside the cage's side walls (``cage``: a CageConfig)."""
    centre = np.asarray(position, np.float64)
    out = np.empty((0, 3))
    for _ in range(1000):
        need = count - len(out)
        if need == 0:
            break
        r = spread * np.sqrt(rng.uniform(0.0, 1.0, need))
        a = rng.uniform(0.0, 2.0 * np.pi, need)
        p = np.tile(centre, (need, 1))
        p[:, 0] += r * np.cos(a)
        p[:, 2] += r * np.sin(a)
        out = np.concatenate([out, p[cage.side_clearance(p) >= 0.0]])
    if len(out) < count:  # a spread almost wholly outside the walls: the rest at the centre, which is inside
        out = np.concatenate([out, np.tile(centre, (count - len(out), 1))])
    return out.astype(np.float32)


@ti.data_oriented
class Food:
    """Pellets of every environment of ``school`` (``per_env`` each, respawned) or of a ``PelletPlan`` (one
    environment, dropped): positions, states and the eating step."""

    def __init__(self, school, reach_bl: float, per_env: int = 4, plan: PelletPlan | None = None):
        self.school = school
        self.reach_bl = float(reach_bl)
        self.respawn = plan is None
        if plan is not None and school.num_envs != 1:
            raise ValueError("dropped food is for a shot's single environment")
        self.per_env = per_env if plan is None else max(plan.count, 1)
        n = school.num_envs * self.per_env
        self.pos = ti.Vector.field(3, ti.f32, n)
        self.origin = ti.Vector.field(3, ti.f32, n)   # where the pellet entered the water
        self.state = ti.field(ti.i32, n)
        self.drop_step = ti.field(ti.i32, n)           # the simulation step it enters the water
        self.sink = ti.field(ti.f32, n)
        self.bottom_seconds = ti.field(ti.f32, n)
        self.eaten = ti.field(ti.i32, n)               # eaten in the last step
        self.eaten_time = ti.field(ti.f32, n)          # when a dropped pellet was eaten (s), -1 before
        self.fed = ti.field(ti.i32, school.num_agents)  # the fish reached food in the last step
        self.steps = ti.field(ti.i32, ())              # steps since the first (a shot's first frame)
        self.epoch = ti.field(ti.i32, ())
        self.total_eaten = ti.field(ti.i32, ())
        # respawned food keeps 1 m from the walls, or a quarter of the cage's smallest extent in a small tank
        lo, hi = (np.asarray(b, np.float64) for b in school.cage.bounds)
        self.margin = float(min(1.0, 0.25 * float(np.min(hi - lo))))
        self.lo = [float(v) + self.margin for v in lo]
        self.hi = [float(v) - self.margin for v in hi]
        self.bottom = float(lo[1])
        self.plan = plan
        self.bottom_seconds.fill(np.inf)
        self.state.fill(LIVE)
        self.eaten_time.fill(-1.0)
        if plan is not None:
            self.reset()

    # ------------------------------------------------------------------ host side
    def reset(self) -> None:
        """Dropped food: every pellet back to waiting for its drop, the clock at 0 (respawned food: ``place``)."""
        self.steps[None] = 0
        plan, n = self.plan, self.per_env
        pos = np.zeros((n, 3), np.float32)
        pos[:plan.count] = plan.positions
        state = np.full(n, GONE, np.int32)
        state[:plan.count] = WAITING
        self.place(pos)
        self.state.from_numpy(state)
        self.eaten_time.fill(-1.0)
        drop_step = np.zeros(n, np.int32)
        drop_step[:plan.count] = np.round(np.asarray(plan.times, np.float64) / self.school.dt)  # the nearest step
        self.drop_step.from_numpy(drop_step)
        for field, values in ((self.sink, plan.sink_speeds), (self.bottom_seconds, plan.bottom_seconds)):
            full = np.zeros(n, np.float32)
            full[:plan.count] = values
            field.from_numpy(full)
        self.total_eaten[None] = 0

    def place(self, positions: np.ndarray) -> None:
        """Put the pellets at ``positions`` [E * per_env, 3] (where they enter the water)."""
        positions = np.ascontiguousarray(positions, np.float32)
        self.pos.from_numpy(positions)
        self.origin.from_numpy(positions)

    def random_points(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """Uniform points inside the cage, ``margin`` (1 m, less in a small tank) from every wall."""
        cage = self.school.cage
        m = self.margin
        pts = []
        while len(pts) < count:
            p = rng.uniform(*(np.asarray(b) + s for b, s in zip(cage.bounds, (m, -m))))
            if cage.inside_horizontal(p, m):
                pts.append(p)
        return np.asarray(pts, np.float32)

    def visible(self) -> np.ndarray:
        """Positions [P, 3] of every pellet of environment 0, NaN rows where it is not in the water (waiting for
        its drop, eaten or dissolved): the shot's ``food`` point set."""
        pos = self.pos.to_numpy()[: self.per_env]
        live = self.state.to_numpy()[: self.per_env] == LIVE
        return np.where(live[:, None], pos, np.nan).astype(np.float32)

    def eaten_times(self) -> np.ndarray:
        """When each dropped pellet was eaten, seconds from the first frame; NaN for one not (yet) eaten."""
        t = self.eaten_time.to_numpy()[: self.per_env].astype(np.float64)
        return np.where(t >= 0.0, t, np.nan)

    # ------------------------------------------------------------------ Taichi side
    @ti.func
    def nearest(self, i):
        """Index of the live pellet nearest to agent i in its environment, or -1 when there is none."""
        s = self.school
        e = i // s.agents_per_env
        best = 1e30
        idx = -1
        for f in range(self.per_env):
            k = e * self.per_env + f
            if self.state[k] == LIVE:
                d2 = (self.pos[k] - s.pos[i]).norm_sqr()
                if d2 < best:
                    best = d2
                    idx = k
        return idx

    @ti.kernel
    def advance(self):
        """One step of the food (drops, sinking, eating, respawn) in a shot: one launch."""
        self.step()

    @ti.func
    def step(self):
        """Drop the pellets whose step has come (the step nearest their drop time), sink them, mark the fish whose
        mouth reaches one and eat it (respawned elsewhere, or gone), then count the step."""
        s = self.school
        n = self.steps[None]
        for f in self.state:
            self.eaten[f] = 0
            if self.state[f] == WAITING and self.drop_step[f] <= n:
                self.state[f] = LIVE
            if self.state[f] == LIVE and self.sink[f] > 0.0:
                o = self.origin[f]
                since = (n - self.drop_step[f]) * s.dt  # seconds in the water
                y = o[1] - self.sink[f] * since
                if y <= self.bottom:
                    y = self.bottom
                    if since - (o[1] - self.bottom) / self.sink[f] >= self.bottom_seconds[f]:
                        self.state[f] = GONE
                self.pos[f] = ti.Vector([o[0], y, o[2]])
        for i in s.pos:
            self.fed[i] = 0
            f = self.nearest(i)
            if f >= 0:
                mouth = s.pos[i] + 0.5 * s.body_length[i] * s.fwd[i]
                if (self.pos[f] - mouth).norm() < self.reach_bl * s.body_length[i]:
                    self.fed[i] = 1
                    self.eaten[f] = 1
        epoch = self.epoch[None]
        for f in self.eaten:
            dissolved = 0
            if ti.static(self.respawn):
                dissolved = self.state[f] == GONE
            if self.eaten[f] == 1 or dissolved == 1:
                if self.eaten[f] == 1:
                    self.total_eaten[None] += 1
                if ti.static(self.respawn):
                    self.pos[f] = self._random_point(f, epoch)
                    self.origin[f] = self.pos[f]
                    self.drop_step[f] = n
                    self.state[f] = LIVE
                else:
                    self.state[f] = EATEN
                    self.eaten_time[f] = n * s.dt
        self.epoch[None] = epoch + 1
        self.steps[None] = n + 1

    @ti.func
    def _random_point(self, f, epoch):
        """A deterministic point inside the cage ``margin`` from the walls (rejection sampling in a cylinder)."""
        s = self.school
        lo = ti.Vector(self.lo)
        hi = ti.Vector(self.hi)
        p = ti.Vector([0.0, 0.0, 0.0])
        for tries in range(16):
            for c in ti.static(range(3)):
                u = _hash01(ti.cast(f, ti.u32), ti.cast(epoch, ti.u32), ti.cast(tries * 3 + c, ti.u32))
                p[c] = lo[c] + u * (hi[c] - lo[c])
            inside = 1
            if ti.static(s.cage.is_cylinder):
                r2 = p[0] ** 2 + p[2] ** 2
                inside = r2 <= (s.cage.radius - self.margin) ** 2
                if ti.static(s.cage.is_ring):
                    inside = inside and r2 >= (s.cage.inner_radius + self.margin) ** 2
            if inside:
                break
        return p
