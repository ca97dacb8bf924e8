"""The estimator tables: accuracy and risk per horizon, trust horizons, paired comparisons.

Reads what ``task=horizon`` jobs wrote (``horizons.csv``, ``horizon_episodes.csv``) and what
navigation jobs with a live estimator wrote (``inloop.csv``). Nothing is re-simulated.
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

from sabench.io import atomic_write_bytes
from sabench.report import drawer
from sabench.report.collect import Job, add_settings, read_tables, varying_settings
from sabench.report.render import markdown_table
from sabench.risk import trust_horizon

#: Columns that tell horizon jobs apart besides the estimator, when they vary.
SPLIT_KEYS: tuple[str, ...] = (
    "size",
    "obstacle_density",
    "epsilon",
    "xagent_policy",
    "update_every",
)
#: Thresholds used when the jobs' configs do not say.
DEFAULT_THRESHOLDS: tuple[float, ...] = (0.1, 0.2, 0.3, 0.5)


def _kind(job: Job) -> str:
    if job.path is None:
        return "?"
    if (job.path / "horizons.csv").exists():
        return "horizon"
    return "navigate"


def horizon_jobs(jobs: list[Job]) -> list[Job]:
    """The complete jobs of ``task=horizon``."""
    return [j for j in jobs if j.status == "complete" and _kind(j) == "horizon"]


def load(jobs: list[Job], name: str) -> pd.DataFrame:
    """``name`` of every job that has it, concatenated with a ``job`` column (the files read
    side by side: :func:`sabench.report.collect.read_tables`)."""
    found = [j for j in jobs if j.path is not None and (j.path / name).exists()]
    frames = read_tables([j.path / name for j in found if j.path is not None])
    for job, table in zip(found, frames, strict=True):
        table.insert(0, "job", job.name)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def thresholds_of(jobs: list[Job]) -> tuple[list[float], float]:
    """The report thresholds and ``R_max`` from the jobs' resolved configs."""
    for job in jobs:
        if job.path is None:
            continue
        cfg = json.loads((job.path / "metadata.json").read_text()).get("config", {})
        risk = cfg.get("risk", {})
        if risk:
            values = sorted(
                {*map(float, risk.get("thresholds", DEFAULT_THRESHOLDS)), float(risk["threshold"])}
            )
            return values, float(risk["threshold"])
    return list(DEFAULT_THRESHOLDS), 0.3


def _label(keys: list[str], row: pd.Series | dict[str, object]) -> str:
    return ", ".join(str(row[k]) if k == "estimator" else f"{k}={row[k]}" for k in keys)


def split_keys(table: pd.DataFrame) -> list[str]:
    """``estimator`` plus the split keys and swept config keys (dotted) that vary."""
    keys = [k for k in SPLIT_KEYS if k in table and table[k].nunique() > 1]
    keys += [k for k in table.columns if "." in k and table[k].nunique() > 1]
    return ["estimator", *keys]


def load_with_settings(jobs: list[Job], name: str) -> pd.DataFrame:
    """:func:`load` plus the config keys that vary between the horizon jobs, as columns."""
    return add_settings(load(jobs, name), varying_settings(jobs))


def trust_table(table: pd.DataFrame, thresholds: list[float]) -> pd.DataFrame:
    """h* per estimator and threshold, from the risk point estimate and from its upper bound."""
    keys = split_keys(table)
    rows = []
    for cell, group in table.groupby(keys, sort=True):
        group = group.sort_values("horizon")
        base = dict(zip(keys, cell if isinstance(cell, tuple) else (cell,), strict=True))
        for threshold in thresholds:
            rows.append(
                {
                    **base,
                    "threshold": threshold,
                    "trust_horizon": trust_horizon(group["risk"].tolist(), threshold),
                    "trust_horizon_upper_ci": trust_horizon(group["risk_hi"].tolist(), threshold),
                    "horizons": int(group["horizon"].max()),
                }
            )
    return pd.DataFrame(rows)


def paired(episodes: pd.DataFrame, seed: int, n_boot: int = 2000) -> pd.DataFrame:
    """Cell accuracy of ``gru`` minus each other estimator on the same held-out trajectories.

    Trajectories are matched on ``(episode, horizon)`` and on every setting that is not the
    estimator's own (``size``, ``seed``, ``env.*``, ...), so both sides saw the very same
    trajectories. Per horizon the difference of pooled accuracies, with a bootstrap CI that
    resamples trajectories.
    """
    if episodes.empty or "gru" not in set(episodes["estimator"]):
        return pd.DataFrame()
    world = [
        c
        for c in episodes.columns
        if c in SPLIT_KEYS or ("." in c and not c.startswith("estimator."))
    ]
    # update_every is shared by the estimators of a sweep over it: the GRU refreshed every n
    # steps is paired with the others refreshed every n steps, on the same trajectories.
    if "update_every" in episodes.columns and "update_every" not in world:
        world.append("update_every")
    own = [
        c
        for c in episodes.columns
        if c.startswith("estimator.") and c not in world and episodes[c].nunique() > 1
    ]
    rng = np.random.default_rng(seed)
    rows = []
    a_all = episodes[episodes["estimator"] == "gru"]
    others = episodes[episodes["estimator"] != "gru"]
    for (name, *variant), b in others.groupby(["estimator", *own], sort=True):
        label = name + "".join(f", {k}={v}" for k, v in zip(own, variant, strict=True) if v != "-")
        both = a_all.merge(b, on=[*world, "episode", "horizon"], suffixes=("_a", "_b"))
        for cell, g in both.groupby([*world, "horizon"], sort=True):
            cell = cell if isinstance(cell, tuple) else (cell,)
            ha, hb, n = (g[c].to_numpy(float) for c in ("cell_hits_a", "cell_hits_b", "n_a"))
            if not np.array_equal(n, g["n_b"].to_numpy(float)):
                raise ValueError("paired trajectories were scored at different steps")
            diff = (ha.sum() - hb.sum()) / n.sum()
            idx = rng.integers(0, len(g), size=(n_boot, len(g)))
            boots = (ha[idx].sum(1) - hb[idx].sum(1)) / n[idx].sum(1)
            lo, hi = np.quantile(boots, [0.025, 0.975])
            rows.append(
                {
                    "estimator": "gru",
                    "versus": label,
                    **dict(zip([*world, "horizon"], cell, strict=True)),
                    "trajectories": len(g),
                    "cell_accuracy_gru": ha.sum() / n.sum(),
                    "cell_accuracy_other": hb.sum() / n.sum(),
                    "difference": diff,
                    "difference_lo": lo,
                    "difference_hi": hi,
                }
            )
    return pd.DataFrame(rows)


def _png(fig: plt.Figure, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def figures(table: pd.DataFrame, r_max: float, out_dir: Path) -> list[str]:
    """Fig. 6a (accuracy vs horizon) and 6b (risk vs horizon, with R_max) as PNGs; their names."""
    _draw_figures(table, r_max, out_dir)
    return ["fig_accuracy.png", "fig_risk.png"]


@drawer.background
def _draw_figures(table: pd.DataFrame, r_max: float, out_dir: Path) -> None:
    keys = split_keys(table)
    groups = list(table.groupby(keys, sort=True))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharex=True)
    for cell, g in groups:
        g = g.sort_values("horizon")
        label = _label(
            keys, dict(zip(keys, cell if isinstance(cell, tuple) else (cell,), strict=True))
        )
        for ax, col in zip(axes, ("cell_accuracy", "action_accuracy"), strict=True):
            (line,) = ax.plot(g["horizon"], g[col], marker="o", label=label)
            ax.fill_between(
                g["horizon"], g[f"{col}_lo"], g[f"{col}_hi"], color=line.get_color(), alpha=0.15
            )
    for ax, title in zip(axes, ("predicted cell right", "predicted move right"), strict=True):
        ax.set_xlabel("horizon h (steps after the last observation)")
        ax.set_ylabel("accuracy (fraction of held-out samples)")
        ax.set_title(f"Estimator accuracy: {title}")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    _png(fig, out_dir / "fig_accuracy.png")
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for cell, g in groups:
        g = g.sort_values("horizon")
        label = _label(
            keys, dict(zip(keys, cell if isinstance(cell, tuple) else (cell,), strict=True))
        )
        (line,) = ax.plot(g["horizon"], g["risk"], marker="o", label=label)
        ax.fill_between(
            g["horizon"], g["risk_lo"], g["risk_hi"], color=line.get_color(), alpha=0.15
        )
    ax.axhline(r_max, color="black", linestyle="--", label=f"threshold R_max = {r_max}")
    ax.set_xlabel("horizon h (steps after the last observation)")
    ax.set_ylabel("risk R(h) = sum P(E) S(E) (severity, 0..1)")
    ax.set_title("Risk of acting on the estimate")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    _png(fig, out_dir / "fig_risk.png")


def _ci(row: pd.Series, col: str, digits: int = 3) -> str:
    return f"{row[col]:.{digits}f} [{row[f'{col}_lo']:.{digits}f}, {row[f'{col}_hi']:.{digits}f}]"


def horizon_markdown(
    table: pd.DataFrame,
    trust: pd.DataFrame,
    pairs: pd.DataFrame,
    severities: list[float],
    near: int,
    r_max: float,
    figs: list[str],
) -> str:
    """The estimator section of the report."""
    keys = split_keys(table)
    out = io.StringIO()
    out.write("## Estimators: accuracy and risk per horizon (task=horizon)\n\n")
    out.write(
        "Every estimator is scored on the same held-out x-agent trajectories (the test split of "
        "the master seed). At each scored step the estimator has seen the x-agent so far and "
        "predicts horizons h = 1..H; the mode of its cell distribution is compared with the true "
        "cell, the argmax of its move distribution with the true move. Intervals are 95% "
        "bootstrap CIs over trajectories.\n\n"
        f"**Risk** R(h) = sum_i P(E_i) * S(E_i) (paper eq. 14) over the events *hit* (predicted "
        f"cell right, severity {severities[0]}), *near* (Manhattan distance <= {near}, severity "
        f"{severities[1]}) and *miss* (farther, severity {severities[2]}). The **trust horizon** "
        f"h* is the last h with R(h') <= R_max for every h' <= h; R_max = {r_max} in the runs, "
        "and h* is shown for several thresholds so that no conclusion hangs on one value "
        "(`trust_horizon_upper_ci` uses the CI's upper bound instead of the point estimate).\n\n"
    )
    for fig in figs:
        out.write(f"![{fig}]({fig})\n\n")
    names = [
        _label(keys, dict(zip(keys, c if isinstance(c, tuple) else (c,), strict=True)))
        for c, _ in table.groupby(keys, sort=True)
    ]
    for title, col in (
        ("Cell accuracy", "cell_accuracy"),
        ("Move accuracy", "action_accuracy"),
        ("Risk", "risk"),
        ("Manhattan error (cells)", "manhattan_error"),
    ):
        out.write(f"### {title} vs horizon\n\n")
        rows = []
        for h, g in table.groupby("horizon", sort=True):
            by = {_label(keys, r): _ci(r, col) for _, r in g.iterrows()}
            rows.append([int(h), *[by.get(n, "–") for n in names]])
        out.write(markdown_table(["h", *names], rows))
        out.write("\n")
    out.write("### Trust horizon h* per threshold\n\n")
    th = sorted(trust["threshold"].unique())
    rows = []
    for cell, g in trust.groupby(keys, sort=True):
        name = _label(
            keys, dict(zip(keys, cell if isinstance(cell, tuple) else (cell,), strict=True))
        )
        by = g.set_index("threshold")
        rows.append(
            [
                name,
                *[
                    f"{by.loc[t, 'trust_horizon']:.0f} ({by.loc[t, 'trust_horizon_upper_ci']:.0f})"
                    for t in th
                ],
            ]
        )
    out.write(markdown_table(["estimator", *[f"R_max = {t:g}" for t in th]], rows))
    out.write("\nEach cell: h* from the risk estimate (h* from its upper CI bound).\n\n")
    cost = table.groupby(keys, sort=True)[["rollout_cpu_us", "observe_cpu_us", "memory_kb"]].first()
    out.write("### Cost of each estimator\n\n")
    rows = [
        [
            _label(keys, dict(zip(keys, c if isinstance(c, tuple) else (c,), strict=True))),
            f"{r.rollout_cpu_us:.1f}",
            f"{r.observe_cpu_us:.1f}",
            f"{r.memory_kb:.1f}",
        ]
        for c, r in cost.iterrows()
    ]
    out.write(
        markdown_table(
            ["estimator", "rollout of H horizons (CPU µs)", "observe (CPU µs)", "state (KiB)"], rows
        )
    )
    out.write("\n")
    if not pairs.empty:
        out.write(
            "### Paired: GRU minus each other estimator, cell accuracy, same trajectories\n\n"
        )
        rows = [
            [
                r.versus,
                int(r.horizon),
                f"{r.cell_accuracy_gru:.3f}",
                f"{r.cell_accuracy_other:.3f}",
                _ci(r, "difference"),
            ]
            for _, r in pairs.iterrows()
            if int(r.horizon) in (1, 2, 3, 5, 7, 10)
        ]
        out.write(markdown_table(["versus", "h", "gru", "other", "difference [95% CI]"], rows))
        out.write("\nAll horizons are in `paired_estimators.csv`.\n\n")
    return out.getvalue()


def inloop_markdown(inloop: pd.DataFrame) -> str:
    """In-loop accuracy of the estimating branch against steps since the x-agent was seen."""
    keys = ["estimator", "controller", "size", "radius"]
    g = inloop.groupby([*keys, "since_seen"], sort=True)[["checks", "hits"]].sum().reset_index()
    g["cell_accuracy"] = g["hits"] / g["checks"]
    out = io.StringIO()
    out.write("## In the loop: estimate accuracy vs steps since the x-agent was last seen\n\n")
    out.write(
        "From navigation runs: in every step of the estimating branch, the mode of the belief "
        "handed to the controller against the x-agent's true cell (read by the runner after the "
        "decision).\n\n"
    )
    rows = [
        [*[r[k] for k in keys], int(r.since_seen), int(r.checks), f"{r.cell_accuracy:.3f}"]
        for _, r in g.iterrows()
    ]
    out.write(markdown_table([*keys, "steps since seen", "checks", "cell accuracy"], rows))
    out.write("\n")
    return out.getvalue()
