"""The safety-versus-sensing frontier: every sensing policy on the same worlds.

Per grid size, each policy (its name, its parameters and its largest radius) is one point:
agent collisions per episode (95% bootstrap CI over episodes) against the mean sensing cells per
step (``sensing_cells`` over steps) and the decision CPU per step. The Pareto front holds the
points no other point beats on both collisions and cells.

**Iso-safety cost ratio.** ``r*`` is the smallest fixed radius as safe as the largest fixed one,
where "A is as safe as B" means the paired excess of agent collisions of A over B on the same
episodes has an upper 95% bootstrap bound of at most :data:`SAFE_MARGIN` per episode. The ratio
of an adaptive policy is its sensing cells per step over those of ``r*``, given only where the
policy is as safe as ``r*`` by the same test.
"""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from sabench.io import atomic_write_bytes, atomic_write_text
from sabench.report.render import markdown_table
from sabench.sensing import PARAM_COLUMNS

#: "As safe as": the upper 95% bound of the paired excess of agent collisions per episode.
SAFE_MARGIN = 0.01
#: Keys that pair an episode across policies.
PAIR: tuple[str, ...] = ("seed", "episode")


def is_frontier(episodes: pd.DataFrame) -> bool:
    """Whether a source compares sensing policies (or fixed radii with their cost)."""
    if "sensing_cells" not in episodes or "sensing" not in episodes:
        return False
    return episodes["sensing"].nunique() > 1


def _value(v: object) -> object:
    """A parameter as a label shows it: whole numbers without a decimal point."""
    if isinstance(v, str):
        return v
    return int(v) if float(v).is_integer() else v  # type: ignore[arg-type]


def _label(row: pd.Series) -> str:
    params = [
        f"{c.removeprefix('sensing_')}={_value(row[c])}"
        for c in PARAM_COLUMNS
        if c in row and pd.notna(row[c])
    ]
    return " ".join([str(row["sensing"]), f"r={int(row['radius'])}", *params])


def _boot(values: np.ndarray, rng: np.random.Generator, n_boot: int) -> tuple[float, float]:
    idx = rng.integers(0, len(values), size=(n_boot, len(values)))
    lo, hi = np.quantile(values[idx].mean(axis=1), [0.025, 0.975])
    return float(lo), float(hi)


def frontier_table(episodes: pd.DataFrame, seed: int = 0, n_boot: int = 1000) -> pd.DataFrame:
    """One row per (size, policy): collisions with CI, cells and CPU per step, Pareto flag,
    whether it is as safe as ``r*`` and its iso-safety cost ratio."""
    eps = episodes.copy()
    keys = ["sensing", "radius", *(c for c in PARAM_COLUMNS if c in eps)]
    # One label per setting (not per episode); NaN parameters stay NaN in the group keys.
    codes = eps.groupby(keys, dropna=False, sort=False).ngroup()
    firsts = eps.loc[~codes.duplicated()]
    labels = dict(zip(codes[firsts.index], (_label(r) for _, r in firsts.iterrows()), strict=True))
    eps["policy"] = codes.map(labels)
    rng = np.random.default_rng(seed)
    rows = []
    for size, by_size in eps.groupby("size", sort=True):
        fixed = by_size[by_size["sensing"] == "fixed"]
        per_policy = {p: g.sort_values(list(PAIR)) for p, g in by_size.groupby("policy")}
        r_star = None
        if not fixed.empty:
            radii = sorted(int(r) for r in fixed["radius"].unique())
            big = per_policy[_label(fixed[fixed["radius"] == radii[-1]].iloc[0])]
            for r in radii:
                label = _label(fixed[fixed["radius"] == r].iloc[0])
                if _as_safe(per_policy[label], big, rng, n_boot):
                    r_star = label
                    break
        star = per_policy.get(r_star) if r_star else None
        star_cells = _cells(star) if star is not None else np.nan
        for policy, g in per_policy.items():
            coll = g["collisions_agent"].to_numpy(float)
            lo, hi = _boot(coll, rng, n_boot)
            safe = bool(star is not None and _as_safe(g, star, rng, n_boot))
            cells = _cells(g)
            adaptive = str(g["sensing"].iloc[0]) != "fixed"
            rows.append(
                {
                    "size": size,
                    "policy": policy,
                    "sensing": g["sensing"].iloc[0],
                    "family": _family(g.iloc[0]),
                    "radius": int(g["radius"].iloc[0]),
                    "episodes": len(g),
                    "collisions_agent": coll.mean(),
                    "collisions_agent_lo": lo,
                    "collisions_agent_hi": hi,
                    "cells_per_step": cells,
                    "decision_cpu_us_per_step": 1e6
                    * g["decision_cpu_s"].sum()
                    / max(g["steps"].sum(), 1),
                    "steps": g["steps"].mean(),
                    "r_star": r_star or "",
                    "as_safe_as_r_star": safe,
                    "iso_safety_ratio": cells / star_cells if adaptive and safe else np.nan,
                }
            )
    table = pd.DataFrame(rows)
    if table.empty:
        return table
    table["pareto"] = False
    for _size, g in table.groupby("size"):
        for i, r in g.iterrows():
            beaten = (
                (g["collisions_agent"] <= r.collisions_agent)
                & (g["cells_per_step"] <= r.cells_per_step)
                & (
                    (g["collisions_agent"] < r.collisions_agent)
                    | (g["cells_per_step"] < r.cells_per_step)
                )
            )
            table.loc[i, "pareto"] = not beaten.any()
    return table.sort_values(["size", "cells_per_step"]).reset_index(drop=True)


def _cells(g: pd.DataFrame) -> float:
    return float(g["sensing_cells"].sum() / max(g["steps"].sum(), 1))


def _as_safe(a: pd.DataFrame, b: pd.DataFrame, rng: np.random.Generator, n_boot: int) -> bool:
    both = a.merge(b, on=list(PAIR), suffixes=("", "_b"))
    if both.empty:
        return False
    d = both["collisions_agent"].to_numpy(float) - both["collisions_agent_b"].to_numpy(float)
    return _boot(d, rng, n_boot)[1] <= SAFE_MARGIN


def _family(row: pd.Series) -> str:
    shape = row.get("sensing_shape")
    return f"{row['sensing']} ({shape})" if isinstance(shape, str) else str(row["sensing"])


def frontier_figure(table: pd.DataFrame, out_dir: Path) -> str:
    """``frontier.png``: collisions against sensing cells per step (top row) and against
    decision CPU per step (bottom row), one column per size, one colour per policy family."""
    sizes = sorted(table["size"].unique())
    fig, axes = plt.subplots(
        2, len(sizes), figsize=(5 * len(sizes), 8), squeeze=False, layout="constrained"
    )
    families = sorted(table["family"].unique())
    colours = {f: f"C{i % 10}" for i, f in enumerate(families)}
    for col, size in enumerate(sizes):
        g = table[table["size"] == size]
        for row, (x, xlabel) in enumerate(
            (
                ("cells_per_step", "sensing cells per step (mean, symlog)"),
                ("decision_cpu_us_per_step", "decision CPU per step (µs, thread time)"),
            )
        ):
            ax = axes[row][col]
            for family, h in g.groupby("family"):
                ax.errorbar(
                    h[x],
                    h["collisions_agent"],
                    yerr=[
                        h["collisions_agent"] - h["collisions_agent_lo"],
                        h["collisions_agent_hi"] - h["collisions_agent"],
                    ],
                    fmt="D" if "diamond" in str(family) else "o",
                    ms=4,
                    capsize=2,
                    elinewidth=0.8,
                    color=colours[str(family)],
                    label=str(family),
                )
            if row == 0:
                front = g[g["pareto"]].sort_values(x)
                ax.plot(front[x], front["collisions_agent"], "k--", lw=1, label="Pareto")
                ax.set_xscale("symlog", linthresh=10)
                ax.set_title(f"size {size}")
            ax.set_xlabel(xlabel)
            ax.set_ylabel("agent collisions per episode")
            ax.grid(alpha=0.3)
    axes[0][-1].legend(fontsize=7, loc="upper right")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, metadata={"Software": None})
    plt.close(fig)
    atomic_write_bytes(out_dir / "frontier.png", buf.getvalue())
    return "frontier.png"


def best_ratios(table: pd.DataFrame) -> pd.DataFrame:
    """Per size and policy family, the cheapest setting as safe as ``r*`` (its ratio)."""
    safe = table[table["iso_safety_ratio"].notna()]
    if safe.empty:
        return pd.DataFrame(columns=["size", "family", "policy", "iso_safety_ratio"])
    best = safe.loc[safe.groupby(["size", "family"])["iso_safety_ratio"].idxmin()]
    cols = ["size", "family", "policy", "collisions_agent", "cells_per_step", "iso_safety_ratio"]
    return best[cols].sort_values(["size", "iso_safety_ratio"]).reset_index(drop=True)


def frontier_section(
    episodes: pd.DataFrame, out_dir: Path, prefix: str, seed: int, n_boot: int
) -> str:
    """Write ``frontier.csv`` and ``frontier.png``; return the Markdown section."""
    table = frontier_table(episodes, seed, n_boot)
    if table.empty:
        return ""
    out_dir.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    table.to_csv(buf, index=False, float_format="%.6g")
    atomic_write_text(out_dir / "frontier.csv", buf.getvalue())
    fig = frontier_figure(table, out_dir)
    out = io.StringIO()
    out.write("## Safety against sensing: the frontier\n\n")
    out.write(
        "Every sensing policy on the same episodes. Collisions: agent collisions per episode "
        "[95% bootstrap CI]; cells: sensing cells per step (window and line-of-sight cells); "
        f"`r*`: the smallest fixed radius as safe as the largest (paired excess upper bound <= "
        f"{SAFE_MARGIN} per episode); ratio: an adaptive policy's cells over `r*`'s, only where "
        "it is as safe as `r*`.\n\n"
    )
    out.write(f"![frontier]({prefix}{fig})\n\n")
    rows = [
        [
            int(r["size"]),
            r.policy,
            f"{r.collisions_agent:.3f} [{r.collisions_agent_lo:.3f}, {r.collisions_agent_hi:.3f}]",
            f"{r.cells_per_step:.1f}",
            f"{r.decision_cpu_us_per_step:.1f}",
            "yes" if r.pareto else "",
            "yes" if r.as_safe_as_r_star else "no",
            "–" if pd.isna(r.iso_safety_ratio) else f"{r.iso_safety_ratio:.2f}",
        ]
        for _, r in table.iterrows()
    ]
    out.write(
        markdown_table(
            [
                "size",
                "policy",
                "collisions",
                "cells/step",
                "CPU µs/step",
                "Pareto",
                "as safe as r*",
                "ratio",
            ],
            rows,
        )
    )
    best = best_ratios(table)
    if not best.empty:
        out.write(
            "\nThe cheapest setting of each policy family that is as safe as `r*`, per size "
            "(the iso-safety cost ratio; a family absent at a size is never as safe there):\n\n"
        )
        out.write(
            markdown_table(
                ["size", "family", "setting", "collisions", "cells/step", "ratio"],
                [
                    [
                        int(r["size"]),
                        r.family,
                        r.policy,
                        f"{r.collisions_agent:.3f}",
                        f"{r.cells_per_step:.1f}",
                        f"{r.iso_safety_ratio:.2f}",
                    ]
                    for _, r in best.iterrows()
                ],
            )
        )
    stars = table.groupby("size")["r_star"].first()
    out.write(
        "\n`r*` per size: "
        + ", ".join(f"{s}: {v or 'none'}" for s, v in stars.items())
        + f". Every cell is in `{prefix}frontier.csv`.\n\n"
    )
    return out.getvalue()
