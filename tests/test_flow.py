"""The decision flow: branches, counts, and the shortest-path controller's episodes."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from sabench.controllers import BRANCH_NAMES, DijkstraController, SituationalAgent
from sabench.envs import GridWorldEnv
from sabench.estimators import NoEstimator
from sabench.monitor import EpisodeMonitor
from sabench.runner import EpisodeLabels, run_episode


def _labels(size: int, radius: int, n_xagents: int) -> EpisodeLabels:
    return EpisodeLabels(
        "dijkstra", "none", size, radius, n_xagents, 0.1, 0.1, "epsilon_shortest", 7
    )


def _bfs_length(obstacles: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> int:
    """An independent shortest-path oracle (plain BFS on the bool map)."""
    size = obstacles.shape[0]
    dist = {start: 0}
    queue = deque([start])
    while queue:
        r, c = queue.popleft()
        if (r, c) == goal:
            return dist[(r, c)]
        for dr, dc in ((-1, 0), (0, -1), (1, 0), (0, 1)):
            n = (r + dr, c + dc)
            if 0 <= n[0] < size and 0 <= n[1] < size and not obstacles[n] and n not in dist:
                dist[n] = dist[(r, c)] + 1
                queue.append(n)
    return -1


@pytest.mark.parametrize(("size", "density"), [(8, 0.0), (15, 0.1), (20, 0.3), (40, 0.2)])
def test_dijkstra_without_xagents_takes_exactly_the_shortest_path(
    size: int, density: float
) -> None:
    env = GridWorldEnv(size=size, radius=2, obstacle_density=density, n_xagents=0)
    agent = SituationalAgent(DijkstraController(), NoEstimator(), 7)
    for episode in range(25):
        row = run_episode(env, agent, 3, episode, _labels(size, 2, 0), EpisodeMonitor())
        oracle = _bfs_length(env.obstacles, divmod(env.world.starts[0], env.size), env.goal)
        assert row["success"]
        assert row["steps"] == row["shortest_path"] == oracle
        assert row["detour"] == 0
        assert row["collisions"] == 0
        assert row["steps_shortest"] == row["steps"]


@pytest.mark.parametrize("radius", [0, 1, 3])
def test_dijkstra_with_xagents_length_equals_the_oracle(radius: int) -> None:
    """x-agents never block, so the path length is the static one whatever they do."""
    env = GridWorldEnv(size=15, radius=radius, n_xagents=2)
    agent = SituationalAgent(DijkstraController(), NoEstimator(), 7)
    for episode in range(30):
        row = run_episode(env, agent, 11, episode, _labels(15, radius, 2), EpisodeMonitor())
        assert row["steps"] == _bfs_length(
            env.obstacles, divmod(env.world.starts[0], env.size), env.goal
        )
        assert row["collisions_wall"] == row["collisions_obstacle"] == 0


def test_branch_counts_add_up_and_radius_zero_is_blind() -> None:
    for radius in (0, 2, 5):
        env = GridWorldEnv(size=10, radius=radius, n_xagents=3)
        agent = SituationalAgent(DijkstraController(), NoEstimator(), 7)
        observed = 0
        for episode in range(40):
            row = run_episode(env, agent, 0, episode, _labels(10, radius, 3), EpisodeMonitor())
            counts = [row[f"steps_{b}"] for b in BRANCH_NAMES]
            assert sum(counts) == row["steps"]
            assert row["steps_estimating"] == 0  # estimator none: the branch is never live
            observed += row["steps_observed"]
        if radius == 0:
            assert observed == 0
        else:
            assert observed > 0


class _OtherShortestMove(DijkstraController):
    """Takes a shortest-path move other than the planned one where there is one."""

    name = "other_shortest"

    def act(self, percept, beliefs):  # type: ignore[no-untyped-def, override]
        assert self._path is not None
        size = self._size
        r, c = percept.pos
        here = self._path.distance(r * size + c)
        planned = self._path.next_action(r * size + c)
        for a, (dr, dc) in enumerate(((-1, 0), (0, -1), (1, 0), (0, 1))):
            n = (r + dr, c + dc)
            inside = 0 <= n[0] < size and 0 <= n[1] < size
            if a != planned and inside and self._path.distance(n[0] * size + n[1]) == here - 1:
                return a
        # No other shortest move: now and then a step off the path (or a bump), else the plan.
        return (planned + 1) % 4 if percept.t % 5 == 3 else planned


def test_route_changes_are_moves_that_do_not_shorten_the_distance() -> None:
    """A move along another shortest path is no route change; per success, detour/2..detour."""
    from sabench.estimators import LastActionConfig

    env = GridWorldEnv(size=12, radius=3, n_xagents=3)
    agent = SituationalAgent(_OtherShortestMove(), LastActionConfig().build(), 5)
    labels = _labels(12, 3, 3)
    rows = [run_episode(env, agent, 0, e, labels, EpisodeMonitor()) for e in range(60)]
    done = [r for r in rows if r["success"]]
    assert len(done) > 15
    assert sum(r["steps_observed"] + r["steps_estimating"] for r in done) > 50
    for r in done:
        assert r["detour"] / 2 <= r["route_changes"] <= r["detour"], r
    # Some episodes hand the controller decisions yet need no detour: no route change there.
    assert any(r["detour"] == 0 and r["steps_observed"] + r["steps_estimating"] > 0 for r in done)
