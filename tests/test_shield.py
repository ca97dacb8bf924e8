"""The risk budget (``controller.max_risk``): risky moves excluded, forced steps counted, for
the game controller, the shortest path and the DQN; off by default."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sabench.controllers import (
    Briefing,
    DijkstraConfig,
    DQNConfig,
    GameConfig,
    Percept,
    XAgentBelief,
)
from sabench.controllers.dijkstra import DijkstraController
from sabench.controllers.dqn import DQNController, NumpyQNet
from sabench.controllers.game import GameController
from sabench.controllers.shield import RiskShield, collision_probs
from sabench.envs.maps import GridMap
from sabench.errors import ConfigError
from sabench.preflight import preflight
from sabench.report.collect import with_added_columns
from tests.helpers import run_tiny

OPEN = GridMap(np.zeros((10, 10), dtype=bool))
START, GOAL = (5, 2), (5, 9)
#: An x-agent ahead of the o-agent: 15% likely to step into the shortest move's cell (5, 3).
AHEAD = XAgentBelief(0, (5, 4), 0, {(5, 4): 1.0}, {(5, 3): 0.15, (4, 4): 0.85})


def _percept(pos: tuple[int, int] = START) -> Percept:
    return Percept(0, np.zeros(51, dtype=np.float32), pos, {})


def _reset(controller):  # type: ignore[no-untyped-def]
    path = OPEN.field_to(GOAL[0] * OPEN.size + GOAL[1])
    controller.reset(Briefing(OPEN, START, GOAL, 3), path)
    return controller


def test_the_risk_of_each_move_by_hand() -> None:
    corner = collision_probs(OPEN, (0, 0), [AHEAD])
    assert corner[0] == 1.0 and corner[1] == 1.0  # up and left: walls, certain collisions
    risks = collision_probs(OPEN, START, [AHEAD])
    assert risks == pytest.approx([0.0, 0.0, 0.0, 0.15])  # only the step right meets it
    # An x-agent seen next to it with no prediction (estimator none): any legal move, 1/4 each;
    # stepping onto its cell risks the swap, min(P(now there) = 1, P(next at ours) = 1/4).
    seen = XAgentBelief(0, (5, 3), 0, {(5, 3): 1.0}, {})
    assert collision_probs(OPEN, START, [seen]) == pytest.approx([0.0, 0.0, 0.0, 0.25])


def test_without_a_budget_eq_9_takes_the_tail_risk_and_with_one_it_does_not() -> None:
    free = _reset(GameController(chi=10.0))
    assert free.act(_percept(), [AHEAD]) == 3  # u = 1 - 10 * 0.15 beats -1 for a detour
    shielded = _reset(GameController(chi=10.0, max_risk=0.1))
    action = shielded.act(_percept(), [AHEAD])
    assert action != 3 and shielded.last_risks[action] <= 0.1
    assert shielded.forced_steps == 0
    loose = _reset(GameController(chi=10.0, max_risk=0.2))
    assert loose.act(_percept(), [AHEAD]) == 3  # 0.15 is within 0.2


def test_when_every_move_is_too_risky_the_least_risky_is_forced() -> None:
    around = XAgentBelief(
        0, None, 1, {(4, 2): 1.0}, {(4, 2): 0.3, (6, 2): 0.3, (5, 1): 0.2, (5, 3): 0.2}
    )
    game = _reset(GameController(chi=10.0, max_risk=0.1))
    risks = collision_probs(OPEN, START, [around])
    assert min(risks) > 0.1
    action = game.act(_percept(), [around])
    assert risks[action] == min(risks) and action == 3  # ties: the shortest-path move
    assert game.forced_steps == 1
    game.act(_percept(), [around])
    assert game.forced_steps == 2
    _reset(game)
    assert game.forced_steps == 0  # per episode


def test_the_shortest_path_behind_the_shield() -> None:
    assert _reset(DijkstraController()).act(_percept(), [AHEAD]) == 3  # ignores x-agents
    shielded = _reset(DijkstraController(max_risk=0.1))
    action = shielded.act(_percept(), [AHEAD])
    # Every other move is one step farther from the goal: the first in action order (up).
    assert action == 0 and shielded.forced_steps == 0
    assert shielded.act(_percept(), []) == 3


def test_the_dqn_takes_its_best_allowed_move() -> None:
    # A q-network that prefers right, then down, whatever it sees.
    obs_dim = 51
    net = NumpyQNet(
        [(np.zeros((4, obs_dim), np.float32), np.array([0.0, 1.0, 2.0, 3.0], np.float32))]
    )
    assert _reset(DQNController(net, 3)).act(_percept(), [AHEAD]) == 3
    shielded = _reset(DQNController(net, 3, max_risk=0.1))
    assert shielded.act(_percept(), [AHEAD]) == 2 and shielded.forced_steps == 0


def test_no_budget_holds_no_shield_and_counts_no_more_memory() -> None:
    from tests.test_memory import SLACK_BYTES, held_bytes

    assert RiskShield.of(None) is None
    assert RiskShield.of(0.0).allowed([0.0, 0.5, 0.0, 1.0], 3) == [0, 2]
    for budget in (None, 0.1):
        for controller in (
            _reset(GameController(chi=10.0, max_risk=budget)),
            _reset(DijkstraController(max_risk=budget)),
        ):
            controller.act(_percept(), [AHEAD])
            counted = controller.memory_bytes()
            held = held_bytes(
                controller, borrowed=(controller._path,)
            ).total  # the plan: the flow's
            assert abs(counted - held) <= SLACK_BYTES, (controller, counted, held)
            if budget is None:
                assert controller.shield is None and controller.forced_steps == 0
    plain = _reset(GameController(chi=10.0))
    plain.act(_percept(), [AHEAD])
    shielded = _reset(GameController(chi=10.0, max_risk=0.1))
    shielded.act(_percept(), [AHEAD])
    assert shielded.memory_bytes() > plain.memory_bytes()


@pytest.mark.parametrize("value", [1.5, -0.1, float("nan"), "high", True])
def test_a_budget_outside_0_1_is_refused(value: object) -> None:
    for config in (GameConfig(max_risk=value), DijkstraConfig(max_risk=value)):  # type: ignore[arg-type]
        with pytest.raises(ConfigError, match=r"'controller\.max_risk' must be null"):
            config.validate()
    with pytest.raises(ConfigError, match=r"'controller\.max_risk' must be null"):
        DQNConfig(max_risk=value).validate()  # type: ignore[arg-type]


def test_the_command_line_refuses_a_budget_before_any_job() -> None:
    with pytest.raises(ConfigError, match=r"'controller.max_risk' must be null or in \[0, 1\]"):
        preflight(["-m", "controller.max_risk=0.05,2"])


def test_forced_steps_are_a_column_and_no_budget_changes_no_episode(tmp_path: Path) -> None:
    kwargs = {"controller": GameConfig(), "radius": 3, "episodes": 20, "env": {"n_xagents": 3}}
    plain = run_tiny(tmp_path / "plain", **kwargs)
    none = run_tiny(tmp_path / "none", **{**kwargs, "controller": GameConfig(max_risk=None)})
    strict = run_tiny(tmp_path / "strict", **{**kwargs, "controller": GameConfig(max_risk=0.0)})
    assert "forced_steps" in plain and (plain["forced_steps"] == 0).all()
    assert plain["steps"].tolist() == none["steps"].tolist()
    assert strict["forced_steps"].sum() > 0  # a budget of 0 forces whenever any risk is near
    assert strict["map_id"].tolist() == plain["map_id"].tolist()


def test_results_written_before_the_budget_read_as_no_forced_step() -> None:
    old = pd.DataFrame({"episode": [0, 1], "estimate_hits": [1, 2], "decision_mem_kb": [3, 4]})
    new = with_added_columns(old)
    assert list(new.columns) == ["episode", "estimate_hits", "forced_steps", "decision_mem_kb"]
    assert new["forced_steps"].tolist() == [0, 0]
