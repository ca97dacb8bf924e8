"""Line of sight (docs/model.md, "Observation"): Bresenham lines between cells, cached."""

from __future__ import annotations

from functools import lru_cache

from sabench.types import Cell


@lru_cache(maxsize=65536)
def bresenham_between(dr: int, dc: int) -> tuple[Cell, ...]:
    """Offsets of the cells strictly between ``(0, 0)`` and ``(dr, dc)`` on a Bresenham line.

    The line is drawn from the observer to the target; the end points are excluded (the
    observer's own cell and the target's cell never block the view).
    """
    cells: list[Cell] = []
    r = c = 0
    adr, adc = abs(dr), abs(dc)
    sr = 1 if dr > 0 else -1
    sc = 1 if dc > 0 else -1
    err = adc - adr
    while (r, c) != (dr, dc):
        e2 = 2 * err
        if e2 > -adr:
            err -= adr
            c += sc
        if e2 < adc:
            err += adc
            r += sr
        if (r, c) != (dr, dc):
            cells.append((r, c))
    return tuple(cells)


@lru_cache(maxsize=65536)
def sight_offsets(dr: int, dc: int, width: int) -> tuple[int, ...]:
    """:func:`bresenham_between` as flat offsets in a row-major array of row width ``width``."""
    return tuple(r * width + c for r, c in bresenham_between(dr, dc))
