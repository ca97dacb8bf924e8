"""Imperfect sensors: missed, displaced and late detections, on a stream of their own."""

from __future__ import annotations

import numpy as np
import pytest

from sabench.controllers import Briefing
from sabench.envs import GridWorldEnv
from sabench.errors import ConfigError
from sabench.estimators import ESTIMATORS


def _play(env: GridWorldEnv, seed: int, steps: int = 25):
    """Fixed actions; per step the x-agents' true cells and what the o-agent is told."""
    _, info = env.reset(seed=seed)
    true, told = [env.xagent_pos], [env.observed_cells()]
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(int(rng.integers(4)))
        true.append(env.xagent_pos)
        told.append(env.observed_cells())
        if term or trunc:
            break
    return info["map_id"], true, told


def test_noise_changes_no_world_and_no_path() -> None:
    kwargs = {"size": 12, "radius": 4, "n_xagents": 3}
    for seed in range(5):
        base = _play(GridWorldEnv(**kwargs), seed)
        noisy = _play(
            GridWorldEnv(**kwargs, detect_prob=0.5, position_noise=0.5, sensing_delay=2), seed
        )
        assert base[0] == noisy[0] and base[1] == noisy[1]


def test_perfect_settings_are_today_s_sensing() -> None:
    kwargs = {"size": 12, "radius": 4, "n_xagents": 3}
    for seed in range(3):
        assert _play(GridWorldEnv(**kwargs), seed) == _play(
            GridWorldEnv(**kwargs, detect_prob=1.0, position_noise=0.0, sensing_delay=0), seed
        )


def test_missed_displaced_and_late_detections() -> None:
    kwargs = {"size": 12, "radius": 11, "n_xagents": 3, "obstacle_density": 0.0}
    perfect = _play(GridWorldEnv(**kwargs), 1)
    # Never detected.
    assert not any(_play(GridWorldEnv(**kwargs, detect_prob=0.0), 1)[2])
    # Always displaced: a free neighbour of the true cell, never the cell itself.
    _, true, told = _play(GridWorldEnv(**kwargs, position_noise=1.0), 1)
    for cells, seen in zip(true, told, strict=True):
        for i, (r, c) in seen.items():
            tr, tc = cells[i]
            assert abs(r - tr) + abs(c - tc) == 1
    # Late by two steps: what is told at t is what was seen at t - 2.
    _, _, late = _play(GridWorldEnv(**kwargs, sensing_delay=2), 1)
    assert late[:2] == [{}, {}] and late[2:] == perfect[2][:-2]
    # Half the detections missed.
    _, _, half = _play(GridWorldEnv(**kwargs, detect_prob=0.5), 1, steps=40)
    full = sum(len(s) for s in _play(GridWorldEnv(**kwargs), 1, steps=40)[2])
    assert 0.3 * full < sum(len(s) for s in half) < 0.7 * full


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"detect_prob": 1.5}, "'detect_prob' must be a probability in [0, 1]"),
        ({"position_noise": -0.1}, "'position_noise' must be a probability"),
        ({"sensing_delay": -1}, "'sensing_delay' must be an integer >= 0"),
    ],
)
def test_bad_sensor_values_are_refused(kwargs, needle) -> None:
    with pytest.raises(ConfigError) as err:
        GridWorldEnv(**kwargs)
    assert needle in str(err.value)


@pytest.mark.parametrize("name", ["gru", "kalman", "goal", "last_action", "stationary"])
def test_estimators_take_a_reported_jump(name: str) -> None:
    """A displaced detection is not a legal move: every estimator takes it without error and
    still predicts from the reported cell."""
    env = GridWorldEnv(size=12, radius=3, obstacle_density=0.0)
    env.reset(seed=0)
    est = ESTIMATORS[name]().build()
    est.reset(Briefing(env.grid_map, env.agent_pos, env.goal, 3))
    est.observe(0, {0: (5, 5)})
    est.observe(1, {0: (5, 6)})
    est.observe(2, {0: (7, 7)})  # a jump of three cells
    dist = est.predict(0, 2, 1)
    assert dist and abs(sum(dist.values()) - 1.0) < 1e-6
    assert est.rollout(0, 2).origin == (7, 7)
