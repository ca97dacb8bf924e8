"""The DQN trained among o-agents (``controller.env.n_oagents``): its world, its key, its checks."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from sabench import models
from sabench.controllers import Branch, DQNConfig, FlowSettings
from sabench.controllers.dqn import NumpyQNet
from sabench.controllers.dqn_train import (
    FlowTrainingEnv,
    TeamFlowTrainingEnv,
    train_dqn,
    training_env,
)
from sabench.errors import ConfigError
from sabench.estimators import GRUConfig, LastActionConfig
from sabench.paths import BASELINE_MODELS
from tests.helpers import tiny_config

#: The flow every committed DQN was trained in (estimator=gru, the default trust horizon).
COMMITTED_FLOW = FlowSettings(GRUConfig(), 7)


def _tiny_team(n_oagents: int = 2) -> DQNConfig:
    cfg = DQNConfig()
    cfg.env.size = 8
    cfg.env.n_xagents = 2
    cfg.env.n_oagents = n_oagents
    cfg.train = replace(
        cfg.train,
        total_timesteps=400,
        learning_starts=100,
        eval_freq=200,
        eval_episodes=2,
        target_update_interval=100,
    )
    return cfg


# ----------------------------------------------------------------------------- the key rule
def test_the_default_keys_are_those_of_the_committed_models() -> None:
    """With n_oagents = 1 (and the other new keys at their defaults) every committed DQN is
    found, and loads, under the key the config asks for: no new key reaches the spec."""
    sidecars = [json.loads(p.read_text()) for p in BASELINE_MODELS.glob("dqn-*.json")]
    committed = {s["key"] for s in sidecars if "n_oagents" not in s["spec"]["env"]}
    assert len(committed) == 8  # radius 0..7, trained among x-agents only
    cfg = replace(DQNConfig(), train_if_missing=False)
    asked = {models.model_key("dqn", cfg.spec(r, COMMITTED_FLOW)) for r in range(8)}
    assert asked == committed
    assert cfg.build(3, COMMITTED_FLOW).net.obs_dim == 51  # found and loaded, not trained
    spec = cfg.spec(3, COMMITTED_FLOW)
    for key in ("n_oagents", "oagent_conflicts", "reward_timeout"):
        assert key not in spec["env"]
    assert "track_oagents" not in spec
    explicit = replace(cfg, env=replace(cfg.env, n_oagents=1, oagent_conflicts="every_step"))
    assert explicit.spec(3, COMMITTED_FLOW) == spec  # the rule means nothing to one o-agent


def test_the_team_key_holds_the_team_world() -> None:
    cfg = DQNConfig()
    key = lambda c, flow=COMMITTED_FLOW: models.model_key("dqn", c.spec(3, flow))  # noqa: E731
    single = key(cfg)
    team = replace(cfg, env=replace(cfg.env, n_oagents=8))
    spec = team.spec(3, COMMITTED_FLOW)
    assert spec["env"]["n_oagents"] == 8
    assert spec["env"]["oagent_conflicts"] == "meet"
    assert spec["track_oagents"] is True
    keys = {
        single,
        key(team),
        key(replace(cfg, env=replace(cfg.env, n_oagents=4))),
        key(replace(team, env=replace(team.env, oagent_conflicts="every_step"))),
        key(team, FlowSettings(GRUConfig(track_oagents=False), 7)),
        key(replace(cfg, env=replace(cfg.env, reward_timeout=20.0))),
    }
    assert len(keys) == 6
    assert "reward_timeout" not in spec["env"]


def test_the_team_preset_s_model_is_committed() -> None:
    """The model of ``controller.env.n_oagents=8 controller.env.n_xagents=4`` (the team
    preset's world) at radius 3 is found and loads without training."""
    cfg = replace(DQNConfig(), train_if_missing=False)
    cfg.env = replace(cfg.env, n_oagents=8, n_xagents=4)
    path = cfg.model_path(3, COMMITTED_FLOW)
    assert path.parent == BASELINE_MODELS
    assert cfg.build(3, COMMITTED_FLOW).net.obs_dim == 51


# ----------------------------------------------------------------------------- refusals
@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("n_oagents", 0, r"'controller.env.n_oagents' must be an integer >= 1 .*\(got 0\)"),
        ("n_oagents", True, r"'controller.env.n_oagents' must be an integer >= 1 .*\(got True\)"),
        ("n_oagents", 2.5, r"'controller.env.n_oagents' must be an integer >= 1 .*\(got 2.5\)"),
        ("n_oagents", 300, r"'controller.env.n_oagents'=300 with n_xagents=1: .* lower n_oagents"),
        (
            "oagent_conflicts",
            "sometimes",
            r"'controller.env.oagent_conflicts' must be one of meet, every_step "
            r"\(got 'sometimes'\)",
        ),
        ("reward_timeout", -1.0, r"'controller.env.reward_timeout' must be a finite number >= 0"),
        ("reward_timeout", float("nan"), r"'controller.env.reward_timeout' must be a finite"),
    ],
)
def test_bad_team_keys_are_refused(key: str, value: object, message: str) -> None:
    cfg = DQNConfig()
    cfg.env = replace(cfg.env, **{key: value})  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=message):
        cfg.validate()
    with pytest.raises(ConfigError, match=message):  # before any job: the run's validation
        tiny_config(controller=cfg)


# ----------------------------------------------------------------------------- the team world
class _Counting(NumpyQNet):
    """A q-network that always says 0 (up) and counts the times it is asked."""

    calls = 0

    def act(self, obs: np.ndarray) -> int:
        _Counting.calls += 1
        return 0


def _up_net(radius: int) -> _Counting:
    dim = (2 * radius + 1) ** 2 + 2
    w = np.zeros((4, dim), dtype=np.float32)
    return _Counting([(w, np.array([1, 0, 0, 0], dtype=np.float32))])


def test_the_team_env_hands_the_learner_its_decisions_and_the_teammates_the_network() -> None:
    """o-agent 0 is stopped only where its flow hands over; each teammate asks the shared
    network exactly at the steps its own flow hands it (never in the shortest-path branch)."""
    net = _up_net(2)
    _Counting.calls = 0
    kwargs = {"size": 10, "radius": 2, "n_xagents": 2, "n_oagents": 4}
    flow = FlowSettings(LastActionConfig(), 3)
    env = TeamFlowTrainingEnv(kwargs, flow, lambda: net)
    handed = [0]  # the teammates' steps in the observed and estimating branches

    def counted(agent: Any) -> Any:
        reset = agent.reset

        def wrapped(*args: Any) -> None:  # an episode's counts, kept before they are cleared
            handed[0] += (
                agent.branch_counts[Branch.OBSERVED] + agent.branch_counts[Branch.ESTIMATING]
            )
            reset(*args)

        return wrapped

    for agent in env.agents[1:]:
        agent.reset = counted(agent)  # type: ignore[method-assign]
    rng = np.random.default_rng(0)
    env.reset(seed=1)
    episodes = 0
    for _ in range(300):
        pending = env._pending
        assert pending is not None and pending[1] in (Branch.OBSERVED, Branch.ESTIMATING)
        _, _, terminated, truncated, _ = env.step(int(rng.integers(4)))
        if terminated or truncated:
            env.reset()
            episodes += 1
    assert episodes > 5
    handed[0] += sum(
        a.branch_counts[Branch.OBSERVED] + a.branch_counts[Branch.ESTIMATING]
        for a in env.agents[1:]
    )  # the episode under way
    assert handed[0] > 50
    assert _Counting.calls == handed[0]


def test_an_oagent_meeting_costs_the_learner_reward_collision() -> None:
    kwargs = {"size": 6, "radius": 2, "n_xagents": 0, "n_oagents": 6, "reward_collision": 1000.0}
    env = TeamFlowTrainingEnv(kwargs, None, lambda: _up_net(2))
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    met = 0
    for _ in range(400):
        _, reward, terminated, truncated, info = env.step(int(rng.integers(4)))
        if "oagent" in info.get("collisions", ()):
            met += 1
            assert reward < -900  # the meeting of this decision's last step
        if terminated or truncated:
            env.reset()
    assert met > 0


def test_the_step_limit_is_a_failure_with_reward_timeout() -> None:
    kwargs = {"size": 10, "radius": 2, "n_xagents": 3, "max_steps": 4}
    for env in (
        FlowTrainingEnv(kwargs, reward_timeout=50.0),
        TeamFlowTrainingEnv({**kwargs, "n_oagents": 3}, reward_timeout=50.0),
    ):
        env.reset(seed=0)
        ends = 0
        for _ in range(200):
            _, reward, terminated, truncated, _ = env.step(0)
            # A limit reached is a terminal failure, not a time limit (truncated only together
            # with an arrival at the last step).
            assert terminated or not truncated
            if terminated:
                if env._t >= 4 and not truncated:  # the limit, not an arrival
                    assert reward <= -50 + 10
                    ends += 1
                env.reset()
        assert ends > 0
    plain = FlowTrainingEnv(kwargs)  # off by default: a plain truncation
    plain.reset(seed=0)
    for _ in range(200):
        _, _, terminated, truncated, _ = plain.step(0)
        if truncated:
            break
        if terminated:
            plain.reset()
    assert truncated


def test_training_env_picks_the_world_of_n_oagents() -> None:
    cfg = DQNConfig()
    cfg.env.size = 8
    assert isinstance(training_env(cfg, 2), FlowTrainingEnv)
    cfg.env.n_oagents = 3
    env = training_env(cfg, 2)
    assert isinstance(env, TeamFlowTrainingEnv)
    assert env.world.n_oagents == 3
    assert env.observation_space.shape == (27,)


# ----------------------------------------------------------------------------- training
def test_a_tiny_team_training_works_and_repeats(tmp_path: Path) -> None:
    torch.set_num_threads(1)
    cfg = _tiny_team(2)
    paths = [tmp_path / n / f"{models.model_key('dqn', cfg.spec(2))}.pt" for n in ("a", "b")]
    for path in paths:
        train_dqn(cfg, 2, path, progress=False)
    a, b = (torch.load(p, weights_only=True) for p in paths)
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    sidecars = [json.loads(p.with_suffix(".json").read_text()) for p in paths]
    assert sidecars[0]["training"] == sidecars[1]["training"]
    assert sidecars[0]["spec"]["env"]["n_oagents"] == 2
    found = replace(cfg, model_dir=str(paths[0].parent), train_if_missing=False)
    assert found.build(2).net.obs_dim == 27
    # The single-o-agent config asks for another model.
    single = replace(found, env=replace(found.env, n_oagents=1))
    assert single.model_path(2).name != paths[0].name


def test_the_training_is_still_importable_from_the_controller_module() -> None:
    from sabench.controllers import dqn, dqn_train

    assert dqn.train_dqn is dqn_train.train_dqn
    assert dqn.FlowTrainingEnv is dqn_train.FlowTrainingEnv
    assert dqn.TeamFlowTrainingEnv is dqn_train.TeamFlowTrainingEnv
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        dqn.nothing  # noqa: B018


# ----------------------------------------------------------------------------- revisit cost
class _Loop:
    """A stand-in q-network that sends the o-agent down from row 5 and up from row 6 (a
    two-step loop), with 0.5 for moving right either way."""

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        up_row = obs[-2] > 0  # the goal offset: below the goal row -> prefers down
        return np.array([0.0, 0.0, 1.0, 0.5] if up_row else [1.0, 0.0, 0.0, 0.5], np.float32)

    def act(self, obs: np.ndarray) -> int:
        return int(np.argmax(self.q_values(obs)))

    def nbytes(self) -> int:
        return 0


def _walk(revisit_cost: float, decisions: int = 8) -> list[tuple[int, int]]:
    from sabench.controllers.dqn import DQNController
    from sabench.envs.maps import GridMap
    from sabench.percept import Briefing, Percept
    from sabench.types import MOVES

    world = GridMap(np.zeros((10, 10), dtype=bool))
    ctl = DQNController(_Loop(), 2, revisit_cost=revisit_cost)  # type: ignore[arg-type]
    ctl.reset(Briefing(world, (5, 5), (9, 9), 2), world.field_to(99))
    pos, cells = (5, 5), []
    for t in range(decisions):
        obs = np.zeros(27, dtype=np.float32)
        obs[-2] = 1.0 if pos[0] == 5 else -1.0
        action = ctl.act(Percept(t, obs, pos, {}), [])
        pos = (pos[0] + MOVES[action][0], pos[1] + MOVES[action][1])
        cells.append(pos)
    return cells


def test_the_revisit_cost_leaves_a_loop_and_is_off_by_default() -> None:
    assert _walk(0.0) == [(6, 5), (5, 5)] * 4  # the network's argmax: the loop, for ever
    # 0.3 per earlier decision on the cell: down (1), up (1 - 0.3), down (1 - 0.3), then right
    # (0.5 beats 1 - 2 * 0.3), out of the loop.
    assert _walk(0.3)[:4] == [(6, 5), (5, 5), (6, 5), (6, 6)]
    cfg = DQNConfig()
    spec = cfg.spec(3, COMMITTED_FLOW)
    assert replace(cfg, revisit_cost=1.0).spec(3, COMMITTED_FLOW) == spec  # not in the key
    for bad in (-0.1, float("inf"), True, "1"):
        with pytest.raises(ConfigError, match=r"'controller.revisit_cost' must be a finite"):
            replace(cfg, revisit_cost=bad).validate()  # type: ignore[arg-type]
