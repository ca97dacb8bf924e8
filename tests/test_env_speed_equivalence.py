"""The team world's faster step and observation play the episodes they played before, bit for
bit: digests of seeded ``parallel_env`` episodes (observations, rewards, ends, infos, state, x-agent
goals; resets included) pinned to those of the code before the speed-up (commit 9f650113), and
the shortcuts checked against the ways they replace."""

from __future__ import annotations

import hashlib
import pickle
from typing import Any

import numpy as np
import pytest

import sabench
from sabench.envs.maps import UniformStream, draw_world
from sabench.envs.team import TeamGridWorld
from sabench.envs.xagents import EpsilonShortest, Patrol, RandomWalk, move_xagents


def _digest(m: int, steps: int, **kwargs: Any) -> str:
    env = sabench.parallel_env(n_oagents=m, info_truth=True, **kwargs)
    rng = np.random.default_rng(5)
    h = hashlib.sha256()

    def put(obj: Any) -> None:
        h.update(pickle.dumps(obj, protocol=4))

    obs, infos = env.reset(seed=3)
    put((sorted((k, v.tobytes()) for k, v in obs.items()), sorted(infos.items())))
    for _ in range(steps):
        if not env.agents:
            obs, infos = env.reset()
            put((sorted((k, v.tobytes()) for k, v in obs.items()), sorted(infos.items())))
            continue
        o, r, te, tr, inf = env.step({a: int(rng.integers(4)) for a in env.agents})
        put((list(o), [v.tobytes() for v in o.values()], list(r.items()), list(te.items())))
        put((list(tr.items()), list(inf.items()), env.state().tobytes(), list(env.agents)))
        put([p.goal for p in env.world.xagent_policies])
    return h.hexdigest()[:16]


#: (m, steps, env arguments, the digest of commit 9f650113's code).
PINNED = [
    (1, 300, dict(size=15, radius=3, obstacle_density=0.1, n_xagents=4, max_steps=60),
     "b1835484c2e5b167"),
    (2, 300, dict(size=15, radius=3, obstacle_density=0.2, n_xagents=4, max_steps=60),
     "74978d8bb14446ee"),
    (8, 300, dict(size=15, radius=3, obstacle_density=0.1, n_xagents=4, max_steps=60),
     "84b1e32722b4b774"),
    (8, 200, dict(size=20, radius=3, obstacle_density=0.2, n_xagents=5, max_steps=60,
                  xagent_policy="patrol"),
     "eaf284b322ec250e"),
    (32, 200, dict(size=12, radius=2, obstacle_density=0.1, n_xagents=3, max_steps=40),
     "9d5627d0c0af8425"),
    (48, 120, dict(size=16, radius=3, obstacle_density=0.1, n_xagents=4, max_steps=40),
     "0faba0d7525a849d"),
    (128, 100, dict(size=20, radius=3, obstacle_density=0.1, n_xagents=6, max_steps=40),
     "5d91117352af4140"),
]  # fmt: skip


@pytest.mark.parametrize("m, steps, kwargs, pinned", PINNED, ids=lambda v: str(v)[:12])
def test_the_episodes_are_those_before_the_speed_up(
    m: int, steps: int, kwargs: dict[str, Any], pinned: str
) -> None:
    assert _digest(m, steps, **kwargs) == pinned


@pytest.mark.parametrize("kinds", [(EpsilonShortest,), (EpsilonShortest, Patrol, RandomWalk)])
def test_move_xagents_is_each_policy_moving_in_turn(kinds: tuple[type, ...]) -> None:
    def spawn() -> tuple[list[Any], list[int]]:
        world = draw_world(np.random.default_rng(2), 12, 0.2, 7)
        stream = UniformStream(np.random.default_rng(9), block=16)  # refills often
        policies = [
            kinds[i % len(kinds)](world.map, stream, 0.3, world.starts[i], world.goals[i],
                                  world.fields[i])
            for i in range(1, 7)
        ]  # fmt: skip
        return policies, list(world.starts[1:])

    (fast, x_fast), (slow, x_slow) = spawn(), spawn()
    for _ in range(400):
        move_xagents(fast, x_fast)
        for i, policy in enumerate(slow):
            x_slow[i] = policy.move(x_slow[i])
        assert x_fast == x_slow
        assert [(p.goal, p.moves, p._changes) for p in fast] == [
            (p.goal, p.moves, p._changes) for p in slow
        ]
    assert fast[0].stream() == slow[0].stream()


def test_the_observation_rows_without_their_table() -> None:
    kwargs = dict(size=10, radius=2, obstacle_density=0.2, n_xagents=3, n_oagents=6, max_steps=30)
    a, b = TeamGridWorld(**kwargs), TeamGridWorld(**kwargs)
    b._obs_at = None  # above OBS_TABLE_MAX: the rows computed at each observation
    rng = np.random.default_rng(1)
    a.reset(seed=4)
    b.reset(seed=4)
    for _ in range(90):
        if a.steps >= a.max_steps or not any(a.active):
            a.reset()
            b.reset()
        actions = rng.integers(4, size=6).tolist()
        ra, rb = a.step(actions), b.step(actions)
        assert ra == rb
        arrived = [k for k, done in enumerate(ra[2]) if done]
        (oa, sa), (ob, sb) = a.observe(arrived), b.observe(arrived)
        assert oa.tobytes() == ob.tobytes() and sa == sb
