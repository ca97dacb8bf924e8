"""The analogues of the paper's Fig. 4 (size x radius) and Fig. 5 (size, against the shortest path).

Both read the episodes table of one source (:func:`sabench.report.collect.load_episodes`) and the
jobs' own figures from their metadata.json (:func:`job_figures`); nothing is re-simulated.

Which figure a source gets follows from its shape: two or more sizes and two or more radii give
the Fig. 4 analogue (one heatmap page per controller), two or more sizes with the shortest-path
controller beside another one give the Fig. 5 analogue.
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
from sabench.report import boot, drawer
from sabench.report.aggregate import cell_keys
from sabench.report.collect import Job
from sabench.report.render import markdown_table

#: Figures of a Fig. 4 cell: (column, label, how it is aggregated).
FIG4_FIGURES: tuple[tuple[str, str, str], ...] = (
    ("time_to_destination", "time to destination (steps)", "mean over successful episodes"),
    ("collisions_total", "total collisions", "sum over the cell's episodes (all kinds)"),
    ("memory_percent_psutil", "memory, psutil (% of RAM)", "Process.memory_percent at job end"),
    ("cpu_percent_psutil", "CPU, psutil (% of a core)", "Process.cpu_percent over the job"),
    ("decision_cpu_us_per_step", "decision CPU (µs/step)", "o-agent thread CPU / steps"),
    ("decision_mem_kb", "decision memory (KiB)", "o-agent's own state, mean over episodes"),
)
#: Baseline of the Fig. 5 ratio.
SHORTEST = "dijkstra"


def job_figures(jobs: list[Job]) -> pd.DataFrame:
    """Each complete job's whole-job psutil figures from metadata.json, one row per job."""
    rows = []
    for job in jobs:
        if job.status != "complete" or job.path is None:
            continue
        meta = json.loads((job.path / "metadata.json").read_text())
        figures = meta.get("job") or {}
        rows.append(
            {
                "job": job.name,
                "cpu_percent_psutil": figures.get("cpu_percent_psutil", np.nan),
                "memory_percent_psutil": figures.get("memory_percent_psutil", np.nan),
                "job_wall_s": figures.get("wall_s", np.nan),
                "job_process_cpu_s": figures.get("process_cpu_s", np.nan),
            }
        )
    return pd.DataFrame(rows, columns=["job", *(r for r in rows[0] if r != "job")] if rows else [])


#: The axes of the figures; any other key that varies in a source would be pooled.
FIGURE_AXES: tuple[str, ...] = ("controller", "size", "radius")


def other_keys(episodes: pd.DataFrame) -> list[str]:
    """Keys that split cells besides controller, size and radius (a second estimator, a swept
    ``env.n_xagents``...). The figures and the scorecard take only sources without any: they
    would otherwise average, and pair, episodes of different settings."""
    return [k for k in cell_keys(episodes) if k not in FIGURE_AXES and episodes[k].nunique() > 1]


def is_fig4(episodes: pd.DataFrame, other: list[str] | None = None) -> bool:
    """Whether a source has the Fig. 4 shape (several sizes and several radii, nothing else;
    ``other``: its :func:`other_keys`, where known)."""
    if episodes.empty or (other_keys(episodes) if other is None else other):
        return False
    return episodes["size"].nunique() > 1 and episodes["radius"].nunique() > 1


def is_fig5(episodes: pd.DataFrame, other: list[str] | None = None) -> bool:
    """Whether a source has the Fig. 5 shape (several sizes, the shortest path and another;
    ``other``: its :func:`other_keys`, where known)."""
    if episodes.empty or (other_keys(episodes) if other is None else other):
        return False
    if episodes["size"].nunique() < 2:
        return False
    controllers = set(episodes["controller"])
    return SHORTEST in controllers and len(controllers) > 1


def fig4_cells(episodes: pd.DataFrame, figures: pd.DataFrame) -> pd.DataFrame:
    """One row per (controller, size, radius): the figures of :data:`FIG4_FIGURES`.

    The psutil figures are whole-job readings (a job is one cell); several jobs of one cell are
    averaged.
    """
    frame = episodes.assign(time=episodes["steps"].where(episodes["success"].astype(bool)))
    keys = ["controller", "size", "radius"]
    grouped = frame.groupby(keys, sort=True)
    cells = pd.DataFrame(
        {
            "episodes": grouped.size(),
            "time_to_destination": grouped["time"].mean(),
            "success_rate": grouped["success"].mean(),
            "collisions_total": grouped["collisions"].sum(),
            "collisions_agent_total": grouped["collisions_agent"].sum(),
            "decision_cpu_us_per_step": grouped["decision_cpu_s"].sum()
            / grouped["steps"].sum()
            * 1e6,
            "decision_mem_kb": grouped["decision_mem_kb"].mean(),
        }
    ).reset_index()
    if not figures.empty:
        per_job = frame[[*keys, "job"]].drop_duplicates().merge(figures, on="job", how="left")
        psutil_cols = ["cpu_percent_psutil", "memory_percent_psutil"]
        cells = cells.merge(per_job.groupby(keys)[psutil_cols].mean().reset_index(), on=keys)
    return cells


@drawer.background
def _heatmaps(cells: pd.DataFrame, controller: str, path: Path) -> None:
    shown = [f for f in FIG4_FIGURES if f[0] in cells]
    fig, axes = plt.subplots(2, 3, figsize=(14, 7.5), constrained_layout=True)
    for ax, (column, label, how) in zip(axes.ravel(), shown, strict=False):
        grid = cells.pivot(index="size", columns="radius", values=column)
        image = ax.imshow(grid.to_numpy(float), aspect="auto", origin="lower", cmap="viridis")
        ax.set_xticks(range(grid.shape[1]), [str(c) for c in grid.columns])
        step = max(1, grid.shape[0] // 9)
        ax.set_yticks(range(0, grid.shape[0], step), [str(i) for i in grid.index[::step]])
        ax.set_xlabel("observation radius r")
        ax.set_ylabel("grid size L")
        ax.set_title(f"{label}\n({how})", fontsize=9)
        fig.colorbar(image, ax=ax)
    for ax in axes.ravel()[len(shown) :]:
        ax.axis("off")
    fig.suptitle(f"Fig. 4 analogue: {controller}")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80, metadata={"Software": None})
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def _pivot(cells: pd.DataFrame, column: str, sizes: list[int], radii: list[int]) -> pd.DataFrame:
    """Size x radius of one figure; a cell without a complete job is NaN."""
    grid = cells.pivot(index="size", columns="radius", values=column)
    return grid.reindex(index=sizes, columns=radii)


def _pivot_markdown(grid: pd.DataFrame, digits: str = "{:.1f}") -> str:
    header = ["L \\ r", *[str(c) for c in grid.columns]]
    rows = [
        [str(size), *["no result" if np.isnan(v) else digits.format(v) for v in row]]
        for size, row in grid.iterrows()
    ]
    return markdown_table(header, rows)


def radius_trend(cells: pd.DataFrame) -> pd.DataFrame:
    """Per controller and figure: the mean over sizes at each radius, relative to radius min.

    This is the table that tells which figure carries a radius trend.
    """
    rows = []
    for controller, group in cells.groupby("controller", sort=True):
        for column, label, _ in FIG4_FIGURES:
            if column not in group:
                continue
            by_radius = group.groupby("radius")[column].mean()
            first = by_radius.iloc[0]
            row: dict[str, object] = {"controller": controller, "figure": label}
            for radius, value in by_radius.items():
                row[f"r={radius}"] = value / first if first else np.nan
            rows.append(row)
    return pd.DataFrame(rows)


def fig4_section(
    episodes: pd.DataFrame, jobs: list[Job], out_dir: Path, prefix: str
) -> tuple[str, pd.DataFrame]:
    """Write ``fig4_cells.csv``, ``fig4_radius_trend.csv`` and ``fig4_<controller>.png``.

    Returns:
        The Markdown section (image links prefixed by ``prefix``) and the cell table.
    """
    cells = fig4_cells(episodes, job_figures(jobs))
    out_dir.mkdir(parents=True, exist_ok=True)
    _write_csv(out_dir / "fig4_cells.csv", cells)
    trend = radius_trend(cells)
    _write_csv(out_dir / "fig4_radius_trend.csv", trend)
    out = io.StringIO()
    out.write("## Fig. 4 analogue: size x observation radius\n\n")
    n = int(cells["episodes"].max())
    out.write(
        f"Each cell is one job of {n} paired episodes: episode i is the same world in every cell "
        "of a size. Collisions are totals over the cell's episodes (all kinds: x-agents, "
        "obstacles, walls), as the paper counts them out of 500 runs.\n\n"
        "**Two kinds of resource figure.** The paper's *normalised* figures are psutil readings of "
        "the whole process: `memory_percent` (resident memory as a share of this machine's RAM) at "
        "the end of the job and `cpu_percent` over the whole job (100 = one core). psutil's "
        "`cpu_percent` moves in 10 ms clock ticks, so per-episode readings (episodes last "
        "milliseconds) are noise; here it is one reading per job, over the job's whole run "
        "(seconds). Both are dominated by the Python process itself (interpreter, torch, numpy) "
        "and by the job running flat out on one core; and since a worker process runs many jobs "
        "one after another (the radius innermost), its resident memory also holds what earlier "
        "jobs left in the process's caches. The o-agent's *own* figures are its decision "
        "CPU (thread CPU of its decisions, apart from simulating the world) per step and the "
        "memory its components hold. The table below shows which figure carries a radius trend: "
        "each figure's mean over sizes at each radius, relative to the smallest radius.\n\n"
    )
    radius_cols = [c for c in trend.columns if c.startswith("r=")]
    out.write(
        markdown_table(
            ["controller", "figure", *radius_cols],
            [
                [r["controller"], r["figure"], *[f"{r[c]:.3f}" for c in radius_cols]]
                for _, r in trend.iterrows()
            ],
        )
    )
    out.write("\n")
    # Every cell of the sweep, so one whose job failed shows as such rather than vanishing.
    sizes = sorted(
        {int(v) for v in episodes["size"]}
        | {int(j.config.get("size", 0)) for j in jobs if j.config.get("size")}
    )
    radii = sorted({int(v) for v in episodes["radius"]})
    for controller, group in cells.groupby("controller", sort=True):
        name = f"fig4_{controller}.png"
        _heatmaps(group, str(controller), out_dir / name)
        pivots = []
        for column, label, how in FIG4_FIGURES:
            if column in group:
                grid = _pivot(group, column, sizes, radii)
                pivots.append(grid.reset_index().assign(figure=label, aggregation=how))
        _write_csv(out_dir / f"fig4_{controller}_pivots.csv", pd.concat(pivots))
        out.write(f"### {controller}\n\n![Fig. 4 analogue, {controller}]({prefix}{name})\n\n")
        for column, title, digits in (
            (
                "time_to_destination",
                "Time to destination (steps, mean over successful episodes)",
                "{:.1f}",
            ),
            ("collisions_total", f"Total collisions out of {n} runs", "{:.0f}"),
            ("decision_cpu_us_per_step", "Decision CPU (µs per step)", "{:.1f}"),
        ):
            out.write(f"{title}, {controller}:\n\n")
            out.write(_pivot_markdown(_pivot(group, column, sizes, radii), digits))
            out.write("\n")
    out.write(
        "*no result*: the cell's job did not complete (see the jobs not complete above). All six "
        f"figures as size x radius pivots: `{prefix}fig4_<controller>_pivots.csv`; every cell in "
        f"long form: `{prefix}fig4_cells.csv`.\n\n"
    )
    return out.getvalue(), cells


def fig5_table(episodes: pd.DataFrame, seed: int = 0, n_boot: int = 2000) -> pd.DataFrame:
    """Per (radius, size, controller): mean time to destination with CI and the paired ratio.

    The ratio is mean(t) / mean(t_shortest) over the pairs (same seed and episode) in which both
    reached the goal, with a bootstrap CI that resamples pairs.
    """
    frame = episodes.assign(time=episodes["steps"].where(episodes["success"].astype(bool)))
    keys = ["radius", "size", "seed", "episode"]
    base = frame[frame["controller"] == SHORTEST][[*keys, "time", "map_id"]]
    rows = []
    times = []
    for (controller, radius, size), group in frame.groupby(
        ["controller", "radius", "size"], sort=True
    ):
        t = group["time"].to_numpy(float)
        times.append(t)
        row = {
            "controller": controller,
            "radius": radius,
            "size": size,
            "episodes": len(group),
            "success_rate": float(group["success"].mean()),
            "time_mean": float(np.nanmean(t)) if np.isfinite(t).any() else np.nan,
            "time_lo": np.nan,
            "time_hi": np.nan,
        }
        both = group[[*keys, "time", "map_id"]].merge(base, on=keys, suffixes=("", "_base"))
        if not (both["map_id"] == both["map_id_base"]).all():
            raise ValueError("paired episodes with different worlds: the pairing is broken")
        both = both.dropna(subset=["time", "time_base"])
        if not both.empty:
            a, b = both["time"].to_numpy(float), both["time_base"].to_numpy(float)
            # One resample of the pairs for both sums (sabench.report.boot).
            sums = boot.shared_sums(np.column_stack([a, b]), seed, n_boot)
            row["ratio"] = float(a.mean() / b.mean())
            lo, hi = boot.percentiles(sums[:, 0] / sums[:, 1])[:, 0]
            row["ratio_lo"], row["ratio_hi"] = float(lo), float(hi)
            row["pairs"] = int(a.size)
        rows.append(row)
    for row, (lo, hi) in zip(rows, boot.intervals(times, seed, n_boot), strict=True):
        row["time_lo"], row["time_hi"] = lo, hi
    return pd.DataFrame(rows)


@drawer.background
def _fig5_plot(table: pd.DataFrame, path: Path) -> None:
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4.5), constrained_layout=True)
    for (controller, radius), group in table.groupby(["controller", "radius"], sort=True):
        label = f"{controller}" + (f" (r={radius})" if table["radius"].nunique() > 1 else "")
        (line,) = left.plot(group["size"], group["time_mean"], marker="o", ms=3, label=label)
        color = line.get_color()
        left.fill_between(group["size"], group["time_lo"], group["time_hi"], alpha=0.2, color=color)
        if controller != SHORTEST and "ratio" in group:
            right.plot(group["size"], group["ratio"], marker="o", ms=3, label=label, color=color)
            right.fill_between(
                group["size"], group["ratio_lo"], group["ratio_hi"], alpha=0.2, color=color
            )
    left.set_xlabel("grid size L")
    left.set_ylabel("time to destination (steps)")
    left.set_title("mean with 95% bootstrap CI")
    left.legend()
    right.axhline(1.0, color="k", lw=0.8, ls="--")
    right.set_xlabel("grid size L")
    right.set_ylabel(f"time / time of {SHORTEST} (paired)")
    right.set_title("ratio to the shortest path, 95% bootstrap CI")
    right.legend()
    fig.suptitle("Fig. 5 analogue")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80, metadata={"Software": None})
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def fig5_section(
    episodes: pd.DataFrame, out_dir: Path, prefix: str, seed: int = 0, n_boot: int = 2000
) -> tuple[str, pd.DataFrame]:
    """Write ``fig5.csv`` and ``fig5.png``; return the Markdown section and the table."""
    table = fig5_table(episodes, seed=seed, n_boot=n_boot)
    out_dir.mkdir(parents=True, exist_ok=True)
    _write_csv(out_dir / "fig5.csv", table)
    _fig5_plot(table, out_dir / "fig5.png")
    out = io.StringIO()
    out.write("## Fig. 5 analogue: time to destination against size\n\n")
    out.write(
        "Every controller plays the same episodes of each size (same seed and episode index: the "
        "same world). Time to destination is the mean over successful episodes, with a 95% "
        "bootstrap CI; the ratio is mean time over mean time of the shortest path on the pairs "
        "where both succeeded, its CI resampling the pairs.\n\n"
    )
    out.write(f"![Fig. 5 analogue]({prefix}fig5.png)\n\n")
    controllers = sorted(set(table["controller"]))
    header = ["r", "L", *[f"{c}: time" for c in controllers]]
    header += [f"{c} / {SHORTEST}" for c in controllers if c != SHORTEST]
    rows = []
    for (radius, size), group in table.groupby(["radius", "size"], sort=True):
        by = group.set_index("controller")
        row: list[object] = [radius, size]
        for c in controllers:
            r = by.loc[c] if c in by.index else None
            row.append(
                "–" if r is None else f"{r.time_mean:.2f} [{r.time_lo:.2f}, {r.time_hi:.2f}]"
            )
        for c in controllers:
            if c == SHORTEST:
                continue
            r = by.loc[c] if c in by.index else None
            ok = r is not None and "ratio" in by.columns and np.isfinite(r.ratio)
            row.append(f"{r.ratio:.3f} [{r.ratio_lo:.3f}, {r.ratio_hi:.3f}]" if ok else "–")
        rows.append(row)
    out.write(markdown_table(header, rows))
    out.write(f"\nThe same with success rates and pair counts: `{prefix}fig5.csv`.\n\n")
    return out.getvalue(), table


def _write_csv(path: Path, frame: pd.DataFrame) -> None:
    buf = io.StringIO()
    frame.to_csv(buf, index=False, float_format="%.6g")
    atomic_write_text(path, buf.getvalue())
