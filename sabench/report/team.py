"""Many o-agents: the team's success, time and collisions against the number of o-agents ``m``.

A source whose episodes carry ``n_oagents`` with a value above 1 (or several values) gets, per
(controller, estimator, size, radius, perception setting, ``m``) group, the team metrics with
95% bootstrap CIs over episodes (``team.csv``), and two figures against ``m``, one line per
perception setting (and per other key that varies): collisions per episode
(``team_collisions.png``) and makespan and sum of costs (``team_time.png``).

Results written before the team columns existed read as one o-agent with independent
perception (:func:`with_team_columns`).
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from sabench.io import atomic_write_bytes, atomic_write_text
from sabench.report import boot, drawer
from sabench.report.aggregate import cell_keys
from sabench.report.legend import add_line, error_bars, legend_below, line_style
from sabench.report.render import _num, markdown_table

#: The perception setting of a team: its name and its parameters.
PERCEPTION: tuple[str, ...] = (
    "perception",
    "perception_range",
    "perception_budget_cells",
    "perception_share",
)
#: Columns of a group of the team table, always present (``n_oagents`` last: the x axis).
TEAM_KEYS: tuple[str, ...] = ("controller", "estimator", "size", "radius", *PERCEPTION, "n_oagents")
#: The team metrics, per episode: (column, label with its unit).
TEAM_METRICS: tuple[tuple[str, str], ...] = (
    ("csr", "all arrived (csr)"),
    ("isr", "share arrived (isr)"),
    ("makespan", "makespan (steps)"),
    ("sum_of_costs", "sum of costs (steps)"),
    ("cost_per_oagent", "sum of costs / m (steps)"),
    ("collisions", "collisions (all kinds)"),
    ("collisions_agent", "o–x collisions"),
    ("collisions_oagent", "o–o collisions"),
    ("comm_cells_sent", "cells sent"),
    ("comm_cells_new", "cells new to receivers"),
    ("decision_cpu_us_per_step", "CPU µs per o-agent step"),
)
#: The panels of the two figures: (metric, y label).
COLLISION_PANELS: tuple[tuple[str, str], ...] = (
    ("collisions", "collisions per episode (all kinds, all o-agents)"),
    ("collisions_agent", "o-agent–x-agent collisions per episode"),
    ("collisions_oagent", "o-agent–o-agent collisions per episode"),
)
TIME_PANELS: tuple[tuple[str, str], ...] = (
    ("makespan", "makespan (steps, last o-agent)"),
    ("sum_of_costs", "sum of costs (steps, all o-agents)"),
    ("cost_per_oagent", "sum of costs / m (steps per o-agent)"),
)


def is_team(episodes: pd.DataFrame) -> bool:
    """Whether a source has episodes of several o-agents (``n_oagents`` above 1 or varying)."""
    if episodes.empty or "n_oagents" not in episodes:
        return False
    m = pd.to_numeric(episodes["n_oagents"], errors="coerce")
    return bool(m.nunique() > 1 or (m > 1).any())


def with_team_columns(episodes: pd.DataFrame) -> pd.DataFrame:
    """A copy with every team column: those a source of one o-agent lacks read as their value
    for one o-agent with independent perception (csr = isr = success, makespan = sum of costs =
    steps, no o-agent–o-agent collision, nothing sent); one not known stays NaN."""
    eps = episodes.copy()
    if "n_oagents" not in eps:
        eps["n_oagents"] = 1
    eps["n_oagents"] = pd.to_numeric(eps["n_oagents"], errors="coerce").astype(int)
    if "perception" not in eps:
        eps["perception"] = "independent"
    for col in PERCEPTION[1:]:
        if col not in eps:
            eps[col] = math.nan
    single = eps["n_oagents"] == 1
    success = eps["success"].astype(float) if "success" in eps else math.nan
    derived = {
        "csr": success,
        "isr": success,
        "makespan": eps.get("steps", math.nan),
        "sum_of_costs": eps.get("steps", math.nan),
        "collisions_oagent": 0.0,
        "comm_cells_sent": 0.0,
        "comm_cells_new": 0.0,
    }
    for col, value in derived.items():
        if col not in eps:
            eps[col] = pd.Series(value, index=eps.index).where(single)
    for col in ("csr", "isr"):
        eps[col] = eps[col].astype(float)
    eps["cost_per_oagent"] = eps["sum_of_costs"] / eps["n_oagents"]
    return eps


def group_keys(episodes: pd.DataFrame) -> list[str]:
    """:data:`TEAM_KEYS` and every other cell key that varies (``n_xagents``, a controller's
    setting...), so that no group averages different settings; the team's own config keys
    (``env.n_oagents``, ``perception.*``) are the team columns already."""
    extra = [
        k
        for k in cell_keys(episodes)
        if k not in TEAM_KEYS and k != "env.n_oagents" and not k.startswith("perception.")
    ]
    if (
        "track_oagents" in episodes
        and episodes["track_oagents"].nunique() > 1
        and not any("track_oagents" in k for k in extra)
    ):
        extra.append("track_oagents")
    keys = [k for k in TEAM_KEYS if k != "n_oagents"]
    return [*keys, *extra, "n_oagents"]


def team_table(episodes: pd.DataFrame, seed: int = 0, n_boot: int = 2000) -> pd.DataFrame:
    """One row per group (:func:`group_keys`): ``episodes`` and per metric of
    :data:`TEAM_METRICS` ``<metric>_mean``, ``_lo`` and ``_hi`` (95% bootstrap CI, resampling
    episodes), sorted by the keys with ``n_oagents`` last."""
    eps = with_team_columns(episodes)
    keys = group_keys(eps)
    rows = []
    columns = []
    for cell, group in eps.groupby(keys, sort=True, dropna=False):
        row: dict[str, object] = dict(zip(keys, cell, strict=True))
        row["episodes"] = len(group)
        for metric, _ in TEAM_METRICS:
            x = pd.to_numeric(group[metric], errors="coerce").to_numpy(float)
            columns.append(x)
            valid = x[~np.isnan(x)]
            row[f"{metric}_mean"] = float(valid.mean()) if valid.size else math.nan
            row[f"{metric}_lo"] = row[f"{metric}_hi"] = math.nan
        rows.append(row)
    bounds = iter(boot.intervals(columns, seed, n_boot))  # all at once (sabench.report.boot)
    for row in rows:
        for metric, _ in TEAM_METRICS:
            row[f"{metric}_lo"], row[f"{metric}_hi"] = next(bounds)
    return pd.DataFrame(rows)


def _shown(value: object) -> str:
    """A key's value as a label shows it: whole numbers without a decimal point, NaN as ``–``."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return str(value)


def _perception_label(row: pd.Series) -> str:
    params = [
        f"{name} {_shown(row[col])}"
        for col, name in (
            ("perception_range", "range"),
            ("perception_budget_cells", "budget"),
            ("perception_share", "sends"),
        )
        if col in row and pd.notna(row[col])
    ]
    return str(row["perception"]) + (f" ({', '.join(params)})" if params else "")


def _line_keys(table: pd.DataFrame) -> list[str]:
    """The keys besides ``n_oagents`` that take several values: each setting is a line."""
    keys = [k for k in group_keys(table) if k != "n_oagents" and k not in PERCEPTION]
    return [k for k in keys if table[k].nunique(dropna=False) > 1]


def _lines(table: pd.DataFrame) -> list[tuple[str, pd.DataFrame]]:
    """The table split into lines: one per perception setting and setting of the other keys."""
    others = _line_keys(table)
    frame = table.assign(_perception=table.apply(_perception_label, axis=1))
    out = []
    for cell, group in frame.groupby(["_perception", *others], sort=True, dropna=False):
        values = cell if isinstance(cell, tuple) else (cell,)
        label = ", ".join(
            [str(values[0]), *(f"{k}={_shown(v)}" for k, v in zip(others, values[1:], strict=True))]
        )
        out.append((label, group.sort_values("n_oagents")))
    return out


@drawer.background
def figure(
    table: pd.DataFrame, panels: tuple[tuple[str, str], ...], title: str, path: Path
) -> None:
    """``panels`` against ``m``: mean and 95% CI (error bars), one line per setting."""
    panels = tuple((m, y) for m, y in panels if table[f"{m}_mean"].notna().any())
    lines = _lines(table)
    ms = sorted(int(m) for m in table["n_oagents"].unique())
    log = ms[0] > 0 and ms[-1] / ms[0] >= 4
    fig, axes = plt.subplots(
        1, max(len(panels), 1), figsize=(4.3 * max(len(panels), 1), 3.9), squeeze=False
    )
    fig.set_layout_engine("constrained")
    bars: dict[str, list[tuple[float, float, float, str]]] = {m: [] for m, _ in panels}
    for j, (label, group) in enumerate(lines):
        offset = (j - (len(lines) - 1) / 2) * 0.03  # side by side, so the error bars stay readable
        m = group["n_oagents"].to_numpy(float)
        x = m * 2**offset if log else m + offset * 3
        style = line_style(j)
        for ax, (metric, _) in zip(axes[0], panels, strict=False):
            mean = group[f"{metric}_mean"].to_numpy(float)
            lo = mean - np.clip(mean - group[f"{metric}_lo"].to_numpy(float), 0, None)
            hi = mean + np.clip(group[f"{metric}_hi"].to_numpy(float) - mean, 0, None)
            add_line(ax, x, mean, ms=4, label=label, **style)
            shown = np.isfinite(mean) & np.isfinite(lo) & np.isfinite(hi)
            bars[metric] += [
                (a, b, c, style["color"])
                for a, b, c in zip(x[shown], lo[shown], hi[shown], strict=True)
            ]
    for ax, (metric, _) in zip(axes[0], panels, strict=False):
        got = bars[metric]
        error_bars(
            ax, [b[0] for b in got], [b[1] for b in got], [b[2] for b in got], [b[3] for b in got]
        )
    for ax, (_, ylabel) in zip(axes[0], panels, strict=False):
        if log:
            ax.set_xscale("log", base=2)
        ax.set_xticks(ms, [str(m) for m in ms])
        ax.minorticks_off()
        ax.set_xlabel("o-agents m")
        ax.set_ylabel(ylabel, fontsize=9)
        ax.grid(alpha=0.3)
    legend_below(fig, title="perception")
    fig.suptitle(f"{title} against the number of o-agents m: mean, 95% bootstrap CI", fontsize=11)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80, metadata={"Software": None})
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def _ci(row: pd.Series, metric: str, digits: int = 3) -> str:
    mean = row[f"{metric}_mean"]
    if pd.isna(mean):
        return "–"
    lo, hi = row[f"{metric}_lo"], row[f"{metric}_hi"]
    return f"{_num(float(mean), digits)} [{_num(float(lo), digits)}, {_num(float(hi), digits)}]"


def team_section(
    episodes: pd.DataFrame, out_dir: Path, prefix: str, seed: int = 0, n_boot: int = 2000
) -> str:
    """Write ``team.csv``, ``team_collisions.png`` and ``team_time.png``; return the Markdown
    section (links prefixed by ``prefix``)."""
    table = team_table(episodes, seed, n_boot)
    if table.empty:
        return ""
    out_dir.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    table.to_csv(buf, index=False, float_format="%.6g")
    atomic_write_text(out_dir / "team.csv", buf.getvalue())
    # Against m only when m varies: one value of m is a table, not a line.
    against_m = table["n_oagents"].nunique() > 1
    if against_m:
        figure(table, COLLISION_PANELS, "Collisions per episode", out_dir / "team_collisions.png")
        figure(table, TIME_PANELS, "Makespan and sum of costs", out_dir / "team_time.png")
    out = io.StringIO()
    title = "collisions and time against m" if against_m else "collisions and time"
    out.write(f"## Many o-agents: {title}\n\n")
    out.write(
        "Each point: the mean over episodes of one setting of m o-agents [95% bootstrap CI over "
        "episodes], one line per perception setting. csr: share of episodes where every "
        "o-agent arrived; isr: share of the o-agents that arrived; makespan: the step the last "
        "o-agent arrived (the step limit if one did not); sum of costs: every o-agent's arrival "
        "step (or the limit) added up (/ m: per o-agent); collisions are summed over the "
        "o-agents, so a meeting of two o-agents (o–o) counts once for each of the two; o–x: an "
        "o-agent against an x-agent; cells sent: detections broadcast to other o-agents per "
        "episode (shared perception), and cells new to receivers: those a receiver did not see "
        "itself (one cell sent to two receivers can be new to both); CPU: decision time per "
        "o-agent step.\n\n"
    )
    if against_m:
        out.write(f"![collisions against m]({prefix}team_collisions.png)\n\n")
        out.write(f"![makespan and sum of costs against m]({prefix}team_time.png)\n\n")
    keys = [k for k in group_keys(table) if k not in ("n_oagents", *PERCEPTION)]
    shown = [k for k in keys if table[k].nunique(dropna=False) > 1]
    metrics = [(m, label) for m, label in TEAM_METRICS if m != "cost_per_oagent"]
    rows = [
        [
            *[_shown(r[k]) for k in shown],
            _perception_label(r),
            int(r["n_oagents"]),
            int(r["episodes"]),
            *[_ci(r, m) for m, _ in metrics],
        ]
        for _, r in table.iterrows()
    ]
    out.write(
        markdown_table(
            [*shown, "perception", "m", "episodes", *[label for _, label in metrics]], rows
        )
    )
    fixed = [f"{k} {_shown(table[k].iloc[0])}" for k in keys if k not in shown]
    out.write(
        (f"\nAll rows: {', '.join(fixed)}. " if fixed else "\n")
        + f"Every group with its CI bounds: `{prefix}team.csv`.\n\n"
    )
    return out.getvalue()
