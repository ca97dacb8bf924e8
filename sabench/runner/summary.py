"""The one line a finished job prints on the terminal."""

from __future__ import annotations

import pandas as pd

from sabench.config import RunConfig


def summary_line(cfg: RunConfig, table: pd.DataFrame) -> str:
    """One line of what a job measured, for the terminal."""
    if cfg.task == "horizon":
        if table.empty or "cell_accuracy" not in table:
            return "no horizons scored"
        first, last = table.iloc[0], table.iloc[-1]
        return (
            f"{cfg.estimator.name}: cell accuracy {first['cell_accuracy']:.3f} at h="
            f"{int(first['horizon'])}, {last['cell_accuracy']:.3f} at h={int(last['horizon'])}; "
            f"risk {first['risk']:.3f} at h={int(first['horizon'])}"
        )
    if table.empty or "steps" not in table:
        return "no episodes"
    done = table[table["success"].astype(bool)]
    steps = f"{done['steps'].mean():.2f}" if len(done) else "n/a"
    if cfg.env.n_oagents > 1:
        return (
            f"{len(table)} episodes of {cfg.env.n_oagents} o-agents ({cfg.controller.name}+"
            f"{cfg.estimator.name}, perception {cfg.perception.name}) at size {cfg.size}, radius "
            f"{cfg.radius}: all arrived (csr) {table['csr'].mean():.3f}, arrived (isr) "
            f"{table['isr'].mean():.3f}, makespan {table['makespan'].mean():.2f} steps, "
            f"collisions {table['collisions'].mean():.3f} per episode (between o-agents "
            f"{table['collisions_oagent'].mean():.3f}), decision CPU "
            f"{table['decision_cpu_us_per_step'].mean():.1f} µs per o-agent step"
        )
    return (
        f"{len(table)} episodes of {cfg.controller.name}+{cfg.estimator.name} at size {cfg.size}, "
        f"radius {cfg.radius}: success {table['success'].mean():.3f}, time to destination "
        f"{steps} steps, collisions {table['collisions'].mean():.3f} per episode, decision CPU "
        f"{table['decision_cpu_us_per_step'].mean():.1f} µs/step"
    )
