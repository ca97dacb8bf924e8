"""The many-o-agent table: ``sabench.parallel_env`` against the single-agent env, same run."""

from __future__ import annotations

import time

import numpy as np

from sabench.bench.env import EnvCase
from sabench.envs import GridWorldEnv

#: The case: 64 x 64, radius 5, 20% obstacles, 8 x-agents (and 8 o-agents): the grid that
#: :mod:`sabench.bench.pogema` times against POGEMA.
TEAM_CASE = EnvCase(64, 5, 0.2, 8)


def _single(case: EnvCase, seconds: float, actions: list[int]) -> tuple[int, float]:
    """Random-action steps of the single-agent env, resets included: (steps, seconds)."""
    env = GridWorldEnv(
        size=case.size, radius=case.radius, obstacle_density=case.density, n_xagents=case.n_xagents
    )
    env.reset(seed=0)
    step = env.step
    steps = 0
    clock = time.perf_counter
    t0 = clock()
    while clock() - t0 < seconds:
        for _ in range(500):
            _, _, term, trunc, _ = step(actions[steps & 0xFFFFF])
            steps += 1
            if term or trunc:
                env.reset()
    return steps, clock() - t0


def _parallel(
    case: EnvCase, m: int, seconds: float, actions: list[int]
) -> tuple[int, float, int, float]:
    """Random joint actions of ``parallel_env``, resets included: (joint steps, seconds,
    resets, seconds spent in them)."""
    import sabench

    env = sabench.parallel_env(
        size=case.size,
        radius=case.radius,
        obstacle_density=case.density,
        n_xagents=case.n_xagents,
        n_oagents=m,
    )
    env.reset(seed=0)
    steps = resets = 0
    reset_s = 0.0
    clock = time.perf_counter
    step = env.step
    i = 0
    t0 = clock()
    while clock() - t0 < seconds:
        for _ in range(100):
            joint = {}
            for name in env.agents:
                joint[name] = actions[i & 0xFFFFF]
                i += 1
            step(joint)
            steps += 1
            if not env.agents:
                r0 = clock()
                env.reset()
                reset_s += clock() - r0
                resets += 1
    return steps, clock() - t0, resets, reset_s


def bench_parallel(
    seconds: float, case: EnvCase = TEAM_CASE, m: int = 8, rounds: int = 3
) -> dict[str, float]:
    """``parallel_env`` with ``m`` o-agents and the single-agent env (the headline case: one
    x-agent, and with ``case``'s x-agents), alternated ``rounds`` times in the same run."""
    actions = np.random.default_rng(0).integers(0, 4, size=1 << 20).tolist()
    headline = EnvCase(case.size, case.radius, case.density, 1)
    totals = {"team": [0, 0.0], "single": [0, 0.0], "single_x": [0, 0.0]}
    resets, reset_s = 0, 0.0
    part = seconds / rounds
    for _ in range(rounds):
        n, t, r, rs = _parallel(case, m, part, actions)
        totals["team"][0] += n
        totals["team"][1] += t
        resets += r
        reset_s += rs
        for key, c in (("single", headline), ("single_x", case)):
            n, t = _single(c, part / 2, actions)
            totals[key][0] += n
            totals[key][1] += t
    rate = {k: n / t for k, (n, t) in totals.items()}
    return {
        "joint_steps_s": rate["team"],
        "agent_steps_s": rate["team"] * m,
        "reset_ms": 1e3 * reset_s / max(resets, 1),
        "steps_per_episode": totals["team"][0] / max(resets, 1),
        "single_steps_s": rate["single"],
        "single_x_steps_s": rate["single_x"],
        "ratio": rate["team"] / rate["single"],
        "ratio_x": rate["team"] / rate["single_x"],
    }
