"""Conformity scores and prediction regions of a cell distribution (randomized APS).

A predicted cell distribution ranks every free cell of the map:

1. the cells of positive probability, most probable first (ties: nearer the last sighting, then
   the smaller flat index);
2. then every other free cell, nearer the last sighting first (Manhattan distance, then the
   smaller flat index), so that a region can grow to every cell the x-agent could reach. A cell
   of probability below :data:`TINY` of the total counts as zero: the mass ranked above it
   would round to 1 and its score tie with every other such cell, and ties at the threshold
   would make coverage overshoot.

The score of a cell ``y`` with uniform draw ``u`` (Romano et al. 2020, randomized adaptive
prediction sets) is, for a cell of probability ``p_y > 0``, the mass ranked above it plus the
share ``u`` of its own, ``(m_y + u p_y) / total`` in ``[0, 1]``; for a cell of zero probability,
``1 + (z_y + u) / N0`` in ``[1, 2)``, where ``z_y`` is its 0-based rank among the ``N0`` zero cells.
Scores grow along the ranking, so the region ``{y : score(y, u) <= q}`` is a prefix of it and the
true cell is inside exactly when its score is at most ``q``: with ``q`` the conformal quantile of
calibration scores, coverage is ``1 - alpha`` in expectation over ``u`` even where one cell holds
almost all the mass (the randomization splits that cell's share).

In the loop (``controller.belief=region``) regions are drawn with ``u = 0``, the conservative
end: a cell is in when the mass ranked above it is at most ``q``, a superset of every randomized
region at that ``q``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

from sabench.envs.maps import GridMap
from sabench.estimators.propagation import GridDist
from sabench.types import Cell

#: The largest score: every free cell is inside a region at this threshold.
MAX_SCORE = 2.0
#: Probabilities below this share of the total count as zero (module docstring).
TINY = 1e-9


class Ranking:
    """The ranking of a map's free cells under one predicted cell distribution.

    Args:
        dist: The cell distribution (a dict or a :class:`GridDist`); it need not sum to 1.
        origin: The x-agent's last observed cell (orders ties and the zero-probability tail).
        world: The static map.

    Attributes:
        rows, cols: The positive cells in rank order, ``(k,)`` each.
        p: Their probabilities, normalised to sum to 1, ``(k,)``.
        above: Mass ranked above each, ``(k,)``.
        n_zero: ``N0``, the free cells of zero probability.
    """

    __slots__ = ("_flat", "_world", "above", "cols", "n_zero", "origin", "p", "rows")

    def __init__(self, dist: Mapping[Cell, float], origin: Cell, world: GridMap) -> None:
        if isinstance(dist, GridDist):
            i, j = np.nonzero(dist.p > 0.0)
            p = dist.p[i, j]
            rows, cols = i + dist.r0, j + dist.c0
        else:
            items = [(c, v) for c, v in dist.items() if v > 0.0]
            rows = np.array([c[0] for c, _ in items], dtype=np.int64)
            cols = np.array([c[1] for c, _ in items], dtype=np.int64)
            p = np.array([v for _, v in items], dtype=np.float64)
        # Mass below float64's resolution next to 1 cannot be ranked by the mass above it
        # (those scores would all round to 1 and tie): such cells join the zero tail.
        keep = p > TINY * float(p.sum())
        rows, cols, p = rows[keep], cols[keep], p[keep]
        flat = rows * world.size + cols
        near = np.abs(rows - origin[0]) + np.abs(cols - origin[1])
        order = np.lexsort((flat, near, -p))
        total = float(p.sum())
        self.p = p[order] / total if total > 0 else p[order]
        self.rows, self.cols, self._flat = rows[order], cols[order], flat[order]
        self.above = np.concatenate(([0.0], np.cumsum(self.p)[:-1]))
        self.origin = origin
        self._world = world
        self.n_zero = int(world.free.shape[0]) - int(self.p.shape[0])

    def score(self, cell: Cell, u: float) -> float:
        """The score of ``cell`` (a free cell) with the uniform draw ``u`` in ``[0, 1)``."""
        flat = cell[0] * self._world.size + cell[1]
        hit = np.flatnonzero(self._flat == flat)
        if hit.size:
            k = int(hit[0])
            return min(float(self.above[k] + u * self.p[k]), 1.0)
        return 1.0 + (self._zero_rank(cell) + u) / max(self.n_zero, 1)

    def size(self, q: float, u: float) -> int:
        """Cells of the region ``{y : score(y, u) <= q}``."""
        if q < 0.0:
            return 0
        if q < 1.0:
            return int(np.count_nonzero(self.above + u * self.p <= q))
        return int(self.p.shape[0]) + self._zero_count(q, u)

    def sizes(self, qs: npt.NDArray[np.float64], u: float) -> npt.NDArray[np.int64]:
        """:meth:`size` at every threshold of the ascending array ``qs`` at once."""
        below = np.searchsorted(self.above + u * self.p, qs, side="right")
        n0 = self.n_zero
        tail = np.clip(np.floor((qs - 1.0) * n0 - u) + 1, 0, max(n0, 0)).astype(np.int64)
        out = np.where(qs < 1.0, below, self.p.shape[0] + tail)
        return np.where(qs < 0.0, 0, out).astype(np.int64)

    def cells(self, q: float, u: float = 0.0) -> list[Cell]:
        """The cells of the region at threshold ``q`` (``u = 0``: the conservative region)."""
        if q < 0.0:
            return []
        inside = self.above + u * self.p <= min(q, 1.0) if q < 1.0 else slice(None)
        out = list(zip(self.rows[inside].tolist(), self.cols[inside].tolist(), strict=True))
        if q >= 1.0:
            m = self._zero_count(q, u)
            if m:
                out += self._zero_tail()[:m]
        return out

    def _zero_count(self, q: float, u: float) -> int:
        n0 = self.n_zero
        if n0 <= 0:
            return 0
        return max(0, min(n0, math.floor((q - 1.0) * n0 - u) + 1))

    def _zero_keys(self) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
        world = self._world
        free = world.free
        rr, cc = np.divmod(free, world.size)
        near = np.abs(rr - self.origin[0]) + np.abs(cc - self.origin[1])
        keep = ~np.isin(free, self._flat)
        return near[keep], free[keep]

    def _zero_rank(self, cell: Cell) -> int:
        near, flat = self._zero_keys()
        d = abs(cell[0] - self.origin[0]) + abs(cell[1] - self.origin[1])
        f = cell[0] * self._world.size + cell[1]
        return int(np.count_nonzero((near < d) | ((near == d) & (flat < f))))

    def _zero_tail(self) -> list[Cell]:
        near, flat = self._zero_keys()
        order = np.lexsort((flat, near))
        size = self._world.size
        return [divmod(int(f), size) for f in flat[order]]


class SizeTally:
    """Mean region sizes over many rankings, exact at thresholds known only later.

    The size of one ranking's region at threshold ``q`` with draw ``u`` (:meth:`Ranking.sizes`)
    counts its positive cells whose ``above + u p`` is at most ``q`` (``q < 1``), or all of them
    plus ``clip(floor((q - 1) N0 - u) + 1, 0, N0)`` zero cells (``q >= 1``). The positive cells'
    breakpoints of every ranking added are pooled, so the mean over rankings at any threshold is
    one sorted search plus a sum over their zero tails: exactly the mean of :meth:`Ranking.sizes`.
    """

    __slots__ = ("_breaks", "_n0", "_positive", "_u")

    def __init__(self) -> None:
        self._breaks: list[npt.NDArray[np.float64]] = []
        self._positive: list[int] = []
        self._n0: list[int] = []
        self._u: list[float] = []

    def __len__(self) -> int:
        return len(self._u)

    def add(self, ranking: Ranking, u: float) -> None:
        """Count ``ranking``'s region (drawn with ``u``) in the mean."""
        self._breaks.append(ranking.above + u * ranking.p)
        self._positive.append(int(ranking.p.shape[0]))
        self._n0.append(int(ranking.n_zero))
        self._u.append(float(u))

    def mean(self, qs: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Mean region size (cells) at every threshold of ``qs`` (any order), ``(len(qs),)``;
        NaN when no ranking was added."""
        qs = np.asarray(qs, dtype=np.float64)
        n = len(self._u)
        if n == 0:
            return np.full(qs.shape, np.nan)
        pooled = np.sort(np.concatenate(self._breaks)) if self._breaks else np.zeros(0)
        total = np.searchsorted(pooled, qs, side="right").astype(np.float64)
        high = qs >= 1.0
        if high.any():
            n0 = np.asarray(self._n0, dtype=np.float64)[:, None]
            u = np.asarray(self._u, dtype=np.float64)[:, None]
            # The same expression as Ranking.sizes, so each term is that ranking's count.
            tail = np.clip(np.floor((qs[high][None, :] - 1.0) * n0 - u) + 1, 0, np.maximum(n0, 0))
            total[high] = float(sum(self._positive)) + tail.sum(axis=0)
        total[qs < 0.0] = 0.0
        return total / n


def conformal_quantile(scores: npt.ArrayLike, alpha: float) -> float:
    """The split-conformal threshold: the ``ceil((n + 1)(1 - alpha))``-th smallest score.

    NaN scores (horizons a sample did not predict) are left out. Past the largest score the
    threshold is :data:`MAX_SCORE` (every cell); at ``alpha >= 1`` it is ``-1`` (no cell).

    Args:
        scores: Calibration scores.
        alpha: Miscoverage level.
    """
    s = np.asarray(scores, dtype=np.float64)
    s = np.sort(s[~np.isnan(s)])
    n = s.shape[0]
    if alpha >= 1.0:
        return -1.0
    k = math.ceil((n + 1) * (1.0 - alpha))
    if k > n or k < 1:
        return MAX_SCORE if k > n else -1.0
    return float(s[k - 1])


def min_calibration(horizon: int, alpha: float) -> int:
    """Calibration trajectories the joint (union-bound) level ``1 - alpha / H`` needs: a finite
    threshold needs ``ceil((n + 1)(1 - alpha / H)) <= n``, i.e. ``n >= H / alpha - 1``."""
    return max(1, math.ceil(horizon / alpha - 1 - 1e-9))
