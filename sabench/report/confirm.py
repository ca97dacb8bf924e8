"""``python -m sabench.report.confirm SWEEP_DIR``: the settings a frontier must confirm.

Reads the frontier sweep in ``SWEEP_DIR`` (its selection episodes: the smallest seed), chooses
per size ``r*`` and each adaptive family's cheapest setting as safe as the widest fixed radius
(:func:`sabench.report.frontier.selection_table`), and prints one line of Hydra overrides per
setting to run on the confirmation seed: the widest fixed radius of each size, ``r*`` and each
family's choice (``size=15 radius=3 sensing=periodic sensing.k=2``). ``make frontier`` runs each
line with ``seed=1``: the confirmation plays only what the selection chose, on other worlds.

Exit status: 0, or 2 when the sweep holds no frontier (no job, or one sensing policy only).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

from sabench.report import frontier
from sabench.report.collect import find_jobs, load_episodes
from sabench.sensing import PARAM_COLUMNS


def _value(v: object) -> str:
    if isinstance(v, float) and v.is_integer():
        return str(int(v))
    return str(v)


def overrides(episodes: pd.DataFrame) -> list[str]:
    """One override line per setting to confirm (module docstring), in size order."""
    first = int(episodes["seed"].min())
    eps = frontier._labelled(episodes[episodes["seed"] == first])
    table = frontier.frontier_table(eps, n_boot=1)
    chosen = frontier.selection_table(table)
    lines: list[str] = []
    for size, g in table.groupby("size", sort=True):
        wanted = [g["widest"].iloc[0]]
        picks = chosen[(chosen["size"] == size) & (chosen["policy"] != "")]
        wanted += [p for p in picks["policy"] if p not in wanted]
        for policy in wanted:
            row = eps[(eps["size"] == size) & (eps["policy"] == policy)].iloc[0]
            parts = [
                f"size={int(size)}",
                f"radius={int(row['radius'])}",
                f"sensing={row['sensing']}",
            ]
            for column in PARAM_COLUMNS:
                if column in row and pd.notna(row[column]):
                    parts.append(f"sensing.{column.removeprefix('sensing_')}={_value(row[column])}")
            lines.append(" ".join(parts))
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sabench.report.confirm", description=__doc__)
    parser.add_argument("sweep", type=Path, help="the frontier sweep folder (selection seed)")
    args = parser.parse_args(argv)
    episodes = load_episodes(find_jobs(args.sweep)) if args.sweep.is_dir() else pd.DataFrame()
    if episodes.empty or not frontier.is_frontier(episodes):
        print(
            f"confirm: {args.sweep} holds no frontier (jobs of several sensing policies)",
            file=sys.stderr,
        )
        return 2
    for line in overrides(episodes):
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
