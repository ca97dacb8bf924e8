"""Coverage of calibrated regions in the horizon study (``task=horizon``).

At every scored anchor of a test trajectory and every horizon ``h``, the estimator's cell
distribution is ranked (:class:`~sabench.conformal.scores.Ranking`), one uniform draw ``u`` is
made (from a stream of the run's seed of its own), and the true cell's score is compared with
four thresholds:

- ``split``: the calibration's threshold at level ``1 - alpha``;
- ``adaptive``: the adaptive method's current level for ``h`` (:mod:`sabench.conformal.adaptive`),
  fed, in the order of the test stream, with each error once it is revealed ``h`` steps later;
- and both again at ``1 - alpha / H``, for the joint guarantee over horizons ``1..H`` by the
  union bound (Lindemann et al., RA-L 2023): an anchor is jointly covered when every horizon's
  region at that level holds the true cell.

The region size at each threshold is counted with the same ``u``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from sabench.conformal.adaptive import AdaptiveLevels
from sabench.conformal.scores import Ranking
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
    """

    def __init__(self, calibration: Calibration, alpha: float, gamma: float, seed: int) -> None:
        H = calibration.horizon
        self.calibration = calibration
        self.alpha = alpha
        self.split = calibration.thresholds(alpha)
        self.joint = calibration.thresholds(alpha / H)
        self.adaptive = AdaptiveLevels(calibration.scores, alpha, gamma)
        self.adaptive_joint = AdaptiveLevels(calibration.scores, alpha / H, gamma)
        self._rng = np.random.default_rng([seed, _DRAWS])

    def score(
        self, world: GridMap, rollout: Rollout, t: int, h: int, lag: int, true: Cell
    ) -> tuple[float, ...]:
        """The :data:`COLUMNS` of anchor ``t`` at horizon ``h`` (its rollout's ``h + lag``).

        The adaptive levels first take in every error revealed by step ``t``.
        """
        u = float(self._rng.random())
        ranking = Ranking(rollout.cell_dist(h + lag), rollout.origin, world)
        s = ranking.score(true, u)
        q_split = float(self.split[h - 1])
        q_adapt = self.adaptive.threshold(h)
        q_joint = float(self.joint[h - 1])
        q_joint_adapt = self.adaptive_joint.threshold(h)
        covered_adapt = s <= q_adapt
        covered_joint_adapt = s <= q_joint_adapt
        self.adaptive.record(t, h, not covered_adapt)
        self.adaptive_joint.record(t, h, not covered_joint_adapt)
        return (
            s,
            float(s <= q_split),
            float(ranking.size(q_split, u)),
            float(covered_adapt),
            float(ranking.size(q_adapt, u)),
            float(s <= q_joint),
            float(covered_joint_adapt),
        )

    def reveal(self, now: int | None) -> None:
        """Feed the adaptive levels the errors revealed by step ``now`` (all: ``None``)."""
        self.adaptive.reveal(now)
        self.adaptive_joint.reveal(now)
