"""Calibrated regions and danger in the loop: the report's coverage and danger tables.

Reads the conformal columns of ``horizons.csv`` (one row per method and horizon),
``coverage_joint.csv`` (horizon jobs), ``danger.csv`` and ``coverage_inloop.csv`` (navigation
jobs). Nothing is re-simulated.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from sabench.io import atomic_write_bytes, atomic_write_text
from sabench.report import boot, drawer, scorecard
from sabench.report.collect import NEUTRAL_KEYS, Job, job_config, setting_text, varying_keys
from sabench.report.horizons import horizon_jobs, load, load_with_settings
from sabench.report.render import markdown_table

#: Keys of a navigation job that tell danger tables apart.
DANGER_KEYS: tuple[str, ...] = ("estimator", "controller", "size", "radius", "trust_horizon")


def split_methods(table: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``horizons.csv`` rows as (one row per horizon for the accuracy tables, the coverage rows).

    Accuracy columns repeat across the methods' rows, so the ``split`` rows stand for them; a
    job written before regions existed has no ``method`` column and only accuracy rows.
    """
    if "method" not in table:
        return table, pd.DataFrame()
    has = table["method"].notna()
    accuracy = table[~has | (table["method"] == "split")].drop(columns=["method"])
    keep = [c for c in table.columns if c not in ("coverage", "coverage_lo", "coverage_hi")]
    accuracy = accuracy[[c for c in keep if c in accuracy]]
    for col in ("region_cells", "region_whole_map"):
        if col in accuracy:
            accuracy = accuracy.drop(columns=[col])
    return accuracy.reset_index(drop=True), table[has].reset_index(drop=True)


def _png(fig: plt.Figure, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def coverage_figure(coverage: pd.DataFrame, keys: list[str], alpha: float, out_dir: Path) -> str:
    """``fig_coverage.png``: coverage and region size per horizon (split solid, adaptive dashed);
    its name."""
    _draw_coverage(coverage, keys, alpha, out_dir)
    return "fig_coverage.png"


@drawer.background
def _draw_coverage(coverage: pd.DataFrame, keys: list[str], alpha: float, out_dir: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharex=True)
    colors: dict[str, str] = {}
    for cell, g in coverage.groupby([*keys, "method"], sort=True):
        cell = cell if isinstance(cell, tuple) else (cell,)
        name = ", ".join(str(v) for v in cell[:-1])
        method = cell[-1]
        g = g.sort_values("horizon")
        style = "-" if method == "split" else "--"
        (line,) = axes[0].plot(
            g["horizon"],
            g["coverage"],
            style,
            marker="o",
            color=colors.get(name),
            label=f"{name} ({method})",
        )
        colors.setdefault(name, line.get_color())
        axes[0].fill_between(
            g["horizon"], g["coverage_lo"], g["coverage_hi"], color=line.get_color(), alpha=0.1
        )
        axes[1].plot(g["horizon"], g["region_cells"], style, marker="o", color=line.get_color())
    axes[0].axhline(
        1 - alpha, color="black", linestyle=":", label=f"target 1 - alpha = {1 - alpha}"
    )
    axes[0].set_ylabel("coverage (true cell inside the region)")
    axes[0].set_title("Marginal coverage of the calibrated regions")
    axes[1].set_ylabel("region size (cells, mean)")
    axes[1].set_yscale("log")
    axes[1].set_title("Region size")
    for ax in axes:
        ax.set_xlabel("horizon h (steps after the last observation)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    _png(fig, out_dir / "fig_coverage.png")


def coverage_markdown(
    coverage: pd.DataFrame, joint: pd.DataFrame, keys: list[str], alpha: float
) -> str:
    """Coverage and region size per estimator, method and horizon, and the joint guarantee."""
    out = io.StringIO()
    out.write("### Calibrated prediction regions per horizon\n\n")
    out.write(
        "Each estimator's regions are calibrated on a split of their own (randomized adaptive "
        'prediction sets over its cell distribution; docs/model.md, "Prediction regions") and '
        f"scored on the test trajectories at level 1 - alpha = {1 - alpha:g}. `split`: the "
        "calibrated thresholds; `adaptive`: each horizon's level updated online from the errors "
        "revealed h steps later. Each cell: coverage [95% CI] / mean region size in cells.\n\n"
    )
    for method, by_method in coverage.groupby("method", sort=False):
        names = []
        rows_by_h: dict[int, dict[str, str]] = {}
        for cell, g in by_method.groupby(keys, sort=True):
            cell = cell if isinstance(cell, tuple) else (cell,)
            name = ", ".join(str(v) for v in cell)
            names.append(name)
            for _, r in g.iterrows():
                rows_by_h.setdefault(int(r.horizon), {})[name] = (
                    f"{r.coverage:.3f} [{r.coverage_lo:.3f}, {r.coverage_hi:.3f}] / "
                    f"{r.region_cells:.1f}"
                )
        out.write(f"**{method}**\n\n")
        rows = [[h, *[by.get(n, "–") for n in names]] for h, by in sorted(rows_by_h.items())]
        out.write(markdown_table(["h", *names], rows))
        out.write("\n")
    if not joint.empty:
        out.write(
            "**Joint over horizons 1..H** (union bound: each horizon at 1 - alpha/H; Lindemann "
            "et al. 2023): the share of anchors whose regions hold the true cell at every "
            "horizon.\n\n"
        )
        jkeys = [k for k in keys if k in joint]
        rows = [
            [
                ", ".join(str(r[k]) for k in jkeys),
                r.method,
                f"{r.level:g}",
                f"{r.coverage:.3f} [{r.coverage_lo:.3f}, {r.coverage_hi:.3f}]",
                int(r.anchors),
            ]
            for _, r in joint.iterrows()
        ]
        out.write(markdown_table(["estimator", "method", "level", "coverage", "anchors"], rows))
        out.write("\n")
    return out.getvalue()


def danger_keys(danger: pd.DataFrame) -> list[str]:
    """The navigation keys present, plus the swept config keys (dotted) that vary."""
    keys = [k for k in DANGER_KEYS if k in danger]
    return keys + [c for c in danger.columns if "." in c and danger[c].nunique() > 1]


def danger_table(
    danger: pd.DataFrame, near_severity: float, r_max: float, seed: int, n_boot: int = 1000
) -> pd.DataFrame:
    """Danger risk per age: ``P(met) + S_near * P(near)`` over the beliefs of that age, with a
    95% CI resampling the episodes that hold a belief of that age (severity over beliefs of the
    drawn episodes: :func:`sabench.report.boot.resampled_sums`), and the same counting only
    what the estimate did not flag."""
    keys = danger_keys(danger)
    columns = ["beliefs", "met", "near", "met_flagged", "near_flagged"]
    per_ep = danger.groupby([*keys, "age", "episode"], sort=True)[columns].sum().reset_index()
    if per_ep.empty:
        return pd.DataFrame()
    # The rows of one (cell, age) are contiguous: one block of episodes each.
    block = per_ep.groupby([*keys, "age"], sort=True).ngroup().to_numpy()
    starts = np.flatnonzero(np.r_[True, block[1:] != block[:-1]])
    ends = np.r_[starts[1:], len(block)]
    n_all, met_all, near_all, met_f, near_f = (per_ep[c].to_numpy(float) for c in columns)
    sev_all = met_all + near_severity * near_all
    labels = per_ep[[*keys, "age"]].iloc[starts].to_dict("records")
    ratios = np.empty((n_boot, len(starts)))
    for j, (a, b) in enumerate(zip(starts, ends, strict=True)):
        sums = boot.resampled_sums(np.column_stack([sev_all[a:b], n_all[a:b]]), seed, n_boot)
        ratios[:, j] = sums[:, 0] / np.maximum(sums[:, 1], 1)
    bounds = boot.percentiles(ratios)  # every row's at once
    rows = []
    for label, a, b, lo, hi in zip(labels, starts, ends, *bounds, strict=True):
        n, sev = n_all[a:b], sev_all[a:b]
        unflagged = sev - (met_f[a:b] + near_severity * near_f[a:b])
        rows.append(
            {
                **label,
                "episodes": b - a,
                "beliefs": int(n.sum()),
                "p_met": met_all[a:b].sum() / n.sum(),
                "p_near": near_all[a:b].sum() / n.sum(),
                "danger": sev.sum() / n.sum(),
                "danger_lo": float(lo),
                "danger_hi": float(hi),
                "danger_unflagged": unflagged.sum() / n.sum(),
                "within_r_max": bool(hi <= r_max),
            }
        )
    return pd.DataFrame(rows)


def danger_horizon(table: pd.DataFrame) -> pd.DataFrame:
    """Per navigation cell: the largest age up to which the danger's upper CI stays within R_max
    at every age (ages counted from 0; -1 if even age 0 fails), and the largest age seen."""
    keys = danger_keys(table)
    rows = []
    for cell, g in table.groupby(keys, sort=True):
        g = g.sort_values("age")
        last = -1
        for _, r in g.iterrows():
            if int(r.age) != last + 1 or not r.within_r_max:
                break
            last = int(r.age)
        cell = cell if isinstance(cell, tuple) else (cell,)
        rows.append(
            {
                **dict(zip(keys, cell, strict=True)),
                "danger_trust_age": last,
                "ages_seen": int(g["age"].max()),
            }
        )
    return pd.DataFrame(rows)


def danger_markdown(table: pd.DataFrame, horizons: pd.DataFrame, r_max: float) -> str:
    """The danger section: risk per age and the age up to which it stays within R_max."""
    out = io.StringIO()
    out.write("## Danger in the loop: acting on a belief of age a\n\n")
    out.write(
        "From navigation runs: every belief handed to the controller (age 0: the x-agent is in "
        "sight; age a: last seen a steps ago) is checked after the move against the true "
        "x-agent. Danger = P(met: same cell or swap) x 1 + P(ended next to it) x the near "
        "severity; *unflagged* counts only what the belief gave less than `risk.flag_prob`. "
        f"Intervals: 95% bootstrap over episodes; R_max = {r_max}. A danger of 0 [0, 0] means "
        "no belief of that age met the x-agent or ended next to it: with n beliefs the 95% "
        "upper bound of that chance is about 3/n (the rule of three), so a few dozen beliefs "
        "say little.\n\n"
    )
    keys = [k for k in horizons.columns if k not in ("danger_trust_age", "ages_seen")]
    rows = [
        [*[r[k] for k in keys], int(r.danger_trust_age), int(r.ages_seen)]
        for _, r in horizons.iterrows()
    ]
    out.write(markdown_table([*keys, "danger within R_max up to age", "ages seen"], rows))
    out.write("\n")
    show = table[table["age"] <= 10]
    rows = [
        [
            *[r[k] for k in keys],
            int(r.age),
            int(r.beliefs),
            f"{r.danger:.4f} [{r.danger_lo:.4f}, {r.danger_hi:.4f}]",
            f"{r.danger_unflagged:.4f}",
            f"{r.p_met:.4f}",
        ]
        for _, r in show.iterrows()
    ]
    out.write(markdown_table([*keys, "age", "beliefs", "danger", "unflagged", "P(met)"], rows))
    out.write("\nAll ages are in `danger.csv`.\n\n")
    return out.getvalue()


CLAIM_DANGER = (
    "about seven steps, read as danger in the loop: acting on the estimate stays within R_max"
)


def bound_by_config(ages: pd.DataFrame) -> str | None:
    """Why the danger reading of the seven steps cannot fail on these navigation cells, or None.

    ``ages``: one row per cell with ``danger_trust_age`` and ``ages_seen`` (and ``trust_horizon``
    where recorded; :func:`sabench.report.coverage.danger_horizon`). The trust age measures the
    estimate only where the danger failed at the next age. Where it held at every age acted on
    (at most the configured ``trust_horizon``) in every cell, the age read is the configuration's
    and any estimator would pass: at r = 3 a hidden x-agent cannot reach the o-agent in a step.
    """
    if ages.empty or (ages["danger_trust_age"] < ages["ages_seen"]).any():
        return None
    text = (
        f"the danger stayed within R_max at every age acted on in all {len(ages)} cells (oldest "
        f"age acted on: {scorecard.values_label(ages['ages_seen'])}"
    )
    if "trust_horizon" in ages:
        config = int((ages["ages_seen"] == ages["trust_horizon"]).sum())
        text += f", the configured trust_horizon in {config} of them"
    return text + "): the age read is the configuration's, no danger tally could fail the claim"


def danger_claim(ages: pd.DataFrame, source: str = "") -> list[scorecard.Check]:
    """The paper's seven steps under the danger reading, over the navigation cells with the GRU:
    the largest age up to which the danger's upper 95% bound stays within R_max, in the worst
    cell (a lower bound where it holds at every age the run acted on, up to ``trust_horizon``)."""
    paper, tolerance = scorecard.PAPER_HORIZON, scorecard.HORIZON_TOLERANCE
    rows = ages[ages["estimator"] == "gru"] if "estimator" in ages else ages.iloc[0:0]
    if rows.empty:
        return [scorecard.not_measured(CLAIM_DANGER, "no navigation run with the GRU")]
    criterion = (
        f"danger within R_max up to age >= {paper - tolerance} in every cell "
        f"(a failure at an age <= {paper - 3}: not supported)"
    )
    # Cells that acted on estimates for fewer steps than the claim say nothing about it.
    reach = rows[rows["ages_seen"] >= paper - tolerance]
    if reach.empty:
        longest = int(rows["ages_seen"].max())
        return [
            scorecard.Check(
                CLAIM_DANGER,
                "gru",
                f"no run acted on estimates older than {longest} steps (trust_horizon)",
                criterion,
                "inconclusive",
                source,
            )
        ]
    rows = reach
    untested = bound_by_config(rows)
    if untested is not None:
        return [
            scorecard.Check(CLAIM_DANGER, "gru", untested, criterion, scorecard.NOT_A_TEST, source)
        ]
    worst = rows.loc[rows["danger_trust_age"].idxmin()]
    age, seen = int(worst["danger_trust_age"]), int(worst["ages_seen"])
    bound = age == seen  # held at every age acted on: the true value may be larger
    if age >= paper - tolerance:
        verdict = "supported"
    elif not bound and age + 1 <= paper - 3:  # it failed at age + 1
        verdict = "not supported"
    else:
        verdict = "inconclusive"
    measured = (
        f"within R_max up to age {age} in the worst of {len(rows)} cells (median "
        f"{rows['danger_trust_age'].median():g}); "
        + ("it held at every age acted on there" if bound else f"ages acted on 0..{seen}")
    )
    return [scorecard.Check(CLAIM_DANGER, "gru", measured, criterion, verdict, source)]


def meta_alpha(jobs: list[Job]) -> float:
    """``conformal.alpha`` of the first job that records it (0.1 if none does)."""
    for job in jobs:
        if job.path is None:
            continue
        cfg = json.loads((job.path / "metadata.json").read_text()).get("config", {})
        if "conformal" in cfg:
            return float(cfg["conformal"].get("alpha", 0.1))
    return 0.1


def danger_section(jobs: list[Job], out_dir: Path, seed: int) -> tuple[str, pd.DataFrame]:
    """Write ``danger.csv`` and ``danger_horizons.csv``; return the Markdown ('' if no data) and
    the ages up to which danger stays within R_max."""
    done = [j for j in jobs if j.status == "complete"]
    frames = [load_with_settings(done, name) for name in ("danger.csv", "danger.csv.xz")]
    danger = pd.concat([f for f in frames if not f.empty] or [pd.DataFrame()], ignore_index=True)
    if danger.empty:
        return "", pd.DataFrame()
    first = done[0].path
    cfg = json.loads((first / "metadata.json").read_text()).get("config", {}) if first else {}
    risk = cfg.get("risk", {})
    near = float(risk.get("severities", [0.0, 0.5, 1.0])[1])
    r_max = float(risk.get("threshold", 0.3))
    table = danger_table(danger, near, r_max, seed)
    ages = danger_horizon(table)
    out_dir.mkdir(parents=True, exist_ok=True)
    for name, frame in (("danger.csv", table), ("danger_horizons.csv", ages)):
        buf = io.StringIO()
        frame.to_csv(buf, index=False, float_format="%.6g")
        atomic_write_text(out_dir / name, buf.getvalue())
    return danger_markdown(table, ages, r_max), ages


#: Keys of ``coverage_inloop.csv`` that its own columns already name.
_INLOOP_OWN = frozenset({"estimator.name", "conformal.method", "conformal.alpha"})


def inloop_coverage(jobs: list[Job]) -> pd.DataFrame:
    """Every complete navigation job's ``coverage_inloop.csv``, with the config keys that vary
    between those jobs as columns (size and radius too: the file has no column of them)."""
    done = [
        j
        for j in jobs
        if j.status == "complete" and j.path and (j.path / "coverage_inloop.csv").exists()
    ]
    table = load(done, "coverage_inloop.csv")
    if table.empty:
        return table
    configs = {j.name: job_config(j) for j in done}
    keys = [
        k
        for k in varying_keys(configs.values())
        if k not in NEUTRAL_KEYS and k not in _INLOOP_OWN and not k.startswith("hydra")
    ]
    for key in keys:
        shown = {name: setting_text(c.get(key, "-")) for name, c in configs.items()}
        table[key] = table["job"].map(shown)
    return table


def inloop_coverage_section(jobs: list[Job], out_dir: Path) -> str:
    """In-loop coverage of the regions handed to the controller, per age, beside the offline
    coverage of the same estimator and method at the same horizon (``horizons.csv`` of the
    source's horizon jobs, where one job per estimator says it). Writes the report's
    ``coverage_inloop.csv``; returns the Markdown ('' if no navigation job wrote the file)."""
    table = inloop_coverage(jobs)
    if table.empty:
        return ""
    out_dir.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    table.drop(columns=["job"]).to_csv(buf, index=False, float_format="%.6g")
    atomic_write_text(out_dir / "coverage_inloop.csv", buf.getvalue())
    offline: dict[tuple[str, str, int], str] = {}
    _, cov = split_methods(load_with_settings(horizon_jobs(jobs), "horizons.csv"))
    if not cov.empty:
        for (est, method, h), g in cov.groupby(["estimator", "method", "horizon"]):
            if len(g) == 1:  # one horizon job of that estimator: nothing to choose between
                r = g.iloc[0]
                offline[(str(est), str(method), int(h))] = (
                    f"{r.coverage:.3f} [{r.coverage_lo:.3f}, {r.coverage_hi:.3f}]"
                )
    keys = [c for c in table.columns if "." in c or c in ("size", "radius")]
    nxt = table[(table["target"] == "next") & (table["age"] <= 10)]
    rows = []
    for _, r in nxt.sort_values([*keys, "estimator", "method", "age"]).iterrows():
        rows.append(
            [
                *[r[k] for k in keys],
                r.estimator,
                r.method,
                f"{r.alpha:g}",
                int(r.age),
                int(r.n),
                f"{r.coverage:.3f} [{r.coverage_lo:.3f}, {r.coverage_hi:.3f}]",
                offline.get((str(r.estimator), str(r.method), int(r.age) + 1), "–"),
            ]
        )
    out = io.StringIO()
    out.write("### Calibrated regions in the loop: coverage per age\n\n")
    out.write(
        "From navigation runs with `controller.belief=region`: every next-cell region handed to "
        "the controller (age a: the belief rests on a sighting a steps old, 0 while in sight; "
        "the region is a + 1 steps after that sighting) against the x-agent's true cell after "
        "the move, read by the runner. Regions are the conservative ones (u = 0), calibrated "
        "per (horizon, track-length bin) on anchors drawn as the loop draws them "
        '(docs/model.md, "Prediction regions"). Interval: 95%, a bootstrap over episodes plus '
        "the calibration draw (its Beta law). Beside it, where the source has one horizon job "
        "of the estimator, its offline coverage at horizon a + 1 (randomized regions, anchors "
        "after the study's `min_history` sightings). `now` regions (where a hidden x-agent is "
        "at the step decided) and every age are in `coverage_inloop.csv`.\n\n"
    )
    head = [*keys, "estimator", "method", "alpha", "age", "n", "in the loop", "offline (h = a + 1)"]
    out.write(markdown_table(head, rows))
    out.write("\n")
    return out.getvalue()
