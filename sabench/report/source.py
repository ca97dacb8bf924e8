"""One source of a report: read its jobs, write its tables and figures, return what the front
page needs (:class:`SourceResult`). :func:`sabench.report.compile_report` runs it per source."""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import pandas as pd

from sabench.errors import ResultsError
from sabench.io import atomic_write_text
from sabench.report import (
    awareness,
    clock,
    coverage,
    frontier,
    horizons,
    lead,
    paper,
    sharing,
    sweep,
    team,
)
from sabench.report import trust as trust_evidence
from sabench.report.aggregate import METRICS, paired_baseline, paired_differences, summarize
from sabench.report.collect import Job, find_jobs, load_episodes
from sabench.report.render import markdown_table, paired_markdown, results_markdown, write_summary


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


def _horizon_section(
    jobs: list[Job], out_dir: Path, seed: int
) -> tuple[str, pd.DataFrame, float, str]:
    """Write the estimator CSVs and figures; return the Markdown section ('' if no such job),
    the trust horizons, R_max and the lead's part (:func:`lead.horizon_lead`)."""
    done = horizons.horizon_jobs(jobs)
    if not done:
        return "", pd.DataFrame(), 0.3, ""
    table, cov = coverage.split_methods(horizons.load_with_settings(done, "horizons.csv"))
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
    joint = horizons.load_with_settings(done, "coverage_joint.csv")
    alpha = float(coverage.meta_alpha(done))
    frames = [
        ("horizons.csv", table),
        ("trust_horizons.csv", trust),
        ("paired_estimators.csv", pairs),
    ]
    coverage_text = ""
    if not cov.empty:
        figs.append(coverage.coverage_figure(cov, horizons.split_keys(table), alpha, out_dir))
        frames += [("coverage.csv", cov), ("coverage_joint.csv", joint)]
        coverage_text = coverage.coverage_markdown(cov, joint, horizons.split_keys(table), alpha)
    for name, frame in frames:
        buf = io.StringIO()
        frame.to_csv(buf, index=False, float_format="%.6g")
        atomic_write_text(out_dir / name, buf.getvalue())
    first = done[0].path
    meta = json.loads((first / "metadata.json").read_text()) if first else {}
    risk = meta.get("config", {}).get("risk", {})
    text = horizons.horizon_markdown(
        table,
        trust,
        pairs,
        [float(x) for x in risk.get("severities", [0.0, 0.5, 1.0])],
        int(risk.get("near_distance", 1)),
        r_max,
        figs,
    )
    return text + coverage_text, trust, r_max, lead.horizon_lead(table, trust, r_max)


@dataclass
class SourceResult:
    """What one source (a run or sweep folder) gave the report.

    Attributes:
        source: The folder.
        jobs: Its jobs, complete or not.
        episodes: Its navigation episodes (empty: none).
        figures: Its jobs' whole-job psutil figures (:func:`paper.job_figures`).
        fig4_cells: Its Fig. 4 cell table (empty unless it has that shape).
        trust: Its trust horizons (empty unless it holds a horizon study).
        r_max: The R_max of its horizon study.
        markdown: Its sections for README.md.
        danger: Its danger table by age (:func:`coverage.danger_section`).
        lead: What it varied and its headline, for the top of README.md (:mod:`lead`).
        read: How many episodes it read (``len(episodes)``; -1: not counted).
    """

    source: Path
    jobs: list[Job]
    episodes: pd.DataFrame
    figures: pd.DataFrame
    fig4_cells: pd.DataFrame
    trust: pd.DataFrame
    r_max: float
    markdown: str
    danger: pd.DataFrame = field(default_factory=pd.DataFrame)
    lead: str = ""
    read: int = -1

    @property
    def paper_shaped(self) -> bool:
        """Whether it has the shape of a paper figure: Fig. 4 (sizes x radii), Fig. 5 (sizes
        beside the shortest path) or Fig. 6 (a horizon study)."""
        return paper.is_fig4(self.episodes) or paper.is_fig5(self.episodes) or not self.trust.empty

    def slim(self) -> SourceResult:
        """The result without its episodes where the front page will not read them: a source
        that varies more than controller, size and radius is no paper figure's shape and no
        scorecard's subject (what a worker process sends back)."""
        if self.episodes.empty or not paper.other_keys(self.episodes):
            return self
        return replace(self, episodes=self.episodes.iloc[:0], read=len(self.episodes))


def compile_source(
    source: Path, out_dir: Path, prefix: str, seed: int, n_boot: int
) -> SourceResult:
    """Write one source's files into ``out_dir``; return what the README and scorecard need.

    The time it takes is counted by phase (:mod:`sabench.report.clock`): reading its jobs, its
    figures, and the rest (its tables)."""
    with clock.phase("read"):
        jobs = find_jobs(source)
        episodes = load_episodes(jobs)
    with clock.phase("tables"):
        return _tables(source, out_dir, prefix, seed, n_boot, jobs, episodes)


def _tables(
    source: Path,
    out_dir: Path,
    prefix: str,
    seed: int,
    n_boot: int,
    jobs: list[Job],
    episodes: pd.DataFrame,
) -> SourceResult:
    """:func:`compile_source` once its jobs are read."""
    summary = (
        summarize(episodes, seed=seed, n_boot=n_boot) if not episodes.empty else pd.DataFrame()
    )
    if not summary.empty:
        summary = mark_incomplete(summary, jobs)
    sections = []
    readme = []
    fig4 = pd.DataFrame()
    figures = paper.job_figures(jobs)
    # What shape the source has, asked once (each asks for every key's distinct values).
    other = paper.other_keys(episodes) if not episodes.empty else []
    fig4_shaped, fig5_shaped = paper.is_fig4(episodes, other), paper.is_fig5(episodes, other)
    if fig4_shaped:
        text, fig4 = paper.fig4_section(episodes, jobs, out_dir, prefix)
        readme.append(text)
    if fig5_shaped:
        text, _ = paper.fig5_section(episodes, out_dir, prefix, seed=seed, n_boot=n_boot)
        readme.append(text)
    elif not episodes.empty and other and episodes["size"].nunique() > 1:
        readme.append(
            "The Fig. 4 / Fig. 5 analogues and the scorecard leave this source out: besides "
            f"controller, size and radius, {', '.join(other)} vary, and "
            "they would be averaged together. Report each setting as its own sweep; every cell "
            f"is in `{prefix}summary.md`.\n\n"
        )
    is_awareness = awareness.applies(episodes, jobs)
    # An awareness study varies the sensing regime too, but pairs estimators, not policies.
    is_frontier = not episodes.empty and not is_awareness and frontier.is_frontier(episodes)
    if is_frontier:
        readme.append(frontier.frontier_section(episodes, out_dir, prefix, seed, n_boot))
    if not episodes.empty and team.is_team(episodes):
        readme.append(team.team_section(episodes, out_dir, prefix, seed, n_boot))
        if sharing.applies(episodes):
            readme.append(sharing.sharing_section(episodes, out_dir, prefix, seed, n_boot))
    if not summary.empty and not fig4_shaped and not fig5_shaped:
        # A sweep of no figure's shape (or a single run): its table, and each swept key (a
        # frontier's keys are the policies' own parameters: its frontier section shows them).
        readme.append(results_markdown(summary, prefix))
        if not is_frontier:
            text, _ = sweep.sweep_section(episodes, summary, out_dir, prefix, seed, n_boot)
            readme.append(text)
    baseline = paired_baseline(episodes) if not episodes.empty else None
    if baseline is not None:
        pairs = paired_differences(episodes, baseline=baseline, seed=seed, n_boot=n_boot)
        if not pairs.empty:
            buf = io.StringIO()
            pairs.to_csv(buf, index=False, float_format="%.6g")
            out_dir.mkdir(parents=True, exist_ok=True)
            atomic_write_text(out_dir / "paired_controllers.csv", buf.getvalue())
            sections.append(paired_markdown(pairs))
            if len(pairs) > 30:  # the README pools sizes; every cell is in the CSV
                pooled = paired_differences(
                    episodes, baseline=baseline, seed=seed, n_boot=n_boot, pool=("size",)
                )
                readme.append(
                    paired_markdown(pooled, pooled_over="size")
                    + f"Per size as well: `{prefix}paired_controllers.csv`.\n\n"
                )
            else:
                readme.append(sections[-1])
    inloop = horizons.load([j for j in jobs if j.status == "complete"], "inloop.csv")
    if not inloop.empty:
        sections.append(horizons.inloop_markdown(inloop))
    study = awareness.table(episodes, jobs, seed, n_boot) if is_awareness else None
    if study is not None and not study.empty:
        out_dir.mkdir(parents=True, exist_ok=True)
        awareness.write(study, out_dir, atomic_write_text)
        readme.append(awareness.markdown(study).replace("`awareness.", f"`{prefix}awareness."))
    # In an awareness study the evidence of each setting against none is the study's table.
    plain = not episodes.empty and (study is None or study.empty)
    evidence = trust_evidence.evidence(episodes, jobs, seed, n_boot) if plain else None
    if evidence is not None and not evidence.empty:
        buf = io.StringIO()
        evidence.to_csv(buf, index=False, float_format="%.6g")
        out_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out_dir / "trust_evidence.csv", buf.getvalue())
        readme.append(trust_evidence.evidence_markdown(evidence))
    danger_text, danger_ages = coverage.danger_section(jobs, out_dir, seed)
    if danger_text:
        sections.append(danger_text)
    horizon_text, trust, r_max, horizon_lead = _horizon_section(jobs, out_dir, seed)
    horizon_text += coverage.inloop_coverage_section(jobs, out_dir)
    sections.append(horizon_text)
    readme.append(horizon_text.replace("](fig_", f"]({prefix}fig_"))
    write_summary(summary, jobs, source, out_dir, extra="".join(sections))
    bad = [j for j in jobs if j.status != "complete"]
    if bad:
        readme.insert(
            0,
            "**Jobs not complete** (their cells are marked in the tables and none of their "
            "numbers is averaged in):\n\n"
            + markdown_table(
                ["job", "status", "why"],
                [[j.name, j.status, (j.error or "–").splitlines()[0]] for j in bad],
            )
            + "\n",
        )
    navigation_lead = (
        lead.navigation_lead(episodes, summary, lead.headline(episodes, seed, n_boot))
        if not episodes.empty and not summary.empty
        else ""
    )
    if bad:
        navigation_lead += (
            f"{len(bad)} job(s) not complete: their cells are marked in the tables below.\n\n"
        )
    return SourceResult(
        source,
        jobs,
        episodes,
        figures,
        fig4,
        trust,
        r_max,
        "".join(readme),
        danger_ages,
        lead.source_lead(source, navigation_lead, horizon_lead),
    )
