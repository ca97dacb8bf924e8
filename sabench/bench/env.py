"""The env and runner tables: steps per second against a bare numpy grid."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sabench.controllers import (
    Briefing,
    DijkstraController,
    Percept,
    SituationalAgent,
)
from sabench.envs import GridWorldEnv
from sabench.envs.maps import GridMap, draw_obstacles
from sabench.estimators import NoEstimator
from sabench.monitor import EpisodeMonitor
from sabench.runner.episode import EpisodeLabels, run_episode
from sabench.runner.seeding import episode_seed


@dataclass(frozen=True)
class EnvCase:
    """One row of the env table."""

    size: int
    radius: int
    density: float
    n_xagents: int


#: The headline case first (size 64, radius 5, 20% obstacles, 1 x-agent): the env's headline case.
ENV_CASES: tuple[EnvCase, ...] = (
    EnvCase(64, 5, 0.2, 1),
    EnvCase(15, 3, 0.1, 1),
    EnvCase(32, 3, 0.1, 1),
    EnvCase(64, 0, 0.2, 1),
    EnvCase(64, 5, 0.2, 0),
    EnvCase(64, 5, 0.2, 4),
    EnvCase(100, 7, 0.1, 1),
)


class BareGrid:
    """The reference floor: a numpy grid with moves, walls and a window slice, nothing else."""

    def __init__(self, size: int, radius: int, density: float, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        self.size, self.radius = size, radius
        w = 2 * radius + 1
        self.w = w
        occ = np.ones((size + 2 * radius, size + 2 * radius), dtype=np.float32)
        occ[radius : radius + size, radius : radius + size] = draw_obstacles(rng, size, density)
        self.occ = occ
        self.pos = (size // 2, size // 2)

    def step(self, action: int) -> np.ndarray:
        r, c = self.pos
        dr, dc = ((-1, 0), (0, -1), (1, 0), (0, 1))[action]
        nr, nc = r + dr, c + dc
        if (
            0 <= nr < self.size
            and 0 <= nc < self.size
            and not self.occ[nr + self.radius, nc + self.radius]
        ):
            self.pos = (nr, nc)
        r, c = self.pos
        obs = np.empty(self.w * self.w + 2, dtype=np.float32)
        obs[: self.w * self.w] = self.occ[r : r + self.w, c : c + self.w].ravel()
        return obs


def timed(fn: Callable[[], object], seconds: float) -> tuple[int, float]:
    n = 0
    t0 = time.perf_counter()
    while True:
        fn()
        n += 1
        elapsed = time.perf_counter() - t0
        if elapsed >= seconds:
            return n, elapsed


def bench_env(case: EnvCase, seconds: float) -> dict[str, float]:
    """Random-action throughput with resets included, between resets, and per reset."""
    env = GridWorldEnv(
        size=case.size, radius=case.radius, obstacle_density=case.density, n_xagents=case.n_xagents
    )
    actions = np.random.default_rng(0).integers(0, 4, size=1 << 20).tolist()
    env.reset(seed=0)
    steps = resets = 0
    reset_s = 0.0
    t0 = time.perf_counter()
    clock = time.perf_counter
    step = env.step
    while True:
        for _ in range(1000):
            _, _, term, trunc, _ = step(actions[steps & 0xFFFFF])
            steps += 1
            if term or trunc:
                r0 = clock()
                env.reset()
                reset_s += clock() - r0
                resets += 1
        total = clock() - t0
        if total >= seconds:
            break
    bare = BareGrid(case.size, case.radius, case.density)
    n_bare, t_bare = timed(lambda: bare.step(actions[0]), min(seconds, 1.0) / 2)
    overall = steps / total
    return {
        "steps_s": overall,
        "between_resets_s": steps / max(total - reset_s, 1e-9),
        "reset_ms": 1e3 * reset_s / max(resets, 1),
        "steps_per_episode": steps / max(resets, 1),
        "bare_steps_s": n_bare / t_bare,
        "ratio_to_bare": overall / (n_bare / t_bare),
    }


def timed_episodes(
    env: GridWorldEnv, agent: SituationalAgent, labels: EpisodeLabels, seconds: float
) -> tuple[list[dict[str, object]], float]:
    """Full runner episodes of seed 0 for about ``seconds``: their rows and the wall time."""
    monitor = EpisodeMonitor()
    rows: list[dict[str, object]] = []
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        rows.append(run_episode(env, agent, 0, len(rows), labels, monitor))
    return rows, time.perf_counter() - t0


def bench_fields(size: int, seconds: float) -> dict[str, float]:
    """Cost of one map (graph build) and of one next-hop field (BFS) at ``size``."""
    rng = np.random.default_rng(0)
    obstacles = draw_obstacles(rng, size, 0.2)
    n_map, t_map = timed(lambda: GridMap(obstacles), seconds / 2)
    world = GridMap(obstacles)
    goals = world.free[rng.integers(world.free.shape[0], size=4096)].tolist()
    it = iter(goals * 1000)
    n_bfs, t_bfs = timed(lambda: world.field_to(next(it)), seconds / 2)
    return {"map_us": 1e6 * t_map / n_map, "field_us": 1e6 * t_bfs / n_bfs}


def bench_runner(size: int, radius: int, seconds: float) -> dict[str, float]:
    """The runner's episodes with the shortest-path flow, and what the runner adds per step.

    The same episodes are replayed on the env alone (reset with the episode's seed, then the
    recorded actions), so ``added_us_step`` is the runner's own cost on top of the env's step and
    reset and the o-agent's decisions: measurement, bookkeeping, the flow's dispatch.
    """
    env = GridWorldEnv(size=size, radius=radius)
    agent = SituationalAgent(DijkstraController(), NoEstimator(), trust_horizon=7)
    labels = EpisodeLabels("dijkstra", "none", size, radius, 1, 0.1, 0.1, "epsilon_shortest", 7)
    clock = time.process_time
    monitor = EpisodeMonitor()
    rows: list[dict[str, object]] = []
    c0, t0 = clock(), time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        rows.append(run_episode(env, agent, 0, len(rows), labels, monitor))
    runner_cpu, wall = clock() - c0, time.perf_counter() - t0
    # The actions of those episodes (a second, untimed pass with the steps' log).
    log: list[dict[str, object]] = []
    for i in range(len(rows)):
        run_episode(env, agent, 0, i, labels, monitor, steps_log=log)
    actions: list[list[int]] = [[] for _ in rows]
    for entry in log:
        actions[int(entry["episode"])].append(int(entry["action"]))  # type: ignore[call-overload]
    seeds = [episode_seed(0, i) for i in range(len(rows))]
    reset, step = env.reset, env.step
    c0 = clock()
    for seed, episode_actions in zip(seeds, actions, strict=True):
        reset(seed=seed)
        for a in episode_actions:
            step(a)
    env_cpu = clock() - c0
    c0 = clock()
    for seed in seeds:
        reset(seed=seed)
    reset_cpu = clock() - c0
    steps = sum(int(r["steps"]) for r in rows)  # type: ignore[call-overload]
    decision = sum(float(r["decision_cpu_s"]) for r in rows)  # type: ignore[arg-type]
    return {
        "episodes": len(rows),
        "episodes_s": len(rows) / wall,
        "steps_s": steps / wall,
        "steps_episode": steps / len(rows),
        "decision_us_step": 1e6 * decision / steps,
        "env_us_step": 1e6 * (env_cpu - reset_cpu) / steps,
        "env_reset_us": 1e6 * reset_cpu / len(rows),
        "env_total_us_step": 1e6 * env_cpu / steps,
        "added_us_step": 1e6 * (runner_cpu - env_cpu - decision) / steps,
    }


def bench_runner_parts(size: int, radius: int, seconds: float) -> list[tuple[str, float, str]]:
    """What the runner keeps per episode and per step, each part timed on its own (µs).

    Returns:
        ``(part, µs, per)`` rows, ``per`` being "episode" or "step".
    """
    env = GridWorldEnv(size=size, radius=radius)
    agent = SituationalAgent(DijkstraController(), NoEstimator(), trust_horizon=7)
    labels = EpisodeLabels("dijkstra", "none", size, radius, 1, 0.1, 0.1, "epsilon_shortest", 7)
    monitor = EpisodeMonitor()
    run_episode(env, agent, 0, 0, labels, monitor)
    pos = env.agent_pos
    field = env.goal_field
    flat = pos[0] * size + pos[1]
    world, seen = env.grid_map, env.observed_cells
    obs = env.reset(seed=0)[0]
    part = seconds / 8

    def per_call(fn: Callable[[], object]) -> float:
        n, t = timed(fn, part)
        return 1e6 * t / n

    def row_dict() -> dict[str, object]:
        # The shape of an episodes.csv row: labels and about 40 measured columns.
        return {**labels.__dict__, **{f"c{i}": 0.0 for i in range(40)}}

    def timer_pair() -> float:
        t0 = time.thread_time()
        return time.thread_time() - t0

    return [
        (
            "monitor: clocks, psutil RSS",
            per_call(lambda: (monitor.start(), monitor.stop())),
            "episode",
        ),
        ("episode seed (SeedSequence)", per_call(lambda: episode_seed(0, 1)), "episode"),
        ("briefing", per_call(lambda: Briefing(world, env.agent_pos, env.goal, radius)), "episode"),
        ("decision memory count (memory_bytes)", per_call(agent.memory_bytes), "episode"),
        ("the row of episodes.csv (a dict of its size)", per_call(row_dict), "episode"),
        (
            "percept (observed x-agents, cell)",
            per_call(lambda: Percept(0, obs, pos, seen())),
            "step",
        ),
        ("decision timer (two thread_time reads)", per_call(timer_pair), "step"),
        ("route change (distance lookup)", per_call(lambda: field.distance(flat)), "step"),
    ]
