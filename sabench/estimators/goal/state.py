"""What the goal estimator keeps per track, its constants and its map searches."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from scipy.sparse import csr_matrix

#: Values of ``estimator.hops``.
HOPS: tuple[str, ...] = ("auto", "exact", "relaxed")
#: With relaxed hops and ``goal_mass`` null: the share of the posterior a rollout keeps.
RELAXED_GOAL_MASS = 0.95
#: With relaxed hops and ``max_goals`` null: the most goals a rollout keeps.
RELAXED_MAX_GOALS = 256
#: ``1 / k`` for the ``k = 0..4`` neighbours closer to a goal (0 for none).
_INVERSE = np.array([0.0, 1.0, 1 / 2, 1 / 3, 1 / 4])
#: Goal probabilities below this are set to 0 every :data:`_FLUSH_EVERY` moves of a track (with
#: ``eps >= 0.01`` a move multiplies one by ``eps / 4`` at least: 1e-200 stays above subnormal
#: floats for 40 moves).
_TINY = 1e-200
_FLUSH_EVERY = 32
#: Log posterior weight (relative to the largest) below which a value of ``eps`` is ruled out
#: for the rest of the episode: its rows are no longer updated (1e-15).
_RULED_OUT = float(np.log(1e-15))
#: Relative size of the random tie-break of equal posteriors (orders only exact ties, in effect).
_TIE = 1e-9


@dataclass
class _Belief:
    """One track's state: the goal posterior and, with relaxed hops, distances from its cell.

    Attributes:
        cell: The track's last cell, as an index of ``GridMap.free``.
        post: Posterior over goals per value of ``eps``, ``(len(rows), n_free)`` float64, each
            row normalised, 0 outside the cell's component.
        rows: The values of ``eps`` (indices of ``eps_values``, ascending) of ``post``'s rows:
            those not yet ruled out when it was made.
        dist: Relaxed hops only: distance from ``cell`` to every free cell of its component
            ``(n_free,)`` int32 (values elsewhere mean nothing), or None until a move needs it.
        prev: Relaxed hops only: the cell of the move into ``cell`` (-1: none).
        closer: Relaxed hops only: the goals ``cell`` is closer to than ``prev`` ``(n_free,)``
            bool, or None; the others of the component are those ``prev`` is closer to.
    """

    cell: int
    post: npt.NDArray[np.float64]
    rows: npt.NDArray[np.int64]
    dist: npt.NDArray[np.int32] | None = None
    prev: int = -1
    closer: npt.NDArray[np.bool_] | None = None


def bfs_distances(graph: csr_matrix, cell: int, n_free: int) -> npt.NDArray[np.int32]:
    """Distances from free index ``cell`` to every free cell (one BFS; -1: unreachable).

    The BFS order lists cells by distance, and the positions of their parents in it do not
    decrease, so the levels' starts follow from a count of the parents' positions.
    """
    # scipy.sparse at first use, not at import (a command's config check imports this module).
    from scipy.sparse.csgraph import breadth_first_order

    order, pred = breadth_first_order(graph, cell, directed=True, return_predecessors=True)
    n = int(order.shape[0])
    pos = np.empty(n_free, dtype=np.intp)
    pos[order] = np.arange(n)
    parents = pos[pred[order[1:]]]
    below = np.cumsum(np.bincount(parents, minlength=n))  # below[s]: parents at <= s
    starts = []
    s = 1
    while s < n:
        starts.append(s)
        s = 1 + int(below.item(s - 1))
    mark = np.zeros(n, dtype=np.int32)
    mark[starts] = 1
    dist = np.full(n_free, -1, dtype=np.int32)
    dist[order] = np.cumsum(mark, dtype=np.int32)
    return dist


def _hop_actions(preds: npt.NDArray[np.int32], size: int) -> npt.NDArray[np.int8]:
    """Action id of each next hop ``cell -> preds[:, cell]`` (``(R, L*L)``), -1 where none.

    A next hop is a neighbour: ``delta`` is ``-L, -1, L, 1`` for up, left, down, right, so the
    action is ``2 [delta > 0] + [|delta| = 1]``.
    """
    delta = preds - np.arange(size * size, dtype=np.int32)[None, :]
    out = (2 * (delta > 0) + (np.abs(delta) == 1)).astype(np.int8)
    out[preds < 0] = -1
    return out
