"""``controller=game``: the game-theoretic controller of the paper (Sec. III-D, eq. 9).

For each of its four moves ``a`` the o-agent scores ``u_o(a) = -delta_d(a) - chi * phi_col(a)``:

- ``delta_d(a)``: the change of its static shortest-path distance to the goal (-1 for a step along
  a shortest path, +1 away from it, 0 for a move that is blocked and leaves it in place);
- ``phi_col(a)``: the predicted probability of a collision for that move, summed over x-agents
  (a union bound on "any collision"): the x-agent's next cell is the o-agent's next cell, or the
  two swap. The swap probability is ``min(P(x now at n_a), P(x next at o-agent's cell))``, the
  largest joint probability those two marginals allow. A move into a wall or an obstacle is a
  certain collision (+1), since the paper treats every collision alike.

The x-agent's next-cell distribution is the estimator's prediction; with no estimator
(``estimator=none``) an observed x-agent is assumed to take any legal move with equal chance.
The move with the highest utility wins; ties go to the shortest-path move (docs/model.md).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from sabench.controllers.base import (
    Briefing,
    Controller,
    FlowSettings,
    Percept,
    XAgentBelief,
    check_belief,
)
from sabench.envs.maps import GridMap, NextHopField
from sabench.errors import ConfigError
from sabench.types import MOVES, Cell


def uniform_next(world: GridMap, cell: Cell) -> dict[Cell, float]:
    """Any legal move from ``cell`` with equal chance (no model of the x-agent)."""
    moves = world.legal_moves(cell)
    if not moves:
        return {cell: 1.0}
    return {nxt: 1.0 / len(moves) for _, nxt in moves}


class GameController(Controller):
    """Maximises ``u_o = -delta_d - chi * phi_col`` over the o-agent's four moves."""

    name = "game"

    def __init__(self, chi: float = 10.0) -> None:
        self.chi = chi
        self._path: NextHopField | None = None
        self._world: GridMap | None = None
        self.last_utilities: list[float] = []

    def reset(self, briefing: Briefing, path: NextHopField) -> None:
        """Keep the map and the shortest-path field of this episode."""
        self._path = path
        self._world = briefing.map
        self.last_utilities = []

    def utilities(self, pos: Cell, beliefs: Sequence[XAgentBelief]) -> list[float]:
        """``u_o(a)`` for the actions 0..3 (eq. 9)."""
        path, world = self._path, self._world
        if path is None or world is None:
            raise RuntimeError("reset() the controller before act()")
        size = world.size
        here = path.distance(pos[0] * size + pos[1])
        # Per belief: its cell distributions now and next, and P(next at the o-agent's cell).
        beliefs_now: list[tuple[Mapping[Cell, float], Mapping[Cell, float], float]] = []
        for b in beliefs:
            now = b.cells if b.cells else ({b.cell: 1.0} if b.cell is not None else {})
            nxt = b.next_cells
            if not nxt and b.cell is not None:
                nxt = uniform_next(world, b.cell)
            beliefs_now.append((now, nxt, nxt.get(pos, 0.0)))
        out = []
        for dr, dc in MOVES:
            target = (pos[0] + dr, pos[1] + dc)
            if world.is_free(target):
                delta = path.distance(target[0] * size + target[1]) - here
                phi = 0.0
            else:
                target, delta, phi = pos, 0, 1.0
            for now, nxt, next_here in beliefs_now:
                phi += nxt.get(target, 0.0)
                if target != pos:
                    phi += min(now.get(target, 0.0), next_here)
            out.append(-delta - self.chi * phi)
        return out

    def act(self, percept: Percept, beliefs: Sequence[XAgentBelief]) -> int:
        """The move of highest utility; ties go to the shortest-path move."""
        u = self.utilities(percept.pos, beliefs)
        self.last_utilities = u
        path, world = self._path, self._world
        if path is None or world is None:
            raise RuntimeError("reset() the controller before act()")
        planned = path.next_action(percept.pos[0] * world.size + percept.pos[1])
        best = max(u)
        if u[planned] >= best - 1e-12:
            return planned
        return u.index(best)

    def memory_bytes(self) -> int:
        """Bytes this controller allocated itself: the last step's four utilities.

        The controller builds no field of its own. Not counted: the shortest-path field it is
        handed at reset, which is the decision flow's plan and counted there
        (:meth:`~sabench.controllers.flow.SituationalAgent.memory_bytes`),
        and the briefing's map, borrowed from the world (with the legal moves it memoises).

        Returns:
            Bytes: the list by ``sys.getsizeof`` and its floats (24 B each).
        """
        u = self.last_utilities
        return sys.getsizeof(u) + sum(sys.getsizeof(x) for x in u)


@dataclass
class GameConfig:
    """Schema of ``conf/controller/game.yaml``."""

    #: Registry key.
    name: str = "game"
    #: chi: weight of the collision probability against one step of distance (paper eq. 9).
    chi: float = 10.0
    #: What phi_col weighs: the predicted distribution, or the calibrated region (each of its
    #: cells counted as occupied with probability 1).
    belief: str = "distribution"

    def validate(self) -> None:
        """``chi`` must be >= 0; ``belief`` one of :data:`BELIEFS`."""
        check_belief(self.belief)
        if isinstance(self.chi, bool) or not (self.chi >= 0 and math.isfinite(self.chi)):
            raise ConfigError(f"'controller.chi' must be a finite number >= 0 (got {self.chi!r})")

    def build(self, radius: int, flow: FlowSettings | None = None) -> GameController:
        """A :class:`GameController` (the radius does not change it)."""
        return GameController(self.chi)
