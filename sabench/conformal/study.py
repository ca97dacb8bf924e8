"""Coverage of calibrated regions in the horizon study (``task=horizon``).

At every scored anchor of a test trajectory and every horizon ``h``, the estimator's cell
distribution is ranked (:class:`~sabench.conformal.scores.Ranking`), one uniform draw ``u`` is
made (from a stream of the run's seed of its own), and the true cell's score is compared with
four thresholds, each of the anchor's (horizon, track-length bin) (Mondrian,
:mod:`sabench.conformal.mondrian`; the study's anchors follow the ``min_history``-th sighting,
so they fall in the bins 4-7 and 8+):

- ``split``: the calibration's threshold at level ``1 - alpha``;
- ``adaptive``: the adaptive method's current level for (bin, ``h``)
  (:mod:`sabench.conformal.adaptive`), fed, in the order of the test stream, with each error
  once it is revealed ``h`` steps later;
- and both again at ``1 - alpha / H``, for the joint guarantee over horizons ``1..H`` by the
  union bound (Lindemann et al., RA-L 2023): an anchor is jointly covered when every horizon's
  region at that level holds the true cell.

The region size at each of the four thresholds is counted with the same ``u``, and beside it the
map's free cells, so that a report can tell how many regions are the whole map.

Tables (:meth:`CoverageScorer.tables`), from the samples alone:

- per method and horizon (``horizons.csv``'s conformal columns): ``coverage`` (share of samples
  whose region holds the true cell), ``coverage_lo``/``coverage_hi`` (95%, test and calibration
  draws both, :mod:`sabench.conformal.intervals`), ``region_cells`` (mean size, cells) and
  ``region_whole_map`` (share of regions that hold every free cell);
- per method, the joint regions (``coverage_joint.csv``): ``level``, ``per_horizon_level``,
  ``horizons``, ``anchors`` (those scored at every horizon), ``coverage`` and its interval as
  above (an anchor is covered when all its horizons are), ``region_cells`` and
  ``region_whole_map`` over all the regions of those anchors.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from sabench.conformal.adaptive import AdaptiveLevels
from sabench.conformal.intervals import Stream, coverage_intervals
from sabench.conformal.scores import Ranking
from sabench.conformal.settings import METHODS
from sabench.envs.maps import GridMap
from sabench.estimators.base import Rollout
from sabench.types import Cell

if TYPE_CHECKING:
    from sabench.conformal.calibration import Calibration

#: Per-sample columns the scorer adds to the study's samples, in order.
COLUMNS: tuple[str, ...] = (
    "score",
    "covered_split",
    "region_split",
    "covered_adaptive",
    "region_adaptive",
    "covered_joint_split",
    "covered_joint_adaptive",
    "region_joint_split",
    "region_joint_adaptive",
    "free_cells",
    "length_bin",
)
#: Salt of the study's uniform draws.
_DRAWS = 5051


class CoverageScorer:
    """Scores one estimator's rollouts against calibrated regions (module docstring).

    Args:
        calibration: The estimator's calibration.
        alpha: Miscoverage per horizon.
        gamma: Step size of the adaptive method.
        seed: The run's seed (the uniform draws' stream).
        min_history: The study's ``horizon_study.min_history``: the track length at a
            trajectory's first anchor, where :meth:`score` is not told it.
        anchor_every: The study's ``horizon_study.anchor_every``: sightings between anchors.

    Attributes:
        split, joint: ``(G + 1, H)`` thresholds per track-length bin (then pooled) at
            ``1 - alpha`` and ``1 - alpha / H``.
        adaptive, adaptive_joint: The adaptive levels at both.
    """

    def __init__(
        self,
        calibration: Calibration,
        alpha: float,
        gamma: float,
        seed: int,
        min_history: int = 4,
        anchor_every: int = 1,
    ) -> None:
        H = calibration.horizon
        self.calibration = calibration
        self.alpha = alpha
        self.gamma = gamma
        table = calibration.table()
        self.table = table
        self.split = table.thresholds(alpha)
        self.joint = table.thresholds(alpha / H)
        self.adaptive = AdaptiveLevels(table, alpha, gamma)
        self.adaptive_joint = AdaptiveLevels(table, alpha / H, gamma)
        self._rng = np.random.default_rng([seed, _DRAWS])
        self._first, self._every = min_history, anchor_every
        self._anchors = 0  # anchors of the current trajectory so far

    def score(
        self,
        world: GridMap,
        rollout: Rollout,
        t: int,
        h: int,
        lag: int,
        true: Cell,
        length: int | None = None,
    ) -> tuple[float, ...]:
        """The :data:`COLUMNS` of anchor ``t`` at horizon ``h`` (its rollout's ``h + lag``), the
        track at the anchor ``length`` sightings long.

        Where ``length`` is not given it is the study's: the ``k``-th anchor of a trajectory
        (counted by :meth:`reveal`) follows ``min_history + (k - 1) * anchor_every`` sightings,
        as :func:`~sabench.runner.horizon.evaluate` places them (a track the study's gaps
        break, more than ``max_gap`` unseen steps, would be younger: rare at its gap models).
        The adaptive levels first take in every error revealed by step ``t``.
        """
        if length is None:
            length = self._first + max(self._anchors - 1, 0) * self._every
        row = self.table.row_of(length)
        u = float(self._rng.random())
        ranking = Ranking(rollout.cell_dist(h + lag), rollout.origin, world)
        s = ranking.score(true, u)
        q_split = float(self.split[row, h - 1])
        q_adapt = self.adaptive.threshold(h, row)
        q_joint = float(self.joint[row, h - 1])
        q_joint_adapt = self.adaptive_joint.threshold(h, row)
        covered_adapt = s <= q_adapt
        covered_joint_adapt = s <= q_joint_adapt
        self.adaptive.record(t, h, not covered_adapt, row)
        self.adaptive_joint.record(t, h, not covered_joint_adapt, row)
        return (
            s,
            float(s <= q_split),
            float(ranking.size(q_split, u)),
            float(covered_adapt),
            float(ranking.size(q_adapt, u)),
            float(s <= q_joint),
            float(covered_joint_adapt),
            float(ranking.size(q_joint, u)),
            float(ranking.size(q_joint_adapt, u)),
            float(world.free.shape[0]),
            float(row),
        )

    def reveal(self, now: int | None) -> None:
        """Feed the adaptive levels the errors revealed by step ``now`` (all: ``None``, the end
        of a trajectory). The study calls it before each anchor: that counts the anchors."""
        self.adaptive.reveal(now)
        self.adaptive_joint.reveal(now)
        self._anchors = 0 if now is None else self._anchors + 1

    def tables(
        self, samples: pd.DataFrame, seed: int, n_boot: int = 1000
    ) -> tuple[pd.DataFrame, pd.DataFrame]:
        """The per-horizon and the joint tables of the module docstring.

        Args:
            samples: The study's samples (``episode, anchor, horizon`` and :data:`COLUMNS`, in
                the order they were scored).
            seed: The run's seed (the bootstrap's draws).
            n_boot: Bootstrap replicates.

        Returns:
            ``(per_horizon, joint)``: one row per method and horizon (``method, horizon,
            coverage, coverage_lo, coverage_hi, region_cells, region_whole_map``), and one
            row per method (``method, level, per_horizon_level, horizons, anchors, coverage,
            coverage_lo, coverage_hi, region_cells, region_whole_map``).
        """
        H = self.calibration.horizon
        cal = self.calibration
        marginal, joint = coverage_intervals(
            Stream.of(samples, H),
            cal.scores,
            self.alpha,
            self.gamma,
            seed,
            n_boot,
            group=cal.group,
            trajectory=cal.trajectory,
        )
        whole = samples["free_cells"]
        rows = []
        for method in METHODS:
            for h, g in samples.groupby("horizon", sort=True):
                lo, hi = marginal[(method, int(h))]
                rows.append(
                    {
                        "method": method,
                        "horizon": int(h),
                        "coverage": float(g[f"covered_{method}"].mean()),
                        "coverage_lo": lo,
                        "coverage_hi": hi,
                        "region_cells": float(g[f"region_{method}"].mean()),
                        "region_whole_map": float((g[f"region_{method}"] >= whole[g.index]).mean()),
                    }
                )
        keys = ["episode", "anchor"]
        full = samples[samples.groupby(keys)["horizon"].transform("size") == H]
        joint_rows = []
        for method in METHODS:
            covered = full.groupby(keys)[f"covered_joint_{method}"].min()
            region = full[f"region_joint_{method}"]
            lo, hi = joint.get(method, (float("nan"), float("nan")))
            joint_rows.append(
                {
                    "method": method,
                    "level": 1.0 - self.alpha,
                    "per_horizon_level": 1.0 - self.alpha / H,
                    "horizons": H,
                    "anchors": len(covered),
                    "coverage": float(covered.mean()) if len(covered) else float("nan"),
                    "coverage_lo": lo,
                    "coverage_hi": hi,
                    "region_cells": float(region.mean()) if len(region) else float("nan"),
                    "region_whole_map": float((region >= full["free_cells"]).mean())
                    if len(region)
                    else float("nan"),
                }
            )
        return pd.DataFrame(rows), pd.DataFrame(joint_rows)
