"""The learned motion prior as a controller: observation kernel -> policy forward pass -> actions."""

import numpy as np
import torch

from ..config import TaskConfig
from ..errors import UserError
from ..precision import PRECISIONS
from ..sim.observe import OBS_LAYOUT, OBS_LAYOUT_VERSIONS, Observer
from ..sim.tasks import TaskState
from .base import Controller


def decision_blocks(num_agents: int, period: int) -> np.ndarray:
    """Row boundaries [k + 1] of the k blocks that a decision period k asks the policy for in turn
    (k at most the number of agents)."""
    k = min(int(period), max(int(num_agents), 1))
    return np.linspace(0, num_agents, k + 1).round().astype(np.int64)


def decision_rows(blocks: np.ndarray, decision: int) -> tuple[int, int]:
    """Rows (start, end) the policy decides for at decision number ``decision``: every row at the
    first (0), then one block of :func:`decision_blocks` after another."""
    if decision == 0:
        return 0, int(blocks[-1])
    b = decision % (len(blocks) - 1)
    return int(blocks[b]), int(blocks[b + 1])


class LearnedController(Controller):
    """Runs a shipped or trained prior (``cbil_taichi.learn.prior``) on any number of agents.

    A residual prior also runs its base rule controller on the same task state and adds to its
    actions.

    ``task`` sets the goal the prior is steered by (circling direction and desired speed v*,
    food for feeding, ranks for chasing); its name must be the prior's task. The observation
    buffer is a torch tensor the Taichi kernel fills in place; the network runs in torch without
    autograd on it. ``precision`` is the prior's ("auto": bfloat16 matrix products for large
    schools on CPUs that have them, else float32; see ``cbil_taichi.learn.prior``), chosen once
    for the whole school's size.

    ``decision_period`` k > 1 asks the policy for 1/k of the agents each step, in turn (Unity
    ML-Agents' DecisionRequester with actions taken between decisions, staggered so that every
    step costs the same): the others keep their last network output, which a residual prior
    still adds to its base controller's action of this step. The first ``act`` after ``bind``
    decides for every agent. The shipped priors were trained with k = 1 (docs/benchmarks.md
    gives what a larger k costs them); k = 1 gives the exact per-step actions.

    ``food``: a shot's dropped pellets (sim/food.py ``Food``) for the task state to steer by, in place of its own.
    """

    name = "learned"

    def __init__(self, prior, task: TaskConfig, seed: int = 0, precision: str = "auto",
                 decision_period: int = 1, food=None):
        if prior.metadata["task"] != task.name:
            raise UserError(f"motion prior {prior.path.name} was trained for task '{prior.metadata['task']}', "
                            f"not '{task.name}'; pass a {task.name} prior")
        self.prior = prior
        self.task = task
        self.seed = seed
        if precision not in PRECISIONS:
            raise UserError(f"precision '{precision}' must be one of {', '.join(PRECISIONS)}")
        self.precision = precision
        if isinstance(decision_period, bool) or not isinstance(decision_period, (int, np.integer)) \
                or decision_period < 1:
            raise UserError(f"decision_period {decision_period!r} must be a whole number of steps >= 1")
        self.decision_period = int(decision_period)
        self.food = food

    def bind(self, school) -> None:
        super().bind(school)
        self.prior.check_compatible(OBS_LAYOUT, OBS_LAYOUT_VERSIONS, school.species.name)
        self.tasks = TaskState(school, self.task, food=self.food)
        self.tasks.reset(np.random.default_rng(self.seed))
        self.observer = Observer(school, self.tasks, self.prior.obs_version)
        trained_scale = self.prior.metadata.get("obs_wall_scale")
        if trained_scale is not None and abs(float(trained_scale) - self.observer.wall_scale) > 1e-6 * trained_scale:
            raise UserError(f"motion prior {self.prior.path.name} saw walls on a scale of {trained_scale:g} m, "
                            f"this school on {self.observer.wall_scale:g} m; use the species it was trained for")
        if self.observer.size != self.prior.obs_dim:
            raise UserError(f"motion prior {self.prior.path.name} takes {self.prior.obs_dim} observations, "
                            f"this school gives {self.observer.size} (K = {school.grid.max_neighbours} "
                            "neighbours); use the species the prior was trained for")
        self._obs = torch.zeros(school.num_agents, self.observer.size)
        self.mode = self.prior.mode(self.precision, school.num_agents)
        """The prior's arithmetic for this school ("float32", "bfloat16" or "fast", see Prior.mode)."""
        self.base = None
        if self.prior.residual_on is not None:
            from .registry import rule_controller

            self.base = rule_controller(self.prior.residual_on["controller"], self.tasks,
                                        self.prior.residual_on["params"])
            self.base.bind(school)
        self._blocks = decision_blocks(school.num_agents, self.decision_period)
        self._held = np.zeros((school.num_agents, self.prior.act_dim), np.float32)
        self._decisions = 0

    def reset(self) -> None:
        self.tasks.reset(np.random.default_rng(self.seed))
        if self.base is not None:
            self.base.reset()
        self._held.fill(0.0)
        self._decisions = 0

    def act(self, school) -> np.ndarray:
        base = None if self.base is None else self.base.act(school)
        if self.decision_period == 1:
            self.observer.observe(self._obs)
            return self.prior.act(self._obs.numpy(), self.mode, base, out=self._actions)
        obs = self._obs.numpy()
        if self._decisions == 0:
            self.observer.observe(self._obs)
            self.prior.output(obs, self.mode, out=self._held)
        else:
            s, e = decision_rows(self._blocks, self._decisions)
            self.observer.observe_rows(self._obs, s, e - s)
            self.prior.output(obs[s:e], self.mode, out=self._held[s:e])
        self._decisions += 1
        if base is None:
            return np.clip(self._held, -1.0, 1.0, out=self._actions)
        np.add(base, self._held, out=self._actions)
        return np.clip(self._actions, -1.0, 1.0, out=self._actions)
