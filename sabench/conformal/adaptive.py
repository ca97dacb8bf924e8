"""Adaptive conformal prediction over horizons (Gibbs & Candès 2021; Dixit et al., L4DC 2023).

Each horizon ``h`` keeps its own miscoverage level ``alpha_t(h)``, started at the target
``alpha`` and updated from the errors of its regions as they are revealed, ``h`` steps after the
prediction was made: ``alpha(h) <- alpha(h) + gamma * (alpha - err)``, with ``err = 1`` when the
true cell fell outside the region. The region of horizon ``h`` uses the split-conformal threshold
of the calibration scores at the current level (every cell once ``alpha(h) <= 0``, none once it
reaches 1). Whatever the scores do, the long-run error frequency of each horizon is within
``(max(alpha, 1 - alpha) + gamma) / (gamma T)`` of ``alpha`` after ``T`` revealed errors (the
ACI bound), which is what keeps coverage under distribution shift.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import numpy.typing as npt

from sabench.conformal.scores import conformal_quantile


class AdaptiveLevels:
    """The per-horizon levels of adaptive conformal prediction, with errors pending reveal.

    Args:
        scores: Calibration scores ``(n, H)`` (NaN where a sample did not predict).
        alpha: The target miscoverage.
        gamma: The step size.
    """

    def __init__(self, scores: npt.NDArray[np.float64], alpha: float, gamma: float) -> None:
        self.target = alpha
        self.gamma = gamma
        self.horizon = int(scores.shape[1])
        # Each horizon's scores, sorted once: a threshold at any level is one index.
        self._sorted = [np.sort(col[~np.isnan(col)]) for col in scores.T]
        self.alphas = np.full(self.horizon, alpha, dtype=np.float64)
        self._pending: deque[tuple[int, int, bool]] = deque()
        self.revealed = np.zeros(self.horizon, dtype=np.int64)
        self.errors = np.zeros(self.horizon, dtype=np.int64)

    def threshold(self, h: int) -> float:
        """The threshold of horizon ``h`` (``1..H``) at its current level."""
        return conformal_quantile(self._sorted[h - 1], float(self.alphas[h - 1]))

    def record(self, t: int, h: int, miss: bool) -> None:
        """A region of horizon ``h`` made at step ``t`` missed (or not); revealed at ``t + h``."""
        self._pending.append((t + h, h, miss))

    def update(self, h: int, miss: bool) -> None:
        """Apply one revealed error of horizon ``h`` now."""
        self.alphas[h - 1] += self.gamma * (self.target - float(miss))
        self.revealed[h - 1] += 1
        self.errors[h - 1] += int(miss)

    def reveal(self, now: int | None = None) -> None:
        """Apply the errors revealed by step ``now`` (all of them if ``None``), oldest first."""
        pending = self._pending
        keep: deque[tuple[int, int, bool]] = deque()
        while pending:
            at, h, miss = pending.popleft()
            if now is not None and at > now:
                keep.append((at, h, miss))
                continue
            self.update(h, miss)
        self._pending = keep
