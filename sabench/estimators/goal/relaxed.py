"""The relaxed likelihood of ``estimator=goal``: shortest-path moves from distances."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from sabench.estimators.goal.state import (
    _INVERSE,
    _Belief,
    bfs_distances,
)

if TYPE_CHECKING:
    from sabench.estimators.goal.estimator import GoalEstimator


def relaxed_towards(
    est: GoalEstimator, held: _Belief, action: int
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int32], npt.NDArray[np.bool_]]:
    """``[d(c', g) = d(c, g) - 1] / k(g)`` for every goal, and the distances from ``c'``.

    The goals a neighbour ``n`` of ``c`` is closer to are those the shortest-path DAG from
    ``c`` reaches from ``n`` (one BFS on the DAG); for the cell the track came from they are
    known from the last move (the complement of ``held.closer`` in the component).

    Returns:
        The shortest-path share of the move to each goal ``(n_free,)``, the distances from
        the cell moved to ``(n_free,)`` int32 and the goals it is closer to than ``c``
        ``(n_free,)`` bool.
    """
    # scipy.sparse at first use, not at import (a command's config check imports this module).
    from scipy.sparse.csgraph import breadth_first_order

    here = held.cell
    dist = held.dist if held.dist is not None else bfs_distances(est._graph, here, est._n_free)
    dag = est._dag
    assert dag is not None  # made at reset with relaxed hops
    n_free = est._n_free
    count = np.zeros(n_free, dtype=np.int8)
    moved = None
    built = False
    for a in range(4):
        nb = int(est._nbr[here, a])
        if nb < 0:
            continue
        if held.closer is not None and held.dist is not None and nb == held.prev:
            closer = est._inside(here) & ~held.closer
        else:
            if not built:  # this step's DAG: the edges that go one step further from here
                # On a grid a move changes the distance by one: "further" is "greater".
                further = np.take(dist, est._dst) > np.take(dist, est._src)
                np.multiply(est._dst_off, further, out=dag.indices)
                dag.indices += n_free  # the others point to the dummy node
                built = True
            order = breadth_first_order(dag, nb, directed=True, return_predecessors=False)
            closer = np.zeros(n_free + 1, dtype=bool)
            closer[order] = True
            closer = closer[:n_free]
        count += closer
        if a == action:
            moved = closer
    assert moved is not None  # the action is a legal move of ``here``
    towards = _INVERSE[count] * moved
    # Cells of other components keep equal (meaningless) values: no DAG edge joins them.
    nxt = dist + 1 - 2 * moved.view(np.int8)
    return towards, nxt.astype(np.int32, copy=False), moved
