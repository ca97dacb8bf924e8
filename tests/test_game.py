"""The game-theoretic controller (paper eq. 9) on hand-built situations."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sabench.controllers import Briefing, GameConfig, GameController, Percept, XAgentBelief
from sabench.envs.maps import GridMap
from sabench.estimators import OracleConfig
from sabench.runner import run_job
from tests.helpers import run_tiny, tiny_config, without_timing


def _controller(
    obstacles: np.ndarray, start: tuple[int, int], goal: tuple[int, int]
) -> GameController:
    world = GridMap(obstacles)
    game = GameController(chi=10.0)
    size = world.size
    game.reset(Briefing(world, start, goal, 3), world.field_to(goal[0] * size + goal[1]))
    return game


def _percept(pos: tuple[int, int]) -> Percept:
    return Percept(0, np.zeros(51, dtype=np.float32), pos, {})


def test_takes_the_shortest_move_when_no_xagent_is_near() -> None:
    game = _controller(np.zeros((5, 5), dtype=bool), (2, 0), (2, 4))
    assert game.act(_percept((2, 0)), []) == 3  # right, along the row
    far = XAgentBelief(0, (0, 4), 0, {(0, 4): 1.0}, {(0, 3): 1.0})
    assert game.act(_percept((2, 0)), [far]) == 3


def test_sidesteps_a_predicted_collision() -> None:
    game = _controller(np.zeros((5, 5), dtype=bool), (2, 1), (2, 4))
    # The x-agent at (2, 3) is predicted to step into (2, 2), the o-agent's next shortest cell.
    belief = XAgentBelief(0, (2, 3), 0, {(2, 3): 1.0}, {(2, 2): 1.0})
    action = game.act(_percept((2, 1)), [belief])
    assert action != 3
    u = game.last_utilities
    assert u[3] == pytest.approx(1.0 - 10.0)  # delta_d = -1 (closer), certain collision
    assert u[action] == max(u)


def test_a_swap_counts_as_a_collision() -> None:
    game = _controller(np.zeros((5, 5), dtype=bool), (2, 1), (2, 4))
    # The x-agent sits on (2, 2) and will move onto the o-agent's cell: moving right swaps.
    belief = XAgentBelief(0, (2, 2), 0, {(2, 2): 1.0}, {(2, 1): 1.0})
    u = game.utilities((2, 1), [belief])
    assert u[3] == pytest.approx(1.0 - 10.0 * 1.0)


def test_walls_count_as_certain_collisions() -> None:
    game = _controller(np.zeros((3, 3), dtype=bool), (0, 0), (2, 2))
    u = game.utilities((0, 0), [])
    assert u[0] == pytest.approx(-10.0)  # up: off the grid, stays, certain collision
    assert u[1] == pytest.approx(-10.0)  # left: off the grid


def test_ties_go_to_the_shortest_path_move() -> None:
    game = _controller(np.zeros((4, 4), dtype=bool), (0, 0), (3, 3))
    # Down and right both gain one step; the field's next hop is the one chosen.
    path_action = game._path.next_action(0)  # type: ignore[union-attr]
    assert game.act(_percept((0, 0)), []) == path_action


def test_radius_zero_makes_game_identical_to_shortest_path(tmp_path: Path) -> None:
    a = run_tiny(tmp_path / "d", radius=0, episodes=15)
    run_job(replace(tiny_config(radius=0, episodes=15), controller=GameConfig()), tmp_path / "g")
    b = pd.read_csv(tmp_path / "g" / "episodes.csv")
    cols = [c for c in without_timing(a).columns if c not in ("controller", "decision_mem_kb")]
    pd.testing.assert_frame_equal(without_timing(a)[cols], without_timing(b)[cols])
    assert (b["steps_shortest"] == b["steps"]).all()


def test_game_avoids_collisions_that_dijkstra_has(tmp_path: Path) -> None:
    base = tiny_config(size=10, radius=3, episodes=60, env={"n_xagents": 3})
    run_job(base, tmp_path / "d")
    run_job(replace(base, controller=GameConfig(), estimator=OracleConfig()), tmp_path / "g")
    d = pd.read_csv(tmp_path / "d" / "episodes.csv")
    g = pd.read_csv(tmp_path / "g" / "episodes.csv")
    assert d["map_id"].tolist() == g["map_id"].tolist()  # paired
    assert d["collisions_agent"].sum() > 0
    assert g["collisions_agent"].sum() < d["collisions_agent"].sum()
    assert (g["route_changes"] > 0).any()
