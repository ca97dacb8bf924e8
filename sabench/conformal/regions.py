"""Calibrated regions in the loop: what ``controller.belief=region`` hands the controller.

The decision flow asks :class:`RegionBeliefs` for the region of a predicted cell distribution
``h`` steps after the x-agent's last sighting, on a track of ``length`` sightings; the region
comes back as a distribution that gives each of its cells probability 1, so a controller that
weighs distributions (the game's ``phi_col``, the DQN's marked window) treats every cell of the
region as possibly occupied. Regions are the conservative ones (``u = 0``,
:mod:`sabench.conformal.scores`) at level ``1 - conformal.alpha``, their thresholds calibrated on
the calibration's ``u = 0`` scores (so that they cover at the level, not above it) of the same
(horizon, track-length bin) (:mod:`sabench.conformal.mondrian`):

- ``split``: the calibration's thresholds, fixed;
- ``adaptive``: each (bin, horizon) level is updated when the x-agent is seen again at the step
  a region predicted (Dixit et al. 2023), so a region's error is revealed ``h`` steps after it
  was made; regions whose step passes unseen reveal nothing. Per bin, so that the long-run
  coverage of each bin is held (a bin with few beliefs moves its level slowly).

Every region handed over is logged (:attr:`RegionBeliefs.issued`, those of the last decision):
the runner checks them against the true cells after the move (``coverage_inloop.csv``,
:mod:`sabench.conformal.inloop`); the o-agent never reads the log back.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from sabench.conformal.adaptive import AdaptiveLevels
from sabench.conformal.scores import Ranking
from sabench.envs.maps import GridMap
from sabench.types import Cell

if TYPE_CHECKING:
    from sabench.conformal.calibration import Calibration


class Issued(NamedTuple):
    """One region handed to the controller.

    Attributes:
        index: The x-agent.
        target_t: The step the region is about.
        age: Steps since the sighting the belief rests on (0: in sight).
        h: Steps from that sighting to ``target_t`` (the calibration's horizon).
        row: The track-length bin whose threshold it used (the pooled row: unknown length).
        behind: Calibration scores behind that threshold (its bin's, or the pooled ones where
            the bin falls back).
        cells: The region's cells.
    """

    index: int
    target_t: int
    age: int
    h: int
    row: int
    behind: int
    cells: frozenset[Cell]


class RegionBeliefs:
    """Turns predicted cell distributions into calibrated regions (module docstring).

    Args:
        calibration: The estimator's calibration.
        alpha: Miscoverage per horizon.
        method: ``split`` or ``adaptive``.
        gamma: Step size of the adaptive method.

    Attributes:
        issued: The regions handed over at the decision of step :attr:`issued_t`.
    """

    def __init__(
        self, calibration: Calibration, alpha: float, method: str = "split", gamma: float = 0.005
    ) -> None:
        self.calibration = calibration
        self.alpha = alpha
        self.method = method
        self.gamma = gamma
        self._table = calibration.table(loop=True)
        self._own = self._table.own(alpha)
        self._split = self._table.thresholds(alpha)
        self._levels: AdaptiveLevels | None = None
        self._pending: dict[int, list[tuple[int, int, int, frozenset[Cell]]]] = {}
        self._world: GridMap | None = None
        self.horizon = calibration.horizon
        self.issued: list[Issued] = []
        self.issued_t = -1

    def reset(self, world: GridMap) -> None:
        """A new episode on ``world``; adaptive levels carry over from episode to episode."""
        self._world = world
        self._pending = {}
        self.issued = []
        self.issued_t = -1
        if self.method == "adaptive" and self._levels is None:
            self._levels = AdaptiveLevels(self._table, self.alpha, self.gamma)

    def row_of(self, length: int | None) -> int:
        """The threshold row of a track of ``length`` sightings (None: the pooled row)."""
        return self._table.row_of(length)

    def threshold(self, h: int, length: int | None = None) -> float:
        """The threshold in use at horizon ``h`` for a track of ``length`` sightings."""
        row = self._table.row_of(length)
        if self._levels is not None:
            return self._levels.threshold(h, row)
        return float(self._split[row, h - 1])

    def region(
        self,
        index: int,
        dist: Mapping[Cell, float],
        h: int,
        origin: Cell,
        target_t: int,
        length: int | None = None,
        now: int | None = None,
    ) -> dict[Cell, float]:
        """The region of ``dist`` (``h`` steps after the last sighting of a track of ``length``
        sightings, predicted from ``origin``) as 1-valued cells.

        ``target_t`` is the step the region is about; under ``adaptive`` its error is revealed
        if x-agent ``index`` is seen then. ``now`` is the step deciding (the region is logged in
        :attr:`issued`; None: not logged).
        """
        if not dist or not 1 <= h <= self.horizon or self._world is None:
            return dict(dist)
        row = self._table.row_of(length)
        cells = Ranking(dist, origin, self._world).cells(self.threshold(h, length), 0.0)
        region = dict.fromkeys(cells, 1.0)
        shape = frozenset(region)
        if self._levels is not None:
            self._pending.setdefault(index, []).append((target_t, h, row, shape))
        if now is not None:
            if now != self.issued_t:
                self.issued, self.issued_t = [], now
            behind = self._table.behind(row, h, bool(self._own[row, h - 1]))
            age = h - (target_t - now)
            self.issued.append(Issued(index, target_t, age, h, row, behind, shape))
        return region

    def issued_by(self, t: int) -> list[Issued]:
        """The regions handed over at the decision of step ``t`` (none if it handed none)."""
        return self.issued if self.issued_t == t else []

    def seen(self, index: int, t: int, cell: Cell) -> None:
        """x-agent ``index`` is observed at ``cell`` at step ``t``: reveal the regions about it."""
        pending = self._pending.get(index)
        if not pending or self._levels is None:
            return
        keep = []
        for target, h, row, region in pending:
            if target == t:
                self._levels.update(h, cell not in region, row)
            elif target > t:
                keep.append((target, h, row, region))
        self._pending[index] = keep

    def levels(self) -> np.ndarray | None:
        """The adaptive levels (None under ``split``): ``(G + 1, H)`` per track-length bin and
        pooled row, ``(H,)`` for a calibration without bins."""
        if self._levels is None:
            return None
        alphas = self._levels.alphas
        return alphas[0].copy() if not self._table.grouped else alphas.copy()
