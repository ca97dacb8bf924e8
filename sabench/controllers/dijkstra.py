"""``controller=dijkstra``: the shortest path on the static map (the paper's optimal strategy).

It ignores x-agents entirely: what the flow hands it, observed or estimated, changes nothing.
The path comes from one breadth-first search per episode (on a unit-cost grid BFS gives the same
distances as Dijkstra's algorithm at a fraction of the cost).

With a risk budget (``controller.max_risk``, :mod:`sabench.controllers.shield`) it is the
shortest path behind a shield: when its move's predicted collision probability exceeds the
budget, it takes the allowed move nearest the goal (ties: action order), or, when none is
allowed, the least risky move. With the stay action (``env.stay_action=true``) staying is a
fifth candidate (action 4, the o-agent's own cell's distance, so it comes before a step away):
the shield may then wait instead of forcing a move. Without a budget it never stays.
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
from sabench.controllers.shield import RiskShield, check_max_risk, collision_probs
from sabench.envs.maps import GridMap, NextHopField
from sabench.types import oagent_moves


class DijkstraController(Controller):
    """Follows the static shortest-path field to the goal."""

    name = "dijkstra"

    def __init__(self, max_risk: float | None = None, stay_action: bool = False) -> None:
        self.shield = RiskShield.of(max_risk)
        self.stay_action = stay_action
        self._path: NextHopField | None = None
        self._world: GridMap | None = None
        self._size = 0

    def reset(self, briefing: Briefing, path: NextHopField) -> None:
        """Keep the shortest-path field of this episode."""
        self._path = path
        self._world = briefing.map
        self._size = briefing.size
        if self.shield is not None:
            self.shield.reset()

    def act(self, percept: Percept, beliefs: Sequence[XAgentBelief]) -> int:
        """The shortest-path move from the o-agent's cell (behind the shield, if any)."""
        path, world = self._path, self._world
        if path is None or world is None:
            raise RuntimeError("reset() the controller before act()")
        r, c = percept.pos
        planned = path.next_action(r * self._size + c)
        if self.shield is None or not beliefs:
            return planned
        risks = collision_probs(world, percept.pos, beliefs, self.stay_action)
        allowed = self.shield.allowed(risks, planned)
        if planned in allowed:
            return planned

        def distance(action: int) -> int:
            dr, dc = oagent_moves(self.stay_action)[action]
            target = (r + dr, c + dc)
            cell = target if world.is_free(target) else percept.pos
            return path.distance(cell[0] * self._size + cell[1])

        return min(allowed, key=lambda a: (distance(a), a))

    @property
    def forced_steps(self) -> int:
        """Steps of this episode at which every move exceeded the risk budget."""
        return 0 if self.shield is None else self.shield.forced_steps

    def memory_bytes(self) -> int:
        """Nothing of its own but the shield of a risk budget.

        The other state is the shortest-path field handed in at reset, which is the decision
        flow's plan and counted there
        (:meth:`~sabench.controllers.flow.SituationalAgent.memory_bytes`), the briefing's map
        (borrowed) and the grid side.

        Returns:
            0 without a budget; the shield's bytes with one.
        """
        return 0 if self.shield is None else self.shield.memory_bytes()


@dataclass
class DijkstraConfig:
    """Schema of ``conf/controller/dijkstra.yaml``."""

    #: Registry key.
    name: str = "dijkstra"
    #: The risk budget delta (sabench.controllers.shield); null: none (the plain shortest path).
    max_risk: float | None = None

    def validate(self) -> None:
        """``max_risk`` must be null or in [0, 1]."""
        check_max_risk(self.max_risk)

    def build(self, radius: int, flow: FlowSettings | None = None) -> DijkstraController:
        """A :class:`DijkstraController` (the radius does not matter to it; the flow says
        whether the o-agent may stay, ``env.stay_action``)."""
        return DijkstraController(self.max_risk, flow is not None and flow.stay_action)
