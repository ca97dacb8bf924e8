"""x-agent behaviours: fixed policies that never react to the o-agent (paper, Sec. III-B).

Every policy moves one cell per step (no wait action, so an x-agent never stops) and never into
a wall or an obstacle. Its randomness comes only from the :class:`UniformStream` it is given,
which no other part of the world draws from: the x-agent's trajectory is a pure function of the
episode seed, whatever the o-agent does (docs/model.md, "Measured per episode", pairing).

The registry :data:`XAGENT_POLICIES` is the one place to add a behaviour; the env's
``xagent_policy`` argument names one of its keys.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np
import numpy.typing as npt

from sabench.envs.maps import GridMap, NextHopField, UniformStream, World


class XAgentPolicy(ABC):
    """A fixed x-agent behaviour on one map.

    Args:
        world: The static map.
        stream: The x-agent's own uniform draws.
        epsilon: Probability of a uniformly random legal move instead of the policy's own move.
        start: Flat start cell.
        goal: Flat goal cell.
        path: Next-hop field to ``goal`` (already computed when the world was drawn).
    """

    name: ClassVar[str]
    #: True when the policy's moves do not depend on its goal (then it has no goal to redraw).
    goal_free: ClassVar[bool] = False
    #: True when :meth:`next_goals` is every goal of :meth:`goal_closure` but the one reached.
    redraw_uniform: ClassVar[bool] = True

    def __init__(
        self,
        world: GridMap,
        stream: UniformStream,
        epsilon: float,
        start: int,
        goal: int,
        path: NextHopField,
    ) -> None:
        self.world = world
        self.stream = stream
        self.epsilon = epsilon
        self.start = start
        self.goal = goal
        self.path = path
        #: Moves made so far (the env's step count: x-agents move once a step).
        self.moves = 0
        #: Each goal change: (the moves after which it took effect, the goal held before it).
        self._changes: list[tuple[int, int]] = []
        self._width = world.size + 2
        # Flat offsets of the four moves in the padded ``blocked`` layout, in action order.
        w = self._width
        self._pad_offsets = (-w, -1, w, 1)
        self._flat_offsets = (-world.size, -1, world.size, 1)

    def goal_after(self, moves: int) -> int:
        """The goal the x-agent held after ``moves`` moves: what the ``oracle`` reads for a
        sighting sensed at that step (a late detection's goal may since have been redrawn)."""
        for changed, before in self._changes:
            if changed > moves:
                return before
        return self.goal

    def _set_goal(self, goal: int, path: NextHopField) -> None:
        """Take ``goal`` as the new goal at this move, remembering the one it replaces."""
        self._changes.append((self.moves + 1, self.goal))
        self.goal, self.path = goal, path

    def next_goals(self, arrived: int) -> npt.NDArray[np.int64]:
        """Flat goals, equally likely, that the policy may draw on arriving at flat ``arrived``.

        What an exact predictor (the ``oracle`` estimator) mixes over after a possible arrival:
        by default every other free cell reachable from ``arrived`` (see :meth:`_new_goal`).
        """
        return reachable_from(self.world, arrived, exclude_self=True)

    def goal_closure(self, goal: int) -> npt.NDArray[np.int64]:
        """Every goal the policy can hold from ``goal`` on, ``goal`` included, ascending."""
        return reachable_from(self.world, goal)

    def random_move(self, cell: int) -> int:
        """A uniformly random legal move from flat ``cell``: the flat cell it leads to."""
        legal = self.legal_cells(cell)
        return legal[self.stream.index(len(legal))]

    @abstractmethod
    def move(self, cell: int) -> int:
        """The x-agent's next flat cell from flat ``cell``."""

    def legal_cells(self, cell: int) -> list[int]:
        """Flat cells one legal move away from flat ``cell``, in action order."""
        size = self.world.size
        r, c = divmod(cell, size)
        p = (r + 1) * self._width + c + 1
        blocked = self.world.blocked
        return [
            cell + flat
            for pad, flat in zip(self._pad_offsets, self._flat_offsets, strict=True)
            if not blocked[p + pad]
        ]

    def transition(self, cell: int) -> dict[int, float]:
        """The policy's distribution of the next flat cell from ``cell`` (its current goal).

        What the ``oracle`` estimator knows. At the goal itself the next goal is a future random
        draw, so the next move counts as uniformly random there.
        """
        legal = self.legal_cells(cell)
        uniform = 1.0 / len(legal)
        if cell == self.goal:
            return dict.fromkeys(legal, uniform)
        out = {nxt: self.epsilon * uniform for nxt in legal}
        nxt = int(self.path.pred[cell])
        out[nxt] = out.get(nxt, 0.0) + 1.0 - self.epsilon
        return out


class EpsilonShortest(XAgentPolicy):
    """The default x-agent (docs/model.md, "x-agents").

    With probability ``1 - epsilon`` a step along a shortest path to the x-agent's goal (ties in a
    fixed order), else a uniformly random legal move. On reaching its goal it draws a new one,
    uniformly among the other cells it can reach, so it never stagnates.
    """

    name = "epsilon_shortest"

    def move(self, cell: int) -> int:
        nxt = self.random_move(cell) if self.stream() < self.epsilon else self.path.hop[cell]
        if nxt == self.goal:
            self._new_goal(nxt)
        self.moves += 1
        return nxt

    def _new_goal(self, cell: int) -> None:
        free = self.world.free
        n = free.shape[0]
        while True:
            goal = int(free[self.stream.index(n)])
            if goal == cell:
                continue
            path = self.world.field_to(goal)
            if path.reachable(cell):
                self._set_goal(goal, path)
                return


class Patrol(EpsilonShortest):
    """Shuttles between its start and its goal along shortest paths (with ``epsilon`` noise)."""

    name = "patrol"

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self._fields = {self.goal: self.path}
        self._other = self.start
        self._ends = (self.start, self.goal)

    redraw_uniform = False

    def next_goals(self, arrived: int) -> npt.NDArray[np.int64]:
        """The other end of the patrol."""
        return np.array([e for e in self._ends if e != arrived], dtype=np.int64)

    def goal_closure(self, goal: int) -> npt.NDArray[np.int64]:
        """Both ends of the patrol."""
        return np.array(sorted(set(self._ends) | {goal}), dtype=np.int64)

    def _new_goal(self, cell: int) -> None:
        goal, self._other = self._other, self.goal
        if goal not in self._fields:
            self._fields[goal] = self.world.field_to(goal)
        self._set_goal(goal, self._fields[goal])


class RandomWalk(XAgentPolicy):
    """A uniformly random legal move every step (ignores ``epsilon`` and its goal)."""

    name = "random_walk"
    goal_free = True

    def move(self, cell: int) -> int:
        self.moves += 1
        return self.random_move(cell)

    def transition(self, cell: int) -> dict[int, float]:
        legal = self.legal_cells(cell)
        return dict.fromkeys(legal, 1.0 / len(legal))


def move_xagents(policies: list[XAgentPolicy], cells: list[int]) -> None:
    """Move every x-agent once, in index order: ``cells[i] = policies[i].move(cells[i])``.

    The same draws in the same order as those calls: an :class:`EpsilonShortest` (not a
    subclass) on the first one's stream is moved here, reading the stream's buffer itself (a
    call less per x-agent and draw); any other policy by its own :meth:`~XAgentPolicy.move`.
    """
    if not policies:
        return
    stream = policies[0].stream
    world = policies[0].world
    # Each cell's legal cells (XAgentPolicy.legal_cells), kept on the map: the same every call.
    legal_of: dict[int, list[int]] = world.__dict__.setdefault("_legal_flat", {})
    buf = stream.buffer
    j = stream.pos
    end = len(buf)
    for i, policy in enumerate(policies):
        cell = cells[i]
        if type(policy) is not EpsilonShortest or policy.stream is not stream:
            stream.pos = j
            cells[i] = policy.move(cell)
            buf, j = stream.buffer, stream.pos
            end = len(buf)
            continue
        if j >= end:
            buf, j = stream.refill(), 0
            end = len(buf)
        u = buf[j]
        j += 1
        if u < policy.epsilon:  # random_move(cell), its one draw read here
            legal = legal_of.get(cell) if policy.world is world else None
            if legal is None:
                legal = policy.legal_cells(cell)
                if policy.world is world:
                    legal_of[cell] = legal
            if j >= end:
                buf, j = stream.refill(), 0
                end = len(buf)
            n = len(legal)
            nxt = legal[min(int(buf[j] * n), n - 1)]
            j += 1
        else:
            nxt = policy.path.hop[cell]
        if nxt == policy.goal:
            stream.pos = j
            policy._new_goal(nxt)
            buf, j = stream.buffer, stream.pos
            end = len(buf)
        policy.moves += 1
        cells[i] = nxt
    stream.pos = j


def reachable_from(world: GridMap, cell: int, exclude_self: bool = False) -> npt.NDArray[np.int64]:
    """Flat free cells reachable from flat ``cell``, ascending (``cell`` itself unless excluded).

    The cells :meth:`EpsilonShortest._new_goal` draws a new goal among, uniformly: it redraws
    until the goal differs from ``cell`` and has a path to it.
    """
    pred = world.field_to(cell).pred
    reach = pred >= 0
    reach[cell] = not exclude_self
    return np.flatnonzero(reach).astype(np.int64)


def spawn_xagents(
    world: World, rng: np.random.Generator, policy: str, epsilon: float
) -> list[XAgentPolicy]:
    """The x-agents of a drawn world (agents ``1..n``), sharing one stream spawned from ``rng``.

    The stream is drawn from ``rng`` after the world, so it depends only on the episode seed.
    """
    stream = UniformStream(np.random.default_rng(rng.integers(2**63)))
    cls = XAGENT_POLICIES[policy]
    return [
        cls(world.map, stream, epsilon, world.starts[i], world.goals[i], world.fields[i])
        for i in range(1, len(world.starts))
    ]


#: Name -> class of every x-agent behaviour.
XAGENT_POLICIES: dict[str, type[XAgentPolicy]] = {
    cls.name: cls for cls in (EpsilonShortest, Patrol, RandomWalk)
}
