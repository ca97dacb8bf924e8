"""Risk in the loop: the danger tally, region beliefs, ``trust_horizon=auto`` and its refusals."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sabench.config import resolve_trust_horizon, validate
from sabench.conformal.calibration import calibration_spec, obtain
from sabench.conformal.mondrian import length_bin
from sabench.conformal.regions import RegionBeliefs
from sabench.conformal.scores import Ranking
from sabench.conformal.settings import ConformalConfig
from sabench.controllers import (
    Briefing,
    GameConfig,
    GameController,
    Percept,
    SituationalAgent,
    XAgentBelief,
)
from sabench.envs import GridWorldEnv
from sabench.envs.maps import GridMap
from sabench.errors import ConfigError, ModelError
from sabench.estimators import NoneConfig, OracleConfig, StationaryConfig
from sabench.runner import run_job
from sabench.runner.danger import DangerTally
from sabench.runner.episode import EpisodeLabels
from tests.helpers import tiny_config

SMALL = ConformalConfig(calibration_episodes=300)


def _belief(index: int, nxt: dict, cell=(0, 0), age: int = 0) -> XAgentBelief:
    return XAgentBelief(index, cell if age == 0 else None, age, {cell: 1.0}, nxt)


def test_danger_counts_meetings_swaps_near_misses_and_flags() -> None:
    tally = DangerTally(flag_prob=0.2)
    o_before, o_after = (2, 2), (2, 3)
    beliefs = [
        _belief(0, {(2, 3): 0.5}),  # x-agent 0 moves onto the o-agent's new cell: met, flagged
        _belief(1, {(2, 2): 0.1}, age=2),  # x-agent 1 swaps with it: met, not flagged
        _belief(2, {(1, 3): 0.9}, age=2),  # x-agent 2 ends next to it: near, flagged
    ]
    x_before = [(3, 3), (2, 3), (0, 3)]
    x_after = [(2, 3), (2, 2), (1, 3)]
    tally.add(5, beliefs, o_before, o_after, x_before, x_after)
    labels = EpisodeLabels("game", "gru", 8, 3, 3, 0.1, 0.1, "epsilon_shortest", 7)
    table = tally.table(labels).set_index("age")
    assert table.loc[0, ["beliefs", "met", "near", "met_flagged", "flagged"]].tolist() == [
        1,
        1,
        0,
        1,
        1,
    ]
    age2 = table.loc[2]
    assert age2[["beliefs", "met", "near", "met_flagged", "near_flagged"]].tolist() == [
        2,
        1,
        1,
        0,
        1,
    ]
    assert (table["episode"] == 5).all()


def test_game_treats_every_region_cell_as_occupied() -> None:
    world = GridMap(np.zeros((5, 5), dtype=bool))
    goal_field = world.field_to(2 * 5 + 4)
    game = GameController(chi=10.0)
    game.reset(Briefing(world, (2, 2), (2, 4), 2), goal_field)
    # A region that holds the cell ahead: with probability 0.05 the distribution would not
    # stop the o-agent (10 * 0.05 < 1 step of detour), the region's 1 does.
    weak = [_belief(0, {(2, 3): 0.05, (1, 2): 0.95}, cell=(1, 3))]
    region = [_belief(0, {(2, 3): 1.0, (1, 2): 1.0}, cell=(1, 3))]
    percept = Percept(0, np.zeros(1, dtype=np.float32), (2, 2), {0: (1, 3)})
    assert game.act(percept, weak) == 3  # right, along the path
    assert game.act(percept, region) != 3


def test_region_beliefs_in_the_flow_are_the_calibrated_regions() -> None:
    cfg = tiny_config(estimator=OracleConfig(), conformal=SMALL, size=8)
    est = cfg.estimator.build()
    cal = obtain(cfg.estimator, SMALL, 8, 32, 4, estimator=est, out=None)
    regions = RegionBeliefs(cal, 0.1)
    agent = SituationalAgent(GameController(), est, 3, regions)
    env = GridWorldEnv(size=8, radius=3, n_xagents=2)
    seen = 0
    for episode in range(10):
        _, _ = env.reset(seed=episode)
        agent.reset(Briefing(env.grid_map, env.agent_pos, env.goal, 3), env)
        for t in range(20):
            visible = env.observed_cells()
            action, _ = agent.act(Percept(t, np.zeros(1, dtype=np.float32), env.agent_pos, visible))
            for b in agent.last_beliefs:
                if not b.next_cells:
                    continue
                # The threshold of (h, track-length bin): h counts steps after the sighting.
                rollout, track = est.rollout(b.index, t), est.tracks[b.index]
                row = length_bin(track.length)
                for region, ahead in ((b.next_cells, 1), (b.cells, 0)):
                    h = b.steps_since_seen + ahead
                    if h == 0:
                        continue  # in sight now: its cell, not a region
                    seen += 1
                    assert set(region.values()) == {1.0}
                    q = float(cal.thresholds(0.1, loop=True)[row, h - 1])
                    want = Ranking(rollout.cell_dist(h), rollout.origin, env.grid_map).cells(q)
                    assert sorted(region) == sorted(want)
            _, _, term, trunc, _ = env.step(action)
            if term or trunc:
                break
    assert seen > 0


def test_auto_resolves_to_the_calibrated_horizon(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    cfg = tiny_config(
        estimator=OracleConfig(), controller=GameConfig(), conformal=SMALL, trust_horizon="auto"
    )
    value, source = resolve_trust_horizon(cfg)
    cal = obtain(cfg.estimator, SMALL, cfg.size, 4 * cfg.size, cfg.horizon_study.min_history)
    assert value == cal.trust_distribution(cfg.risk.model())
    assert source["calibration"] == cal.key and source["source"] == "auto"
    run_job(cfg, tmp_path / "job")
    episodes = pd.read_csv(tmp_path / "job" / "episodes.csv")
    assert (episodes["trust_horizon"] == value).all()
    meta = json.loads((tmp_path / "job" / "metadata.json").read_text())
    assert meta["trust_horizon"]["value"] == value
    assert meta["trust_horizon"]["calibration"] == cal.key
    # Under belief=region the region rule decides.
    region = tiny_config(
        estimator=OracleConfig(),
        controller=GameConfig(belief="region"),
        conformal=SMALL,
        trust_horizon="auto",
    )
    assert resolve_trust_horizon(region)[0] == min(cal.trust_region(0.1), 9)
    # No estimator: nothing to trust.
    none = tiny_config(trust_horizon="auto")
    assert resolve_trust_horizon(none)[0] == 0
    # The report tells an auto job from an integer job of the same resolved number.
    from sabench.report.collect import find_jobs, job_config

    (job,) = find_jobs(tmp_path / "job")
    assert job_config(job)["trust.source"] == '"auto"'
    # danger.csv is written by every navigation job.
    danger = pd.read_csv(tmp_path / "job" / "danger.csv")
    assert {"age", "beliefs", "met", "near", "flagged"} <= set(danger.columns)


def test_a_calibration_of_another_config_is_refused(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    est = StationaryConfig()
    cal = obtain(est, SMALL, 8, 32, 4)
    assert cal.path is not None and cal.path.exists()
    # Another horizon asks for another key: a different file, never this one.
    other = replace(est, horizon=8)
    spec = calibration_spec(other, SMALL, 8, 32, 4)
    assert spec != cal.spec
    # A file under the right name made for another config is refused.
    sidecar = cal.path.with_suffix(".json")
    data = json.loads(sidecar.read_text())
    data["spec"]["estimator"]["horizon"] = 8
    sidecar.write_text(json.dumps(data))
    with pytest.raises(ModelError, match="another model or config"):
        obtain(est, SMALL, 8, 32, 4)
    with pytest.raises(ModelError, match=r"sabench\.train"):
        obtain(est, replace(SMALL, calibrate_if_missing=False, seed=7), 8, 32, 4)


@pytest.mark.parametrize(
    ("changes", "needle"),
    [
        ({"trust_horizon": "soon"}, "'trust_horizon' must be a non-negative integer or 'auto'"),
        ({"trust_horizon": -1}, "'trust_horizon' must be"),
        ({"conformal": ConformalConfig(alpha=0.0)}, "'conformal.alpha' must be a number in (0, 1)"),
        ({"conformal": ConformalConfig(alpha=1.0)}, "'conformal.alpha'"),
        (
            {"conformal": ConformalConfig(alpha=0.01, calibration_episodes=500)},
            "H/alpha - 1 = 999",
        ),
        ({"conformal": ConformalConfig(method="online")}, "'conformal.method' must be one of"),
    ],
)
def test_bad_trust_and_conformal_values_are_refused(changes, needle) -> None:
    cfg = tiny_config()
    bad = replace(cfg, estimator=StationaryConfig(), **changes)
    with pytest.raises(ConfigError) as err:
        validate(bad)
    assert needle in str(err.value)
    assert "\n" not in str(err.value)


def test_region_belief_without_an_estimator_is_refused() -> None:
    cfg = tiny_config()
    bad = replace(cfg, controller=GameConfig(belief="region"), estimator=NoneConfig())
    with pytest.raises(ConfigError, match="needs an estimator"):
        validate(bad)
    with pytest.raises(ConfigError, match=r"'controller\.belief' must be one of"):
        validate(replace(cfg, controller=GameConfig(belief="box")))


def test_danger_table_ages_and_the_scorecard_reading() -> None:
    from sabench.report import coverage

    rows = []
    for episode in range(40):
        for age in range(8):
            # Age 5 is dangerous: every belief of that age met the x-agent.
            met = 2 if age == 5 else 0
            rows.append(
                {
                    "estimator": "gru",
                    "controller": "game",
                    "size": 15,
                    "radius": 3,
                    "trust_horizon": 7,
                    "episode": episode,
                    "age": age,
                    "beliefs": 2,
                    "met": met,
                    "near": 0,
                    "met_flagged": met // 2,
                    "near_flagged": 0,
                    "flagged": 1,
                }
            )
    table = coverage.danger_table(pd.DataFrame(rows), near_severity=0.5, r_max=0.3, seed=0)
    by_age = table.set_index("age")
    assert by_age.loc[5, "danger"] == 1.0 and by_age.loc[4, "danger"] == 0.0
    assert by_age.loc[5, "danger_unflagged"] == 0.5
    ages = coverage.danger_horizon(table)
    assert ages["danger_trust_age"].tolist() == [4] and ages["ages_seen"].tolist() == [7]
    (check,) = coverage.danger_claim(ages)
    assert check.verdict == "inconclusive" and "up to age 4" in check.measured
    # Failed at age 8 of the 9 acted on: a measured 7 (where it held at every age acted on,
    # the age read would be the configured trust_horizon: coverage.bound_by_config).
    ages.loc[:, ["danger_trust_age", "ages_seen"]] = [7, 9]
    assert coverage.danger_claim(ages)[0].verdict == "supported"
    ages.loc[:, ["danger_trust_age", "ages_seen"]] = [7, 7]
    assert coverage.danger_claim(ages)[0].verdict == "not a test"
    ages.loc[:, "danger_trust_age"] = 2
    assert coverage.danger_claim(ages)[0].verdict == "not supported"


def test_evidence_pairs_each_setting_with_no_estimator() -> None:
    from sabench.report import trust

    rows = []
    for episode in range(50):
        base = {"seed": 0, "episode": episode, "size": 15, "radius": 3, "controller": "game"}
        rows.append(
            {
                **base,
                "job": "a",
                "estimator": "none",
                "trust_horizon": 0,
                "collisions_agent": 0,
                "steps": 20,
            }
        )
        rows.append(
            {
                **base,
                "job": "b",
                "estimator": "gru",
                "trust_horizon": 7,
                "collisions_agent": int(episode % 10 == 0),
                "steps": 18,
            }
        )
    table = trust.evidence(pd.DataFrame(rows), [], seed=0, n_boot=200)
    (row,) = table.to_dict("records")
    assert row["episodes"] == 50 and row["belief"] == "distribution"
    assert row["collisions_agent_diff"] == pytest.approx(0.1)
    assert row["steps_diff"] == pytest.approx(-2.0)
    assert row["collisions_agent_diff_lo"] > 0  # 5 collisions in 50 episodes against none
    text = trust.evidence_markdown(table)
    assert "| 15 | gru | 7 | distribution |" in text and text.rstrip().count("| no |") == 1
    only_none = pd.DataFrame([r for r in rows if r["estimator"] == "none"])
    assert trust.evidence(only_none, [], 0, 10).empty


def test_the_dqn_window_marks_every_region_cell() -> None:
    from sabench.controllers.dqn import mark_beliefs

    radius, w = 2, 5
    obs = np.zeros(w * w + 2, dtype=np.float32)
    pos = (5, 5)
    hidden = XAgentBelief(0, None, 2, {(4, 6): 1.0, (3, 5): 1.0}, {(4, 5): 1.0, (9, 9): 1.0})
    seen = XAgentBelief(1, (6, 4), 0, {(6, 4): 1.0}, {(6, 5): 1.0, (7, 4): 1.0})

    def marked(out):
        return {
            (pos[0] + i // w - radius, pos[1] + i % w - radius)
            for i in np.flatnonzero(out[: w * w])
        }

    # The distribution reading marks the hidden x-agent's most likely cell only.
    assert marked(mark_beliefs(obs, pos, radius, [hidden, seen])) == {(3, 5)}
    # The region reading marks its region now and next, and the seen one's next-move region
    # (cells outside the window are left out).
    region = marked(mark_beliefs(obs, pos, radius, [hidden, seen], region=True))
    assert region == {(4, 6), (3, 5), (4, 5), (6, 5), (7, 4)}
    assert not obs.any()  # the observation itself is never changed
