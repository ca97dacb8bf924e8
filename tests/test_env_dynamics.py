"""Step rules (docs/model.md, "Step" and "x-agents"): collisions, x-agent moves, episode end,
rewards, seeding and pairing."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from sabench.envs.grid import GridWorldEnv
from sabench.envs.xagents import XAGENT_POLICIES
from sabench.types import MOVES

OPEN5 = np.zeros((5, 5), dtype=bool)


def corridor5() -> np.ndarray:
    """Row 0 free, every other cell an obstacle: every agent's shortest path is forced."""
    obstacles = np.ones((5, 5), dtype=bool)
    obstacles[0] = False
    return obstacles


def bfs_dist(obstacles: np.ndarray, goal: tuple[int, int]) -> dict[tuple[int, int], int]:
    size = obstacles.shape[0]
    dist = {goal: 0}
    queue = deque([goal])
    while queue:
        r, c = queue.popleft()
        for dr, dc in MOVES:
            n = (r + dr, c + dc)
            if 0 <= n[0] < size and 0 <= n[1] < size and not obstacles[n] and n not in dist:
                dist[n] = dist[(r, c)] + 1
                queue.append(n)
    return dist


# ------------------------------------------------------------------ collisions
@pytest.mark.parametrize(("pos", "action"), [((0, 2), 0), ((2, 0), 1), ((4, 2), 2), ((2, 4), 3)])
def test_move_off_the_grid_is_a_wall_collision(make_env, place, pos, action):
    env = make_env(5, radius=1, n_xagents=0)
    place(env, OPEN5, pos, (2, 2))
    _, reward, terminated, truncated, info = env.step(action)
    assert info["collisions"] == ("wall",)
    assert env.agent_pos == pos
    assert reward == pytest.approx(-0.1 - 10.0)
    assert (terminated, truncated) == (False, False)


@pytest.mark.parametrize("action", [0, 1, 2, 3])
def test_move_into_an_obstacle_is_an_obstacle_collision(make_env, place, action):
    env = make_env(5, radius=1, n_xagents=0)
    obstacles = OPEN5.copy()
    dr, dc = MOVES[action]
    obstacles[2 + dr, 2 + dc] = True
    place(env, obstacles, (2, 2), (4, 4) if action != 2 else (0, 0))
    _, reward, _, _, info = env.step(action)
    assert info["collisions"] == ("obstacle",)
    assert env.agent_pos == (2, 2)
    assert reward == pytest.approx(-0.1 - 10.0)


def test_free_move_has_no_collision(make_env, place):
    env = make_env(5, radius=1, n_xagents=0)
    place(env, OPEN5, (2, 2), (0, 0))
    for action, cell in [(0, (1, 2)), (1, (1, 1)), (2, (2, 1)), (3, (2, 2))]:
        _, _, _, _, info = env.step(action)
        assert info["collisions"] == ()
        assert env.agent_pos == cell


def test_same_cell_is_an_agent_collision(make_env, place):
    env = make_env(5, radius=1, epsilon=0.0)
    # o-agent (0,1) -> (0,2); x-agent (0,3) heading for (0,0) -> (0,2)
    place(env, corridor5(), (0, 1), (0, 4), [(0, 3)], [(0, 0)])
    _, reward, _, _, info = env.step(3)
    assert env.agent_pos == (0, 2)
    assert env.xagent_pos == [(0, 2)]
    assert info["collisions"] == ("agent",)
    assert reward == pytest.approx(1.0 - 0.1 - 10.0)


def test_swap_is_an_agent_collision(make_env, place):
    env = make_env(5, radius=1, epsilon=0.0)
    # o-agent (0,1) -> (0,2); x-agent (0,2) heading for (0,0) -> (0,1)
    place(env, corridor5(), (0, 1), (0, 4), [(0, 2)], [(0, 0)])
    _, _, _, _, info = env.step(3)
    assert env.agent_pos == (0, 2)
    assert env.xagent_pos == [(0, 1)]
    assert info["collisions"] == ("agent",)


def test_following_is_not_a_collision(make_env, place):
    env = make_env(5, radius=1, epsilon=0.0)
    # o-agent (0,1) -> (0,2); x-agent (0,0) heading for (0,4) -> (0,1), the cell just left
    place(env, corridor5(), (0, 1), (0, 4), [(0, 0)], [(0, 4)])
    _, _, _, _, info = env.step(3)
    assert (env.agent_pos, env.xagent_pos) == ((0, 2), [(0, 1)])
    assert info["collisions"] == ()


def test_xagent_onto_a_blocked_o_agent(make_env, place):
    """The o-agent bumps into the wall and stays; the x-agent walks onto it: two collisions."""
    env = make_env(5, radius=1, epsilon=0.0)
    place(env, corridor5(), (0, 1), (0, 4), [(0, 2)], [(0, 0)])
    _, reward, _, _, info = env.step(0)
    assert (env.agent_pos, env.xagent_pos) == ((0, 1), [(0, 1)])
    assert info["collisions"] == ("wall", "agent")
    assert reward == pytest.approx(-0.1 - 20.0)


def test_one_agent_collision_per_xagent(make_env, place):
    env = make_env(5, radius=1, epsilon=0.0)
    # both x-agents step onto (0,2) while the o-agent hits the wall there
    place(env, corridor5(), (0, 2), (0, 4), [(0, 1), (0, 3)], [(0, 4), (0, 0)])
    _, _, _, _, info = env.step(0)
    assert env.xagent_pos == [(0, 2), (0, 2)]
    assert info["collisions"] == ("wall", "agent", "agent")
    # x-agent 0 heads on right to (0,3), x-agent 1 left to (0,1), where the o-agent steps
    _, _, _, _, info = env.step(1)
    assert env.agent_pos == (0, 1)
    assert env.xagent_pos == [(0, 3), (0, 1)]
    assert info["collisions"] == ("agent",)


# ------------------------------------------------------------------ x-agent moves
def expected_collisions(env, old, action, xbefore, xafter):
    size = env.size
    r, c = old[0] + MOVES[action][0], old[1] + MOVES[action][1]
    kinds = []
    if not (0 <= r < size and 0 <= c < size):
        kinds.append("wall")
        new = old
    elif env.obstacles[r, c]:
        kinds.append("obstacle")
        new = old
    else:
        new = (r, c)
    for before, after in zip(xbefore, xafter, strict=True):
        if after == new or (after == old and before == new):
            kinds.append("agent")
    return new, tuple(kinds)


def check_reset_info(env, info, dist):
    assert set(info) == {"shortest_path", "map_id", "observed"}
    assert info["shortest_path"] == dist[env.agent_pos] > 0
    assert info["map_id"] == env.world.map_id
    assert info["observed"] == tuple(env.visible_xagents)


@pytest.mark.parametrize("policy", sorted(XAGENT_POLICIES))
@pytest.mark.parametrize("epsilon", [0.1, 0.5, 1.0])
def test_random_rollouts_obey_the_rules(policy, epsilon):
    env = GridWorldEnv(
        size=9, radius=2, obstacle_density=0.3, n_xagents=3, epsilon=epsilon, xagent_policy=policy
    )
    rng = np.random.default_rng(7)
    _, info = env.reset(seed=11)
    dist = bfs_dist(env.obstacles, env.goal)
    check_reset_info(env, info, dist)
    n_resets = 0
    for _ in range(3000):
        old, xbefore, d_before = env.agent_pos, env.xagent_pos, dist[env.agent_pos]
        action = int(rng.integers(4))
        _, reward, terminated, truncated, info = env.step(action)
        xafter = env.xagent_pos
        for before, after in zip(xbefore, xafter, strict=True):
            assert 0 <= after[0] < env.size and 0 <= after[1] < env.size
            assert not env.obstacles[after]
            assert abs(after[0] - before[0]) + abs(after[1] - before[1]) == 1  # never stays
        if policy != "random_walk":
            for cell, goal in zip(xafter, env.xagent_goals, strict=True):
                assert cell != goal and not env.obstacles[goal]
        new, kinds = expected_collisions(env, old, action, xbefore, xafter)
        assert env.agent_pos == new
        assert info["collisions"] == kinds
        d_after = dist[new]
        expected = d_before - d_after - 0.1 - 10.0 * len(kinds) + 10.0 * (new == env.goal)
        assert reward == pytest.approx(expected)
        assert terminated == (new == env.goal)
        assert truncated == (not terminated and env.steps == env.max_steps)
        if terminated or truncated:
            _, info = env.reset()
            n_resets += 1
            dist = bfs_dist(env.obstacles, env.goal)
            check_reset_info(env, info, dist)
    assert n_resets >= 20


def test_epsilon0_xagent_walks_a_shortest_path():
    env = GridWorldEnv(size=10, obstacle_density=0.3, n_xagents=2, epsilon=0.0)
    env.reset(seed=5)
    for _ in range(400):
        goals, before = env.xagent_goals, env.xagent_pos
        _, _, terminated, truncated, _ = env.step(0)
        for goal, b, a in zip(goals, before, env.xagent_pos, strict=True):
            dist = bfs_dist(env.obstacles, goal)
            assert dist[a] == dist[b] - 1
        if terminated or truncated:
            env.reset()


@pytest.mark.parametrize(
    ("epsilon", "lo", "hi"), [(0.0, 1.0, 1.0), (0.1, 0.9, 0.99), (1.0, 0.4, 0.6)]
)
def test_epsilon_is_the_share_of_random_moves(epsilon, lo, hi):
    """On an open map a random move gets closer to the goal about half the time."""
    env = GridWorldEnv(size=12, obstacle_density=0.0, n_xagents=2, epsilon=epsilon)
    env.reset(seed=8)
    closer = total = 0
    for _ in range(1500):
        goals, before = env.xagent_goals, env.xagent_pos
        _, _, terminated, truncated, _ = env.step(0)
        for (gr, gc), (br, bc), (ar, ac) in zip(goals, before, env.xagent_pos, strict=True):
            closer += abs(gr - ar) + abs(gc - ac) < abs(gr - br) + abs(gc - bc)
            total += 1
        if terminated or truncated:
            env.reset()
    assert lo <= closer / total <= hi


# ------------------------------------------------------------------ episode end and rewards
def test_reaching_the_goal_terminates(make_env, place):
    env = make_env(4, radius=1, n_xagents=0)
    place(env, np.zeros((4, 4), bool), (0, 0), (0, 2))
    _, reward, terminated, truncated, _ = env.step(3)
    assert (terminated, truncated) == (False, False)
    assert reward == pytest.approx(0.9)
    _, reward, terminated, truncated, _ = env.step(3)
    assert (terminated, truncated) == (True, False)
    assert reward == pytest.approx(1.0 - 0.1 + 10.0)


def test_goal_on_the_last_step_terminates_not_truncates(make_env, place):
    env = make_env(4, radius=1, n_xagents=0, max_steps=1)
    place(env, np.zeros((4, 4), bool), (0, 0), (0, 1))
    _, _, terminated, truncated, _ = env.step(3)
    assert (terminated, truncated) == (True, False)


@pytest.mark.parametrize(("max_steps", "limit"), [(None, 20), (7, 7)])
def test_truncation_at_max_steps(make_env, place, max_steps, limit):
    env = make_env(5, radius=1, n_xagents=0, max_steps=max_steps)
    assert env.max_steps == limit
    place(env, OPEN5, (0, 0), (4, 4))
    for t in range(1, limit + 1):
        _, _, terminated, truncated, _ = env.step(0)  # into the wall, forever
        assert env.steps == t
        assert terminated is False
        assert truncated is (t == limit)


def test_reward_uses_the_static_path_distance(make_env, place, grid):
    """Around an obstacle: moving up increases the Manhattan distance but shortens the path."""
    env = make_env(3, radius=1, n_xagents=0)
    obstacles = grid("...", ".#.", "...")
    for action, expected in [(0, 0.9), (2, 0.9), (1, -10.1), (3, -10.1)]:
        place(env, obstacles, (1, 0), (1, 2))
        _, reward, _, _, _ = env.step(action)
        assert reward == pytest.approx(expected)
    place(env, obstacles, (0, 0), (1, 2))
    _, reward, _, _, _ = env.step(2)  # (0,0) d=3 -> (1,0) d=4
    assert reward == pytest.approx(-1.0 - 0.1)


def test_reward_weights(place):
    env = GridWorldEnv(
        size=5,
        radius=1,
        obstacle_density=0.0,
        epsilon=0.0,
        reward_progress=2.0,
        reward_step=0.5,
        reward_collision=3.0,
        reward_goal=7.0,
    )
    env.reset(seed=0)
    # o-agent (1,3) -> its goal (1,4); x-agent (0,4) heads straight down to (2,4) via (1,4)
    place(env, OPEN5, (1, 3), (1, 4), [(0, 4)], [(2, 4)])
    _, reward, terminated, _, info = env.step(3)
    assert info["collisions"] == ("agent",)
    assert terminated is True
    assert reward == pytest.approx(2.0 * (1 - 0) - 0.5 - 3.0 * 1 + 7.0)


# ------------------------------------------------------------------ seeding and pairing
def rollout(env, seed, actions):
    out = []
    obs, info = env.reset(seed=seed)
    out.append(("reset", obs.tobytes(), info))
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((obs.tobytes(), reward, terminated, truncated, info, env.xagent_pos))
        if terminated or truncated:
            obs, info = env.reset()
            out.append(("reset", obs.tobytes(), info))
    return out


@pytest.mark.parametrize("policy", sorted(XAGENT_POLICIES))
def test_same_seed_same_trajectory(policy):
    actions = np.random.default_rng(3).integers(4, size=400).tolist()
    kw = {"size": 10, "n_xagents": 2, "epsilon": 0.5, "xagent_policy": policy}
    a = rollout(GridWorldEnv(**kw), 42, actions)
    b = rollout(GridWorldEnv(**kw), 42, actions)
    assert a == b
    c = rollout(GridWorldEnv(**kw), 43, actions)
    assert a != c


def xagent_track(env, seed, actions):
    env.reset(seed=seed)
    track = [(env.xagent_pos, env.xagent_goals)]
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        track.append((env.xagent_pos, env.xagent_goals))
        if terminated or truncated:
            break
    return track


@pytest.mark.parametrize("policy", sorted(XAGENT_POLICIES))
def test_xagents_do_not_react_to_the_o_agent(policy):
    kw = {"size": 12, "n_xagents": 3, "epsilon": 0.5, "xagent_policy": policy, "max_steps": 300}
    plans = [
        np.random.default_rng(1).integers(4, size=300).tolist(),
        np.random.default_rng(2).integers(4, size=300).tolist(),
        [0] * 300,
        [3, 1] * 150,
    ]
    for seed in (0, 1, 2):
        tracks = [xagent_track(GridWorldEnv(**kw), seed, plan) for plan in plans]
        n = min(len(t) for t in tracks)
        assert n > 30
        for t in tracks[1:]:
            assert t[:n] == tracks[0][:n]


def test_radius_does_not_change_the_world_or_the_xagents():
    """Comparisons across radii are paired: the same seed gives the same episode."""
    plan = np.random.default_rng(4).integers(4, size=200).tolist()
    for seed in (0, 1):
        runs = []
        for radius in (0, 1, 3, 7, 20):
            env = GridWorldEnv(size=10, radius=radius, n_xagents=2, epsilon=0.3)
            _, info = env.reset(seed=seed)
            runs.append((info["map_id"], info["shortest_path"], xagent_track(env, seed, plan)))
        assert all(run == runs[0] for run in runs[1:])


# ------------------------------------------------------------------ numbers of x-agents
def test_no_xagents():
    env = GridWorldEnv(size=8, radius=3, n_xagents=0)
    _, info = env.reset(seed=1)
    assert env.xagent_pos == [] and env.xagent_goals == []
    assert info["observed"] == ()
    assert len(env.world.starts) == 1
    rng = np.random.default_rng(0)
    for _ in range(200):
        _, _, terminated, truncated, info = env.step(int(rng.integers(4)))
        assert info["observed"] == ()
        assert "agent" not in info["collisions"]
        if terminated or truncated:
            env.reset()


def test_three_xagents():
    env = GridWorldEnv(size=8, radius=3, obstacle_density=0.2, n_xagents=3)
    for seed in range(10):
        env.reset(seed=seed)
        cells = [env.agent_pos, *env.xagent_pos]
        assert len(cells) == 4 and len(set(cells)) == 4
        assert not any(env.obstacles[c] for c in cells)
        assert len(env.xagent_goals) == 3
        for _ in range(20):
            env.step(2)
        assert len(env.xagent_pos) == 3


def test_step_rejects_bad_actions_and_needs_reset():
    env = GridWorldEnv(size=5)
    with pytest.raises(RuntimeError):
        env.step(0)
    env.reset(seed=0)
    for bad in (-1, 4):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)
