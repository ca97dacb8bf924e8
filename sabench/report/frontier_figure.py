"""``frontier.png``: the selection episodes' frontier, the confirmed choices ringed."""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pandas as pd

from sabench.io import atomic_write_bytes


def frontier_figure(table: pd.DataFrame, chosen: pd.DataFrame, out_dir: Path) -> str:
    """Collisions against sensing cells per step (top row) and against decision CPU per step
    (bottom row), one column per size, one colour per policy family, on the selection
    episodes; a black ring marks each family's choice that the confirmation episodes
    confirmed."""
    stage = table["stage"].iloc[0]
    table = table[table["stage"] == stage]
    sizes = sorted(table["size"].unique())
    fig, axes = plt.subplots(
        2, len(sizes), figsize=(5 * len(sizes), 8), squeeze=False, layout="constrained"
    )
    families = sorted(table["family"].unique())
    colours = {f: f"C{i % 10}" for i, f in enumerate(families)}
    confirmed = set()
    if not chosen.empty and "confirmed" in chosen:
        ok = chosen[chosen["confirmed"].fillna(False).astype(bool)]
        confirmed = set(zip(ok["size"], ok["policy"], strict=True))
    for col, size in enumerate(sizes):
        g = table[table["size"] == size]
        for row, (x, xlabel) in enumerate(
            (
                ("cells_per_step", "sensing cells per step (symlog)"),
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
            ring = g[[(size, p) in confirmed for p in g["policy"]]]
            if not ring.empty:
                ax.scatter(
                    ring[x],
                    ring["collisions_agent"],
                    s=120,
                    facecolors="none",
                    edgecolors="k",
                    label="confirmed choice",
                )
            if row == 0:
                front = g[g["pareto"]].sort_values(x)
                ax.plot(front[x], front["collisions_agent"], "k--", lw=1, label="Pareto")
                ax.set_xscale("symlog", linthresh=10)
                ax.set_title(f"size {size} ({stage} episodes)")
            ax.set_xlabel(xlabel)
            ax.set_ylabel("agent collisions per episode")
            ax.grid(alpha=0.3)
    seen: dict[str, object] = {}  # one legend entry per label, over every panel
    for ax in axes[0]:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(lab, h)
    fig.legend(
        list(seen.values()),
        list(seen.keys()),
        loc="outside lower center",
        ncol=min(len(seen), 6),
        fontsize=7,
    )
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, metadata={"Software": None})
    plt.close(fig)
    atomic_write_bytes(out_dir / "frontier.png", buf.getvalue())
    return "frontier.png"
