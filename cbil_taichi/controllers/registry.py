"""Where every controller is built: the rule controllers by name with parameter overrides, and the
controller a shot asks for. Shots, evaluation, training (residual bases, teachers), the learned
controller's residual base and the benchmarks all come here, so a rule controller is made one way.

Rule parameters are in metres where they are lengths (``wall_look``) and in body lengths where the
name says so (``separation_radius_bl``); their defaults are tuned on 1 m tuna in the 12 m sea cage.
``length_scale`` multiplies the metre lengths, so that a reference scene (a 3 cm zebrafish in a
0.6 m tank) runs the same rules measured in its own body lengths.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..config import TaskConfig
from ..errors import UserError
from .base import Controller

RULE_CONTROLLERS = ("rules", "boids", "circling", "random_walk")
"""'rules': the task's goal-following rules (GoalRuleController, steered by the task state);
'boids': Reynolds' three rules; 'circling': the ring-following circling rule; 'random_walk':
correlated random swimming."""
SHOT_CONTROLLERS = ("learned", "rules", "boids")
"""What a shot's ``--controller`` picks: the task's prior, the task's rule controller, or Boids."""
METRE_FIELDS = ("wall_look",)
"""Rule parameters that are lengths in metres (scaled by ``length_scale``)."""


def _params_class(name: str):
    from .boids import BoidsParams
    from .circling import CirclingParams
    from .random_walk import RandomWalkParams
    from .task_rules import GoalRuleParams

    return {"rules": GoalRuleParams, "boids": BoidsParams, "circling": CirclingParams,
            "random_walk": RandomWalkParams}[name]


def rule_params(name: str, overrides: dict | None = None, length_scale: float = 1.0):
    """The parameters of rule controller ``name`` with ``overrides``, metre lengths times
    ``length_scale``; a UserError names an unknown controller or field, or a value that is not a number."""
    if name not in RULE_CONTROLLERS:
        raise UserError(f"controller '{name}' must be one of {', '.join(RULE_CONTROLLERS)}")
    overrides = dict(overrides or {})
    cls = _params_class(name)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(overrides) - set(fields))
    if unknown:
        raise UserError(f"{name} parameters {unknown} are unknown; known: {', '.join(sorted(fields))}")
    numeric = {k for k, f in fields.items() if f.type in (float, "float")}
    bad = [k for k, v in overrides.items()
           if k in numeric and (isinstance(v, bool) or not isinstance(v, (int, float)))]
    if bad:
        raise UserError(f"{name} parameters {bad} must be numbers")
    values = {k: float(v) if k in numeric else v for k, v in overrides.items()}
    for key in METRE_FIELDS:
        if key in fields:
            values[key] = float(values.get(key, fields[key].default)) * float(length_scale)
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        raise UserError(f"{name} parameters: {exc}") from None


def rule_controller(name: str, task_state=None, overrides: dict | None = None, length_scale: float = 1.0,
                    seed: int = 0) -> Controller:
    """An unbound rule controller. 'rules' is steered by ``task_state`` (a ``sim.tasks.TaskState``);
    without one it makes its own when bound (see :class:`WithTaskState`). ``seed``: the random walk's."""
    params = rule_params(name, overrides, length_scale)
    if name == "rules":
        from .task_rules import GoalRuleController

        if task_state is None:
            raise ValueError("the 'rules' controller needs a task state; use WithTaskState for a fresh one")
        return GoalRuleController(task_state, params)
    if name == "boids":
        from .boids import BoidsController

        return BoidsController(params)
    if name == "circling":
        from .circling import CirclingController

        return CirclingController(params)
    from .random_walk import RandomWalkController

    return RandomWalkController(seed=seed, params=params)


class WithTaskState(Controller):
    """A task-steered rule controller bound to a fresh ``TaskState`` of the school it drives (a
    shot's goals: the circling direction, food, ranks), reset with ``seed``; ``food``: a shot's dropped
    pellets (sim/food.py) in place of the task state's own."""

    def __init__(self, task: TaskConfig, name: str = "rules", overrides: dict | None = None,
                 length_scale: float = 1.0, seed: int = 0, food=None):
        rule_params(name, overrides, length_scale)  # a bad name or field fails before binding
        self.task, self.rule, self.overrides, self.length_scale, self.seed, self.food = (
            task, name, overrides, length_scale, seed, food)
        self.name = name

    def bind(self, school) -> None:
        from ..sim.tasks import TaskState

        super().bind(school)
        self.tasks = TaskState(school, self.task, food=self.food)
        self.tasks.reset(np.random.default_rng(self.seed))
        self.inner = rule_controller(self.rule, self.tasks, self.overrides, self.length_scale, self.seed)
        self.inner.bind(school)

    def reset(self) -> None:
        self.tasks.reset(np.random.default_rng(self.seed))
        self.inner.reset()

    def act(self, school) -> np.ndarray:
        return self.inner.act(school)


def shot_controller(kind: str, task: TaskConfig, *, prior=None, seed: int = 0, length_scale: float = 1.0,
                    precision: str = "auto", decision_period: int = 1, food=None) -> Controller:
    """The controller of a shot: 'learned' (``prior`` on the task, deciding for 1/``decision_period``
    of the agents each step), 'boids', or 'rules' (the circling rule for circling, with the task's
    direction and speed v*; the goal rules otherwise). ``food``: the shot's dropped pellets (sim/food.py
    ``Food``), which the task-steered controllers follow in place of food of their own."""
    if kind not in SHOT_CONTROLLERS:
        raise UserError(f"unknown controller '{kind}'; choose one of {', '.join(SHOT_CONTROLLERS)}")
    if kind == "learned":
        from .learned import LearnedController

        if prior is None:
            raise ValueError("a learned controller needs a loaded prior")
        return LearnedController(prior, task, seed=seed, precision=precision, decision_period=decision_period,
                                 food=food)
    if kind == "boids":
        return rule_controller("boids", length_scale=length_scale)
    if task.name == "circling":
        return rule_controller("circling", overrides={"direction": task.direction,
                                                      "target_speed": task.min_target_speed},
                               length_scale=length_scale)
    return WithTaskState(task, "rules", length_scale=length_scale, seed=seed, food=food)
