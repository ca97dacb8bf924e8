"""Compile result folders into tables: collect, aggregate, render. It never re-runs simulation."""

from __future__ import annotations

import io
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from sabench.errors import ResultsError
from sabench.io import atomic_write_text
from sabench.report import (
    awareness,
    coverage,
    frontier,
    horizons,
    lead,
    manifest,
    paper,
    scorecard,
    sweep,
    team,
)
from sabench.report import trust as trust_evidence
from sabench.report.aggregate import (
    CELL_KEYS,
    METRICS,
    bootstrap_ci,
    paired_baseline,
    paired_differences,
    summarize,
)
from sabench.report.collect import Job, find_jobs, load_episodes
from sabench.report.render import (
    markdown_table,
    paired_markdown,
    results_markdown,
    write_summary,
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

    @property
    def paper_shaped(self) -> bool:
        """Whether it has the shape of a paper figure: Fig. 4 (sizes x radii), Fig. 5 (sizes
        beside the shortest path) or Fig. 6 (a horizon study)."""
        return paper.is_fig4(self.episodes) or paper.is_fig5(self.episodes) or not self.trust.empty


def _compile_source(
    source: Path, out_dir: Path, prefix: str, seed: int, n_boot: int
) -> SourceResult:
    """Write one source's files into ``out_dir``; return what the README and scorecard need."""
    jobs = find_jobs(source)
    episodes = load_episodes(jobs)
    summary = (
        summarize(episodes, seed=seed, n_boot=n_boot) if not episodes.empty else pd.DataFrame()
    )
    if not summary.empty:
        summary = mark_incomplete(summary, jobs)
    sections = []
    readme = []
    fig4 = pd.DataFrame()
    figures = paper.job_figures(jobs)
    if paper.is_fig4(episodes):
        text, fig4 = paper.fig4_section(episodes, jobs, out_dir, prefix)
        readme.append(text)
    if paper.is_fig5(episodes):
        text, _ = paper.fig5_section(episodes, out_dir, prefix, seed=seed, n_boot=n_boot)
        readme.append(text)
    elif not episodes.empty and paper.other_keys(episodes) and episodes["size"].nunique() > 1:
        readme.append(
            "The Fig. 4 / Fig. 5 analogues and the scorecard leave this source out: besides "
            f"controller, size and radius, {', '.join(paper.other_keys(episodes))} vary, and "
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
    if not summary.empty and not paper.is_fig4(episodes) and not paper.is_fig5(episodes):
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


def _section_names(sources: list[Path]) -> list[str]:
    """Sub-folder of each source in a report of several ('' for a report of one)."""
    if len(sources) == 1:
        return [""]
    names: list[str] = []
    for source in sources:
        name = source.resolve().name or "source"
        while name in names:
            name += "_"
        names.append(name)
    return names


def compile_report(
    source: Path | Sequence[Path],
    out_dir: Path,
    seed: int = 0,
    n_boot: int = 2000,
    force: bool = False,
    with_scorecard: bool = False,
) -> list[Job]:
    """Read every job under each source and write the report into ``out_dir``.

    Per source: ``summary.csv`` and ``summary.md`` (every cell), the paired comparisons, the
    Fig. 4 / Fig. 5 analogues where the source has their shape, else the headline metrics against
    each swept key (:mod:`sabench.report.sweep`), and the estimator tables and figures of
    ``task=horizon`` jobs. A report of several sources puts each in a sub-folder named after it.
    On top: ``README.md``, the readable document, which opens with what each source varied and
    its headline (:mod:`sabench.report.lead`), then the paper-claims scorecard
    (``scorecard.csv``) where a source has the shape of a paper figure (Fig. 4, Fig. 5, a Fig. 6
    horizon study) or ``with_scorecard``, then the figures and the tables; and
    ``manifest.json``, the list of the files the report wrote (:mod:`sabench.report.manifest`).

    Args:
        source: The run or sweep folder(s).
        out_dir: The report's folder: new, empty, or one that holds an earlier report (whose
            files the new one replaces; those it does not write again are removed).
        seed: Seed of the bootstraps.
        n_boot: Bootstrap resamples per interval.
        force: Write into a folder that holds files no report wrote (they are kept, or
            overwritten where the report writes a file of the same name).
        with_scorecard: Write the scorecard even where no source has a paper figure's shape.

    Returns:
        The jobs found, complete or not, of every source.

    Raises:
        ResultsError: if a source has no job, or schemas are mixed, or an episode appears twice;
            :class:`manifest.ReportFolderError` if ``out_dir`` holds files that no report wrote
            (and not ``force``). Nothing in ``out_dir`` changes then.
    """
    sources = [source] if isinstance(source, Path) else list(source)
    if not sources:
        raise ResultsError("no source folder to report")
    names = _section_names(sources)

    def build(folder: Path) -> list[Job]:
        results = []
        for src, name in zip(sources, names, strict=True):
            prefix = f"{name}/" if name else ""
            results.append(_compile_source(src, folder / name, prefix, seed, n_boot))
        checks = None
        if with_scorecard or any(r.paper_shaped for r in results):
            checks = _scorecard(results, seed)
            buf = io.StringIO()
            scorecard.table(checks).to_csv(buf, index=False)
            atomic_write_text(folder / "scorecard.csv", buf.getvalue())
        atomic_write_text(folder / "README.md", readme_markdown(results, checks))
        return [job for r in results for job in r.jobs]

    return manifest.write_report(out_dir, sources, build, subfolders=names, force=force)


def _pick(results: list[SourceResult], ok: Callable[[pd.DataFrame], bool], prefer=None):  # type: ignore[no-untyped-def]
    """The source whose episodes fit ``ok``: one that ``prefer`` likes, else the largest."""
    fits = [
        r
        for r in results
        if not r.episodes.empty
        and not paper.other_keys(r.episodes)
        and not team.is_team(r.episodes)  # the paper's claims are about one o-agent
        and ok(r.episodes)
    ]
    if prefer is not None and any(prefer(r.episodes) for r in fits):
        fits = [r for r in fits if prefer(r.episodes)]
    return max(fits, key=lambda r: len(r.episodes)) if fits else None


def _scorecard(results: list[SourceResult], seed: int) -> list[scorecard.Check]:
    """Every claim of the scorecard, each from the source that has the data for it."""

    def sizes(e: pd.DataFrame) -> bool:
        return e["size"].nunique() >= 3

    def radii(e: pd.DataFrame) -> bool:
        return e["radius"].nunique() >= 3

    def name(r: SourceResult) -> str:
        return str(r.source)

    checks: list[scorecard.Check] = []
    linear = _pick(results, sizes, prefer=paper.is_fig5)
    checks += (
        scorecard.linear_time(linear.episodes, name(linear))
        if linear
        else [scorecard.not_measured(scorecard.CLAIM_LINEAR, "no results over 3+ sizes")]
    )
    falls = _pick(results, sizes)
    checks += (
        scorecard.collisions_fall(falls.episodes, name(falls))
        if falls
        else [scorecard.not_measured(scorecard.CLAIM_COLLISIONS, "no results over 3+ sizes")]
    )
    conv = _pick(results, lambda e: sizes(e) and paper.is_fig5(e))
    checks += (
        scorecard.converge(conv.episodes, name(conv))
        if conv
        else [
            scorecard.not_measured(
                scorecard.CLAIM_CONVERGE, "no results over 3+ sizes beside the shortest path"
            )
        ]
    )
    flat = _pick(results, radii)
    checks += (
        scorecard.constant_over_radius(flat.episodes, name(flat), seed=seed)
        if flat
        else [scorecard.not_measured(scorecard.CLAIM_CONSTANT, "no results over 3+ radii")]
    )
    # A sweep over radius alone (one size) answers the growth claim too: the check normalises
    # each size's figures by their own mean over radius.
    grow = _pick(results, radii, prefer=paper.is_fig4)
    if grow is not None:
        cells = grow.fig4_cells
        if cells.empty:
            cells = paper.fig4_cells(grow.episodes, grow.figures)
        checks += scorecard.grows_with_radius(cells, name(grow))
    else:
        checks.append(scorecard.not_measured(scorecard.CLAIM_GROWTH, "no results over 3+ radii"))
    studies = [r for r in results if not r.trust.empty]
    if studies:
        checks += scorecard.horizon_claim(studies[0].trust, studies[0].r_max, name(studies[0]))
    else:
        checks.append(scorecard.not_measured(scorecard.CLAIM_HORIZON, "no horizon study"))
    dangers = [r for r in results if not r.danger.empty]
    if dangers:
        checks += coverage.danger_claim(dangers[0].danger, name(dangers[0]))
    else:
        checks.append(
            scorecard.not_measured(coverage.CLAIM_DANGER, "no navigation job wrote danger.csv")
        )
    return checks


def readme_markdown(
    results: list[SourceResult], checks: list[scorecard.Check] | None = None
) -> str:
    """The report's front page: what each source varied and its headline, the provenance, the
    scorecard (``checks``; None: none), then every source's sections."""
    out = io.StringIO()
    out.write("# sabench report\n\n")
    out.write(
        "Compiled by `python -m sabench.report` from the result folders below; nothing in it is "
        "typed in. Means carry 95% bootstrap confidence intervals.\n\n"
    )
    out.write("## What was run\n\n")
    for r in results:
        out.write(r.lead or f"**`{r.source}`**: no complete job with results.\n\n")
    rows = []
    for r in results:
        complete = [j for j in r.jobs if j.status == "complete"]
        meta = _first_metadata(complete)
        machine = meta.get("machine") or {}
        commit = ", ".join(_commits(complete)) or "?"
        cpus, ram = machine.get("cpu_count_logical", "?"), machine.get("memory_total_gb", "?")
        where = f"{cpus} CPUs, {ram} GB"
        rows.append([f"`{r.source}`", len(complete), len(r.jobs) - len(complete), commit, where])
    out.write("Where each source's jobs ran:\n\n")
    out.write(
        markdown_table(["source", "complete jobs", "not complete", "commit", "machine"], rows)
    )
    out.write("\n")
    if checks is not None:
        out.write(_scorecard_markdown(checks))
    for r in results:
        out.write(f"# Results of `{r.source}`\n\n")
        out.write(r.markdown or "No complete job with results here: nothing to show.\n\n")
    return out.getvalue()


def _scorecard_markdown(checks: list[scorecard.Check]) -> str:
    """The scorecard section of README.md: the table of checks and their criteria."""
    out = io.StringIO()
    out.write("## Paper-claims scorecard\n\n")
    out.write(
        "Each claim of the paper's results section as a check on these results (criteria in "
        "`sabench/report/scorecard.py`; the table is `scorecard.csv`).\n\n"
    )
    out.write(
        markdown_table(
            ["claim", "subject", "measured", "verdict"],
            [[c.claim, c.subject, c.measured, f"**{c.verdict}**"] for c in checks],
        )
    )
    out.write("\nCriteria:\n\n")
    seen = set()
    for c in checks:
        if c.criterion and (c.claim, c.criterion) not in seen:
            seen.add((c.claim, c.criterion))
            out.write(f"- *{c.claim}*: {c.criterion}.\n")
    out.write("\n")
    return out.getvalue()


def _commits(jobs: list[Job]) -> list[str]:
    """Every commit (with its dirty flag) the jobs were run at, with how many jobs each: a
    resumed sweep can hold jobs of several."""
    counts: dict[str, int] = {}
    for job in jobs:
        if job.path is None or not (job.path / "metadata.json").exists():
            continue
        git = json.loads((job.path / "metadata.json").read_text()).get("git") or {}
        label = (git.get("commit") or "?")[:12] + (" (dirty)" if git.get("dirty") else "")
        counts[label] = counts.get(label, 0) + 1
    if len(counts) == 1:
        return list(counts)
    return [f"{label} ({n} jobs)" for label, n in sorted(counts.items())]


def _first_metadata(jobs: list[Job]) -> dict:  # type: ignore[type-arg]
    for job in jobs:
        if job.path is not None and (job.path / "metadata.json").exists():
            return json.loads((job.path / "metadata.json").read_text())
    return {}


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
