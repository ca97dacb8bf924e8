"""The lead of a report: what each source varied, over how many episodes, and what came of it.

A report opens with this, before any table: per source, the keys that vary between its cells
and their values, the settings they share, how many episodes each cell holds, and the headline
result. The headline of a swept key is its last value minus its first (for a key of names, each
name minus the first: the shortest path among controllers, ``none`` among estimators) on the same
episodes: pairs share ``(seed, episode)`` and the setting of every other swept key, and are
pooled over those settings, with a 95% bootstrap CI that resamples the pairs. Switching a group's
option (``controller``, ``sensing.name``) pairs over that group's own keys too, which the other
option lacks (``-``); an option's own key (``sensing.k``) is compared among the jobs that set it.
A horizon study's headline is each estimator's trust horizon at ``R_max``.

Nothing is re-simulated: it reads the tables :mod:`sabench.report` has already built.
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from sabench.report import boot
from sabench.report.aggregate import CELL_KEYS, _rng
from sabench.report.render import ci_text, time_unit
from sabench.report.scorecard import values_label
from sabench.report.sweep import (
    _as_float,
    key_codes,
    ordered_values,
    pair,
    swept_keys,
    with_time,
)
from sabench.report.team import is_team

#: The headline metrics: (column of the episodes, name, unit; a time's unit in seconds or 0).
METRICS: tuple[tuple[str, str, str, float], ...] = (
    ("time_to_destination", "time to destination", "steps", 0.0),
    ("collisions", "collisions", "per episode", 0.0),
    ("decision_cpu_us_per_step", "decision CPU", "{unit}/step", 1e-6),
    ("decision_mem_kb", "decision memory", "KiB", 0.0),
)
#: Draws of one block of bootstrap resamples: a large pool of pairs is resampled block by block
#: (:data:`sabench.report.boot.BLOCK_DRAWS`, which :func:`pooled_ci` draws by).
BLOCK_DRAWS = boot.BLOCK_DRAWS
#: The value of a config key in a job whose option lacks it (:func:`collect.varying_settings`).
UNSET = "-"


def shown(value: object) -> str:
    """A key's value as the lead writes it: JSON text as its value (``"shared"`` -> shared),
    whole numbers without a decimal point."""
    if isinstance(value, str):
        try:
            value = json.loads(value)
        except ValueError:
            return value
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return "null" if value is None else str(value)


def values_text(column: pd.Series) -> str:
    """A key's values as the lead lists them: ``0..7``, ``15, 20, ..., 100``, ``dijkstra, game``;
    ``(where set)`` when some jobs' option lacks the key."""
    values = [v for v in ordered_values(column) if v != UNSET]
    numbers = [_as_float(v) for v in values]
    if len(values) >= 3 and all(n is not None for n in numbers):
        text = values_label(n for n in numbers if n is not None)
    else:
        text = ", ".join(shown(v) for v in values)
    return text + (" (where set)" if (column == UNSET).any() else "")


def _group(key: str) -> str | None:
    """The config group whose option ``key`` names (``controller``, ``sensing.name`` ->
    ``sensing``), None for any other key."""
    if key in ("controller", "estimator"):
        return key
    return key.removesuffix(".name") if key.count(".") == 1 and key.endswith(".name") else None


def pooled_ci(d: np.ndarray, rng: np.random.Generator, n_boot: int = 2000) -> tuple[float, float]:
    """Percentile bootstrap 95% CI of the mean of ``d`` (NaNs dropped), drawn by
    :func:`sabench.report.boot.column_means`: a pool of many pairs never holds an index per
    draw (multinomial over its distinct values, index blocks of at most :data:`BLOCK_DRAWS`, or
    the binned draw of a large pool of many distinct values)."""
    return boot.column_ci(np.asarray(d, dtype=float), rng, n_boot)


def headline(episodes: pd.DataFrame, seed: int = 0, n_boot: int = 2000) -> pd.DataFrame:
    """Per swept key, its last value minus its first (a key of names: each minus the first).

    Returns:
        One row per change: ``key``, ``value``, ``versus``, ``pooled`` (the other swept keys,
        comma-separated), ``pairs``, ``same_world`` (share of pairs on one map) and per metric of
        :data:`METRICS` ``<metric>_diff``, ``_lo`` and ``_hi``; empty without a swept key.
    """
    if episodes.empty:
        return pd.DataFrame()
    keys = swept_keys(episodes)
    metrics = [m for m, *_ in METRICS if m in episodes or m == "time_to_destination"]
    codes = key_codes(episodes, keys)
    frame = with_time(
        episodes, list(dict.fromkeys([*keys, "seed", "episode", "map_id", *metrics])), codes
    )
    rows = []
    for key in keys:
        values = [v for v in ordered_values(frame[key]) if v != UNSET]
        if len(values) < 2:
            continue
        numeric = all(_as_float(v) is not None for v in values)
        group = _group(key)
        others = [k for k in keys if k != key and not (group and k.startswith(f"{group}."))]
        columns = [*others, "seed", "episode", "map_id", *metrics, *(f"_code:{k}" for k in others)]
        base = frame.loc[frame[key] == values[0], columns]
        for value in values[-1:] if numeric else values[1:]:
            side = frame.loc[frame[key] == value, columns]
            both = pair(side, base, others)
            if both.empty:
                continue  # an option's own setting: no cell of the first value to pair with
            row: dict[str, object] = {"key": key, "value": value, "versus": values[0]}
            row["pooled"] = ", ".join(others)
            row["pairs"] = len(both)
            row["same_world"] = float(
                (both["map_id"].to_numpy() == both["map_id_base"].to_numpy()).mean()
            )
            for metric in metrics:
                d = both[metric].to_numpy(float) - both[f"{metric}_base"].to_numpy(float)
                if others:
                    lo, hi = pooled_ci(d, _rng(seed, "lead", key, value, metric), n_boot)
                else:
                    # The very pairs of the key's paired table (sweep.paired_over, no other
                    # key): the same draw, so one comparison has one interval in the report.
                    lo, hi = boot.interval(d, seed, n_boot)
                row[f"{metric}_diff"] = float(np.nanmean(d)) if np.isfinite(d).any() else math.nan
                row[f"{metric}_lo"], row[f"{metric}_hi"] = lo, hi
            rows.append(row)
    return pd.DataFrame(rows)


def _units(table: pd.DataFrame, columns: str) -> dict[str, tuple[str, float]]:
    """Per metric, its unit and factor: a time in the unit that reads best over ``table``."""
    out = {}
    for metric, _, unit, seconds in METRICS:
        if seconds and f"{metric}{columns}" in table:
            name, factor = time_unit(table[f"{metric}{columns}"], seconds)
            out[metric] = (unit.format(unit=name), factor)
        else:
            out[metric] = (unit, 1.0)
    return out


def _change(row: pd.Series, units: dict[str, tuple[str, float]]) -> str:
    """One headline line: ``**radius 0 → 7** (100 pairs, same worlds): time to ...``."""
    world = row["same_world"]
    if world == 1:
        where = "same worlds"
    elif world == 0:
        where = "other worlds: the key changes the world"
    else:
        where = f"{world:.0%} on the same world"
    pooled = f", pooled over {row['pooled']}" if row["pooled"] else ""
    parts = _figures(row, units, "_diff", sign=True)
    change = f"**{row['key']} {shown(row['versus'])} → {shown(row['value'])}**"
    return f"- {change} ({int(row['pairs'])} pairs, {where}{pooled}): " + "; ".join(parts)


def _figures(
    row: pd.Series, units: dict[str, tuple[str, float]], column: str, sign: bool = False
) -> list[str]:
    """Each metric of ``row`` as ``name value unit [lo, hi]``, from ``<metric><column>`` and
    its ``_lo``/``_hi`` bounds; a metric without a value is left out."""
    parts = []
    for metric, name, *_ in METRICS:
        value = row.get(f"{metric}{column}")
        if value is None or (isinstance(value, float) and math.isnan(value)):
            continue
        unit, f = units[metric]
        ci = ci_text(value, row[f"{metric}_lo"], row[f"{metric}_hi"], sign=sign, factor=f)
        shown_value, bounds = ci.split(" ", 1)
        parts.append(f"{name} {shown_value} {unit} {bounds}")
    return parts


def _single(summary: pd.DataFrame) -> str:
    """The figures of a source of one cell: each metric's mean [95% CI]."""
    row = summary.iloc[0]
    parts = _figures(row, _units(summary, "_mean"), "_mean")
    return "- " + "; ".join(parts) + " (mean [95% bootstrap CI] over its episodes)"


def navigation_lead(episodes: pd.DataFrame, summary: pd.DataFrame, changes: pd.DataFrame) -> str:
    """What a source of navigation episodes varied, its cells' episodes and its headline."""
    keys = swept_keys(episodes)
    counts = sorted({int(n) for n in summary["episodes"]}) if "episodes" in summary else []
    cells = len(summary)
    each = (
        f"{counts[0]} episodes each"
        if len(counts) == 1
        else f"{counts[0]} to {counts[-1]} episodes"
        if counts
        else "no episode"
    )
    varied = "; ".join(f"{k} = {values_text(episodes[k])}" for k in keys)
    # A team's number of o-agents too (every episodes table has the column; 1 says nothing).
    shared = [*CELL_KEYS, *(["n_oagents"] if is_team(episodes) else [])]
    fixed = ", ".join(
        f"{k} = {shown(episodes[k].iloc[0])}"
        for k in shared
        if k in episodes and k not in keys and episodes[k].nunique() == 1
    )
    out = io.StringIO()
    what = f"varies {varied}" if keys else "one setting"
    out.write(f"{cells} cell{'s' if cells != 1 else ''} of {each}; {what}")
    out.write(f"; fixed: {fixed}.\n\n" if fixed else ".\n\n")
    if not keys and not summary.empty:
        out.write(_single(summary) + "\n\n")
    elif not changes.empty:
        out.write(
            "Headline: what each change did, on the same episodes (a pair shares the seed, the "
            "episode index and the setting of every other varied key); mean difference [95% "
            "bootstrap CI over the pairs]; time to destination over the pairs where both "
            "reached the goal:\n\n"
        )
        units = _units(changes, "_diff")
        for _, row in changes.iterrows():
            out.write(_change(row, units) + "\n")
        out.write("\n")
    return out.getvalue()


def horizon_lead(table: pd.DataFrame, trust: pd.DataFrame, r_max: float) -> str:
    """What a horizon study compared and each estimator's trust horizon at ``r_max``."""
    estimators = ", ".join(shown(e) for e in ordered_values(table["estimator"]))
    counts = sorted({int(n) for n in table["episodes"]}) if "episodes" in table else []
    each = f"{counts[0]} trajectories each" if len(counts) == 1 else "trajectories"
    if len(counts) > 1:
        each = f"{counts[0]} to {counts[-1]} trajectories"
    out = io.StringIO()
    out.write(
        f"A horizon study (`task=horizon`) of the estimators {estimators}: {each}, horizons 1 to "
        f"{int(table['horizon'].max())}.\n\n"
    )
    at = trust[np.isclose(trust["threshold"], r_max)] if not trust.empty else trust
    if not at.empty:
        labels = [c for c in at.columns if c not in TRUST_COLUMNS]
        parts = [
            " ".join(shown(r[k]) for k in labels) + f" {int(r['trust_horizon'])}"
            for _, r in at.iterrows()
        ]
        out.write(
            f"Headline: the trust horizon h* at R_max = {r_max:g} (the longest horizon whose "
            f"risk stays within R_max), in steps: {', '.join(parts)}.\n\n"
        )
    return out.getvalue()


#: Columns of a trust table that are no label of its row.
TRUST_COLUMNS: frozenset[str] = frozenset(
    {"threshold", "trust_horizon", "trust_horizon_upper_ci", "horizons"}
)


def source_lead(source: Path, navigation: str, horizon: str) -> str:
    """One source's part of the lead: its name, then what it ran."""
    body = navigation + horizon or "No complete job with results.\n\n"
    return f"**`{source}`**: {body}"
