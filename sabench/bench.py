"""``python -m sabench.bench``: how fast the env and the runner are, as tables.

A benchmark, not a test: nothing here asserts a time. Machines are noisy, so every table also
gives a ratio to a reference measured in the same run (a bare numpy grid step with no x-agent
and no line of sight, the floor any grid env in Python pays).

Examples:
    python -m sabench.bench                     # every section, about 17 minutes on 2 cores
    python -m sabench.bench --sections micro    # the env, runner and controller tables (1 min)
    python -m sabench.bench --sections presets  # the paper presets end to end (about 5 min)
    python -m sabench.bench --sections train    # training every model they need (about 11 min)
    python -m sabench.bench --quick             # shorter micro runs, for a smoke check

The ``presets`` and ``train`` sections run the real commands (``python -m sabench.run
experiment=paper_fig5 hydra/launcher=joblib``, ``python -m sabench.train ...``) into a temporary
folder and time them from outside, start-up and Hydra's launching included.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sabench.controllers import (
    Briefing,
    DijkstraController,
    FlowSettings,
    Percept,
    SituationalAgent,
)
from sabench.envs import GridWorldEnv
from sabench.envs.maps import GridMap, draw_obstacles
from sabench.estimators import NoEstimator
from sabench.monitor import EpisodeMonitor
from sabench.report.render import markdown_table
from sabench.runner.episode import EpisodeLabels, run_episode
from sabench.runner.seeding import episode_seed


@dataclass(frozen=True)
class EnvCase:
    """One row of the env table."""

    size: int
    radius: int
    density: float
    n_xagents: int


#: The headline case first (size 64, radius 5, 20% obstacles, 1 x-agent): the env's speed target.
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


def _timed(fn: Callable[[], object], seconds: float) -> tuple[int, float]:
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
    n_bare, t_bare = _timed(lambda: bare.step(actions[0]), min(seconds, 1.0) / 2)
    overall = steps / total
    return {
        "steps_s": overall,
        "between_resets_s": steps / max(total - reset_s, 1e-9),
        "reset_ms": 1e3 * reset_s / max(resets, 1),
        "steps_per_episode": steps / max(resets, 1),
        "bare_steps_s": n_bare / t_bare,
        "ratio_to_bare": overall / (n_bare / t_bare),
    }


def _timed_episodes(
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
    n_map, t_map = _timed(lambda: GridMap(obstacles), seconds / 2)
    world = GridMap(obstacles)
    goals = world.free[rng.integers(world.free.shape[0], size=4096)].tolist()
    it = iter(goals * 1000)
    n_bfs, t_bfs = _timed(lambda: world.field_to(next(it)), seconds / 2)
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
        n, t = _timed(fn, part)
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


def bench_dqn_inference(radius: int, seconds: float) -> dict[str, float] | None:
    """Per-decision cost of the pretrained DQN: numpy (ours), raw torch, SB3's predict."""
    import torch
    from stable_baselines3 import DQN

    from sabench.controllers import DQNConfig
    from sabench.controllers.dqn import load_qnet
    from sabench.estimators import ESTIMATORS

    cfg = DQNConfig(train_if_missing=False)
    # The pretrained models are those of the default flow: the GRU live, trust horizon 7.
    flow = FlowSettings(estimator=ESTIMATORS["gru"](), trust_horizon=7)
    path = cfg.model_path(radius, flow)
    if not path.exists():
        return None
    net = load_qnet(cfg, radius, path, flow)
    dim = net.obs_dim
    rng = np.random.default_rng(0)
    obs = (rng.random((256, dim)) < 0.2).astype(np.float32)
    # An SB3 model with the same weights, to time its predict and check the actions agree.
    env = GridWorldEnv(size=15, radius=radius)
    model = DQN("MlpPolicy", env, policy_kwargs={"net_arch": list(cfg.net_arch)}, device="cpu")
    state = torch.load(path, weights_only=True)
    model.q_net.load_state_dict(state)
    same = all(net.act(o) == int(model.predict(o, deterministic=True)[0]) for o in obs)
    it = iter(range(1 << 30))
    n_np, t_np = _timed(lambda: net.act(obs[next(it) & 255]), seconds / 3)
    qnet = model.q_net
    with torch.inference_mode():
        n_t, t_t = _timed(
            lambda: int(qnet(torch.from_numpy(obs[next(it) & 255][None])).argmax()), seconds / 3
        )
    n_sb, t_sb = _timed(lambda: model.predict(obs[next(it) & 255], deterministic=True), seconds / 3)
    return {
        "numpy_us": 1e6 * t_np / n_np,
        "torch_us": 1e6 * t_t / n_t,
        "sb3_us": 1e6 * t_sb / n_sb,
        "same_actions": float(same),
    }


#: Estimators of the estimators table, in its order.
ESTIMATOR_ROWS: tuple[str, ...] = ("gru", "kalman", "oracle", "goal", "last_action")


def bench_estimators(size: int, seconds: float) -> list[list[object]]:
    """Per call of each estimator on x-agent trajectories: observe, and a rollout (µs).

    ``observe`` folds one sighting into a continuing track; "first horizon" is a rollout and its
    horizon-1 cell distribution (what an observed step of the flow asks for); "full rollout" is a
    rollout and all ``H`` of its action and cell distributions. Each is timed in a pass of its
    own over the same trajectories (a pass observes every step; only its own part is timed), so
    one part's allocations do not land in another's time.
    """
    from sabench.estimators import ESTIMATORS
    from sabench.estimators.data import XAgentSim

    clock = time.perf_counter
    out: list[list[object]] = []
    for name in ESTIMATOR_ROWS:
        cfg = ESTIMATORS[name]()
        if hasattr(cfg, "train_if_missing"):
            cfg.train_if_missing = False
        try:
            est = cfg.build()
        except Exception as err:  # a missing pretrained model: say so in the table
            out.append([name, f"n/a ({type(err).__name__})", "", "", "", "", ""])
            continue
        horizon = est.horizon
        row: list[object] = [name, horizon]
        split = [0.0, 0.0]  # in the full pass: the action distributions, then the cells
        for part in ("observe", "first", "full"):
            spent = 0.0
            n = seed = 0
            end = clock() + seconds / 3
            while clock() < end:
                sim = XAgentSim(size, 0.1, 0.1, "epsilon_shortest", seed)
                seed += 1
                start, goal = divmod(sim.world.starts[0], size), divmod(sim.world.goals[0], size)
                est.reset(Briefing(sim.map, start, goal, 3), sim if est.privileged else None)  # type: ignore[arg-type]
                cell = divmod(sim.cell, size)
                for t in range(40):
                    if t:
                        cell = divmod(sim.step(), size)
                    t0 = clock()
                    est.observe(t, {0: cell})
                    if part == "observe":
                        spent += clock() - t0
                        n += 1
                        continue
                    t0 = clock()
                    rollout = est._rollout(0, est.tracks[0])
                    if part == "first":
                        rollout.cell_dist(1)
                    else:
                        rollout.action_dist(horizon)
                        t1 = clock()
                        rollout.cell_dist(horizon)
                        split[0] += t1 - t0
                        split[1] += clock() - t1
                    spent += clock() - t0
                    n += 1
            row.append(f"{1e6 * spent / n:.1f}")
        row += [f"{1e6 * split[0] / n / horizon:.1f}", f"{1e6 * split[1] / n / horizon:.1f}"]
        out.append(row)
    return out


#: (size, obstacle density) rows of the goal estimator's table: the paper's size, the largest map
#: with exact hops by default (1440 free cells <= exact_max_free 1500), the largest size.
GOAL_CASES: tuple[tuple[int, float], ...] = ((15, 0.1), (40, 0.1), (100, 0.1))


def bench_goal(
    size: int,
    density: float,
    episodes: int = 3,
    steps: int | None = None,
    rollouts: int = 8,
    hops: str = "auto",
) -> dict[str, float]:
    """The goal estimator (default settings) on x-agent tracks of one size: thread CPU.

    Each episode is an :class:`~sabench.estimators.data.XAgentSim` track (epsilon 0.1) seen at
    every step. A first pass makes no rollout and times ``reset`` and ``observe`` with
    :func:`time.thread_time` (what the targets at ``L = 100`` are about). A second pass over the
    same tracks also makes ``rollouts`` full rollouts (all ``H`` horizons) per episode, evenly
    spaced, and times them and, apart, ``observe`` (with relaxed hops the fields the rollouts
    build enter the next updates).

    Args:
        size: Grid side ``L``.
        density: Obstacle density.
        episodes: Tracks (world seeds ``0..episodes-1``).
        steps: Steps per track; None means ``4 * size``.
        rollouts: Full rollouts timed per track in the second pass.
        hops: ``estimator.hops`` (the default ``auto`` chooses by the map's free cells).

    Returns:
        ``reset_ms`` (mean per episode), ``observe_us`` (mean per step, first pass),
        ``observe_rollouts_us`` (the same, second pass), ``rollout_ms`` (mean per full
        rollout), ``memory_mb`` (largest ``memory_bytes`` at an episode's end) and ``exact``
        (1.0 if the hops were exact).
    """
    from sabench.estimators import GoalConfig
    from sabench.estimators.data import XAgentSim

    clock = time.thread_time
    steps = steps or 4 * size
    every = max(steps // max(rollouts, 1), 1)
    est = GoalConfig(hops=hops).build()
    reset_s = rollout_s = 0.0
    observe_s = [0.0, 0.0]
    n_rollouts = 0
    memory = 0
    for second in (0, 1):
        for seed in range(episodes):
            sim = XAgentSim(size, density, 0.1, "epsilon_shortest", seed)
            start, goal = divmod(sim.world.starts[0], size), divmod(sim.world.goals[0], size)
            t0 = clock()
            est.reset(Briefing(sim.map, start, goal, 3))
            if not second:
                reset_s += clock() - t0
            cell = divmod(sim.cell, size)
            for t in range(steps):
                if t:
                    cell = divmod(sim.step(), size)
                t0 = clock()
                est.observe(t, {0: cell})
                observe_s[second] += clock() - t0
                if second and t % every == every - 1:
                    t0 = clock()
                    est._rollout(0, est.tracks[0]).cell_dist(est.horizon)
                    rollout_s += clock() - t0
                    n_rollouts += 1
            memory = max(memory, est.memory_bytes())
    n_steps = episodes * steps
    return {
        "reset_ms": 1e3 * reset_s / episodes,
        "observe_us": 1e6 * observe_s[0] / n_steps,
        "observe_rollouts_us": 1e6 * observe_s[1] / n_steps,
        "rollout_ms": 1e3 * rollout_s / max(n_rollouts, 1),
        "memory_mb": memory / 1e6,
        "exact": float(est.exact),
    }


#: (controller, estimator) rows of the controllers table; the committed DQN models are those of
#: the default flow (the GRU live).
CONTROLLER_CASES: tuple[tuple[str, str], ...] = (
    ("dijkstra", "none"),
    ("game", "none"),
    ("game", "oracle"),
    ("game", "kalman"),
    ("game", "gru"),
    ("dqn", "gru"),
)


def bench_controllers(
    size: int, radius: int, seconds: float, rounds: int = 6
) -> list[list[object]]:
    """Decision CPU per step of each controller (with its estimator) in full episodes.

    The cases take turns, ``rounds`` times, each running the same episodes from episode 0, so
    a slow spell of the machine falls on all of them and the ratios to the game controller
    alone compare like with like.
    """
    from sabench.controllers import CONTROLLERS
    from sabench.estimators import ESTIMATORS

    agents: dict[tuple[str, str], SituationalAgent | str] = {}
    for controller, estimator in CONTROLLER_CASES:
        ccfg = CONTROLLERS[controller]()
        if hasattr(ccfg, "train_if_missing"):
            ccfg.train_if_missing = False
        ecfg = ESTIMATORS[estimator]()
        if hasattr(ecfg, "train_if_missing"):
            ecfg.train_if_missing = False
        try:
            flow = FlowSettings(estimator=ecfg, trust_horizon=7)
            agents[(controller, estimator)] = SituationalAgent(
                ccfg.build(radius, flow), ecfg.build(), trust_horizon=7
            )
        except Exception as err:  # a missing pretrained model: say so in the table
            agents[(controller, estimator)] = f"n/a ({type(err).__name__})"
    env = GridWorldEnv(size=size, radius=radius)
    done: dict[tuple[str, str], list[dict[str, object]]] = {case: [] for case in agents}
    walls = dict.fromkeys(agents, 0.0)
    for _ in range(rounds):
        for (controller, estimator), agent in agents.items():
            if isinstance(agent, str):
                continue
            labels = EpisodeLabels(
                controller, estimator, size, radius, 1, 0.1, 0.1, "epsilon_shortest", 7
            )
            out, wall = _timed_episodes(env, agent, labels, seconds / rounds)
            done[(controller, estimator)] += out
            walls[(controller, estimator)] += wall

    def per_step(case: tuple[str, str]) -> float:
        out = done[case]
        steps = sum(int(r["steps"]) for r in out)  # type: ignore[call-overload]
        return 1e6 * sum(float(r["decision_cpu_s"]) for r in out) / max(steps, 1)  # type: ignore[arg-type]

    game_alone = per_step(("game", "none")) if done[("game", "none")] else float("nan")
    rows: list[list[object]] = []
    for case, agent in agents.items():
        if isinstance(agent, str):
            rows.append([*case, agent, "", "", "", ""])
            continue
        out = done[case]
        steps = sum(int(r["steps"]) for r in out)  # type: ignore[call-overload]
        decided = sum(int(r["steps_observed"]) + int(r["steps_estimating"]) for r in out)  # type: ignore[call-overload]
        rows.append(
            [
                *case,
                f"{per_step(case):.2f}",
                f"{per_step(case) / game_alone:.2f}",
                f"{decided / steps:.3f}",
                len(out),
                f"{steps / walls[case]:,.0f}",
            ]
        )
    return rows


#: Presets timed end to end by the ``presets`` section, in this order.
PRESETS: tuple[str, ...] = ("paper_fig5", "paper_fig4", "paper_fig6")
#: Every model the presets need: (what, command-line arguments of ``python -m sabench.train``).
TRAININGS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("GRU estimator", ("estimator=gru",)),
    ("DQN, radius 0..7", ("controller=dqn", "-m", "radius=0,1,2,3,4,5,6,7")),
)


def bench_preset(preset: str, folder: Path, launcher: str = "joblib") -> dict[str, float]:
    """Run a preset end to end in a fresh folder; wall time and what the jobs did."""
    sweep = folder / preset
    cmd = [
        sys.executable,
        "-m",
        "sabench.run",
        f"experiment={preset}",
        f"hydra/launcher={launcher}",
        "progress=false",
        f"hydra.sweep.dir={sweep}",
    ]
    t0 = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{done.stderr[-2000:]}")
    jobs = [json.loads(m.read_text()) for m in sweep.glob("*/metadata.json")]
    figures = [j.get("job", {}) for j in jobs]
    return {
        "wall_s": wall,
        "jobs": len(jobs),
        # Navigation jobs count episodes; horizon-study jobs count held-out trajectories.
        "episodes": sum(
            int(j.get("episodes") or j["config"]["horizon_study"]["episodes"]) for j in jobs
        ),
        "steps": sum(int(f.get("steps", 0)) for f in figures),
        "job_wall_s": sum(float(f.get("wall_s", 0.0)) for f in figures),
        "decision_cpu_s": sum(float(f.get("decision_cpu_s", 0.0)) for f in figures),
    }


def bench_training(args: tuple[str, ...], folder: Path) -> float:
    """Wall seconds of one ``python -m sabench.train`` command into a fresh model folder."""
    cmd = [sys.executable, "-m", "sabench.train", *args, "--out", str(folder), "--force"]
    t0 = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{done.stderr[-2000:]}")
    return time.perf_counter() - t0


def _presets_section() -> None:
    print("## Paper presets end to end (models trained already; one job per core, joblib)\n")
    rows = []
    with tempfile.TemporaryDirectory(prefix="sabench-bench-") as tmp:
        for preset in PRESETS:
            m = bench_preset(preset, Path(tmp))
            rows.append(
                [
                    preset,
                    m["jobs"],
                    f"{m['episodes']:,}",
                    f"{m['steps']:,}",
                    f"{m['wall_s']:.1f}",
                    f"{m['job_wall_s']:.1f}",
                    f"{m['decision_cpu_s']:.1f}",
                    f"{m['wall_s'] / 60:.2f}",
                ]
            )
    print(
        markdown_table(
            [
                "preset",
                "jobs",
                "episodes (trajectories)",
                "steps",
                "wall s (whole command)",
                "sum of jobs' own wall s",
                "o-agent decision CPU s",
                "minutes",
            ],
            rows,
        )
    )
    print(
        "Target: paper_fig5 and paper_fig4 each within 10 minutes on a 2-core "
        "machine. The whole command includes Python and torch start-up, the preflight of every "
        "job, Hydra composing each job's config and the workers' start.\n"
    )


def _train_section() -> None:
    print("## Training every model the presets need (from scratch, into a fresh folder)\n")
    rows = []
    total = 0.0
    with tempfile.TemporaryDirectory(prefix="sabench-train-") as tmp:
        for what, args in TRAININGS:
            wall = bench_training(args, Path(tmp))
            total += wall
            rows.append([what, f"python -m sabench.train {' '.join(args)}", f"{wall:.1f}"])
    rows.append(["all", "", f"{total:.1f} ({total / 60:.1f} min)"])
    print(markdown_table(["model", "command", "wall s"], rows))
    print("Target: every model the presets need within 20 minutes on a 2-core machine.\n")


SECTIONS: tuple[str, ...] = ("micro", "presets", "train")


def main(argv: list[str] | None = None) -> None:
    """Print the tables."""
    parser = argparse.ArgumentParser(prog="python -m sabench.bench", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="0.5 s per micro row instead of 3 s")
    parser.add_argument(
        "--sections",
        default=",".join(SECTIONS),
        help=f"comma-separated, of {', '.join(SECTIONS)} (default: all)",
    )
    args = parser.parse_args(argv)
    sections = [x.strip() for x in args.sections.split(",") if x.strip()]
    unknown = sorted(set(sections) - set(SECTIONS))
    if unknown:
        parser.error(f"--sections: unknown {unknown}; choose from {list(SECTIONS)}")
    if "micro" in sections:
        _micro(0.5 if args.quick else 3.0)
    if "presets" in sections:
        _presets_section()
    if "train" in sections:
        _train_section()


def _micro(seconds: float) -> None:
    """The env, maps, runner, DQN inference and controller tables."""

    print("## Env: random actions, resets included (steps/s)\n")
    rows = []
    for case in ENV_CASES:
        m = bench_env(case, seconds)
        rows.append(
            [
                case.size,
                case.radius,
                case.density,
                case.n_xagents,
                f"{m['steps_s']:,.0f}",
                f"{m['between_resets_s']:,.0f}",
                f"{m['reset_ms']:.3f}",
                f"{m['steps_per_episode']:.0f}",
                f"{m['ratio_to_bare']:.2f}",
            ]
        )
    print(
        markdown_table(
            [
                "size",
                "radius",
                "obstacles",
                "x-agents",
                "steps/s overall",
                "steps/s between resets",
                "ms/reset",
                "steps/episode",
                "ratio to bare grid",
            ],
            rows,
        )
    )
    print(
        "Target for the first row (the headline case): >= 150,000 steps/s overall and <= 1 ms per "
        "reset. 'bare grid': a numpy grid step with no x-agent and no line of sight, same run.\n"
    )

    print("## Maps and shortest-path fields (µs)\n")
    rows = []
    for size in (15, 32, 64, 100):
        m = bench_fields(size, seconds / 2)
        rows.append([size, f"{m['map_us']:.0f}", f"{m['field_us']:.0f}"])
    print(markdown_table(["size", "map build (graph)", "next-hop field (one BFS)"], rows))

    print("## Runner: shortest-path flow, full episodes with measurement\n")
    rows = []
    parts = {}
    for size, radius in ((15, 3), (64, 5)):
        m = bench_runner(size, radius, seconds)
        parts[(size, radius)] = (m["steps_episode"], bench_runner_parts(size, radius, seconds))
        rows.append(
            [
                size,
                radius,
                m["episodes"],
                f"{m['episodes_s']:,.0f}",
                f"{m['steps_s']:,.0f}",
                f"{m['steps_episode']:.1f}",
                f"{m['env_us_step']:.2f}",
                f"{m['env_reset_us']:.0f}",
                f"{m['decision_us_step']:.2f}",
                f"{m['added_us_step']:.2f}",
                f"{m['added_us_step'] / m['env_us_step']:.2f}",
            ]
        )
    print(
        markdown_table(
            [
                "size",
                "radius",
                "episodes",
                "episodes/s",
                "steps/s",
                "steps/episode",
                "env step CPU µs",
                "env reset CPU µs",
                "decision CPU µs/step",
                "runner adds CPU µs/step",
                "runner adds / env step",
            ],
            rows,
        )
    )
    print(
        "The same episodes are replayed on the env alone (its reset with the episode's seed, "
        "then the recorded actions); 'runner adds' is the rest of the process CPU, decisions "
        "excluded. Target: at most the env's own cost per step (ratio <= 1).\n"
    )
    print(
        "What the runner keeps, each part timed on its own (µs; per step: per-episode parts "
        "divided by the steps of an episode):\n"
    )
    (steps15, parts15), (steps64, parts64) = parts[(15, 3)], parts[(64, 5)]
    table = []
    for (name, us15, per), (_, us64, _) in zip(parts15, parts64, strict=True):
        per_step15 = us15 / steps15 if per == "episode" else us15
        per_step64 = us64 / steps64 if per == "episode" else us64
        table.append(
            [name, per, f"{us15:.2f}", f"{per_step15:.2f}", f"{us64:.2f}", f"{per_step64:.2f}"]
        )
    print(
        markdown_table(
            ["part", "per", "15 / 3: µs", "15 / 3: µs/step", "64 / 5: µs", "64 / 5: µs/step"],
            table,
        )
    )

    print("## DQN inference per decision (pretrained model, µs)\n")
    rows = []
    for radius in (3, 7):
        m = bench_dqn_inference(radius, seconds)
        if m is None:
            rows.append([radius, "no pretrained model", "", "", ""])
            continue
        rows.append(
            [
                radius,
                f"{m['numpy_us']:.2f}",
                f"{m['torch_us']:.2f}",
                f"{m['sb3_us']:.2f}",
                "yes" if m["same_actions"] else "NO",
            ]
        )
    print(
        markdown_table(
            ["radius", "numpy (sabench)", "torch forward", "SB3 predict", "same actions as SB3"],
            rows,
        )
    )
    print("Target: at most 15 µs per DQN decision, actions identical to SB3.\n")

    print("## Estimators: one call each (size 15, µs)\n")
    print(
        markdown_table(
            [
                "estimator",
                "H",
                "observe",
                "rollout, first horizon",
                "full rollout (all H)",
                "of which per horizon: actions",
                "per horizon: cells",
            ],
            bench_estimators(15, seconds),
        )
    )
    print(
        "Targets: a full rollout of H = 10 at most 60 µs for the GRU and the Kalman filter; "
        "observe at most 10 µs (GRU) and 25 µs (Kalman; filterpy's own update is about 17 µs).\n"
    )

    print("## Goal estimator by grid size (default settings, thread CPU)\n")
    rows = []
    for size, density in GOAL_CASES:
        m = bench_goal(size, density)
        rows.append(
            [
                size,
                density,
                "exact" if m["exact"] else "relaxed",
                f"{m['reset_ms']:.2f}",
                f"{m['observe_us']:.0f}",
                f"{m['observe_rollouts_us']:.0f}",
                f"{m['rollout_ms']:.2f}",
                f"{m['memory_mb']:.2f}",
            ]
        )
    print(
        markdown_table(
            [
                "size",
                "obstacles",
                "hops (auto)",
                "reset ms",
                "observe µs/step (no rollouts)",
                "observe µs/step (8 rollouts per track)",
                "full rollout ms (all H)",
                "memory MB",
            ],
            rows,
        )
    )
    print(
        "Targets at size 100 (density 0.1): reset at most 50 ms, observe at most 1 ms per step "
        "(mean over 3 tracks of 400 steps, rollouts excluded). With exact hops the first move "
        "or rollout of an episode builds every goal's field (in observe, first pass). With "
        "relaxed hops the rollouts' fields enter the updates (second pass).\n"
    )

    print("## Controllers: decision CPU of the o-agent (size 15, radius 3, 1 x-agent)\n")
    print(
        markdown_table(
            [
                "controller",
                "estimator",
                "decision CPU µs/step",
                "ratio to game alone",
                "share of steps decided by the controller",
                "episodes",
                "steps/s",
            ],
            bench_controllers(15, 3, seconds),
        )
    )
    print(
        "Target: game + gru and game + kalman at most 4x game alone (same run). Decision CPU "
        "counts the o-agent's reset and every step's decision, whatever branch decided it.\n"
    )


if __name__ == "__main__":
    main()
