"""How o-agents share what they sense: the ``perception`` config group (``conf/perception/``).

- ``independent`` (the default): each o-agent acts on its own detections only.
- ``shared``: at every step each o-agent broadcasts its own detections (the agents it sees now,
  percept index -> cell) to the active o-agents within ``perception.range`` cells (Chebyshev
  distance, the metric of the square window), at most ``perception.budget_cells`` cells a step:
  x-agents first, then the other o-agents, each nearest to the sender first (ties: lower index
  first), one broadcast for all its receivers. A receiver adds what it does not see itself,
  its own cell excepted (it knows where it is), so it learns where the other o-agents are;
  nothing is relayed further. What was sent and what was new to its receivers is
  counted (``comm_cells_sent``, ``comm_cells_new`` in oagents.csv and, summed, episodes.csv;
  with ``record_steps``, ``steps.csv`` lists each step's cells sent).

Pooling runs in the runner between sensing and deciding; its CPU is not the o-agents' decision
time (it lands in ``env_cpu_s``), as the env's line of sight is not.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sabench.errors import ConfigError
from sabench.types import Cell

#: The values of ``perception.share``.
SHARES: tuple[str, ...] = ("detections", "tracks")


@dataclass
class IndependentPerceptionConfig:
    """Schema of ``conf/perception/independent.yaml``: no sharing."""

    #: Registry key.
    name: str = "independent"

    def validate(self) -> None:
        """Nothing to check."""

    def params(self) -> dict[str, Any]:
        """The ``perception_*`` columns of this option (empty where it has no such key)."""
        return {"perception_range": None, "perception_budget_cells": None, "perception_share": None}


@dataclass
class SharedPerceptionConfig:
    """Schema of ``conf/perception/shared.yaml``: detections pooled within a range, on a budget."""

    #: Registry key.
    name: str = "shared"
    #: o-agents within this Chebyshev distance (cells) of a sender receive its detections.
    range: int = 5
    #: Cells an o-agent may send per step (null: no limit; 0: nothing is sent).
    budget_cells: int | None = None
    #: What is sent: ``detections`` (the agents it sees now) or ``tracks`` (also the last
    #: sighting of each x-agent its estimator holds, with its age, up to its trust horizon).
    share: str = "detections"

    def validate(self) -> None:
        """Check the ranges.

        Raises:
            ConfigError: naming the key, the value and the rule.
        """
        if self.share not in SHARES:
            raise ConfigError(
                f"'perception.share' must be one of {', '.join(SHARES)} (got {self.share!r})"
            )
        r = self.range
        if isinstance(r, bool) or not isinstance(r, int) or r < 0:
            raise ConfigError(f"'perception.range' must be an integer >= 0 (got {r!r})")
        b = self.budget_cells
        if b is not None and (isinstance(b, bool) or not isinstance(b, int) or b < 0):
            raise ConfigError(
                f"'perception.budget_cells' must be an integer >= 0 or null (no limit) (got {b!r})"
            )

    def params(self) -> dict[str, Any]:
        """The ``perception_*`` columns of this option."""
        return {
            "perception_range": self.range,
            "perception_budget_cells": self.budget_cells,
            "perception_share": self.share,
        }


#: Option name -> schema of every perception setting.
PERCEPTION: dict[str, type] = {
    "independent": IndependentPerceptionConfig,
    "shared": SharedPerceptionConfig,
}


def _receivers(k: int, live: list[int], cells: list[Cell], reach: int) -> list[int]:
    """The live o-agents other than ``k`` within Chebyshev distance ``reach`` of it."""
    r, c = cells[k]
    return [j for j in live if j != k and max(abs(cells[j][0] - r), abs(cells[j][1] - c)) <= reach]


def pool(
    seen: list[dict[int, Cell] | None],
    cells: list[Cell],
    n_xagents: int,
    reach: int,
    budget: int | None,
) -> tuple[list[dict[int, Cell] | None], list[tuple[tuple[int, Cell], ...]], list[int]]:
    """Every active o-agent's detections merged with those its neighbours send (module doc).

    Args:
        seen: Per o-agent its own detections (None: arrived, neither sends nor receives).
        cells: Every o-agent's cell.
        n_xagents: Number of x-agents (o-agent ``j``'s percept index is ``n_xagents + j``).
        reach: ``perception.range``.
        budget: ``perception.budget_cells`` (None: no limit).

    Returns:
        The merged detections (new dicts where something was added), what each o-agent sent
        (percept index and cell; empty without a receiver in range) and the number of cells each
        received that it did not see itself.
    """
    m = len(seen)
    sent: list[tuple[tuple[int, Cell], ...]] = [()] * m
    new = [0] * m
    live = [k for k in range(m) if seen[k] is not None]
    if len(live) < 2 or budget == 0:
        return seen, sent, new
    out = list(seen)
    for k in live:
        own = seen[k]
        if not own:
            continue
        r, c = cells[k]
        receivers = _receivers(k, live, cells, reach)
        if not receivers:
            continue

        def rank(item: tuple[int, Cell], r: int = r, c: int = c) -> tuple[bool, int, int]:
            index, (xr, xc) = item
            return index >= n_xagents, max(abs(xr - r), abs(xc - c)), index

        # One broadcast to every receiver; each skips only its own cell (it knows where it is),
        # so a receiver learns where the other o-agents are.
        items = sorted(own.items(), key=rank)
        if budget is not None:
            items = items[:budget]
        if not items:
            continue
        sent[k] = tuple(items)
        for j in receivers:
            mine = out[j]
            assert mine is not None
            for index, cell in items:
                if index not in mine and index != n_xagents + j:
                    if mine is seen[j]:
                        mine = out[j] = dict(mine)
                    mine[index] = cell
                    new[j] += 1
    return out, sent, new


def pool_tracks(
    held: list[dict[int, tuple[Cell, int]] | None],
    cells: list[Cell],
    n_xagents: int,
    reach: int,
    budget: int | None,
) -> tuple[
    list[dict[int, tuple[Cell, int]] | None], list[tuple[tuple[int, Cell, int], ...]], list[int]
]:
    """``perception.share=tracks``: pool what each o-agent knows, sightings with their ages.

    Args:
        held: Per o-agent (None: arrived) percept index -> (cell, age): the agents it sees now
            (age 0) and, for the x-agents its estimator tracks, the last sighting and its age.
        cells, n_xagents, reach, budget: As :func:`pool`; the budget ranks x-agents first, then
            the freshest, then the nearest to the sender.

    Returns:
        Per o-agent what it then knows (a received sighting replaces its own only where it is
        fresher; its own cell is never taken), what each sent (index, cell, age) and how many
        entries each received that were new or fresher.
    """
    m = len(held)
    sent: list[tuple[tuple[int, Cell, int], ...]] = [()] * m
    new = [0] * m
    live = [k for k in range(m) if held[k] is not None]
    if len(live) < 2 or budget == 0:
        return held, sent, new
    out = [dict(h) if h is not None else None for h in held]
    for k in live:
        own = held[k]
        if not own:
            continue
        r, c = cells[k]
        receivers = _receivers(k, live, cells, reach)
        if not receivers:
            continue

        def rank(item: tuple[int, Cell, int], r: int = r, c: int = c) -> tuple[bool, int, int, int]:
            index, (xr, xc), age = item
            return index >= n_xagents, age, max(abs(xr - r), abs(xc - c)), index

        items = sorted(((i, cell, age) for i, (cell, age) in own.items()), key=rank)
        if budget is not None:
            items = items[:budget]
        sent[k] = tuple(items)
        for j in receivers:
            mine = out[j]
            assert mine is not None
            for index, cell, age in items:
                if index == n_xagents + j:
                    continue
                have = mine.get(index)
                if have is None or have[1] > age:
                    mine[index] = (cell, age)
                    new[j] += 1
    return out, sent, new
