"""A controller of one's own: keep away from the x-agents, else follow the shortest path.

It scores each of the four moves by the shortest-path distance to the goal it leaves and adds
``caution`` for every believed x-agent cell (seen now, or the estimator's most likely next cell)
within ``margin`` Manhattan steps of the move's cell, and takes the lowest score (ties: the
shortest-path move). It imports only the package's public surface: the controller interface and
what the o-agent knows (``sabench.percept``).
"""

from __future__ import annotations

from collections.abc import Sequence

from sabench.controllers import Controller
from sabench.envs.maps import NextHopField
from sabench.percept import Briefing, Percept, XAgentBelief
from sabench.types import MOVES


class KeepAway(Controller):
    """Shortest path, with a penalty near believed x-agent cells.

    Args:
        caution: Cost added per believed x-agent within ``margin`` of a move's cell (steps).
        margin: Manhattan distance that counts as near.
    """

    def __init__(self, caution: float = 3.0, margin: int = 1) -> None:
        self.caution = caution
        self.margin = margin
        self._path: NextHopField | None = None
        self._briefing: Briefing | None = None

    def reset(self, briefing: Briefing, path: NextHopField) -> None:
        self._briefing, self._path = briefing, path

    def act(self, percept: Percept, beliefs: Sequence[XAgentBelief]) -> int:
        assert self._path is not None and self._briefing is not None, "reset() first"
        size, world = self._briefing.size, self._briefing.map
        r, c = percept.pos
        planned = self._path.next_action(r * size + c)
        threats = []
        for belief in beliefs:
            if belief.cell is not None:
                threats.append(belief.cell)
            if belief.next_cells:
                threats.append(max(belief.next_cells, key=belief.next_cells.get))
        best, best_score = planned, None
        for action, (dr, dc) in enumerate(MOVES):
            cell = (r + dr, c + dc)
            if not world.is_free(cell):
                continue
            distance = self._path.distance(cell[0] * size + cell[1])
            if distance < 0:  # a free cell the goal cannot be reached from
                continue
            score = float(distance)
            score += self.caution * sum(
                abs(cell[0] - t[0]) + abs(cell[1] - t[1]) <= self.margin for t in threats
            )
            if (
                best_score is None
                or score < best_score
                or (score == best_score and action == planned)
            ):
                best, best_score = action, score
        return best
