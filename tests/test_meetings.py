"""Meetings of o-agents are events (issue 24): a shared ride collides once, not every step."""

from __future__ import annotations

import pytest

from sabench.envs.meetings import check_conflicts, oagent_meetings
from sabench.envs.team import TeamGridWorld
from sabench.errors import ConfigError


def _at(new: list[int], movers: list[int]) -> dict[int, list[int]]:
    at: dict[int, list[int]] = {}
    for k in movers:
        at.setdefault(new[k], []).append(k)
    return at


def _ride(rule: str) -> list[dict[int, int]]:
    """o-agents 0 and 1 come together on cell 5, ride together to 6 and 7, part, and meet
    again on 9; o-agent 2 swaps with 0 at the end."""
    path = [
        ([4, 6, 20], [5, 5, 20]),  # 0 and 1 enter cell 5: a meeting
        ([5, 5, 20], [6, 6, 20]),  # moving on together: no new one
        ([6, 6, 20], [7, 7, 20]),
        ([7, 7, 20], [8, 12, 20]),  # they part
        ([8, 12, 20], [9, 9, 20]),  # and meet again
        ([9, 9, 10], [10, 9, 9]),  # 0 and 2 swap (1 stays on 9 with 2 now: they meet)
    ]
    out = []
    for old, new in path:
        movers = [0, 1, 2]
        out.append(oagent_meetings(movers, new, old, _at(new, movers), rule))
    return out


def test_a_shared_ride_is_one_meeting() -> None:
    assert _ride("meet") == [{0: 1, 1: 1}, {}, {}, {}, {0: 1, 1: 1}, {0: 1, 1: 1, 2: 2}]
    # The rule of before: every step they share a cell.
    assert _ride("every_step") == [
        {0: 1, 1: 1},
        {0: 1, 1: 1},
        {0: 1, 1: 1},
        {},
        {0: 1, 1: 1},
        {0: 1, 1: 1, 2: 2},
    ]


def test_the_rule_is_checked_and_every_step_counts_at_least_as_many() -> None:
    with pytest.raises(ConfigError, match="'oagent_conflicts' must be one of meet, every_step"):
        TeamGridWorld(n_oagents=2, oagent_conflicts="block")
    with pytest.raises(ConfigError):
        check_conflicts("")
    totals = {}
    for rule in ("meet", "every_step"):
        world = TeamGridWorld(size=6, radius=1, n_oagents=6, n_xagents=0, oagent_conflicts=rule)
        count = 0
        for seed in range(40):
            world.reset(seed=seed)
            t = 0
            while any(world.active) and t < world.max_steps:
                # Everyone takes the same move: rides form and last.
                _r, collisions, _a, truncated = world.step([(seed + t // 3) % 4] * 6)
                count += sum(c.count("oagent") for c in collisions)
                t += 1
                if truncated:
                    break
        totals[rule] = count
    assert 0 < totals["meet"] < totals["every_step"]


def test_the_config_key_reaches_the_team_world() -> None:
    from dataclasses import replace

    from sabench.config import validate
    from tests.helpers import tiny_config

    cfg = tiny_config()
    assert cfg.env.oagent_conflicts == "meet"
    world = replace(cfg.env, n_oagents=2, oagent_conflicts="every_step").build_team(8, 2)
    assert world.oagent_conflicts == "every_step"
    bad = replace(cfg, env=replace(cfg.env, oagent_conflicts="sometimes"))
    with pytest.raises(ConfigError, match=r"'env\.oagent_conflicts' must be one of"):
        validate(bad)


def test_a_sweep_of_before_resumes_only_where_the_rule_changes_nothing() -> None:
    """A job recorded before the key existed is the same job at one o-agent (the rule then
    changes nothing), and another one with several (its rule was every_step)."""
    from sabench.jobfolder import config_changes

    old = {"env": {"n_oagents": 1}}
    assert config_changes(old, {"env": {"n_oagents": 1, "oagent_conflicts": "meet"}}) == []
    team = {"env": {"n_oagents": 4}}
    assert config_changes(team, {"env": {"n_oagents": 4, "oagent_conflicts": "every_step"}}) == []
    changed = config_changes(team, {"env": {"n_oagents": 4, "oagent_conflicts": "meet"}})
    assert changed == ["env.oagent_conflicts: '<absent>' -> 'meet'"]
