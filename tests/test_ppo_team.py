"""``controller=ppo_team``: the config's checks, numpy actions equal to SB3's, training that
repeats and saves its model, the estimator refused, and runs of one and of two o-agents."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from hydra import compose, initialize_config_dir

from sabench import models
from sabench.config import flow_settings, register_configs, to_run_config
from sabench.controllers import Branch, FlowSettings, Percept, SituationalAgent
from sabench.controllers.ppo_team import (
    Features,
    NumpyPolicy,
    PPOTeamConfig,
    PPOTeamController,
    feature_dim,
    feature_env,
    load_policy,
    train_ppo_team,
)
from sabench.envs.maps import GridMap
from sabench.errors import ConfigError, ModelError
from sabench.estimators import GRUConfig, NoneConfig
from sabench.percept import Briefing
from sabench.preflight import CONF_DIR
from sabench.runner import run_job
from tests.helpers import tiny_config

RADIUS = 2
OBS_DIM = (2 * RADIUS + 1) ** 2 + 2
#: The default input: the observation, the previous window and the planned move.
INPUT_DIM = OBS_DIM + (2 * RADIUS + 1) ** 2 + 4


def _tiny() -> PPOTeamConfig:
    """Two o-agents on an 8 x 8 grid, two updates of 256 agent-steps."""
    cfg = PPOTeamConfig()
    cfg.env = replace(cfg.env, size=8, n_xagents=2, n_oagents=2)
    cfg.train = replace(
        cfg.train,
        total_timesteps=512,
        n_steps=64,
        batch_size=64,
        n_epochs=2,
        n_envs=2,
        eval_freq=256,
        eval_episodes=2,
    )
    return cfg


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[PPOTeamConfig, Path, object]:
    torch.set_num_threads(1)
    cfg = _tiny()
    out = tmp_path_factory.mktemp("ppo_team")
    path = cfg.model_path(RADIUS, out=out)
    model = train_ppo_team(cfg, RADIUS, path, progress=False)
    return cfg, path, model


def _compose(*overrides: str):  # type: ignore[no-untyped-def]
    register_configs()
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        return to_run_config(compose("config", overrides=list(overrides)))


# ----------------------------------------------------------------------------- config


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"train_seed": -1}, "'controller.train_seed' must be >= 0 (got -1)"),
        ({"net_arch": []}, "'controller.net_arch' must be a list of ints >= 1"),
        ({"net_arch": [64, 0]}, "'controller.net_arch' must be a list of ints >= 1"),
        ({"env.size": 1}, "'controller.env.size'"),
        ({"env.obstacle_density": 1.0}, "'controller.env.obstacle_density'"),
        ({"env.n_oagents": 0}, "'controller.env.n_oagents' must be >= 1 (got 0)"),
        ({"env.n_oagents": 300}, "'controller.env.n_oagents'=300"),
        ({"env.reward_collision": float("inf")}, "'controller.env.reward_collision' must be"),
        ({"train.total_timesteps": 0}, "'controller.train.total_timesteps' must be >= 1"),
        ({"train.n_envs": 0}, "'controller.train.n_envs' must be >= 1 (got 0)"),
        ({"train.batch_size": 1}, "'controller.train.batch_size' must be >= 2 (got 1)"),
        ({"train.learning_rate": 0.0}, "'controller.train.learning_rate' must be a finite"),
        ({"train.gamma": 1.5}, "'controller.train.gamma' must be in (0, 1] (got 1.5)"),
        ({"train.gae_lambda": 0}, "'controller.train.gae_lambda' must be in (0, 1]"),
        ({"train.ent_coef": -0.1}, "'controller.train.ent_coef' must be a number >= 0"),
        ({"train.eval_freq": -1}, "'controller.train.eval_freq' must be >= 0 (got -1)"),
    ],
)
def test_validate_names_the_key_and_the_value(change: dict[str, object], message: str) -> None:
    cfg = PPOTeamConfig()
    ((key, value),) = change.items()
    if "." in key:
        part, leaf = key.split(".")
        setattr(cfg, part, replace(getattr(cfg, part), **{leaf: value}))
    else:
        setattr(cfg, key, value)
    with pytest.raises(ConfigError) as info:
        cfg.validate()
    assert message in str(info.value)
    PPOTeamConfig().validate()  # the defaults pass


def test_the_yaml_composes_to_the_schema_defaults() -> None:
    cfg = _compose("controller=ppo_team", "estimator=none")
    assert cfg.controller == PPOTeamConfig()


@pytest.mark.parametrize("estimator", ["gru", "kalman", "last_action", "oracle"])
def test_any_estimator_but_none_is_refused_before_any_work(estimator: str) -> None:
    with pytest.raises(ConfigError) as info:
        _compose("controller=ppo_team", f"estimator={estimator}", "env.n_oagents=2")
    assert str(info.value).startswith(f"'estimator'={estimator} with controller=ppo_team")
    assert "set estimator=none" in str(info.value)
    # build() and train_model() refuse it too (a config built without the run's checks).
    cfg = PPOTeamConfig(train_if_missing=False)
    with pytest.raises(ConfigError, match="'estimator'=gru"):
        cfg.build(3, FlowSettings(GRUConfig(), 7))
    with pytest.raises(ConfigError, match="'estimator'=gru"):
        cfg.train_model(3, Path("unused"), flow=FlowSettings(GRUConfig(), 7))


def test_the_model_key_holds_the_training_settings_and_the_radius() -> None:
    cfg = PPOTeamConfig()
    key = lambda c, r=3, flow=None: models.model_key("ppo_team", c.spec(r, flow))  # noqa: E731
    base = key(cfg)
    assert key(cfg, 2) != base
    assert key(replace(cfg, train_seed=1)) != base
    assert key(replace(cfg, env=replace(cfg.env, n_oagents=4))) != base
    assert key(replace(cfg, train=replace(cfg.train, ent_coef=0.0))) != base
    assert key(cfg, flow=FlowSettings(NoneConfig(), 7)) == base  # no flow setting counts...
    assert key(cfg, flow=FlowSettings(NoneConfig(), 0, stay_action=True)) != base  # ...but stay
    assert key(replace(cfg, model_dir="/elsewhere", train_if_missing=False)) == base


# ----------------------------------------------------------------------------- model


def test_numpy_actions_equal_sb3s(trained: tuple[PPOTeamConfig, Path, object]) -> None:
    cfg, path, model = trained
    net = load_policy(cfg, RADIUS, path)
    assert (net.obs_dim, net.n_actions) == (INPUT_DIM, 4)
    rng = np.random.default_rng(0)
    obs = (rng.random((400, INPUT_DIM)) < 0.25).astype(np.float32)
    obs[:, OBS_DIM - 2 : OBS_DIM] = rng.uniform(-1, 1, (400, 2))
    ours = [net.act(o) for o in obs]
    theirs = [int(model.predict(o, deterministic=True)[0]) for o in obs]  # type: ignore[attr-defined]
    assert ours == theirs
    assert len(set(ours)) > 1  # not a constant policy: the comparison means something
    policy = model.policy  # type: ignore[attr-defined]
    with torch.no_grad():
        dist = policy.get_distribution(torch.from_numpy(obs))
        want = dist.distribution.logits.numpy()
    got = net.logits(obs)
    # SB3's Categorical normalises the logits (minus logsumexp): equal up to a per-row shift.
    np.testing.assert_allclose(
        got - got.max(axis=1, keepdims=True),
        want - want.max(axis=1, keepdims=True),
        rtol=1e-5,
        atol=1e-5,
    )


def test_tiny_training_repeats_and_saves_model_and_sidecar(
    tmp_path: Path, trained: tuple[PPOTeamConfig, Path, object]
) -> None:
    cfg, path, _ = trained
    assert path.exists() and path.with_suffix(".json").exists()
    sidecar = json.loads(path.with_suffix(".json").read_text())
    assert sidecar["kind"] == "ppo_team" and sidecar["key"] == path.stem
    assert sidecar["obs_dim"] == INPUT_DIM and sidecar["spec"] == cfg.spec(RADIUS)
    training = sidecar["training"]
    assert [row["timesteps"] for row in training["eval_curve"]] == [256, 512]
    assert {"csr", "isr", "collisions", "mean_reward"} <= set(training["eval_curve"][0])
    assert training["wall_s"] > 0 and training["torch_threads"] == 1
    again = tmp_path / path.name
    train_ppo_team(cfg, RADIUS, again, progress=False)
    a = torch.load(path, weights_only=True)
    b = torch.load(again, weights_only=True)
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    curve = [json.loads(p.with_suffix(".json").read_text())["training"] for p in (path, again)]
    strip = [
        [{k: v for k, v in r.items() if k != "wall_s"} for r in c["eval_curve"]] for c in curve
    ]
    assert strip[0] == strip[1]
    # Another seed trains other weights.
    other = tmp_path / "other.pt"
    train_ppo_team(replace(cfg, train_seed=1), RADIUS, other, progress=False)
    c = torch.load(other, weights_only=True)
    assert not torch.equal(a["action_net.weight"], c["action_net.weight"])


def test_build_finds_the_model_and_refuses_what_does_not_fit(
    tmp_path: Path, trained: tuple[PPOTeamConfig, Path, object]
) -> None:
    cfg, path, _ = trained
    found = replace(cfg, model_dir=str(path.parent), train_if_missing=False)
    controller = found.build(RADIUS, FlowSettings(NoneConfig(), 7))
    assert isinstance(controller, PPOTeamController) and controller.every_step
    assert controller.memory_bytes() == controller.net.nbytes() > 0
    with pytest.raises(ModelError, match="no ppo_team model for radius 4"):
        found.build(4)
    with pytest.raises(ModelError, match="no ppo_team model"):  # stay_action: another key
        found.build(RADIUS, FlowSettings(NoneConfig(), 0, stay_action=True))
    state = torch.load(path, weights_only=True)
    wrong = tmp_path / f"{models.model_key('ppo_team', cfg.spec(3))}.pt"
    models.save(wrong, state, "ppo_team", cfg.spec(3), {"obs_dim": INPUT_DIM})
    with pytest.raises(ModelError, match="does not fit radius 3"):
        load_policy(cfg, 3, wrong)
    broken = tmp_path / "copy" / path.name
    broken.parent.mkdir()
    broken.write_bytes(path.read_bytes()[:-10] + b"0123456789")
    broken.with_suffix(".json").write_text(path.with_suffix(".json").read_text())
    with pytest.raises(ModelError, match="corrupted"):
        load_policy(cfg, RADIUS, broken)


# ----------------------------------------------------------------------------- in the flow


def _constant(action: int) -> NumpyPolicy:
    """A policy whose logits favour ``action`` whatever it sees."""
    w1 = np.zeros((3, OBS_DIM), dtype=np.float32)
    w2 = np.zeros((4, 3), dtype=np.float32)
    b2 = np.zeros(4, dtype=np.float32)
    b2[action] = 1.0
    return NumpyPolicy([(w1, np.zeros(3, dtype=np.float32)), (w2, b2)])


def test_the_flow_hands_it_the_shortest_path_steps_too() -> None:
    grid = GridMap(np.zeros((8, 8), dtype=bool))
    agent = SituationalAgent(PPOTeamController(_constant(1), RADIUS), NoneConfig().build(), 7)
    agent.reset(Briefing(grid, (4, 4), (4, 7), RADIUS))
    obs = np.zeros(OBS_DIM, dtype=np.float32)
    # Nothing in sight: the shortest path would go right (3); the policy's left (1) is taken.
    action, branch = agent.act(Percept(0, obs, (4, 4), {}))
    assert (action, branch) == (1, Branch.SHORTEST)
    action, branch = agent.act(Percept(1, obs, (4, 4), {0: (3, 4)}))
    assert (action, branch) == (1, Branch.OBSERVED)


def test_the_input_holds_the_previous_window_and_the_planned_move() -> None:
    grid = GridMap(np.zeros((8, 8), dtype=bool))
    features = Features(RADIUS, True, True)
    seen: list[np.ndarray] = []

    class Recording(NumpyPolicy):
        def act(self, obs: np.ndarray) -> int:
            seen.append(obs)
            return super().act(obs)

    w1 = np.zeros((3, INPUT_DIM), dtype=np.float32)
    net = Recording(
        [(w1, np.zeros(3, np.float32)), (np.zeros((4, 3), np.float32), np.zeros(4, np.float32))]
    )
    controller = PPOTeamController(net, RADIUS, features)
    path = grid.field_to(4 * 8 + 7)
    controller.reset(Briefing(grid, (4, 4), (4, 7), RADIUS), path)
    first = np.arange(OBS_DIM, dtype=np.float32) / OBS_DIM
    second = first[::-1].copy()
    controller.act(Percept(0, first, (4, 4), {}), [])
    controller.act(Percept(1, second, (4, 5), {}), [])
    ww = OBS_DIM - 2
    np.testing.assert_array_equal(seen[0][:OBS_DIM], first)
    np.testing.assert_array_equal(seen[0][OBS_DIM : OBS_DIM + ww], first[:ww])  # step 0: itself
    np.testing.assert_array_equal(seen[1][:OBS_DIM], second)
    np.testing.assert_array_equal(seen[1][OBS_DIM : OBS_DIM + ww], first[:ww])  # the one before
    np.testing.assert_array_equal(seen[1][-4:], [0, 0, 0, 1])  # right, toward (4, 7)
    # The training env builds the same input from the world.
    env = feature_env({"size": 10, "radius": RADIUS, "n_xagents": 2, "n_oagents": 3}, features)
    inputs, _ = env.reset(seed=3)
    world = env.env.world
    for k, name in enumerate(env.possible_agents):
        r, c = world.oagent_pos[k]
        planned = world.goal_fields[k].next_action(r * 10 + c)
        assert inputs[name].shape == (INPUT_DIM,) and inputs[name][-4:].argmax() == planned
        np.testing.assert_array_equal(inputs[name][OBS_DIM : OBS_DIM + ww], inputs[name][:ww])
    after, *_ = env.step(dict.fromkeys(env.agents, 0))
    for name in after:
        np.testing.assert_array_equal(after[name][OBS_DIM : OBS_DIM + ww], inputs[name][:ww])


def test_runs_of_one_and_of_two_oagents(
    tmp_path: Path, trained: tuple[PPOTeamConfig, Path, object]
) -> None:
    cfg, path, _ = trained
    ppo = replace(cfg, model_dir=str(path.parent), train_if_missing=False)
    for m in (1, 2):
        run = replace(tiny_config(episodes=4, env={"n_oagents": m, "n_xagents": 2}), controller=ppo)
        run_job(run, tmp_path / f"m{m}")
        table = pd.read_csv(tmp_path / f"m{m}" / "episodes.csv")
        assert len(table) == 4 and (table["controller"] == "ppo_team").all()
        assert (table["n_oagents"] == m).all()
        branches = table[["steps_observed", "steps_estimating", "steps_shortest"]].sum(axis=1)
        assert (branches == table["steps"] * m).all() if m == 1 else (branches > 0).all()
        assert (table["steps_estimating"] == 0).all()
    # Through Hydra's composition too: the committed preset's keys with estimator=none.
    composed = _compose(
        "controller=ppo_team",
        "estimator=none",
        "env.n_oagents=2",
        f"controller.model_dir={path.parent}",
        "controller.train_if_missing=false",
        *[f"controller.{k}={v}" for k, v in _overrides(cfg).items()],
        "size=8",
        f"radius={RADIUS}",
    )
    assert isinstance(composed.controller.build(RADIUS, flow_settings(composed)), PPOTeamController)


def _overrides(cfg: PPOTeamConfig) -> dict[str, object]:
    """The keys of ``cfg`` that differ from the YAML's, as override pairs."""
    base = PPOTeamConfig()
    out: dict[str, object] = {}
    for part in ("env", "train"):
        for key, value in vars(getattr(cfg, part)).items():
            if getattr(getattr(base, part), key) != value:
                out[f"{part}.{key}"] = value
    return out


def test_the_committed_model_is_the_default_configs() -> None:
    """``controller=ppo_team`` at the default radius finds baselines/models' model, and it
    loads (sidecar, checksum, shapes): a change of the defaults without retraining fails here."""
    cfg = PPOTeamConfig(train_if_missing=False)
    path = cfg.model_path(3)
    assert path.parent == models.BASELINE_MODELS, path
    controller = cfg.build(3, FlowSettings(NoneConfig(), 7))
    assert controller.net.obs_dim == feature_dim(3, True, True) and controller.net.n_actions == 4
    sidecar = json.loads(path.with_suffix(".json").read_text())
    assert sidecar["training"]["wall_s"] < 30 * 60  # trained within 30 minutes
    assert path.stat().st_size < 2**20  # under a megabyte
