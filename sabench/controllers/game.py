"""``controller=game``: the game-theoretic controller of the paper (Sec. III-D, eq. 9).

For each of its four moves ``a`` the o-agent scores ``u_o(a) = -delta_d(a) - chi * phi_col(a)``:

- ``delta_d(a)``: the change of its static shortest-path distance to the goal (-1 for a step along
  a shortest path, +1 away from it, 0 for a move that is blocked and leaves it in place);
- ``phi_col(a)``: the predicted probability of a collision for that move, summed over x-agents
  (a union bound on "any collision"): the x-agent's next cell is the o-agent's next cell, or the
  two swap. The swap probability is ``min(P(x now at n_a), P(x next at o-agent's cell))``, the
  largest joint probability those two marginals allow. A move into a wall or an obstacle is a
  certain collision (+1), since the paper treats every collision alike.

With the stay action (``env.stay_action=true``) staying is a fifth candidate, action 4, with
``delta_d = 0`` and ``phi_col`` the predicted probability that an x-agent enters the o-agent's
cell. Eq. 9 scores a move by the change of the static distance, and this controller already
gives 0 to a blocked move, which leaves the o-agent in place as staying does: staying makes no
progress, so it costs one step against a move along the shortest path (-1) and one less than
a step away (+1), which costs two steps of arrival time (away and back). This is the reading
taken; scoring stay as a step away (+1) would make waiting no cheaper than a detour.

The x-agent's next-cell distribution is the estimator's prediction; with no estimator
(``estimator=none``) an observed x-agent is assumed to take any legal move with equal chance.
The move with the highest utility wins; ties go to the shortest-path move (docs/model.md).
With a risk budget (``controller.max_risk``, :mod:`sabench.controllers.shield`) the moves whose
``phi_col`` exceeds it are excluded first.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass

from sabench.controllers.base import (
    Briefing,
    Controller,
    FlowSettings,
    Percept,
    XAgentBelief,
    check_belief,
)
from sabench.controllers.shield import RiskShield, check_max_risk, collision_probs
from sabench.envs.maps import GridMap, NextHopField
from sabench.errors import ConfigError
from sabench.types import Cell, oagent_moves


class GameController(Controller):
    """Maximises ``u_o = -delta_d - chi * phi_col`` over the o-agent's four moves (five with
    ``stay_action``: 4 = stay)."""

    name = "game"

    def __init__(
        self, chi: float = 10.0, max_risk: float | None = None, stay_action: bool = False
    ) -> None:
        self.chi = chi
        self.shield = RiskShield.of(max_risk)
        self.stay_action = stay_action
        self._path: NextHopField | None = None
        self._world: GridMap | None = None
        self.last_utilities: list[float] = []
        #: The last step's risk per move (kept, and counted, only under a budget).
        self.last_risks: list[float] | None = None

    def reset(self, briefing: Briefing, path: NextHopField) -> None:
        """Keep the map and the shortest-path field of this episode."""
        self._path = path
        self._world = briefing.map
        self.last_utilities = []
        if self.shield is not None:
            self.last_risks = []
            self.shield.reset()

    def utilities(self, pos: Cell, beliefs: Sequence[XAgentBelief]) -> list[float]:
        """``u_o(a)`` for the actions 0..3 (0..4 with stay; eq. 9)."""
        path, world = self._path, self._world
        if path is None or world is None:
            raise RuntimeError("reset() the controller before act()")
        risks = collision_probs(world, pos, beliefs, self.stay_action)
        if self.shield is not None:
            self.last_risks = risks
        size = world.size
        here = path.distance(pos[0] * size + pos[1])
        out = []
        for (dr, dc), phi in zip(oagent_moves(self.stay_action), risks, strict=True):
            target = (pos[0] + dr, pos[1] + dc)
            # A blocked move and stay leave the o-agent in place: no change of distance.
            delta = (
                path.distance(target[0] * size + target[1]) - here if world.is_free(target) else 0
            )
            out.append(-delta - self.chi * phi)
        return out

    def act(self, percept: Percept, beliefs: Sequence[XAgentBelief]) -> int:
        """The move of highest utility (within the risk budget, if any); ties go to the
        shortest-path move."""
        u = self.utilities(percept.pos, beliefs)
        self.last_utilities = u
        path, world = self._path, self._world
        if path is None or world is None:
            raise RuntimeError("reset() the controller before act()")
        planned = path.next_action(percept.pos[0] * world.size + percept.pos[1])
        shield, risks = self.shield, self.last_risks
        allowed = shield.allowed(risks, planned) if shield is not None and risks else None
        if allowed is not None and len(allowed) < len(u):
            best = max(u[a] for a in allowed)
            if planned in allowed and u[planned] >= best - 1e-12:
                return planned
            return next(a for a in allowed if u[a] >= best - 1e-12)
        best = max(u)
        if u[planned] >= best - 1e-12:
            return planned
        return u.index(best)

    @property
    def forced_steps(self) -> int:
        """Steps of this episode at which every move exceeded the risk budget."""
        return 0 if self.shield is None else self.shield.forced_steps

    def memory_bytes(self) -> int:
        """Bytes this controller allocated itself: the last step's four (or five) utilities
        (and, under a risk budget, its risks and the shield).

        The controller builds no field of its own. Not counted: the shortest-path field it is
        handed at reset, which is the decision flow's plan and counted there
        (:meth:`~sabench.controllers.flow.SituationalAgent.memory_bytes`),
        and the briefing's map, borrowed from the world (with the legal moves it memoises).

        Returns:
            Bytes: the lists by ``sys.getsizeof`` and their floats (24 B each).
        """
        held = [self.last_utilities]
        if self.last_risks is not None:
            held.append(self.last_risks)
        total = sum(sys.getsizeof(v) + sum(sys.getsizeof(x) for x in v) for v in held)
        if self.shield is not None:
            total += self.shield.memory_bytes()
        return total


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
    #: The risk budget delta (sabench.controllers.shield): moves whose predicted collision
    #: probability exceeds it are excluded; null: none (eq. 9 exactly).
    max_risk: float | None = None

    def validate(self) -> None:
        """``chi`` must be >= 0; ``belief`` one of :data:`BELIEFS`; ``max_risk`` in [0, 1]."""
        check_belief(self.belief)
        check_max_risk(self.max_risk)
        if isinstance(self.chi, bool) or not (self.chi >= 0 and math.isfinite(self.chi)):
            raise ConfigError(f"'controller.chi' must be a finite number >= 0 (got {self.chi!r})")

    def build(self, radius: int, flow: FlowSettings | None = None) -> GameController:
        """A :class:`GameController` (the radius does not change it; the flow says whether the
        o-agent may stay, ``env.stay_action``)."""
        stay = flow is not None and flow.stay_action
        return GameController(self.chi, self.max_risk, stay)
