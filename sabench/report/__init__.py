"""Compile result folders into tables: collect, aggregate, render. It never re-runs simulation."""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import pandas as pd

from sabench.errors import ResultsError
from sabench.report import horizons
from sabench.report.aggregate import (
    CELL_KEYS,
    METRICS,
    bootstrap_ci,
    paired_differences,
    summarize,
)
from sabench.report.collect import Job, find_jobs, load_episodes
from sabench.report.render import paired_markdown, write_summary
from sabench.runner.io import atomic_write_text

#: Every file a report may write (removed from the output folder before a new report).
REPORT_FILES: tuple[str, ...] = (
    "summary.csv",
    "summary.md",
    "paired_controllers.csv",
    "horizons.csv",
    "trust_horizons.csv",
    "paired_estimators.csv",
    "fig_accuracy.png",
    "fig_risk.png",
)


def _cell_of(job: Job) -> dict[str, object]:
    cfg = job.config or {}
    env = cfg.get("env") or {}
    return {
        "controller": (cfg.get("controller") or {}).get("name"),
        "estimator": (cfg.get("estimator") or {}).get("name"),
        "size": cfg.get("size"),
        "radius": cfg.get("radius"),
        "n_xagents": env.get("n_xagents"),
        "obstacle_density": env.get("obstacle_density"),
        "epsilon": env.get("epsilon"),
        "xagent_policy": env.get("xagent_policy"),
        "trust_horizon": cfg.get("trust_horizon"),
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
        cell = {k: v for k, v in _cell_of(job).items() if v is not None}
        if not {"controller", "estimator", "size", "radius"} <= set(cell) or summary.empty:
            continue
        match = pd.Series(True, index=summary.index)
        for key, value in cell.items():
            if key in summary.columns:
                match &= summary[key].astype(str) == str(value)
        if match.any():
            summary.loc[match, metric_cols] = math.nan
            summary.loc[match, "status"] = f"incomplete ({job.status} job)"
        else:
            shown = {k: v for k, v in cell.items() if k in summary.columns}
            extra.append({**shown, "episodes": 0, "jobs": 0, "status": f"{job.status} job"})
    if extra:
        summary = pd.concat([summary, pd.DataFrame(extra)], ignore_index=True)
    return summary


def _horizon_section(jobs: list[Job], out_dir: Path, seed: int) -> str:
    """Write the estimator CSVs and figures; return the Markdown section ('' if no such job)."""
    done = horizons.horizon_jobs(jobs)
    if not done:
        return ""
    table = horizons.load_with_settings(done, "horizons.csv")
    keys = [*horizons.split_keys(table), "horizon"]
    dup = table.duplicated(subset=keys, keep=False)
    if dup.any():
        names = sorted(set(table.loc[dup, "job"]))
        raise ResultsError(
            f"the same estimator and settings appear in several horizon jobs ({', '.join(names)}); "
            "report them separately"
        )
    thresholds, r_max = horizons.thresholds_of(done)
    trust = horizons.trust_table(table, thresholds)
    per_traj = horizons.load_with_settings(done, "horizon_episodes.csv")
    labels = table.drop_duplicates("job").set_index("job")
    for key in horizons.SPLIT_KEYS:
        if key in labels and key not in per_traj:
            per_traj[key] = per_traj["job"].map(labels[key])
    pairs = horizons.paired(per_traj, seed)
    out_dir.mkdir(parents=True, exist_ok=True)
    figs = horizons.figures(table, r_max, out_dir)
    for name, frame in (
        ("horizons.csv", table),
        ("trust_horizons.csv", trust),
        ("paired_estimators.csv", pairs),
    ):
        buf = io.StringIO()
        frame.to_csv(buf, index=False, float_format="%.6g")
        atomic_write_text(out_dir / name, buf.getvalue())
    first = done[0].path
    meta = json.loads((first / "metadata.json").read_text()) if first else {}
    risk = meta.get("config", {}).get("risk", {})
    return horizons.horizon_markdown(
        table,
        trust,
        pairs,
        [float(x) for x in risk.get("severities", [0.0, 0.5, 1.0])],
        int(risk.get("near_distance", 1)),
        r_max,
        figs,
    )


def compile_report(source: Path, out_dir: Path, seed: int = 0, n_boot: int = 2000) -> list[Job]:
    """Read every job under ``source`` and write the report into ``out_dir``.

    Navigation jobs give ``summary.csv`` and the results table; ``task=horizon`` jobs give
    ``horizons.csv``, ``trust_horizons.csv``, ``paired_estimators.csv`` and two figures; all of it
    is described in ``summary.md``.

    Returns:
        The jobs found, complete or not.

    Raises:
        ResultsError: if there is no job, or schemas are mixed, or an episode appears twice.
    """
    jobs = find_jobs(source)
    episodes = load_episodes(jobs)
    for name in REPORT_FILES:  # a report never keeps a file of an earlier one
        (out_dir / name).unlink(missing_ok=True)
    summary = (
        summarize(episodes, seed=seed, n_boot=n_boot) if not episodes.empty else pd.DataFrame()
    )
    if not summary.empty:
        summary = mark_incomplete(summary, jobs)
    sections = []
    if not episodes.empty:
        pairs = paired_differences(episodes, seed=seed, n_boot=n_boot)
        if not pairs.empty:
            buf = io.StringIO()
            pairs.to_csv(buf, index=False, float_format="%.6g")
            out_dir.mkdir(parents=True, exist_ok=True)
            atomic_write_text(out_dir / "paired_controllers.csv", buf.getvalue())
            sections.append(paired_markdown(pairs))
    inloop = horizons.load([j for j in jobs if j.status == "complete"], "inloop.csv")
    if not inloop.empty:
        sections.append(horizons.inloop_markdown(inloop))
    sections.append(_horizon_section(jobs, out_dir, seed))
    write_summary(summary, jobs, source, out_dir, extra="".join(sections))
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
