"""``controller=dijkstra``: the shortest path on the static map (the paper's optimal strategy).

It ignores x-agents entirely: what the flow hands it, observed or estimated, changes nothing.
The path comes from one breadth-first search per episode (on a unit-cost grid BFS gives the same
distances as Dijkstra's algorithm at a fraction of the cost).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from sabench.controllers.base import (
    Briefing,
    Controller,
    FlowSettings,
    Percept,
    XAgentBelief,
)
from sabench.envs.maps import NextHopField


class DijkstraController(Controller):
    """Follows the static shortest-path field to the goal."""

    name = "dijkstra"

    def __init__(self) -> None:
        self._path: NextHopField | None = None
        self._size = 0

    def reset(self, briefing: Briefing, path: NextHopField) -> None:
        """Keep the shortest-path field of this episode."""
        self._path = path
        self._size = briefing.size

    def act(self, percept: Percept, beliefs: Sequence[XAgentBelief]) -> int:
        """The shortest-path move from the o-agent's cell."""
        if self._path is None:
            raise RuntimeError("reset() the controller before act()")
        r, c = percept.pos
        return self._path.next_action(r * self._size + c)

    def memory_bytes(self) -> int:
        """Nothing of its own: 0 bytes.

        The only state is the shortest-path field handed in at reset, which is the decision
        flow's plan and counted there
        (:meth:`~sabench.controllers.flow.SituationalAgent.memory_bytes`),
        and the grid side.

        Returns:
            0.
        """
        return 0


@dataclass
class DijkstraConfig:
    """Schema of ``conf/controller/dijkstra.yaml``."""

    #: Registry key.
    name: str = "dijkstra"

    def validate(self) -> None:
        """Nothing to check."""

    def build(self, radius: int, flow: FlowSettings | None = None) -> DijkstraController:
        """A :class:`DijkstraController` (the radius does not matter to it)."""
        return DijkstraController()
