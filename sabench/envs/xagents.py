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
        self._width = world.size + 2
        # Flat offsets of the four moves in the padded ``blocked`` layout, in action order.
        w = self._width
        self._pad_offsets = (-w, -1, w, 1)
        self._flat_offsets = (-world.size, -1, world.size, 1)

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
        nxt = self.random_move(cell) if self.stream() < self.epsilon else int(self.path.pred[cell])
        if nxt == self.goal:
            self._new_goal(nxt)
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
                self.goal, self.path = goal, path
                return


class Patrol(EpsilonShortest):
    """Shuttles between its start and its goal along shortest paths (with ``epsilon`` noise)."""

    name = "patrol"

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self._fields = {self.goal: self.path}
        self._other = self.start

    def _new_goal(self, cell: int) -> None:
        goal, self._other = self._other, self.goal
        if goal not in self._fields:
            self._fields[goal] = self.world.field_to(goal)
        self.goal, self.path = goal, self._fields[goal]


class RandomWalk(XAgentPolicy):
    """A uniformly random legal move every step (ignores ``epsilon`` and its goal)."""

    name = "random_walk"

    def move(self, cell: int) -> int:
        return self.random_move(cell)

    def transition(self, cell: int) -> dict[int, float]:
        legal = self.legal_cells(cell)
        return dict.fromkeys(legal, 1.0 / len(legal))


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
