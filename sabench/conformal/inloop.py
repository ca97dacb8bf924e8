"""In-loop coverage of the regions handed to the controller (``coverage_inloop.csv``).

What: in a navigation job with ``controller.belief=region``, every region the flow handed the
controller (:attr:`RegionBeliefs.issued <sabench.conformal.regions.RegionBeliefs.issued>`) whose
target step the runner can check against the x-agent's true cell, which it reads after the
decision (the o-agent never does): a region of where a hidden x-agent is *now* against its cell
at the step decided, a region of its *next* cell against its cell after the move. Covered: the
true cell is inside the region.

Shape of :meth:`InloopCoverage.table`, one row per (age, target):

- ``estimator``, ``method`` (``split`` / ``adaptive``), ``alpha``: the regions';
- ``age``: steps since the sensing of the sighting the belief rests on (0 while in sight);
- ``target``: ``next`` (the belief's next-cell region, ``age + 1`` steps after the sighting) or
  ``now`` (a hidden x-agent's region of where it is now, ``age`` steps after);
- ``n``: regions checked; ``coverage``: the share that held the true cell;
- ``coverage_lo``, ``coverage_hi``: its 95% interval (percentile), test and calibration draws
  both. The test draw is a bootstrap over episodes (whole episodes: the regions of one episode
  are dependent). The calibration draw is the Beta law of a split region's coverage given the
  ``n_c`` scores behind its threshold (:func:`~sabench.conformal.intervals.beta_deviations`;
  the loop keeps no test scores to replay): each threshold column ``c`` (horizon, track-length
  bin, scores behind it) adds its deviation, weighted by its share of the row's regions, to
  every replicate; columns are drawn independently (they come from different anchors of the
  calibration trajectories). For ``adaptive`` the same term is added: its levels move with the
  errors, so it bounds the calibration's part rather than drawing it. Two approximations, both
  toward a wider interval: the law is exact for continuous scores, and the ``u = 0`` scores of
  the loop tie at 0 (a true cell ranked first), where coverage can only be higher.

Units: shares of regions (0..1).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from sabench.conformal.intervals import beta_deviations
from sabench.conformal.regions import Issued
from sabench.types import Cell

#: Columns of ``coverage_inloop.csv``, in order.
COLUMNS: tuple[str, ...] = (
    "estimator",
    "method",
    "alpha",
    "age",
    "target",
    "n",
    "coverage",
    "coverage_lo",
    "coverage_hi",
)


class InloopCoverage:
    """Counts of checked regions per (episode, age, target, threshold column).

    Args:
        estimator: The estimator's name.
        method: ``conformal.method``.
        alpha: ``conformal.alpha``.
    """

    def __init__(self, estimator: str, method: str, alpha: float) -> None:
        self.estimator = estimator
        self.method = method
        self.alpha = alpha
        #: (episode, age, target, (h, row, behind)) -> [regions, covered].
        self.counts: dict[tuple[int, int, str, tuple[int, int, int]], list[int]] = {}

    def add(
        self,
        episode: int,
        issued: Sequence[Issued],
        t: int,
        x_now: Sequence[Cell | None],
        x_next: Sequence[Cell | None],
    ) -> None:
        """Check the regions handed over at the decision of step ``t`` against the x-agents'
        true cells at ``t`` (``x_now``) and ``t + 1`` (``x_next``), by percept index (None: an
        agent that has left the grid, not checked)."""
        for r in issued:
            if r.target_t == t:
                truth, target = x_now[r.index], "now"
            elif r.target_t == t + 1:
                truth, target = x_next[r.index], "next"
            else:
                continue
            if truth is None:
                continue
            slot = self.counts.setdefault((episode, r.age, target, (r.h, r.row, r.behind)), [0, 0])
            slot[0] += 1
            slot[1] += truth in r.cells

    def table(self, seed: int, n_boot: int = 1000, level: float = 0.95) -> pd.DataFrame:
        """The rows of the module docstring, by age then target (``next`` first)."""
        by: dict[tuple[int, str], dict[tuple[int, int, int], dict[int, list[int]]]] = {}
        for (episode, age, target, column), (n, covered) in self.counts.items():
            cell = by.setdefault((age, target), {}).setdefault(column, {})
            slot = cell.setdefault(episode, [0, 0])
            slot[0] += n
            slot[1] += covered
        rng = np.random.default_rng([seed, 7, 11])
        tail = (1.0 - level) / 2.0
        rows = []
        for age, target in sorted(by, key=lambda k: (k[0], k[1] != "next")):
            columns = by[(age, target)]
            episodes = sorted({e for per in columns.values() for e in per})
            where = {e: j for j, e in enumerate(episodes)}
            n_e = np.zeros(len(episodes))
            c_e = np.zeros(len(episodes))
            dev = np.zeros(n_boot)
            total = sum(s[0] for per in columns.values() for s in per.values())
            for (_, _, behind), per in sorted(columns.items()):
                share = sum(s[0] for s in per.values()) / total
                dev += share * beta_deviations(behind, self.alpha, n_boot, rng)
                for e, (n, covered) in per.items():
                    n_e[where[e]] += n
                    c_e[where[e]] += covered
            draw = rng.integers(0, len(episodes), size=(n_boot, len(episodes)))
            boot = c_e[draw].sum(axis=1) / np.maximum(n_e[draw].sum(axis=1), 1.0) + dev
            lo, hi = np.quantile(np.clip(boot, 0.0, 1.0), [tail, 1.0 - tail])
            rows.append(
                {
                    "estimator": self.estimator,
                    "method": self.method,
                    "alpha": self.alpha,
                    "age": age,
                    "target": target,
                    "n": int(n_e.sum()),
                    "coverage": float(c_e.sum() / n_e.sum()),
                    "coverage_lo": float(lo),
                    "coverage_hi": float(hi),
                }
            )
        return pd.DataFrame(rows, columns=list(COLUMNS))
