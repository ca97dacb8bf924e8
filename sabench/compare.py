"""``python -m sabench.compare BASELINE NEW``: do two result folders hold the same outcomes?

``make baseline-check`` re-runs the smoke presets and compares them with ``baselines/smoke``.
Jobs are matched by their folder path below each root (``smoke/controller=dqn,...``). For every
job both sides must be complete and hold the same outcomes: every column of ``episodes.csv`` (or
``.xz``) and of ``horizons.csv`` / ``horizon_episodes.csv`` except the ones that measure time or
memory, which differ from run to run by nature (and those named by ``--ignore``). A table that
differs is listed with its first difference, how many rows differ, and which. Exit status 0:
the same; 1: differences (listed); 2: a folder cannot be read.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

from sabench.errors import ResultsError
from sabench.report.collect import episodes_file, find_jobs
from sabench.runner import TIMING_COLUMNS

#: Columns of the horizon tables that measure cost rather than outcome.
HORIZON_COST_COLUMNS: tuple[str, ...] = ("observe_cpu_us", "rollout_cpu_us", "memory_kb")


def _tables(job_dir: Path, ignore: tuple[str, ...] = ()) -> dict[str, pd.DataFrame]:
    out = {}
    file = episodes_file(job_dir)
    if file is not None:
        drop = [*TIMING_COLUMNS, *ignore]
        out["episodes"] = pd.read_csv(file).drop(columns=drop, errors="ignore")
    for name in ("horizons.csv", "horizon_episodes.csv"):
        if (job_dir / name).exists():
            table = pd.read_csv(job_dir / name)
            out[name] = table.drop(columns=[*HORIZON_COST_COLUMNS, *ignore], errors="ignore")
    return out


def _jobs(root: Path) -> dict[str, object]:
    return {
        str(job.path.relative_to(root)) if job.path else f"missing:{job.name}": job
        for job in find_jobs(root)
    }


def _plain(value: object) -> object:
    """A numpy scalar as the Python value it holds (for a readable repr)."""
    item = getattr(value, "item", None)
    return item() if callable(item) else value


def _differ(a: pd.DataFrame, b: pd.DataFrame) -> str:
    if list(a.columns) != list(b.columns):
        return f"columns differ: {sorted(set(a.columns) ^ set(b.columns))}"
    if len(a) != len(b):
        return f"{len(a)} rows against {len(b)}"
    differs = pd.Series(False, index=a.index)
    columns = []
    first = ""
    for column in a.columns:
        x, y = a[column], b[column]
        if pd.api.types.is_float_dtype(x) and pd.api.types.is_float_dtype(y):
            same = ((x - y).abs() <= 1e-9 * (1 + y.abs())) | (x.isna() & y.isna())
        else:
            same = x.astype(str) == y.astype(str)
        if not same.all():
            columns.append(column)
            differs |= ~same
            if not first:
                row = int((~same).to_numpy().argmax())
                first = (
                    f"column {column} differs first in row {row}: {_plain(x.iloc[row])!r} "
                    f"(baseline) vs {_plain(y.iloc[row])!r} (new)"
                )
    if not columns:
        return ""
    rows = differs.to_numpy().nonzero()[0]
    ids = a["episode"].iloc[rows].tolist() if "episode" in a.columns else rows.tolist()
    shown = ", ".join(str(i) for i in ids[:10]) + (", ..." if len(ids) > 10 else "")
    label = "episodes" if "episode" in a.columns else "rows"
    return f"{first}; {len(rows)} of {len(a)} rows differ ({label} {shown}) in {', '.join(columns)}"


def compare(baseline: Path, new: Path, ignore: tuple[str, ...] = ()) -> list[str]:
    """Every difference between the outcomes under ``baseline`` and under ``new`` (empty: none).

    Args:
        baseline: The reference results.
        new: The results to check.
        ignore: Columns left out besides those that measure time or memory.

    Raises:
        ResultsError: if a folder does not exist or holds no job.
    """
    old_jobs, new_jobs = _jobs(baseline), _jobs(new)
    problems = [f"{name}: in {baseline} only" for name in sorted(set(old_jobs) - set(new_jobs))]
    problems += [f"{name}: in {new} only" for name in sorted(set(new_jobs) - set(old_jobs))]
    for name in sorted(set(old_jobs) & set(new_jobs)):
        a, b = old_jobs[name], new_jobs[name]
        if a.status != "complete" or b.status != "complete":  # type: ignore[attr-defined]
            problems.append(f"{name}: not complete ({a.status} / {b.status})")  # type: ignore[attr-defined]
            continue
        ta, tb = _tables(a.path, ignore), _tables(b.path, ignore)  # type: ignore[attr-defined]
        if set(ta) != set(tb):
            problems.append(f"{name}: different result files {sorted(ta)} / {sorted(tb)}")
            continue
        for table in sorted(ta):
            why = _differ(ta[table], tb[table])
            if why:
                problems.append(f"{name}/{table}: {why}")
    return problems


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m sabench.compare", description=__doc__)
    parser.add_argument("baseline", type=Path, help="the reference results (baselines/smoke)")
    parser.add_argument("new", type=Path, help="the results to check")
    parser.add_argument(
        "--ignore",
        default="",
        metavar="COLUMNS",
        help="comma-separated columns to leave out too (e.g. decision_mem_kb, when the "
        "components' state changed shape on purpose)",
    )
    args = parser.parse_args(argv)
    ignore = tuple(c.strip() for c in args.ignore.split(",") if c.strip())
    try:
        problems = compare(args.baseline, args.new, ignore)
    except ResultsError as err:
        print(f"sabench.compare: error: {err}", file=sys.stderr)
        return 2
    if problems:
        print(f"{len(problems)} difference(s) between {args.baseline} and {args.new}:")
        for line in problems:
            print(f"  {line}")
        return 1
    print(f"same outcomes: {args.new} matches {args.baseline} ({len(_jobs(args.new))} jobs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
