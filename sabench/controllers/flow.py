"""The o-agent's decision flow (SPEC.md, "Decision flow"; paper Fig. 3 and Sec. III-E).

Per step, in this order:

1. an x-agent is observed -> the learning controller decides (branch ``observed``);
2. none is observed, but one was seen within the last ``trust_horizon`` steps and the estimator
   is active -> the controller decides on the estimator's prediction (branch ``estimating``);
3. otherwise -> the shortest path on the static map (branch ``shortest``).

Every decision's branch is returned and counted, so results can say who decided each step.
"""

from __future__ import annotations

from enum import IntEnum
from typing import TYPE_CHECKING

from sabench.controllers.base import Briefing, Controller, Percept, XAgentBelief
from sabench.envs.maps import NextHopField

if TYPE_CHECKING:
    from sabench.estimators.base import Estimator


class Branch(IntEnum):
    """Which part of the flow decided a step."""

    OBSERVED = 0
    ESTIMATING = 1
    SHORTEST = 2


#: Column-friendly names of the branches, in :class:`Branch` order.
BRANCH_NAMES: tuple[str, ...] = ("observed", "estimating", "shortest")


class SituationalAgent:
    """The o-agent: a controller and an estimator behind the flow's three branches.

    Args:
        controller: Decides in the observed and estimating branches.
        estimator: Predicts hidden x-agents.
        trust_horizon: Steps after the last sighting during which the estimate is acted on.

    Attributes:
        branch_counts: Steps decided by each branch this episode, in :class:`Branch` order.
        route_changes: Decisions this episode that left the static shortest path (the action
            differed from the shortest-path move from the o-agent's cell).
        estimator_calls: Predictions requested from the estimator this episode.
    """

    def __init__(self, controller: Controller, estimator: Estimator, trust_horizon: int) -> None:
        self.controller = controller
        self.estimator = estimator
        self.trust_horizon = trust_horizon
        self._path: NextHopField | None = None
        self._size = 0
        self._last_seen: dict[int, int] = {}
        self.branch_counts = [0, 0, 0]
        self.route_changes = 0
        self.estimator_calls = 0

    def reset(self, briefing: Briefing) -> None:
        """Plan the static shortest path and reset the components for a new episode."""
        size = briefing.size
        goal = briefing.goal[0] * size + briefing.goal[1]
        self._path = briefing.map.field_to(goal)
        self._size = size
        self._last_seen = {}
        self.branch_counts = [0, 0, 0]
        self.route_changes = 0
        self.estimator_calls = 0
        self.controller.reset(briefing, self._path)
        self.estimator.reset(briefing)

    @property
    def path(self) -> NextHopField:
        """The static shortest-path field of this episode."""
        if self._path is None:
            raise RuntimeError("reset() the agent before using it")
        return self._path

    def act(self, percept: Percept) -> tuple[int, Branch]:
        """Decide one step: the action id and the branch that chose it."""
        path = self.path
        r, c = percept.pos
        planned = path.next_action(r * self._size + c)
        visible = percept.visible
        t = percept.t
        estimator = self.estimator
        if estimator.active:
            estimator.observe(t, visible)
        for index in visible:
            self._last_seen[index] = t
        if visible:
            branch = Branch.OBSERVED
            beliefs = [self._belief(i, cell, 0) for i, cell in visible.items()]
            action = self.controller.act(percept, beliefs)
        else:
            recent = [
                (i, t - seen)
                for i, seen in self._last_seen.items()
                if t - seen <= self.trust_horizon
            ]
            if estimator.active and recent:
                branch = Branch.ESTIMATING
                beliefs = [self._belief(i, None, age) for i, age in recent]
                action = self.controller.act(percept, beliefs)
            else:
                branch = Branch.SHORTEST
                action = planned
        self.branch_counts[branch] += 1
        if action != planned:
            self.route_changes += 1
        return action, branch

    def _belief(self, index: int, cell: tuple[int, int] | None, age: int) -> XAgentBelief:
        if self.estimator.active:
            self.estimator_calls += 1
            next_cells = self.estimator.predict(index, 1)
        else:
            next_cells = {}
        return XAgentBelief(index, cell, age, next_cells)

    def memory_bytes(self) -> int:
        """Bytes held by the o-agent's decision state: plan, controller, estimator, memory."""
        plan = self._path.nbytes() if self._path is not None else 0
        return (
            plan
            + 100 * len(self._last_seen)
            + self.controller.memory_bytes()
            + self.estimator.memory_bytes()
        )
