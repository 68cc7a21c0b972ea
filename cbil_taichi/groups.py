"""Groups: extra Schools in a shot's volume, each with its own species, count and schedule (a shot file's
``[[group]]``, docs/shots.md).

No School holds several species. What crosses between the main school and a group is one-way and explicit: a
school sees another only as moving points (``SchoolPoints``, read after every step of all of them), never as
neighbours. With ``flee`` the main school flees each member of the group as a predator point (behaviour/rules.py
``PredatorFlight`` on a ``MemberPath``); with ``chase`` the group's fish steer towards the main school's fish
(``Chase``). Both schools step in lockstep (animate.record_lockstep), and each group is exported as a shot of its
own beside the main one (``group_path``), which a USD shot references under /World/groups/<name>.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np

GROUP_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
"""A group's name: a USD prim name and part of its file's name."""


@dataclasses.dataclass(frozen=True)
class GroupSpec:
    """One ``[[group]]``: ``fish`` fish of ``species`` under their own ``schedule`` (ScheduleSegments) in the
    shot's volume and obstacles, on the shot's clock."""

    name: str
    species: str
    fish: int
    schedule: tuple
    seed: int = 1
    start_position: tuple | None = None
    """(x, y, z) m: the group starts gathered round this point; None: laid out as the shot's ``start`` says."""
    flee: bool = False
    """The main school flees every fish of this group (a predator point each, as a ``[[predator]]``)."""
    radius: float = 0.5
    flight_distance: float = 3.0
    alert_distance: float | None = None
    chase: bool = False
    """The group's fish steer towards the main school (behaviour/rules.py ``Chase``)."""
    chase_target: str = "nearest"
    chase_weight: float = 0.8
    chase_speed: float | None = None

    def settings(self, shot, cage):
        """The group as a ShotSettings of its own: ``shot``'s cage (``cage``, as the main school has it),
        obstacles, paths, clock and output kind; its own species, count, seed and schedule; no predators, sets, food,
        groups or preview."""
        first = self.schedule[0]
        return dataclasses.replace(
            shot, out=group_path(shot.out, self.name), preview=None, species=self.species, fish=self.fish,
            seed=self.seed, task=first.task, controller=first.controller, direction=first.direction,
            target_speed=first.target_speed, prior=first.prior, schedule=self.schedule, predators=(), sets=(),
            groups=(), food=(), cage=cage, scene=None)


def group_path(out: Path, name: str) -> Path:
    """The file a group is written to beside the shot ``out``: ``shot.usda`` + ``sharks`` -> ``shot.sharks.usda``."""
    out = Path(out)
    return out.with_name(f"{out.stem}.{name}{out.suffix}")


class SchoolPoints:
    """A School's fish as points (``positions``, ``velocities`` [N, 3], m and m/s), as another school sees them;
    ``refresh`` reads them after each step (between steps they stay fixed, so that the order in which the schools
    step does not matter)."""

    def __init__(self, school):
        self.school = school
        self.refresh()

    def refresh(self) -> None:
        s = self.school
        n = s.agents_per_env
        self.positions = s.pos.to_numpy()[:n].astype(np.float64)
        yaw, pitch = s.yaw.to_numpy()[:n].astype(np.float64), s.pitch.to_numpy()[:n].astype(np.float64)
        heading = np.stack([np.cos(pitch) * np.cos(yaw), np.sin(pitch), -np.cos(pitch) * np.sin(yaw)], axis=1)
        self.velocities = heading * s.speed.to_numpy()[:n, None]


@dataclasses.dataclass
class MemberPath:
    """One fish of a SchoolPoints as a predator's path (what ``PredatorFlight`` reads): its position and velocity
    as last read, whatever time it is asked for."""

    points: SchoolPoints
    index: int

    def __call__(self, t: float) -> np.ndarray:
        return self.points.positions[self.index]

    def velocity(self, t: float) -> np.ndarray:
        return self.points.velocities[self.index]


@dataclasses.dataclass
class GroupRun:
    """A group while the shot runs: its School, controller (a BehaviourLayer), recorded points and species."""

    spec: GroupSpec
    settings: object
    species: object
    task: object
    school: object
    controller: object
    points: SchoolPoints
    extra_points: dict

    def flight_rules(self) -> list:
        """The main school's PredatorFlight rules: one per fish of this group when it has ``flee``."""
        from .behaviour.rules import PredatorFlight

        if not self.spec.flee:
            return []
        return [PredatorFlight(MemberPath(self.points, i), radius=self.spec.radius,
                               flight_distance=self.spec.flight_distance, alert_distance=self.spec.alert_distance)
                for i in range(self.spec.fish)]


def gather(school, centre: np.ndarray, rng: np.random.Generator) -> None:
    """The school moved into a ball round ``centre`` (a body length of room per fish), headings kept."""
    n = school.num_agents
    lengths = school.body_length.to_numpy()
    radius = float(np.mean(lengths)) * (1.0 + n ** (1.0 / 3.0))
    offsets = rng.normal(size=(n, 3))
    offsets *= (radius * rng.uniform(0, 1, n) ** (1 / 3) / np.maximum(np.linalg.norm(offsets, axis=1), 1e-9))[:, None]
    school.place(centre[None, :] + offsets, school.yaw.to_numpy(), school.pitch.to_numpy(), school.speed.to_numpy())


def refresh(points: list[SchoolPoints]):
    """A callable that reads every school's points again (record_lockstep's ``after_step``)."""
    def after_step() -> None:
        for p in points:
            p.refresh()
    return after_step
