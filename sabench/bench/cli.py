"""The command-line table: how long ``python -m sabench.run`` takes to answer a mistake.

A bad key or value is reported before torch, SB3, filterpy, scipy.stats or pandas is imported:
the check composes the config with Hydra and validates it first. Each
command is run as a user runs it, in a fresh process from an empty folder, and timed from
outside (interpreter start-up included) to its exit, which follows the error line at once.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence

#: (what, arguments of ``python -m sabench.run``, the exit status it must give).
CLI_CASES: tuple[tuple[str, tuple[str, ...], int], ...] = (
    ("a bad key", ("foo=1",), 2),
    ("a bad value", ("radius=-1",), 2),
    ("a bad value in a sweep's second point", ("-m", "radius=0,-1"), 2),
    ("the help", ("--help",), 0),
)
#: The floor every command pays: Python with Hydra, OmegaConf and numpy imported.
FLOOR: tuple[str, ...] = ("-c", "import hydra, omegaconf, numpy")


def _wall(args: Sequence[str], cwd: str) -> tuple[float, int]:
    t0 = time.perf_counter()
    done = subprocess.run(
        [sys.executable, *args], cwd=cwd, capture_output=True, text=True, check=False
    )
    return time.perf_counter() - t0, done.returncode


def bench_cli(runs: int = 5) -> list[list[object]]:
    """Each case's median and fastest wall time over ``runs`` runs, with the floor's.

    The cases and the floor alternate run by run, so a busy moment of the machine falls on all.

    Returns:
        Rows ``[what, command, median s, fastest s, exit status, median / floor]``, the floor
        last (ratio 1).

    Raises:
        RuntimeError: a command that exits otherwise than its case says (it measured nothing).
    """
    walls: dict[int, list[float]] = {i: [] for i in range(len(CLI_CASES) + 1)}
    codes: dict[int, int] = {}
    with tempfile.TemporaryDirectory(prefix="sabench-bench-cli-") as tmp:
        for _ in range(runs):
            for i, (_, args, _) in enumerate(CLI_CASES):
                wall, code = _wall(["-m", "sabench.run", *args], tmp)
                walls[i].append(wall)
                codes[i] = code
            wall, codes[len(CLI_CASES)] = _wall(FLOOR, tmp)
            walls[len(CLI_CASES)].append(wall)
    floor = statistics.median(walls[len(CLI_CASES)])
    rows: list[list[object]] = []
    for i, (what, args, expected) in enumerate(CLI_CASES):
        if codes[i] != expected:
            raise RuntimeError(
                f"python -m sabench.run {' '.join(args)} exited {codes[i]}, not {expected}"
            )
        median = statistics.median(walls[i])
        rows.append(
            [
                what,
                f"`python -m sabench.run {' '.join(args)}`",
                f"{median:.2f}",
                f"{min(walls[i]):.2f}",
                codes[i],
                f"{median / floor:.2f}",
            ]
        )
    rows.append(
        [
            "floor: Python, Hydra, numpy",
            f"`python -c '{FLOOR[1]}'`",
            f"{floor:.2f}",
            f"{min(walls[len(CLI_CASES)]):.2f}",
            codes[len(CLI_CASES)],
            "1.00",
        ]
    )
    return rows
