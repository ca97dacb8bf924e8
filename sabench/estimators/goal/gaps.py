"""The goal estimator's update across unseen steps (exact Bayes over a gap; see
:meth:`GapUpdate._bayes_gap`), kept apart from :mod:`sabench.estimators.goal.estimator`."""

from __future__ import annotations

from typing import Any

import numpy as np

from sabench.estimators.goal.state import _FLUSH_EVERY, _RULED_OUT, _TINY, _Belief


class GapUpdate:
    """A mixin of :class:`~sabench.estimators.goal.GoalEstimator`: the update of a track
    across ``gap`` unseen steps. It reads the estimator's map arrays (``_nbr``, ``_n_legal``,
    ``_hops()``, ``_component()``, ``_inside()``, ``world``), its ``eps`` grid and weights
    (``eps_values``, ``_active``, ``log_weights``, ``epsilon``) and its prior (``_prior``)."""

    # The estimator's attributes this mixin reads (set by GoalEstimator).
    _active: Any
    _nbr: Any
    _n_legal: Any
    _n_free: int
    eps_values: Any
    log_weights: Any
    epsilon: float | None
    world: Any

    def _bayes_gap(self, held: _Belief, cell: int, gap: int, length: int) -> _Belief | None:
        """The belief after ``gap`` unseen steps and the sighting at ``cell`` (exact hops).

        Exact Bayes over the unseen steps: the joint of (``eps``, goal, cell) is propagated
        ``gap + 1`` steps from ``held`` as the model moves the x-agent (each legal move with
        ``eps / n_legal``, the next hop to its goal with ``1 - eps`` more; a goal redrawn
        uniformly on arrival), over the free cells some path of ``gap + 1`` moves from
        ``held.cell`` to ``cell`` may visit (mass that leaves them cannot be sighted at ``cell``
        and is dropped); the sighting then keeps the joint at ``cell``. Its mass per ``eps`` is
        the sighting's likelihood, which updates the weights of ``eps`` as one move does.
        Cost: ``gap + 1`` steps of 4 array operations over ``(cells, n_eps, n_free)`` (at most
        ``2 (gap + 1)^2 + 2 (gap + 1) + 1`` cells; fewer the farther the x-agent went).

        Args:
            held: The belief at the previous sighting.
            cell: The free index sighted now.
            gap: Unseen steps between the two sightings (>= 1).
            length: The track's length with this sighting (see :meth:`_bayes`).
        """
        rows = self._active
        eps = self.eps_values[rows]
        prior = held.post
        if held.rows.shape[0] != rows.shape[0]:
            prior = prior[np.searchsorted(held.rows, rows)]
        steps = gap + 1
        # The cells a path of ``steps`` moves from the previous cell to this one may visit.
        near = self._within(held.cell, steps)
        if cell not in near:
            return self._prior(cell)  # farther than the gap allows: no goal explains it
        back = self._within(cell, steps)
        ball = [x for x, d in near.items() if d + back.get(x, steps + 1) <= steps]
        local = {x: i for i, x in enumerate(ball)}
        nbr = self._nbr
        cells = np.array(ball, dtype=np.int64)
        n = cells.shape[0]
        # Per action: the local index each cell of the ball moves to (-1: illegal or outside).
        dest = np.full((4, n), -1, dtype=np.int64)
        for a in range(4):
            to = nbr[cells, a]
            dest[a] = [local.get(int(y), -1) if y >= 0 else -1 for y in to]
        hops = self._hops()[self.world.free[cells]]  # (n, n_free): next-hop action per goal
        spread = eps[None, :, None] / self._n_legal[cells][:, None, None]  # (n, n_eps, 1)
        keep = 1.0 - eps
        members = self._component(held.cell)
        inside = self._inside(held.cell)
        redraw = 1.0 / (members.shape[0] - 1)
        joint = np.zeros((n, rows.shape[0], self._n_free))
        joint[local[held.cell]] = prior
        for _ in range(steps):
            moved = np.zeros_like(joint)
            for a in range(4):
                src = np.flatnonzero(dest[a] >= 0)
                if src.shape[0] == 0:
                    continue
                part = joint[src]
                towards = (hops[src] == a).astype(np.float64)  # (m, n_free)
                moved[dest[a, src]] += part * (spread[src] + keep[None, :, None] * towards[:, None])
            joint = moved
            # Arrivals: the mass at (cell x, goal x) is redrawn over x's component.
            arrived = joint[np.arange(n), :, cells]  # (n, n_eps)
            hit = np.flatnonzero(arrived.max(axis=1) > 0.0)
            if hit.shape[0]:
                add = arrived[hit] * redraw
                joint[hit] += add[:, :, None] * inside[None, None, :]
                joint[hit, :, cells[hit]] = 0.0
        post = joint[local[cell]]  # (n_eps, n_free)
        total = post.sum(axis=1)
        if not total.max() > 0.0:
            return self._prior(cell)
        with np.errstate(divide="ignore"):
            inverse = np.where(total > 0.0, 1.0 / total, 0.0)
            if self.epsilon is None:
                weights = self.log_weights
                weights[rows] += np.log(total)
                weights -= weights[rows].max()
        post = post * inverse[:, None]
        if self.epsilon is None:
            keep_rows = self.log_weights[rows] > _RULED_OUT
            if not keep_rows.all():
                self.log_weights[rows[~keep_rows]] = -np.inf
                rows = self._active = rows[keep_rows]
                post = post[keep_rows]
        if length % _FLUSH_EVERY == 0:
            post[post < _TINY] = 0.0
        return _Belief(cell, post, rows)

    def _within(self, start: int, steps: int) -> dict[int, int]:
        """Free index -> moves from ``start``, for the cells at most ``steps`` moves away."""
        nbr = self._nbr
        seen = {start: 0}
        frontier = [start]
        for d in range(1, steps + 1):
            nxt = []
            for x in frontier:
                for y in nbr[x].tolist():
                    if y >= 0 and y not in seen:
                        seen[y] = d
                        nxt.append(y)
            frontier = nxt
        return seen
