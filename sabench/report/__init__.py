"""Compile result folders into tables: collect, aggregate, render. It never re-runs simulation."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from sabench.report.aggregate import CELL_KEYS, METRICS, bootstrap_ci, summarize
from sabench.report.collect import Job, find_jobs, load_episodes
from sabench.report.render import write_summary


def _cell_of(job: Job) -> dict[str, object]:
    cfg = job.config or {}
    return {
        "controller": (cfg.get("controller") or {}).get("name"),
        "estimator": (cfg.get("estimator") or {}).get("name"),
        "size": cfg.get("size"),
        "radius": cfg.get("radius"),
    }


def mark_incomplete(summary: pd.DataFrame, jobs: list[Job]) -> pd.DataFrame:
    """Add a ``status`` column; blank the numbers of cells that a failed or missing job belongs to.

    A cell with a failed job is not averaged over its remaining jobs: its numbers would describe
    a different sample than the one asked for.
    """
    summary = summary.copy()
    summary["status"] = "ok"
    bad = [j for j in jobs if j.status != "complete"]
    metric_cols = [c for c in summary.columns if any(c.startswith(m.column + "_") for m in METRICS)]
    extra = []
    for job in bad:
        cell = _cell_of(job)
        if any(v is None for v in cell.values()) or summary.empty:
            continue
        match = pd.Series(True, index=summary.index)
        for key, value in cell.items():
            match &= summary[key].astype(str) == str(value)
        if match.any():
            summary.loc[match, metric_cols] = math.nan
            summary.loc[match, "status"] = f"incomplete ({job.status} job)"
        else:
            extra.append({**cell, "episodes": 0, "jobs": 0, "status": f"{job.status} job"})
    if extra:
        summary = pd.concat([summary, pd.DataFrame(extra)], ignore_index=True)
    return summary


def compile_report(source: Path, out_dir: Path, seed: int = 0, n_boot: int = 2000) -> list[Job]:
    """Read every job under ``source`` and write ``summary.csv`` and ``summary.md`` to ``out_dir``.

    Returns:
        The jobs found, complete or not.

    Raises:
        ResultsError: if there is no job, or schemas are mixed, or an episode appears twice.
    """
    jobs = find_jobs(source)
    episodes = load_episodes(jobs)
    summary = (
        summarize(episodes, seed=seed, n_boot=n_boot) if not episodes.empty else pd.DataFrame()
    )
    if not summary.empty:
        summary = mark_incomplete(summary, jobs)
    write_summary(summary, jobs, source, out_dir)
    return jobs


__all__ = [
    "CELL_KEYS",
    "METRICS",
    "Job",
    "bootstrap_ci",
    "compile_report",
    "find_jobs",
    "load_episodes",
    "mark_incomplete",
    "summarize",
]
