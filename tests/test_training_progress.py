"""Training on demand says it is alive when stderr is no terminal (a log, CI): plain lines.

On a terminal the trainers show a bar (tqdm, SB3's); elsewhere :class:`sabench.progress.
ProgressLines` writes a line every 10% of the work or every 15 s, whichever is rarer, and one
when the work ends. The tests shorten the 15 s to none where they count the lines.
"""

from __future__ import annotations

import io
import re
from dataclasses import replace
from pathlib import Path

import pytest

from sabench import models, progress
from sabench.controllers import DQNConfig
from sabench.controllers.dqn import train_dqn
from sabench.estimators import GRUConfig, StationaryConfig
from sabench.estimators.gru import GRUData
from sabench.estimators.training import train_gru
from sabench.progress import ProgressLines


def _tiny_gru(**changes: object) -> GRUConfig:
    base: dict[str, object] = {
        "hidden": 8,
        "max_epochs": 5,
        "patience": 5,
        "batch_size": 32,
        "data": GRUData(n_train=20, n_val=5, length=32),
    }
    return GRUConfig(**{**base, **changes})  # type: ignore[arg-type]


def _lines(err: str, what: str) -> list[str]:
    return [x for x in err.splitlines() if x.startswith(f"sabench: {what}: ")]


class _Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_a_line_when_both_a_tenth_and_15_s_have_passed(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    clock = _Clock()
    monkeypatch.setattr(progress.time, "monotonic", clock)
    lines = ProgressLines("work", 1000, "steps")
    assert lines.enabled  # capsys' stderr is no terminal
    clock.now += 60
    lines.update(50)  # a minute, but 5%: none
    lines.update(100)  # 10% and 60 s: one
    clock.now += 5
    lines.update(300)  # 30% but 5 s later: none
    clock.now += 20
    lines.update(301)  # 25 s and 20% more: one
    lines.close(1000, "all of it")
    assert _lines(capsys.readouterr().err, "work") == [
        "sabench: work: 100/1,000 steps (10%), 60 s",
        "sabench: work: 301/1,000 steps (30%), 85 s",
        "sabench: work: done, 1,000/1,000 steps in 85 s (all of it)",
    ]


def test_no_lines_on_a_terminal_or_when_progress_is_off(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    terminal = Terminal()
    monkeypatch.setattr("sys.stderr", terminal)
    monkeypatch.setattr(progress, "EVERY_SECONDS", 0.0)
    on_terminal = ProgressLines("work", 10, "steps")
    monkeypatch.setattr("sys.stderr", io.StringIO())
    off = ProgressLines("work", 10, "steps", enabled=False)
    for lines in (on_terminal, off):
        assert not lines.enabled
        for done in range(1, 11):
            lines.update(done)
        lines.close(10)
    assert "sabench: work" not in terminal.getvalue()


def test_gru_training_on_demand_says_so_then_shows_lines(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(models, "TRAINED_MODELS", tmp_path)
    monkeypatch.setattr(progress, "EVERY_SECONDS", 0.0)
    _tiny_gru(model_dir=str(tmp_path)).build()
    err = capsys.readouterr().err
    first = err.splitlines()[0]
    assert first.startswith("sabench: no GRU model gru-") and "training it now" in first
    lines = _lines(err, "train gru")
    assert re.fullmatch(r"sabench: train gru: 1/5 epochs \(20%\), \d+ s", lines[0])
    assert len(lines) == 6  # one per epoch (a fifth each), and the last
    assert re.fullmatch(
        r"sabench: train gru: done, 5/5 epochs in \d+ s "
        r"\(best validation loss [\d.]+ at epoch \d\)",
        lines[-1],
    )


def test_a_short_gru_training_writes_only_its_last_line(
    capsys: pytest.CaptureFixture[str],
) -> None:
    train_gru(_tiny_gru(max_epochs=3), None)  # 15 s never pass: no line before the last
    (line,) = _lines(capsys.readouterr().err, "train gru")
    assert line.startswith("sabench: train gru: done, 3/3 epochs in ")


def test_dqn_training_shows_steps_done_of_the_total(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(progress, "EVERY_SECONDS", 0.0)
    cfg = DQNConfig()
    cfg.env.size = 6
    cfg.train = replace(
        cfg.train,
        total_timesteps=300,
        learning_starts=50,
        eval_freq=150,
        eval_episodes=1,
        target_update_interval=100,
    )
    train_dqn(cfg, 1, None)
    lines = _lines(capsys.readouterr().err, "train dqn radius 1")
    assert lines[0] == "sabench: train dqn radius 1: 30/300 steps (10%), 0 s"
    assert len(lines) == 11  # every tenth, and the last
    assert re.fullmatch(
        r"sabench: train dqn radius 1: done, 300/300 steps in \d+ s "
        r"\(best evaluation reward -?[\d.]+\)",
        lines[-1],
    )


def test_a_calibration_shows_trajectories_done_of_the_total(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from sabench.conformal.calibration import calibrate

    monkeypatch.setattr(progress, "EVERY_SECONDS", 0.0)
    spec = {
        "version": 1,
        "estimator": {"name": "stationary", "horizon": 3},
        "model": None,
        "world": {
            "size": 8,
            "obstacle_density": 0.1,
            "epsilon": 0.1,
            "xagent_policy": "epsilon_shortest",
        },
        "episodes": 20,
        "seed": 0,
        "length": 32,
        "min_history": 4,
    }
    calibrate(StationaryConfig(horizon=3).build(), spec)
    lines = _lines(capsys.readouterr().err, "calibrate stationary")
    assert lines[0] == "sabench: calibrate stationary: 2/20 trajectories (10%), 0 s"
    assert len(lines) == 11
    assert lines[-1].startswith("sabench: calibrate stationary: done, 20/20 trajectories in ")
