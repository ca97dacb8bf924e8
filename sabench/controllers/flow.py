"""The o-agent's decision flow (docs/model.md, "Decision flow"; paper Fig. 3 and Sec. III-A).

Per step, in this order:

1. an x-agent is observed -> the learning controller decides (branch ``observed``);
2. none is observed, but one was seen within the last ``trust_horizon`` steps and the estimator
   is active -> the controller decides on the estimator's prediction (branch ``estimating``);
   a late detection (``env.sensing_delay``) counts as a sighting of the step it was sensed at,
   so it is handed over as an estimate of where the x-agent is now;
3. otherwise -> the shortest path on the static map (branch ``shortest``).

Every decision's branch is returned and counted, so results can say who decided each step.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping
from enum import IntEnum
from typing import TYPE_CHECKING

from sabench.controllers.base import Briefing, Controller, Percept, XAgentBelief
from sabench.envs.maps import NextHopField

if TYPE_CHECKING:
    from sabench.conformal.regions import RegionBeliefs
    from sabench.envs.grid import GridWorldEnv
    from sabench.estimators.base import Estimator


class Branch(IntEnum):
    """Which part of the flow decided a step."""

    OBSERVED = 0
    ESTIMATING = 1
    SHORTEST = 2


#: Column-friendly names of the branches, in :class:`Branch` order.
BRANCH_NAMES: tuple[str, ...] = ("observed", "estimating", "shortest")


def _by_sensing_step(
    tracked: Mapping[int, tuple[int, int]], ages: Mapping[int, int], t: int
) -> list[tuple[int, dict[int, tuple[int, int]]]]:
    """The sightings grouped by the step they were sensed at, oldest first."""
    groups: dict[int, dict[int, tuple[int, int]]] = {}
    for index, cell in tracked.items():
        groups.setdefault(t - ages.get(index, 0), {})[index] = cell
    return sorted(groups.items())


class SituationalAgent:
    """The o-agent: a controller and an estimator behind the flow's three branches.

    Args:
        controller: Decides in the observed and estimating branches.
        estimator: Predicts hidden x-agents.
        trust_horizon: Steps after the last sighting during which the estimate is acted on.
        regions: With ``controller.belief=region``, what turns each predicted distribution into
            its calibrated region (every cell of it handed over with probability 1); None: the
            distributions are handed over as they are.

    Attributes:
        branch_counts: Steps decided by each branch this episode, in :class:`Branch` order.
        estimator_calls: Rollouts the estimator computed this episode (its costly part).
        last_beliefs: The beliefs handed to the controller at the last step (empty if none).
        controller_cpu_s: Thread CPU spent in the controller this episode.
        estimator_cpu_s: Thread CPU spent in the estimator (observe and predictions).
    """

    def __init__(
        self,
        controller: Controller,
        estimator: Estimator,
        trust_horizon: int,
        regions: RegionBeliefs | None = None,
    ) -> None:
        self.controller = controller
        self.estimator = estimator
        self.trust_horizon = trust_horizon
        self.regions = regions
        #: Percept indices the estimator is not handed (other o-agents under
        #: ``estimator.track_oagents=false``): seen when in sight, forgotten when hidden.
        self.untracked: frozenset[int] = frozenset()
        self._path: NextHopField | None = None
        self._size = 0
        self._last_seen: dict[int, int] = {}
        self.branch_counts = [0, 0, 0]
        self.estimator_calls = 0
        self.last_beliefs: list[XAgentBelief] = []
        self.controller_cpu_s = 0.0
        self.estimator_cpu_s = 0.0

    def reset(self, briefing: Briefing, env: GridWorldEnv | None = None) -> None:
        """Plan the static shortest path and reset the components for a new episode.

        Args:
            briefing: What the o-agent knows before the episode.
            env: The true world; handed on only to a privileged estimator (``oracle``).
        """
        size = briefing.size
        goal = briefing.goal[0] * size + briefing.goal[1]
        self._path = briefing.map.field_to(goal)
        self._size = size
        self._last_seen = {}
        self.branch_counts = [0, 0, 0]
        self.estimator_calls = 0
        self.last_beliefs = []
        self.controller_cpu_s = 0.0
        self.estimator_cpu_s = 0.0
        self.controller.reset(briefing, self._path)
        self.estimator.reset(briefing, env if self.estimator.privileged else None)
        if self.regions is not None:
            self.regions.reset(briefing.map)

    @property
    def path(self) -> NextHopField:
        """The static shortest-path field of this episode."""
        if self._path is None:
            raise RuntimeError("reset() the agent before using it")
        return self._path

    def prepare(self, percept: Percept) -> tuple[Branch, list[XAgentBelief], int]:
        """The first half of a step: observe, pick the branch and build the beliefs.

        The estimator folds in this step's observations; nothing is decided yet. The training env
        of the DQN (:class:`~sabench.controllers.dqn.FlowTrainingEnv`) calls this directly, so that
        the DQN is handed exactly the steps, and the beliefs, it is handed when it runs.

        Returns:
            The branch, the beliefs for the controller (empty in the shortest-path branch) and the
            shortest-path action from the o-agent's cell.
        """
        path = self.path
        r, c = percept.pos
        planned = path.next_action(r * self._size + c)
        visible = percept.visible
        ages = percept.ages
        # A late detection (env.sensing_delay) is a sighting of the step it was sensed at: the
        # estimator folds it in at that step and predicts forward from it, and the controller
        # gets it as an estimate, never as the x-agent's cell now.
        current = {i: c for i, c in visible.items() if not ages.get(i)} if ages else visible
        tracked = visible
        if self.untracked and visible:
            tracked = {i: c for i, c in visible.items() if i not in self.untracked}
        t = percept.t
        estimator = self.estimator
        active = estimator.active
        clock = time.thread_time
        if active:
            t0 = clock()
            if ages:
                for sensed, part in _by_sensing_step(tracked, ages, t):
                    estimator.observe(sensed, part)
            else:
                estimator.observe(t, tracked)
            self.estimator_cpu_s += clock() - t0
        if visible:
            last_seen = self._last_seen
            if ages:  # a late sighting never moves the last sighting back
                for index in tracked:
                    sensed = t - ages.get(index, 0)
                    if last_seen.get(index, -1) < sensed:
                        last_seen[index] = sensed
            else:
                for index in tracked:
                    last_seen[index] = t
            if self.regions is not None:
                for index, cell in tracked.items():
                    self.regions.seen(index, t - ages.get(index, 0) if ages else t, cell)
        elif not active or not self._last_seen:
            return Branch.SHORTEST, [], planned  # nothing in sight, nothing to estimate
        beliefs: list[XAgentBelief] = []
        recent = [
            (i, t - seen)
            for i, seen in self._last_seen.items()
            if 0 < t - seen <= self.trust_horizon
        ]
        t0 = clock()
        if current:
            branch = Branch.OBSERVED
            beliefs = [self._observed(i, cell, t) for i, cell in current.items()]
            if active:
                # Hidden but recently seen x-agents stay in the picture while others are seen.
                beliefs += [self._estimated(i, age, t) for i, age in recent]
        elif recent and active:
            branch = Branch.ESTIMATING
            beliefs = [self._estimated(i, age, t) for i, age in recent]
        else:
            branch = Branch.SHORTEST
        self.estimator_cpu_s += clock() - t0
        return branch, beliefs, planned

    def record(self, percept: Percept, action: int, branch: Branch) -> None:
        """The second half of a step: count the branch that decided it."""
        self.branch_counts[branch] += 1
        self.estimator_calls = self.estimator.calls

    def act(self, percept: Percept) -> tuple[int, Branch]:
        """Decide one step: the action id and the branch that chose it."""
        branch, beliefs, planned = self.prepare(percept)
        if branch == Branch.SHORTEST and not self.controller.every_step:
            action = planned
        else:
            clock = time.thread_time
            t0 = clock()
            action = self.controller.act(percept, beliefs)
            self.controller_cpu_s += clock() - t0
        self.last_beliefs = beliefs
        self.branch_counts[branch] += 1  # what record() does, without the call
        self.estimator_calls = self.estimator.calls
        return action, branch

    def _observed(self, index: int, cell: tuple[int, int], t: int) -> XAgentBelief:
        next_cells = self._predict(index, t, 1)
        return XAgentBelief(index, cell, 0, {cell: 1.0}, next_cells)

    def _estimated(self, index: int, age: int, t: int) -> XAgentBelief:
        now = self._predict(index, t, 0)
        return XAgentBelief(index, None, age, now, self._predict(index, t, 1))

    def _predict(self, index: int, t: int, ahead: int) -> Mapping[tuple[int, int], float]:
        if not self.estimator.active:
            return {}
        dist = self.estimator.predict(index, t, ahead)
        regions = self.regions
        if regions is None or not dist:
            return dist
        rollout = self.estimator.rollout(index, t)  # the one predict used (held, not remade)
        assert rollout is not None  # predict returned a distribution
        # The calibration's horizon counts steps after the last sighting (the rollout held may
        # be older under update_every > 1: its own horizon is then h + lag, as calibrated), and
        # its threshold is the one of the track's length at that sighting.
        track = self.estimator.tracks.get(index)
        if track is None:  # an estimator keeping no tracks: the rollout's horizon, pooled
            h, length = t + ahead - rollout.origin_t, None
        else:
            h, length = t + ahead - track.t, track.length
        return regions.region(index, dist, h, rollout.origin, t + ahead, length, t)

    def memory_bytes(self) -> int:
        """Bytes the o-agent's decision state holds: plan, controller, estimator, sightings.

        Each part counts what it allocated itself; the map of the briefing and the env are the
        world's and are not counted (see the components' ``memory_bytes``).
        """
        plan = self._path.nbytes() if self._path is not None else 0
        return (
            plan
            + sys.getsizeof(self._last_seen)
            + self.controller.memory_bytes()
            + self.estimator.memory_bytes()
        )
