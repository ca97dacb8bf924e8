"""The many-o-agent env as the PettingZoo ecosystem takes it.

PettingZoo's own checks (``parallel_api_test``, ``parallel_seed_test``, ``api_test``,
``render_test``, ``max_cycles_test``) on :func:`sabench.parallel_env` and on the module layout of
:mod:`sabench.envs.team`; SuperSuit's recipe for agents that leave; what an action may be; no
ground truth in the infos; and one o-agent stepping exactly as the single-agent env.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator

import numpy as np
import pytest
import supersuit as ss
import torch
from gymnasium.utils import seeding
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
)
from pettingzoo.utils.conversions import parallel_to_aec

import sabench
from sabench.envs import GridWorldEnv, team
from sabench.envs.parallel import GridWorldParallelEnv
from sabench.errors import ConfigError

SMALL = {"size": 10, "n_xagents": 2}


@pytest.fixture
def fixed_entropy(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """An unseeded ``seeding.np_random()`` (what gymnasium's ``Env.np_random`` and
    ``TeamGridWorld.reset(None)`` call) seeded from a fixed number instead of the OS's entropy;
    so the unseeded draws of envs and spaces repeat."""
    real = seeding.np_random

    def fixed(seed: int | None = None) -> tuple[np.random.Generator, int]:
        return real(20240 if seed is None else seed)

    monkeypatch.setattr(seeding, "np_random", fixed)
    yield


# ----------------------------------------------------------------------------- PettingZoo tests


def test_the_module_layout_passes_the_parallel_api_and_seed_tests() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the API test warns on a wrong key set: fail on it
        parallel_api_test(team.parallel_env(n_oagents=4, size=10, n_xagents=3), 300)
    parallel_seed_test(lambda: team.parallel_env(n_oagents=3, **SMALL))
    assert isinstance(team.parallel_env(), GridWorldParallelEnv)


def test_the_aec_envs_pass_the_api_test() -> None:
    api_test(parallel_to_aec(sabench.parallel_env(n_oagents=3, **SMALL)), 300)
    api_test(team.env(n_oagents=3, **SMALL), 300)
    api_test(team.raw_env(n_oagents=2, size=8), 100)


def test_render_test_passes_and_human_prints_the_ansi_grid(
    capsys: pytest.CaptureFixture[str],
) -> None:
    render_test(lambda render_mode=None: team.env(render_mode=render_mode, size=8))
    capsys.readouterr()
    text = sabench.parallel_env(render_mode="ansi", size=8)
    human = sabench.parallel_env(render_mode="human", size=8)
    text.reset(seed=3)
    human.reset(seed=3)  # human: printed at every reset and step
    assert capsys.readouterr().out == text.render() + "\n\n"
    assert human.render() is None and capsys.readouterr().out == text.render() + "\n\n"
    text.step(dict.fromkeys(text.agents, 1))
    human.step(dict.fromkeys(human.agents, 1))
    assert capsys.readouterr().out == text.render() + "\n\n"
    picture = sabench.parallel_env(render_mode="rgb_array", size=8)
    picture.reset(seed=3)
    image = picture.render()
    assert isinstance(image, np.ndarray) and image.dtype == np.uint8
    assert image.shape == (8 * 64, 8 * 64, 3)
    with pytest.raises(ConfigError, match="'render_mode' must be one of"):
        sabench.parallel_env(render_mode="rgb")


def test_max_cycles_test_passes_on_the_module(fixed_entropy: None) -> None:
    # PettingZoo's test resets unseeded and counts each agent's turns: an o-agent that reaches
    # its goal within the 4 cycles would fail it, so the entropy is fixed (fixture).
    max_cycles_test(team)
    assert sabench.parallel_env(max_cycles=7).world.max_steps == 7
    assert sabench.parallel_env(max_cycles=7, max_steps=7).world.max_steps == 7
    with pytest.raises(ConfigError, match="'max_cycles' is PettingZoo's name of 'max_steps'"):
        sabench.parallel_env(max_cycles=7, max_steps=8)
    with pytest.raises(ConfigError, match="'max_steps'"):
        sabench.parallel_env(max_cycles=0)


# ----------------------------------------------------------------------------- SuperSuit


def test_supersuit_black_death_vec_env_runs_through_episode_ends() -> None:
    env = ss.black_death_v3(sabench.parallel_env(n_oagents=3, size=8, n_xagents=2, max_steps=20))
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    vec = ss.concat_vec_envs_v1(vec, 2, num_cpus=0, base_class="gymnasium")
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (6, 7 * 7 + 2) and obs.dtype == np.float32
    rng = np.random.default_rng(0)
    ends = np.zeros(6, dtype=int)
    for _ in range(200):
        obs, rewards, _, _, infos = vec.step(rng.integers(4, size=6))
        assert obs.shape == (6, 51) and np.isfinite(obs).all() and np.isfinite(rewards).all()
        ends += ["terminal_observation" in info for info in infos]
    assert (ends >= 5).all(), ends  # every agent of both envs went through 5+ episode ends


def test_a_step_after_the_end_returns_empty_dicts_and_refuses_actions() -> None:
    env = sabench.parallel_env(n_oagents=2, size=8, max_steps=3)
    with pytest.raises(RuntimeError, match=r"call reset\(\) before step\(\)"):
        env.step({})
    env.reset(seed=0)
    for _ in range(3):
        env.step(dict.fromkeys(env.agents, 0))
    assert env.agents == []
    assert env.step({}) == ({}, {}, {}, {}, {})
    assert env.step({}) == ({}, {}, {}, {}, {})
    with pytest.raises(ValueError, match=r"unknown or done \['oagent_0'\].*call reset\(\)"):
        env.step({"oagent_0": 0})
    obs, _ = env.reset(seed=1)
    assert env.agents == ["oagent_0", "oagent_1"] and set(obs) == set(env.agents)


# ----------------------------------------------------------------------------- actions


def test_integer_actions_of_every_kind_are_taken_and_others_refused() -> None:
    kinds = [2, np.int64(2), np.uint8(2), np.array(2), np.array(2, dtype=np.int16)]
    kinds += [torch.tensor(2), torch.tensor(2, dtype=torch.uint8)]
    plain = sabench.parallel_env(n_oagents=len(kinds), size=12, n_xagents=2)
    other = sabench.parallel_env(n_oagents=len(kinds), size=12, n_xagents=2)
    plain.reset(seed=4)
    other.reset(seed=4)
    got = other.step(dict(zip(other.agents, kinds, strict=True)))
    want = plain.step(dict.fromkeys(plain.agents, 2))
    assert got[1:4] == want[1:4]
    assert all(np.array_equal(got[0][a], want[0][a]) for a in want[0])
    env = sabench.parallel_env(n_oagents=2, size=8)
    env.reset(seed=0)
    bad = [True, np.True_, 1.0, np.float32(1), np.array(1.0), np.array([1]), "1", None, 4, -1]
    bad += [torch.tensor(1.0), torch.tensor(True), torch.tensor([1])]
    for action in bad:
        with pytest.raises(ValueError, match="oagent_1's action must be 0 up") as refused:
            env.step({"oagent_0": 0, "oagent_1": action})
        assert repr(action) in str(refused.value) and "a numpy integer scalar" in str(refused.value)
        assert env.world.steps == 0  # nothing moved
    stay = sabench.parallel_env(n_oagents=2, size=8, stay_action=True)
    stay.reset(seed=0)
    stay.step({"oagent_0": np.int32(4), "oagent_1": torch.tensor(4)})
    assert stay.world.steps == 1


# ----------------------------------------------------------------------------- infos


def _episode_infos(env: GridWorldParallelEnv, seed: int) -> Iterator[dict]:
    """Every info of one episode under random actions, the reset's first."""
    rng = np.random.default_rng(seed)
    _, infos = env.reset(seed=seed)
    yield from infos.values()
    while env.agents:
        _, _, _, _, infos = env.step({a: int(rng.integers(4)) for a in env.agents})
        yield from infos.values()


def test_infos_hold_no_ground_truth_unless_asked() -> None:
    env = sabench.parallel_env(n_oagents=3, size=10, n_xagents=4)
    keys = {frozenset(info) for seed in range(5) for info in _episode_infos(env, seed)}
    assert keys == {
        frozenset({"shortest_path", "map_id", "observed"}),
        frozenset({"collisions", "observed"}),
    }
    aec = team.env(n_oagents=3, size=10, n_xagents=4)
    aec.reset(seed=0)
    for agent in aec.agent_iter():
        assert "xagents" not in aec.infos[agent]
        aec.step(None if aec.terminations[agent] or aec.truncations[agent] else 0)
    truth = sabench.parallel_env(n_oagents=3, size=10, n_xagents=4, info_truth=True)
    _, infos = truth.reset(seed=0)
    assert all(i["xagents"] == tuple(truth.world.xagent_pos) for i in infos.values())
    _, _, _, _, infos = truth.step(dict.fromkeys(truth.agents, 1))
    assert all(i["xagents"] == tuple(truth.world.xagent_pos) for i in infos.values())
    with pytest.raises(ConfigError, match="'info_truth' must be True or False"):
        sabench.parallel_env(info_truth="yes")
    with pytest.raises(ConfigError, match=r"unknown argument.*'info_truth', 'max_cycles'"):
        sabench.parallel_env(sise=10)


# ----------------------------------------------------------------------------- one o-agent


def _step_both(
    single: GridWorldEnv, par: GridWorldParallelEnv, seed: int | None, rng: np.random.Generator
) -> int:
    """One episode of both envs with the same actions, compared at every step; 1 if it ended at
    the goal with an x-agent in sight (a terminal observation that shows one), else 0."""
    obs, info = single.reset(seed=seed)
    pobs, pinfos = par.reset(seed=seed)
    assert np.array_equal(obs, pobs["oagent_0"])
    assert (info["map_id"], info["observed"]) == (
        pinfos["oagent_0"]["map_id"],
        pinfos["oagent_0"]["observed"],
    )
    while True:
        a = int(rng.integers(4))
        obs, reward, term, trunc, info = single.step(a)
        pobs, prew, pterm, ptrunc, pinfos = par.step({"oagent_0": a})
        assert np.array_equal(obs, pobs["oagent_0"])
        assert (reward, term, trunc) == (prew["oagent_0"], pterm["oagent_0"], ptrunc["oagent_0"])
        assert (info["collisions"], info["observed"]) == (
            pinfos["oagent_0"]["collisions"],
            pinfos["oagent_0"]["observed"],
        )
        if term or trunc:
            assert par.agents == []
            return int(term and bool(info["observed"]))


def test_one_oagent_steps_as_the_single_agent_env_seeded_and_unseeded(fixed_entropy: None) -> None:
    args = {"size": 8, "radius": 3, "obstacle_density": 0.1, "n_xagents": 4}
    single = GridWorldEnv(**args)
    par = sabench.parallel_env(n_oagents=1, **args)
    rng = np.random.default_rng(0)
    seen_at_goal = 0
    # Unseeded from the start (the fixture's entropy for both), then seeded and unseeded after.
    for seed in [None, None, 5, None, None, 11, None, *range(20, 40)]:
        seen_at_goal += _step_both(single, par, seed, rng)
    assert seen_at_goal >= 3  # the terminal observations compared held x-agents
    # The extra o-agents change nothing of that: unseeded episodes are the same world for all m.
    envs = {m: sabench.parallel_env(n_oagents=m, size=12, n_xagents=3) for m in (1, 2, 4)}
    for env in envs.values():
        env.reset(seed=9)
    for _ in range(5):
        for env in envs.values():
            env.reset()
        one, two, four = (envs[m].world for m in (1, 2, 4))
        assert one.world.map_id == two.world.map_id == four.world.map_id
        assert one.xagent_pos == two.xagent_pos == four.xagent_pos
        assert two.oagent_pos == four.oagent_pos[:2] and one.oagent_pos == four.oagent_pos[:1]
