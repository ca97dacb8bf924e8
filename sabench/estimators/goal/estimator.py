"""``GoalEstimator``: a goal posterior per track and its predictive (the package docstring
explains the model; ``rollout.py`` propagates, ``relaxed.py`` is the large-map likelihood)."""

from __future__ import annotations

import sys
from collections import OrderedDict
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from sabench.estimators.base import Estimator, Rollout, Track, attr_dict_bytes
from sabench.estimators.goal.gaps import GapUpdate
from sabench.estimators.goal.relaxed import relaxed_towards
from sabench.estimators.goal.rollout import _JointSteps
from sabench.estimators.goal.state import (
    _FLUSH_EVERY,
    _RULED_OUT,
    _TIE,
    _TINY,
    HOPS,
    RELAXED_GOAL_MASS,
    RELAXED_MAX_GOALS,
    _Belief,
    _hop_actions,
)
from sabench.percept import Briefing
from sabench.types import MOVES, Cell

if TYPE_CHECKING:
    from scipy.sparse import csr_matrix

    from sabench.envs.grid import GridWorldEnv


class GoalEstimator(GapUpdate, Estimator):
    """Bayesian inference of each x-agent's goal, and its posterior predictive (package docstring).

    Args:
        horizon: ``H``, the horizons ``1..H`` of a rollout.
        update_every: Steps between two rollouts of the same x-agent.
        epsilon: The model's ``eps`` in [0, 1], or None to infer it (on a grid).
        epsilon_prior: ``(a0, b0)`` of the Beta prior of an inferred ``eps``.
        epsilon_grid: Number of values of an inferred ``eps``, evenly spaced on [0, 1].
        hops: ``exact``, ``relaxed`` or ``auto``.
        exact_max_free: With ``auto``: exact hops on maps of at most this many free cells.
        goal_mass: Share of the posterior a rollout keeps, in (0, 1]; None: 1 with exact hops,
            :data:`RELAXED_GOAL_MASS` with relaxed ones.
        max_goals: Most goals a rollout keeps; None: all with exact hops,
            :data:`RELAXED_MAX_GOALS` with relaxed ones.
        cached_hops: With relaxed hops, the likelihood of the goals whose field a rollout built
            (and the cache still holds) uses their exact next hop.
    """

    name = "goal"

    def __init__(
        self,
        horizon: int = 10,
        update_every: int = 1,
        epsilon: float | None = None,
        epsilon_prior: tuple[float, float] = (1.0, 9.0),
        epsilon_grid: int = 11,
        hops: str = "auto",
        exact_max_free: int = 1500,
        goal_mass: float | None = None,
        max_goals: int | None = None,
        cached_hops: bool = True,
    ) -> None:
        # scipy at first use, not at import (a command's config check imports this module).
        from scipy.special import betainc

        super().__init__(horizon, update_every)
        if hops not in HOPS:
            raise ValueError(f"hops must be one of {list(HOPS)} (got {hops!r})")
        self.epsilon = epsilon
        self.epsilon_prior = (float(epsilon_prior[0]), float(epsilon_prior[1]))
        if epsilon is None:
            a0, b0 = self.epsilon_prior
            #: The values of ``eps`` (with ``epsilon`` given: that one).
            self.eps_values = np.linspace(0.0, 1.0, epsilon_grid)
            half = 0.5 / (epsilon_grid - 1)
            edges = np.clip(np.append(self.eps_values - half, 1.0), 0.0, 1.0)
            self._log_prior = np.log(np.diff(betainc(a0, b0, edges)))
        else:
            self.eps_values = np.array([float(epsilon)])
            self._log_prior = np.zeros(1)
        #: Log posterior weights of ``eps_values`` (unnormalised), reset per episode.
        self.log_weights = self._log_prior.copy()
        #: The values still in play (the others' weight fell below 1e-15: ruled out).
        self._active = np.flatnonzero(np.isfinite(self._log_prior))
        self.hops = hops
        self.exact_max_free = exact_max_free
        self.goal_mass = goal_mass
        self.max_goals = max_goals
        self.cached_hops = cached_hops
        #: Whether the episode's map uses exact hops (set at reset).
        self.exact = True
        self._beliefs: dict[int, _Belief | None] = {}
        self._set_map_arrays(0, 0)

    # ------------------------------------------------------------------------------ the map

    def _set_map_arrays(self, size: int, n_free: int) -> None:
        """Empty per-map arrays (before the first reset)."""
        empty = np.zeros(0, dtype=np.int64)
        self._size = size
        self._n_free = n_free
        self._index = empty
        self._comp = np.zeros(0, dtype=np.int32)
        self._members: dict[int, npt.NDArray[np.int64]] = {}
        self._others: dict[int, npt.NDArray[np.int64]] = {}
        self._inside_masks: dict[int, npt.NDArray[np.bool_]] = {}
        self._nbr = np.zeros((0, 4), dtype=np.int64)
        self._flat_nbr = np.zeros((0, 4), dtype=np.int64)
        self._n_legal = empty
        self._tie = np.zeros(0)
        self._hop: npt.NDArray[np.int8] | None = None
        self._graph: csr_matrix | None = None
        self._dag: csr_matrix | None = None
        self._src = empty
        self._dst = empty
        self._dst_off = np.zeros(0, dtype=np.int32)
        #: Relaxed hops: goal -> slot of :attr:`_slab` holding its next-hop actions, LRU first.
        self._fields: OrderedDict[int, int] = OrderedDict()
        self._slab = np.zeros((0, size * size), dtype=np.int8)
        #: The goal of each slot of the slab (-1: free).
        self._slab_goals = np.zeros(0, dtype=np.int64)

    def _reset(self, briefing: Briefing, env: GridWorldEnv | None) -> None:
        """Index the map's free cells, their moves and components; nothing per goal yet."""
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import connected_components

        world = briefing.map
        size = world.size
        free = world.free
        n_free = int(free.shape[0])
        self._set_map_arrays(size, n_free)
        self._beliefs = {}
        self.log_weights = self._log_prior.copy()
        self._active = np.flatnonzero(np.isfinite(self._log_prior))
        self.exact = self.hops == "exact" or (self.hops == "auto" and n_free <= self.exact_max_free)
        index = np.full(size * size, -1, dtype=np.int64)
        index[free] = np.arange(n_free)
        self._index = index
        rows, cols = np.divmod(free, size)
        nbr = np.full((n_free, 4), -1, dtype=np.int64)
        for a, (dr, dc) in enumerate(MOVES):
            nr, nc = rows + dr, cols + dc
            inside = (nr >= 0) & (nr < size) & (nc >= 0) & (nc < size)
            nbr[inside, a] = index[nr[inside] * size + nc[inside]]
        self._nbr = nbr
        self._n_legal = (nbr >= 0).sum(axis=1)
        flat_nbr = np.full((size * size, 4), -1, dtype=np.int64)
        flat_nbr[free] = np.where(nbr >= 0, free[np.maximum(nbr, 0)], -1)
        #: Every flat cell's free neighbour per move (flat; -1: none, or an obstacle's).
        self._flat_nbr = flat_nbr
        # The graph of moves between free cells (symmetric), by source then action order.
        src = np.repeat(np.arange(n_free), 4)
        dst = nbr.ravel()
        keep = dst >= 0
        src, dst = src[keep], dst[keep]
        indptr = np.zeros(n_free + 1, dtype=np.int32)
        np.cumsum(self._n_legal, out=indptr[1:])
        ones = np.ones(src.shape[0])
        graph = csr_matrix((ones, dst.astype(np.int32), indptr), shape=(n_free, n_free))
        _, comp = connected_components(graph, directed=False)
        self._comp = comp.astype(np.int32)
        # A fixed random order among free cells, for ties of the posterior (package docstring).
        self._tie = np.random.default_rng(n_free).random(n_free)
        if not self.exact:
            self._graph = graph
            self._src, self._dst = src, dst
            #: ``dst - n_free`` (int32): the DAG's indices are ``n_free + this * [in the DAG]``.
            self._dst_off = (dst - n_free).astype(np.int32)
            # The shortest-path DAG of a step: the same edges, those that are not in it sent to
            # a dummy node (index n_free) so that only the indices change from step to step.
            dag_ptr = np.append(indptr, indptr[-1]).astype(np.int32)
            self._dag = csr_matrix(
                (ones, dst.astype(np.int32), dag_ptr), shape=(n_free + 1, n_free + 1)
            )

    def _component(self, cell: int) -> npt.NDArray[np.int64]:
        """The free-cell indices of ``cell``'s component, ascending (memoised per component)."""
        label = int(self._comp[cell])
        members = self._members.get(label)
        if members is None:
            members = self._members[label] = np.flatnonzero(self._comp == label)
        return members

    def _inside(self, cell: int) -> npt.NDArray[np.bool_]:
        """Whether each free cell is in ``cell``'s component ``(n_free,)`` (memoised)."""
        label = int(self._comp[cell])
        inside = self._inside_masks.get(label)
        if inside is None:
            inside = self._inside_masks[label] = self._comp == label
        return inside

    def _outside(self, cell: int) -> npt.NDArray[np.int64]:
        """The free-cell indices outside ``cell``'s component (memoised per component)."""
        label = int(self._comp[cell])
        others = self._others.get(label)
        if others is None:
            others = self._others[label] = np.flatnonzero(self._comp != label)
        return others

    def _hops(self) -> npt.NDArray[np.int8]:
        """The exact next-hop actions ``(L*L, n_free)`` (-1: none), built on first use.

        Row ``c`` holds, for every goal, the action of the next hop from flat cell ``c`` of the
        map's own field to that goal (``GridMap.field_to(g).pred``).
        """
        if self._hop is None:
            world = self.world
            size = self._size
            preds = np.stack([world.field_to(int(g)).pred for g in world.free])
            self._hop = np.ascontiguousarray(_hop_actions(preds, size).T)
        return self._hop

    def _goal_field(self, goal: int) -> npt.NDArray[np.int8]:
        """The next-hop actions ``(L*L,)`` of one goal (relaxed hops: one BFS, cached LRU).

        The cache is a slab ``(slots, L*L)`` int8 that doubles up to ``4 * max_goals`` slots;
        past that, the goal used least recently gives up its slot.
        """
        fields = self._fields
        slot = fields.get(goal)
        if slot is not None:
            fields.move_to_end(goal)
            return self._slab[slot]
        cap = 4 * self._max_goals()
        if len(fields) >= cap:
            _, slot = fields.popitem(last=False)
        else:
            slot = len(fields)
            if slot >= self._slab.shape[0]:
                grown = min(max(2 * self._slab.shape[0], 64), cap)
                slab = np.zeros((grown, self._size * self._size), dtype=np.int8)
                slab[:slot] = self._slab[:slot]
                goals = np.full(grown, -1, dtype=np.int64)
                goals[:slot] = self._slab_goals[:slot]
                self._slab, self._slab_goals = slab, goals
        flat = int(self.world.free[goal])
        self._slab[slot] = _hop_actions(self.world.field_to(flat).pred[None, :], self._size)[0]
        self._slab_goals[slot] = goal
        fields[goal] = slot
        return self._slab[slot]

    def _goal_mass(self) -> float:
        if self.goal_mass is not None:
            return float(self.goal_mass)
        return 1.0 if self.exact else RELAXED_GOAL_MASS

    def _max_goals(self) -> int:
        if self.max_goals is not None:
            return int(self.max_goals)
        return self._n_free if self.exact else RELAXED_MAX_GOALS

    # ------------------------------------------------------------------------------ epsilon

    def eps_posterior(self) -> npt.NDArray[np.float64]:
        """The posterior weights of :attr:`eps_values` ``(n_eps,)``, summing to 1."""
        w = np.exp(self.log_weights - self.log_weights.max())
        return w / w.sum()

    @property
    def epsilon_estimate(self) -> float:
        """The ``eps`` a rollout uses: the known one, or the posterior mean so far."""
        if self.epsilon is not None:
            return float(self.epsilon)
        return float(self.eps_posterior() @ self.eps_values)

    # ------------------------------------------------------------------------------ updates

    def _prior(self, cell: int) -> _Belief | None:
        """The belief of a new track at free index ``cell`` (None: no candidate goal)."""
        members = self._component(cell)
        if members.shape[0] < 2:
            return None
        rows = self._active
        post = np.zeros((rows.shape[0], self._n_free))
        post[:, members] = 1.0 / (members.shape[0] - 1)
        post[:, cell] = 0.0
        return _Belief(cell, post, rows)

    def _update(self, index: int, track: Track, new_track: bool) -> None:
        """Fold the observation in: a new track's prior, or one move's Bayes update."""
        r, c = track.cell
        cell = int(self._index[r * self._size + c])
        held = self._beliefs.get(index)
        if cell < 0:
            self._beliefs[index] = None  # an obstacle: no goal explains it
            return
        if new_track or held is None:
            self._beliefs[index] = self._prior(cell)
            return
        if track.gap > 0:
            if self.exact:
                self._beliefs[index] = self._bayes_gap(held, cell, track.gap, track.length)
            else:  # relaxed hops have no field per goal to propagate with: the prior again
                self._beliefs[index] = self._prior(cell)
            return
        if track.last_action < 0 or int(self._nbr[held.cell, track.last_action]) != cell:
            self._beliefs[index] = self._prior(cell)  # not the move it claims: start afresh
            return
        self._beliefs[index] = self._bayes(held, cell, track.last_action, track.length)

    def _bayes(self, held: _Belief, cell: int, action: int, length: int) -> _Belief | None:
        """The belief after the move ``held.cell -> cell`` (by ``action``).

        Args:
            held: The belief before the move.
            cell: The free index moved to.
            action: The move's action.
            length: The track's length with this observation (every :data:`_FLUSH_EVERY`
                observations, probabilities below :data:`_TINY` are set to 0: goals ruled out
                by a long track would otherwise sink into subnormal floats, whose arithmetic
                is many times slower).
        """
        rows = self._active
        eps = self.eps_values[rows]
        here = held.cell
        n_legal = int(self._n_legal[here])
        dist = closer = None
        if self.exact:
            towards = (self._hops()[int(self.world.free[here])] == action).astype(np.float64)
        else:
            towards, dist, closer = relaxed_towards(self, held, action)
            used = len(self._fields)
            if used and self.cached_hops:
                # The goals whose field a rollout built: their own next hop, as with exact hops.
                hop = self._slab[:used, int(self.world.free[here])]
                towards[self._slab_goals[:used]] = hop == action
        prior = held.post  # rows summing to 1, for held.rows (those in play then, or more)
        if held.rows.shape[0] != rows.shape[0]:
            prior = prior[np.searchsorted(held.rows, rows)]
        # Each eps's predictive probability of the move, sum_g b(g) L(g).
        total = (1.0 - eps) * (prior @ towards) + eps / n_legal
        if not total.max() > 0.0:
            return self._prior(cell)  # eps = 0 (known) and no goal explains the move
        with np.errstate(divide="ignore"):  # eps = 0 (of the grid) is ruled out by such a move
            inverse = np.where(total > 0.0, 1.0 / total, 0.0)
            if self.epsilon is None:
                weights = self.log_weights
                weights[rows] += np.log(total)
                weights -= weights[rows].max()
        # b(g) L(g) / total, in place of one temporary: (a t + c) b.
        post = np.multiply.outer((1.0 - eps) * inverse, towards)
        post += (eps / n_legal * inverse)[:, None]
        post *= prior
        if self.epsilon is None:
            keep = self.log_weights[rows] > _RULED_OUT
            if not keep.all():  # values of eps the episode has ruled out leave the grid
                self.log_weights[rows[~keep]] = -np.inf
                rows = self._active = rows[keep]
                post = post[keep]
        arrived = post[:, cell].copy()
        if arrived.max() > 0.0:
            # Arrival: the goal is redrawn uniformly among the component's other cells.
            members = self._component(cell)
            add = (arrived / (members.shape[0] - 1))[:, None]
            if 2 * members.shape[0] > self._n_free:
                # Most free cells: add to all of them, then clear the others (a few columns).
                post += add
                post[:, self._outside(cell)] = 0.0
            else:
                post[:, members] += add
            post[:, cell] = 0.0
        if length % _FLUSH_EVERY == 0:
            post[post < _TINY] = 0.0
        return _Belief(cell, post, rows, dist, here if closer is not None else -1, closer)

    def posterior(self, index: int) -> dict[Cell, float]:
        """The goal posterior of x-agent ``index`` as ``{cell: probability}`` (positive ones).

        Returns:
            Empty if the x-agent was never seen or its cell admits no goal.
        """
        held = self._beliefs.get(index)
        if held is None:
            return {}
        size = self._size
        post = self.marginal(held)
        goals = np.flatnonzero(post > 0.0)
        flat = self.world.free[goals]
        return {
            (int(f) // size, int(f) % size): float(p)
            for f, p in zip(flat, post[goals], strict=True)
        }

    def marginal(self, held: _Belief) -> npt.NDArray[np.float64]:
        """A belief's goal posterior averaged over the posterior of ``eps`` ``(n_free,)``."""
        if held.post.shape[0] == 1:
            return held.post[0]
        return self.eps_posterior()[held.rows] @ held.post

    # ------------------------------------------------------------------------------ rollouts

    def _rollout(self, index: int, track: Track) -> Rollout:
        held = self._beliefs.get(index)
        if held is None:
            probs = np.full((self.horizon, 4), 0.25)
            cells = tuple({track.cell: 1.0} for _ in range(self.horizon))
            return Rollout(track.cell, track.t, probs, cells)
        return Rollout.lazy(track, self.horizon, _JointSteps(self, held, index, track.cell))

    def _kept_goals(self, held: _Belief, post: npt.NDArray[np.float64]) -> npt.NDArray[np.int64]:
        """The goals a rollout starts from (``goal_mass``, ``max_goals``), in free indices.

        Args:
            held: The track's belief.
            post: Its goal posterior ``(n_free,)``.
        """
        members = self._component(held.cell)
        vals = post[members]
        support = members[vals > 0.0]
        mass, cap = self._goal_mass(), self._max_goals()
        if mass >= 1.0 and cap >= support.shape[0]:
            return support
        vals = post[support]
        key = vals * (1.0 + _TIE * self._tie[support])
        if cap < support.shape[0]:
            top = np.argpartition(-key, cap - 1)[:cap]
        else:
            top = np.arange(support.shape[0])
        order = top[np.argsort(-key[top], kind="stable")]
        cum = np.cumsum(vals[order])
        n = min(int(np.searchsorted(cum, mass * float(vals.sum()))) + 1, order.shape[0])
        return support[order[:n]]

    def _model_bytes(self) -> int:
        """Bytes of the per-map arrays, the next-hop tables and the tracks' beliefs.

        Counted by ``nbytes``: the free-cell index ``(L*L,)``, components, neighbours, legal
        counts and tie order ``(n_free, ...)``, the members of each component used, the exact
        next-hop table ``(L*L, n_free)`` int8 once built, with relaxed hops the moves' graph and
        its DAG copy (indices, pointers, data, edge lists) and the cached goal fields ``(L*L,)``
        int8 each; per track the posteriors ``(n_eps, n_free)`` float64 and, with relaxed hops,
        the distances ``(n_free,)`` int32 and the goals closer than the previous cell
        ``(n_free,)`` bool; the grid of ``eps`` and its weights. Containers and objects by
        ``sys.getsizeof``. The map is the briefing's, borrowed, and not counted.

        Returns:
            Bytes.
        """
        size = sys.getsizeof
        arrays = [self._index, self._comp, self._nbr, self._flat_nbr, self._n_legal, self._tie]
        arrays += [*self._members.values(), *self._others.values()]
        arrays += list(self._inside_masks.values())
        arrays += [self._src, self._dst, self._dst_off, self._slab, self._slab_goals]
        arrays += [self.eps_values, self.log_weights, self._log_prior, self._active]
        if self._hop is not None:
            arrays.append(self._hop)
        graphs = [g for g in (self._graph, self._dag) if g is not None]
        for graph in graphs:
            arrays += [graph.data, graph.indices, graph.indptr]
        total = size(self._members) + size(self._others) + size(self._inside_masks)
        total += size(self._fields) + size(self._beliefs)
        total += sum(size(g) + attr_dict_bytes(g) for g in graphs)
        # The settings held as floats (the ints and strings are left out, as elsewhere).
        total += size(self.epsilon_prior) + sum(size(x) for x in self.epsilon_prior)
        total += sum(size(x) for x in (self.epsilon, self.goal_mass) if isinstance(x, float))
        for held in self._beliefs.values():
            if held is None:
                continue
            total += size(held) + attr_dict_bytes(held)
            arrays += [a for a in (held.post, held.rows, held.dist, held.closer) if a is not None]
        # Each owning array once: the graphs share their data, beliefs their rows of eps.
        owners: dict[int, int] = {}
        for a in arrays:
            while isinstance(a.base, np.ndarray):
                a = a.base
            owners[id(a)] = a.nbytes
        total += sum(owners.values())
        return int(total)
