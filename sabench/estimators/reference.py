"""Reference estimators that make the table honest: ``stationary``, ``last_action``, ``oracle``.

- ``stationary``: the x-agent stays where it was last seen; its action is uniformly unknown.
  Gaps change nothing: the last sighting is all it keeps.
- ``last_action``: it repeats its last observed move (while that move stays legal; once blocked
  it stays put); unknown before two consecutive sightings, then it acts like ``stationary``.
  Across ``g`` unseen steps the last move is known only where the displacement is ``g + 1``
  times one move (``Track.last_action``); otherwise it is unknown again.
- ``oracle``: the x-agent's true policy (its goal, shortest-path field and ``epsilon``),
  propagated exactly; the only unknown is the goal it will draw on reaching the current one.
  A re-sighting after a gap reads the goal the x-agent held at that sensing step: the state
  (cell, goal) is then known, so nothing of the unseen steps is left to fold in (exact Bayes
  is trivial for it).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from sabench.estimators.base import CellDist, Estimator, Rollout, Track
from sabench.estimators.propagation import SquareWindow
from sabench.estimators.settings import EstimatorSettings
from sabench.percept import Briefing
from sabench.types import MOVES, Cell

if TYPE_CHECKING:
    from sabench.envs.grid import GridWorldEnv
    from sabench.envs.xagents import XAgentPolicy


class StationaryEstimator(Estimator):
    """The last seen cell at every horizon."""

    name = "stationary"

    def _update(self, index: int, track: Track, new_track: bool) -> None:
        """Only the track is kept."""

    def _rollout(self, index: int, track: Track) -> Rollout:
        probs = np.full((self.horizon, 4), 0.25)
        return Rollout(track.cell, track.t, probs, tuple({track.cell: 1.0} for _ in probs))


class LastActionEstimator(Estimator):
    """Repeats the last observed move."""

    name = "last_action"

    def _update(self, index: int, track: Track, new_track: bool) -> None:
        """Only the track (with its last action) is kept."""

    def _rollout(self, index: int, track: Track) -> Rollout:
        a = track.last_action
        probs = np.full((self.horizon, 4), 0.25)
        if a < 0:
            return Rollout(track.cell, track.t, probs, tuple({track.cell: 1.0} for _ in probs))
        probs[:] = 0.0
        probs[:, a] = 1.0
        dr, dc = MOVES[a]
        cell = track.cell
        cells: list[CellDist] = []
        for _ in range(self.horizon):
            nxt = (cell[0] + dr, cell[1] + dc)
            if self.world.is_free(nxt):
                cell = nxt
            cells.append({cell: 1.0})
        return Rollout(track.cell, track.t, probs, tuple(cells))


class OracleEstimator(Estimator):
    """The true policy of each x-agent, read from the env (a privileged estimator).

    Exact at every horizon: the distribution is propagated over the joint state (cell, goal).
    The goal is the one the x-agent had at its last observation (the oracle knows the policy,
    not its future draws); where the x-agent may reach that goal, the mass that arrives there
    moves on under every goal the policy may draw next (:meth:`XAgentPolicy.next_goals`,
    uniformly: the mixture over the new goal), and so on for a further arrival.

    Cost: until an arrival is possible a rollout follows one goal. The first rollout of an
    episode in which an arrival is possible builds the next-hop field of every candidate goal
    (one BFS per reachable free cell, kept as the action of each cell's next hop, ``(n_free,
    L*L)`` int8; a few ms and 45 KB at ``L = 15``, growing as ``L**4``: 90 MB at ``L = 100``).
    The fields are the oracle's own memory and counted as such; the env's policies it reads are
    borrowed, not counted.
    """

    name = "oracle"
    privileged = True

    def __init__(self, horizon: int = 10, update_every: int = 1) -> None:
        super().__init__(horizon, update_every)
        self._policies: tuple[XAgentPolicy, ...] = ()
        self._goal_rows: dict[int, int] = {}
        self._goals = np.zeros(0, dtype=np.int64)
        self._hops = np.zeros((0, 0), dtype=np.int8)

    def _reset(self, briefing: Briefing, env: GridWorldEnv | None) -> None:
        if env is None:
            raise ValueError("the oracle estimator needs the true world: pass env to reset()")
        self._policies = env.xagent_policies
        self._goal_rows = {}
        self._goals = np.zeros(0, dtype=np.int64)
        self._hops = np.zeros((0, 0), dtype=np.int8)

    def _update(self, index: int, track: Track, new_track: bool) -> None:
        """Remember the x-agent's goal as it was when this sighting was sensed (a late
        detection's goal may since have been redrawn)."""
        track.extra["goal"] = self._policies[index].goal_after(track.t)

    def _rollout(self, index: int, track: Track) -> Rollout:
        policy = self._policies[index]
        if policy.goal_free:
            return self._goal_free_rollout(policy, track)
        size = self.world.size
        goal = int(track.extra.get("goal", policy.goal))  # type: ignore[call-overload]
        probs, cells = self._joint(policy, track.cell[0] * size + track.cell[1], goal)
        return Rollout(track.cell, track.t, probs, cells)

    def _goal_free_rollout(self, policy: XAgentPolicy, track: Track) -> Rollout:
        """Propagation of a policy whose moves do not depend on a goal (a random walk)."""
        size = self.world.size
        dist: dict[int, float] = {track.cell[0] * size + track.cell[1]: 1.0}
        probs = np.zeros((self.horizon, 4))
        cells: list[CellDist] = []
        for h in range(self.horizon):
            nxt: dict[int, float] = {}
            for cell, p in dist.items():
                for to, q in policy.transition(cell).items():
                    nxt[to] = nxt.get(to, 0.0) + p * q
                    probs[h, _action(to - cell, size)] += p * q
            dist = nxt
            cells.append({_cell(c, size): p for c, p in dist.items()})
        return Rollout(track.cell, track.t, probs, tuple(cells))

    def _fields(self, policy: XAgentPolicy, goal: int, all_goals: bool) -> None:
        """Make sure the next-hop rows of ``goal`` (and, if asked, of its closure) exist."""
        wanted = [int(g) for g in policy.goal_closure(goal)] if all_goals else [goal]
        new = [g for g in wanted if g not in self._goal_rows]
        if goal not in new and goal not in self._goal_rows:
            new.insert(0, goal)
        if not new:
            return
        world = self.world
        cells = np.arange(world.size * world.size)
        stacked = _hop_actions(np.stack([world.field_to(g).pred for g in new]), cells, world.size)
        for g in new:
            self._goal_rows[g] = len(self._goal_rows)
        self._hops = stacked if self._hops.size == 0 else np.vstack([self._hops, stacked])
        self._goals = np.fromiter(self._goal_rows, dtype=np.int64, count=len(self._goal_rows))

    def _joint(
        self, policy: XAgentPolicy, origin: int, goal0: int
    ) -> tuple[npt.NDArray[np.float64], tuple[CellDist, ...]]:
        """Action and cell distributions of horizons ``1..H`` over the joint (cell, goal) state.

        The state lives on the square window of radius ``H`` around ``origin`` (no mass leaves it
        in ``H`` steps) with one extra column that swallows moves out of it.
        """
        H, world = self.horizon, self.world
        size, eps = world.size, float(policy.epsilon)
        window = SquareWindow(origin, H, size)
        r0, c0 = divmod(origin, size)
        flat, K, local = window.flat, window.K, window.local
        rlo, clo, width = window.rlo, window.clo, window.width
        wr, wc = np.divmod(np.arange(K), width)

        # Legal moves of each window cell, in action order (the sink K where blocked).
        free = ~world.obstacles.ravel()
        nb = np.full((K, 4), K, dtype=np.int64)
        for a, (dr, dc) in enumerate(MOVES):
            nr, nc = wr + rlo + dr, wc + clo + dc
            ok = (nr >= 0) & (nr < size) & (nc >= 0) & (nc < size)
            ok[ok] &= free[nr[ok] * size + nc[ok]]
            nb[ok, a] = local(nr[ok] * size + nc[ok])
        legal = nb < K
        n_legal = np.maximum(legal.sum(axis=1), 1)
        spread = np.where(legal, eps / n_legal[:, None], 0.0)  # (K, 4)

        may_arrive = abs(r0 - goal0 // size) + abs(c0 - goal0 % size) <= H
        self._fields(policy, goal0, all_goals=may_arrive)
        if may_arrive:
            rows = np.array(
                sorted(self._goal_rows[int(g)] for g in policy.goal_closure(goal0)), dtype=np.int64
            )
        else:
            rows = np.array([self._goal_rows[goal0]], dtype=np.int64)
        goals = self._goals[rows]
        hops = self._hops[rows] if len(rows) < len(self._goals) else self._hops
        goal_col = local(goals)  # (R,)
        row_of = {int(g): i for i, g in enumerate(goals)}
        R = len(rows)
        K1 = K + 1
        start = int(local(np.array([origin]))[0])
        mass = np.zeros((R, K1))
        g0 = row_of[goal0]
        mass[g0, start] = 1.0
        # Only goal0's row holds mass until a first arrival; mass only spreads to neighbours.
        # (An x-agent never stands on its goal: it draws the next one on the step it arrives.)
        spread_all = False
        support = np.array([start])
        rowbase = (np.arange(R) * K1)[:, None]
        probs = np.zeros((H, 4))
        cells: list[CellDist] = []
        for h in range(H):
            act = slice(None) if spread_all else slice(g0, g0 + 1)
            S = support
            m = mass[act, S]  # (rows, cells of the support)
            ha = hops[act][:, flat[S]].astype(np.int64)  # action of each next hop, -1: none
            has = ha >= 0
            hl = nb[S[None, :], np.maximum(ha, 0)]  # the next hop's window cell
            base = rowbase[act]
            greedy = (1.0 - eps) * m
            # A cell with no next hop (cut off from the goal) only moves at random.
            stuck = np.where(has, 0.0, greedy)
            index, weight = [(base + hl)[has]], [greedy[has]]
            probs[h] += np.bincount(ha[has], weights=greedy[has], minlength=4)
            for a in range(4):
                ok = legal[S, a]
                if not ok.any():
                    continue
                cols = S[ok]
                w = m[:, ok] * spread[cols, a] + stuck[:, ok] / n_legal[cols]
                index.append((base + nb[cols, a]).ravel())
                weight.append(w.ravel())
                probs[h, a] += float(w.sum())
            mass = np.bincount(
                np.concatenate(index), weights=np.concatenate(weight), minlength=R * K1
            ).reshape(R, K1)
            support = np.union1d(S, nb[S][legal[S]])
            # The cell distribution before the arrivals: a new goal moves no mass between cells.
            dist = mass[:, support].sum(axis=0)
            spread_all = self._arrive(policy, mass, goals, goal_col, row_of) or spread_all
            cells.append(
                {
                    _cell(int(flat[i]), size): float(p)
                    for i, p in zip(support, dist, strict=True)
                    if p > 0.0
                }
            )
        return probs, tuple(cells)

    def _arrive(
        self,
        policy: XAgentPolicy,
        mass: npt.NDArray[np.float64],
        goals: npt.NDArray[np.int64],
        goal_col: npt.NDArray[np.int64],
        row_of: dict[int, int],
    ) -> bool:
        """Move the mass standing on its goal to the goals the policy may draw next.

        Returns:
            Whether any mass arrived.
        """
        K = mass.shape[1] - 1
        inside = np.flatnonzero(goal_col < K)
        arrived = inside[mass[inside, goal_col[inside]] > 0.0]
        for i in arrived:
            col = int(goal_col[i])
            m = mass[i, col]
            mass[i, col] = 0.0
            if policy.redraw_uniform:  # every other goal of the closure (the default policy)
                share = m / (len(goals) - 1)
                mass[:, col] += share
                mass[i, col] -= share
            else:
                nxt = [row_of[int(g)] for g in policy.next_goals(int(goals[i]))]
                mass[nxt, col] += m / len(nxt)
        return len(arrived) > 0

    def _model_bytes(self) -> int:
        """The next-hop rows it built and their index; the env's policies are borrowed (only
        the tuple that holds them is its own)."""
        held = sys.getsizeof(self._goal_rows) + sys.getsizeof(self._policies)
        return int(self._hops.nbytes + self._goals.nbytes + held)


def _hop_actions(
    hops: npt.NDArray[np.int32], flat: npt.NDArray[np.int64], size: int
) -> npt.NDArray[np.int8]:
    """Action id of each next hop ``flat -> hops`` (``(R, K)``), -1 where there is none."""
    delta = hops.astype(np.int64) - flat[None, :]
    out = np.full(delta.shape, -1, dtype=np.int8)
    out[delta == -size] = 0
    out[delta == -1] = 1
    out[delta == size] = 2
    out[delta == 1] = 3
    out[hops < 0] = -1
    return out


def _cell(flat: int, size: int) -> Cell:
    r, c = divmod(flat, size)
    return (r, c)


def _action(delta: int, size: int) -> int:
    return {-size: 0, -1: 1, size: 2, 1: 3}[delta]


@dataclass
class StationaryConfig(EstimatorSettings):
    """Schema of ``conf/estimator/stationary.yaml``."""

    #: Registry key.
    name: str = "stationary"

    def build(self) -> StationaryEstimator:
        """A :class:`StationaryEstimator`."""
        return self.shared(StationaryEstimator(self.horizon, self.update_every))


@dataclass
class LastActionConfig(EstimatorSettings):
    """Schema of ``conf/estimator/last_action.yaml``."""

    #: Registry key.
    name: str = "last_action"

    def build(self) -> LastActionEstimator:
        """A :class:`LastActionEstimator`."""
        return self.shared(LastActionEstimator(self.horizon, self.update_every))


@dataclass
class OracleConfig(EstimatorSettings):
    """Schema of ``conf/estimator/oracle.yaml``."""

    #: Registry key.
    name: str = "oracle"

    def build(self) -> OracleEstimator:
        """An :class:`OracleEstimator`."""
        return self.shared(OracleEstimator(self.horizon, self.update_every))
