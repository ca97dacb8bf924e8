"""The o-agent's observation (docs/model.md, "Observation of the o-agent") on hand-built maps."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from sabench.envs.grid import GridWorldEnv
from sabench.envs.sight import bresenham_between


def obs_of(window: list[list[int]] | np.ndarray, d_row: float, d_col: float) -> np.ndarray:
    """The expected observation: the window row-major, then d_rel, as float32."""
    flat = np.asarray(window, dtype=np.float64).ravel()
    return np.concatenate([flat, [d_row, d_col]]).astype(np.float32)


def oracle_window(
    obstacles: np.ndarray, pos: tuple[int, int], radius: int, seen: list[tuple[int, int]]
) -> np.ndarray:
    """An independent window: 1 off the grid, at obstacles and at the given observed x-agents."""
    size = obstacles.shape[0]
    w = 2 * radius + 1
    out = np.zeros((w, w))
    for i in range(w):
        for j in range(w):
            r, c = pos[0] - radius + i, pos[1] - radius + j
            if not (0 <= r < size and 0 <= c < size) or obstacles[r, c] or (r, c) in seen:
                out[i, j] = 1
    return out


def test_place_mirrors_reset(place):
    """The helper rebuilds a drawn world exactly: same observation, same first steps."""
    for seed in range(5):
        drawn = GridWorldEnv(size=9, radius=2, obstacle_density=0.2, n_xagents=2, epsilon=0.0)
        obs0, _ = drawn.reset(seed=seed)
        built = GridWorldEnv(size=9, radius=2, obstacle_density=0.2, n_xagents=2, epsilon=0.0)
        built.reset(seed=seed + 100)
        obs1 = place(
            built,
            drawn.obstacles,
            drawn.agent_pos,
            drawn.goal,
            drawn.xagent_pos,
            drawn.xagent_goals,
        )
        np.testing.assert_array_equal(obs1, obs0)
        assert built.visible_xagents == drawn.visible_xagents
        # x-agents' new goals come from the stream, which differs: stop once one is reached
        for action in (0, 1, 2, 3, 3, 2, 1, 0):
            goals = drawn.xagent_goals
            a = drawn.step(action)
            b = built.step(action)
            np.testing.assert_array_equal(b[0], a[0])
            assert b[1:] == a[1:]
            assert built.xagent_pos == drawn.xagent_pos
            if drawn.xagent_goals != goals:
                break


# ------------------------------------------------------------------ radius 0
def test_radius0_vector_is_own_cell_and_d_rel(make_env, place, grid):
    env = make_env(5, radius=0, epsilon=0.0)
    obs = place(env, grid(".....", ".....", ".....", ".....", "....."), (2, 2), (0, 4), [(2, 3)])
    np.testing.assert_array_equal(obs, obs_of([[0]], -2 / 5, 2 / 5))
    assert obs.shape == (3,)
    assert dict(env.visible_xagents) == {}


def test_radius0_never_observes_a_neighbour_or_cellmate(make_env, place, grid):
    """A row corridor: the x-agent walks onto the o-agent's cell; r = 0 still sees nothing."""
    env = make_env(5, radius=0, epsilon=0.0)
    corridor = grid(".....", "#####", "#####", "#####", "#####")
    # x-agent at (0,3) heading for (0,0); o-agent at (0,1) heading for (0,4).
    obs = place(env, corridor, (0, 1), (0, 4), [(0, 3)], [(0, 0)])
    np.testing.assert_array_equal(obs, obs_of([[0]], 0.0, 3 / 5))
    assert env.visible_xagents == {}
    obs, _, _, _, info = env.step(3)  # both end on (0, 2)
    assert env.agent_pos == (0, 2)
    assert env.xagent_pos == [(0, 2)]
    assert info["collisions"] == ("agent",)
    assert info["observed"] == ()
    np.testing.assert_array_equal(obs, obs_of([[0]], 0.0, 2 / 5))
    obs, _, _, _, info = env.step(1)  # both end on (0, 1) again
    assert env.agent_pos == (0, 1) and env.xagent_pos == [(0, 1)]
    assert info["collisions"] == ("agent",)
    assert info["observed"] == ()
    np.testing.assert_array_equal(obs, obs_of([[0]], 0.0, 3 / 5))


# ------------------------------------------------------------------ borders and obstacles
def test_border_cells_read_one_top_left(make_env, place, grid):
    env = make_env(4, radius=1, n_xagents=0)
    obs = place(env, grid("....", "....", "....", "...."), (0, 0), (3, 3))
    window = [[1, 1, 1], [1, 0, 0], [1, 0, 0]]
    np.testing.assert_array_equal(obs, obs_of(window, 3 / 4, 3 / 4))


def test_border_and_obstacles_bottom_right(make_env, place, grid):
    env = make_env(5, radius=2, n_xagents=0)
    obstacles = grid(".....", ".....", "...#.", ".....", "..#..")
    obs = place(env, obstacles, (4, 4), (0, 0))
    # window rows/cols 0..4 are grid rows/cols 2..6; (2,3) and (4,2) are obstacles
    window = [
        [0, 1, 0, 1, 1],
        [0, 0, 0, 1, 1],
        [1, 0, 0, 1, 1],
        [1, 1, 1, 1, 1],
        [1, 1, 1, 1, 1],
    ]
    np.testing.assert_array_equal(np.asarray(window), oracle_window(obstacles, (4, 4), 2, seen=[]))
    np.testing.assert_array_equal(obs, obs_of(window, -4 / 5, -4 / 5))


def test_radius_larger_than_grid(make_env, place, grid):
    env = make_env(8, radius=12, epsilon=0.0)
    obstacles = np.zeros((8, 8), dtype=bool)
    obstacles[3, 4] = obstacles[6, 1] = True
    obs = place(env, obstacles, (0, 0), (7, 7), [(5, 5)], [(0, 7)])
    assert obs.shape == (25 * 25 + 2,)
    expected = oracle_window(obstacles, (0, 0), 12, seen=[(5, 5)])
    # the grid sits at window rows/cols 12..19; everything else is wall
    assert expected[:12].all() and expected[20:].all()
    assert expected[:, :12].all() and expected[:, 20:].all()
    assert expected[12 + 5, 12 + 5] == 1 and expected[12 + 3, 12 + 4] == 1
    assert expected[12:20, 12:20].sum() == 3
    np.testing.assert_array_equal(obs, obs_of(expected, 7 / 8, 7 / 8))
    assert dict(env.visible_xagents) == {0: (5, 5)}
    assert env.observation_space.contains(obs)


# ------------------------------------------------------------------ line of sight
def test_obstacle_hides_xagent_on_a_row(make_env, place, grid):
    env = make_env(7, radius=3, epsilon=0.0)
    rows = [".......", ".......", ".......", ".#.....", ".......", ".......", "......."]
    # the x-agent's goal (0, 2) is straight up: its only shortest first move is up
    obs = place(env, grid(*rows), (3, 0), (6, 6), [(3, 2)], [(0, 2)])
    window = np.ones((7, 7))
    window[:, 3:] = 0  # cols 0..3 of the grid are window cols 3..6
    window[3, 4] = 1  # the obstacle at (3, 1); the hidden x-agent at window (3, 5) stays 0
    np.testing.assert_array_equal(obs, obs_of(window, 3 / 7, 6 / 7))
    assert env.visible_xagents == {}
    assert env.observed_cells() == {}
    _, _, _, _, info = env.step(0)  # o-agent (2,0); x-agent (2,2): line (2,1) is free
    assert (env.agent_pos, env.xagent_pos) == ((2, 0), [(2, 2)])
    assert info["observed"] == (0,)
    assert dict(env.visible_xagents) == {0: (2, 2)}

    # the same map without the obstacle: the x-agent is seen and its window cell is 1
    env = make_env(7, radius=3, epsilon=0.0)
    obs = place(env, np.zeros((7, 7), bool), (3, 0), (6, 6), [(3, 2)], [(0, 2)])
    window[3, 4] = 0
    window[3, 5] = 1
    np.testing.assert_array_equal(obs, obs_of(window, 3 / 7, 6 / 7))
    assert dict(env.visible_xagents) == {0: (3, 2)}


def test_obstacle_hides_xagent_on_a_diagonal(make_env, place, grid):
    env = make_env(5, radius=2, epsilon=0.0)
    obs = place(env, grid(".....", ".#...", ".....", ".....", "....."), (0, 0), (4, 0), [(2, 2)])
    window = [[1, 1, 1, 1, 1], [1, 1, 1, 1, 1], [1, 1, 0, 0, 0], [1, 1, 0, 1, 0], [1, 1, 0, 0, 0]]
    np.testing.assert_array_equal(obs, obs_of(window, 4 / 5, 0.0))
    assert env.visible_xagents == {}


@pytest.mark.parametrize(
    ("obstacle", "seen"),
    [
        # Bresenham from (0,0) to (1,3) passes (0,1) and (1,2) (no ties on this line).
        ((0, 1), False),
        ((1, 2), False),
        ((1, 1), True),
        ((0, 2), True),
    ],
)
def test_bresenham_line_decides(make_env, place, obstacle, seen):
    env = make_env(5, radius=3, epsilon=0.0)
    obstacles = np.zeros((5, 5), dtype=bool)
    obstacles[obstacle] = True
    obs = place(env, obstacles, (0, 0), (4, 4), [(1, 3)], [(4, 0)])
    expected = oracle_window(obstacles, (0, 0), 3, seen=[(1, 3)] if seen else [])
    np.testing.assert_array_equal(obs, obs_of(expected, 4 / 5, 4 / 5))
    assert dict(env.visible_xagents) == ({0: (1, 3)} if seen else {})


def test_bresenham_matches_a_rounding_oracle():
    """Between (0,0) and (dr,dc): one cell per step of the major axis, the minor coordinate the
    true line's rounded (either neighbour where the line passes exactly half-way)."""
    for dr in range(-9, 10):
        for dc in range(-9, 10):
            n = max(abs(dr), abs(dc))
            got = bresenham_between(dr, dc)
            assert len(got) == max(n - 1, 0), (dr, dc, got)
            for k, (r, c) in enumerate(got, start=1):
                if abs(dc) >= abs(dr):
                    major, minor, exact = c, r, Fraction(dr * k, abs(dc))
                    assert major == k * (1 if dc > 0 else -1)
                else:
                    major, minor, exact = r, c, Fraction(dc * k, abs(dr))
                    assert major == k * (1 if dr > 0 else -1)
                if exact.denominator == 2:
                    assert minor in (exact - Fraction(1, 2), exact + Fraction(1, 2)), (dr, dc)
                else:
                    assert minor == round(exact), (dr, dc, got)


def test_window_edge_inside_vs_outside(make_env, place):
    free = np.zeros((8, 8), dtype=bool)
    env = make_env(8, radius=2, epsilon=0.0)
    for xcell, inside in [((3, 6), False), ((3, 5), True), ((6, 5), False), ((5, 5), True)]:
        obs = place(env, free, (3, 3), (7, 0), [xcell], [(0, 7)])
        window = np.zeros((5, 5))
        if inside:
            window[xcell[0] - 1, xcell[1] - 1] = 1
        np.testing.assert_array_equal(obs, obs_of(window, 4 / 8, -3 / 8))
        assert dict(env.visible_xagents) == ({0: xcell} if inside else {})
    # just outside at (3, 6), then one step later just inside: x-agent walks left along row 3
    obs = place(env, free, (3, 3), (7, 0), [(3, 7)], [(3, 0)])
    assert env.visible_xagents == {}
    obs, _, _, _, info = env.step(2)  # o-agent -> (4, 3); x-agent -> (3, 6): dc = 3, outside
    assert env.xagent_pos == [(3, 6)]
    assert info["observed"] == ()
    np.testing.assert_array_equal(obs, obs_of(np.zeros((5, 5)), 3 / 8, -3 / 8))
    obs, _, _, _, info = env.step(0)  # o-agent -> (3, 3); x-agent -> (3, 5): inside
    assert env.xagent_pos == [(3, 5)]
    assert info["observed"] == (0,)
    window = np.zeros((5, 5))
    window[2, 4] = 1
    np.testing.assert_array_equal(obs, obs_of(window, 4 / 8, -3 / 8))


def test_several_xagents_each_judged(make_env, place, grid):
    env = make_env(6, radius=2, epsilon=0.0)
    obstacles = grid("......", "......", "...#..", "......", "......", "......")
    # seen at (1,1); hidden behind (2,3) at (2,4); out of the window at (5,5)
    obs = place(env, obstacles, (2, 2), (5, 0), [(1, 1), (2, 4), (5, 5)])
    expected = oracle_window(obstacles, (2, 2), 2, seen=[(1, 1)])
    np.testing.assert_array_equal(obs, obs_of(expected, 3 / 6, -2 / 6))
    assert dict(env.visible_xagents) == {0: (1, 1)}


# ------------------------------------------------------------------ d_rel and sizes
@pytest.mark.parametrize(
    ("pos", "goal"), [((0, 0), (6, 6)), ((6, 6), (0, 0)), ((2, 5), (4, 1)), ((3, 3), (3, 4))]
)
def test_d_rel_is_goal_minus_pos_over_size(make_env, place, pos, goal):
    env = make_env(7, radius=1, n_xagents=0)
    obs = place(env, np.zeros((7, 7), dtype=bool), pos, goal)
    expected = np.array([(goal[0] - pos[0]) / 7, (goal[1] - pos[1]) / 7], dtype=np.float32)
    np.testing.assert_array_equal(obs[-2:], expected)
    # and it follows the o-agent
    obs, *_ = env.step(3 if pos[1] < 6 else 1)
    r, c = env.agent_pos
    expected = np.array([(goal[0] - r) / 7, (goal[1] - c) / 7], dtype=np.float32)
    np.testing.assert_array_equal(obs[-2:], expected)


@pytest.mark.parametrize(("size", "radius"), [(8, 0), (8, 1), (8, 3), (8, 7), (8, 12), (15, 3)])
def test_observation_length_and_space(size, radius):
    env = GridWorldEnv(size=size, radius=radius, n_xagents=2, obstacle_density=0.2)
    n = (2 * radius + 1) ** 2 + 2
    assert env.observation_space.shape == (n,)
    assert env.observation_space.dtype == np.float32
    obs, _ = env.reset(seed=3)
    assert obs.shape == (n,) and obs.dtype == np.float32
    assert env.observation_space.contains(obs)
    rng = np.random.default_rng(0)
    for _ in range(60):
        obs, _, terminated, truncated, _ = env.step(int(rng.integers(4)))
        assert obs.shape == (n,) and obs.dtype == np.float32
        assert env.observation_space.contains(obs)
        assert set(np.unique(obs[:-2])) <= {0.0, 1.0}
        if terminated or truncated:
            obs, _ = env.reset()
            assert env.observation_space.contains(obs)
