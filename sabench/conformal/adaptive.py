"""Adaptive conformal prediction over horizons (Gibbs & Candès 2021; Dixit et al., L4DC 2023).

Each horizon ``h`` keeps its own miscoverage level ``alpha_t(h)``, started at the target
``alpha`` and updated from the errors of its regions as they are revealed, ``h`` steps after the
prediction was made: ``alpha(h) <- alpha(h) + gamma * (alpha - err)``, with ``err = 1`` when the
true cell fell outside the region. The region of horizon ``h`` uses the split-conformal threshold
of the calibration scores at the current level (every cell once ``alpha(h) <= 0``, none once it
reaches 1). Whatever the scores do, the long-run error frequency of each horizon is within
``(max(alpha, 1 - alpha) + gamma) / (gamma T)`` of ``alpha`` after ``T`` revealed errors (the
ACI bound), which is what keeps coverage under distribution shift.

With track-length bins (:mod:`sabench.conformal.mondrian`) every (bin, horizon) keeps its own
level over its own scores, so the ACI bound holds per bin: a bin's errors never move another
bin's level. A bin that falls back to the pooled scores at the target ``alpha`` reads them at
its own level throughout. Levels are ``(G + 1, H)``: the bins, then the pooled row (beliefs of
unknown track length); a calibration without bins has one row (and its pooled one).
"""

from __future__ import annotations

from collections import deque

import numpy as np
import numpy.typing as npt

from sabench.conformal.mondrian import GroupedScores
from sabench.conformal.scores import conformal_quantile


class AdaptiveLevels:
    """The per-(bin, horizon) levels of adaptive conformal prediction, errors pending reveal.

    Args:
        scores: Calibration scores ``(n, H)`` (NaN where a sample did not predict), or a
            :class:`~sabench.conformal.mondrian.GroupedScores` (per track-length bin).
        alpha: The target miscoverage.
        gamma: The step size.

    Attributes:
        alphas: ``(G + 1, H)`` current levels.
        revealed, errors: ``(G + 1, H)`` revealed errors and misses so far.
    """

    def __init__(
        self, scores: npt.NDArray[np.float64] | GroupedScores, alpha: float, gamma: float
    ) -> None:
        table = scores if isinstance(scores, GroupedScores) else GroupedScores(scores)
        self.table = table
        self.target = alpha
        self.gamma = gamma
        self.horizon = table.horizon
        rows = table.bins + 1
        self._own = table.own(alpha)
        self.alphas = np.full((rows, self.horizon), alpha, dtype=np.float64)
        self._pending: deque[tuple[int, int, bool, int]] = deque()
        self.revealed = np.zeros((rows, self.horizon), dtype=np.int64)
        self.errors = np.zeros((rows, self.horizon), dtype=np.int64)

    def threshold(self, h: int, row: int = 0) -> float:
        """The threshold of horizon ``h`` (``1..H``) in bin ``row`` at its current level."""
        source = self.table.source(row, h, bool(self._own[row, h - 1]))
        return conformal_quantile(self.table.column(source, h), float(self.alphas[row, h - 1]))

    def behind(self, h: int, row: int = 0) -> int:
        """Calibration scores behind the threshold of ``row`` at ``h``."""
        return self.table.behind(row, h, bool(self._own[row, h - 1]))

    def record(self, t: int, h: int, miss: bool, row: int = 0) -> None:
        """A region of horizon ``h`` made at step ``t`` missed (or not); revealed at ``t + h``."""
        self._pending.append((t + h, h, miss, row))

    def update(self, h: int, miss: bool, row: int = 0) -> None:
        """Apply one revealed error of horizon ``h`` (bin ``row``) now."""
        self.alphas[row, h - 1] += self.gamma * (self.target - float(miss))
        self.revealed[row, h - 1] += 1
        self.errors[row, h - 1] += int(miss)

    def reveal(self, now: int | None = None) -> None:
        """Apply the errors revealed by step ``now`` (all of them if ``None``), oldest first."""
        pending = self._pending
        keep: deque[tuple[int, int, bool, int]] = deque()
        while pending:
            at, h, miss, row = pending.popleft()
            if now is not None and at > now:
                keep.append((at, h, miss, row))
                continue
            self.update(h, miss, row)
        self._pending = keep
