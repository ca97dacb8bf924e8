"""Cell distributions held as a window of the grid, and their propagation in that window.

An x-agent last seen at cell ``o`` is, ``h`` steps later, within Manhattan distance ``h`` of
``o``. A rollout of horizon ``H`` therefore never needs more than the ``2H + 1`` rows around ``o``
(clipped to the grid): :class:`WindowPropagator` moves a dense array over that band of rows, one
step at a time, and each horizon's distribution is a :class:`GridDist`, a read-only mapping
``cell -> probability`` over the band's array (no dict of tuples is built).

One step follows :func:`sabench.estimators.base.propagate`, the dict version kept as the
reference: at each cell, the probability of an illegal action is spread over the legal ones in
proportion to theirs; if the action distribution gives the legal ones no mass at all, they share
equally; a cell with no legal move keeps its mass. A cell's legal moves are one of 16 patterns, so
each step makes the 16 rows of move fractions, gathers them for the band's cells and adds the
moved mass into the next cells with one ``np.bincount``.

The band's edges are exact, not approximate: mass reaches a row ``H`` rows from ``o`` only at
horizon ``H``, the last, which is never propagated from.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping

import numpy as np
import numpy.typing as npt

from sabench.envs.maps import GridMap
from sabench.types import Cell

#: Which of the four moves each of the 16 legal-move patterns allows (bit a = move a), ``(16, 4)``.
PATTERN_LEGAL = ((np.arange(16)[:, None] >> np.arange(4)) & 1).astype(bool)
PATTERN_LEGAL.setflags(write=False)
#: The same as weights of the moves, ``(16, 4)`` float64; pattern 0, a cell with no legal move,
#: has "up" only: its neighbour for every move is itself, so that move keeps the mass in place.
PATTERN_MOVES = PATTERN_LEGAL.astype(np.float64)
PATTERN_MOVES[0, 0] = 1.0
PATTERN_MOVES.setflags(write=False)
#: Equal shares of each pattern's legal moves (when the action distribution gives them none).
_UNIFORM = PATTERN_MOVES / PATTERN_MOVES.sum(axis=1, keepdims=True)
_UNIFORM.setflags(write=False)


class GridDist(Mapping[Cell, float]):
    """A cell distribution as a dense window ``p`` whose top-left cell is ``(r0, c0)``.

    Keys are the cells of positive probability, as in the dict of the reference propagation
    (which may also hold cells of probability exactly 0: they mean the same). ``get`` is an array
    index; iterating walks the positive cells in ``(row, col)`` order.
    """

    __slots__ = ("c0", "p", "r0")

    def __init__(self, r0: int, c0: int, p: npt.NDArray[np.float64]) -> None:
        self.r0 = r0
        self.c0 = c0
        self.p = p

    def get(self, cell: Cell, default: float | None = None) -> float | None:  # type: ignore[override]
        """Probability of ``cell`` (``default`` outside the support)."""
        i, j = cell[0] - self.r0, cell[1] - self.c0
        p = self.p
        if 0 <= i < p.shape[0] and 0 <= j < p.shape[1]:
            v = float(p[i, j])
            if v > 0.0:
                return v
        return default

    def __getitem__(self, cell: Cell) -> float:
        v = self.get(cell)
        if v is None:
            raise KeyError(cell)
        return v

    def __contains__(self, cell: object) -> bool:
        try:
            return self.get(cell) is not None  # type: ignore[arg-type]
        except (TypeError, IndexError):
            return False

    def __iter__(self) -> Iterator[Cell]:
        rows, cols = np.nonzero(self.p > 0.0)
        r0, c0 = self.r0, self.c0
        return iter([(r0 + r, c0 + c) for r, c in zip(rows.tolist(), cols.tolist(), strict=True)])

    def __len__(self) -> int:
        return int(np.count_nonzero(self.p > 0.0))

    def __bool__(self) -> bool:
        # A distribution holds mass somewhere; the truth test must not count the cells.
        return True

    def mode(self) -> Cell:
        """The most likely cell; ties within 1e-12: the smallest ``(row, col)``."""
        flat = self.p.ravel()
        k = int(np.argmax(flat >= flat.max() - 1e-12))
        i, j = divmod(k, self.p.shape[1])
        return self.r0 + i, self.c0 + j

    @property
    def nbytes(self) -> int:
        """Bytes of the array holding the window (the whole array when ``p`` is a view of it)."""
        owner = self.p
        while isinstance(owner.base, np.ndarray):
            owner = owner.base
        return int(owner.nbytes)

    def __repr__(self) -> str:
        return f"GridDist({dict(self.items())!r})"


def dist_mode(dist: Mapping[Cell, float]) -> Cell:
    """The most likely cell of a non-empty distribution (ties within 1e-12: the smallest)."""
    if isinstance(dist, GridDist):
        return dist.mode()
    best = max(dist.values())
    return min(c for c, p in dist.items() if p >= best - 1e-12)


class WindowPropagator:
    """Propagates cell distributions of one map in bands of rows around an origin (module doc).

    Built once per map (per episode) from the legal moves: every cell's legal-move pattern and
    its neighbour per move (itself for an illegal move, which carries no mass), flat ``(L*L, 4)``.
    A window is a band of whole rows, ``H`` rows above and below the origin (clipped to the
    grid), so it is one contiguous slice of those flat arrays; one step is a gather of the moves'
    fractions and one ``np.bincount`` that adds them into the next cells.
    """

    def __init__(self, pattern: npt.NDArray[np.intp], size: int) -> None:
        """Args:
        pattern: Every flat cell's legal moves, ``(L * L,)``: bit ``a`` set if move ``a`` is.
        size: ``L``.
        """
        self.size = size
        self.pattern = pattern
        # A legal move's flat step per pattern (0 for an illegal one: the cell itself).
        steps = PATTERN_LEGAL * np.array([-size, -1, size, 1])
        self.neighbour = np.arange(size * size)[:, None] + np.take(steps, pattern, axis=0)

    @classmethod
    def of(cls, world: GridMap) -> WindowPropagator:
        """The propagator of ``world``'s map."""
        from sabench.estimators.data import legal_mask

        legal = legal_mask(world).reshape(-1, 4)
        return cls((legal << np.arange(4)).sum(axis=1), world.size)

    @property
    def nbytes(self) -> int:
        """Bytes of the per-map arrays."""
        return int(self.pattern.nbytes + self.neighbour.nbytes)

    def start(self, origin: Cell, horizon: int) -> GridDist:
        """The point mass at ``origin`` in its window: the rows within ``horizon`` of it."""
        size = self.size
        r0 = max(origin[0] - horizon, 0)
        r1 = min(origin[0] + horizon + 1, size)
        p = np.zeros((r1 - r0, size))
        p[origin[0] - r0, origin[1]] = 1.0
        return GridDist(r0, 0, p)

    def first(self, origin: Cell, horizon: int, action_probs: npt.NDArray[np.float64]) -> GridDist:
        """Horizon 1 from the point mass at ``origin``, in its window of ``horizon`` steps.

        The same rule as :meth:`step` applied to one cell, move by move (at most four), which
        costs a fraction of a step over the window: an observed step of the decision flow asks
        for horizon 1 only.
        """
        size = self.size
        r, c = origin
        k = r * size + c
        r0 = max(r - horizon, 0)
        lo = r0 * size
        rows = min(r + horizon + 1, size) - r0
        p = np.zeros(rows * size)
        pattern = self.pattern.item(k)
        legal = [a for a in range(4) if pattern >> a & 1]
        probs = action_probs.tolist()
        total = sum(probs[a] for a in legal)
        if not legal:
            p[k - lo] = 1.0  # no legal move: the mass stays
        for a in legal:
            p[self.neighbour.item(k, a) - lo] = probs[a] / total if total > 0.0 else 1 / len(legal)
        return GridDist(r0, 0, p.reshape(rows, size))

    def step(self, dist: GridDist, action_probs: npt.NDArray[np.float64]) -> GridDist:
        """``dist`` one step later under ``action_probs`` ``(4,)``, in the same window.

        Mass that would leave the window's rows is dropped: there is none while the horizon is
        below the window's (see the module docstring).
        """
        r0 = dist.r0
        rows = dist.p.shape[0]
        size = self.size
        lo, hi = r0 * size, (r0 + rows) * size
        # The moves land in the window's rows and one row beyond on each side.
        out_lo = max(lo - size, 0)
        out_hi = min(hi + size, size * size)
        weights = PATTERN_MOVES * action_probs
        total = weights.sum(axis=1, keepdims=True)
        if action_probs.min() > 0.0:
            fractions = weights / total  # every pattern has a legal move of positive share
        else:
            fractions = _UNIFORM.copy()
            np.divide(weights, total, out=fractions, where=total > 0.0)
        share = np.take(fractions, self.pattern[lo:hi], axis=0)
        share *= dist.p.reshape(-1, 1)
        out = np.bincount(
            (self.neighbour[lo:hi] - out_lo).ravel(), share.ravel(), minlength=out_hi - out_lo
        )
        return GridDist(r0, 0, out[lo - out_lo : hi - out_lo].reshape(rows, size))


class SquareWindow:
    """The square of radius ``H`` around a flat ``origin``, clipped to the grid: where a joint
    (cell, goal) propagation of ``H`` steps lives (no mass leaves it), with a sink index ``K``
    for moves out of it.

    Attributes:
        rlo, clo: The top-left cell.
        rows, width: Its shape.
        flat: The window's flat cells in row-major order, ``(K,)``.
        K: Its number of cells (and the sink's index).
    """

    __slots__ = ("K", "chi", "clo", "flat", "rhi", "rlo", "rows", "size", "width")

    def __init__(self, origin: int, H: int, size: int) -> None:
        r0, c0 = divmod(origin, size)
        self.rlo, self.rhi = max(r0 - H, 0), min(r0 + H, size - 1)
        self.clo, self.chi = max(c0 - H, 0), min(c0 + H, size - 1)
        self.rows, self.width = self.rhi - self.rlo + 1, self.chi - self.clo + 1
        self.size = size
        wr, wc = np.divmod(np.arange(self.rows * self.width), self.width)
        self.flat = (wr + self.rlo) * size + (wc + self.clo)
        self.K = int(self.flat.shape[0])

    def local(self, cells: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
        """The window index of each flat cell, ``K`` for cells outside it (or negative)."""
        rr, cc = np.divmod(cells, self.size)
        inside = (
            (cells >= 0) & (rr >= self.rlo) & (rr <= self.rhi) & (cc >= self.clo) & (cc <= self.chi)
        )
        return np.where(inside, (rr - self.rlo) * self.width + (cc - self.clo), self.K)
