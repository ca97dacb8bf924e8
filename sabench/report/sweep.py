"""A report for any sweep: the headline metrics against each swept key, and paired differences.

A sweep over any key (``-m radius=0,3,7``, ``-m env.n_xagents=1,2,4``, ``-m trust_horizon=1,3,7``,
``-m controller.chi=0,10``) gets, per swept key, a figure of the headline metrics against the
key's values with 95% bootstrap CIs as error bars (one line per setting of the other swept keys),
and each value minus the key's first value on the same episodes (same seed and episode index,
within each setting of the other keys), with bootstrap CIs that resample the pairs.

Nothing is re-simulated: it reads the episodes table of one source
(:func:`sabench.report.collect.load_episodes`) and its summary
(:func:`sabench.report.aggregate.summarize`).
"""

from __future__ import annotations

import io
import itertools
import math
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from sabench.io import atomic_write_bytes, atomic_write_text
from sabench.report import boot, drawer
from sabench.report.aggregate import cell_keys
from sabench.report.legend import draw_lines, legend_below, line_style
from sabench.report.render import ci_text, markdown_table

#: The headline metrics of a sweep: (column of the summary and the episodes, label).
HEADLINE: tuple[tuple[str, str], ...] = (
    ("time_to_destination", "time to destination (steps; successes)"),
    ("collisions", "collisions per episode (all kinds)"),
    ("decision_cpu_us_per_step", "decision CPU (µs/step)"),
    ("decision_mem_kb", "decision memory (KiB)"),
)
#: The key the existing controller comparison pairs over (:func:`aggregate.paired_differences`).
CONTROLLER = "controller"


def swept_keys(episodes: pd.DataFrame) -> list[str]:
    """The cell keys (:func:`aggregate.cell_keys`) that take more than one value."""
    return [k for k in cell_keys(episodes) if k in episodes and episodes[k].nunique() > 1]


def _as_float(value: object) -> float | None:
    """The value as a number (config values come as JSON text), or None for a name."""
    if isinstance(value, bool):
        return None
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None


def ordered_values(column: pd.Series) -> list[object]:
    """The column's distinct values in the order of a sweep: by number when all are numbers
    (``0, 3, 7``; config values come as JSON text, ``"0.5"``), else by name, with the shortest
    path first among controllers and ``none`` first among estimators."""
    values = list(pd.unique(column.dropna()))
    if all(_as_float(v) is not None for v in values):
        return sorted(values, key=lambda v: _as_float(v) or 0.0)
    values = sorted(values, key=str)
    # The reference first: the shortest path among controllers, no estimate among estimators.
    first = {CONTROLLER: "dijkstra", "estimator": "none"}.get(str(column.name))
    if first in values:
        values.remove(first)
        values.insert(0, first)
    return values


def shown_key(key: str) -> str:
    """A swept key as a heading names it: a group's option by the group (``perception.name`` ->
    ``perception``, as the command line chose it: ``-m perception=independent,shared``)."""
    return key.removesuffix(".name") if "." in key else key


def file_name(key: str) -> str:
    """The figure of a swept key: ``sweep_<key>.png`` (``sweep_n_xagents.png``)."""
    return "sweep_" + re.sub(r"[^A-Za-z0-9_.-]", "_", key) + ".png"


def _cells(frame: pd.DataFrame, keys: list[str]) -> list[tuple[dict[str, object], pd.DataFrame]]:
    """``frame`` split by ``keys`` (one part without keys), each with its key values."""
    if not keys:
        return [({}, frame)]
    out = []
    for cell, group in frame.groupby(keys, sort=True):
        values = cell if isinstance(cell, tuple) else (cell,)
        out.append((dict(zip(keys, values, strict=True)), group))
    return out


def with_time(
    episodes: pd.DataFrame, columns: list[str], codes: pd.DataFrame | None = None
) -> pd.DataFrame:
    """``episodes[columns]`` with ``time_to_destination`` (the steps of an episode that reached
    the goal, NaN for one that did not) where ``columns`` asks for it, and the columns of
    ``codes`` (:func:`key_codes`) beside them."""
    frame = episodes[[c for c in columns if c != "time_to_destination"]]
    extra: dict[str, object] = {}
    if "time_to_destination" in columns:
        extra["time_to_destination"] = episodes["steps"].where(episodes["success"].astype(bool))
    if codes is not None:
        extra.update({c: codes[c] for c in codes.columns})
    return frame.assign(**extra) if extra else frame


def _code(key: str) -> str:
    return f"_code:{key}"


def key_codes(episodes: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    """Each key's values as integer codes (one per distinct value, NaN its own), for
    :func:`pair` to merge on: once per source, not once per merge."""
    return pd.DataFrame(
        {_code(k): pd.factorize(episodes[k])[0] for k in keys}, index=episodes.index
    )


def pair(side: pd.DataFrame, base: pd.DataFrame, others: list[str]) -> pd.DataFrame:
    """``side.merge(base, on=[*others, "seed", "episode"], suffixes=("", "_base"))``, matched
    on integer codes of the other keys' values (:func:`key_codes`, columns of both frames; or
    computed here): the same rows in the same order, since merging on the text of several keys
    costs more than all the rest."""
    if not others:
        return side.merge(base, on=["seed", "episode"], suffixes=("", "_base"))
    codes = [_code(k) for k in others]
    if not all(c in side and c in base for c in codes):
        both = pd.concat([side[others], base[others]])
        coded = {c: pd.factorize(both[k])[0] for c, k in zip(codes, others, strict=True)}
        side = side.assign(**{c: v[: len(side)] for c, v in coded.items()})
        base = base.assign(**{c: v[len(side) :] for c, v in coded.items()})
    right = base.drop(
        columns=[*others, *(c for c in base if c.startswith("_code:") and c not in codes)]
    )
    left = side.drop(columns=[c for c in side if c.startswith("_code:") and c not in codes])
    return left.merge(right, on=[*codes, "seed", "episode"], suffixes=("", "_base")).drop(
        columns=codes
    )


def paired_over(
    episodes: pd.DataFrame,
    key: str,
    seed: int = 0,
    n_boot: int = 2000,
    keys: list[str] | None = None,
    codes: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """Each value of ``key`` minus its first value (:func:`ordered_values`), on the same episodes.

    Episodes are matched on ``(seed, episode)`` within each setting of the other swept keys
    (``keys``: the swept keys, :func:`swept_keys` of ``episodes`` when None; ``codes``: their
    :func:`key_codes`, made here when None).
    ``same_world`` is the share of the pairs whose ``map_id`` is equal: a key that changes the
    world (``size``, ``env.n_xagents``: more x-agents start somewhere) pairs episodes that share
    the seed and episode index only; the CI, which resamples the pairs, holds either way.

    Returns:
        One row per (value, setting of the other keys): ``key``, ``value``, ``versus``, the other
        keys, ``pairs``, ``same_world`` and per headline metric ``<metric>_diff``, ``_diff_lo``,
        ``_diff_hi`` and ``_pairs`` (time to destination: the pairs where both reached the goal).
    """
    keys = swept_keys(episodes) if keys is None else keys
    others = [k for k in keys if k != key]
    metrics = [m for m, _ in HEADLINE if m in episodes or m == "time_to_destination"]
    columns = [*others, "seed", "episode", "map_id", *metrics]
    codes = key_codes(episodes, others) if codes is None else codes[[_code(k) for k in others]]
    frame = with_time(episodes, [key, *dict.fromkeys(columns)], codes)
    columns += list(codes.columns)
    values = ordered_values(frame[key])
    base = frame.loc[frame[key] == values[0], columns]
    rows = []
    diffs: list[np.ndarray] = []
    for value in values[1:]:
        side = frame.loc[frame[key] == value, columns]
        both = pair(side, base, others)
        for cell, group in _cells(both, others):
            row: dict[str, object] = {"key": key, "value": value, "versus": values[0], **cell}
            row["pairs"] = len(group)
            same = group["map_id"].to_numpy() == group["map_id_base"].to_numpy()
            row["same_world"] = float(same.mean()) if len(group) else math.nan
            for metric in metrics:
                # The pairs where both have a value (time: both reached the goal) are resampled
                # among all the pairs (sabench.report.boot): the lead's interval is this one.
                d = group[metric].to_numpy(float) - group[f"{metric}_base"].to_numpy(float)
                diffs.append(d)
                valid = d[~np.isnan(d)]
                row[f"{metric}_diff"] = float(valid.mean()) if valid.size else math.nan
                row[f"{metric}_diff_lo"] = row[f"{metric}_diff_hi"] = math.nan
                row[f"{metric}_pairs"] = int(valid.size)
            rows.append(row)
    bounds = iter(boot.intervals(diffs, seed, n_boot))
    for row in rows:
        for metric in metrics:
            row[f"{metric}_diff_lo"], row[f"{metric}_diff_hi"] = next(bounds)
    return pd.DataFrame(rows)


def draw(summary: pd.DataFrame, key: str) -> Figure:
    """The headline metrics against ``key``: mean and 95% CI (error bars) per value, one line per
    setting of the other swept keys; a cell without a complete job has no point. The legend is
    below the panels (:func:`sabench.report.legend.legend_below`), never over a point."""
    metrics = [(m, label) for m, label in HEADLINE if f"{m}_mean" in summary]
    values = ordered_values(summary[key])
    numeric = all(_as_float(v) is not None for v in values)
    position: dict[object, float] = {
        v: (_as_float(v) or 0.0) if numeric else float(i) for i, v in enumerate(values)
    }
    others = [k for k in swept_keys(summary) if k != key]
    cells = _cells(summary, others)
    xs = sorted(position.values())
    span = (xs[-1] - xs[0]) or 1.0
    gap = min((b - a for a, b in itertools.pairwise(xs)), default=1.0) or 1.0
    # Side by side, so the error bars stay readable; all of a value's points within 60% of the
    # gap to the next value, however many lines there are.
    dodge = min(span * 0.015 if numeric else 0.08, 0.6 * gap / max(len(cells) - 1, 1))
    fig, axes = plt.subplots(
        1, len(metrics), figsize=(3.9 * len(metrics), 3.8), constrained_layout=True, squeeze=False
    )
    # A panel's lines are one collection, its points one scatter per marker and its error bars
    # one collection (an artist per line costs more to make and draw than the lines do); the
    # legend reads a sample of each line.
    lines: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]]]
    lines = {m: [] for m, _ in metrics}
    samples = []
    for j, (cell, group) in enumerate(cells):
        # The legend's title names the other keys once; each line is labelled by their values.
        label = ", ".join(str(v) for v in cell.values()) or None
        group = group.assign(_x=group[key].map(position)).sort_values("_x")
        x = group["_x"].to_numpy(float) + (j - (len(cells) - 1) / 2) * dodge
        style = line_style(j)
        ls = "-" if numeric else "none"  # no line between categories
        samples.append(Line2D([], [], ms=4, ls=ls, label=label, **style))
        for metric, _ in metrics:
            mean = group[f"{metric}_mean"].to_numpy(float)
            lo = mean - np.clip(mean - group[f"{metric}_lo"].to_numpy(float), 0, None)
            hi = mean + np.clip(group[f"{metric}_hi"].to_numpy(float) - mean, 0, None)
            lines[metric].append((x, mean, lo, hi, style))
    for ax, (metric, _) in zip(axes[0], metrics, strict=True):
        draw_lines(ax, lines[metric], joined=numeric)
    for ax, (_, label) in zip(axes[0], metrics, strict=True):
        ax.set_xticks(list(position.values()), [str(v) for v in values])
        if not numeric:
            ax.set_xlim(-0.5, len(values) - 0.5)
        ax.set_xlabel(shown_key(key))
        ax.set_title(label, fontsize=10)
        ax.grid(alpha=0.3)
    if len(cells) > 1:
        legend_below(fig, title=", ".join(others), handles=samples)
    fig.suptitle(f"Against {shown_key(key)}: mean with 95% bootstrap CI (error bars)", fontsize=11)
    return fig


@drawer.background
def figure(summary: pd.DataFrame, key: str, path: Path) -> None:
    """Write :func:`draw`'s figure of ``key`` as a PNG to ``path``."""
    fig = draw(summary, key)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80, metadata={"Software": None})
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def _diff(row: pd.Series, metric: str) -> str:
    mean = row.get(f"{metric}_diff")
    if mean is None or (isinstance(mean, float) and math.isnan(mean)):
        return "–"
    return ci_text(mean, row[f"{metric}_diff_lo"], row[f"{metric}_diff_hi"])


def paired_markdown(pairs: pd.DataFrame, key: str) -> str:
    """The paired table of one swept key."""
    part = pairs[pairs["key"] == key].dropna(axis=1, how="all") if not pairs.empty else pairs
    if part.empty:
        return ""
    versus = part["versus"].iloc[0]
    fixed = {"key", "value", "versus", "pairs", "same_world"}
    others = [c for c in part.columns if c not in fixed and not re.search(r"_diff|_pairs$", c)]
    metrics = [(m, label) for m, label in HEADLINE if f"{m}_diff" in part]
    out = io.StringIO()
    out.write(f"Paired: each {key} minus {key} = {versus} on the same episodes (seed and episode")
    out.write(f" index{', within each setting of ' + ', '.join(others) if others else ''}); ")
    out.write(
        "mean [95% bootstrap CI over the pairs]; time to destination over the pairs where both "
        "reached the goal. *Same world*: the share of pairs whose map (`map_id`: obstacles, "
        "starts, goals) is equal; below 100% the key changes the world and the pairs share the "
        "seed only.\n\n"
    )
    header = [key, "versus", *others, "pairs", "same world", *[f"Δ {lab}" for _, lab in metrics]]
    rows = [
        [
            r["value"],
            r["versus"],
            *[r[k] for k in others],
            int(r["pairs"]),
            f"{r['same_world']:.0%}",
            *[_diff(r, m) for m, _ in metrics],
        ]
        for _, r in part.iterrows()
    ]
    out.write(markdown_table(header, rows))
    out.write("\n")
    return out.getvalue()


def sweep_section(
    episodes: pd.DataFrame,
    summary: pd.DataFrame,
    out_dir: Path,
    prefix: str,
    seed: int = 0,
    n_boot: int = 2000,
) -> tuple[str, pd.DataFrame]:
    """Write ``sweep_<key>.png`` per swept key and ``paired_sweep.csv``; return the README part.

    The controller key gets its figure here; its paired comparison is the controller section
    (each controller minus the shortest path, ``paired_controllers.csv``).

    Returns:
        The Markdown (links prefixed by ``prefix``) and the paired table of every key.
    """
    keys = [k for k in swept_keys(episodes) if k in summary]
    if not keys:
        return "", pd.DataFrame()
    out_dir.mkdir(parents=True, exist_ok=True)
    swept = swept_keys(episodes)
    codes = key_codes(episodes, swept)
    frames = [paired_over(episodes, k, seed, n_boot, swept, codes) for k in keys if k != CONTROLLER]
    frames = [f for f in frames if not f.empty]  # a key with no pair (an option's own setting)
    pairs = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    if not pairs.empty:
        buf = io.StringIO()
        pairs.to_csv(buf, index=False, float_format="%.6g")
        atomic_write_text(out_dir / "paired_sweep.csv", buf.getvalue())
    out = io.StringIO()
    for key in keys:
        name = file_name(key)
        values = ", ".join(str(v) for v in ordered_values(summary[key]))
        out.write(f"## Against {shown_key(key)} ({values})\n\n")
        if any(f"{m}_mean" in summary for m, _ in HEADLINE):
            figure(summary, key, out_dir / name)
            out.write(f"![headline metrics against {key}]({prefix}{name})\n\n")
        if key == CONTROLLER:
            out.write("The paired comparison of the controllers is in its own section below.\n\n")
        else:
            out.write(paired_markdown(pairs, key))
    if not pairs.empty:
        out.write(f"Every paired difference in long form: `{prefix}paired_sweep.csv`.\n\n")
    return out.getvalue(), pairs
