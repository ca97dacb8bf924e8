"""``task=horizon``: how far ahead an estimator can be trusted (paper Sec. IV-C, Fig. 6).

Held-out x-agent trajectories of the run's world settings (the ``test`` split of the master seed:
the same trajectories for every estimator, none of them seen in training) are played step by
step. The estimator observes the x-agent at every step, as when it is in sight; at every anchor
step ``t`` (from ``min_history - 1`` on, every ``anchor_every`` steps, while ``t + H`` is inside
the trajectory) the rollout it would act on is scored against the true future. ``h`` counts steps
after ``t``; with ``update_every = n > 1`` that rollout may be up to ``n - 1`` steps old, so step
``t + h`` is its horizon ``h + lag`` and only ``h <= H - lag`` is scored (the accuracy-for-compute
trade of paper Sec. III-A shows as lower accuracy). For each horizon ``h`` are scored: the
predicted action (argmax of the action distribution) against the true move at ``t + h``, the
mode of the cell distribution against the true cell, their Manhattan distance, and the risk
events of :mod:`sabench.risk`. CIs are cluster-bootstrap intervals over trajectories.

Files of a horizon job: ``horizons.csv`` (one row per horizon), ``horizon_episodes.csv`` (per
trajectory and horizon, for paired comparisons), ``metadata.json``, ``status.json``.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import pandas as pd

from sabench.config import HorizonSettings
from sabench.controllers.base import Briefing
from sabench.estimators.base import Estimator
from sabench.estimators.data import XAgentSim, split_seed
from sabench.risk import RiskModel, cluster_bootstrap, horizon_risk
from sabench.types import MOVES


def evaluate(
    estimator: Estimator,
    size: int,
    density: float,
    epsilon: float,
    policy: str,
    radius: int,
    seed: int,
    settings: HorizonSettings,
) -> tuple[pd.DataFrame, dict[str, float]]:
    """Score ``estimator`` on the held-out trajectories.

    Returns:
        One row per (trajectory, anchor, horizon) with ``episode``, ``horizon``, ``action_hit``,
        ``cell_hit``, ``manhattan``; and the estimator's cost figures.
    """
    H = estimator.horizon
    length = settings.length or 4 * size
    rows: list[tuple[int, int, int, int, int]] = []
    observe_s = rollout_s = 0.0
    n_observe = n_rollout = 0
    memory = 0
    clock = time.thread_time
    for episode in range(settings.episodes):
        sim = XAgentSim(size, density, epsilon, policy, split_seed(seed, "test", episode))
        world = sim.map
        start = divmod(sim.world.starts[0], size)
        goal = divmod(sim.world.goals[0], size)
        estimator.reset(Briefing(world, start, goal, radius), sim if estimator.privileged else None)  # type: ignore[arg-type]
        cells = [divmod(sim.cell, size)]
        pending: list[tuple[int, Any]] = []
        for t in range(length + 1):
            if t > 0:
                cells.append(divmod(sim.step(), size))
            t0 = clock()
            estimator.observe(t, {0: cells[t]})
            observe_s += clock() - t0
            n_observe += 1
            if t + 1 >= settings.min_history and t % settings.anchor_every == 0 and t + H <= length:
                t0 = clock()
                rollout = estimator.rollout(0, t)
                _ = rollout.cells  # all H cell distributions inside the timer: the full cost
                rollout_s += clock() - t0
                n_rollout += 1
                pending.append((t, rollout))
        memory = max(memory, estimator.memory_bytes())
        for t, rollout in pending:
            # With update_every > 1 the rollout in use may come from an earlier observation:
            # step t + h is then its horizon h + lag, and what lies past H is not predicted.
            lag = t - rollout.origin_t
            for h in range(1, H + 1 - lag):
                true = cells[t + h]
                prev = cells[t + h - 1]
                move = (true[0] - prev[0], true[1] - prev[1])
                guess = rollout.mode(h + lag)
                dist = abs(guess[0] - true[0]) + abs(guess[1] - true[1])
                act = int(np.argmax(rollout.action_probs[h + lag - 1]))
                rows.append((episode, h, int(MOVES[act] == move), int(dist == 0), dist))
    table = pd.DataFrame(
        rows, columns=["episode", "horizon", "action_hit", "cell_hit", "manhattan"]
    )
    cost = {
        "observe_us": 1e6 * observe_s / max(n_observe, 1),
        "rollout_us": 1e6 * rollout_s / max(n_rollout, 1),
        "rollouts": float(n_rollout),
        "memory_kb": memory / 1024,
    }
    return table, cost


def horizon_table(
    samples: pd.DataFrame, model: RiskModel, seed: int, n_boot: int = 1000
) -> pd.DataFrame:
    """One row per horizon: accuracies, Manhattan error, event probabilities and risk, with CIs."""
    rng = np.random.default_rng(seed)
    out = []
    for h, group in samples.groupby("horizon", sort=True):
        clusters = group["episode"].to_numpy()
        vals = group[["action_hit", "cell_hit", "manhattan"]].to_numpy(dtype=float)
        lo, hi = cluster_bootstrap(vals, clusters, rng, n_boot)
        mean = vals.mean(axis=0)
        r = horizon_risk(group["manhattan"].to_numpy(), clusters, model, rng, n_boot)
        row: dict[str, Any] = {"horizon": int(h), "n": len(group), "episodes": len(set(clusters))}
        for i, name in enumerate(("action_accuracy", "cell_accuracy", "manhattan_error")):
            row[name], row[f"{name}_lo"], row[f"{name}_hi"] = mean[i], lo[i], hi[i]
        for i, event in enumerate(model.events):
            row[f"p_{event}"] = r.probabilities[i]
            row[f"p_{event}_lo"] = r.probabilities_lo[i]
            row[f"p_{event}_hi"] = r.probabilities_hi[i]
        row["risk"], row["risk_lo"], row["risk_hi"] = r.risk, r.risk_lo, r.risk_hi
        out.append(row)
    return pd.DataFrame(out)


def per_episode(samples: pd.DataFrame) -> pd.DataFrame:
    """Sums per (trajectory, horizon): the unit of paired comparisons between estimators."""
    return (
        samples.groupby(["episode", "horizon"], sort=True)
        .agg(
            n=("cell_hit", "size"),
            action_hits=("action_hit", "sum"),
            cell_hits=("cell_hit", "sum"),
            manhattan_sum=("manhattan", "sum"),
        )
        .reset_index()
    )
