"""Where a report's time goes: reading, tables and figures, per source.

``python -m sabench.report`` prints one line per source as it finishes (:func:`progress_line`)
and a total. The time of a source is split by :func:`phase`: the reading of its jobs, the
figures (:func:`sabench.report.drawer.background`: drawn in a worker, the worker's time) and the
rest, its tables. Phases nest: a figure drawn while a table is made counts as figure time only.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager

#: The phases of a source, in the order the progress line names them.
PHASES: tuple[str, ...] = ("read", "tables", "figures")

_spent: dict[str, float] = dict.fromkeys(PHASES, 0.0)
_stack: list[list[object]] = []  # [name, started] of each open phase, innermost last


def reset() -> None:
    """Zero every phase's time (at the start of a source)."""
    for name in PHASES:
        _spent[name] = 0.0


def spent() -> dict[str, float]:
    """The seconds spent in each phase since :func:`reset` (open phases up to now)."""
    now = time.perf_counter()
    out = dict(_spent)
    if _stack:
        name, started = _stack[-1]
        out[str(name)] += now - float(started)  # type: ignore[arg-type]
    return out


def add(times: dict[str, float]) -> None:
    """Count ``times`` (another process's :func:`spent`) in."""
    for name, seconds in times.items():
        _spent[name] = _spent.get(name, 0.0) + seconds


@contextmanager
def phase(name: str) -> Iterator[None]:
    """Count the time inside in ``name`` (and not in the phase it interrupts)."""
    now = time.perf_counter()
    if _stack:
        outer = _stack[-1]
        _spent[str(outer[0])] += now - float(outer[1])  # type: ignore[arg-type]
    _stack.append([name, now])
    try:
        yield
    finally:
        end = time.perf_counter()
        _, started = _stack.pop()
        _spent[name] = _spent.get(name, 0.0) + end - float(started)  # type: ignore[arg-type]
        if _stack:
            _stack[-1][1] = end


def progress_line(source: object, jobs: int, episodes: int, times: dict[str, float]) -> str:
    """``report: baselines/awareness: 266 jobs, 532,000 episodes read in 3.1 s; tables 4.2 s;
    figures 2.0 s``."""
    return (
        f"report: {source}: {jobs:,} jobs, {episodes:,} episodes read in {times['read']:.1f} s; "
        f"tables {times['tables']:.1f} s; figures {times['figures']:.1f} s"
    )


def total_line(sources: int, seconds: float, out: object = None) -> str:
    """``report: reports: 7 sources in 41.2 s`` (``out``: the report's folder; the seconds since
    the run began)."""
    where = f" {out}:" if out is not None else ""
    return f"report:{where} {sources} source{'s' if sources != 1 else ''} in {seconds:.1f} s"
