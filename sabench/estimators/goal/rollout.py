"""The goal estimator's rollout: the joint (cell, goal) distribution, horizon by horizon."""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from sabench.estimators.base import CellDist
from sabench.estimators.goal.state import _Belief
from sabench.estimators.propagation import GridDist, SquareWindow
from sabench.types import Cell

if TYPE_CHECKING:
    from sabench.estimators.goal.estimator import GoalEstimator


class _JointSteps:
    """A rollout's horizons: the joint (cell, goal) distribution, one step per call.

    Rows are goals (or classes of goals), columns the square window of radius ``H`` around the
    last observed cell (no mass leaves it in ``H`` steps) plus a sink column. Called, it moves
    the mass one step and returns that horizon's action distribution; :meth:`cells` gives the
    horizon's cell distribution, the marginal over the rows before arrivals redraw goals.

    Rows (exact hops): every goal within Manhattan distance ``H`` of the origin (the only ones
    the x-agent may reach in ``H`` steps) on its own, the other goals of the component grouped
    by their next hops on the cells within ``H - 1`` (where mass stands before a move), which is
    exact; an arrival moves its mass to every other goal, a row getting its share of goals.
    Rows (relaxed hops): the kept goals, and one row of unknown goal that moves uniformly at
    random, which an arrival's mass joins.
    """

    __slots__ = (
        "dists",
        "filled",
        "given",
        "goal_col",
        "greedy",
        "h",
        "has",
        "hops",
        "index",
        "legal",
        "mass",
        "n_legal",
        "nb",
        "near",
        "origin",
        "redraw",
        "shape",
        "support",
        "target",
        "window",
    )

    def __init__(self, est: GoalEstimator, held: _Belief, index: int, origin_cell: Cell) -> None:
        """Args:
        est: The estimator (its map, settings and caches).
        held: The track's belief.
        index: The x-agent's index.
        origin_cell: The track's cell (the rollout's origin).
        """
        H, world, size = est.horizon, est.world, est._size
        self.index = index
        self.origin = origin_cell
        eps = est.epsilon_estimate
        origin = int(world.free[held.cell])
        square = SquareWindow(origin, H, size)
        flat, K, local = square.flat, square.K, square.local
        self.window = (square.rlo, square.clo, square.rows, square.width)

        # Each window cell's neighbour per move (the sink K where blocked), from the map's.
        moves = est._flat_nbr[flat]
        nb = np.where(moves >= 0, local(moves), K)
        self.nb = nb
        self.legal = nb < K
        self.n_legal = np.maximum(self.legal.sum(axis=1), 1)

        post = est.marginal(held)
        kept = est._kept_goals(held, post)
        weight = post[kept]
        weight = weight / weight.sum()
        goal_flat = world.free[kept]
        if est.exact:
            hops, init, sizes, goal_col = self._exact_rows(
                est, held, kept, weight, origin, flat, local
            )
            members = est._component(held.cell).shape[0]
            self.redraw: npt.NDArray[np.float64] | None = sizes / (members - 1)
        else:
            hops = np.full((K, kept.shape[0] + 1), -1, dtype=np.int8)  # the last: unknown goal
            for i, g in enumerate(kept.tolist()):
                hops[:, i] = est._goal_field(g)[flat]
            init = np.append(weight, 0.0)
            goal_col = np.append(local(goal_flat), K)
            self.redraw = None
        R = hops.shape[1]
        K1 = K + 1
        #: Cells by rows: the next hop's action of each (window cell, row), -1: none.
        self.hops = hops
        #: Flat index into the (K + 1, R) mass of each (cell, row)'s next hop (sink: none), and
        #: whether there is one; made for each cell when it enters the support (:meth:`_fill`).
        self.target = np.empty((K, R), dtype=np.int32)
        self.has = np.empty((K, R), dtype=bool)
        self.filled = np.zeros(K, dtype=bool)
        #: The share of the mass that takes the next hop.
        self.greedy = 1.0 - eps
        self.goal_col = goal_col
        self.near = np.flatnonzero(goal_col < K)
        self.shape = (K1, R)
        start = int(local(np.array([origin]))[0])
        self.mass = np.zeros((K1, R))
        self.mass[start] = init
        self.support = np.array([start])
        self.h = 0
        #: Each horizon's cell distribution over the window ``(K,)``, as made.
        self.dists: list[npt.NDArray[np.float64]] = []
        #: Horizons handed out by :meth:`cells` (as GridDists, held by the rollout).
        self.given = 0

    @staticmethod
    def _exact_rows(
        est: GoalEstimator,
        held: _Belief,
        kept: npt.NDArray[np.int64],
        weight: npt.NDArray[np.float64],
        origin: int,
        flat: npt.NDArray[np.int64],
        local: Callable[[npt.NDArray[np.int64]], npt.NDArray[np.int64]],
    ) -> tuple[
        npt.NDArray[np.int8],
        npt.NDArray[np.float64],
        npt.NDArray[np.float64],
        npt.NDArray[np.int64],
    ]:
        """Rows of exact hops: near goals one by one, the others in classes of equal hops.

        Returns:
            ``(hops (K, R) int8, initial mass (R,), goals per row (R,), goal column (R,))``.
        """
        H, size = est.horizon, est._size
        table = est._hops()
        window = table[flat]  # (K, n_free): every goal's next hop at each window cell
        members = est._component(held.cell)
        K = int(flat.shape[0])
        r0, c0 = divmod(origin, size)
        rr, cc = np.divmod(est.world.free[members], size)
        near_mask = np.abs(rr - r0) + np.abs(cc - c0) <= H
        near, far = members[near_mask], members[~near_mask]
        mass = np.zeros(est._n_free)
        mass[kept] = weight
        columns = [near]
        init = [mass[near]]
        sizes = [np.ones(near.shape[0])]
        goal_col = [local(est.world.free[near])]  # inside the window: distance <= H
        rw, cw = np.divmod(flat, size)
        inner = np.flatnonzero(np.abs(rw - r0) + np.abs(cw - c0) <= H - 1)
        if far.shape[0]:
            pattern = np.ascontiguousarray(window[inner][:, far].T)
            keys = pattern.view(np.dtype((np.void, pattern.shape[1]))).ravel()
            _, first, inverse, counts = np.unique(
                keys, return_index=True, return_inverse=True, return_counts=True
            )
            columns.append(far[first])
            init.append(np.bincount(inverse.ravel(), weights=mass[far], minlength=len(first)))
            sizes.append(counts.astype(np.float64))
            goal_col.append(np.full(len(first), K, dtype=np.int64))
        return (
            window[:, np.concatenate(columns)],
            np.concatenate(init),
            np.concatenate(sizes),
            np.concatenate(goal_col),
        )

    def __call__(self) -> npt.NDArray[np.float64]:
        """Move the joint one step; the next horizon's action distribution ``(4,)``."""
        K1, R = self.shape
        K = K1 - 1
        S = self.support
        nb, legal = self.nb, self.legal
        new = S[~self.filled[S]]
        if new.shape[0]:
            self._fill(new)
        m = self.mass[S]  # (cells of the support, rows)
        greedy = m * self.has[S]
        greedy *= self.greedy  # (1 - eps) along the next hop, where there is one
        spread = m - greedy  # the rest moves at random: eps, or all of it without a next hop
        mass = np.bincount(
            self.target[S].ravel(), weights=greedy.ravel(), minlength=K1 * R
        ).reshape(K1, R)
        probs = np.bincount((self.hops[S] + 1).ravel(), weights=greedy.ravel(), minlength=5)
        probs = probs[1:].copy()  # a (4,) array of its own, as a rollout's rows are counted
        spread /= self.n_legal[S][:, None]
        moved = spread.sum(axis=1)
        for a in range(4):
            ok = legal[S, a]
            if not ok.any():
                continue
            mass[nb[S[ok], a]] += spread[ok]  # one move's targets are distinct cells
            probs[a] += float(moved[ok].sum())
        support = np.union1d(S, nb[S][legal[S]])
        support = support[support < K]
        dist = np.zeros(K)
        dist[support] = mass[support].sum(axis=1)
        self.dists.append(dist)
        self._arrive(mass)
        self.mass = mass
        self.support = support
        self.h += 1
        return probs

    def _fill(self, cells: npt.NDArray[np.int64]) -> None:
        """Make :attr:`target` and :attr:`has` for window ``cells`` (entering the support)."""
        K1, R = self.shape
        hops = self.hops[cells]
        has = hops >= 0
        hop_cell = self.nb[cells[:, None], np.maximum(hops, 0)]
        self.has[cells] = has
        self.target[cells] = np.where(has, hop_cell, K1 - 1) * R + np.arange(R)[None, :]
        self.filled[cells] = True

    def _arrive(self, mass: npt.NDArray[np.float64]) -> None:
        """Redraw the goal of the mass standing on it (package docstring: "Goals kept")."""
        near = self.near
        if not near.shape[0]:
            return
        cols = self.goal_col[near]
        arrived = mass[cols, near]
        hit = arrived > 0.0
        if not hit.any():
            return
        rows, cols, m = near[hit], cols[hit], arrived[hit]
        mass[cols, rows] = 0.0
        if self.redraw is not None:
            # Every other goal of the component, each row by its number of goals (cells differ).
            mass[cols] += np.outer(m, self.redraw)
            mass[cols, rows] -= self.redraw[rows] * m
        else:
            mass[cols, -1] += m  # the row of unknown goal

    def cells(self, h: int, previous: CellDist, action_probs: npt.NDArray[np.float64]) -> CellDist:
        """Horizon ``h``'s cell distribution (made with its action row)."""
        rlo, clo, rows, width = self.window
        self.given = max(self.given, h)
        return GridDist(rlo, clo, self.dists[h - 1].reshape(rows, width))

    def held_bytes(self, est: GoalEstimator) -> int:
        """Bytes of the joint state and the window's tables this object keeps, of the cell
        distributions it made that :meth:`cells` has not handed out (those the rollout holds
        and counts), and of the origin cell once the track has moved on from it."""
        arrays = [self.mass, self.hops, self.goal_col, self.nb, self.legal, self.n_legal]
        arrays += self.dists[self.given :]
        arrays += [self.target, self.has, self.filled, self.near, self.support]
        if self.redraw is not None:
            arrays.append(self.redraw)
        size = sys.getsizeof
        objects = size(self) + size(self.dists) + size(self.window) + size(self.shape)
        track = est.tracks.get(self.index)
        if track is None or track.cell is not self.origin:
            objects += size(self.origin)
        return int(objects + size(self.greedy) + sum(a.nbytes for a in arrays))
