"""Sensing charges exactly what reaches the o-agent (sabench.runner.scan).

Each test here failed on the code before the fix: a late detection was filtered through the
window of the step it arrived at, ``Percept.obs`` was the env's whole window whatever was
scanned, the window filter read the noise-displaced cell, ``fixed`` skipped the filter, and the
line-of-sight cost was only ever compared between two implementations.
"""

from __future__ import annotations

from itertools import pairwise
from types import SimpleNamespace

import numpy as np

from sabench.controllers import DijkstraController, SituationalAgent
from sabench.envs import GridWorldEnv
from sabench.envs.sight import bresenham_between
from sabench.estimators import NoEstimator
from sabench.monitor import EpisodeMonitor
from sabench.runner import EpisodeLabels, run_episode
from sabench.runner.episode import SensingCost
from sabench.sensing import DiamondSensing, FixedSensing, PeriodicSensing, Window


def _labels(env: GridWorldEnv) -> EpisodeLabels:
    return EpisodeLabels(
        "dijkstra", "none", env.size, env.radius, env.n_xagents, 0.1, 0.1, "epsilon_shortest", 7
    )


def _steps(env: GridWorldEnv, sensing, episodes: int, record_percepts: bool = False):
    """Every step's view, the percepts handed to the agent (if asked) and the map, per episode."""
    agent = SituationalAgent(DijkstraController(), NoEstimator(), 7)
    views: list[list] = []
    percepts: list[list] = []
    maps: list[np.ndarray] = []
    act = agent.act

    def recording(percept):
        percepts[-1].append((percept, env.obstacles.copy()))
        return act(percept)

    if record_percepts:
        agent.act = recording  # type: ignore[method-assign]
    for episode in range(episodes):
        views.append([])
        percepts.append([])
        run_episode(
            env,
            agent,
            5,
            episode,
            _labels(env),
            EpisodeMonitor(),
            sensing=sensing,
            on_step=views[-1].append,
        )
        maps.append(env.obstacles.copy())
    return views, percepts, maps


def _in_sight(obstacles: np.ndarray, pos, cell) -> bool:
    dr, dc = cell[0] - pos[0], cell[1] - pos[1]
    return not any(obstacles[pos[0] + r, pos[1] + c] for r, c in bresenham_between(dr, dc))


def test_a_late_detection_passes_through_the_window_of_its_sensing_step() -> None:
    """Periodic k = 2 with a delay of 1: a detection arriving at a paid step was sensed at a
    blind one and is dropped; one arriving at a blind step was sensed in a paid window and is
    delivered (before the fix, every delivered detection had been made on a blind step)."""
    env = GridWorldEnv(size=12, radius=3, n_xagents=6, sensing_delay=1)
    views, _, _ = _steps(env, PeriodicSensing(3, 2), episodes=12)
    delivered = 0
    for steps in views:
        for before, view in pairwise(steps):
            for i in view.seen:
                # Sensed at the step before: in that step's window, by the true cell then.
                x = before.x_before[i]
                assert before.window.contains(x[0] - before.pos[0], x[1] - before.pos[1])
                assert not before.window.blind
                delivered += 1
        assert not steps[0].seen  # nothing sensed before the first step
    assert delivered > 20


def test_obs_holds_only_the_scanned_cells() -> None:
    """Blind steps hand over the static map alone; paid steps mark exactly what is delivered."""
    env = GridWorldEnv(size=10, radius=3, n_xagents=8)
    _, percepts, _ = _steps(env, PeriodicSensing(3, 2), episodes=15, record_percepts=True)
    rad, w = 3, 7
    blind_with_x_near = 0
    for episode in percepts:
        for percept, obstacles in episode:
            r, c = percept.pos
            grid = percept.obs[: w * w].reshape(w, w)
            marks = set()
            for dr in range(-rad, rad + 1):
                for dc in range(-rad, rad + 1):
                    rr, cc = r + dr, c + dc
                    inside = 0 <= rr < env.size and 0 <= cc < env.size
                    static = 1.0 if not inside or obstacles[rr, cc] else 0.0
                    value = grid[dr + rad, dc + rad]
                    if static:
                        assert value == 1.0
                    elif value:
                        marks.add((rr, cc))
            assert marks == set(percept.visible.values())
            if percept.t % 2:
                assert not percept.visible
                blind_with_x_near += 1
    assert blind_with_x_near > 0


def test_the_window_filter_reads_the_true_cell_and_noise_moves_only_the_report() -> None:
    """Every detection displaced (position_noise 1): the x-agents delivered are exactly those
    whose true cell lies in the diamond paid for and in sight, wherever the report lands."""
    env = GridWorldEnv(size=12, radius=3, n_xagents=8, position_noise=1.0)
    views, _, maps = _steps(env, DiamondSensing(3), episodes=12)
    displaced_out = 0
    for steps, obstacles in zip(views, maps, strict=True):
        for view in steps:
            pos = view.pos
            expected = {
                i
                for i, x in enumerate(view.x_before)
                if view.window.contains(x[0] - pos[0], x[1] - pos[1])
                and _in_sight(obstacles, pos, x)
            }
            assert set(view.seen) == expected
            for cell in view.seen.values():
                displaced_out += not view.window.contains(cell[0] - pos[0], cell[1] - pos[1])
    assert displaced_out > 0  # reports outside the window are kept: the noise moved them


def test_fixed_goes_through_the_same_filter() -> None:
    """``fixed`` is a policy like the others (sensing_policy no longer returns None for it),
    and the filter drops nothing of the env's own square."""
    from sabench.runner.calibrated import sensing_policy
    from tests.helpers import tiny_config

    policy = sensing_policy(tiny_config(), None, 2)
    assert isinstance(policy, FixedSensing) and policy.r_max == 2
    env = GridWorldEnv(size=10, radius=2, n_xagents=4, detect_prob=0.8, position_noise=0.2)
    plain, _, _ = _steps(env, None, episodes=6)
    fixed, _, _ = _steps(env, FixedSensing(2), episodes=6)
    assert [[v.seen for v in s] for s in plain] == [[v.seen for v in s] for s in fixed]


def test_line_of_sight_cost_on_a_hand_built_map() -> None:
    """A 5 x 5 map with one obstacle at (2, 2); the o-agent at (2, 0). Lines checked, by hand:
    to (2, 4): (2, 1), then (2, 2), an obstacle, where the scan stops: 2 cells; to (0, 0):
    (1, 0): 1 cell; to (4, 2): the diagonal's middle (3, 1): 1 cell; (0, 4) is outside the
    diamond of radius 4 (Manhattan distance 6): nothing."""
    size = 5
    width = size + 2
    blocked = bytearray(b"\x01" * width * width)
    for r in range(size):
        for c in range(size):
            blocked[(r + 1) * width + c + 1] = 0
    blocked[3 * width + 3] = 1  # (2, 2)
    env = SimpleNamespace(
        size=size,
        grid_map=SimpleNamespace(blocked=bytes(blocked)),
        xagent_pos=[(2, 4), (0, 0), (4, 2), (0, 4)],
    )
    cost = SensingCost(env)  # type: ignore[arg-type]
    cost.add(Window.diamond(4), (2, 0))
    assert cost.los_cells == 4
    assert cost.window_cells == 41 and cost.blind_steps == 0
    cost.add(Window.square(0), (2, 0))
    assert cost.los_cells == 4 and cost.blind_steps == 1
