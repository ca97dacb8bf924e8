"""controller=recurrent_ppo: its config checks, the same input (planned move) in the training
env and in the controller, numpy inference against sb3-contrib's predict over episodes,
reproducible training with its sidecar, runs in the runner with one and two o-agents (each its
own LSTM state), and the runs it refuses (an estimator, a sensing option it was not trained
under)."""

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
from sabench.controllers import Briefing, FlowSettings
from sabench.controllers.recurrent_ppo import (
    ACTOR_PREFIXES,
    NumpyLstmPolicy,
    RecurrentPPOConfig,
    RecurrentPPOController,
    SensedWorldEnv,
    load_policy,
    make_model,
    policy_input,
    train_recurrent_ppo,
)
from sabench.errors import ConfigError, ModelError
from sabench.estimators import GRUConfig
from sabench.monitor import EpisodeMonitor
from sabench.percept import Percept
from sabench.preflight import CONF_DIR
from sabench.runner import run_job
from sabench.runner.job import episode_parts
from sabench.runner.parts import WARMUP_EPISODE
from sabench.runner.team import run_team_episode
from sabench.runner.team_job import team_agents
from sabench.sensing.config import PeriodicSensingConfig
from tests.helpers import tiny_config


def _tiny(**world: object) -> RecurrentPPOConfig:
    cfg = RecurrentPPOConfig(lstm_hidden_size=16, net_arch=[16])
    cfg.env = replace(cfg.env, size=8, n_xagents=2, **world)  # type: ignore[arg-type]
    cfg.train = replace(
        cfg.train,
        total_timesteps=512,
        n_envs=2,
        n_steps=64,
        batch_size=64,
        n_epochs=1,
        eval_freq=256,
        eval_episodes=2,
    )
    return cfg


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[RecurrentPPOConfig, Path, object]:
    torch.set_num_threads(1)
    cfg = _tiny(sensing_k=2)
    out = tmp_path_factory.mktemp("rppo")
    path = out / f"{models.model_key('recurrent_ppo', cfg.spec(2))}.pt"
    model = train_recurrent_ppo(cfg, 2, path, progress=False)
    return cfg, path, model


def _compose(*overrides: str) -> object:
    register_configs()
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        return to_run_config(compose("config", overrides=list(overrides)))


def test_config_checks_name_the_key() -> None:
    RecurrentPPOConfig().validate()
    bad = [
        (RecurrentPPOConfig(lstm_hidden_size=0), "controller.lstm_hidden_size"),
        (RecurrentPPOConfig(net_arch=[]), "controller.net_arch"),
        (_tiny(sensing_k=0), "controller.env.sensing_k"),
        (_tiny(detect_prob=1.5), "controller.env.detect_prob"),
        (_tiny(obstacle_density=1.0), "controller.env.obstacle_density"),
        (_tiny(reward_collision=float("inf")), "controller.env.reward_collision"),
    ]
    for key, value in (("gamma", 1.5), ("n_envs", 0), ("learning_rate", 0.0), ("ent_coef", -1.0)):
        cfg = _tiny()
        cfg.train = replace(cfg.train, **{key: value})  # type: ignore[arg-type]
        bad.append((cfg, f"controller.train.{key}"))
    for cfg, key in bad:
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
            cfg.validate()


def test_the_training_world_follows_the_runs_regime() -> None:
    worlds = {
        regime: _compose("controller=recurrent_ppo", "estimator=none", f"regime={regime}")
        for regime in ("fixed_r3", "periodic_k2", "delay_1", "detect_p08")
    }
    env = {r: c.controller.env for r, c in worlds.items()}  # type: ignore[attr-defined]
    assert env["fixed_r3"].sensing_k == 1 and env["periodic_k2"].sensing_k == 2
    assert env["delay_1"].sensing_delay == 1 and env["detect_p08"].detect_prob == 0.8
    keys = {models.model_key("recurrent_ppo", c.controller.spec(c.radius)) for c in worlds.values()}  # type: ignore[attr-defined]
    assert len(keys) == 4  # one model per world


def test_an_estimator_or_another_sensing_is_refused_before_any_work() -> None:
    with pytest.raises(ConfigError, match=r"'estimator=gru'.*estimator=none"):
        _compose("controller=recurrent_ppo", "estimator=gru")
    with pytest.raises(ConfigError, match="'estimator=kalman'"):
        _compose("controller=recurrent_ppo", "estimator=kalman", "regime=periodic_k2")
    with pytest.raises(ConfigError, match="'sensing=risk'"):
        _compose("controller=recurrent_ppo", "estimator=none", "sensing=risk")
    # Built directly, with a flow that runs an estimator: refused too, nothing trained.
    cfg = replace(_tiny(), train_if_missing=False)
    with pytest.raises(ConfigError, match="estimator=gru"):
        cfg.build(2, FlowSettings(estimator=GRUConfig(), trust_horizon=3))


def test_late_detections_are_marked_in_the_input() -> None:
    obs = np.zeros(27, dtype=np.float32)
    out = policy_input(obs, (3, 3), {0: (4, 5), 1: (3, 2)}, {0: 1, 1: 0}, 2)
    expected = np.zeros(27, dtype=np.float32)
    expected[(1 + 2) * 5 + 2 + 2] = 1.0  # only the late one: the current one is obs's own
    np.testing.assert_array_equal(out, expected)
    assert obs.sum() == 0
    assert policy_input(obs, (3, 3), {0: (4, 5)}, {}, 2) is obs


def test_the_training_env_applies_the_runners_sensing() -> None:
    env = SensedWorldEnv({"size": 10, "radius": 2, "n_xagents": 4, "epsilon": 0.0}, sensing_k=2)
    window = slice(0, 25)
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        t, done = 0, False
        while not done:
            view = env.env.view({})  # the static map alone
            if t % 2:  # blind: nothing but the static map
                np.testing.assert_array_equal(obs[window], view[window])
            obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
            t += 1
            done = terminated or truncated
    delayed = SensedWorldEnv({"size": 8, "radius": 3, "n_xagents": 3, "sensing_delay": 1})
    marked = 0
    for seed in range(5):
        delayed.reset(seed=seed)
        for _ in range(10):
            obs, _, terminated, truncated, _ = delayed.step(delayed.action_space.sample())
            marked += int(obs[:49].sum() > delayed.env.view({})[:49].sum())
            if terminated or truncated:
                break
    assert marked > 0  # a late detection reaches the policy's input


def test_numpy_actions_equal_sb3s_predict_over_episodes(
    trained: tuple[RecurrentPPOConfig, Path, object],
) -> None:
    cfg, _, model = trained
    # Spread the logits so that float32 rounding cannot decide an argmax.
    with torch.no_grad():
        model.policy.action_net.weight.mul_(50.0)  # type: ignore[attr-defined]
    state = {
        k: v
        for k, v in model.policy.state_dict().items()
        if k.startswith(ACTOR_PREFIXES)  # type: ignore[attr-defined]
    }
    features = cfg.features(2)
    assert features.planned_move and features.dim == 27 + 4
    controller = RecurrentPPOController(NumpyLstmPolicy.from_state(state), 2, features)
    seen: list[np.ndarray] = []
    step = controller.net.step

    def recorded(x: np.ndarray, h: np.ndarray, c: np.ndarray) -> object:
        seen.append(x.copy())
        return step(x, h, c)

    controller.net.step = recorded  # type: ignore[method-assign]
    # The training env (the policy's input) and, in lockstep, the same world's observation as
    # the runner hands it to the controller (no input parts added).
    env = SensedWorldEnv(cfg.env.env_kwargs(2), cfg.env.sensing_k, features)
    plain = SensedWorldEnv(cfg.env.env_kwargs(2), cfg.env.sensing_k)
    steps = changed = planned = 0
    for seed in range(6):
        x, _ = env.reset(seed=seed)
        obs, _ = plain.reset(seed=seed)
        world = plain.env
        controller.reset(
            Briefing(world.grid_map, world.agent_pos, world.goal, world.radius), world.goal_field
        )
        lstm, start, done, t = None, np.ones(1, dtype=bool), False, 0
        while not done:
            theirs, lstm = model.predict(x, state=lstm, episode_start=start, deterministic=True)  # type: ignore[attr-defined]
            start = np.zeros(1, dtype=bool)
            ours = controller.act(Percept(t, obs, world.agent_pos, {}), [])
            np.testing.assert_array_equal(seen[-1], x)  # the input it was trained on
            np.testing.assert_array_equal(x[:27], obs)
            assert x[27:].sum() == 1.0  # the planned move, one-hot (the goal ends the episode)
            planned += int(x[27 + world.goal_field.next_action(_flat(world))] == 1.0)
            assert ours == int(theirs), (seed, t)
            np.testing.assert_allclose(controller.h, lstm[0].ravel(), rtol=1e-4, atol=1e-5)
            x, _, terminated, truncated, _ = env.step(ours)
            obs, *_ = plain.step(ours)
            done, t, steps = terminated or truncated, t + 1, steps + 1
        changed += int(np.any(controller.h))
    assert steps > 30 and changed  # the state is carried along and reset at each episode
    assert planned == steps  # the one-hot is the shortest path's next move


def _flat(world: object) -> int:
    pos = world.agent_pos  # type: ignore[attr-defined]
    return int(pos[0] * world.size + pos[1])  # type: ignore[attr-defined]


def test_the_previous_window_is_the_inputs_window_of_the_step_before() -> None:
    cfg = replace(_tiny(), previous_window=True)
    features = cfg.features(2)
    assert features.dim == 27 + 25 + 4
    env = SensedWorldEnv(cfg.env.env_kwargs(2), 1, features)
    x, _ = env.reset(seed=3)
    np.testing.assert_array_equal(x[27:52], x[:25])  # the first step: the current one
    for _ in range(5):
        before = x
        x, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            break
        np.testing.assert_array_equal(x[27:52], before[:25])
    keys = {
        models.model_key("recurrent_ppo", c.spec(2))
        for c in (_tiny(), cfg, replace(_tiny(), planned_move=False))
    }
    assert len(keys) == 3  # the input's parts are part of the model's key


def test_training_repeats_exactly_and_the_sidecar_holds_curve_and_wall_time(
    tmp_path: Path, trained: tuple[RecurrentPPOConfig, Path, object]
) -> None:
    cfg, path, _ = trained
    again = tmp_path / path.name
    train_recurrent_ppo(cfg, 2, again, progress=False)
    a = torch.load(path, weights_only=True)
    b = torch.load(again, weights_only=True)
    assert a.keys() == b.keys() and any(k.startswith("lstm_actor.") for k in a)
    for k in a:
        assert torch.equal(a[k], b[k]), k
    sides = [json.loads(p.with_suffix(".json").read_text()) for p in (path, again)]
    for key in ("eval_curve", "rollout_curve", "timesteps"):
        assert sides[0]["training"][key] == sides[1]["training"][key], key
    training = sides[0]["training"]
    assert training["eval_curve"] and training["rollout_curve"]
    assert training["timesteps"] >= cfg.train.total_timesteps
    assert training["wall_s"] > 0
    assert sides[0]["obs_dim"] == 31 and sides[0]["spec"]["env"]["sensing_k"] == 2
    assert sides[0]["spec"]["planned_move"] and not sides[0]["spec"]["previous_window"]
    # An untrained model differs: the training changed the weights.
    fresh = make_model(cfg, 2).policy.state_dict()
    assert not torch.equal(fresh["lstm_actor.weight_ih_l0"], a["lstm_actor.weight_ih_l0"])


def test_build_finds_the_model_and_refuses_what_does_not_fit(
    tmp_path: Path, trained: tuple[RecurrentPPOConfig, Path, object]
) -> None:
    cfg, path, _ = trained
    found = replace(cfg, model_dir=str(path.parent), train_if_missing=False)
    assert found.build(2).net.obs_dim == 31
    with pytest.raises(ModelError, match="no RecurrentPPO model for radius 4"):
        found.build(4)
    state = torch.load(path, weights_only=True)
    wrong = tmp_path / f"{models.model_key('recurrent_ppo', cfg.spec(3))}.pt"
    models.save(wrong, state, "recurrent_ppo", cfg.spec(3), {"obs_dim": 31})
    with pytest.raises(ModelError, match="does not fit radius 3"):
        load_policy(cfg, 3, wrong)


def test_it_decides_every_step_of_a_runners_episodes(
    tmp_path: Path, trained: tuple[RecurrentPPOConfig, Path, object]
) -> None:
    cfg, path, _ = trained
    rppo = replace(cfg, model_dir=str(path.parent), train_if_missing=False)
    run = tiny_config(
        radius=2,
        episodes=8,
        env={"n_xagents": 2},
        sensing=PeriodicSensingConfig(k=2),
        controller=rppo,
        record_steps=True,
    )
    run_job(run, tmp_path / "run")
    table = pd.read_csv(tmp_path / "run" / "episodes.csv")
    assert (table["controller"] == "recurrent_ppo").all() and len(table) == 8
    assert (table["sensing_blind_steps"] > 0).any()
    branches = table[["steps_observed", "steps_estimating", "steps_shortest"]].sum(axis=1)
    assert (branches == table["steps"]).all() and table["steps_estimating"].sum() == 0
    steps = pd.read_csv(tmp_path / "run" / "steps.csv")
    assert len(steps) == table["steps"].sum()


def test_two_oagents_each_carry_their_own_lstm_state(
    tmp_path: Path, trained: tuple[RecurrentPPOConfig, Path, object]
) -> None:
    cfg, path, _ = trained
    rppo = replace(cfg, model_dir=str(path.parent), train_if_missing=False)
    run = tiny_config(
        radius=2,
        episodes=4,
        env={"n_xagents": 2, "n_oagents": 2},
        sensing=PeriodicSensingConfig(k=2),
        controller=rppo,
    )
    run_job(run, tmp_path / "m2")
    table = pd.read_csv(tmp_path / "m2" / "episodes.csv")
    assert len(table) == 4 and (table["n_oagents"] == 2).all()
    assert (table["controller"] == "recurrent_ppo").all()
    # The team runner's flows: one controller each, each with its own LSTM state.
    parts = episode_parts(run)
    agents, _ = team_agents(run, parts)
    first, second = (a.controller for a in agents)
    assert isinstance(second, RecurrentPPOController) and first is not second
    assert flow_settings(run).active is False
    env = run.env.build_team(run.size, parts.labels.radius)
    run_team_episode(env, agents, run.seed, WARMUP_EPISODE, parts.labels, EpisodeMonitor())
    assert first.h is not second.h and np.any(first.h) and np.any(second.h)
    assert not np.allclose(first.h, second.h)  # different windows, different memories


def test_the_awareness_report_pairs_it_with_the_game_controllers_none(tmp_path: Path) -> None:
    """Known answers: its cell is its own (controller recurrent_ppo, budget -), paired per
    episode with game and estimator=none at eq. 9, never pooled into game's none."""
    from sabench.report import awareness
    from sabench.report.collect import Job

    frames, jobs = [], []
    cells = [
        # (name, controller config, estimator, sensing, collisions, steps)
        ("n9", {"name": "game", "max_risk": None}, "none", "fixed", [1, 1, 0, 0], [10] * 4),
        ("n5", {"name": "game", "max_risk": 0.05}, "none", "fixed", [0, 0, 0, 0], [12] * 4),
        ("g9", {"name": "game", "max_risk": None}, "gru", "fixed", [0, 1, 0, 0], [10] * 4),
        ("np", {"name": "game", "max_risk": None}, "none", "periodic", [2, 2, 2, 2], [9] * 4),
        ("r", {"name": "recurrent_ppo"}, "none", "fixed", [0, 0, 0, 1], [11, 12, 11, 12]),
        # A second seed with budgets only (as the confirmation runs): the loosest one pairs.
        ("n1", {"name": "game", "max_risk": 0.01}, "none", "fixed", [1, 1, 1, 1], [10] * 4),
        ("n1b", {"name": "game", "max_risk": 0.05}, "none", "fixed", [0, 0, 0, 0], [10] * 4),
        ("r1", {"name": "recurrent_ppo"}, "none", "fixed", [1, 0, 0, 0], [10] * 4),
    ]
    for name, controller, est, sensing, col, steps in cells:
        path = tmp_path / name
        path.mkdir()
        config = {"estimator": {"name": est}, "controller": controller}
        (path / "metadata.json").write_text(json.dumps({"config": config}))
        jobs.append(Job(path, "complete"))
        frames.append(
            pd.DataFrame(
                {
                    "radius": 3,
                    "sensing": sensing,
                    "sensing_k": 2.0 if sensing == "periodic" else np.nan,
                    "detect_prob": 1.0,
                    "sensing_delay": 0,
                    "size": 15,
                    "seed": int(name.startswith(("n1", "r1"))),
                    "controller": controller["name"],
                    "job": name,
                    "estimator": est,
                    "episode": range(4),
                    "map_id": [f"m{i}" for i in range(4)],
                    "collisions_agent": col,
                    "steps": steps,
                }
            )
        )
    episodes = pd.concat(frames, ignore_index=True)
    out = awareness.table(episodes, jobs, seed=0, n_boot=100)
    second = out[(out["seed"] == 1) & (out["controller"] == "recurrent_ppo")].iloc[0]
    assert second.collisions_diff == pytest.approx(0.25) and second.paired == 4  # minus 0.05's
    out = out[out["seed"] == 0]
    fixed = out[out["regime"] == "fixed, r=3"].set_index(["controller", "estimator", "budget"])
    ours = fixed.loc[("recurrent_ppo", "none", "-")]
    assert ours.collisions == 0.25 and ours.paired == 4 and ours.belief == "-"
    assert ours.collisions_diff == pytest.approx(0.25 - 0.5)
    assert ours.steps_diff == pytest.approx(1.5)
    none9 = fixed.loc[("game", "none", "eq. 9")]
    assert none9.collisions == 0.5 and none9.episodes == 4  # game's none is left as it was
    assert fixed.loc[("game", "gru", "eq. 9")].collisions_diff == pytest.approx(-0.25)
    text = awareness.markdown(out)
    assert "| recurrent_ppo | none | - |" in text
