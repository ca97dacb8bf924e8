"""Many o-agents: the team world, its PettingZoo interface, pooling and the team runner."""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hydra import compose, initialize_config_dir
from pettingzoo.test import parallel_api_test, parallel_seed_test

import sabench
from sabench.config import register_configs, to_run_config
from sabench.controllers import Percept, SituationalAgent
from sabench.controllers.dijkstra import DijkstraController
from sabench.envs import GridWorldEnv
from sabench.envs.team import TeamGridWorld
from sabench.errors import ConfigError
from sabench.estimators import KalmanEstimator
from sabench.monitor import EpisodeMonitor
from sabench.perception import pool
from sabench.preflight import CONF_DIR
from sabench.runner.episode import TEAM_COLUMNS, TIMING_COLUMNS, run_episode
from sabench.runner.job import episode_parts
from sabench.runner.team import run_team_episode
from sabench.runner.team_job import team_agents
from tests.helpers import run_tiny

ROOT = Path(__file__).resolve().parents[1]


def _cfg(*overrides: str):  # type: ignore[no-untyped-def]
    register_configs()
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        return to_run_config(compose("config", overrides=list(overrides)))


# ----------------------------------------------------------------------------- the world


@pytest.mark.parametrize(
    ("size", "radius", "density", "n_x"), [(15, 3, 0.1, 1), (12, 4, 0.3, 4), (10, 0, 0.1, 2)]
)
def test_one_oagent_steps_as_the_single_agent_env(
    size: int, radius: int, density: float, n_x: int
) -> None:
    single = GridWorldEnv(size=size, radius=radius, obstacle_density=density, n_xagents=n_x)
    team = TeamGridWorld(size=size, radius=radius, obstacle_density=density, n_xagents=n_x)
    rng = np.random.default_rng(1)
    for episode in range(15):
        obs, _ = single.reset(seed=episode)
        team.reset(seed=episode)
        tobs, seen = team.observe()
        assert np.array_equal(obs, tobs[0]) and seen[0] == single.observed_cells()
        done = False
        while not done:
            a = int(rng.integers(4))
            obs, reward, term, trunc, info = single.step(a)
            rewards, collisions, arrived, truncated = team.step([a])
            assert (rewards[0], collisions[0], arrived[0], truncated) == (
                reward,
                info["collisions"],
                term,
                trunc,
            )
            assert team.oagent_pos[0] == single.agent_pos
            assert team.xagent_pos == single.xagent_pos
            if not term:
                tobs, seen = team.observe()
                assert np.array_equal(obs, tobs[0]) and seen[0] == single.observed_cells()
            done = term or trunc


def test_the_world_is_the_same_for_every_number_of_oagents() -> None:
    worlds = {m: TeamGridWorld(size=14, n_xagents=3, n_oagents=m) for m in (1, 2, 5)}
    for episode in range(10):
        for w in worlds.values():
            w.reset(seed=episode)
        one, two, five = worlds[1], worlds[2], worlds[5]
        assert one.world.map_id == two.world.map_id == five.world.map_id
        assert two.oagent_pos == five.oagent_pos[:2] and two.oagent_goals == five.oagent_goals[:2]
        assert one.oagent_pos == five.oagent_pos[:1]
        starts = five.oagent_pos + five.xagent_pos
        assert len(set(starts)) == len(starts)  # every agent starts on a cell of its own
        assert len(set(five.oagent_goals)) == 5
        for _ in range(30):  # the x-agents never react to o-agents: the same paths for any m
            for w in worlds.values():
                w.step([1] * w.n_oagents)
            assert one.xagent_pos == two.xagent_pos == five.xagent_pos


def _placed(cells: list[tuple[int, int]], goals: list[tuple[int, int]]) -> TeamGridWorld:
    """A world of 0 obstacles and no x-agent with the o-agents put on ``cells``."""
    w = TeamGridWorld(size=8, radius=3, obstacle_density=0.0, n_xagents=0, n_oagents=len(cells))
    w.reset(seed=0)
    flat = [r * 8 + c for r, c in cells]
    w._o = list(flat)
    w._goals = tuple(r * 8 + c for r, c in goals)
    w._fields = tuple(w.grid_map.field_to(g) for g in w._goals)
    w._dist = [f.distance(c) for f, c in zip(w._fields, flat, strict=True)]
    w.sync()
    return w


def test_two_oagents_that_swap_or_meet_each_collide_once() -> None:
    w = _placed([(3, 3), (3, 4)], [(0, 0), (7, 7)])
    _, collisions, _, _ = w.step([3, 1])  # 0 moves right, 1 moves left: a swap
    assert collisions == [("oagent",), ("oagent",)]
    w = _placed([(3, 3), (3, 5)], [(0, 0), (7, 7)])
    _, collisions, _, _ = w.step([3, 1])  # both move into (3, 4)
    assert collisions == [("oagent",), ("oagent",)]
    w = _placed([(3, 3), (5, 5)], [(0, 0), (7, 7)])
    _, collisions, _, _ = w.step([3, 1])
    assert collisions == [(), ()]


def test_an_arrived_oagent_leaves_the_grid() -> None:
    w = _placed([(3, 3), (3, 5)], [(0, 0), (3, 4)])
    _, _, arrived, _ = w.step([0, 1])  # o-agent 1 reaches its goal (3, 4)
    assert arrived == [False, True] and w.active == (True, False)
    _, seen = w.observe()
    assert seen[1] is None and 1 not in (seen[0] or {})  # not seen any more
    w._o[0] = 3 * 8 + 3
    w.sync()
    _, collisions, _, _ = w.step([3, None])  # o-agent 0 walks onto the cell it left
    assert collisions[0] == ()


def test_oagents_see_each_other_behind_no_obstacle() -> None:
    w = _placed([(3, 3), (3, 5)], [(0, 0), (7, 7)])
    obs, seen = w.observe()
    assert seen == [{1: (3, 5)}, {0: (3, 3)}]  # percept index n_xagents + j
    centre = 3 * 7 + 3
    assert obs[0][centre + 2] == 1.0 and obs[1][centre - 2] == 1.0


def test_bad_team_arguments_are_refused() -> None:
    with pytest.raises(ConfigError, match="'n_oagents' must be >= 1"):
        TeamGridWorld(n_oagents=0)
    with pytest.raises(ConfigError, match="need 9 free cells"):
        TeamGridWorld(size=3, n_xagents=2, n_oagents=6)


# ----------------------------------------------------------------------------- PettingZoo


def test_parallel_env_passes_pettingzoo_api_and_seed_tests() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the API test warns on a wrong key set: fail on it
        parallel_api_test(sabench.parallel_env(size=10, n_oagents=4, n_xagents=3), 300)
    parallel_seed_test(lambda: sabench.parallel_env(size=10, n_oagents=3, n_xagents=2))


def test_parallel_env_state_infos_and_agent_zero_match_the_single_agent_env() -> None:
    env = sabench.parallel_env(size=12, radius=3, n_oagents=3, n_xagents=2, info_truth=True)
    single = GridWorldEnv(size=12, radius=3, n_xagents=2)
    obs, infos = env.reset(seed=7)
    first, info = single.reset(seed=7)
    # o-agent 0 sees what the single o-agent sees, and the other o-agents in its sight.
    expected = first.copy()
    cells = env.world.agent_cells()
    r0, c0 = cells[2]
    for index in infos["oagent_0"]["observed"]:
        if index >= 2:
            r, c = cells[index]
            expected[(r - r0 + 3) * 7 + c - c0 + 3] = 1.0
    assert np.array_equal(obs["oagent_0"], expected)
    assert infos["oagent_0"]["map_id"] == info["map_id"]
    state = env.state()
    assert state.shape == (3, 12, 12) and env.state_space.contains(state)
    assert state[1].sum() == 3 and state[2].sum() == len(set(single.xagent_pos))
    assert infos["oagent_1"]["xagents"] == tuple(single.xagent_pos)
    _, _, _, _, infos = env.step(dict.fromkeys(env.agents, 0))
    single.step(0)
    assert infos["oagent_2"]["xagents"] == tuple(single.xagent_pos)


def test_parallel_env_refuses_bad_arguments() -> None:
    with pytest.raises(ConfigError, match="unknown argument"):
        sabench.parallel_env(n_oagents=2, sise=10)
    with pytest.raises(ConfigError, match="'n_oagents' must be >= 1"):
        sabench.parallel_env(n_oagents=0)
    with pytest.raises(ConfigError, match="imperfect sensors"):
        sabench.parallel_env(n_oagents=2, detect_prob=0.5)


# ----------------------------------------------------------------------------- perception


def test_pooling_sends_within_range_on_a_budget() -> None:
    seen = [{0: (1, 1), 1: (9, 9)}, {}, {}, None]
    cells = [(0, 0), (2, 2), (9, 0), (0, 1)]
    merged, sent, new = pool(seen, cells, n_xagents=2, reach=3, budget=None)
    assert merged[1] == {0: (1, 1), 1: (9, 9)} and merged[2] == {}  # 2 is out of range
    assert merged[3] is None  # arrived: neither sends nor receives
    assert sent == [((0, (1, 1)), (1, (9, 9))), (), (), ()] and new == [0, 2, 0, 0]
    merged, sent, new = pool(seen, cells, n_xagents=2, reach=3, budget=1)
    assert merged[1] == {0: (1, 1)} and sent[0] == ((0, (1, 1)),)  # the nearest first
    merged, sent, _ = pool(seen, cells, n_xagents=2, reach=3, budget=0)
    assert merged[1] == {} and sent == [(), (), (), ()]
    # x-agents before o-agents on a budget; each receiver skips only its own cell (before
    # 2026-12-20 every receiver's cell was dropped from every message, so no o-agent's cell
    # was ever sent), and what it sees itself stays its own.
    three = [{3: (0, 1), 4: (1, 0), 1: (5, 5)}, {0: (4, 4)}, {}]
    merged, sent, new = pool(three, [(0, 0), (0, 1), (1, 0)], 2, 5, 1)
    assert sent[0] == ((1, (5, 5)),)
    merged, sent, new = pool(three, [(0, 0), (0, 1), (1, 0)], 2, 5, None)
    # o-agents 1 and 2 (indices 3, 4) are the receivers: each learns where the other is.
    assert sent[0] == ((1, (5, 5)), (3, (0, 1)), (4, (1, 0)))
    assert merged[1] == {0: (4, 4), 1: (5, 5), 4: (1, 0)}
    assert merged[2] == {1: (5, 5), 3: (0, 1), 0: (4, 4)} and new == [1, 2, 3]


def test_untracked_oagents_are_seen_but_not_estimated() -> None:
    env = TeamGridWorld(size=10, n_xagents=1, n_oagents=2)
    env.reset(seed=0)
    agent = SituationalAgent(DijkstraController(), KalmanEstimator(), trust_horizon=5)
    agent.untracked = frozenset({1, 2})
    from sabench.controllers import Briefing

    agent.reset(Briefing(env.grid_map, env.oagent_pos[0], env.oagent_goals[0], 3))
    _, beliefs, _ = agent.prepare(Percept(0, np.zeros(51), (0, 0), {0: (1, 1), 2: (0, 2)}))
    assert {b.index for b in beliefs} == {0, 2}  # the controller sees both
    assert set(agent.estimator.tracks) == {0}  # the estimator only the x-agent
    _, beliefs, _ = agent.prepare(Percept(1, np.zeros(51), (0, 0), {}))
    assert {b.index for b in beliefs} == {0}  # the hidden o-agent is forgotten


# ----------------------------------------------------------------------------- the runner


@pytest.mark.parametrize(
    "overrides",
    [
        ["controller=game", "size=12", "radius=4"],
        ["controller=dqn", "size=8", "radius=2"],
        ["controller=game", "estimator=kalman", "size=12", "radius=3", "env.n_xagents=3"],
        ["controller=game", "sensing=risk", "size=12", "radius=4"],
    ],
)
def test_the_team_runner_with_one_oagent_gives_the_single_agent_rows(overrides: list[str]) -> None:
    cfg = _cfg(*overrides, "episodes=12")
    parts = episode_parts(cfg)
    monitor = EpisodeMonitor()
    single = [
        run_episode(parts.env, parts.agent, 0, i, parts.labels, monitor, sensing=parts.sensing)
        for i in range(12)
    ]
    env = cfg.env.build_team(cfg.size, parts.labels.radius)
    agents, sensing = team_agents(cfg, parts)
    policies = None if sensing[0] is None else sensing
    team = [
        run_team_episode(env, agents, 0, i, parts.labels, monitor, cfg.perception, policies)[0]
        for i in range(12)
    ]
    a = pd.DataFrame(single).drop(columns=list(TIMING_COLUMNS))
    b = pd.DataFrame(team).drop(columns=list(TIMING_COLUMNS))
    assert list(a.columns) == list(b.columns)
    assert [c for c in a.columns if not a[c].equals(b[c])] == []


def test_a_team_job_writes_team_columns_that_add_up(tmp_path: Path) -> None:
    episodes = run_tiny(tmp_path / "job", env={"n_oagents": 3, "n_xagents": 3}, episodes=8)
    agents = pd.read_csv(tmp_path / "job" / "oagents.csv")
    assert len(agents) == 24 and set(agents["oagent"]) == {0, 1, 2}
    per = agents.groupby("episode")
    assert (episodes["csr"].to_numpy() == per["success"].all().to_numpy()).all()
    assert np.allclose(episodes["isr"], per["success"].mean())
    assert (episodes["makespan"].to_numpy() == per["steps"].max().to_numpy()).all()
    assert (episodes["sum_of_costs"].to_numpy() == per["steps"].sum().to_numpy()).all()
    for column in ("collisions", "collisions_agent", "collisions_oagent", "steps_observed"):
        assert (episodes[column].to_numpy() == per[column].sum().to_numpy()).all()
    kinds = ("collisions_agent", "collisions_obstacle", "collisions_wall", "collisions_oagent")
    assert (episodes["collisions"] == episodes[list(kinds)].sum(axis=1)).all()
    assert (episodes["n_oagents"] == 3).all() and (episodes["success"] == episodes["csr"]).all()


def test_one_oagent_rows_carry_the_team_columns_of_one(tmp_path: Path) -> None:
    episodes = run_tiny(tmp_path / "job")
    assert set(TEAM_COLUMNS) <= set(episodes.columns)
    assert (episodes["csr"] == episodes["success"]).all()
    assert (episodes["isr"] == episodes["success"].astype(float)).all()
    assert (episodes["makespan"] == episodes["steps"]).all()
    assert (episodes["sum_of_costs"] == episodes["steps"]).all()
    assert (episodes[["collisions_oagent", "comm_cells_sent"]] == 0).all().all()
    assert not (tmp_path / "job" / "oagents.csv").exists()


def test_shared_perception_sends_and_the_dqn_shares_one_network() -> None:
    cfg = _cfg("controller=dqn", "size=8", "radius=2", "env.n_oagents=4", "env.n_xagents=4")
    parts = episode_parts(cfg)
    agents, _ = team_agents(cfg, parts)
    assert all(a.controller.net is agents[0].controller.net for a in agents)
    cfg = _cfg("size=10", "env.n_oagents=6", "env.n_xagents=6", "perception=shared")
    parts = episode_parts(cfg)
    agents, _ = team_agents(cfg, parts)
    env = cfg.env.build_team(cfg.size, parts.labels.radius)
    rows = [
        run_team_episode(env, agents, 0, i, parts.labels, EpisodeMonitor(), cfg.perception)[0]
        for i in range(6)
    ]
    assert sum(r["comm_cells_sent"] for r in rows) > 0
    assert sum(r["comm_cells_new"] for r in rows) > 0


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "sabench.run", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        check=False,
    )


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["-m", "env.n_oagents=1,0"], "'env.n_oagents' must be >= 1 (got 0)"),
        (["size=3", "env.n_xagents=2", "env.n_oagents=6"], "need 9 free cells"),
        (["perception=shared", "perception.budget_cells=-1"], "'perception.budget_cells' must"),
        (["env.n_oagents=2", "env.detect_prob=0.5"], "imperfect sensors are built for one"),
    ],
)
def test_bad_team_input_is_one_line_before_any_job(
    tmp_path: Path, args: list[str], message: str
) -> None:
    done = _cli(*args, "episodes=2", f"hydra.sweep.dir={tmp_path / 'sweep'}", cwd=tmp_path)
    assert done.returncode != 0
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and message in lines[0], done.stderr
    assert not (tmp_path / "sweep").exists() and not (tmp_path / "outputs").exists()


def test_watch_refuses_a_team() -> None:
    from sabench.watch.replay import load_config

    with pytest.raises(ConfigError, match="watch draws one o-agent's episode"):
        load_config(["env.n_oagents=2"])


def test_a_job_recorded_before_the_team_keys_is_the_same_job() -> None:
    from sabench.runner.status import config_changes

    old = {"env": {"n_xagents": 1}, "estimator": {"name": "gru"}, "radius": 3}
    new = {
        "env": {"n_xagents": 1, "n_oagents": 1},
        "estimator": {"name": "gru", "track_oagents": True},
        "perception": {"name": "independent"},
        "radius": 3,
    }
    assert config_changes(old, new) == []
    new["env"]["n_oagents"] = 2  # type: ignore[index]
    assert config_changes(old, new) == ["env.n_oagents: '<absent>' -> 2"]


def test_a_bad_action_leaves_the_world_as_it_was() -> None:
    w = _placed([(3, 3), (5, 5)], [(0, 0), (7, 7)])
    before = (list(w._o), w.steps)
    with pytest.raises(ValueError, match="o-agent 1's action must be"):
        w.step([3, 9])
    assert (w._o, w.steps) == before
    w.step([3, 3])
    w._t = w.max_steps
    with pytest.raises(RuntimeError, match="the episode has ended"):
        w.step([3, 3])


def test_parallel_env_wants_one_action_per_live_agent() -> None:
    env = sabench.parallel_env(size=8, n_oagents=2, n_xagents=1)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"unknown or done \['bogus'\]"):
        env.step({"oagent_0": 1, "oagent_1": 1, "bogus": 2})
    with pytest.raises(ValueError, match=r"missing \['oagent_1'\]"):
        env.step({"oagent_0": 1})


def test_the_team_example_runs() -> None:
    done = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "team" / "team_loop.py")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert [line.split()[0] for line in lines] == ["greedy", "sidestep"]
    assert all("o-agent meetings per episode" in line for line in lines)


def test_what_an_oagent_receives_is_marked_in_its_window() -> None:
    """Under shared perception a received cell (in the window) is marked in the receiver's
    observation, as what it sees is: before, it switched the DQN to its observed branch with an
    empty window."""
    cfg = _cfg("size=10", "radius=2", "env.n_oagents=6", "env.n_xagents=6", "perception=shared")
    parts = episode_parts(cfg)
    agents, _ = team_agents(cfg, parts)
    env = cfg.env.build_team(cfg.size, parts.labels.radius)
    checked = 0
    for agent in agents:
        act = agent.act

        def recording(percept, act=act):  # type: ignore[no-untyped-def]
            nonlocal checked
            w, rad = 5, 2
            grid = percept.obs[: w * w].reshape(w, w)
            for r, c in percept.visible.values():
                dr, dc = r - percept.pos[0], c - percept.pos[1]
                if abs(dr) <= rad and abs(dc) <= rad:
                    assert grid[dr + rad, dc + rad] == 1.0
                    checked += 1
            return act(percept)

        agent.act = recording  # type: ignore[method-assign]
    rows = [
        run_team_episode(env, agents, 0, i, parts.labels, EpisodeMonitor(), cfg.perception)[0]
        for i in range(8)
    ]
    assert sum(r["comm_cells_new"] for r in rows) > 0 and checked > 0


def test_shared_tracks_make_a_hidden_xagent_known_from_a_teammate() -> None:
    """perception.share=tracks: a teammate's last sighting (with its age) reaches a receiver
    that never saw the x-agent, as a sighting of that age (its flow then estimates it)."""
    from sabench.perception import pool_tracks

    held = [{0: ((2, 2), 3), 5: ((1, 1), 0)}, {0: ((4, 4), 5)}, {}, None]
    cells = [(0, 0), (1, 1), (9, 9), (0, 1)]
    merged, sent, new = pool_tracks(held, cells, n_xagents=4, reach=3, budget=None)
    # o-agent 1 (index 5) skips its own cell and takes the fresher sighting of x-agent 0.
    assert merged[1] == {0: ((2, 2), 3)} and new[1] == 1
    assert merged[0] == {0: ((2, 2), 3), 5: ((1, 1), 0)}  # its own is fresher than 1's
    assert merged[2] == {} and merged[3] is None  # out of range; arrived
    assert sent[0] == ((0, (2, 2), 3), (5, (1, 1), 0)) and sent[1] == ((0, (4, 4), 5),)
    merged, sent, _ = pool_tracks(held, cells, n_xagents=4, reach=3, budget=1)
    assert sent[0] == ((0, (2, 2), 3),)  # x-agents first on a budget
    # In the loop: received sightings older than now reach percepts with their ages.
    cfg = _cfg(
        "size=12", "radius=1", "env.n_oagents=4", "env.n_xagents=4", "perception=shared",
        "perception.range=10", "perception.share=tracks", "env.obstacle_density=0.3",
    )  # fmt: skip
    parts = episode_parts(cfg)
    agents, _ = team_agents(cfg, parts)
    env = cfg.env.build_team(cfg.size, parts.labels.radius)
    aged = 0
    for agent in agents:
        act = agent.act

        def recording(percept, act=act):  # type: ignore[no-untyped-def]
            nonlocal aged
            aged += sum(1 for a in percept.ages.values() if a > 0)
            return act(percept)

        agent.act = recording  # type: ignore[method-assign]
    rows = [
        run_team_episode(env, agents, 0, i, parts.labels, EpisodeMonitor(), cfg.perception)[0]
        for i in range(10)
    ]
    assert aged > 0 and sum(r["comm_cells_new"] for r in rows) > 0


def test_bad_share_is_refused() -> None:
    from sabench.perception import SharedPerceptionConfig

    with pytest.raises(ConfigError, match=r"'perception\.share' must be one of detections, tracks"):
        SharedPerceptionConfig(share="beliefs").validate()
