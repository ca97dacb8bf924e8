"""Calibrated regions in the loop: what ``controller.belief=region`` hands the controller.

The decision flow asks :class:`RegionBeliefs` for the region of a predicted cell distribution at
its horizon; the region comes back as a distribution that gives each of its cells probability 1,
so a controller that weighs distributions (the game's ``phi_col``, the DQN's marked window)
treats every cell of the region as possibly occupied. Regions are the conservative ones
(``u = 0``, :mod:`sabench.conformal.scores`) at level ``1 - conformal.alpha`` per horizon:

- ``split``: the calibration's thresholds, fixed;
- ``adaptive``: each horizon's level is updated when the x-agent is seen again at the step a
  region predicted (Dixit et al. 2023), so a region's error is revealed ``h`` steps after it was
  made; regions whose step passes unseen reveal nothing.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

from sabench.conformal.adaptive import AdaptiveLevels
from sabench.conformal.scores import Ranking
from sabench.envs.maps import GridMap
from sabench.types import Cell

if TYPE_CHECKING:
    from sabench.conformal.calibration import Calibration


class RegionBeliefs:
    """Turns predicted cell distributions into calibrated regions (module docstring).

    Args:
        calibration: The estimator's calibration.
        alpha: Miscoverage per horizon.
        method: ``split`` or ``adaptive``.
        gamma: Step size of the adaptive method.
    """

    def __init__(
        self, calibration: Calibration, alpha: float, method: str = "split", gamma: float = 0.005
    ) -> None:
        self.calibration = calibration
        self.alpha = alpha
        self.method = method
        self.gamma = gamma
        self._split = calibration.thresholds(alpha)
        self._levels: AdaptiveLevels | None = None
        self._pending: dict[int, list[tuple[int, int, frozenset[Cell]]]] = {}
        self._world: GridMap | None = None
        self.horizon = calibration.horizon

    def reset(self, world: GridMap) -> None:
        """A new episode on ``world``; adaptive levels carry over from episode to episode."""
        self._world = world
        self._pending = {}
        if self.method == "adaptive" and self._levels is None:
            self._levels = AdaptiveLevels(self.calibration.scores, self.alpha, self.gamma)

    def threshold(self, h: int) -> float:
        """The threshold in use at horizon ``h``."""
        if self._levels is not None:
            return self._levels.threshold(h)
        return float(self._split[h - 1])

    def region(
        self, index: int, dist: Mapping[Cell, float], h: int, origin: Cell, target_t: int
    ) -> dict[Cell, float]:
        """The region of ``dist`` (horizon ``h`` of a rollout from ``origin``) as 1-valued cells.

        ``target_t`` is the step the region is about; under ``adaptive`` its error is revealed
        if x-agent ``index`` is seen then.
        """
        if not dist or not 1 <= h <= self.horizon or self._world is None:
            return dict(dist)
        cells = Ranking(dist, origin, self._world).cells(self.threshold(h), 0.0)
        region = dict.fromkeys(cells, 1.0)
        if self._levels is not None:
            self._pending.setdefault(index, []).append((target_t, h, frozenset(region)))
        return region

    def seen(self, index: int, t: int, cell: Cell) -> None:
        """x-agent ``index`` is observed at ``cell`` at step ``t``: reveal the regions about it."""
        pending = self._pending.get(index)
        if not pending or self._levels is None:
            return
        keep = []
        for target, h, region in pending:
            if target == t:
                self._levels.update(h, cell not in region)
            elif target > t:
                keep.append((target, h, region))
        self._pending[index] = keep

    def levels(self) -> np.ndarray | None:
        """The adaptive levels per horizon (None under ``split``)."""
        return None if self._levels is None else self._levels.alphas.copy()
