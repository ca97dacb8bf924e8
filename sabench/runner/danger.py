"""Danger in the loop: how often acting on a belief of a given age met the true x-agent.

At every step the decision flow hands the controller beliefs (observed x-agents at age 0,
hidden ones at their age ``a``, the steps since they were last seen), the runner checks each of
them after the move against the truth, which the o-agent never reads:

- ``met``: the o-agent's move met the x-agent (same cell, or the two swapped cells): severity 1;
- ``near``: it ended next to it (Manhattan distance 1) without meeting it: the near severity;
- ``flagged``: the belief had given the x-agent's true next cell at least ``risk.flag_prob``
  (under ``controller.belief=region``: the cell was inside the region), i.e. the estimate warned.

The danger risk at age ``a`` is ``P(met) * 1 + P(near) * S_near`` over the beliefs of that age;
``danger.csv`` holds the counts per (episode, age), and the report adds CIs by resampling
episodes (:func:`sabench.report.danger.danger_table`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import pandas as pd

from sabench.percept import XAgentBelief
from sabench.types import Cell

if TYPE_CHECKING:
    from sabench.runner.labels import EpisodeLabels

#: Count columns of ``danger.csv``, per (episode, age).
COUNTS: tuple[str, ...] = ("beliefs", "met", "near", "met_flagged", "near_flagged", "flagged")


class DangerTally:
    """Counts per (episode, age) of beliefs, meetings and near misses (module docstring).

    Args:
        flag_prob: ``risk.flag_prob``.
    """

    def __init__(self, flag_prob: float) -> None:
        self.flag_prob = flag_prob
        self.counts: dict[tuple[int, int], list[int]] = {}

    def add(
        self,
        episode: int,
        beliefs: Sequence[XAgentBelief],
        o_before: Cell,
        o_after: Cell,
        x_before: Sequence[Cell],
        x_after: Sequence[Cell],
    ) -> None:
        """Check one step's beliefs against where the o-agent and the x-agents went."""
        for b in beliefs:
            xb, xa = x_before[b.index], x_after[b.index]
            met = xa == o_after or (xa == o_before and xb == o_after)
            near = not met and abs(xa[0] - o_after[0]) + abs(xa[1] - o_after[1]) == 1
            flagged = (b.next_cells.get(xa, 0.0) or 0.0) >= self.flag_prob
            slot = self.counts.setdefault((episode, b.steps_since_seen), [0] * len(COUNTS))
            slot[0] += 1
            slot[1] += met
            slot[2] += near
            slot[3] += met and flagged
            slot[4] += near and flagged
            slot[5] += flagged

    def table(self, labels: EpisodeLabels) -> pd.DataFrame:
        """``danger.csv``: one row per (episode, age) with the run's labels."""
        rows = [
            {
                "estimator": labels.estimator,
                "controller": labels.controller,
                "size": labels.size,
                "radius": labels.radius,
                "trust_horizon": labels.trust_horizon,
                "episode": episode,
                "age": age,
                **dict(zip(COUNTS, counts, strict=True)),
            }
            for (episode, age), counts in sorted(self.counts.items())
        ]
        columns = ["estimator", "controller", "size", "radius", "trust_horizon", "episode", "age"]
        return pd.DataFrame(rows, columns=[*columns, *COUNTS])
