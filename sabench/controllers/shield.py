"""The risk budget (``controller.max_risk``): how much collision risk a move may carry.

Data sheet:

- **Risk of a move** ``phi_col(a)``: the predicted probability of a collision if the o-agent
  takes move ``a`` (paper eq. 9, as the game controller weighs it), summed over the x-agents it
  is handed (a union bound on "any collision"): the x-agent's next cell is the o-agent's next
  cell, or the two swap (``min(P(x now at n_a), P(x next at the o-agent's cell))``, the largest
  joint probability those two marginals allow). A move into a wall or an obstacle is a certain
  collision (1). With the stay action (``env.stay_action=true``) staying is a fifth move, of
  risk the probability that an x-agent enters the o-agent's cell (no swap: the o-agent does
  not leave it). An observed x-agent of which the estimator predicts nothing
  (``estimator=none``) takes any legal move with equal chance. With ``controller.belief=region``
  every cell of a calibrated region counts as occupied with probability 1, so the budget is a
  conformal shield.
- **Budget** ``delta = controller.max_risk``: a move whose risk exceeds ``delta`` is excluded
  before the controller chooses (the game controller's best utility, the shortest path's move,
  the DQN's argmax). When every move exceeds it, the least risky move is taken (ties: the
  shortest-path move, then action order) and the step is counted as *forced*
  (``episodes.csv``'s ``forced_steps``). With the stay action, staying is one of the candidate
  moves: when it is within the budget the step is not forced, and the controller may wait
  instead of taking a move beyond the budget.
- **Off by default** (``max_risk: null``): every move is allowed, and each controller decides
  exactly as without the budget (eq. 9 for ``game``).
- **Cost**: one pass over the handed beliefs per decided step (four moves, five with stay), the
  same pass the game controller makes for its utilities.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping, Sequence

from sabench.envs.maps import GridMap
from sabench.errors import ConfigError
from sabench.percept import XAgentBelief
from sabench.types import Cell, oagent_moves


def uniform_next(world: GridMap, cell: Cell) -> dict[Cell, float]:
    """Any legal move from ``cell`` with equal chance (no model of the x-agent)."""
    moves = world.legal_moves(cell)
    if not moves:
        return {cell: 1.0}
    return {nxt: 1.0 / len(moves) for _, nxt in moves}


def collision_probs(
    world: GridMap, pos: Cell, beliefs: Sequence[XAgentBelief], stay: bool = False
) -> list[float]:
    """``phi_col(a)`` for the actions 0..3 from ``pos`` (see the module's data sheet).

    Args:
        world: The static map.
        pos: The o-agent's cell.
        beliefs: The beliefs handed to the controller, one per x-agent.
        stay: Add action 4, stay (``env.stay_action``): the x-agents' probability of entering
            ``pos``.

    Returns:
        Four risks (five with ``stay``); a blocked move (wall or obstacle) starts at 1.
    """
    per_belief: list[tuple[Mapping[Cell, float], Mapping[Cell, float], float]] = []
    for b in beliefs:
        now = b.cells if b.cells else ({b.cell: 1.0} if b.cell is not None else {})
        nxt = b.next_cells
        if not nxt and b.cell is not None:
            nxt = uniform_next(world, b.cell)
        per_belief.append((now, nxt, nxt.get(pos, 0.0)))
    out = []
    for dr, dc in oagent_moves(stay):
        target = (pos[0] + dr, pos[1] + dc)
        if (dr, dc) == (0, 0):
            phi = 0.0  # stay: no wall, no obstacle, and no swap below (target == pos)
        elif world.is_free(target):
            phi = 0.0
        else:
            target, phi = pos, 1.0
        for now, nxt, next_here in per_belief:
            phi += nxt.get(target, 0.0)
            if target != pos:
                phi += min(now.get(target, 0.0), next_here)
        out.append(phi)
    return out


def check_max_risk(value: object) -> None:
    """Raise :class:`~sabench.errors.ConfigError` unless ``value`` is null or in [0, 1]."""
    if value is None:
        return
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(
            f"'controller.max_risk' must be null or a number in [0, 1] (got {value!r})"
        )
    if not (math.isfinite(value) and 0.0 <= value <= 1.0):
        raise ConfigError(f"'controller.max_risk' must be null or in [0, 1] (got {value!r})")


class RiskShield:
    """The moves a budget allows, and the count of steps it forced (:meth:`of` makes none for
    no budget).

    Args:
        max_risk: ``delta``.

    Attributes:
        forced_steps: Steps of this episode at which every move exceeded the budget.
    """

    __slots__ = ("forced_steps", "max_risk")

    def __init__(self, max_risk: float) -> None:
        self.max_risk = max_risk
        self.forced_steps = 0

    @classmethod
    def of(cls, max_risk: float | None) -> RiskShield | None:
        """The shield of a budget; None for no budget, so that a controller without one holds
        (and counts, in ``decision_mem_kb``) nothing more than before budgets existed."""
        return None if max_risk is None else cls(float(max_risk))

    def memory_bytes(self) -> int:
        """Bytes of the shield: its object and its budget's float (ints are not counted)."""
        return sys.getsizeof(self) + sys.getsizeof(self.max_risk)

    def reset(self) -> None:
        """A new episode: no forced step yet."""
        self.forced_steps = 0

    def allowed(self, risks: Sequence[float], planned: int) -> list[int]:
        """The actions within the budget, in action order; when none is, the least risky one
        alone (ties: ``planned``, then action order), and the step counts as forced.

        ``risks`` holds one risk per candidate action: four, or five with the stay action, so
        that an allowed stay keeps the step from being forced."""
        budget = self.max_risk + 1e-12
        ok = [a for a in range(len(risks)) if risks[a] <= budget]
        if ok:
            return ok
        self.forced_steps += 1
        least = min(risks)
        if risks[planned] <= least + 1e-12:
            return [planned]
        return [risks.index(least)]
