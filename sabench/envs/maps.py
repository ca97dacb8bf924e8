"""Static maps: obstacle layouts, their movement graph and shortest-path next-hop fields.

Everything here is computed once per map or once per goal, never per step (the step loop of
:class:`sabench.envs.grid.GridWorldEnv` only indexes the arrays built here).

Cells are addressed ``(row, col)`` with row 0 at the top; a *flat* cell is ``row * size + col``.
"""

from __future__ import annotations

import hashlib
import sys
from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from sabench.errors import MapGenerationError
from sabench.types import MOVES, BoolGrid, Cell

if TYPE_CHECKING:
    from scipy.sparse import csr_matrix

#: Predecessor value scipy uses for the root and for unreachable cells.
NO_PRED = -9999
#: Bytes of a Python int object that is not one of CPython's shared small ints (64-bit: 28).
_INT_BYTES = sys.getsizeof(2**20)


@lru_cache(maxsize=64)
def _full_grid_edges(
    size: int,
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int32], npt.NDArray[np.int32]]:
    """Edges of the obstacle-free ``size x size`` grid, grouped by source in action order.

    Returns:
        ``(src, dst, out_degree)``: flat source and target of every edge (shape ``(n_edges,)``) and
        the number of edges leaving each flat cell (shape ``(size**2,)``).
    """
    rows, cols = np.divmod(np.arange(size * size), size)
    dst = np.full((size * size, 4), -1, dtype=np.int64)
    for action, (dr, dc) in enumerate(MOVES):
        nr, nc = rows + dr, cols + dc
        inside = (nr >= 0) & (nr < size) & (nc >= 0) & (nc < size)
        dst[inside, action] = nr[inside] * size + nc[inside]
    valid = dst >= 0
    src = np.repeat(np.arange(size * size), 4).reshape(-1, 4)[valid]
    out = (src, dst[valid].astype(np.int32), valid.sum(axis=1).astype(np.int32))
    for array in out:
        array.setflags(write=False)
    return out


@dataclass(eq=False)
class GridMap:
    """A static map: the obstacles and what is derived from them once.

    Attributes:
        obstacles: Bool array ``(size, size)``, True where a static obstacle stands.
        size: Side length ``L`` of the grid.
        free: Flat indices of the free cells, ascending. Shape ``(n_free,)``.
        obstacle_cells: Flat indices of the obstacles, ascending.
        blocked: Bytes of the map padded by one wall cell on each side, row-major with width
            ``size + 2``; 1 = wall or obstacle. Indexed in the step loop (a ``bytes`` index is
            several times cheaper than a numpy scalar index).
        graph: Directed CSR graph on flat cells with an edge ``u -> v`` for every move out of a
            free cell ``u``; between free cells it is symmetric, obstacles are dead ends.
    """

    obstacles: BoolGrid
    size: int = field(init=False)
    free: npt.NDArray[np.int64] = field(init=False)
    obstacle_cells: npt.NDArray[np.int64] = field(init=False)
    blocked: bytes = field(init=False)
    graph: csr_matrix = field(init=False)

    def __post_init__(self) -> None:
        # scipy.sparse is imported by the first map, not by the package (0.3 s of a CLI's check).
        from scipy.sparse import csr_matrix

        self.obstacles = np.asarray(self.obstacles, dtype=bool)
        if self.obstacles.ndim != 2 or self.obstacles.shape[0] != self.obstacles.shape[1]:
            raise ValueError(
                f"obstacles must be a square 2-D array (got shape {self.obstacles.shape})"
            )
        self.obstacles.setflags(write=False)
        size = self.size = int(self.obstacles.shape[0])
        flat_free = ~self.obstacles.ravel()
        self.free = np.flatnonzero(flat_free)
        self.obstacle_cells = np.flatnonzero(~flat_free)
        padded = np.ones((size + 2, size + 2), dtype=np.uint8)
        padded[1:-1, 1:-1] = self.obstacles
        self.blocked = padded.tobytes()
        # The grid's edges with every edge *out of* an obstacle dropped: a BFS may step into an
        # obstacle but never out of it, so free cells get exactly their obstacle-avoiding
        # distances, and the edge list is a mask of a per-size cached one (no per-map search).
        src, dst, degree = _full_grid_edges(size)
        indices = dst[flat_free[src]]
        indptr = np.zeros(size * size + 1, dtype=np.int32)
        np.cumsum(degree * flat_free, out=indptr[1:])
        # float64 data: scipy's csgraph routines convert anything else on every call.
        data = np.ones(indices.shape[0], dtype=np.float64)
        self.graph = csr_matrix((data, indices, indptr), shape=(size * size, size * size))

    def legal_moves(self, cell: Cell) -> tuple[tuple[int, Cell], ...]:
        """``(action, next cell)`` of each move from ``cell`` onto a free cell (memoised)."""
        cache: dict[Cell, tuple[tuple[int, Cell], ...]] = self.__dict__.setdefault("_legal", {})
        moves = cache.get(cell)
        if moves is None:
            r, c = cell
            moves = cache[cell] = tuple(
                (a, (r + dr, c + dc))
                for a, (dr, dc) in enumerate(MOVES)
                if self.is_free((r + dr, c + dc))
            )
        return moves

    def is_free(self, cell: Cell) -> bool:
        """Whether ``cell`` is inside the grid and not an obstacle."""
        r, c = cell
        return 0 <= r < self.size and 0 <= c < self.size and not self.obstacles[r, c]

    def field_to(self, goal: int) -> NextHopField:
        """The shortest-path next-hop field towards flat cell ``goal`` (one BFS)."""
        return NextHopField.bfs(self, goal)


def _bfs_pred(world: GridMap, goal: int) -> npt.NDArray[np.int32]:
    """scipy's ``breadth_first_order(world.graph, goal, directed=True)`` predecessors.

    Its compiled search is called on the CSR arrays themselves where this scipy has it (the
    public function re-validates and converts the graph on every call: a sixth of its time);
    the same search, so the same predecessors.
    """
    global _BFS_DIRECTED
    if _BFS_DIRECTED is None:
        _BFS_DIRECTED = _bfs_directed()
    graph = world.graph
    n = graph.shape[0]
    if _BFS_DIRECTED and graph.indices.dtype == np.int32 and graph.indptr.dtype == np.int32:
        scratch = world.__dict__.get("_bfs_order")
        if scratch is None:
            scratch = world.__dict__["_bfs_order"] = np.empty(n, dtype=np.int32)
        pred = np.full(n, NO_PRED, dtype=np.int32)
        _BFS_DIRECTED(goal, graph.indices, graph.indptr, scratch, pred)
        return pred
    from scipy.sparse.csgraph import breadth_first_order

    _, pred = breadth_first_order(graph, goal, directed=True, return_predecessors=True)
    return pred


def _bfs_directed() -> Any:
    """scipy's compiled directed BFS (``_breadth_first_directed``), or False if it has none."""
    try:
        from scipy.sparse.csgraph import _traversal
    except ImportError:  # pragma: no cover - a scipy that moved it
        return False
    return getattr(_traversal, "_breadth_first_directed", False)


#: :func:`_bfs_directed`, looked up on the first search (None before it).
_BFS_DIRECTED: Any = None


class NextHopField:
    """Every cell's next hop on a shortest path to one goal, from one breadth-first search.

    The BFS runs outward from the goal, so each cell's predecessor is its neighbour one step
    closer to the goal. Among several such neighbours the one the BFS discovered first wins; the
    BFS expands neighbours in action order (up, left, down, right), so ties are broken in a
    fixed order that depends only on the map and the goal (docs/model.md, "x-agents").

    Distances are filled lazily by walking predecessor chains and memoised, so an agent that
    walks along its path pays O(1) per step after the first query.

    Attributes:
        goal: The flat goal cell.
        pred: Flat next hop of each flat cell, ``NO_PRED`` for the goal and unreachable cells.
        hop: ``pred`` as a memoryview (an index is a Python int; what the step loops read).
    """

    __slots__ = ("_dist", "goal", "hop", "pred", "size")

    def __init__(self, goal: int, pred: npt.NDArray[np.int32], size: int) -> None:
        self.goal = goal
        self.pred = pred
        # An index of the memoryview costs a fifth of a numpy scalar's index and its int().
        self.hop = memoryview(pred)
        self.size = size
        # A dict, not a list of size**2: most fields (x-agents' goals) never answer a distance.
        self._dist: dict[int, int] = {goal: 0}

    @classmethod
    def bfs(cls, world: GridMap, goal: int) -> NextHopField:
        """Run the BFS from ``goal`` on ``world``'s movement graph."""
        if world.obstacles.flat[goal]:
            raise ValueError(f"goal {divmod(goal, world.size)} is an obstacle")
        pred = _bfs_pred(world, goal)
        # The graph lets the search step into obstacles (never out of them); undo that so an
        # obstacle reads as unreachable like any cell without a path.
        pred[world.obstacle_cells] = NO_PRED
        return cls(goal, pred, world.size)

    def reachable(self, cell: int) -> bool:
        """Whether flat ``cell`` has a static path to the goal."""
        return cell == self.goal or self.pred[cell] >= 0

    def next_cell(self, cell: int) -> int:
        """Flat next cell on the shortest path from flat ``cell``; ``cell`` itself at the goal.

        Raises:
            ValueError: if ``cell`` cannot reach the goal.
        """
        if cell == self.goal:
            return cell
        nxt = int(self.pred[cell])
        if nxt < 0:
            raise ValueError(f"cell {divmod(cell, self.size)} cannot reach the goal")
        return nxt

    def next_action(self, cell: int) -> int:
        """Action id (0 up, 1 left, 2 down, 3 right) of the shortest-path move from ``cell``.

        At the goal there is no move; 0 is returned (the caller stops before asking).
        """
        delta = self.next_cell(cell) - cell
        if delta == -self.size:
            return 0
        if delta == -1:
            return 1
        if delta == self.size:
            return 2
        if delta == 1:
            return 3
        return 0

    def distance(self, cell: int) -> int:
        """Shortest-path length in steps from flat ``cell`` to the goal, ``-1`` if unreachable."""
        dist = self._dist
        known = dist.get(cell)
        if known is not None:
            return known
        hop = self.hop
        chain = []
        node = cell
        while node not in dist:
            chain.append(node)
            node = hop[node]
            if node < 0:
                for member in chain:
                    dist[member] = -1
                return -1
        base = dist[node]
        if base < 0:
            for member in chain:
                dist[member] = -1
            return -1
        for offset, member in enumerate(reversed(chain), start=1):
            dist[member] = base + offset
        return dist[cell]

    def distances(self) -> npt.NDArray[np.int64]:
        """Distances of every flat cell as an array ``(size**2,)``, ``-1`` where unreachable.

        Vectorised pointer jumping over the predecessor tree: O(log path length) numpy passes.
        """
        anc = self.pred.astype(np.int64)
        has_pred = anc >= 0
        dist = has_pred.astype(np.int64)
        anc[~has_pred] = self.goal  # the goal (distance 0) absorbs the root and the unreachable
        while not np.all(anc == self.goal):
            dist = dist + dist[anc]
            anc = anc[anc]
        out = np.where(has_pred, dist, -1)
        out[self.goal] = 0
        return out

    def nbytes(self) -> int:
        """Memory held by this field in bytes, measured when called.

        The predecessor array ``(size**2,)`` int32 by ``nbytes``, the memoised distances' dict by
        ``sys.getsizeof`` (its table) plus one int object per key (28 B: an upper bound, since
        CPython shares the ints below 257); the values are mostly such small shared ints.
        """
        return int(self.pred.nbytes + sys.getsizeof(self._dist) + _INT_BYTES * len(self._dist))


class UniformStream:
    """Uniform draws in [0, 1) from a generator, buffered so one draw costs a list index.

    Args:
        rng: The generator; nothing else may draw from it, so the stream stays a pure function of
            its seed.
        block: Draws fetched at a time.
    """

    __slots__ = ("_block", "_buf", "_i", "_rng")

    def __init__(self, rng: np.random.Generator, block: int = 2048) -> None:
        self._rng = rng
        self._block = block
        self._buf: list[float] = []
        self._i = 0

    def __call__(self) -> float:
        i = self._i
        buf = self._buf
        if i >= len(buf):
            buf = self._buf = self._rng.random(self._block).tolist()
            i = 0
        self._i = i + 1
        return buf[i]

    def refill(self) -> list[float]:
        """Fetch the next block of draws and start it (what a call does at a block's end): the
        buffer, for a loop that reads it itself and keeps the position in :attr:`pos`."""
        self._buf = self._rng.random(self._block).tolist()
        self._i = 0
        return self._buf

    @property
    def buffer(self) -> list[float]:
        """The current block of draws (read up to :attr:`pos`)."""
        return self._buf

    @property
    def pos(self) -> int:
        """Draws of the current block taken so far."""
        return self._i

    @pos.setter
    def pos(self, i: int) -> None:
        self._i = i

    def index(self, n: int) -> int:
        """A uniform integer in ``[0, n)``."""
        return min(int(self() * n), n - 1)


def draw_obstacles(rng: np.random.Generator, size: int, density: float) -> BoolGrid:
    """A ``(size, size)`` bool map with ``round(density * size**2)`` obstacles at random cells."""
    n_cells = size * size
    n_obs = round(density * n_cells)
    grid = np.zeros(n_cells, dtype=bool)
    if n_obs:
        grid[rng.choice(n_cells, n_obs, replace=False, shuffle=False)] = True
    return grid.reshape(size, size)


@dataclass(frozen=True)
class World:
    """A drawn world: the map, every agent's start and goal, and the goals' next-hop fields.

    Agent 0 is the o-agent, agents ``1..n`` the x-agents.
    """

    map: GridMap
    starts: tuple[int, ...]
    goals: tuple[int, ...]
    fields: tuple[NextHopField, ...]

    @property
    def map_id(self) -> str:
        """A short hash of obstacles, starts and goals: equal ids mean the same world."""
        h = hashlib.blake2b(digest_size=8)
        h.update(np.int64(self.map.size).tobytes())
        h.update(np.packbits(self.map.obstacles).tobytes())
        h.update(np.asarray(self.starts + self.goals, dtype=np.int64).tobytes())
        return h.hexdigest()


def draw_world(
    rng: np.random.Generator,
    size: int,
    density: float,
    n_agents: int,
    *,
    max_pair_tries: int = 200,
    max_maps: int = 50,
) -> World:
    """Draw a map, then a start and a goal per agent with a static path between them.

    Obstacles are drawn first and starts and goals among the free cells, so no obstacle is ever on
    a start or a goal. Starts are distinct; a goal differs from its own start. A start/goal pair
    with no static path is discarded and both are drawn again (paper, Sec. II); a map on which no
    pair can be found in ``max_pair_tries`` is drawn again.

    Raises:
        MapGenerationError: if ``max_maps`` maps in a row admit no valid pairs.
    """
    for _ in range(max_maps):
        world = GridMap(draw_obstacles(rng, size, density))
        free = world.free
        n_free = free.shape[0]
        if n_free < n_agents + 1:
            continue
        starts: list[int] = []
        goals: list[int] = []
        fields: list[NextHopField] = []
        ok = True
        for _agent in range(n_agents):
            for _try in range(max_pair_tries):
                goal = int(free[rng.integers(n_free)])
                start = int(free[rng.integers(n_free)])
                if start == goal or start in starts:
                    continue
                path = world.field_to(goal)
                if path.reachable(start):
                    starts.append(start)
                    goals.append(goal)
                    fields.append(path)
                    break
            else:
                ok = False
                break
        if ok:
            return World(world, tuple(starts), tuple(goals), tuple(fields))
    raise MapGenerationError(
        f"no map with reachable start/goal pairs for {n_agents} agents in {max_maps} tries "
        f"(size={size}, obstacle_density={density}); lower obstacle_density or n_xagents"
    )
