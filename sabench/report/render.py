"""Write the summary as CSV and as a Markdown page."""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from sabench.io import atomic_write_text
from sabench.report.aggregate import METRICS, cell_keys
from sabench.report.collect import Job


def _num(x: object, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    if isinstance(x, float):
        return f"{x:.{digits}g}" if abs(x) < 1e4 else f"{x:.0f}"
    return str(x)


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A GitHub-flavoured Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_num(v) for v in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _cell(row: pd.Series, column: str) -> str:
    mean = row.get(f"{column}_mean")
    if mean is None or (isinstance(mean, float) and math.isnan(mean)):
        return "–"
    return f"{_num(mean)} [{_num(row[f'{column}_lo'])}, {_num(row[f'{column}_hi'])}]"


def _results_table(summary: pd.DataFrame) -> str:
    """One row per cell: its keys, episodes, status and every metric's mean [95% CI]."""
    keys = [k for k in cell_keys(summary) if k in summary.columns]
    shown = [m for m in METRICS if f"{m.column}_mean" in summary.columns]
    header = [*keys, "episodes", "status", *[m.label for m in shown]]
    rows = [
        [
            *[row[k] for k in keys],
            row["episodes"],
            row.get("status", "ok"),
            *[_cell(row, m.column) for m in shown],
        ]
        for _, row in summary.iterrows()
    ]
    return markdown_table(header, rows)


def results_markdown(summary: pd.DataFrame, prefix: str = "") -> str:
    """The README's results section: the table of ``summary.md``, pointing to the notes.

    Args:
        summary: :func:`sabench.report.aggregate.summarize`'s table (with a ``status``).
        prefix: The folder of the source's files, relative to the README (``""`` or ``name/``).
    """
    out = io.StringIO()
    out.write("## Results\n\n")
    out.write(
        "Each cell: mean [95% bootstrap CI] over episodes. What each column measures is in "
        f"`{prefix}summary.md`; standard deviations and the CI bounds in `{prefix}summary.csv`."
        "\n\n"
    )
    out.write(_results_table(summary))
    out.write("\n")
    return out.getvalue()


def summary_markdown(summary: pd.DataFrame, jobs: list[Job], source: Path, extra: str = "") -> str:
    """The page: provenance, the table of means with 95% CIs, the jobs left out, the notes."""
    complete = [j for j in jobs if j.status == "complete"]
    bad = [j for j in jobs if j.status != "complete"]
    out = io.StringIO()
    out.write("# sabench summary\n\n")
    out.write(f"Source: `{source}`; {len(complete)} complete job(s)")
    out.write(f", {len(bad)} not complete.\n\n" if bad else ".\n\n")
    if bad:
        out.write("## Jobs not in the tables\n\n")
        out.write(
            "These jobs failed, were interrupted, never started or never finished, are missing "
            "or no longer match their checksums; their cells below are marked and none of their "
            "numbers is averaged in.\n\n"
        )
        out.write(
            markdown_table(
                ["job", "status", "why"], [[j.name, j.status, j.error or "–"] for j in bad]
            )
        )
        out.write("\n")
    if summary.empty:
        if not extra:
            out.write("No complete job: nothing to summarise.\n")
        out.write(extra)
        return out.getvalue()
    shown = [m for m in METRICS if f"{m.column}_mean" in summary.columns]
    out.write("## Results\n\n")
    out.write("Each cell: mean [95% bootstrap CI] over episodes.\n\n")
    out.write(_results_table(summary))
    out.write("\n## What the columns are\n\n")
    for metric in shown:
        note = f": {metric.note}" if metric.note else ""
        out.write(f"- **{metric.label}** (`{metric.column}`){note}.\n")
    out.write(
        "- Standard deviations and the CI bounds are in `summary.csv` "
        "(`<metric>_std`, `<metric>_lo`, `<metric>_hi`).\n"
        "- The per-episode `cpu_percent` is left out here: on episodes of milliseconds it says "
        "little; each job's `metadata.json` holds psutil's `cpu_percent` over the whole job.\n\n"
    )
    out.write(extra)
    return out.getvalue()


def write_summary(
    summary: pd.DataFrame, jobs: list[Job], source: Path, out_dir: Path, extra: str = ""
) -> None:
    """Write ``summary.csv`` and ``summary.md`` (with the ``extra`` sections) atomically."""
    buf = io.StringIO()
    summary.to_csv(buf, index=False, float_format="%.6g")
    atomic_write_text(out_dir / "summary.csv", buf.getvalue())
    atomic_write_text(out_dir / "summary.md", summary_markdown(summary, jobs, source, extra))


def paired_markdown(pairs: pd.DataFrame, pooled_over: str = "") -> str:
    """Controllers minus a baseline controller on the same episodes, with bootstrap CIs."""
    fixed = {"controller", "versus", "pairs"}
    keys = [c for c in pairs.columns if c not in fixed and "_diff" not in c]
    versus = ", ".join(sorted(set(pairs["versus"])))
    what = "the shortest path" if versus == "dijkstra" else versus
    out = io.StringIO()
    out.write(f"## Paired: each controller minus {what}, same episodes\n\n")
    out.write(
        "Episodes are matched on (seed, episode) within each cell, so each difference is between "
        "two runs of the same world; mean [95% bootstrap CI over the pairs]"
        + (f"; the pairs of every {pooled_over} are pooled" if pooled_over else "")
        + ".\n\n"
    )
    metrics = [
        ("steps", "steps"),
        ("collisions_agent", "agent collisions"),
        ("collisions", "all collisions"),
        ("decision_cpu_us_per_step", "decision CPU µs/step"),
    ]
    shown = [(m, label) for m, label in metrics if f"{m}_diff" in pairs.columns]
    header = ["controller", "versus", *keys, "pairs", *[f"Δ {label}" for _, label in shown]]
    rows = []
    for _, r in pairs.iterrows():
        cells = [
            f"{_num(r[f'{m}_diff'])} [{_num(r[f'{m}_diff_lo'])}, {_num(r[f'{m}_diff_hi'])}]"
            for m, _ in shown
        ]
        rows.append([r["controller"], r["versus"], *[r[k] for k in keys], r["pairs"], *cells])
    out.write(markdown_table(header, rows))
    out.write("\n")
    return out.getvalue()
