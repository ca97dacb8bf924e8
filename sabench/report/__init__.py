"""Compile result folders into tables: collect, aggregate, render. It never re-runs simulation."""

from __future__ import annotations

import io
import json
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from sabench.errors import ResultsError
from sabench.io import atomic_write_text
from sabench.report import clock, coverage, drawer, manifest, paper, scorecard, team
from sabench.report.aggregate import CELL_KEYS, METRICS, bootstrap_ci, summarize
from sabench.report.collect import Job, find_jobs, load_episodes
from sabench.report.render import markdown_table
from sabench.report.source import SourceResult, compile_source, mark_incomplete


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
    workers: int | None = drawer.WORKERS,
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
        workers: Processes that compile the sources side by side, or for one source draw its
            figures while its tables are made (:mod:`sabench.report.drawer`; None or 0: all in
            this process).

    Returns:
        The jobs found, complete or not, of every source.

    Raises:
        ResultsError: if a source has no job, or schemas are mixed, or an episode appears twice;
            :class:`manifest.ReportFolderError` if ``out_dir`` holds files that no report wrote
            (and not ``force``). Nothing in ``out_dir`` changes then.
    """
    sources = [source] if isinstance(source, Path) else list(source)
    spec = Report(tuple(sources), out_dir, seed, n_boot, force, with_scorecard)
    return compile_reports([spec], workers)[0]


@dataclass(frozen=True)
class Report:
    """One report of :func:`compile_reports`: the arguments of :func:`compile_report`."""

    sources: tuple[Path, ...]
    out_dir: Path
    seed: int = 0
    n_boot: int = 2000
    force: bool = False
    with_scorecard: bool = False


def compile_reports(
    reports: Sequence[Report], workers: int | None = drawer.WORKERS
) -> list[list[Job]]:
    """Write several reports in one run, each as :func:`compile_report` writes it, their sources
    compiled side by side (the largest first) by ``workers`` processes.

    Every report is checked before anything is compiled, and nothing is published before every
    source of every report has compiled: a failure leaves every report folder as it was. The
    reports are then published last first (``reports/awareness/`` before ``reports/``, which
    leaves the reports nested in it alone).

    Returns:
        Per report, the jobs found, complete or not, of every source.
    """
    if any(not r.sources for r in reports):
        raise ResultsError("no source folder to report")
    names = [_section_names(list(r.sources)) for r in reports]
    folders: list[Path] = []
    results: list[dict[int, SourceResult]] = [{} for _ in reports]
    started = time.perf_counter()

    def compile_all() -> None:
        calls = [(k, i) for k, r in enumerate(reports) for i in range(len(r.sources))]
        calls.sort(key=lambda c: -_size(reports[c[0]].sources[c[1]]))  # largest first
        args = [
            (
                reports[k].sources[i],
                folders[k] / names[k][i],
                f"{names[k][i]}/" if names[k][i] else "",
                reports[k].seed,
                reports[k].n_boot,
            )
            for k, i in calls
        ]
        # One source: its figures drawn beside its tables; several: side by side, each
        # source's figures drawn by the next free worker.
        lone = len(calls) == 1
        with drawer.workers(workers if lone else None):
            for j, result, times in drawer.each(_compile, args, None if lone else workers):
                k, i = calls[j]
                results[k][i] = result
                print(_progress(result, times), file=sys.stderr, flush=True)

    def build(k: int, folder: Path) -> list[Job]:
        folders.append(folder)
        if k + 1 < len(reports):
            later = reports[k + 1]
            jobs[k + 1] = manifest.write_report(
                later.out_dir,
                later.sources,
                lambda f: build(k + 1, f),
                subfolders=names[k + 1],
                force=later.force,
            )
        else:
            compile_all()
        return _finish(
            reports[k], folder, [results[k][i] for i in range(len(reports[k].sources))], started
        )

    jobs: dict[int, list[Job]] = {}
    first = reports[0]
    jobs[0] = manifest.write_report(
        first.out_dir, first.sources, lambda f: build(0, f), subfolders=names[0], force=first.force
    )
    return [jobs[k] for k in range(len(reports))]


def _finish(report: Report, folder: Path, results: list[SourceResult], started: float) -> list[Job]:
    """The report's scorecard and README, once its sources are compiled; its jobs."""
    checks = None
    if report.with_scorecard or any(r.paper_shaped for r in results):
        checks = _scorecard(results, report.seed)
        buf = io.StringIO()
        scorecard.table(checks).to_csv(buf, index=False)
        atomic_write_text(folder / "scorecard.csv", buf.getvalue())
    atomic_write_text(folder / "README.md", readme_markdown(results, checks))
    elapsed = time.perf_counter() - started
    print(clock.total_line(len(results), elapsed, report.out_dir), file=sys.stderr)
    return [job for r in results for job in r.jobs]


def _compile(source: Path, out_dir: Path, prefix: str, seed: int, n_boot: int) -> SourceResult:
    """:func:`compile_source`, its figures drawn (:func:`drawer.wait`) before it returns; in a
    worker process, what the front page reads of it (:meth:`SourceResult.slim`)."""
    result = compile_source(source, out_dir, prefix, seed, n_boot)
    drawer.wait()
    return result.slim() if drawer.in_worker() else result


def _size(source: Path) -> int:
    """Bytes of a source's episodes files: which source takes longest to report."""
    return sum(f.stat().st_size for f in source.rglob("episodes.csv*") if f.is_file())


def _progress(result: SourceResult, times: dict[str, float]) -> str:
    """The progress line of a source just compiled (:func:`clock.progress_line`)."""
    read = result.read if result.read >= 0 else len(result.episodes)
    return clock.progress_line(result.source, len(result.jobs), read, times)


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
    "Report",
    "SourceResult",
    "bootstrap_ci",
    "compile_report",
    "compile_reports",
    "find_jobs",
    "load_episodes",
    "mark_incomplete",
    "summarize",
]
