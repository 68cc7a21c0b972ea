"""Task goals g_t and task rewards r^H of the paper's section 3.3, as Taichi functions.

Every task reward is computed from the paper's raw formula and then scaled to [0, 1] by a map that
rises with the raw reward (the paper: "all rewards are scaled to the range of [0, 1]"; the authors'
public code uses maps that fall, under which its penalties pay more than perfect circling). The
maps, with R the task's radius:

=========== ======================================================== =====================================
task        raw reward (paper)                                        scaled to [0, 1]
=========== ======================================================== =====================================
circling    w_d d*.v/|v| - w_v (|v| - v*)^2                           clip((raw + w_d) / (2 w_d))
alignment   w_ali sum_j (180 - theta_j) / 180, j within 3 m           raw / (w_ali |N|)   (0 when alone)
aggregation -w_agg |p - p*| / (1 + exp(-a (|p - p*| - b))), 5 m       1 + raw / (w_agg R) (0 when alone)
cohesion    -w_coh |p - p*|, p* the centre of neighbours within 3 m   1 + raw / (w_coh R) (0 when alone)
chasing     dominant w_dom d*.v, subordinate w_sub d*.v               (raw / (w v_max) + 1) / 2
feeding     R_feed when the mouth reaches food, else 0                raw / R_feed
=========== ======================================================== =====================================

Neighbourhoods are the School's k nearest neighbours within the task radius (topological and
metric at once, as fish attend to a few near neighbours).
"""

import numpy as np
import taichi as ti

from ..config import TaskConfig
from .food import Food

TASK_IDS = {"circling": 0, "alignment": 1, "aggregation": 2, "cohesion": 3, "chasing": 4, "feeding": 5, "none": 6}


@ti.data_oriented
class TaskState:
    """Per-environment task state (circling direction and v*, ranks, food) and the goal / task
    reward functions that observations and rewards share.

    ``food``: a shot's dropped pellets (sim/food.py ``Food``) shared by every controller of the shot, which the
    shot steps and resets itself; by default the task state owns ``task.food_per_env`` respawning pellets per
    environment."""

    def __init__(self, school, task: TaskConfig, food: Food | None = None):
        self.school = school
        self.task = task
        self.task_id = TASK_IDS[task.name]
        e, m = school.num_envs, school.num_agents
        self.direction_sign = ti.field(ti.f32, e)   # +1 clockwise, -1 counterclockwise
        self.target_speed = ti.field(ti.f32, e)
        self.rank = ti.field(ti.i32, m)             # 1 dominant, 0 subordinate
        self.owns_food = food is None
        self.food = Food(school, task.feed_reach_bl, task.food_per_env) if food is None else food
        self.num_food = self.food.per_env
        self.food_pos, self.food_eaten, self.fed = self.food.pos, self.food.eaten, self.food.fed
        self.radius = float(task.radius or school.neighbour_radius)
        self.v_max = float(school.max_speed)

    # ------------------------------------------------------------------ reset
    def reset(self, rng: np.random.Generator, envs: np.ndarray | None = None) -> None:
        """Draw the task state of ``envs`` (all by default): direction, v*, ranks, food."""
        school, task = self.school, self.task
        e_all = np.arange(school.num_envs) if envs is None else np.asarray(envs)
        sign = self.direction_sign.to_numpy()
        speed = self.target_speed.to_numpy()
        rank = self.rank.to_numpy()
        respawned = self.owns_food  # food of its own always respawns (no drop plan)
        food = self.food_pos.to_numpy().reshape(school.num_envs, self.num_food, 3) if respawned else None
        n = school.agents_per_env
        for e in e_all:
            if task.direction == "both":
                sign[e] = rng.choice([1.0, -1.0])
            else:
                sign[e] = 1.0 if task.direction == "clockwise" else -1.0
            speed[e] = rng.uniform(task.min_target_speed, task.max_target_speed)
            dominant = rng.permutation(n)[: int(round(task.dominant_fraction * n))]
            rank[e * n:(e + 1) * n] = 0
            rank[e * n + dominant] = 1
            if respawned:  # drawn here, in each environment's turn, as the random stream always has been
                food[e] = self.food.random_points(rng, self.num_food)
        self.direction_sign.from_numpy(sign.astype(np.float32))
        self.target_speed.from_numpy(speed.astype(np.float32))
        self.rank.from_numpy(rank.astype(np.int32))
        if respawned:  # a shot's dropped food (shared, not owned) is reset by its shot, never here
            self.food.place(food.reshape(-1, 3))

    # ------------------------------------------------------------------ goals
    @ti.func
    def neighbour_centre(self, i):
        """Centre of agent i's neighbours within the task radius, and how many there are."""
        s = self.school
        centre = ti.Vector([0.0, 0.0, 0.0])
        count = 0
        for k in range(s.grid.nbr_count[i]):
            if s.grid.nbr_d2[i, k] < self.radius * self.radius:
                centre += s.pos[s.grid.nbr_ids[i, k]]
                count += 1
        if count > 0:
            centre /= count
        return centre, count

    @ti.func
    def circling_direction(self, i):
        """d* = up x (c - p), horizontal and unit, times the environment's direction sign."""
        p = self.school.pos[i]
        d = ti.Vector([-p[2], 0.0, p[0]])
        return self.direction_sign[i // self.school.agents_per_env] * d / (d.norm() + 1e-6)

    @ti.func
    def chase_direction(self, i):
        """Unit direction from the dominant to the subordinate of agent i's nearest other-rank fish
        (dominant: towards its nearest subordinate; subordinate: away from its nearest dominant)."""
        s = self.school
        n = s.agents_per_env
        base = (i // n) * n
        best = 1e30
        target = ti.Vector([0.0, 0.0, 0.0])
        found = 0
        for jj in range(n):
            j = base + jj
            if self.rank[j] != self.rank[i]:
                d2 = (s.pos[j] - s.pos[i]).norm_sqr()
                if d2 < best:
                    best = d2
                    target = s.pos[j]
                    found = 1
        d = ti.Vector([0.0, 0.0, 0.0])
        if found == 1:
            d = (target - s.pos[i]) / (ti.sqrt(best) + 1e-6)
            if self.rank[i] == 0:
                d = -d
        return d, found

    @ti.func
    def nearest_food(self, i):
        """The live pellet nearest to agent i, or -1 when none is in the water."""
        return self.food.nearest(i)

    @ti.func
    def goal(self, i):
        """The task goal of agent i in world axes (a vector of length <= 1) and one scalar."""
        s = self.school
        g = ti.Vector([0.0, 0.0, 0.0])
        aux = 0.0
        if ti.static(self.task_id == 0):
            g = self.circling_direction(i)
            span = ti.max(s.max_speed - s.min_speed, 1e-3)
            aux = 2.0 * (self.target_speed[i // s.agents_per_env] - s.min_speed) / span - 1.0
        elif ti.static(self.task_id == 1):
            mean = ti.Vector([0.0, 0.0, 0.0])
            count = 0
            for k in range(s.grid.nbr_count[i]):
                if s.grid.nbr_d2[i, k] < self.radius * self.radius:
                    mean += s.fwd[s.grid.nbr_ids[i, k]]
                    count += 1
            if count > 0:
                g = mean / (mean.norm() + 1e-6)
            aux = count / s.grid.max_neighbours
        elif ti.static(self.task_id == 2 or self.task_id == 3):
            centre, count = self.neighbour_centre(i)
            if count > 0:
                g = (centre - s.pos[i]) / self.radius
            aux = count / s.grid.max_neighbours
        elif ti.static(self.task_id == 4):
            d, found = self.chase_direction(i)
            g = d
            aux = 1.0 if self.rank[i] == 1 else -1.0
        elif ti.static(self.task_id == 5):
            f = self.nearest_food(i)
            aux = 1.0  # no food in the water: no goal, as far as it can be
            if f >= 0:
                v = self.food_pos[f] - s.pos[i]
                dist = v.norm()
                g = v / ti.max(dist, 2.0)
                aux = ti.min(dist / 10.0, 1.0)
        return g, aux

    # ------------------------------------------------------------------ task reward
    @ti.func
    def task_reward(self, i):
        """The scaled task reward r^H in [0, 1] of agent i at the current state."""
        s = self.school
        v = s.speed[i] * s.fwd[i]
        r = 0.0
        if ti.static(self.task_id == 0):
            d_star = self.circling_direction(i)
            v_star = self.target_speed[i // s.agents_per_env]
            raw = self.task.w_circle_d * d_star.dot(s.fwd[i]) - self.task.w_circle_v * (s.speed[i] - v_star) ** 2
            r = ti.min(ti.max((raw + self.task.w_circle_d) / (2.0 * self.task.w_circle_d), 0.0), 1.0)
        elif ti.static(self.task_id == 1):
            total = 0.0
            count = 0
            for k in range(s.grid.nbr_count[i]):
                if s.grid.nbr_d2[i, k] < self.radius * self.radius:
                    c = ti.min(ti.max(s.fwd[i].dot(s.fwd[s.grid.nbr_ids[i, k]]), -1.0), 1.0)
                    total += self.task.w_ali * (ti.math.pi - ti.acos(c)) / ti.math.pi
                    count += 1
            if count > 0:
                r = total / (self.task.w_ali * count)
        elif ti.static(self.task_id == 2):
            centre, count = self.neighbour_centre(i)
            if count > 0:
                d = (s.pos[i] - centre).norm()
                raw = -self.task.w_agg * d / (1.0 + ti.exp(-self.task.agg_a * (d - self.task.agg_b)))
                r = ti.min(ti.max(1.0 + raw / (self.task.w_agg * self.radius), 0.0), 1.0)
        elif ti.static(self.task_id == 3):
            centre, count = self.neighbour_centre(i)
            if count > 0:
                raw = -self.task.w_coh * (s.pos[i] - centre).norm()
                r = ti.min(ti.max(1.0 + raw / (self.task.w_coh * self.radius), 0.0), 1.0)
        elif ti.static(self.task_id == 4):
            d, found = self.chase_direction(i)
            if found == 1:
                w = self.task.w_dom if self.rank[i] == 1 else self.task.w_sub
                raw = w * d.dot(v)
                r = ti.min(ti.max(0.5 * (raw / (w * self.v_max) + 1.0), 0.0), 1.0)
        elif ti.static(self.task_id == 5):
            raw = self.task.r_feed * self.fed[i]
            r = raw / self.task.r_feed
        return r

    @ti.func
    def feed(self):
        """Feeding: mark agents whose mouth reaches food and eat it (sim/food.py ``Food.step``: respawned
        food reappears elsewhere, deterministically)."""
        self.food.step()
