"""Many o-agents among the x-agents: the world of :class:`~sabench.envs.GridWorldEnv`, m-to-n.

:class:`TeamGridWorld` is the simulation behind ``env.n_oagents > 1`` in the runner and behind
:func:`sabench.parallel_env` (the PettingZoo interface, :mod:`sabench.envs.parallel`). Its rules
are those of the single-agent env, applied to each o-agent, plus the o-agents' meetings:

- o-agent ``0`` is the single-agent env's o-agent; the x-agents are the same. Episode ``i`` is the
  same world (map, starts, goals, x-agent paths) for every number of o-agents: the extra
  o-agents' starts and goals are drawn after every other draw of the episode, from a child
  stream of their own (:func:`draw_extra_oagents`).
- Every active o-agent moves at once with the x-agents. A move off the grid or into an obstacle
  leaves it in place (a ``wall`` or ``obstacle`` collision). After all moves an o-agent meeting an
  x-agent (same cell or swap) has an ``agent`` collision per x-agent, and two o-agents meeting
  each other have an ``oagent`` collision each. Nobody blocks anybody.
- An o-agent sees every other agent (x-agents and the other active o-agents) inside its
  ``(2r+1) x (2r+1)`` window with a Bresenham line of sight free of obstacles. Percept indices:
  x-agent ``i`` is ``i``, o-agent ``j`` is ``n_xagents + j``.
- An o-agent that reaches its goal leaves the grid: it no longer moves, blocks, collides or is
  seen. The episode ends when every o-agent has arrived or at the step limit.

Imperfect sensors (``detect_prob``, ``position_noise``, ``sensing_delay``) are the single-agent
env's only; this world senses perfectly.

Cost: with fewer than :attr:`TeamGridWorld.vector_observe_min` (40) o-agents the step and the
observation go agent by agent in Python; from 40 the observation, and from
:attr:`TeamGridWorld.vector_step_min` (96) the step too, work on numpy arrays of every agent
(or every pair of o-agent and agent) at once. Both ways give the same episodes seed for seed.
``python -m sabench.bench.pogema`` times the world against POGEMA.
"""

from __future__ import annotations

import copy
import functools
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from gymnasium.utils import seeding
from numpy.lib.stride_tricks import sliding_window_view

from sabench.envs.grid import check_env_args, check_stay_action
from sabench.envs.maps import GridMap, MapGenerationError, NextHopField, World, draw_world
from sabench.envs.meetings import check_conflicts, oagent_meetings
from sabench.envs.sight import sight_offsets
from sabench.envs.xagents import XAgentPolicy, move_xagents, spawn_xagents
from sabench.errors import ConfigError
from sabench.types import MOVES, MOVES_WITH_STAY, Cell

#: Collision kinds of an o-agent among many: the single-agent env's and ``oagent``.
TEAM_COLLISION_KINDS: tuple[str, ...] = ("agent", "obstacle", "wall", "oagent")

#: Action id -> (d_row, d_col): a dict, so that an id outside 0..3 is a KeyError, not an index.
_DELTAS: dict[int, Cell] = dict(enumerate(MOVES))
#: With ``stay_action``: the four moves and 4 = stay.
_DELTAS_STAY: dict[int, Cell] = dict(enumerate(MOVES_WITH_STAY))

#: A blocked move's collision by what blocked it (the padded map's 1 obstacle, 2 off the grid).
_BUMPED: tuple[tuple[str, ...], ...] = ((), ("obstacle",), ("wall",))

#: Tries per extra o-agent to draw a start and a goal with a static path between them.
EXTRA_TRIES = 1000


def check_team_args(n_oagents: int, size: int, obstacle_density: float, n_xagents: int) -> None:
    """Raise :class:`ConfigError` on a bad ``n_oagents`` or too few free cells for everyone.

    Every agent needs a start of its own and each o-agent a goal apart from its start, so the
    free cells must number at least ``n_xagents + n_oagents + 1``.
    """
    if isinstance(n_oagents, bool) or not isinstance(n_oagents, int | np.integer):
        raise ConfigError(f"'n_oagents' must be an integer (got {n_oagents!r})")
    if n_oagents < 1:
        raise ConfigError(f"'n_oagents' must be >= 1 (got {n_oagents})")
    n_free = size * size - round(obstacle_density * size * size)
    need = n_xagents + n_oagents + 1
    if n_free < need:
        raise ConfigError(
            f"'n_oagents'={n_oagents} with n_xagents={n_xagents}: {n_xagents + n_oagents} agents' "
            f"starts and a goal need {need} free cells, but obstacle_density={obstacle_density} "
            f"leaves {n_free} on a {size}x{size} grid; lower n_oagents or raise 'size'"
        )


def draw_extra_oagents(
    world: World, rng: np.random.Generator, count: int
) -> tuple[tuple[int, ...], tuple[int, ...], tuple[NextHopField, ...]]:
    """Starts, goals and goal fields of ``count`` o-agents beyond the world's one, from ``rng``.

    o-agent ``k`` (1-based among the extras) takes the first draw that has a start no agent
    holds, a goal no other o-agent has, a goal apart from its start and a static path between
    them; the draws of o-agent ``k`` do not depend on ``count``, so the first ``m' - 1`` extras
    of ``m`` o-agents are those of ``m'``.

    Raises:
        MapGenerationError: if one of them finds no such pair in :data:`EXTRA_TRIES` draws.
    """
    grid: GridMap = world.map
    free = grid.free
    n_free = int(free.shape[0])
    taken = set(world.starts)
    o_goals = {world.goals[0]}
    starts: list[int] = []
    goals: list[int] = []
    fields: list[NextHopField] = []
    for k in range(count):
        for _ in range(EXTRA_TRIES):
            start = int(free[rng.integers(n_free)])
            goal = int(free[rng.integers(n_free)])
            if start == goal or start in taken or goal in o_goals:
                continue
            field = grid.field_to(goal)
            if field.reachable(start):
                break
        else:
            raise MapGenerationError(
                f"no start and goal with a static path for o-agent {k + 1} in {EXTRA_TRIES} "
                f"draws (size={grid.size}); lower n_oagents or obstacle_density"
            )
        taken.add(start)
        o_goals.add(goal)
        starts.append(start)
        goals.append(goal)
        fields.append(field)
    return tuple(starts), tuple(goals), tuple(fields)


class TeamGridWorld:
    """``n_oagents`` o-agents crossing one grid among ``n_xagents`` x-agents (module docstring).

    Positions are flat cells ``row * size + col`` inside; the properties give ``(row, col)``.
    The observation of each o-agent is the single-agent env's: the ``(2r+1) x (2r+1)`` window
    (1: wall, obstacle or an agent it sees) followed by its goal offset divided by ``size``.

    Args:
        size, radius, obstacle_density, n_xagents, epsilon, max_steps, xagent_policy: As
            :class:`~sabench.envs.GridWorldEnv`.
        n_oagents: Number of o-agents (>= 1).
        reward_progress, reward_step, reward_collision, reward_goal: Each o-agent's reward, as
            the single-agent env's (an ``oagent`` collision costs ``reward_collision`` too).
        stay_action: Each o-agent may also take 4 = stay (keep its cell), as in the
            single-agent env; False: four moves.
        oagent_conflicts: When two o-agents collide: ``meet`` (when they come together) or
            ``every_step`` (:mod:`sabench.envs.meetings`).

    Raises:
        ConfigError: if an argument is out of range (before anything is built).
    """

    #: From this many o-agents on, :meth:`observe` works on numpy arrays of every pair of
    #: o-agent and agent at once, and from ``vector_step_min`` on :meth:`step` on arrays of
    #: every mover; below, agent by agent in Python, which costs less for a few agents (a numpy
    #: call has a fixed cost of a microsecond or so). Both ways give the same episodes. Read at
    #: construction.
    vector_observe_min: ClassVar[int] = 40
    vector_step_min: ClassVar[int] = 96

    def __init__(
        self,
        size: int = 15,
        radius: int = 3,
        obstacle_density: float = 0.1,
        n_xagents: int = 1,
        n_oagents: int = 1,
        epsilon: float = 0.1,
        max_steps: int | None = None,
        xagent_policy: str = "epsilon_shortest",
        reward_progress: float = 1.0,
        reward_step: float = 0.1,
        reward_collision: float = 10.0,
        reward_goal: float = 10.0,
        stay_action: bool = False,
        oagent_conflicts: str = "meet",
    ) -> None:
        check_env_args(size, radius, obstacle_density, n_xagents, epsilon, max_steps, xagent_policy)
        check_team_args(n_oagents, size, obstacle_density, n_xagents)
        check_stay_action(stay_action)
        check_conflicts(oagent_conflicts)
        self.oagent_conflicts = oagent_conflicts
        self.stay_action = stay_action
        self._deltas = _DELTAS_STAY if stay_action else _DELTAS
        self.size = int(size)
        self.radius = int(radius)
        self.obstacle_density = float(obstacle_density)
        self.n_xagents = int(n_xagents)
        self.n_oagents = int(n_oagents)
        self.epsilon = float(epsilon)
        self.max_steps = int(max_steps) if max_steps is not None else 4 * self.size
        self.xagent_policy = xagent_policy
        self.rewards = (
            float(reward_progress),
            float(reward_step),
            float(reward_collision),
            float(reward_goal),
        )
        w = 2 * self.radius + 1
        self.window = w
        self.obs_len = w * w + 2
        self._rng: np.random.Generator | None = None
        self._world: World | None = None
        self._xpolicies: list[XAgentPolicy] = []
        self._x: list[int] = []
        self._o: list[int] = []
        self._starts: tuple[int, ...] = ()
        self._goals: tuple[int, ...] = ()
        self._fields: tuple[NextHopField, ...] = ()
        self._dist: list[int] = []
        self._active: list[bool] = []
        self._t = 0
        self._blocked = b""
        self._occ = np.zeros(0, dtype=np.float32)
        self._occ_windows = self._occ
        # numpy mirrors of the lists above for the vectorised step and observation (sync() and
        # step() keep them): the o-agents' flat cells, their cells on the padded map, their
        # goals; the x-agents' flat cells; the padded map as bools.
        self._oa = np.zeros(0, dtype=np.intp)
        self._opad = self._oa
        self._goal_arr = self._oa
        self._xa = self._oa
        self._blk = np.zeros(0, dtype=bool)
        moves = MOVES_WITH_STAY if stay_action else MOVES
        # Per action id: its flat offset on the grid and on the padded map (row width size + 2).
        self._move_flat = np.array([dr * self.size + dc for dr, dc in moves], dtype=np.intp)
        self._move_pad = np.array([dr * (self.size + 2) + dc for dr, dc in moves], dtype=np.intp)
        # Action -> its row in those arrays: the keys of the delta table, so that exactly the
        # actions the table takes are taken (a dict: an id outside them is a KeyError).
        self._action_row = {a: a for a in self._deltas}
        # Action -> (its offset on the padded map, on the grid): the loop's table (a dict, too).
        self._step_of = {
            a: (dr * (self.size + 2) + dc, dr * self.size + dc)
            for a, (dr, dc) in self._deltas.items()
        }
        self._kinds: dict[int, tuple[str, ...]] = {}  # collision code -> kinds
        # The loop's padded cells of the o-agents (row width size + 2) and the padded map as
        # bytes (0 free, 1 obstacle, 2 off the grid).
        self._op: list[int] = []
        self._place_bytes = b""
        self._goal_rc = (self._oa, self._oa)
        self._movers: list[int] = []
        self._mv = self._oa
        self._dist_arr = self._oa
        # A collision code's base: above any count of x-agents or o-agents met in one step.
        self._code_base = self.n_xagents + 2 * self.n_oagents + 1
        # Flat offsets of the window's cells in the padded occupancy grid, row-major.
        pw = self.size + 2 * self.radius
        rows, cols = np.divmod(np.arange(w * w), w)
        self._win = (rows * pw + cols).astype(np.intp)
        self._pw = pw
        # Per flat cell: the flat index of its window's corner in the padded grid.
        cell_rows, cell_cols = np.divmod(np.arange(self.size * self.size), self.size)
        self._cell_rc = (cell_rows, cell_cols)
        self._corner_of = (cell_rows * pw + cell_cols).astype(np.intp)
        # Difference of two cells' corners (padded layout) + _wc_zero -> the window cell the
        # second is in, seen from the first (-1: outside the window).
        span = (self.size - 1) * (pw + 1)
        self._wc_zero = span
        self._corner_wc = self._corner_of + span
        self._window_cell = np.full(2 * span + 1, -1, dtype=np.intp)
        for dr in range(-self.radius, self.radius + 1):
            for dc in range(-self.radius, self.radius + 1):
                if abs(dr) < self.size and abs(dc) < self.size:
                    self._window_cell[span + dr * pw + dc] = (
                        (dr + self.radius) * w + dc + self.radius
                    )
        self._vector = self.n_oagents >= self.vector_step_min
        self._vector_observe = self._vector or self.n_oagents >= self.vector_observe_min
        n_cells = self.size * self.size
        # Per padded cell (row width size + 2): 1 on the frame off the grid; with the map's
        # obstacles added at reset, 0 free, 1 obstacle, 2 off the grid.
        frame = np.ones((self.size + 2, self.size + 2), dtype=np.intp)
        frame[1:-1, 1:-1] = 0
        self._frame = frame.ravel()
        self._place = self._frame
        # Its distances to each o-agent's goal asked so far this episode (-2: not yet).
        self._dist_seen = np.full((self.n_oagents if self._vector else 0) * n_cells, -2, np.intp)
        # The loop's table of goal offsets per o-agent and cell (the vectorised step computes
        # them for the o-agents' cells alone).
        cells = 0 if self._vector_observe else self.size * self.size
        self._drel_of = np.zeros((self.n_oagents, cells, 2), dtype=np.float32)
        self._karange = np.arange(self.n_oagents)
        # The loop's observation rows as one gather from the occupancy grid and the goal offsets
        # laid end to end (``_obs_src``, made at sync): per cell the row's indices (shared by
        # every world of this size and radius, below :data:`OBS_TABLE_MAX` entries), plus per
        # o-agent the start of its goal offsets.
        self._obs_at = _obs_index_table(self.size, self.radius) if cells else None
        self._obs_koff = np.zeros((self.n_oagents, self.obs_len), dtype=np.intp)
        self._obs_koff[:, w * w :] = (2 * cells * self._karange)[:, None]
        self._obs_src = np.zeros(0, dtype=np.float32)
        self._sight = _sight_table(self.radius, self.size + 2)
        # Per window cell: the flat offsets (padded map) of the cells on its line of sight.
        self._sight_lists = [
            sight_offsets(dr, dc, self.size + 2)
            for dr in range(-self.radius, self.radius + 1)
            for dc in range(-self.radius, self.radius + 1)
        ]
        self._sight_word = np.uint32 if self._sight.shape[1] == 4 else np.uint64
        # Percept indices: x-agent i is i, o-agent j is n_xagents + j.
        self._ids_all = np.arange(self.n_xagents + self.n_oagents, dtype=np.intp)

    # ----------------------------------------------------------------- read-only state
    @property
    def world(self) -> World:
        """The drawn world (map, o-agent 0 and the x-agents' starts, goals and fields)."""
        if self._world is None:
            raise RuntimeError("call reset() before reading the world")
        return self._world

    @property
    def grid_map(self) -> GridMap:
        """The static map of the current episode."""
        return self.world.map

    @property
    def obstacles(self) -> Any:
        """Bool array ``(size, size)``, True at static obstacles (read-only)."""
        return self.world.map.obstacles

    @property
    def steps(self) -> int:
        """Steps taken in the current episode."""
        return self._t

    @property
    def active(self) -> tuple[bool, ...]:
        """Per o-agent: still on the grid (not yet arrived)."""
        return tuple(self._active)

    @property
    def oagent_pos(self) -> list[Cell]:
        """Every o-agent's cell ``(row, col)`` (an arrived one: its goal)."""
        return [divmod(c, self.size) for c in self._o]

    @property
    def oagent_goals(self) -> list[Cell]:
        """Every o-agent's goal ``(row, col)``."""
        return [divmod(g, self.size) for g in self._goals]

    @property
    def goal_fields(self) -> tuple[NextHopField, ...]:
        """Every o-agent's shortest-path field to its goal on the static map."""
        return self._fields

    @property
    def xagent_pos(self) -> list[Cell]:
        """Cells ``(row, col)`` of the x-agents, in index order (a copy)."""
        return [divmod(c, self.size) for c in self._x]

    @property
    def xagent_goals(self) -> list[Cell]:
        """Current goals of the x-agents."""
        return [divmod(p.goal, self.size) for p in self._xpolicies]

    @property
    def xagent_policies(self) -> tuple[XAgentPolicy, ...]:
        """The x-agents' policy objects (what ``oracle`` may read)."""
        return tuple(self._xpolicies)

    def agent_cells(self) -> list[Cell | None]:
        """Every agent's cell by percept index: the x-agents, then the o-agents (None: an
        o-agent that has arrived and left the grid)."""
        size = self.size
        cells: list[Cell | None] = [divmod(c, size) for c in self._x]
        for c, on in zip(self._o, self._active, strict=True):
            cells.append(divmod(c, size) if on else None)
        return cells

    def shortest_paths(self) -> list[int]:
        """Each o-agent's static shortest-path length start -> goal."""
        return [f.distance(s) for f, s in zip(self._fields, self._starts, strict=True)]

    # ----------------------------------------------------------------- simulation
    def reset(self, seed: int | None = None) -> None:
        """Draw a new world. ``seed`` fixes everything; None continues the last seed's stream."""
        if seed is not None or self._rng is None:
            self._rng, _ = seeding.np_random(seed)
        rng = self._rng
        world = draw_world(rng, self.size, self.obstacle_density, self.n_xagents + 1)
        # As GridWorldEnv.reset: the x-agents' one stream is drawn from the episode's generator
        # right after the world.
        self._xpolicies = spawn_xagents(world, rng, self.xagent_policy, self.epsilon)
        # The extra o-agents' child stream, seeded by the episode's next draw, peeked at on a copy:
        # the episode's stream (so the next unseeded reset) stays GridWorldEnv.reset's.
        child = np.random.default_rng(copy.deepcopy(rng).integers(2**63))
        starts, goals, fields = draw_extra_oagents(world, child, self.n_oagents - 1)
        self._world = world
        size = self.size
        self._x = list(world.starts[1:])
        self._starts = (world.starts[0], *starts)
        self._o = list(self._starts)
        self._goals = (world.goals[0], *goals)
        self._fields = (world.fields[0], *fields)
        self._dist = [f.distance(s) for f, s in zip(self._fields, self._o, strict=True)]
        self._active = [True] * self.n_oagents
        self._t = 0
        self._blocked = world.map.blocked
        blocked = np.frombuffer(self._blocked, dtype=np.uint8)
        self._blk = blocked.astype(bool)
        self._place = blocked + self._frame
        self._place_bytes = self._place.astype(np.uint8).tobytes()
        self._xa = np.array(self._x, dtype=np.intp)
        pad = self.radius
        occ = np.ones((size + 2 * pad, size + 2 * pad), dtype=np.float32)
        occ[pad : pad + size, pad : pad + size] = world.map.obstacles
        self._occ = occ.ravel()
        # Every cell's window as a view (no copy): (size, size, 2r + 1, 2r + 1).
        self._occ_windows = sliding_window_view(occ, (2 * pad + 1, 2 * pad + 1))
        self.sync()

    def sync(self) -> None:
        """Recompute what :meth:`step` and :meth:`observe` read from the o-agents' cells, goals,
        fields and distances (``_o``, ``_goals``, ``_fields``, ``_dist``).

        :meth:`step` keeps it up to date itself; this also makes each o-agent's table of goal
        offsets (below :attr:`vector_observe_min`) or clears the distances asked (from
        :attr:`vector_step_min`). Call it after placing o-agents or goals by hand (tests do).
        """
        size = self.size
        self._oa = np.array(self._o, dtype=np.intp)
        rows, cols = np.divmod(self._oa, size)
        self._opad = (rows + 1) * (size + 2) + cols + 1
        self._op = self._opad.tolist()
        self._goal_arr = np.array(self._goals, dtype=np.intp)
        goal_rows, goal_cols = self._goal_rc = np.divmod(self._goal_arr, size)
        self._set_movers()
        if self._vector:
            self._dist_arr = np.array(self._dist, dtype=np.intp)
            self._dist_seen.fill(-2)
        if self._vector_observe:
            return
        cell_rows, cell_cols = self._cell_rc
        # Each o-agent's goal offset / size from every cell (as float64, then float32: the
        # single-agent env's rounding).
        self._drel_of[:, :, 0] = (goal_rows[:, None] - cell_rows[None, :]) / size
        self._drel_of[:, :, 1] = (goal_cols[:, None] - cell_cols[None, :]) / size
        self._obs_src = np.concatenate((self._occ, self._drel_of.ravel()))

    def step(
        self, actions: Sequence[int | None]
    ) -> tuple[list[float], list[tuple[str, ...]], list[bool], bool]:
        """Move every agent once.

        Args:
            actions: One per o-agent (0 up, 1 left, 2 down, 3 right; 4 stay with
                ``stay_action``); an arrived o-agent's entry is ignored (None is fine).

        Returns:
            Per o-agent its reward and its collisions of the step (0 and ``()`` for one that had
            arrived before), per o-agent whether it arrived at this step, and whether the step
            limit was reached.
        """
        if self._world is None:
            raise RuntimeError("call reset() before step()")
        if self._t >= self.max_steps or not self._movers:
            raise RuntimeError("the episode has ended (every o-agent arrived, or the step limit)")
        if len(actions) != self.n_oagents:
            raise ValueError(f"{len(actions)} actions for {self.n_oagents} o-agents")
        if self._vector:
            return self._step_vector(actions)
        return self._step_loop(actions)

    def _step_loop(
        self, actions: Sequence[int | None]
    ) -> tuple[list[float], list[tuple[str, ...]], list[bool], bool]:
        """:meth:`step` agent by agent (fewer than :attr:`vector_step_min` o-agents)."""
        m = self.n_oagents
        active = self._active
        movers = self._movers
        table = self._step_of
        try:  # every action is checked before anyone moves: a bad one leaves the world as it was
            steps = [table[actions[k]] for k in movers]  # type: ignore[index]
        except (KeyError, TypeError):
            k = next(k for k in movers if actions[k] not in table)
            last = ", 3 right or 4 stay" if self.stay_action else " or 3 right"
            raise ValueError(
                f"o-agent {k}'s action must be 0 up, 1 left, 2 down{last} (got {actions[k]!r})"
            ) from None
        # A move is one look-up of the padded map (0 free, 1 obstacle, 2 off the grid).
        place = self._place_bytes
        bumped = _BUMPED
        pads = self._op
        o = self._o
        old = o[:]
        collisions: list[tuple[str, ...]] = [()] * m
        for k, (dp, df) in zip(movers, steps):  # noqa: B905 - equal lengths by construction
            p = pads[k] + dp
            what = place[p]
            if what:
                collisions[k] = bumped[what]
            else:
                pads[k] = p
                o[k] += df
        # The movers by cell (a list only where some share one: rare among few o-agents).
        at1 = dict(zip([o[k] for k in movers], movers))  # noqa: B905
        at: dict[int, list[int]] | None = None
        if len(at1) < len(movers):
            at = {}
            for k in movers:
                cell = o[k]
                if cell in at:
                    at[cell].append(k)
                else:
                    at[cell] = [k]
        x = self._x
        before_x = x[:]
        move_xagents(self._xpolicies, x)
        near = at1.keys()
        if near.isdisjoint(x) and near.isdisjoint(before_x):
            before_x = ()  # no x-agent on a mover's cell before or after: none met
        for before, moved in zip(before_x, x):  # noqa: B905 - one per x-agent
            if at is None:
                hit = at1.get(moved)
                swap = at1.get(before)
                if hit is None and swap is None:
                    continue
                if swap is not None and old[swap] == moved and swap != hit:
                    if hit is None:
                        collisions[swap] += ("agent",)
                    else:
                        for k in sorted((hit, swap)):
                            collisions[k] += ("agent",)
                else:
                    if hit is not None:
                        collisions[hit] += ("agent",)
                continue
            hits = at.get(moved)
            swaps = at.get(before)
            if hits is None and swaps is None:
                continue
            met = set(hits or ())
            for k in swaps or ():
                if old[k] == moved:
                    met.add(k)
            for k in sorted(met):
                collisions[k] += ("agent",)
        if len(movers) > 1 and (
            at is not None or not at1.keys().isdisjoint([old[k] for k in movers if o[k] != old[k]])
        ):  # some o-agents share a cell or swapped: who met whom (sabench.envs.meetings)
            if at is None:
                at = {cell: [k] for cell, k in at1.items()}
            for k, met in oagent_meetings(movers, o, old, at, self.oagent_conflicts).items():
                collisions[k] += ("oagent",) * met
        self._t += 1
        truncated = self._t >= self.max_steps
        w_prog, w_step, w_col, w_goal = self.rewards
        rewards = [0.0] * m
        arrived = [False] * m
        dist, fields, goals = self._dist, self._fields, self._goals
        for k in movers:
            d_before = dist[k]
            cell = o[k]
            if cell == old[k]:  # it stayed: its distance too
                d_after = d_before
            else:
                d_after = fields[k]._dist.get(cell)  # the field's memo; distance() fills it
                if d_after is None:
                    d_after = fields[k].distance(cell)
                dist[k] = d_after
            reward = w_prog * (d_before - d_after) - w_step - w_col * len(collisions[k])
            if cell == goals[k]:
                reward += w_goal
                arrived[k] = True
                active[k] = False  # it leaves the grid
            rewards[k] = reward
        if self._vector_observe:  # what the vectorised observe reads
            self._oa = np.array(o, dtype=np.intp)
            self._xa = np.array(x, dtype=np.intp)
        if any(arrived):
            self._set_movers()
        return rewards, collisions, arrived, truncated

    def _step_vector(
        self, actions: Sequence[int | None]
    ) -> tuple[list[float], list[tuple[str, ...]], list[bool], bool]:
        """:meth:`step` over every mover at once (numpy)."""
        m = self.n_oagents
        active = self._active
        movers = self._movers
        row_of = self._action_row
        try:  # every action is checked before anyone moves: a bad one leaves the world as it was
            rows = [row_of[actions[k]] for k in movers]  # type: ignore[index]
        except (KeyError, TypeError):
            k = next(k for k in movers if actions[k] not in row_of)
            last = ", 3 right or 4 stay" if self.stay_action else " or 3 right"
            raise ValueError(
                f"o-agent {k}'s action must be 0 up, 1 left, 2 down{last} (got {actions[k]!r})"
            ) from None
        mv = self._mv
        # The movers' moves, all at once: a move off the grid or into an obstacle leaves the
        # o-agent where it was (the padded map is blocked all around, so one look-up says both).
        a = np.array(rows, dtype=np.intp)
        old = self._oa[mv]
        pad = self._opad[mv] + self._move_pad[a]
        place = self._place[pad]
        go = place == 0
        new = old + self._move_flat[a] * go
        self._oa[mv] = new
        self._opad[mv] = np.where(go, pad, pad - self._move_pad[a])
        # The x-agents move (each policy draws from the one stream, in index order).
        x = self._x
        before = self._xa
        for i, policy in enumerate(self._xpolicies):
            x[i] = policy.move(x[i])
        after = np.array(x, dtype=np.intp)
        self._xa = after
        # Collisions per mover: 0 none, 1 obstacle, 2 wall (off the grid); the x-agents met
        # (same cell or swap: an x-agent counts once); the o-agents met.
        n_col = (~go).astype(np.intp)
        K = self._code_base
        code = place * (K * K)
        if len(after):
            met_x = (after[:, None] == new) | ((before[:, None] == new) & (after[:, None] == old))
            x_met = met_x.sum(axis=0)
            n_col += x_met
            code += x_met * K
        if len(movers) > 1:
            o_met = self._oagents_met(new, old, go, a)
            if o_met is not None:
                n_col += o_met
                code += o_met
        self._o = o = self._oa.tolist()
        collisions: list[tuple[str, ...]] = [()] * m
        hit = np.flatnonzero(code)
        if len(hit):
            kinds = self._kinds
            for j, c in zip(hit.tolist(), code[hit].tolist()):  # noqa: B905 - equal lengths
                kind = kinds.get(c)
                if kind is None:
                    place_k, rest = divmod(c, K * K)
                    base = ((), ("obstacle",), ("wall",))[place_k]
                    kind = kinds[c] = base + ("agent",) * (rest // K) + ("oagent",) * (rest % K)
                collisions[movers[j]] = kind
        self._t += 1
        truncated = self._t >= self.max_steps
        w_prog, w_step, w_col, w_goal = self.rewards
        # Distances to the goals: this episode's table of those asked already (-2: not yet),
        # the rest from each goal's field (its memo, or a walk up its next hops).
        d_before = self._dist_arr[mv]
        at = self._mv_rows + new
        seen_d = self._dist_seen
        d_after = seen_d[at]
        ask = np.flatnonzero(d_after == -2)
        if len(ask):
            fields = self._fields
            asked = [fields[movers[j]].distance(o[movers[j]]) for j in ask.tolist()]
            d_after[ask] = asked
            seen_d[at[ask]] = asked
        self._dist_arr[mv] = d_after
        self._dist = self._dist_arr.tolist()
        # Each mover's reward, in the single-agent env's float64 operations and order.
        reward = w_prog * (d_before - d_after) - w_step - w_col * n_col
        at_goal = new == self._goal_arr[mv]
        rewards = [0.0] * m
        arrived = [False] * m
        if at_goal.any():
            reward[at_goal] += w_goal
            for j in np.flatnonzero(at_goal).tolist():
                k = movers[j]
                arrived[k] = True
                active[k] = False  # it leaves the grid
            self._set_movers()
        for k, value in zip(movers, reward.tolist()):  # noqa: B905 - one reward per mover
            rewards[k] = value
        return rewards, collisions, arrived, truncated

    def _oagents_met(
        self, new: np.ndarray, old: np.ndarray, go: np.ndarray, a: np.ndarray
    ) -> np.ndarray | None:
        """Per mover, the o-agents it met at this step (:mod:`sabench.envs.meetings`' rules);
        None if nobody met.

        A mover's step is its new cell and its direction (its action, or stay if it did not
        move): two movers on one new cell came from one old cell exactly when their directions
        are equal, and j swapped with k exactly when j is on k's old cell with the opposite
        direction. So two counts, of movers per cell and per (cell, direction), say it all.
        """
        cells = self.size * self.size
        way = np.where(go, a, 4)  # 0 up, 1 left, 2 down, 3 right, 4 stayed
        per_cell = np.bincount(new, minlength=cells)
        per_step = np.bincount(new * 5 + way, minlength=5 * cells)
        if self.oagent_conflicts == "every_step":
            met = per_cell[new] - 1  # k itself
        else:  # meet: not those that came from k's old cell (they share its direction)
            met = per_cell[new] - per_step[new * 5 + way]
        back = old * 5 + (way + 2) % 4
        met += np.where(way < 4, per_step[back], 0)
        return met if met.any() else None

    @staticmethod
    @functools.lru_cache(maxsize=256)
    def _self_pairs(n_movers: int, n_xagents: int) -> np.ndarray:
        """Flat indices, in the ``(movers, x-agents + movers)`` table of looker and agent pairs,
        of each mover's pair with itself."""
        rank = np.arange(n_movers, dtype=np.intp)
        return rank * (n_xagents + n_movers) + n_xagents + rank

    def _set_movers(self) -> None:
        """The o-agents on the grid: a list, an index array, and their rows' starts in the
        flat table of distances."""
        self._movers = [k for k, on in enumerate(self._active) if on]
        self._mv = np.array(self._movers, dtype=np.intp)
        self._mv_rows = self._mv * (self.size * self.size)

    def observe(self, also: Sequence[int] = ()) -> tuple[np.ndarray, list[dict[int, Cell] | None]]:
        """Every o-agent's observation and the agents it sees now (``also``: arrived o-agents
        that look once more, from their goal, while nobody sees them: their last observation).

        Returns:
            An array ``(n_oagents, (2r+1)**2 + 2)`` (an arrived o-agent's row is that of its last
            cell) and per o-agent the agents it sees, percept index -> cell (None for an arrived
            one).
        """
        if self._vector_observe:
            return self._observe_vector(also)
        return self._observe_loop(also)

    def _observe_loop(self, also: Sequence[int]) -> tuple[np.ndarray, list[dict[int, Cell] | None]]:
        """:meth:`observe` looker by looker (fewer than :attr:`vector_observe_min` o-agents)."""
        rad = self.radius
        m = self.n_oagents
        cells_now = np.array(self._o, dtype=np.intp)
        if self._obs_at is not None:
            at = self._obs_at[cells_now]
        else:
            at = _obs_index_rows(self.size, self.radius, cells_now)
        look_corners = at[:, 0]  # the window's first cell (its goal-offset start is 0)
        at += self._obs_koff
        obs = self._obs_src.take(at)
        active = self._active
        looks = [a or k in also for k, a in enumerate(active)] if also else active
        seen: list[dict[int, Cell] | None] = [{} if a else None for a in looks]
        if rad == 0:
            return obs, seen
        size, n = self.size, self.n_xagents
        # Every agent that can be seen (the x-agents, then the active o-agents: ascending
        # percept index) against every o-agent that looks: one table look-up of the offsets
        # of their windows' corners says which pairs are within a window, and where.
        movers = self._movers
        o = self._o
        if len(movers) == m:
            flat_list = self._x + o
            ids: Sequence[int] = range(n + m)
        else:
            flat_list = self._x + [o[k] for k in movers]
            ids = [*range(n), *(n + k for k in movers)]
        lookers = [k for k in range(m) if looks[k]] if also else movers
        if not lookers:
            return obs, seen
        to = self._corner_wc[np.array(flat_list, dtype=np.intp)]
        if len(lookers) < m:
            look_corners = look_corners[lookers]
        wc = self._window_cell[to - look_corners[:, None]].ravel()
        cols = len(flat_list)
        if lookers is movers:
            # Each looker finds itself (agent n + its rank among the movers): not a hit.
            wc[self._self_pairs(len(movers), n)] = -1
        hits = np.flatnonzero(wc >= 0)
        if not len(hits):
            return obs, seen
        blocked = self._blocked
        sight = self._sight_lists
        width = size + 2
        for at_pair, cell in zip(hits.tolist(), wc.take(hits).tolist()):  # noqa: B905
            li, aj = divmod(at_pair, cols)
            k = lookers[li]
            i = ids[aj]
            if i == n + k:
                continue
            r, c = divmod(o[k], size)
            here = (r + 1) * width + c + 1
            for off in sight[cell]:
                if blocked[here + off]:
                    break
            else:
                seen[k][i] = divmod(flat_list[aj], size)  # type: ignore[index]
                obs[k, cell] = 1.0
        return obs, seen

    def _observe_vector(
        self, also: Sequence[int]
    ) -> tuple[np.ndarray, list[dict[int, Cell] | None]]:
        """:meth:`observe` over every pair of looker and agent at once (numpy)."""
        rad, w, size = self.radius, self.window, self.size
        m = self.n_oagents
        ww = w * w
        obs = np.empty((m, self.obs_len), dtype=np.float32)
        o_flat = self._oa
        rows_now, cols_now = np.divmod(o_flat, size)
        obs[:, :ww].reshape(m, w, w)[...] = self._occ_windows[rows_now, cols_now]
        # goal offset / size as float64, then float32 (the single-agent env's rounding)
        goal_rows, goal_cols = self._goal_rc
        obs[:, ww] = (goal_rows - rows_now) / size
        obs[:, ww + 1] = (goal_cols - cols_now) / size
        active = self._active
        looks = [a or k in also for k, a in enumerate(active)]
        seen: list[dict[int, Cell] | None] = [{} if a else None for a in looks]
        if rad == 0:
            return obs, seen
        n = self.n_xagents
        # Every agent that can be seen (the x-agents, then the active o-agents: ascending
        # percept index) against every o-agent that looks, all pairs at once.
        movers = self._movers
        lookers = [k for k in range(m) if looks[k]] if also else movers
        if not lookers:
            return obs, seen
        if len(movers) == m:
            ids = self._ids_all
            flat = np.concatenate((self._xa, o_flat))
        else:
            ids = np.concatenate((self._ids_all[:n], self._mv + n))
            flat = np.concatenate((self._xa, o_flat[self._mv]))
        look = np.array(lookers, dtype=np.intp) if len(lookers) < m else self._karange
        # Offsets in the window's padded layout say at once whether a pair is within the
        # window and which window cell it is (-1: outside).
        to = self._corner_of[flat] + self._wc_zero
        cells = self._window_cell[to - self._corner_of[o_flat[look]][:, None]].ravel()
        pairs = np.flatnonzero(cells >= 0)
        li, aj = np.divmod(pairs, len(flat))
        not_me = ids[aj] != look[li] + n
        li, aj, pairs = li[not_me], aj[not_me], pairs[not_me]
        if not len(li):
            return obs, seen
        # The line of sight of each pair: free unless a cell strictly between the two
        # (Bresenham, sabench.envs.sight) is a wall or an obstacle; the cells' bools are read
        # as whole words (the table's rows are padded to a word).
        cell = cells[pairs]
        here = (rows_now[look[li]] + 1) * (size + 2) + cols_now[look[li]] + 1
        on_line = self._blk[here[:, None] + self._sight[cell]].view(self._sight_word)
        clear = ~on_line.any(axis=1)
        li, aj, cell = li[clear], aj[clear], cell[clear]
        k_of = look[li]
        obs[k_of, cell] = 1.0
        # Pairs come by looker, then by percept index: each dict is in index order.
        r, c = np.divmod(flat[aj], size)
        for k, i, rr, cc in zip(  # noqa: B905 - equal lengths by construction
            k_of.tolist(), ids[aj].tolist(), r.tolist(), c.tolist()
        ):
            seen[k][i] = (rr, cc)  # type: ignore[index]
        return obs, seen


#: The most entries (cells x observation length) of the loop's table of observation indices
#: (:func:`_obs_index_table`, 8 bytes each: 4 MB on 64 x 64 with radius 5); above it, the rows
#: are computed at each observation.
OBS_TABLE_MAX = 1 << 22


def _obs_index_rows(size: int, radius: int, cells: np.ndarray) -> np.ndarray:
    """Per flat cell of ``cells``: the indices, in the occupancy grid (padded by ``radius``)
    followed by one o-agent's goal offsets (two per cell), of the observation from there: its
    window row-major, then its goal offset. ``(len(cells), (2r+1)**2 + 2)`` intp."""
    w = 2 * radius + 1
    pw = size + 2 * radius
    rows, cols = np.divmod(np.asarray(cells, dtype=np.intp), size)
    win_r, win_c = np.divmod(np.arange(w * w), w)
    out = np.empty((len(rows), w * w + 2), dtype=np.intp)
    out[:, : w * w] = (rows * pw + cols)[:, None] + (win_r * pw + win_c)
    out[:, w * w] = pw * pw + 2 * np.asarray(cells, dtype=np.intp)
    out[:, w * w + 1] = out[:, w * w] + 1
    return out


@functools.lru_cache(maxsize=8)
def _obs_index_table(size: int, radius: int) -> np.ndarray | None:
    """:func:`_obs_index_rows` of every cell, read-only (None above :data:`OBS_TABLE_MAX`)."""
    w = 2 * radius + 1
    if size * size * (w * w + 2) > OBS_TABLE_MAX:
        return None
    table = _obs_index_rows(size, radius, np.arange(size * size))
    table.setflags(write=False)
    return table


def _sight_table(radius: int, width: int) -> np.ndarray:
    """Per window cell ``(dr + r) * (2r + 1) + dc + r``: the flat offsets (row width ``width``)
    of the cells strictly between the centre and it (:func:`sight_offsets`), padded with 0 (the
    observer's own cell, always free) to one length, ``max(r - 1, 1)`` rounded up to 4 or to a
    multiple of 8 (their bools read as 4- or 8-byte words): ``(window cells, length)``."""
    w = 2 * radius + 1
    longest = max(radius - 1, 1)
    table = np.zeros((w * w, 4 if longest <= 4 else -(-longest // 8) * 8), dtype=np.intp)
    for dr in range(-radius, radius + 1):
        for dc in range(-radius, radius + 1):
            offsets = sight_offsets(dr, dc, width)
            table[(dr + radius) * w + dc + radius, : len(offsets)] = offsets
    return table


def parallel_env(**kwargs: Any) -> Any:
    """:func:`sabench.parallel_env`, in PettingZoo's module layout (``env``, ``raw_env`` too)."""
    import sabench  # the package: sabench.envs.parallel imports this module

    return sabench.parallel_env(**kwargs)


def env(**kwargs: Any) -> Any:
    """The AEC env: ``parallel_to_aec`` of :func:`parallel_env` (in ``OrderEnforcingWrapper``)."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(parallel_env(**kwargs))


raw_env = env
