"""Aggregate episodes per cell: count, mean, standard deviation and a bootstrap 95% CI."""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pandas as pd

from sabench.report import boot

#: Columns that define a cell of the summary, always present.
CELL_KEYS: tuple[str, ...] = ("controller", "estimator", "size", "radius")
#: Further config columns that split cells when they vary within a report.
OPTIONAL_KEYS: tuple[str, ...] = (
    "n_xagents",
    "obstacle_density",
    "epsilon",
    "xagent_policy",
    "trust_horizon",
)


@dataclass(frozen=True)
class Metric:
    """A column of the summary and how to read it.

    Attributes:
        column: The column of the episodes (and of the summary, with ``_mean``, ``_lo``...).
        label: The column's name in tables, with its unit as the column holds it.
        note: What it counts, for the notes below a table.
        seconds: For a time, the column's unit in seconds (1.0: s, 1e-6: µs), which the tables
            may change to one that reads better (:meth:`relabel`); 0.0: not a time.
    """

    column: str
    label: str
    note: str = ""
    seconds: float = 0.0

    @property
    def unit(self) -> str:
        """The time unit the column holds (``s``, ``µs``), '' for a metric that is no time."""
        return {1.0: "s", 1e-3: "ms", 1e-6: "µs"}.get(self.seconds, "")

    def relabel(self, unit: str) -> str:
        """The label with the time unit ``unit`` in place of the column's own:
        ``controller CPU (s/episode)`` -> ``controller CPU (µs/episode)``."""
        if not self.unit or unit == self.unit:
            return self.label
        own = f"({self.unit}/"
        if own not in self.label:
            raise ValueError(f"label {self.label!r} of a time names no unit {own!r}")
        return self.label.replace(own, f"({unit}/")


#: The metrics of the summary, in the order of its columns.
METRICS: tuple[Metric, ...] = (
    Metric("time_to_destination", "time to destination (steps)", "successful episodes only"),
    Metric("success", "success rate", "reached the goal within max_steps"),
    Metric("steps", "steps", "all episodes; a truncated one counts max_steps"),
    Metric("collisions", "collisions (all kinds)"),
    Metric("collisions_agent", "agent collisions"),
    Metric("collisions_obstacle", "obstacle collisions"),
    Metric("collisions_wall", "wall collisions"),
    Metric("detour", "detour (steps)", "steps minus the static shortest path; successes only"),
    Metric("route_changes", "route changes"),
    Metric("decision_cpu_us_per_step", "decision CPU (µs/step)", "thread CPU of the o-agent", 1e-6),
    Metric("decision_controller_cpu_s", "controller CPU (s/episode)", "inside the flow", 1.0),
    Metric("decision_estimator_cpu_s", "estimator CPU (s/episode)", "observe and predictions", 1.0),
    Metric("decision_mem_kb", "decision memory (KiB)", "held by the o-agent's components"),
    Metric("rss_peak_mb", "peak RSS (MiB)", "psutil/getrusage, whole process"),
)


def bootstrap_ci(
    values: npt.ArrayLike, rng: np.random.Generator, n_boot: int = 2000, level: float = 0.95
) -> tuple[float, float]:
    """Percentile bootstrap confidence interval of the mean.

    Args:
        values: Observations; NaNs are dropped.
        rng: Generator of the resamples (seeded by the caller for reproducible reports).
        n_boot: Number of resamples.
        level: Coverage of the interval.

    Returns:
        ``(lo, hi)``; NaNs for no observations, the value itself for one.
    """
    x = np.asarray(values, dtype=float)
    x = x[~np.isnan(x)]
    if x.size == 0:
        return float("nan"), float("nan")
    if x.size == 1 or np.all(x == x[0]):
        return float(x[0]), float(x[0])
    means = x[rng.integers(0, x.size, size=(n_boot, x.size))].mean(axis=1)
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(means, [alpha, 1.0 - alpha])
    return float(lo), float(hi)


def _rng(seed: int, *parts: object) -> np.random.Generator:
    """A generator of its own per (cell, metric): one CI never depends on another's data."""
    salt = zlib.crc32(repr(parts).encode())
    return np.random.default_rng([seed, salt])


def cell_keys(episodes: pd.DataFrame) -> list[str]:
    """The columns that define a cell: :data:`CELL_KEYS` plus the optional ones that vary."""
    keys = [k for k in CELL_KEYS if k in episodes.columns]
    keys += [k for k in OPTIONAL_KEYS if k in episodes.columns and episodes[k].nunique() > 1]
    # Config keys swept beside them (dotted names, added by the collector).
    keys += [k for k in episodes.columns if "." in k and episodes[k].nunique() > 1]
    return keys


def summarize(episodes: pd.DataFrame, seed: int = 0, n_boot: int = 2000) -> pd.DataFrame:
    """One row per cell with ``episodes``, ``jobs`` and ``<metric>_{mean,std,lo,hi}``.

    Args:
        episodes: Rows of episodes.csv from one or more jobs (with a ``job`` column).
        seed: Seed of the bootstrap, so the same results give the same report.
        n_boot: Bootstrap resamples per interval.
    """
    keys = cell_keys(episodes)
    # The keys, the job and the metrics: a copy of those columns, not of the whole table.
    needed = [*keys, "job", *(m.column for m in METRICS)]
    episodes = episodes[[c for c in dict.fromkeys(needed) if c in episodes]].copy()
    episodes["success"] = episodes["success"].astype(float)
    episodes["time_to_destination"] = episodes["steps"].where(episodes["success"] > 0)
    rows = []
    columns: list[np.ndarray] = []
    for cell, group in episodes.groupby(keys, sort=True):
        row: dict[str, object] = dict(zip(keys, cell, strict=True))
        row["episodes"] = len(group)
        row["jobs"] = group["job"].nunique() if "job" in group else 1
        for metric in METRICS:
            if metric.column not in group:
                continue
            x = group[metric.column].to_numpy(dtype=float)
            columns.append(x)
            valid = x[~np.isnan(x)]
            row[f"{metric.column}_n"] = valid.size
            row[f"{metric.column}_mean"] = valid.mean() if valid.size else float("nan")
            row[f"{metric.column}_std"] = valid.std(ddof=1) if valid.size > 1 else float("nan")
            row[f"{metric.column}_lo"] = row[f"{metric.column}_hi"] = float("nan")
        rows.append(row)
    # Every interval at once: the cells' episodes are resampled together (sabench.report.boot).
    bounds = iter(boot.intervals(columns, seed, n_boot))
    for row in rows:
        for metric in METRICS:
            if f"{metric.column}_lo" in row:
                row[f"{metric.column}_lo"], row[f"{metric.column}_hi"] = next(bounds)
    return pd.DataFrame(rows)


#: Metrics of the paired controller comparison.
PAIRED_METRICS: tuple[str, ...] = (
    "steps",
    "collisions_agent",
    "collisions",
    "decision_cpu_us_per_step",
)


def paired_baseline(episodes: pd.DataFrame) -> str | None:
    """The controller the others are paired against: the shortest path if present, else the
    first by name (None: fewer than two controllers)."""
    if "controller" not in episodes:
        return None
    names = sorted(set(episodes["controller"]))
    if len(names) < 2:
        return None
    return "dijkstra" if "dijkstra" in names else names[0]


def paired_differences(
    episodes: pd.DataFrame,
    baseline: str = "dijkstra",
    seed: int = 0,
    n_boot: int = 2000,
    pool: tuple[str, ...] = (),
) -> pd.DataFrame:
    """Each controller minus ``baseline`` on the very same episodes (same seed, episode, cell).

    Episodes are matched on ``(seed, episode)`` within a cell of the other keys, so each
    difference is between two runs of one world; the CI resamples those pairs. Keys in ``pool``
    (``("size",)``) still match the pairs but do not split the rows: their pairs are pooled.
    """
    if "controller" not in episodes or baseline not in set(episodes["controller"]):
        return pd.DataFrame()
    # Pairs share the world and the estimator; the controller's own settings label the variant.
    own = [k for k in cell_keys(episodes) if k.startswith("controller.")]
    keys = [k for k in cell_keys(episodes) if k != "controller" and k not in own]
    base = episodes[episodes["controller"] == baseline]
    rows = []
    columns: list[np.ndarray] = []
    others = episodes[episodes["controller"] != baseline]
    shown = [k for k in keys if k not in pool]
    for (name, *variant), side in others.groupby(["controller", *own], sort=True):
        other = name + "".join(f", {k}={v}" for k, v in zip(own, variant, strict=True) if v != "-")
        both = side.merge(
            base.drop(columns=own), on=[*keys, "seed", "episode"], suffixes=("", "_base")
        )
        if both.empty:
            continue
        if not (both["map_id"] == both["map_id_base"]).all():
            raise ValueError("paired episodes with different worlds: the pairing is broken")
        if not shown:
            both = both.assign(_all="all")
        for cell, group in both.groupby(shown or ["_all"], sort=True):
            row: dict[str, object] = {"controller": other, "versus": baseline}
            if shown:
                cell_values = cell if isinstance(cell, tuple) else (cell,)
                row.update(dict(zip(shown, cell_values, strict=True)))
            row["pairs"] = len(group)
            for metric in PAIRED_METRICS:
                if metric not in group:
                    continue
                d = group[metric].to_numpy(float) - group[f"{metric}_base"].to_numpy(float)
                columns.append(d)
                row[f"{metric}_diff"] = float(d.mean())
                row[f"{metric}_diff_lo"] = row[f"{metric}_diff_hi"] = float("nan")
            rows.append(row)
    bounds = iter(boot.intervals(columns, seed, n_boot))
    for row in rows:
        for metric in PAIRED_METRICS:
            if f"{metric}_diff_lo" in row:
                row[f"{metric}_diff_lo"], row[f"{metric}_diff_hi"] = next(bounds)
    return pd.DataFrame(rows)
