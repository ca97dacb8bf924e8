"""The estimator interface: what the o-agent believes about an x-agent (docs/model.md, Estimators).

All estimators share one life cycle:

- :meth:`Estimator.reset` per episode, with the static map;
- :meth:`Estimator.observe` once per step with the x-agents observed at that step (possibly
  none); an estimator updates its state for each observed one, recurrently and in O(1) (O(g)
  after ``g`` unseen steps);
- :meth:`Estimator.predict` when the decision flow needs a belief: the distribution of the
  x-agent's cell ``h`` steps after its last observation. Predictions come from a
  :class:`Rollout` of horizons ``1..H`` made at once and refreshed only every ``update_every``
  steps (paper Sec. III-A: predict ``n`` steps, update every ``n``, trading accuracy for compute).

Bad numbers in, no bad numbers out: an observed cell that is not a pair of finite integers inside
the grid raises ``ValueError`` at :meth:`Estimator.observe` (it never reaches a filter).
"""

from __future__ import annotations

import math
import sys
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar, Protocol

import numpy as np
import numpy.typing as npt

from sabench.envs.maps import GridMap
from sabench.estimators.propagation import GridDist, dist_mode
from sabench.percept import Briefing
from sabench.types import MOVES, Cell

if TYPE_CHECKING:
    from sabench.envs.grid import GridWorldEnv

#: A distribution over cells: cell -> probability (sums to 1 over its keys); a dict, or a
#: :class:`~sabench.estimators.propagation.GridDist` over a window of the grid.
CellDist = Mapping[Cell, float]


class Rollout:
    """Predictions for horizons ``1..H`` after the observation at step ``origin_t``.

    Both halves are made on first use, horizon by horizon, so a controller that needs the next
    cell only pays for one: the action distribution of horizon ``h`` comes from ``actions``
    (given whole, or as a function ``next_actions()`` that returns the next row each time it is
    called, for an estimator that feeds its own predictions back), and the cell distribution of
    horizon ``h`` from ``extend(h, previous)`` (or given whole).

    Attributes:
        origin: The last observed cell of the x-agent.
        origin_t: The step of that observation.
        horizon: ``H``.
    """

    __slots__ = ("_actions", "_cells", "_extend", "_next_actions", "horizon", "origin", "origin_t")

    def __init__(
        self,
        origin: Cell,
        origin_t: int,
        action_probs: npt.NDArray[np.float64] | None,
        cells: Sequence[CellDist] = (),
        extend: Callable[[int, CellDist, npt.NDArray[np.float64]], CellDist] | None = None,
        *,
        horizon: int | None = None,
        next_actions: Callable[[], npt.NDArray[np.float64]] | None = None,
    ) -> None:
        self.origin = origin
        self.origin_t = origin_t
        if action_probs is not None:
            self._actions = list(action_probs)
            self.horizon = int(action_probs.shape[0])
            self._next_actions = None
        else:
            if horizon is None or next_actions is None:
                raise ValueError("a rollout needs its action distributions or a way to make them")
            self._actions = []
            self.horizon = horizon
            self._next_actions = next_actions
        self._cells = list(cells)
        self._extend = extend
        if extend is None and len(self._cells) != self.horizon:
            raise ValueError(
                "a rollout needs a cell distribution per horizon or a way to make them"
            )

    @classmethod
    def lazy(cls, track: Track, horizon: int, steps: LazySteps) -> Rollout:
        """A rollout from ``track``'s last sighting whose ``horizon`` horizons ``steps`` makes."""
        return cls(
            track.cell, track.t, None, horizon=horizon, next_actions=steps, extend=steps.cells
        )

    def action_dist(self, h: int) -> npt.NDArray[np.float64]:
        """Predicted distribution of the x-agent's action at horizon ``h`` (``1..H``), ``(4,)``."""
        if not 1 <= h <= self.horizon:
            raise IndexError(f"horizon {h} is outside 1..{self.horizon}")
        actions = self._actions
        while len(actions) < h:
            assert self._next_actions is not None  # checked in __init__
            actions.append(self._next_actions())
        return actions[h - 1]

    @property
    def action_probs(self) -> npt.NDArray[np.float64]:
        """The action distributions of every horizon ``1..H``, ``(H, 4)`` (all made now)."""
        self.action_dist(self.horizon)
        return np.array(self._actions)

    @property
    def actions_made(self) -> int:
        """Horizons whose action distribution is made so far."""
        return len(self._actions)

    @property
    def cells(self) -> tuple[CellDist, ...]:
        """The cell distribution of every horizon ``1..H`` (all made now)."""
        return tuple(self.cell_dist(h) for h in range(1, self.horizon + 1))

    def cell_dist(self, h: int) -> CellDist:
        """Cell distribution ``h`` steps after the observation (``h = 0``: the observed cell)."""
        if h == 0:
            return {self.origin: 1.0}
        if not 1 <= h <= self.horizon:
            raise IndexError(f"horizon {h} is outside 0..{self.horizon}")
        cells = self._cells
        while len(cells) < h:
            assert self._extend is not None  # checked in __init__
            k = len(cells) + 1
            previous = cells[-1] if cells else {self.origin: 1.0}
            cells.append(self._extend(k, previous, self.action_dist(k)))
        return cells[h - 1]

    def mode(self, h: int) -> Cell:
        """The most likely cell at horizon ``h`` (ties: the smallest ``(row, col)``)."""
        return dist_mode(self.cell_dist(h))


class LazySteps(Protocol):
    """What makes a lazy :class:`Rollout`'s horizons, one after another."""

    def __call__(self) -> npt.NDArray[np.float64]:
        """The next horizon's action distribution ``(4,)``."""

    def cells(self, h: int, previous: CellDist, action_probs: npt.NDArray[np.float64]) -> CellDist:
        """Horizon ``h``'s cell distribution, from horizon ``h - 1``'s and ``h``'s actions."""


@dataclass
class Track:
    """What an estimator remembers of one x-agent: its last observations.

    A track survives gaps: a sighting at most :attr:`Estimator.max_gap` unseen steps after the
    previous one continues it; a later one (or the first) starts a new track.

    Attributes:
        cell: Last observed cell.
        t: Step of that observation (the step it was sensed at).
        last_action: The move into :attr:`cell`: between two consecutive sightings, the move
            between them (-1 if not one 4-neighbour step); across ``gap`` unseen steps, the move
            ``m`` if the displacement is ``(gap + 1) * m`` (the x-agent can only have repeated
            it), else -1 (unknown); -1 at the first sighting.
        length: Sightings in the current track (1 = just (re)acquired).
        gap: Unseen steps between the last two sightings (0: consecutive, or a new track).
    """

    cell: Cell
    t: int
    last_action: int = -1
    length: int = 1
    gap: int = 0
    extra: dict[str, object] = field(default_factory=dict)


def move_action(a: Cell, b: Cell, steps: int = 1) -> int:
    """The action id ``m`` with ``b - a = steps * m``, or -1 if there is none.

    With ``steps = 1``: the move ``a -> b``, or -1 if it is not one 4-neighbour step. With
    ``steps = g + 1`` after ``g`` unseen steps: the move the x-agent must have repeated at each
    step (the only path of that displacement in that many steps), or -1.
    """
    dr, dc = b[0] - a[0], b[1] - a[1]
    if steps != 1:
        if dr % steps or dc % steps:
            return -1
        dr, dc = dr // steps, dc // steps
    try:
        return MOVES.index((dr, dc))
    except ValueError:
        return -1


def legal_actions(world: GridMap, cell: Cell) -> list[int]:
    """Action ids that do not lead into a wall or an obstacle from ``cell``."""
    return [a for a, _ in world.legal_moves(cell)]


def propagate(
    world: GridMap, dist: Mapping[Cell, float], action_probs: npt.NDArray[np.float64]
) -> dict[Cell, float]:
    """One step of a cell distribution under an action distribution, as a dict.

    At each cell, the probability of an illegal action is spread over the legal ones in
    proportion to theirs (x-agents never move into walls or obstacles; docs/model.md "x-agents").
    The estimators propagate with :class:`~sabench.estimators.propagation.WindowPropagator`,
    which does the same over an array; this is its reference, cell by cell.
    """
    probs = [float(x) for x in action_probs]
    out: dict[Cell, float] = {}
    for cell, p in dist.items():
        moves = world.legal_moves(cell)
        if not moves:
            out[cell] = out.get(cell, 0.0) + p
            continue
        total = sum(probs[a] for a, _ in moves)
        if total > 0.0:
            scale = p / total
            for a, nxt in moves:
                out[nxt] = out.get(nxt, 0.0) + probs[a] * scale
        else:
            share = p / len(moves)
            for _, nxt in moves:
                out[nxt] = out.get(nxt, 0.0) + share
    return out


def check_cell(world: GridMap, index: int, cell: object) -> Cell:
    """The observed ``cell`` as an int pair inside the grid.

    Raises:
        ValueError: for NaN, infinite, non-integer or out-of-grid values (the guard filterpy's
            update does not have).
    """
    if type(cell) is tuple and len(cell) == 2:
        r, c = cell
        if type(r) is int and type(c) is int and 0 <= r < world.size and 0 <= c < world.size:
            return cell  # what the env hands over: nothing to convert
    try:
        r, c = cell  # type: ignore[misc]
        fr, fc = float(r), float(c)
    except (TypeError, ValueError):
        raise ValueError(
            f"x-agent {index}: observation must be a (row, col) pair (got {cell!r})"
        ) from None
    if not (math.isfinite(fr) and math.isfinite(fc)) or fr != int(fr) or fc != int(fc):
        raise ValueError(
            f"x-agent {index}: observation must be finite integer cells (got {cell!r}); "
            "a NaN or infinite observation is refused, not filtered"
        )
    ri, ci = int(fr), int(fc)
    if not (0 <= ri < world.size and 0 <= ci < world.size):
        raise ValueError(f"x-agent {index}: observed cell {cell!r} is outside the grid")
    return ri, ci


class Estimator(ABC):
    """Base of every estimator; subclasses implement :meth:`_update` and :meth:`_rollout`.

    Args:
        horizon: ``H``, the horizons ``1..H`` of a rollout.
        update_every: Steps between two rollouts of the same x-agent (``n``).

    Attributes:
        max_gap: The most unseen steps between two sightings of one track (default ``H``;
            ``estimator.max_gap``); a sighting after a longer gap starts a new track.
    """

    name: ClassVar[str]
    #: False only for ``none``: then the decision flow never enters its estimating branch.
    active: ClassVar[bool] = True
    #: True if the estimator needs the true world (``oracle``).
    privileged: ClassVar[bool] = False

    def __init__(self, horizon: int = 10, update_every: int = 1) -> None:
        self.horizon = horizon
        self.update_every = update_every
        self.max_gap = horizon
        self.tracks: dict[int, Track] = {}
        self._rollouts: dict[int, tuple[int, Rollout]] = {}
        self._world: GridMap | None = None
        self.calls = 0

    @property
    def world(self) -> GridMap:
        """The static map of the episode."""
        if self._world is None:
            raise RuntimeError("reset() the estimator before using it")
        return self._world

    def reset(self, briefing: Briefing, env: GridWorldEnv | None = None) -> None:
        """Forget everything: a new episode starts on ``briefing``'s map.

        Args:
            briefing: What the o-agent knows before the episode.
            env: The true world, passed only to privileged estimators (the oracle).
        """
        self._world = briefing.map
        self.tracks = {}
        self._rollouts = {}
        self.calls = 0
        self._reset(briefing, env)

    def _reset(self, briefing: Briefing, env: GridWorldEnv | None) -> None:  # noqa: B027
        """Subclass hook of :meth:`reset` (optional, so not abstract)."""

    def observe(self, t: int, visible: Mapping[int, Cell]) -> None:
        """Record step ``t``'s observations (x-agent index -> observed cell).

        A sighting at most :attr:`max_gap` unseen steps after the track's last one continues the
        track (:class:`Track` says what its fields then hold); the estimator folds the unseen
        steps in at :meth:`_update` (``track.gap``).

        Raises:
            ValueError: if an observed cell is NaN, infinite, fractional or off the grid.
        """
        world = self.world
        for index, raw in visible.items():
            cell = check_cell(world, index, raw)
            track = self.tracks.get(index)
            gap = t - track.t - 1 if track is not None else -1
            if track is not None and 0 <= gap <= self.max_gap:
                track.last_action = move_action(track.cell, cell, gap + 1)
                track.length += 1
                track.gap = gap
                track.cell, track.t = cell, t
                new_track = False
            else:
                track = self.tracks[index] = Track(cell, t)
                new_track = True
            self._update(index, track, new_track)

    @abstractmethod
    def _update(self, index: int, track: Track, new_track: bool) -> None:
        """Fold the observation now in ``track`` into the estimator's state.

        O(1) after a consecutive sighting; a continued track's ``track.gap`` unseen steps come
        first (O(gap)).
        """

    @abstractmethod
    def _rollout(self, index: int, track: Track) -> Rollout:
        """Predict horizons ``1..H`` from the state after ``track``'s last observation."""

    def rollout(self, index: int, t: int) -> Rollout | None:
        """The current rollout of x-agent ``index`` at step ``t``, refreshed per ``update_every``.

        A rollout is recomputed when there is none, or when the x-agent was observed after the
        one held was made and ``update_every`` steps have passed since it was made.
        """
        track = self.tracks.get(index)
        if track is None:
            return None
        held = self._rollouts.get(index)
        if held is not None:
            made_at, rollout = held
            fresh = rollout.origin_t == track.t or t - made_at < self.update_every
            if fresh:
                return rollout
        rollout = self._rollout(index, track)
        self.calls += 1
        self._rollouts[index] = (t, rollout)
        return rollout

    def predict(self, index: int, t: int, ahead: int = 0) -> CellDist:
        """Distribution of x-agent ``index``'s cell at step ``t + ahead``.

        Empty if the x-agent was never observed or that step is beyond the rollout's horizon.
        """
        rollout = self.rollout(index, t)
        if rollout is None:
            return {}
        h = t + ahead - rollout.origin_t
        if h < 0 or h > rollout.horizon:
            return {}
        return rollout.cell_dist(h)

    def memory_bytes(self) -> int:
        """Bytes of the state this estimator allocated itself, measured when called.

        Counted: the tracks (each :class:`Track`, its attribute dict, cell tuple and ``extra``
        dict, by ``sys.getsizeof``), the rollouts held (the action distributions made so far,
        ``(4,)`` float64 each by ``nbytes``, with their list; the cell distributions made so far:
        a :class:`~sabench.estimators.propagation.GridDist` by its window's ``nbytes``, a dict by
        ``sys.getsizeof`` plus :data:`CELL_ENTRY_BYTES` per entry; the state a lazy rollout
        keeps to make its next horizons, by its ``held_bytes(estimator)``) and whatever
        :meth:`_model_bytes` adds (weights, per-map arrays, per-track filter states).

        Not counted, because the estimator only borrows them: the briefing's map
        (:attr:`world`, with the legal moves it memoises as it is queried) and the env a
        privileged estimator reads. Array headers (about 100 B each) and Python ints are left out.

        The cost is a few ``sys.getsizeof`` calls per track and per held cell distribution.

        Returns:
            Bytes.
        """
        size = sys.getsizeof
        total = size(self.tracks) + size(self._rollouts)
        for track in self.tracks.values():
            total += size(track) + attr_dict_bytes(track) + size(track.cell) + size(track.extra)
        for held in self._rollouts.values():
            rollout = held[1]
            actions = rollout._actions  # those made so far: counting must not make more
            total += size(held) + size(rollout) + size(actions) + 4 * 8 * len(actions)
            cells = rollout._cells
            total += size(cells) + sum(cell_dist_bytes(d) for d in cells)
            steps = rollout._next_actions
            if steps is not None and hasattr(steps, "held_bytes"):
                total += steps.held_bytes(self)
        return int(total + self._model_bytes())

    def _model_bytes(self) -> int:
        """Bytes a subclass allocates beyond the tracks and rollouts (weights, per-map arrays).

        Returns:
            Bytes (0 here: the base class holds nothing else).
        """
        return 0


def attr_dict_bytes(obj: object) -> int:
    """Bytes of ``obj``'s attribute dict, counted as a plain dict of its entries.

    CPython shares the keys of instances' attribute dicts within a class, so the size
    ``sys.getsizeof`` reports for one depends on which instances the process made before: a
    decision memory that must repeat across processes counts a copy instead.
    """
    return sys.getsizeof(dict(vars(obj)))


def cell_dist_bytes(dist: Mapping[Cell, float]) -> int:
    """Bytes of one cell distribution: a window's array, or a dict with its entries."""
    if isinstance(dist, GridDist):
        return sys.getsizeof(dist) + dist.nbytes
    return sys.getsizeof(dist) + CELL_ENTRY_BYTES * len(dist)


#: Bytes of one entry of a :data:`CellDist` beyond the dict's own table: its ``(row, col)`` key
#: tuple and its float value (CPython, 64-bit: 56 + 24). An upper bound where keys are shared.
CELL_ENTRY_BYTES = sys.getsizeof((0, 0)) + sys.getsizeof(0.0)


class EstimatorConfig(Protocol):
    """What every schema of the ``estimator`` config group provides (a dataclass per option)."""

    #: Registry key (``sabench/estimators/__init__.py``).
    name: str

    def validate(self) -> None:
        """Raise :class:`~sabench.errors.ConfigError` on an out-of-range value."""

    def build(self) -> Estimator:
        """The estimator this config describes."""
