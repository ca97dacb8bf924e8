"""What the o-agent knows when it decides: the public surface a controller or estimator imports.

This module sits on the ground floor of the package (it imports only :mod:`sabench.envs.maps`
and :mod:`sabench.types`), below the controllers and the estimators, so that a plugin (your own
controller or estimator, docs/guide.md "Your own method") imports its inputs from one place:

- :class:`Briefing`: what the o-agent is told before an episode (the static map, its start, its
  goal, its radius);
- :class:`Percept`: what it perceives at one step (its cell, the x-agents observed now);
- :class:`XAgentBelief`: what the decision flow hands a controller about one x-agent (its cell
  when seen now, else the estimator's distributions).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import NamedTuple

from sabench.envs.maps import GridMap
from sabench.types import Cell, ObsArray


@dataclass(frozen=True)
class Briefing:
    """What the o-agent is told before an episode: the static map, its start and its goal.

    The static map is known a priori (the paper's Dijkstra plans on it); x-agents are not.

    Attributes:
        map: The static map.
        start: The o-agent's start cell.
        goal: The o-agent's goal cell.
        radius: The observation radius ``r``.
    """

    map: GridMap
    start: Cell
    goal: Cell
    radius: int

    @property
    def size(self) -> int:
        """Grid side ``L``."""
        return self.map.size


#: No sighting is late: every one was sensed at the step it is handed over.
CURRENT: Mapping[int, int] = MappingProxyType({})


class Percept(NamedTuple):
    """What the o-agent perceives at one step (immutable; a named tuple, cheap to make per step).

    Attributes:
        t: Steps taken so far in the episode.
        obs: The observation vector ``((2r+1)**2 + 2,)`` of the env; its window marks only the
            x-agents delivered at this step, sensed now inside the window the sensing policy
            paid for (a blind step: the static map alone; :mod:`sabench.runner.scan`).
        pos: The o-agent's own cell.
        visible: The x-agents reported now: index -> the cell they were sensed in.
        ages: Per reported x-agent, the steps since it was sensed (0, or absent: sensed now; a
            late detection, ``env.sensing_delay``, is a sighting of that age, which the
            decision flow hands the controller as an estimate, never as a current cell).
    """

    t: int
    obs: ObsArray
    pos: Cell
    visible: Mapping[int, Cell]
    ages: Mapping[int, int] = CURRENT

    def sensed_at(self, index: int) -> int:
        """The step at which x-agent ``index``'s reported cell was sensed."""
        return self.t - self.ages.get(index, 0)


class XAgentBelief(NamedTuple):
    """The o-agent's belief about one x-agent, handed to a controller (immutable; made per step).

    Attributes:
        index: The x-agent's index.
        cell: Its cell if observed this step, else None (estimated).
        steps_since_seen: 0 when observed now.
        cells: Distribution of its cell now (a point mass when observed; empty: unknown).
        next_cells: Predicted distribution of its next cell (empty: the estimator knows nothing).
    """

    index: int
    cell: Cell | None
    steps_since_seen: int
    cells: Mapping[Cell, float]
    next_cells: Mapping[Cell, float]

    def mode(self) -> Cell | None:
        """The most likely current cell (ties: the smallest), None if nothing is known."""
        if self.cell is not None:
            return self.cell
        if not self.cells:
            return None
        mode = getattr(self.cells, "mode", None)  # a GridDist finds it in its array
        if mode is not None:
            return mode()  # type: ignore[no-any-return]
        best = max(self.cells.values())
        return min(c for c, p in self.cells.items() if p >= best - 1e-12)
