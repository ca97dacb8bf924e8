"""``estimator.model=PATH`` / ``controller.model=PATH``: a saved model by its path."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from sabench import models
from sabench.config import register_configs, to_run_config
from sabench.errors import ConfigError
from sabench.estimators import GRUConfig
from sabench.estimators.gru import GRUData
from sabench.preflight import CONF_DIR, preflight

#: The committed DQN of radius 3 (GRU live, trust horizon 7), found by its sidecar.
DQN_R3 = next(
    p.with_suffix(".pt")
    for p in sorted(models.BASELINE_MODELS.glob("dqn-*.json"))
    if json.loads(p.read_text())["spec"]["radius"] == 3
)


def _cfg(*overrides: str):
    register_configs()
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        return to_run_config(compose("config", overrides=list(overrides)))


@pytest.fixture(scope="module")
def tiny_gru(tmp_path_factory) -> Path:
    data = GRUData(n_train=20, n_val=10, length=40)
    cfg = GRUConfig(hidden=8, max_epochs=1, data=data)
    return cfg.train_model(tmp_path_factory.mktemp("models"))


def test_a_gru_by_path_brings_its_settings(tiny_gru: Path) -> None:
    cfg = _cfg(f"estimator.model={tiny_gru}")
    assert cfg.estimator.hidden == 8 and cfg.estimator.max_epochs == 1
    assert cfg.estimator.data.n_train == 20 and cfg.estimator.model_dir == str(tiny_gru.parent)
    assert cfg.estimator.model_path() == tiny_gru  # found by its key in its own folder
    assert cfg.estimator.build().net.hidden == 8


def test_the_run_records_the_model_s_settings(tiny_gru: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "sabench.run",
            f"estimator.model={tiny_gru}",
            "size=8",
            "episodes=3",
            "progress=false",
            f"hydra.run.dir={out}",
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["config"]["estimator"]["hidden"] == 8
    assert meta["config"]["estimator"]["model"] == str(tiny_gru)


@pytest.mark.parametrize(
    ("overrides", "needle"),
    [
        (["estimator.hidden=16"], "'estimator.hidden' is 16 but the model"),
        (["estimator.data.n_train=99"], "'estimator.data.n_train' is 99 but the model"),
    ],
)
def test_a_setting_against_the_model_is_refused(tiny_gru: Path, overrides, needle) -> None:
    with pytest.raises(ConfigError, match=needle):
        preflight([f"estimator.model={tiny_gru}", *overrides])


@pytest.mark.parametrize(
    ("overrides", "needle"),
    [
        (["controller=dqn", "radius=3", f"controller.model={DQN_R3}"], None),
        (["controller=dqn", "radius=5", f"controller.model={DQN_R3}"], "sees a window of radius 3"),
        (
            ["controller=dqn", "radius=3", "trust_horizon=2", f"controller.model={DQN_R3}"],
            "trust_horizon 7 (model) vs 2 (run)",
        ),
        ([f"estimator.model={DQN_R3}"], "is a dqn model; estimator=gru needs a gru model"),
        (["estimator.model=nowhere/gru-x.pt"], "no such model file"),
    ],
)
def test_a_dqn_by_path_and_mismatches(overrides, needle) -> None:
    if needle is None:
        assert preflight(overrides) == 1
        assert _cfg(*overrides).controller.model_dir == str(DQN_R3.parent)
        return
    with pytest.raises(ConfigError) as err:
        preflight(overrides)
    assert needle in str(err.value) and "\n" not in str(err.value)
