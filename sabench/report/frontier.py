"""The safety-versus-sensing frontier: every sensing policy on the same worlds.

Per grid size, each setting (a policy, its parameters and its largest radius) is one point:
agent collisions per episode (95% bootstrap CI over episodes, for display) against the sensing
cells per step (the sum of ``sensing_cells`` over the sum of steps) and the decision CPU per
step. The Pareto front holds the points no other point beats on both.

**As safe as the widest.** Every setting, fixed radii included, is compared with the widest
fixed radius of its size on the same episodes by the exact non-inferiority test of
:mod:`sabench.report.noninferiority` at the margin fixed in advance
(:data:`~sabench.report.noninferiority.MARGIN` agent collisions per episode). A comparison ends
``as safe``, ``worse`` or ``inconclusive``; no verdict involves a random draw.

**Selection, then confirmation.** The episodes of the smallest ``seed`` select; those of the
next seed (other worlds) confirm. On the selection episodes, ``r*`` is the cheapest fixed radius
below the widest that is as safe as the widest, and each adaptive family's choice is its
cheapest setting that is. Each choice is tested again on the confirmation episodes; only a
confirmed choice carries an **iso-safety cost ratio**: its cells per step over ``r*``'s, both
confirmed and both measured on the confirmation episodes. Where no fixed radius below the widest
passes, there is no ratio (the report says so); where ``r*`` senses nothing (0 cells), neither.
"""

from __future__ import annotations

import io
import zlib
from pathlib import Path

import numpy as np
import pandas as pd

from sabench.io import atomic_write_text
from sabench.report import noninferiority as ni
from sabench.report.frontier_figure import frontier_figure
from sabench.report.render import markdown_table
from sabench.sensing import PARAM_COLUMNS

#: Keys that pair an episode across settings.
PAIR: tuple[str, ...] = ("seed", "episode")
#: Stage names, by the order of the seeds.
STAGES: tuple[str, ...] = ("selection", "confirmation")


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


def _family(row: pd.Series) -> str:
    shape = row.get("sensing_shape")
    return f"{row['sensing']} ({shape})" if isinstance(shape, str) else str(row["sensing"])


def _boot(values: np.ndarray, key: str, seed: int, n_boot: int) -> tuple[float, float]:
    """A percentile bootstrap CI of the mean, its draw seeded by ``key`` itself (display only:
    no verdict reads it, and no other interval's draw moves it). Resampling ``n`` values is
    drawing how often each distinct value comes up (a multinomial over the distinct values,
    exactly the law of the resampled mean), so a few distinct counts cost a few numbers."""
    rng = np.random.default_rng([seed, zlib.crc32(key.encode())])
    distinct, counts = np.unique(values, return_counts=True)
    draws = rng.multinomial(len(values), counts / len(values), size=n_boot)
    means = draws @ distinct / len(values)
    lo, hi = np.quantile(means, [0.025, 0.975])
    return float(lo), float(hi)


def cells_per_step(g: pd.DataFrame) -> float:
    """Sensing cells per step: the sum of cells over the sum of steps (a long episode weighs
    by its steps, not as one ratio among others)."""
    return float(g["sensing_cells"].sum() / max(g["steps"].sum(), 1))


def _labelled(episodes: pd.DataFrame) -> pd.DataFrame:
    eps = episodes.copy()
    keys = ["sensing", "radius", *(c for c in PARAM_COLUMNS if c in eps)]
    # One label per setting (not per episode); NaN parameters stay NaN in the group keys.
    codes = eps.groupby(keys, dropna=False, sort=False).ngroup()
    firsts = eps.loc[~codes.duplicated()]
    labels = dict(zip(codes[firsts.index], (_label(r) for _, r in firsts.iterrows()), strict=True))
    eps["policy"] = codes.map(labels)
    return eps


def frontier_table(episodes: pd.DataFrame, seed: int = 0, n_boot: int = 1000) -> pd.DataFrame:
    """One row per (stage, size, setting): collisions with CI, cells and CPU per step, the
    Pareto flag, and the comparison with the widest fixed radius (verdict, excess with its
    score interval, discordant collisions, power). ``seed`` seeds only the display CIs."""
    eps = _labelled(episodes)
    seeds = sorted(int(s) for s in eps["seed"].unique())
    rows = []
    for stage, stage_seed in zip(STAGES, seeds, strict=False):
        for size, by_size in eps[eps["seed"] == stage_seed].groupby("size", sort=True):
            rows.extend(_stage_rows(by_size, stage, stage_seed, int(size), seed, n_boot))
    table = pd.DataFrame(rows)
    if table.empty:
        return table
    table["pareto"] = False
    for _key, g in table.groupby(["stage", "size"]):
        coll = g["collisions_agent"].to_numpy()
        cells = g["cells_per_step"].to_numpy()
        # Beaten: another point no worse on both and better on one.
        le = (coll[None, :] <= coll[:, None]) & (cells[None, :] <= cells[:, None])
        lt = (coll[None, :] < coll[:, None]) | (cells[None, :] < cells[:, None])
        table.loc[g.index, "pareto"] = ~(le & lt).any(axis=1)
    order = {s: i for i, s in enumerate(STAGES)}
    table["_stage"] = table["stage"].map(order)
    table = table.sort_values(["_stage", "size", "cells_per_step"]).drop(columns="_stage")
    return table.reset_index(drop=True)


def _stage_rows(
    by_size: pd.DataFrame, stage: str, stage_seed: int, size: int, seed: int, n_boot: int
) -> list[dict]:
    per_policy = dict(tuple(by_size.groupby("policy")))
    fixed = by_size[by_size["sensing"] == "fixed"]
    widest = None
    if not fixed.empty:
        widest = _label(fixed[fixed["radius"] == fixed["radius"].max()].iloc[0])
    # Every setting's collisions by episode, side by side: pairing is a column lookup.
    wide = by_size.pivot(index=list(PAIR), columns="policy", values="collisions_agent")
    base = wide[widest].to_numpy(float) if widest else None
    rows = []
    for policy, g in per_policy.items():
        coll = g["collisions_agent"].to_numpy(float)
        lo, hi = _boot(coll, f"{stage_seed}|{size}|{policy}", seed, n_boot)
        test = None
        if base is not None:
            mine = wide[policy].to_numpy(float)
            both = ~(np.isnan(mine) | np.isnan(base))
            test = ni.compare(mine[both], base[both])
        rows.append(
            {
                "stage": stage,
                "seed": stage_seed,
                "size": size,
                "policy": policy,
                "sensing": g["sensing"].iloc[0],
                "family": _family(g.iloc[0]),
                "radius": int(g["radius"].iloc[0]),
                "episodes": len(g),
                "collisions_agent": coll.mean(),
                "collisions_agent_lo": lo,
                "collisions_agent_hi": hi,
                "cells_per_step": cells_per_step(g),
                "decision_cpu_us_per_step": 1e6
                * g["decision_cpu_s"].sum()
                / max(g["steps"].sum(), 1),
                "steps": g["steps"].mean(),
                "widest": widest or "",
                "pairs": test.pairs if test else 0,
                "excess": test.excess if test else np.nan,
                "excess_lo": test.lower if test else np.nan,
                "excess_hi": test.upper if test else np.nan,
                "discordant_up": test.up if test else 0,
                "discordant_down": test.down if test else 0,
                "discordant_multi": test.multi if test else 0,
                "z": test.z if test else np.nan,
                "verdict": test.verdict if test else ni.INCONCLUSIVE,
                "power": test.power if test else np.nan,
                "margin": ni.MARGIN,
            }
        )
    return rows


def _cheapest(g: pd.DataFrame) -> pd.Series | None:
    passing = g[g["verdict"] == ni.AS_SAFE]
    if passing.empty:
        return None
    return passing.sort_values(["cells_per_step", "policy"]).iloc[0]


def selection_table(table: pd.DataFrame) -> pd.DataFrame:
    """Per size and family (``r*`` is the fixed family's row): the setting chosen on the
    selection episodes, its confirmation and, where both it and ``r*`` are confirmed, the
    iso-safety cost ratio (module docstring)."""
    cols = [
        "size",
        "family",
        "policy",
        "selected_cells",
        "selected_excess_hi",
        "confirmed",
        "confirmation_verdict",
        "confirmed_cells",
        "confirmed_collisions",
        "r_star",
        "iso_safety_ratio",
        "note",
    ]
    sel = table[table["stage"] == STAGES[0]]
    conf = table[table["stage"] == STAGES[1]]
    rows = []
    for size, g in sel.groupby("size", sort=True):
        widest = g["widest"].iloc[0]
        below = g[(g["sensing"] == "fixed") & (g["policy"] != widest)]
        star = _cheapest(below)
        star_conf = _confirm(conf, size, star)
        families = [("fixed", star)] + [
            (fam, _cheapest(h)) for fam, h in g[g["sensing"] != "fixed"].groupby("family")
        ]
        for family, choice in families:
            if choice is None:
                note = (
                    "no fixed radius below the widest is as safe"
                    if family == "fixed"
                    else "no setting is as safe as the widest"
                )
                rows.append({"size": size, "family": family, "policy": "", "note": note})
                continue
            c = _confirm(conf, size, choice)
            confirmed = c is not None and c["verdict"] == ni.AS_SAFE
            ratio, note = np.nan, ""
            if conf.empty:
                note = "no confirmation episodes"
            elif family != "fixed":
                star_ok = star_conf is not None and star_conf["verdict"] == ni.AS_SAFE
                if star is None:
                    note = "no r*: no fixed radius below the widest is as safe"
                elif not confirmed:
                    note = "not confirmed" + ("" if star_ok else "; nor is r*")
                elif not star_ok:
                    note = "r* not confirmed"
                elif star_conf["cells_per_step"] <= 0:
                    note = "r* senses nothing: no ratio"
                else:
                    ratio = c["cells_per_step"] / star_conf["cells_per_step"]
            elif not confirmed:
                note = "not confirmed"
            rows.append(
                {
                    "size": size,
                    "family": family,
                    "policy": choice["policy"],
                    "selected_cells": choice["cells_per_step"],
                    "selected_excess_hi": choice["excess_hi"],
                    "confirmed": confirmed,
                    "confirmation_verdict": c["verdict"] if c is not None else "",
                    "confirmed_cells": c["cells_per_step"] if c is not None else np.nan,
                    "confirmed_collisions": c["collisions_agent"] if c is not None else np.nan,
                    "r_star": star["policy"] if star is not None else "",
                    "iso_safety_ratio": ratio,
                    "note": note,
                }
            )
    return pd.DataFrame(rows, columns=cols)


def _confirm(conf: pd.DataFrame, size: int, choice: pd.Series | None) -> pd.Series | None:
    if choice is None or conf.empty:
        return None
    hit = conf[(conf["size"] == size) & (conf["policy"] == choice["policy"])]
    return None if hit.empty else hit.iloc[0]


def power_lines(table: pd.DataFrame) -> list[str]:
    """Per stage and size: the margin, the pairs per comparison, the median discordance rate
    over the contenders' comparisons with the widest (those not found worse: the settings whose
    excess may be 0), the power there and the episodes for 0.8."""
    out = []
    for (stage, size), g in table.groupby(["stage", "size"], sort=False):
        tested = g[g["policy"] != g["widest"]]
        if tested.empty:
            continue
        if (tested["verdict"] != ni.WORSE).any():
            tested = tested[tested["verdict"] != ni.WORSE]
        rate = float(
            ((tested["discordant_up"] + tested["discordant_down"]) / tested["pairs"]).median()
        )
        pairs = int(tested["pairs"].median())
        power = ni.power(pairs, rate)
        out.append(
            f"- {stage}, size {size}: margin {ni.MARGIN} agent collisions per episode, "
            f"{pairs:,} paired episodes per comparison, median discordance of the contenders "
            f"{rate:.4f} collisions per episode, power {power:.2f} against a true excess of 0 "
            f"there (about {ni.episodes_for(rate):,} episodes for 0.8)"
        )
    return out


def frontier_section(
    episodes: pd.DataFrame, out_dir: Path, prefix: str, seed: int, n_boot: int
) -> str:
    """Write ``frontier.csv``, ``frontier_selection.csv`` and ``frontier.png``; return the
    Markdown section."""
    table = frontier_table(episodes, seed, n_boot)
    if table.empty:
        return ""
    chosen = selection_table(table)
    out_dir.mkdir(parents=True, exist_ok=True)
    for name, frame in (("frontier.csv", table), ("frontier_selection.csv", chosen)):
        buf = io.StringIO()
        frame.to_csv(buf, index=False, float_format="%.6g")
        atomic_write_text(out_dir / name, buf.getvalue())
    fig = frontier_figure(table, chosen, out_dir)
    out = io.StringIO()
    out.write("## Safety against sensing: the frontier\n\n")
    out.write(
        "Every sensing setting on the same episodes, compared with the widest fixed radius of "
        f"its size by an exact non-inferiority test at a margin of {ni.MARGIN} agent "
        "collisions per episode (the score test for a difference of Poisson means over the "
        "discordant collisions, its critical value set for a size of at most "
        f"{ni.ALPHA} at every rate; `sabench/report/noninferiority.py`). Collisions: agent "
        "collisions per episode [95% bootstrap CI, display only]; cells: sensing cells per "
        "step (window and line-of-sight cells, the sum over the sum of steps); excess: the "
        "paired excess over the widest [score bounds, one-sided 95% each]. The smallest seed "
        "selects, the next confirms on other worlds.\n\n"
    )
    out.write("\n".join(power_lines(table)) + "\n\n")
    out.write(f"![frontier]({prefix}{fig})\n\n")
    out.write(_choices_markdown(chosen))
    out.write(_table_markdown(table))
    out.write(
        f"\nEvery cell is in `{prefix}frontier.csv`, the choices in "
        f"`{prefix}frontier_selection.csv`.\n\n"
    )
    return out.getvalue()


def _choices_markdown(chosen: pd.DataFrame) -> str:
    rows = []
    for _, r in chosen.iterrows():
        if not r.policy:
            rows.append([int(r["size"]), r.family, "–", "", "", "", "", r.note])
            continue
        rows.append(
            [
                int(r["size"]),
                r.family,
                r.policy,
                f"{r.selected_cells:.1f}",
                r.confirmation_verdict or "–",
                "–" if pd.isna(r.confirmed_cells) else f"{r.confirmed_cells:.1f}",
                "–" if pd.isna(r.iso_safety_ratio) else f"{r.iso_safety_ratio:.2f}",
                r.note,
            ]
        )
    head = (
        "The cheapest setting of each family as safe as the widest on the selection episodes, "
        "tested again on the confirmation episodes (the fixed family's choice is `r*`); the "
        "iso-safety cost ratio is given only where the choice and `r*` are both confirmed:\n\n"
    )
    return head + markdown_table(
        [
            "size",
            "family",
            "choice",
            "cells/step (selection)",
            "confirmation",
            "cells/step (confirmation)",
            "ratio to r*",
            "note",
        ],
        rows,
    )


def _table_markdown(table: pd.DataFrame) -> str:
    rows = [
        [
            r.stage,
            int(r["size"]),
            r.policy,
            f"{r.collisions_agent:.4f} [{r.collisions_agent_lo:.4f}, {r.collisions_agent_hi:.4f}]",
            f"{r.cells_per_step:.1f}",
            f"{r.decision_cpu_us_per_step:.1f}",
            "yes" if r.pareto else "",
            "–"
            if r.policy == r.widest
            else f"{r.excess:+.4f} [{r.excess_lo:+.4f}, {r.excess_hi:+.4f}]",
            f"{int(r.discordant_up)}/{int(r.discordant_down)}",
            "widest" if r.policy == r.widest else r.verdict,
        ]
        for _, r in table.iterrows()
    ]
    return "\nEvery setting:\n\n" + markdown_table(
        [
            "stage",
            "size",
            "setting",
            "collisions",
            "cells/step",
            "CPU µs/step",
            "Pareto",
            "excess over the widest",
            "discordant (A/B)",
            "verdict",
        ],
        rows,
    )
