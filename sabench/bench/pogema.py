"""``python -m sabench.bench.pogema``: ``sabench.parallel_env`` against POGEMA 1.4.0, same run.

Measured: joint steps per second of random actions on one grid (64 x 64, obstacle density 0.2,
observation radius 5 by default) with ``m`` agents, for m = 8, 32, 64, 128, in sabench's team
env (with its 8 x-agents) and in POGEMA (``on_target="finish"``, no x-agents); both episodes end
at 256 steps or when every agent has reached its goal. The loop is one and the same
(:mod:`sabench.bench.pogema_loop`): the same pre-drawn actions, the same episode length, resets
timed apart inside the clock.

Each env runs in a worker process of its own venv (POGEMA pins gymnasium 0.28 and numpy < 2:
``.venv-pogema``; sabench: this interpreter's). The two workers alternate within each round
(one round: every m, each env once, the first env swapped from round to round), so a busy spell
of a shared machine falls on both; a ratio is taken within a round, and the table gives its
median and range over the rounds.

Columns of the CSV (one row per round, m and env): ``round``, ``m``, ``env``, ``steps``,
``seconds``, ``resets``, ``reset_seconds``, ``steps_s`` (joint steps/s, resets included),
``between_resets_s`` (joint steps/s, reset time left out), ``reset_ms`` (mean per reset). The JSON
beside it records the case, the command and each worker's versions (Python, numpy, gymnasium,
pogema or sabench and pettingzoo) and the machine.

Examples:
    make bench-pogema                                   # creates .venv-pogema if missing
    python -m sabench.bench.pogema --rounds 3 --seconds 1 --ms 8,32
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from sabench.errors import ConfigError

#: The worker script (runs in either venv; imports nothing of sabench's for POGEMA).
LOOP = Path(__file__).with_name("pogema_loop.py")
#: The columns of the CSV, in order.
COLUMNS: tuple[str, ...] = (
    "round",
    "m",
    "env",
    "steps",
    "seconds",
    "resets",
    "reset_seconds",
    "steps_s",
    "between_resets_s",
    "reset_ms",
)


@dataclass(frozen=True)
class PogemaBench:
    """What ``python -m sabench.bench.pogema`` measures.

    Attributes:
        size: Grid side (cells); episodes are ``4 * size`` steps at most.
        radius: Observation radius (cells).
        density: Obstacle density.
        n_xagents: sabench's x-agents (POGEMA has none).
        ms: Numbers of agents (o-agents in sabench), one table row each.
        rounds: Alternating rounds (each: every m, each env once).
        seconds: Wall seconds of one env at one m in one round (longer if no episode has
            ended by then: each run holds at least one reset).
    """

    size: int = 64
    radius: int = 5
    density: float = 0.2
    n_xagents: int = 8
    ms: tuple[int, ...] = (8, 32, 64, 128)
    rounds: int = 5
    seconds: float = 2.0

    def validate(self) -> None:
        """Raise :class:`ConfigError` on an out-of-range field."""
        if self.size < 2:
            raise ConfigError(f"'size' must be >= 2 (got {self.size})")
        if not 1 <= self.radius <= 128:  # POGEMA's range of obs_radius
            raise ConfigError(f"'radius' must be in 1..128 (got {self.radius})")
        if not 0.0 <= self.density < 1.0:
            raise ConfigError(f"'density' must be in [0, 1) (got {self.density})")
        if self.n_xagents < 0:
            raise ConfigError(f"'n_xagents' must be >= 0 (got {self.n_xagents})")
        if not self.ms or any(m < 1 for m in self.ms):
            raise ConfigError(f"'ms' must be numbers of agents >= 1 (got {self.ms})")
        if self.rounds < 1:
            raise ConfigError(f"'rounds' must be >= 1 (got {self.rounds})")
        if not self.seconds > 0:
            raise ConfigError(f"'seconds' must be > 0 (got {self.seconds})")


@dataclass(frozen=True)
class Contender:
    """One column of the comparison: a label, the Python that runs its worker, its env, and
    optionally a folder put first on its ``PYTHONPATH`` (another checkout of sabench, say)."""

    label: str
    python: str
    env: str
    pythonpath: str | None = None


class Worker:
    """A :mod:`sabench.bench.pogema_loop` process answering timing requests."""

    def __init__(self, contender: Contender, bench: PogemaBench) -> None:
        self.contender = contender
        args = [
            contender.python,
            str(LOOP),
            contender.env,
            f"--size={bench.size}",
            f"--radius={bench.radius}",
            f"--density={bench.density}",
            f"--n-xagents={bench.n_xagents}",
        ]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        if contender.pythonpath:
            env["PYTHONPATH"] = os.pathsep.join(
                p for p in (contender.pythonpath, env.get("PYTHONPATH")) if p
            )
        self.proc = subprocess.Popen(
            args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env
        )
        self.versions: dict[str, str] = self._read()["versions"]

    def _read(self) -> dict[str, Any]:
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        if not line:
            code = self.proc.wait()
            raise RuntimeError(
                f"the {self.contender.label} worker ({self.contender.python} {LOOP.name} "
                f"{self.contender.env}) exited {code} without answering"
            )
        return json.loads(line)

    def time(self, m: int, seconds: float) -> dict[str, Any]:
        """Run the loop with ``m`` agents for ``seconds`` and at least one reset: steps,
        seconds, resets, reset_s."""
        assert self.proc.stdin is not None
        self.proc.stdin.write(json.dumps({"m": m, "seconds": seconds, "min_resets": 1}) + "\n")
        self.proc.stdin.flush()
        return self._read()

    def close(self) -> None:
        """End the worker (closing its stdin ends its loop)."""
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        self.proc.wait(timeout=60)
        if self.proc.stdout is not None:
            self.proc.stdout.close()


def run(
    bench: PogemaBench, contenders: Sequence[Contender], progress: bool = False
) -> tuple[list[dict[str, Any]], dict[str, dict[str, str]]]:
    """Alternate the contenders' workers over ``bench.rounds`` rounds.

    Returns:
        The CSV's rows (:data:`COLUMNS`) and each contender's versions, by label.
    """
    bench.validate()
    workers = [Worker(c, bench) for c in contenders]
    rows: list[dict[str, Any]] = []
    try:
        for r in range(bench.rounds):
            # Swap who goes first every round: a drift of the machine's load falls on both.
            order = workers if r % 2 == 0 else workers[::-1]
            for m in bench.ms:
                for w in order:
                    t = w.time(m, bench.seconds)
                    between = t["seconds"] - t["reset_s"]
                    rows.append(
                        {
                            "round": r,
                            "m": m,
                            "env": w.contender.label,
                            "steps": t["steps"],
                            "seconds": t["seconds"],
                            "resets": t["resets"],
                            "reset_seconds": t["reset_s"],
                            "steps_s": t["steps"] / t["seconds"],
                            "between_resets_s": t["steps"] / between,
                            "reset_ms": 1e3 * t["reset_s"] / t["resets"]
                            if t["resets"]
                            else float("nan"),
                        }
                    )
                    if progress:
                        print(
                            f"round {r + 1}/{bench.rounds} m={m} {w.contender.label}: "
                            f"{rows[-1]['steps_s']:,.0f} joint steps/s",
                            file=sys.stderr,
                            flush=True,
                        )
    finally:
        for w in workers:
            w.close()
    return rows, {w.contender.label: w.versions for w in workers}


def _spread(values: Sequence[float], fmt: str) -> str:
    """``median (min-max)``."""
    return f"{statistics.median(values):{fmt}} ({min(values):{fmt}}-{max(values):{fmt}})"


def summarise(rows: Sequence[dict[str, Any]], ours: str, theirs: str) -> list[list[str]]:
    """Per m: each env's joint steps/s with and between resets and ms per reset (median over
    rounds, min-max), and the ratios ``ours / theirs`` taken within each round.

    Returns:
        Rows of :data:`TABLE_HEADER`, by ascending m.
    """
    by: dict[tuple[int, int, str], dict[str, Any]] = {
        (row["round"], row["m"], row["env"]): row for row in rows
    }
    out = []
    for m in sorted({row["m"] for row in rows}):
        rounds = sorted({r for r, mm, _ in by if mm == m})
        a = [by[r, m, ours] for r in rounds]
        b = [by[r, m, theirs] for r in rounds]
        ratio = [x["steps_s"] / y["steps_s"] for x, y in zip(a, b, strict=True)]
        ratio_between = [
            x["between_resets_s"] / y["between_resets_s"] for x, y in zip(a, b, strict=True)
        ]
        out.append(
            [
                str(m),
                _spread([x["steps_s"] for x in a], ",.0f"),
                _spread([y["steps_s"] for y in b], ",.0f"),
                _spread(ratio, ".2f"),
                _spread([x["between_resets_s"] for x in a], ",.0f"),
                _spread([y["between_resets_s"] for y in b], ",.0f"),
                _spread(ratio_between, ".2f"),
                _spread([x["reset_ms"] for x in a], ".1f"),
                _spread([y["reset_ms"] for y in b], ".1f"),
            ]
        )
    return out


def table_header(ours: str, theirs: str) -> list[str]:
    """The columns of :func:`summarise`'s rows."""
    return [
        "m",
        f"{ours} joint steps/s",
        f"{theirs} joint steps/s",
        f"{ours} / {theirs}",
        f"{ours} between resets",
        f"{theirs} between resets",
        f"{ours} / {theirs} between resets",
        f"{ours} ms/reset",
        f"{theirs} ms/reset",
    ]


def write(
    rows: Sequence[dict[str, Any]],
    versions: dict[str, dict[str, str]],
    bench: PogemaBench,
    out: Path,
    command: Sequence[str],
) -> Path:
    """Write the CSV at ``out`` and its JSON record beside it (``.json``); return the JSON's
    path."""
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(COLUMNS))
        writer.writeheader()
        for row in rows:
            writer.writerow({k: row[k] for k in COLUMNS})
    record = {
        "bench": asdict(bench),
        "command": list(command),
        "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "versions": versions,
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(),
            "load_average": list(os.getloadavg()),
        },
    }
    side = out.with_suffix(".json")
    side.write_text(json.dumps(record, indent=2) + "\n")
    return side


def main(argv: list[str] | None = None) -> None:
    """Run the comparison, write the CSV and print the table."""
    from sabench.report.render import markdown_table

    parser = argparse.ArgumentParser(
        prog="python -m sabench.bench.pogema",
        description=__doc__.splitlines()[0] if __doc__ else None,
    )
    d = PogemaBench()
    parser.add_argument("--pogema-python", default=".venv-pogema/bin/python")
    parser.add_argument("--rounds", type=int, default=d.rounds)
    parser.add_argument("--seconds", type=float, default=d.seconds)
    parser.add_argument("--ms", default=",".join(map(str, d.ms)), help="comma-separated m")
    parser.add_argument("--size", type=int, default=d.size)
    parser.add_argument("--radius", type=int, default=d.radius)
    parser.add_argument("--density", type=float, default=d.density)
    parser.add_argument("--n-xagents", type=int, default=d.n_xagents)
    parser.add_argument("--out", type=Path, default=Path("outputs/bench/pogema.csv"))
    args = parser.parse_args(argv)
    try:
        bench = PogemaBench(
            size=args.size,
            radius=args.radius,
            density=args.density,
            n_xagents=args.n_xagents,
            ms=tuple(int(x) for x in args.ms.split(",") if x.strip()),
            rounds=args.rounds,
            seconds=args.seconds,
        )
        bench.validate()
    except (ConfigError, ValueError) as err:
        parser.error(str(err))
    if not Path(args.pogema_python).exists():
        parser.error(f"no {args.pogema_python}: `make bench-pogema` creates .venv-pogema")
    contenders = (
        Contender("sabench", sys.executable, "sabench"),
        Contender("POGEMA", args.pogema_python, "pogema"),
    )
    rows, versions = run(bench, contenders, progress=True)
    command = ["python", "-m", "sabench.bench.pogema", *(sys.argv[1:] if argv is None else argv)]
    side = write(rows, versions, bench, args.out, command)
    print(
        f"## sabench.parallel_env against POGEMA: {bench.size}x{bench.size}, density "
        f"{bench.density}, radius {bench.radius}, random actions, {4 * bench.size}-step episodes\n"
    )
    print(markdown_table(table_header("sabench", "POGEMA"), summarise(rows, "sabench", "POGEMA")))
    print(
        f"Median over {bench.rounds} rounds (min-max); each ratio within a round, the two envs "
        f"alternating, {bench.seconds:g} s each per round. sabench: {bench.n_xagents} x-agents "
        "besides the m o-agents, each seen in the windows; POGEMA: m agents, on_target=finish.\n"
    )
    for label, v in versions.items():
        print(f"{label}: " + ", ".join(f"{k} {x}" for k, x in v.items()))
    print(f"\nRows: {args.out}; versions and machine: {side}")


if __name__ == "__main__":
    main()
