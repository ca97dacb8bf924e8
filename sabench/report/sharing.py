"""The paired effect of sharing: each shared-perception setting minus independent perception.

A source whose team episodes hold both ``perception=independent`` and ``perception=shared`` in
one cell (same controller, estimator, size, radius, ``m`` and every other varying key) gets,
per shared setting (range, budget, what is sent), the mean difference shared minus independent
over the very same episodes (matched on ``seed`` and ``episode``, the world checked by
``map_id``), its 95% bootstrap CI over the pairs, and what the test could see: the smallest
true difference it would detect with 80% power at the 5% level, ``(z_0.975 + z_0.8) * sd / sqrt(n)``
from the pairs' own standard deviation (a normal approximation; with 2,000 pairs of counts it
holds). A CI that excludes 0 is a detected effect; one that does not, next to a detectable
difference smaller than the effect that would matter, is a measured absence.

Written as ``sharing.csv`` and a Markdown section.
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
import pandas as pd

from sabench.io import atomic_write_text
from sabench.report import boot
from sabench.report.render import _num, markdown_table
from sabench.report.team import PERCEPTION, _shown, group_keys, with_team_columns

#: The paired metrics: (column, label with its unit).
SHARING_METRICS: tuple[tuple[str, str], ...] = (
    ("collisions_agent", "o–x collisions"),
    ("collisions_oagent", "o–o collisions"),
    ("cost_per_oagent", "steps per o-agent"),
    ("makespan", "makespan (steps)"),
    ("csr", "all arrived (csr)"),
)
#: The communication of the shared setting, per episode (its mean, not a difference).
COMM: tuple[tuple[str, str], ...] = (
    ("comm_cells_sent", "cells sent"),
    ("comm_cells_new", "cells new to receivers"),
)
#: z-values of a two-sided 5% test and 80% power.
Z_TEST, Z_POWER = 1.959964, 0.841621


def applies(episodes: pd.DataFrame) -> bool:
    """Whether ``episodes`` hold independent and shared perception of several o-agents."""
    if episodes.empty or "perception" not in episodes or "n_oagents" not in episodes:
        return False
    kinds = set(episodes["perception"].dropna())
    many = pd.to_numeric(episodes["n_oagents"], errors="coerce") > 1
    return {"independent", "shared"} <= kinds and bool(many.any())


def _setting(row: pd.Series | dict[str, object]) -> str:
    parts = [
        f"{name} {_shown(row[col])}"
        for col, name in (
            ("perception_range", "range"),
            ("perception_budget_cells", "budget"),
            ("perception_share", "sends"),
        )
        if col in row and pd.notna(row[col])
    ]
    return ", ".join(parts) or "shared"


def sharing_table(episodes: pd.DataFrame, seed: int = 0, n_boot: int = 2000) -> pd.DataFrame:
    """One row per (cell, shared setting): ``pairs``; per metric of :data:`SHARING_METRICS`
    ``<metric>_independent`` and ``_shared`` (means), ``_diff`` (shared minus independent),
    ``_diff_lo`` / ``_diff_hi`` (95% bootstrap CI over the pairs) and ``_mde`` (the true
    difference detected with 80% power); per :data:`COMM` column its mean under sharing.

    Raises:
        ValueError: if two paired episodes are not the same world (``map_id`` differs).
    """
    eps = with_team_columns(episodes)
    eps = eps[eps["n_oagents"] > 1]
    keys = [k for k in group_keys(eps) if k not in PERCEPTION]
    params = list(PERCEPTION[1:])
    rows: list[dict[str, object]] = []
    columns: list[np.ndarray] = []
    for cell, group in eps.groupby(keys, sort=True, dropna=False):
        base = group[group["perception"] == "independent"]
        shared = group[group["perception"] == "shared"]
        if base.empty or shared.empty:
            continue
        for setting, side in shared.groupby(params, sort=True, dropna=False):
            both = side.merge(base, on=["seed", "episode"], suffixes=("", "_base"))
            if both.empty:
                continue
            if "map_id" in both and not (both["map_id"] == both["map_id_base"]).all():
                raise ValueError("paired episodes with different worlds: the pairing is broken")
            row: dict[str, object] = dict(zip(keys, cell, strict=True))
            row.update(dict(zip(params, setting, strict=True)))
            row["pairs"] = n = len(both)
            for metric, _ in SHARING_METRICS:
                a = pd.to_numeric(both[metric], errors="coerce").to_numpy(float)
                b = pd.to_numeric(both[f"{metric}_base"], errors="coerce").to_numpy(float)
                d = a - b
                columns.append(d)
                row[f"{metric}_independent"] = float(np.nanmean(b))
                row[f"{metric}_shared"] = float(np.nanmean(a))
                row[f"{metric}_diff"] = float(np.nanmean(d))
                sd = float(np.nanstd(d, ddof=1)) if n > 1 else math.nan
                row[f"{metric}_mde"] = (Z_TEST + Z_POWER) * sd / math.sqrt(n)
            for metric, _ in COMM:
                row[f"{metric}_mean"] = float(pd.to_numeric(both[metric]).mean())
            rows.append(row)
    bounds = iter(boot.intervals(columns, seed, n_boot))
    for row in rows:
        for metric, _ in SHARING_METRICS:
            row[f"{metric}_diff_lo"], row[f"{metric}_diff_hi"] = next(bounds)
    return pd.DataFrame(rows)


def _effect(row: pd.Series, metric: str) -> str:
    diff, lo, hi = (row[f"{metric}_{s}"] for s in ("diff", "diff_lo", "diff_hi"))
    if pd.isna(diff):
        return "–"
    return f"{_num(float(diff), 3)} [{_num(float(lo), 3)}, {_num(float(hi), 3)}]"


def verdict(row: pd.Series, metric: str = "collisions_agent") -> str:
    """``fewer`` / ``more`` (the CI excludes 0) or ``none detected (80% power: ±x)``."""
    lo, hi = row[f"{metric}_diff_lo"], row[f"{metric}_diff_hi"]
    if pd.isna(lo) or pd.isna(hi):
        return "–"
    if hi < 0:
        return "fewer"
    if lo > 0:
        return "more"
    return f"none detected (80% power: ±{_num(float(row[f'{metric}_mde']), 3)})"


def sharing_section(
    episodes: pd.DataFrame, out_dir: Path, prefix: str, seed: int = 0, n_boot: int = 2000
) -> str:
    """Write ``sharing.csv``; return the Markdown section (links prefixed by ``prefix``)."""
    table = sharing_table(episodes, seed, n_boot)
    if table.empty:
        return ""
    out_dir.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    table.to_csv(buf, index=False, float_format="%.6g")
    atomic_write_text(out_dir / "sharing.csv", buf.getvalue())
    keys = [k for k in group_keys(table) if k not in PERCEPTION]
    shown = [k for k in keys if table[k].nunique(dropna=False) > 1]
    out = io.StringIO()
    out.write("## Many o-agents: the paired effect of sharing\n\n")
    out.write(
        "Each row: one shared-perception setting minus independent perception on the same "
        f"episodes (matched by seed and episode, {int(table['pairs'].min())} pairs or more): "
        "the mean difference per episode [95% bootstrap CI over the pairs]; negative is fewer "
        "collisions or fewer steps under sharing. o–x: o-agent against x-agent collisions, "
        "summed over the o-agents. The verdict on o–x collisions: fewer or more where the CI "
        "excludes 0, else none detected, with the smallest true difference the test detects "
        "with 80% power at the 5% level (from the pairs' own spread). Cells sent and new to "
        "receivers: the shared setting's communication per episode.\n\n"
    )
    rows = [
        [
            *[_shown(r[k]) for k in shown],
            _setting(r),
            int(r["pairs"]),
            f"{_num(float(r['collisions_agent_independent']), 3)}",
            *[_effect(r, m) for m, _ in SHARING_METRICS],
            verdict(r),
            *[_num(float(r[f"{m}_mean"]), 1) for m, _ in COMM],
        ]
        for _, r in table.iterrows()
    ]
    header = [
        *shown,
        "shared setting",
        "pairs",
        "o–x collisions, independent",
        *[f"Δ {label}" for _, label in SHARING_METRICS],
        "o–x verdict",
        *[label for _, label in COMM],
    ]
    out.write(markdown_table(header, rows))
    fixed = [f"{k} {_shown(table[k].iloc[0])}" for k in keys if k not in shown]
    out.write(
        (f"\nAll rows: {', '.join(fixed)}. " if fixed else "\n")
        + f"Every row with its means, CIs and detectable differences: `{prefix}sharing.csv`.\n\n"
    )
    return out.getvalue()
