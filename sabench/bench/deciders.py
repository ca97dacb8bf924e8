"""The o-agent's tables: estimators (the goal estimator's own), controllers, DQN inference."""

from __future__ import annotations

import time

import numpy as np

from sabench.bench.env import timed, timed_episodes
from sabench.controllers import (
    Briefing,
    FlowSettings,
    SituationalAgent,
)
from sabench.envs import GridWorldEnv
from sabench.runner.episode import EpisodeLabels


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
    n_np, t_np = timed(lambda: net.act(obs[next(it) & 255]), seconds / 3)
    qnet = model.q_net
    with torch.inference_mode():
        n_t, t_t = timed(
            lambda: int(qnet(torch.from_numpy(obs[next(it) & 255][None])).argmax()), seconds / 3
        )
    n_sb, t_sb = timed(lambda: model.predict(obs[next(it) & 255], deterministic=True), seconds / 3)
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
    :func:`time.thread_time` (the large-grid case, ``L = 100``). A second pass over the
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
            out, wall = timed_episodes(env, agent, labels, seconds / rounds)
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
