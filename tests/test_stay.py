"""The o-agent's opt-in fifth action, stay (``env.stay_action``): the worlds, the controllers,
the risk budget that may now wait instead of forcing a move, and the DQN's action space."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sabench.config import EnvConfig
from sabench.controllers import (
    Briefing,
    DijkstraConfig,
    DQNConfig,
    FlowSettings,
    GameConfig,
    Percept,
    XAgentBelief,
)
from sabench.controllers.dijkstra import DijkstraController
from sabench.controllers.dqn import DQNController, NumpyQNet
from sabench.controllers.game import GameController
from sabench.controllers.shield import collision_probs
from sabench.envs.grid import GridWorldEnv
from sabench.envs.maps import GridMap
from sabench.envs.parallel import GridWorldParallelEnv
from sabench.envs.team import TeamGridWorld
from sabench.errors import ConfigError
from sabench.preflight import preflight
from sabench.types import STAY
from tests.helpers import run_tiny

OPEN = GridMap(np.zeros((10, 10), dtype=bool))
START, GOAL = (5, 2), (5, 9)
#: An x-agent above the o-agent that may step onto any neighbour of the o-agent's cell but
#: never onto the cell itself: every move is risky, staying is not.
AROUND = XAgentBelief(
    0, None, 1, {(4, 2): 1.0}, {(4, 2): 0.3, (6, 2): 0.3, (5, 1): 0.2, (5, 3): 0.2}
)
STAY_FLOW = FlowSettings(stay_action=True)


def _percept(pos: tuple[int, int] = START) -> Percept:
    return Percept(0, np.zeros(51, dtype=np.float32), pos, {})


def _reset(controller):  # type: ignore[no-untyped-def]
    path = OPEN.field_to(GOAL[0] * OPEN.size + GOAL[1])
    controller.reset(Briefing(OPEN, START, GOAL, 3), path)
    return controller


class _Into:
    """An x-agent policy stub that always moves onto ``cell`` (flat)."""

    def __init__(self, cell: int) -> None:
        self.cell = cell
        self.goal = cell

    def move(self, here: int) -> int:
        return self.cell


# ----------------------------------------------------------------------------- the worlds
def test_the_default_world_keeps_its_four_actions() -> None:
    env = GridWorldEnv(size=8, radius=2)
    assert env.action_space.n == 4 and not EnvConfig().stay_action
    assert EnvConfig().build(8, 2).action_space.n == 4
    env.reset(seed=0)
    with pytest.raises(ValueError, match="or 3 right"):
        env.step(STAY)


def test_staying_keeps_the_cell_and_an_xagent_moving_in_collides() -> None:
    env = GridWorldEnv(size=8, radius=2, n_xagents=1, stay_action=True)
    assert env.action_space.n == 5 and EnvConfig(stay_action=True).build(8, 2).action_space.n == 5
    env.reset(seed=0)
    pos = env.agent_pos
    dist = env.goal_field.distance(pos[0] * 8 + pos[1])
    assert dist > 0  # the env never starts the o-agent on its goal
    # The x-agent is moved next to the o-agent and made to step into its cell.
    nxt = next(n for _, n in env.grid_map.legal_moves(pos))
    env._xpos[0] = nxt
    env._xpolicies[0] = _Into(pos[0] * 8 + pos[1])  # type: ignore[list-item]
    _, reward, terminated, _, info = env.step(STAY)
    assert env.agent_pos == pos and not terminated
    assert info["collisions"] == ("agent",)  # judged as for any move: it entered our cell
    assert reward == pytest.approx(-0.1 - 10.0)  # no progress, a step cost and chi
    # An x-agent that goes elsewhere: staying is no collision and no wall.
    env._xpos[0] = nxt
    env._xpolicies[0] = _Into(nxt[0] * 8 + nxt[1] + 0)  # type: ignore[list-item]
    env._xpolicies[0].cell = next(  # type: ignore[attr-defined]
        n[0] * 8 + n[1] for _, n in env.grid_map.legal_moves(nxt) if n != pos
    )
    _, reward, _, _, info = env.step(STAY)
    assert env.agent_pos == pos and info["collisions"] == ()
    assert reward == pytest.approx(-0.1)


def test_the_stay_action_must_be_a_bool() -> None:
    with pytest.raises(ConfigError, match=r"'stay_action' must be true or false \(got 1\)"):
        GridWorldEnv(size=8, stay_action=1)  # type: ignore[arg-type]


def test_the_team_world_and_its_pettingzoo_env_can_stay() -> None:
    world = TeamGridWorld(size=8, radius=2, n_oagents=2, stay_action=True)
    world.reset(seed=1)
    before = list(world.oagent_pos)
    world.step([STAY, STAY])
    assert list(world.oagent_pos) == before
    plain = TeamGridWorld(size=8, radius=2, n_oagents=2)
    plain.reset(seed=1)
    with pytest.raises(ValueError, match="or 3 right"):
        plain.step([STAY, STAY])
    assert (
        GridWorldParallelEnv(n_oagents=2, size=8, stay_action=True).action_space("oagent_0").n == 5
    )
    assert GridWorldParallelEnv(n_oagents=2, size=8).action_space("oagent_0").n == 4


# ----------------------------------------------------------------------------- the shield
def test_the_risk_of_staying_is_an_xagent_entering_the_cell() -> None:
    risks = collision_probs(OPEN, START, [AROUND], stay=True)
    assert risks[:4] == collision_probs(OPEN, START, [AROUND])  # the moves as before
    assert risks[STAY] == 0.0
    onto = XAgentBelief(0, (5, 3), 0, {(5, 3): 1.0}, {(5, 2): 0.4, (5, 4): 0.6})
    assert collision_probs(OPEN, START, [onto], stay=True)[STAY] == pytest.approx(0.4)
    # In a corner: no wall for staying, though two moves hit one.
    assert collision_probs(OPEN, (0, 0), [], stay=True) == [1.0, 1.0, 0.0, 0.0, 0.0]


@pytest.mark.parametrize("make", [GameController, DijkstraController])
def test_the_shield_waits_when_staying_is_allowed_instead_of_forcing_a_move(make) -> None:  # type: ignore[no-untyped-def]
    kwargs = {"chi": 10.0} if make is GameController else {}
    four = _reset(make(max_risk=0.1, **kwargs))
    assert four.act(_percept(), [AROUND]) != STAY and four.forced_steps == 1
    five = _reset(make(max_risk=0.1, stay_action=True, **kwargs))
    assert five.act(_percept(), [AROUND]) == STAY
    assert five.forced_steps == 0  # an allowed stay: the step is not forced
    assert five.act(_percept(), []) == 3  # nothing in sight: the shortest path, no waiting


def test_the_shortest_path_behind_the_shield_prefers_staying_to_a_step_away() -> None:
    # Only the step right (the shortest move) is risky: staying is nearer the goal than a step
    # up, down or left.
    ahead = XAgentBelief(0, (5, 4), 0, {(5, 4): 1.0}, {(5, 3): 0.15, (4, 4): 0.85})
    assert _reset(DijkstraController(max_risk=0.1)).act(_percept(), [ahead]) == 0
    assert _reset(DijkstraController(max_risk=0.1, stay_action=True)).act(_percept(), [ahead]) == 4


# ----------------------------------------------------------------------------- game, eq. 9
def test_game_with_stay_scores_it_as_no_progress() -> None:
    # Right risks 0.5, up and down 0.25 each, left and staying none. Eq. 9: right 1 - 5, up and
    # down -1 - 2.5, left -1, stay 0 (no change of distance): staying wins; four moves: left.
    threat = XAgentBelief(0, (5, 3), 0, {(5, 3): 1.0}, {(5, 3): 0.5, (4, 2): 0.25, (6, 2): 0.25})
    assert _reset(GameController(chi=10.0)).act(_percept(), [threat]) == 1
    game = _reset(GameController(chi=10.0, stay_action=True))
    assert game.act(_percept(), [threat]) == STAY
    assert game.last_utilities == pytest.approx([-3.5, -1.0, -3.5, -4.0, 0.0])
    assert game.act(_percept(), []) == 3  # nothing in sight: never waits


def test_the_controllers_take_the_action_set_from_the_flow() -> None:
    for config in (GameConfig(), DijkstraConfig()):
        assert config.build(3).stay_action is False
        assert config.build(3, FlowSettings()).stay_action is False
        assert config.build(3, STAY_FLOW).stay_action is True


def test_a_job_with_stay_forces_fewer_steps(tmp_path: Path) -> None:
    kwargs = {"controller": GameConfig(max_risk=0.0), "radius": 3, "episodes": 20}
    four = run_tiny(tmp_path / "four", **kwargs, env={"n_xagents": 3})
    five = run_tiny(tmp_path / "five", **kwargs, env={"n_xagents": 3, "stay_action": True})
    assert four["map_id"].tolist() == five["map_id"].tolist()  # the same worlds
    assert five["forced_steps"].sum() < four["forced_steps"].sum()


# ----------------------------------------------------------------------------- the DQN
def test_the_dqn_key_holds_stay_only_when_true() -> None:
    cfg = DQNConfig()
    assert cfg.spec(3, FlowSettings()) == cfg.spec(3)  # the four-action keys are unchanged
    assert "stay_action" not in cfg.spec(3, FlowSettings())
    assert cfg.spec(3, STAY_FLOW)["stay_action"] is True
    assert cfg.model_path(3, STAY_FLOW).name != cfg.model_path(3).name


def test_the_dqn_trains_in_a_world_of_its_run_s_action_set() -> None:
    from sabench.controllers.dqn import FlowTrainingEnv

    kwargs = {"size": 8, "radius": 2}
    assert FlowTrainingEnv(kwargs).action_space.n == 4
    env = FlowTrainingEnv(kwargs, STAY_FLOW)
    assert env.action_space.n == 5
    env.reset(seed=0)
    env.step(STAY)  # a legal action of its training world


def test_the_dqn_argmax_covers_staying() -> None:
    net = NumpyQNet(
        [(np.zeros((5, 51), np.float32), np.array([0.0, 1.0, 2.0, 3.0, 4.0], np.float32))]
    )
    assert net.n_actions == 5
    shielded = _reset(DQNController(net, 3, max_risk=0.1, stay_action=True))
    assert shielded.act(_percept(), [AROUND]) == STAY and shielded.forced_steps == 0


def _committed_dqn() -> tuple[Path, int]:
    """A committed four-action DQN model and its radius."""
    sidecar = sorted(Path("baselines/models").glob("dqn-*.json"))[0]
    return sidecar.with_suffix(".pt"), int(json.loads(sidecar.read_text())["spec"]["radius"])


def test_a_four_action_dqn_is_refused_with_stay_before_any_job(tmp_path: Path) -> None:
    model, radius = _committed_dqn()
    sweep = tmp_path / "sweep"
    args = [f"controller.model={model}", f"radius={radius}", f"hydra.sweep.dir={sweep}"]
    with pytest.raises(ConfigError) as err:
        preflight(["-m", "controller=dqn", *args, "env.stay_action=false,true"])
    message = str(err.value)
    assert "\n" not in message and not sweep.exists()
    assert "'env.stay_action'=true" in message and "4 actions" in message
    assert "set env.stay_action=false or train a model with env.stay_action=true" in message


def test_a_five_action_dqn_is_refused_without_stay(tmp_path: Path) -> None:
    model, radius = _committed_dqn()
    # A copy of the committed model whose sidecar says it was trained with the stay action.
    sidecar = json.loads(model.with_suffix(".json").read_text())
    sidecar["spec"]["stay_action"] = True
    fake = tmp_path / model.name
    fake.write_bytes(model.read_bytes())
    fake.with_suffix(".json").write_text(json.dumps(sidecar))
    with pytest.raises(ConfigError, match=r"'env.stay_action'=false but .* 5 actions"):
        preflight(["controller=dqn", f"controller.model={fake}", f"radius={radius}"])
