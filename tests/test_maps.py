"""Static maps (sabench.envs.maps) against an independent breadth-first search."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from sabench.envs.maps import GridMap, NextHopField, World, draw_obstacles, draw_world
from sabench.errors import MapGenerationError

STEPS = ((-1, 0), (0, -1), (1, 0), (0, 1))


def oracle(obstacles: np.ndarray, goal: int) -> np.ndarray:
    """Flat distances to flat ``goal`` over free 4-neighbours; -1 unreachable (and obstacles)."""
    size = obstacles.shape[0]
    dist = np.full(size * size, -1, dtype=np.int64)
    dist[goal] = 0
    queue = deque([divmod(goal, size)])
    while queue:
        r, c = queue.popleft()
        for dr, dc in STEPS:
            nr, nc = r + dr, c + dc
            inside = 0 <= nr < size and 0 <= nc < size
            if inside and not obstacles[nr, nc] and dist[nr * size + nc] < 0:
                dist[nr * size + nc] = dist[r * size + c] + 1
                queue.append((nr, nc))
    return dist


def random_maps():
    """~30 (obstacles, goal) pairs over several sizes and densities, walls included."""
    rng = np.random.default_rng(2024)
    cases = []
    for size in (2, 5, 9, 16, 31):
        for density in (0.0, 0.15, 0.3, 0.4, 0.45, 0.55):
            obstacles = rng.random((size, size)) < density
            free = np.flatnonzero(~obstacles.ravel())
            if free.size == 0:
                continue
            cases.append((obstacles, int(rng.choice(free))))
    return cases


MAPS = random_maps()


def test_enough_maps_with_unreachable_cells():
    assert len(MAPS) >= 28
    n_split = sum(
        int(((oracle(o, g) < 0) & ~o.ravel()).any()) for o, g in MAPS
    )  # maps where some free cell cannot reach the goal
    assert n_split >= 5


@pytest.mark.parametrize(("obstacles", "goal"), MAPS)
def test_next_hop_field_matches_the_oracle(obstacles, goal):
    size = obstacles.shape[0]
    grid_map = GridMap(obstacles)
    truth = oracle(obstacles, goal)
    free = np.flatnonzero(~obstacles.ravel())
    np.testing.assert_array_equal(grid_map.free, free)

    # distance(), queried in a random order so memoised chains are reused from the middle
    field = NextHopField.bfs(grid_map, goal)
    order = np.random.default_rng(goal).permutation(free)
    got = np.array([field.distance(int(cell)) for cell in order])
    np.testing.assert_array_equal(got, truth[order])
    # distances(), on a fresh field and on the memoised one
    np.testing.assert_array_equal(NextHopField.bfs(grid_map, goal).distances()[free], truth[free])
    np.testing.assert_array_equal(field.distances()[free], truth[free])
    assert field.goal == goal

    for cell in free.tolist():
        assert field.reachable(cell) == (truth[cell] >= 0)
        if truth[cell] < 0:
            with pytest.raises(ValueError):
                field.next_cell(cell)
            continue
        assert field.next_cell(goal) == goal
        node, steps = cell, 0
        while node != goal:
            nxt = field.next_cell(node)
            action = field.next_action(node)
            r, c = divmod(node, size)
            nr, nc = divmod(nxt, size)
            assert (nr - r, nc - c) == STEPS[action]  # a 4-neighbour, named by its action
            assert not obstacles[nr, nc]
            assert truth[nxt] == truth[node] - 1
            node, steps = nxt, steps + 1
            assert steps <= truth[cell]
        assert steps == truth[cell]


def test_field_to_is_the_bfs_field():
    obstacles = MAPS[10][0]
    goal = MAPS[10][1]
    a = GridMap(obstacles).field_to(goal)
    b = NextHopField.bfs(GridMap(obstacles), goal)
    np.testing.assert_array_equal(a.pred, b.pred)  # ties are broken the same way every time


def test_obstacle_cells_are_not_reachable():
    obstacles = np.zeros((3, 3), dtype=bool)
    obstacles[0, 1] = True
    field = NextHopField.bfs(GridMap(obstacles), 0)
    assert field.distances()[1] == -1
    assert field.distance(1) == -1
    assert not field.reachable(1)


def test_bfs_from_an_obstacle_is_refused():
    obstacles = np.zeros((4, 4), dtype=bool)
    obstacles[1, 2] = True
    with pytest.raises(ValueError, match="obstacle"):
        NextHopField.bfs(GridMap(obstacles), 1 * 4 + 2)


def test_grid_map_blocked_bytes():
    obstacles = np.array([[0, 1, 0], [0, 0, 0], [1, 0, 0]], dtype=bool)
    m = GridMap(obstacles)
    padded = np.frombuffer(m.blocked, dtype=np.uint8).reshape(5, 5)
    expected = np.ones((5, 5), dtype=np.uint8)
    expected[1:-1, 1:-1] = obstacles
    np.testing.assert_array_equal(padded, expected)
    assert m.is_free((0, 0)) and not m.is_free((0, 1)) and not m.is_free((-1, 0))
    assert not m.is_free((0, 3)) and m.is_free((2, 2))


# ------------------------------------------------------------------ draw_world
@pytest.mark.parametrize(
    ("size", "density", "n_agents"), [(6, 0.4, 2), (10, 0.4, 4), (7, 0.4, 3), (15, 0.45, 3)]
)
def test_draw_world_pairs_are_connected(size, density, n_agents):
    n_obstacles = round(density * size * size)
    for seed in range(40):
        world = draw_world(np.random.default_rng(seed), size, density, n_agents)
        obstacles = world.map.obstacles
        assert obstacles.shape == (size, size)
        assert int(obstacles.sum()) == n_obstacles
        assert len(world.starts) == len(world.goals) == len(world.fields) == n_agents
        assert len(set(world.starts)) == n_agents
        for start, goal, field in zip(world.starts, world.goals, world.fields, strict=True):
            assert start != goal
            assert not obstacles.flat[start] and not obstacles.flat[goal]
            assert oracle(obstacles, goal)[start] > 0
            assert field.goal == goal
            assert field.distance(start) == oracle(obstacles, goal)[start]


def test_draw_obstacles_count_and_rounding():
    for size, density in [(5, 0.1), (7, 0.25), (10, 0.4), (4, 0.6), (7, 0.1), (4, 0.0)]:
        grid = draw_obstacles(np.random.default_rng(0), size, density)
        assert grid.shape == (size, size) and grid.dtype == bool
        assert int(grid.sum()) == round(density * size * size)


def test_map_id_identifies_the_world():
    a = draw_world(np.random.default_rng(5), 10, 0.3, 2)
    b = draw_world(np.random.default_rng(5), 10, 0.3, 2)
    assert a.map_id == b.map_id
    np.testing.assert_array_equal(a.map.obstacles, b.map.obstacles)
    assert (a.starts, a.goals) == (b.starts, b.goals)
    # a copy built from the same pieces has the same id
    same = World(GridMap(a.map.obstacles.copy()), a.starts, a.goals, a.fields)
    assert same.map_id == a.map_id
    ids = {draw_world(np.random.default_rng(s), 10, 0.3, 2).map_id for s in range(60)}
    assert len(ids) == 60
    # changing only a start, or only a goal, or only one obstacle changes the id
    free = [int(c) for c in a.map.free if c not in a.starts and c not in a.goals]
    moved = World(a.map, (free[0], a.starts[1]), a.goals, a.fields)
    assert moved.map_id != a.map_id
    regoal = World(a.map, a.starts, (a.goals[0], free[1]), a.fields)
    assert regoal.map_id != a.map_id
    flipped = a.map.obstacles.copy()
    flipped.flat[free[2]] = True
    assert World(GridMap(flipped), a.starts, a.goals, a.fields).map_id != a.map_id
    assert isinstance(a.map_id, str) and len(a.map_id) == 16


def test_draw_world_raises_when_impossible():
    # 2 free cells cannot hold 3 distinct starts and a goal
    with pytest.raises(MapGenerationError, match="obstacle_density"):
        draw_world(np.random.default_rng(0), 2, 0.5, 3)
    # a full wall but one cell: no start/goal pair at all
    with pytest.raises(MapGenerationError):
        draw_world(np.random.default_rng(0), 4, 15 / 16, 1, max_maps=3)
