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


# --- Sightings keep their time -----------------------------------------------------------------


def test_a_late_detection_says_how_old_it_is_and_is_no_current_occupancy() -> None:
    """With sensing_delay = 2 the env reports at t what it sensed at t - 2, with age 2, and its
    window marks none of it: it is the perfect env's window without its x-agents."""
    kwargs = {"size": 12, "radius": 5, "n_xagents": 3, "obstacle_density": 0.1}
    env, perfect = GridWorldEnv(**kwargs, sensing_delay=2), GridWorldEnv(**kwargs)

    def without_xagents(obs: np.ndarray) -> np.ndarray:
        out = obs.copy()
        (r, c), w = perfect.agent_pos, 2 * 5 + 1
        for xr, xc in perfect.observed_cells().values():
            out[(xr - r + 5) * w + xc - c + 5] = 0.0
        return out

    obs, _ = env.reset(seed=1)
    clear, _ = perfect.reset(seed=1)
    assert env.observed_ages() == {} and np.array_equal(obs, without_xagents(clear))
    rng = np.random.default_rng(1)
    late_steps = marked_steps = 0
    for _ in range(30):
        a = int(rng.integers(4))
        obs, _, term, trunc, _ = env.step(a)
        clear, *_ = perfect.step(a)
        ages = env.observed_ages()
        assert set(ages) == set(env.observed_cells())
        assert all(age == 2 for age in ages.values())
        late_steps += bool(ages)
        marked_steps += not np.array_equal(clear, without_xagents(clear))
        assert np.array_equal(obs, without_xagents(clear))
        assert perfect.observed_ages() == dict.fromkeys(perfect.observed_cells(), 0)
        if term or trunc:
            break
    assert late_steps >= 3 and marked_steps >= 3  # the check saw x-agents in both envs


def test_an_x_agent_remembers_the_goal_it_held_at_each_step() -> None:
    env = GridWorldEnv(size=8, radius=0, obstacle_density=0.0, epsilon=0.0)
    env.reset(seed=3)
    policy = env.xagent_policies[0]
    goals = [policy.goal]
    for _ in range(40):
        env.step(0)
        goals.append(policy.goal)
    assert len(set(goals)) > 2, "the x-agent should reach and redraw its goal"
    assert policy.moves == 40
    assert [policy.goal_after(m) for m in range(41)] == goals


def _flow(estimator: str, trust_horizon: int = 7):
    from sabench.controllers import GameConfig, SituationalAgent

    env = GridWorldEnv(size=12, radius=3, obstacle_density=0.0)
    env.reset(seed=0)
    agent = SituationalAgent(GameConfig().build(3, None), ESTIMATORS[estimator]().build(), 7)
    agent.reset(Briefing(env.grid_map, (0, 0), (11, 11), 3), env)
    return env, agent


@pytest.mark.parametrize("name", ["last_action", "kalman", "gru", "goal", "oracle"])
def test_a_late_sighting_is_handed_over_as_an_estimate_from_its_own_step(name: str) -> None:
    """A sighting of age 2 at step 6 is folded in as a sighting of step 4 and handed to the
    controller as an estimate (no current cell, age 2): the prediction two steps ahead of it."""
    from sabench.controllers import Branch, Percept

    env, agent = _flow(name)
    window = np.zeros(51, dtype=np.float32)
    for t, cell in ((2, (2, 2)), (3, (2, 3))):
        agent.prepare(Percept(t + 2, window, (0, 0), {0: cell}, {0: 2}))
    branch, beliefs, _ = agent.prepare(Percept(6, window, (0, 0), {0: (2, 4)}, {0: 2}))
    assert branch == Branch.ESTIMATING
    (belief,) = beliefs
    assert belief.cell is None and belief.steps_since_seen == 2
    track = agent.estimator.tracks[0]
    assert (track.cell, track.t, track.length) == ((2, 4), 4, 3)  # a track of steps 2, 3, 4
    reference = ESTIMATORS[name]().build()
    reference.reset(Briefing(env.grid_map, (0, 0), (11, 11), 3), env)
    for t, cell in ((2, (2, 2)), (3, (2, 3)), (4, (2, 4))):
        reference.observe(t, {0: cell})
    assert dict(belief.cells) == pytest.approx(dict(reference.predict(0, 6, 0)))
    assert dict(belief.next_cells) == pytest.approx(dict(reference.predict(0, 6, 1)))


def test_a_late_sighting_older_than_the_trust_horizon_is_not_acted_on() -> None:
    from sabench.controllers import Branch, Percept

    _, agent = _flow("last_action")
    agent.trust_horizon = 1
    window = np.zeros(51, dtype=np.float32)
    branch, beliefs, _ = agent.prepare(Percept(5, window, (0, 0), {0: (2, 4)}, {0: 2}))
    assert branch == Branch.SHORTEST and not beliefs


def test_without_an_estimator_a_late_sighting_is_not_a_current_one() -> None:
    """`none` predicts nothing: a late detection tells it nothing about now."""
    from sabench.controllers import Branch, Percept

    _, agent = _flow("none")
    window = np.zeros(51, dtype=np.float32)
    branch, beliefs, _ = agent.prepare(Percept(5, window, (0, 0), {0: (2, 4)}, {0: 1}))
    assert branch == Branch.SHORTEST and not beliefs
    branch, beliefs, _ = agent.prepare(Percept(6, window, (0, 0), {0: (2, 5)}))
    assert branch == Branch.OBSERVED and beliefs[0].cell == (2, 5)
