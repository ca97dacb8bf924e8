"""The DQN controller: SB3 training, numpy inference equal to SB3's, saved and refused models."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from sabench import models
from sabench.controllers import Branch, DQNConfig, FlowSettings
from sabench.controllers.dqn import load_qnet, mark_beliefs
from sabench.controllers.dqn_train import FlowTrainingEnv, train_dqn
from sabench.errors import ModelError
from sabench.estimators import GRUConfig, KalmanConfig, LastActionConfig, NoneConfig
from sabench.percept import XAgentBelief
from sabench.runner import run_job
from tests.helpers import tiny_config, without_timing


def _tiny(**train: object) -> DQNConfig:
    cfg = DQNConfig()
    cfg.env.size = 8
    cfg.train = replace(
        cfg.train,
        total_timesteps=600,
        learning_starts=100,
        eval_freq=300,
        eval_episodes=2,
        target_update_interval=200,
        **train,  # type: ignore[arg-type]
    )
    return cfg


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[DQNConfig, Path, object]:
    torch.set_num_threads(1)
    cfg = _tiny()
    out = tmp_path_factory.mktemp("dqn")
    path = out / f"{models.model_key('dqn', cfg.spec(2))}.pt"
    model = train_dqn(cfg, 2, path, progress=False)
    return cfg, path, model


def _observations(n: int, dim: int) -> np.ndarray:
    rng = np.random.default_rng(0)
    obs = (rng.random((n, dim)) < 0.25).astype(np.float32)
    obs[:, -2:] = rng.uniform(-1, 1, (n, 2))
    return obs


def test_numpy_actions_equal_sb3s(trained: tuple[DQNConfig, Path, object]) -> None:
    cfg, path, model = trained
    net = load_qnet(cfg, 2, path)
    obs = _observations(300, 27)
    ours = [net.act(o) for o in obs]
    theirs = [int(model.predict(o, deterministic=True)[0]) for o in obs]  # type: ignore[attr-defined]
    assert ours == theirs
    q_sb3 = model.q_net(torch.from_numpy(obs)).detach().numpy()  # type: ignore[attr-defined]
    np.testing.assert_allclose(
        np.stack([net.q_values(o) for o in obs]), q_sb3, rtol=1e-5, atol=1e-5
    )


def test_sidecar_records_shape_curve_and_versions(trained: tuple[DQNConfig, Path, object]) -> None:
    _, path, _ = trained
    sidecar = json.loads(path.with_suffix(".json").read_text())
    assert sidecar["obs_dim"] == 27
    assert sidecar["spec"]["radius"] == 2
    assert sidecar["training"]["eval_curve"]
    assert sidecar["code"]["torch"].startswith("2.")


def test_training_is_reproducible(tmp_path: Path, trained: tuple[DQNConfig, Path, object]) -> None:
    cfg, path, _ = trained
    again = tmp_path / path.name
    train_dqn(cfg, 2, again, progress=False)
    a = torch.load(path, weights_only=True)
    b = torch.load(again, weights_only=True)
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    # The evaluation env is seeded too: the learning curve in the sidecar repeats.
    curve = [json.loads(p.with_suffix(".json").read_text())["training"] for p in (path, again)]
    assert curve[0] == curve[1]


def test_build_finds_the_model_and_refuses_what_does_not_fit(
    tmp_path: Path, trained: tuple[DQNConfig, Path, object]
) -> None:
    cfg, path, _ = trained
    found = replace(cfg, model_dir=str(path.parent), train_if_missing=False)
    assert found.build(2).net.obs_dim == 27
    with pytest.raises(ModelError, match="no DQN model for radius 4"):
        found.build(4)
    # Weights of radius 2 saved under the key of radius 3: the shape check refuses them.
    state = torch.load(path, weights_only=True)
    wrong = tmp_path / f"{models.model_key('dqn', cfg.spec(3))}.pt"
    models.save(wrong, state, "dqn", cfg.spec(3), {"obs_dim": 27})
    with pytest.raises(ModelError, match="does not fit radius 3"):
        load_qnet(cfg, 3, wrong)
    # A corrupted weights file.
    broken = tmp_path / "copy" / path.name
    broken.parent.mkdir()
    broken.write_bytes(path.read_bytes()[:-10] + b"0123456789")
    broken.with_suffix(".json").write_text(path.with_suffix(".json").read_text())
    with pytest.raises(ModelError, match="corrupted"):
        load_qnet(cfg, 2, broken)


def test_the_training_env_stops_only_at_decisions() -> None:
    env = FlowTrainingEnv({"size": 10, "radius": 2, "n_xagents": 2})
    _, info = env.reset(seed=1)
    assert info["observed"]
    for _ in range(50):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        if terminated or truncated:
            _, info = env.reset()
        assert info["observed"] or terminated or truncated


def test_estimated_xagents_are_marked_in_the_observation() -> None:
    obs = np.zeros(27, dtype=np.float32)
    belief = XAgentBelief(0, None, 2, {(3, 5): 0.7, (3, 4): 0.3}, {})
    marked = mark_beliefs(obs, (3, 3), 2, [belief])
    expected = np.zeros(27, dtype=np.float32)
    expected[(0 + 2) * 5 + 2 + 2] = 1.0
    np.testing.assert_array_equal(marked, expected)
    assert obs.sum() == 0  # the env's observation is left alone


def test_dqn_runs_in_the_flow_and_radius_zero_is_the_shortest_path(
    tmp_path: Path, trained: tuple[DQNConfig, Path, object]
) -> None:
    cfg, path, _ = trained
    dqn = replace(cfg, model_dir=str(path.parent))
    run_job(
        replace(tiny_config(radius=2, episodes=20, env={"n_xagents": 2}), controller=dqn),
        tmp_path / "r2",
    )
    table = pd.read_csv(tmp_path / "r2" / "episodes.csv")
    assert (
        table[["steps_observed", "steps_estimating", "steps_shortest"]].sum(axis=1)
        == table["steps"]
    ).all()
    assert table["steps_observed"].sum() > 0
    # Radius 0: the DQN is never handed a decision, so every episode is the shortest path's.
    model0 = path.parent / f"{models.model_key('dqn', cfg.spec(0))}.pt"
    train_dqn(cfg, 0, model0, progress=False)
    run_job(replace(tiny_config(radius=0, episodes=10), controller=dqn), tmp_path / "d0")
    run_job(tiny_config(radius=0, episodes=10), tmp_path / "s0")
    a, b = (without_timing(pd.read_csv(tmp_path / n / "episodes.csv")) for n in ("d0", "s0"))
    cols = [c for c in a.columns if c not in ("controller", "decision_mem_kb")]
    pd.testing.assert_frame_equal(a[cols], b[cols])


def test_the_training_env_hands_over_estimating_steps_too() -> None:
    """With an estimator the DQN trains where it will decide: recently seen x-agents too."""
    flow = FlowSettings(estimator=LastActionConfig(), trust_horizon=3)
    env = FlowTrainingEnv({"size": 10, "radius": 2, "n_xagents": 2}, flow)
    env.reset(seed=1)
    hidden = 0
    for _ in range(400):
        branch = env._branch
        assert branch in (Branch.OBSERVED, Branch.ESTIMATING)
        if branch == Branch.ESTIMATING:
            hidden += 1
            assert not env.env.observed_cells()
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    assert hidden > 20
    # Without an estimator: observed steps only, as before.
    plain = FlowTrainingEnv({"size": 10, "radius": 2, "n_xagents": 2})
    plain.reset(seed=1)
    for _ in range(100):
        assert plain._branch == Branch.OBSERVED
        _, _, terminated, truncated, _ = plain.step(plain.action_space.sample())
        if terminated or truncated:
            plain.reset()


def test_the_model_key_holds_what_decides_the_steps_it_is_handed() -> None:
    cfg = DQNConfig()
    key = lambda flow: models.model_key("dqn", cfg.spec(3, flow))  # noqa: E731
    none = key(None)
    assert key(FlowSettings(NoneConfig(), 7)) == none  # no estimator: the key of old
    gru = key(FlowSettings(GRUConfig(), 7))
    assert len({none, gru, key(FlowSettings(KalmanConfig(), 7))}) == 3
    assert key(FlowSettings(GRUConfig(), 5)) != gru  # trust_horizon
    assert key(FlowSettings(GRUConfig(update_every=2), 7)) != gru  # update_every
    assert key(FlowSettings(GRUConfig(hidden=32), 7)) != gru  # the estimator's own model
    assert key(FlowSettings(GRUConfig(model_dir="/elsewhere"), 7)) == gru  # where it is looked for
