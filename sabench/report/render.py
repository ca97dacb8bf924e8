"""Write the summary as CSV and as a Markdown page."""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from sabench.io import atomic_write_text
from sabench.report.aggregate import METRICS, Metric, cell_keys
from sabench.report.collect import Job


def _num(x: object, digits: int = 3, sign: bool = False, scale: float | None = None) -> str:
    """A number as a table shows it: ``digits`` significant digits in plain decimals, never in
    scientific notation (``0.000066``, ``1070``: a whole number from ``10**digits`` up), trailing
    zeros dropped; ``–`` for None or NaN; ``+`` before a positive number if ``sign``. With
    ``scale``, the digits are those of a number of that size (a CI bound near 0 written to the
    decimals of its interval: ``0``, not ``0.00000208``)."""
    if x is None or (isinstance(x, float | np.floating) and math.isnan(x)):
        return "–"
    if not isinstance(x, float | np.floating):
        return str(x)
    x = float(x)
    if math.isinf(x):
        return ("+" if sign and x > 0 else "") + ("inf" if x > 0 else "-inf")
    size = abs(scale) if scale is not None and math.isfinite(scale) and scale else abs(x)
    magnitude = math.floor(math.log10(size)) if size else 0
    decimals = max(digits - 1 - magnitude, 0)
    text = f"{x:.{decimals}f}"
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    if text in ("-0", "0"):
        return "0"
    return f"+{text}" if sign and x > 0 else text


def ci_text(mean: float, lo: float, hi: float, sign: bool = False, factor: float = 1.0) -> str:
    """``mean [lo, hi]``, all three to the decimals of the largest in size, each times
    ``factor`` (a change of unit); ``–`` for a missing mean."""
    if mean is None or math.isnan(mean):
        return "–"
    values = [v * factor for v in (mean, lo, hi)]
    finite = [abs(v) for v in values if math.isfinite(v)]
    scale = max(finite) if finite else None
    a, b, c = (_num(v, sign=sign, scale=scale) for v in values)
    return f"{a} [{b}, {c}]"


#: The units a time is shown in, largest first: (name, seconds).
TIME_UNITS: tuple[tuple[str, float], ...] = (("s", 1.0), ("ms", 1e-3), ("µs", 1e-6))


def time_unit(values: object, seconds: float) -> tuple[str, float]:
    """The unit that shows these times readably, and the factor that converts them to it.

    The largest of s, ms and µs in which the typical value (the median of the nonzero absolute
    values) is at least 1, so a column reads ``54.6`` µs rather than ``5.46e-05`` s.

    Args:
        values: The times, each in units of ``seconds`` (1.0 for seconds, 1e-6 for µs).
        seconds: The unit of ``values``, in seconds.

    Returns:
        ``(unit name, factor)``: shown value = value x factor.
    """
    x = np.abs(np.asarray(values, dtype=float)) * seconds
    x = x[np.isfinite(x) & (x > 0)]
    typical = float(np.median(x)) if x.size else seconds
    for name, size in TIME_UNITS:
        if typical >= size:
            return name, seconds / size
    name, size = TIME_UNITS[-1]
    return name, seconds / size


#: What an interval [0, 0] means: the bootstrap resamples only what was seen.
ZERO_EVENTS = (
    "An interval [0, 0] (or [1, 1] for a rate) means no episode differed: resampling cannot "
    "bound what it never saw; for an event seen in none of n episodes, the 95% upper bound of "
    "its rate per episode is about 3/n (the rule of three: 0.03 at n = 100)."
)


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A GitHub-flavoured Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_num(v) for v in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _cell(row: pd.Series, column: str, factor: float = 1.0) -> str:
    mean = row.get(f"{column}_mean")
    if mean is None or (isinstance(mean, float) and math.isnan(mean)):
        return "–"
    lo, hi = row[f"{column}_lo"] * factor, row[f"{column}_hi"] * factor
    return f"{_num(mean * factor)} [{_num(lo)}, {_num(hi)}]"


def shown_metrics(summary: pd.DataFrame) -> list[tuple[Metric, str, float]]:
    """The metrics of the summary as its tables show them: ``(metric, header, factor)``, a time
    in the unit that reads best over its column (:func:`time_unit`), the others as they are."""
    out = []
    for metric in METRICS:
        if f"{metric.column}_mean" not in summary.columns:
            continue
        if metric.seconds:
            unit, factor = time_unit(summary[f"{metric.column}_mean"], metric.seconds)
            out.append((metric, metric.relabel(unit), factor))
        else:
            out.append((metric, metric.label, 1.0))
    return out


def _results_table(summary: pd.DataFrame) -> str:
    """One row per cell: its keys, episodes, status and every metric's mean [95% CI]."""
    keys = [k for k in cell_keys(summary) if k in summary.columns]
    shown = shown_metrics(summary)
    header = [*keys, "episodes", "status", *[label for _, label, _ in shown]]
    rows = [
        [
            *[row[k] for k in keys],
            row["episodes"],
            row.get("status", "ok"),
            *[_cell(row, m.column, factor) for m, _, factor in shown],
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
        f"`{prefix}summary.md`; standard deviations and the CI bounds in `{prefix}summary.csv`. "
        f"{ZERO_EVENTS}\n\n"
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
    out.write("## Results\n\n")
    out.write(f"Each cell: mean [95% bootstrap CI] over episodes. {ZERO_EVENTS}\n\n")
    out.write(_results_table(summary))
    out.write("\n## What the columns are\n\n")
    for metric, label, _ in shown_metrics(summary):
        note = f": {metric.note}" if metric.note else ""
        held = f", in {metric.unit}" if label != metric.label else ""
        out.write(f"- **{label}** (`{metric.column}`{held}){note}.\n")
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
    # (column, label, the column's time unit in seconds: 0 for no time)
    metrics = [
        ("steps", "steps", 0.0),
        ("collisions_agent", "agent collisions", 0.0),
        ("collisions", "all collisions", 0.0),
        ("decision_cpu_us_per_step", "decision CPU {unit}/step", 1e-6),
    ]
    shown = []
    for column, label, seconds in metrics:
        if f"{column}_diff" not in pairs.columns:
            continue
        unit, factor = time_unit(pairs[f"{column}_diff"], seconds) if seconds else ("", 1.0)
        shown.append((column, label.format(unit=unit), factor))
    header = ["controller", "versus", *keys, "pairs", *[f"Δ {label}" for _, label, _ in shown]]
    rows = []
    for _, r in pairs.iterrows():
        cells = [
            ci_text(r[f"{m}_diff"], r[f"{m}_diff_lo"], r[f"{m}_diff_hi"], factor=f)
            for m, _, f in shown
        ]
        rows.append([r["controller"], r["versus"], *[r[k] for k in keys], r["pairs"], *cells])
    out.write(markdown_table(header, rows))
    out.write("\n")
    return out.getvalue()
