"""Mondrian (group-conditional) split conformal over track-length bins.

What: calibration scores split by the length of the track at the anchor (the sightings in the
current track, :attr:`Track.length <sabench.estimators.base.Track.length>`), so that a region
is calibrated on anchors of the same (horizon, length bin) as the belief it is used for
(Vovk 2012, "Conditional validity of inductive conformal predictors": a split-conformal
threshold computed within a group covers at ``1 - alpha`` within that group).

Bins (:data:`LENGTH_BINS`): 1, 2, 3, 4-7 and 8+ sightings. A first sighting knows no move (the
GRU's input says "unknown", the goal posterior is its prior): its predictions are the broadest.
The second sighting gives the first move and the third a first change of direction; after that
each sighting sharpens the belief less, and the loop's beliefs thin out (at size 15, r = 3,
fixed sensing, 54% of the beliefs rest on tracks of 1-3 sightings, 33% on 4-7, 13% on 8+). So
the young tracks get a bin each and the older ones two wide bins, each holding thousands of
calibration scores.

Shape: a table of ``G`` bins plus a last, pooled row (every bin's scores together) per horizon
``1..H``; row ``G`` is what a belief of unknown length uses. A calibration without bins
(``group`` None) has one bin, equal to its pooled row.

Fallback: a bin whose scores are too few for its quantile (``ceil((n + 1)(1 - alpha)) > n``,
where the bin alone could only give every cell: fewer than ``(1 - alpha) / alpha`` scores, 9 at
``alpha = 0.1``, 99 at the joint ``alpha / H = 0.01``) takes the pooled threshold of its
horizon instead. Which bins fall back is decided once per level (:meth:`GroupedScores.own`) and
kept by the adaptive method as its levels move.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from sabench.conformal.scores import conformal_quantile

#: Track-length bins, ``(first, last)`` sightings inclusive (None: no upper end).
LENGTH_BINS: tuple[tuple[int, int | None], ...] = ((1, 1), (2, 2), (3, 3), (4, 7), (8, None))
#: Their labels, in order.
BIN_LABELS: tuple[str, ...] = ("1", "2", "3", "4-7", "8+")


def length_bin(length: int) -> int:
    """The bin (index into :data:`LENGTH_BINS`) of a track of ``length`` sightings (>= 1)."""
    for i, (_, last) in enumerate(LENGTH_BINS):
        if last is None or length <= last:
            return i
    raise AssertionError("unreachable: the last bin has no upper end")


def own_bin(n: int, alpha: float) -> bool:
    """Whether ``n`` scores give a finite split-conformal threshold at ``alpha`` (or none is
    needed: ``alpha >= 1``)."""
    if alpha >= 1.0:
        return True
    return math.ceil((n + 1) * (1.0 - alpha)) <= n


class GroupedScores:
    """Calibration scores per (length bin, horizon), sorted once, with the pooled row.

    Args:
        scores: ``(N, H)`` scores, one row per calibration anchor (NaN: horizon not predicted).
        group: ``(N,)`` bin of each anchor (None: no bins, one group).
        n_bins: ``G``, the bins (default: :data:`LENGTH_BINS`; 1 without ``group``).

    Attributes:
        bins: ``G``; rows are ``0..G-1`` then ``G`` (pooled).
        horizon: ``H``.
        counts: ``(G + 1, H)`` scores per row and horizon.
    """

    def __init__(
        self,
        scores: npt.NDArray[np.float64],
        group: npt.NDArray[np.int64] | None = None,
        n_bins: int | None = None,
    ) -> None:
        self.horizon = int(scores.shape[1])
        self.grouped = group is not None
        self.bins = 1 if group is None else (len(LENGTH_BINS) if n_bins is None else n_bins)
        pooled = [np.sort(col[~np.isnan(col)]) for col in scores.T]
        if group is None:
            rows = [pooled]
        else:
            rows = []
            for b in range(self.bins):
                part = scores[group == b]
                rows.append([np.sort(col[~np.isnan(col)]) for col in part.T])
        self._sorted: list[list[npt.NDArray[np.float64]]] = [*rows, pooled]
        self.counts = np.array([[c.shape[0] for c in row] for row in self._sorted], dtype=np.int64)

    @property
    def pooled(self) -> int:
        """The pooled row's index, ``G``."""
        return self.bins

    def row_of(self, length: int | None) -> int:
        """The row of a belief whose track has ``length`` sightings (None: unknown, pooled)."""
        if not self.grouped:
            return 0
        return self.pooled if length is None else length_bin(length)

    def column(self, row: int, h: int) -> npt.NDArray[np.float64]:
        """The sorted scores of ``row`` at horizon ``h`` (``1..H``)."""
        return self._sorted[row][h - 1]

    def own(self, alpha: float) -> npt.NDArray[np.bool_]:
        """``(G + 1, H)``: True where a row's own scores serve level ``alpha``, False where it
        falls back to the pooled row (the pooled row itself is always its own)."""
        out = np.array([[own_bin(int(n), alpha) for n in row] for row in self.counts])
        out[self.pooled] = True
        return out

    def source(self, row: int, h: int, own: bool) -> int:
        """The row whose scores set the threshold: ``row`` itself or the pooled row."""
        return row if own else self.pooled

    def threshold(self, row: int, h: int, alpha: float, own: bool | None = None) -> float:
        """The split-conformal threshold of ``row`` at horizon ``h`` and level ``alpha``:
        its own scores', or the pooled ones' where it falls back (``own`` decided at
        ``alpha`` unless given)."""
        if own is None:
            own = row == self.pooled or own_bin(int(self.counts[row, h - 1]), alpha)
        return conformal_quantile(self.column(self.source(row, h, own), h), alpha)

    def thresholds(self, alpha: float) -> npt.NDArray[np.float64]:
        """``(G + 1, H)``: every row's threshold at level ``alpha``."""
        own = self.own(alpha)
        out = np.empty(own.shape)
        for r in range(self.bins + 1):
            for h in range(1, self.horizon + 1):
                out[r, h - 1] = self.threshold(r, h, alpha, bool(own[r, h - 1]))
        return out

    def behind(self, row: int, h: int, own: bool) -> int:
        """The number of calibration scores behind the threshold of ``row`` at ``h``."""
        return int(self.counts[self.source(row, h, own), h - 1])
