"""The team world's two ways of stepping and observing (agent by agent, numpy over all agents)
give the same episodes, seed for seed, whatever the number of o-agents."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from sabench.envs.team import TeamGridWorld


class _Loop(TeamGridWorld):
    vector_observe_min = vector_step_min = 10**9


class _VectorObserve(TeamGridWorld):
    vector_observe_min, vector_step_min = 1, 10**9


class _Vector(TeamGridWorld):
    vector_observe_min = vector_step_min = 1


def _episodes(cls: type[TeamGridWorld], steps: int, **kwargs: Any) -> list[Any]:
    """Every step's rewards, collisions, arrivals, observations and sightings, resets included
    (one seeded, then unseeded)."""
    w = cls(**kwargs)
    rng = np.random.default_rng(7)
    n_actions = 5 if kwargs.get("stay_action") else 4
    w.reset(seed=11)
    obs, seen = w.observe()
    out: list[Any] = [(obs.tobytes(), seen)]
    for _ in range(steps):
        if w.steps >= w.max_steps or not any(w.active):
            w.reset()
            obs, seen = w.observe()
            out.append(("reset", obs.tobytes(), seen))
            continue
        actions = [int(a) for a in rng.integers(n_actions, size=w.n_oagents)]
        rewards, collisions, arrived, truncated = w.step(actions)
        obs, seen = w.observe([k for k, a in enumerate(arrived) if a])
        out.append((rewards, collisions, arrived, truncated, obs.tobytes(), seen, w.xagent_pos))
    return out


CASES = [
    # crowded: o-agents share cells and swap often, arrive, leave the grid
    dict(size=8, radius=3, obstacle_density=0.1, n_xagents=3, n_oagents=20, max_steps=30),
    dict(size=8, radius=2, obstacle_density=0.2, n_xagents=2, n_oagents=16, max_steps=30,
         oagent_conflicts="every_step", stay_action=True),
    dict(size=10, radius=1, obstacle_density=0.1, n_xagents=0, n_oagents=12, max_steps=25),
    dict(size=10, radius=0, obstacle_density=0.1, n_xagents=2, n_oagents=6, max_steps=25),
    dict(size=12, radius=4, obstacle_density=0.2, n_xagents=4, n_oagents=3, max_steps=40,
         xagent_policy="random_walk"),
    dict(size=12, radius=5, obstacle_density=0.3, n_xagents=5, n_oagents=1),
    # lines of sight of 6 and 9 cells (read as one and as two 8-byte words)
    dict(size=16, radius=7, obstacle_density=0.2, n_xagents=3, n_oagents=10, max_steps=30),
    dict(size=22, radius=10, obstacle_density=0.2, n_xagents=3, n_oagents=10, max_steps=30),
]  # fmt: skip


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"m{c['n_oagents']}-r{c['radius']}")
def test_numpy_and_loop_give_the_same_episodes(case: dict[str, Any]) -> None:
    reference = _episodes(_Loop, 150, **case)
    if case["n_oagents"] >= 12:  # the crowded cases meet the o-agent rules
        kinds = {k for step in reference if len(step) == 7 for c in step[1] for k in c}
        assert kinds == {"agent", "obstacle", "wall", "oagent"} - (
            {"agent"} if not case["n_xagents"] else set()
        )
    for cls in (_VectorObserve, _Vector):
        got = _episodes(cls, 150, **case)
        assert len(got) == len(reference)
        for t, (a, b) in enumerate(zip(got, reference, strict=True)):
            assert a == b, (cls.__name__, t)


def test_the_thresholds_choose_the_way() -> None:
    assert not TeamGridWorld(n_oagents=TeamGridWorld.vector_observe_min - 1)._vector_observe
    w = TeamGridWorld(size=20, n_oagents=TeamGridWorld.vector_observe_min)
    assert w._vector_observe and not w._vector
    assert TeamGridWorld(size=20, n_oagents=TeamGridWorld.vector_step_min)._vector
