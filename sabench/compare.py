"""``python -m sabench.compare A B``: how do the results of B differ from A's, on the same worlds?

**Paired differences (the default).** Cells are matched by the config keys that vary within
the sweeps (``radius``, ``size``, ``controller.chi``...); keys that are constant on each side
but differ between them (the controller or estimator being compared) are what differs, and are
named, not matched. Episodes are matched by ``(seed, episode)`` and must be the same world on
both sides (``map_id``): a pair whose worlds differ is refused. For each matched cell the
headline metrics' paired differences (B minus A) are printed and written to ``--out`` as
``mean [lo, hi]`` (95% percentile bootstrap over the pairs). A cell of one side with no cell
to pair with on the other is named, never dropped in silence: ``Left out ...: radius=7 (only in
B)``, in the printed output and in ``paired.md``. Exit status 0: compared; 2: the folders cannot
be read or paired.

**Regression check (``--check``).** Do two result folders hold the same outcomes? ``make
baseline-check`` re-runs the smoke presets and checks them against ``baselines/smoke``. Jobs are
matched by their folder path below each root (``smoke/controller=dqn,...``). For every job both
sides must be complete and hold the same outcomes: every column of ``episodes.csv`` (or ``.xz``)
and of ``horizons.csv`` / ``horizon_episodes.csv`` except the ones that measure time or memory,
which differ from run to run by nature (and those named by ``--ignore``). A table that differs
is listed with its first difference, how many rows differ, and which. Exit status 0: the same;
1: differences (listed); 2: a folder cannot be read.
"""

from __future__ import annotations

import argparse
import io
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from sabench.errors import ResultsError
from sabench.io import atomic_write_text
from sabench.report.aggregate import _rng, bootstrap_ci
from sabench.report.collect import (
    NEUTRAL_KEYS,
    episodes_file,
    find_jobs,
    job_config,
    varying_keys,
    with_added_columns,
)
from sabench.report.render import ci_text, markdown_table
from sabench.runner import TIMING_COLUMNS
from sabench.text import plain

#: Headline metrics of the paired comparison, in the order shown (those the episodes have).
HEADLINE: tuple[str, ...] = (
    "success",
    "steps",
    "collisions_agent",
    "collisions",
    "detour",
    "decision_cpu_us_per_step",
    "sensing_cells",
)
#: How the paired table names each headline metric (with its unit).
HEADLINE_LABELS: dict[str, str] = {
    "success": "Δ success rate",
    "steps": "Δ steps",
    "collisions_agent": "Δ agent collisions",
    "collisions": "Δ collisions (all kinds)",
    "detour": "Δ detour (steps)",
    "decision_cpu_us_per_step": "Δ decision CPU (µs/step)",
    "sensing_cells": "Δ cells sensed per episode",
}
#: Config keys that set the world an episode is played in: sides that differ in one of them
#: cannot be paired.
WORLD_PREFIXES: tuple[str, ...] = ("env.", "size", "seed")

#: Columns of the horizon tables that measure cost rather than outcome.
HORIZON_COST_COLUMNS: tuple[str, ...] = ("observe_cpu_us", "rollout_cpu_us", "memory_kb")


def _tables(job_dir: Path, ignore: tuple[str, ...] = ()) -> dict[str, pd.DataFrame]:
    out = {}
    file = episodes_file(job_dir)
    if file is not None:
        drop = [*TIMING_COLUMNS, *ignore]
        table = with_added_columns(pd.read_csv(file))
        out["episodes"] = table.drop(columns=drop, errors="ignore")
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


def _navigation_jobs(root: Path) -> dict[str, dict[str, str]]:
    """Complete navigation jobs under ``root`` -> their flat config."""
    jobs = find_jobs(root)  # raises ResultsError for a folder that does not exist
    out: dict[str, dict[str, str]] = {}
    for job in jobs:
        if job.status == "complete" and job.path and episodes_file(job.path) is not None:
            out[str(job.path)] = job_config(job)
    if not out:
        raise ResultsError(f"{root}: no complete navigation job (episodes.csv) to compare")
    return out


def _varying(configs: dict[str, dict[str, str]]) -> set[str]:
    """The keys that vary within one side: an option's own keys only within that option
    (``-m estimator=gru,kalman`` varies ``estimator.name``, not the GRU's ``hidden``)."""
    return {
        k
        for k in varying_keys(configs.values())
        if k not in NEUTRAL_KEYS and not k.startswith("hydra")
    }


def _constant(configs: dict[str, dict[str, str]], key: str) -> str:
    return next(iter(configs.values())).get(key, "-")


def _show(value: str) -> object:
    try:
        return json.loads(value)
    except (TypeError, ValueError):
        return value


def differences(a: dict[str, dict[str, str]], b: dict[str, dict[str, str]]) -> dict[str, tuple]:
    """Keys constant on each side whose values differ between the sides: what is compared."""
    varying = _varying(a) | _varying(b)
    keys = sorted({k for c in [*a.values(), *b.values()] for k in c} - varying)
    out = {}
    for key in keys:
        if key in NEUTRAL_KEYS or key.startswith("hydra"):
            continue
        va, vb = _constant(a, key), _constant(b, key)
        if va != vb:
            out[key] = (_show(va), _show(vb))
    return out


def _cells(configs: dict[str, dict[str, str]], keys: list[str]) -> dict[tuple, str]:
    cells: dict[tuple, str] = {}
    for path, config in configs.items():
        cell = tuple(config.get(k, "-") for k in keys)
        if cell in cells:
            raise ResultsError(
                f"{cells[cell]} and {path} are the same cell: nothing tells them apart"
            )
        cells[cell] = path
    return cells


def _order(value: str) -> tuple[int, float, str]:
    """Sort key of a config value: numbers by value, before names."""
    shown = _show(value)
    if isinstance(shown, int | float) and not isinstance(shown, bool):
        return (0, float(shown), "")
    return (1, 0.0, str(shown))


def _label(keys: list[str], cell: tuple) -> str:
    return ", ".join(f"{k}={_show(v)}" for k, v in zip(keys, cell, strict=True)) or "all"


def left_out(a_root: Path, b_root: Path) -> list[str]:
    """The cells of one side that have no cell to pair with on the other, in sweep order:
    ``radius=7 (only in B)``; those only in A first.

    Raises:
        ResultsError: a folder holds no complete navigation job, or a cell is ambiguous.
    """
    a, b = _navigation_jobs(a_root), _navigation_jobs(b_root)
    keys = sorted(_varying(a) | _varying(b))
    ca, cb = _cells(a, keys), _cells(b, keys)

    def order(cell: tuple) -> list[tuple[int, float, str]]:
        return [_order(v) for v in cell]

    only_a = sorted((c for c in ca if c not in cb), key=order)
    only_b = sorted((c for c in cb if c not in ca), key=order)
    return [f"{_label(keys, c)} (only in A)" for c in only_a] + [
        f"{_label(keys, c)} (only in B)" for c in only_b
    ]


def paired(a_root: Path, b_root: Path, seed: int = 0, n_boot: int = 2000) -> pd.DataFrame:
    """B minus A per matched cell: pairs and, per headline metric, both means and the paired
    difference with its 95% bootstrap CI (``<metric>_a``, ``_b``, ``_diff``, ``_lo``, ``_hi``).
    The cells of one side only are not in it: :func:`left_out` names them.

    Raises:
        ResultsError: a folder holds no complete navigation job, no cell is in both, a cell is
            ambiguous, or a pair's worlds differ.
    """
    a, b = _navigation_jobs(a_root), _navigation_jobs(b_root)
    keys = sorted(_varying(a) | _varying(b))
    ca, cb = _cells(a, keys), _cells(b, keys)
    common = [c for c in ca if c in cb]
    if not common:
        raise ResultsError(
            f"no cell of {a_root} is in {b_root}: they vary in {', '.join(keys) or 'nothing'} "
            "with no value in common"
        )
    world = [k for k in differences(a, b) if k.startswith(WORLD_PREFIXES)]
    rows = []
    for cell in common:
        ea = pd.read_csv(episodes_file(Path(ca[cell])))  # type: ignore[arg-type]
        eb = pd.read_csv(episodes_file(Path(cb[cell])))  # type: ignore[arg-type]
        both = ea.merge(eb, on=["seed", "episode"], suffixes=("_a", "_b"))
        label = _label(keys, cell)
        if both.empty:
            raise ResultsError(f"cell {label}: no episode (seed, episode) is on both sides")
        other = both[both["map_id_a"].astype(str) != both["map_id_b"].astype(str)]
        if not other.empty:
            r = other.iloc[0]
            why = f"; the sides differ in {', '.join(world)}" if world else ""
            raise ResultsError(
                f"cell {label}: episode {int(r['episode'])} of seed {int(r['seed'])} is map "
                f"{r['map_id_a']} in {a_root} and {r['map_id_b']} in {b_root}: not the same "
                f"world, so not a pair{why}"
            )
        row: dict[str, object] = {k: _show(v) for k, v in zip(keys, cell, strict=True)}
        row["pairs"] = len(both)
        for metric in HEADLINE:
            if f"{metric}_a" not in both or f"{metric}_b" not in both:
                continue
            xa = both[f"{metric}_a"].to_numpy(float)
            xb = both[f"{metric}_b"].to_numpy(float)
            d = xb - xa
            lo, hi = bootstrap_ci(d, _rng(seed, cell, metric), n_boot)
            row[f"{metric}_a"], row[f"{metric}_b"] = np.nanmean(xa), np.nanmean(xb)
            row[f"{metric}_diff"] = float(np.nanmean(d)) if np.isfinite(d).any() else np.nan
            row[f"{metric}_lo"], row[f"{metric}_hi"] = lo, hi
        rows.append(row)
    return pd.DataFrame(rows)


def _cell_text(value: object) -> str:
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return str(value)


def paired_markdown(
    table: pd.DataFrame, diff: dict[str, tuple], a: Path, b: Path, left: Sequence[str] = ()
) -> str:
    """The comparison as Markdown: what differs, the cells left out (``left``: :func:`left_out`),
    then one row per cell."""
    out = io.StringIO()
    out.write(f"# {b} minus {a}, on the same episodes\n\n")
    if diff:
        shown = [f"`{k}`: {va!r} -> {vb!r}" for k, (va, vb) in diff.items()]
        out.write("What differs (constant on each side): " + "; ".join(shown) + ".\n\n")
    else:
        out.write("The sides share every constant setting.\n\n")
    if left:
        out.write(
            f"**Left out**, no cell to pair with on the other side (A: `{a}`, B: `{b}`): "
            + "; ".join(left)
            + ".\n\n"
        )
    metrics = [m for m in HEADLINE if f"{m}_diff" in table]
    keys = [c for c in table.columns if c != "pairs" and not c.startswith(tuple(HEADLINE))]
    rows = []
    for _, r in table.iterrows():
        cells = [_cell_text(r[k]) for k in keys] + [str(int(r["pairs"]))]
        for m in metrics:
            d, lo, hi = r[f"{m}_diff"], r[f"{m}_lo"], r[f"{m}_hi"]
            cells.append("–" if pd.isna(d) else ci_text(d, lo, hi, sign=True))
        rows.append(cells)
    header = [*keys, "pairs", *(HEADLINE_LABELS.get(m, m) for m in metrics)]
    out.write(markdown_table(header, rows))
    out.write(
        "\nEach entry: mean of B minus A over the paired episodes [95% bootstrap CI], per "
        "episode; decision CPU is thread time of the o-agent; cells sensed: the window cells and "
        "line-of-sight cells its sensing policy paid for (`sensing_cells`).\n"
    )
    return out.getvalue()


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    parser = argparse.ArgumentParser(
        prog="python -m sabench.compare",
        description=plain(__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("baseline", type=Path, help="A: the reference results")
    parser.add_argument("new", type=Path, help="B: the results compared with A")
    parser.add_argument(
        "--check",
        action="store_true",
        help="regression check instead: exit 1 unless every job holds the same outcomes",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="folder of paired.csv and paired.md (default outputs/compare/<A>-vs-<B>)",
    )
    parser.add_argument("--boot", type=int, default=2000, help="bootstrap resamples (2000)")
    parser.add_argument(
        "--ignore",
        default="",
        metavar="COLUMNS",
        help="comma-separated columns to leave out too (e.g. decision_mem_kb, when the "
        "components' state changed shape on purpose)",
    )
    args = parser.parse_args(argv)
    if not args.check:
        return _main_paired(args)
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


def _main_paired(args: argparse.Namespace) -> int:
    a, b = args.baseline, args.new
    if args.boot < 1:
        print(f"sabench.compare: error: '--boot' must be >= 1 (got {args.boot})", file=sys.stderr)
        return 2
    try:
        table = paired(a, b, n_boot=args.boot)
        diff = differences(_navigation_jobs(a), _navigation_jobs(b))
        left = left_out(a, b)
    except ResultsError as err:
        print(f"sabench.compare: error: {err}", file=sys.stderr)
        return 2
    text = paired_markdown(table, diff, a, b, left)
    out = args.out or Path("outputs") / "compare" / f"{a.name or 'A'}-vs-{b.name or 'B'}"
    buf = io.StringIO()
    table.to_csv(buf, index=False, float_format="%.6g")
    atomic_write_text(out / "paired.csv", buf.getvalue())
    atomic_write_text(out / "paired.md", text)
    print(text)
    print(f"wrote {out / 'paired.csv'} and {out / 'paired.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
