"""Legends of the report's line figures, outside the axes so that they never hide a point, and
the lines and error bars they label, drawn as few artists.

A legend drawn inside an axes covers the data under it, and one taller than its axes (a sweep
over many settings) makes matplotlib's constrained layout give up ("axes sizes collapsed to
zero"). Here the legend goes below the row of panels, in as many columns as the figure's width
holds, and the figure grows by the legend's height, so the panels keep their size however many
lines there are.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

#: Markers, cycled once the ten colours of matplotlib's default cycle are used up, so that line
#: 11 does not look like line 1.
MARKERS: tuple[str, ...] = ("o", "s", "^", "D", "v", "P", "X", "*")
#: Font size (pt) of the legend's entries.
FONT_PT = 7.0


def line_style(j: int) -> dict[str, str]:
    """Colour and marker of the ``j``-th line: ``C0``..``C9``, then the next marker."""
    return {"color": f"C{j % 10}", "marker": MARKERS[(j // 10) % len(MARKERS)]}


def legend_below(
    fig: Figure, title: str | None = None, handles: Sequence[Line2D] | None = None
) -> None:
    """Put one legend of the figure's lines below its panels, growing the figure to hold it.

    The entries are ``handles`` (samples of the lines, with their labels), else those of the
    first axes that has labelled lines (every panel draws the same lines). Call it after
    drawing, on a figure with the constrained layout.

    Args:
        fig: The figure.
        title: The legend's title, if any.
        handles: The lines' samples (:func:`draw_lines` draws lines that carry no label).
    """
    labels: list[str] = []
    if handles is not None:
        handles = [h for h in handles if h.get_label() and not h.get_label().startswith("_")]
        labels = [str(h.get_label()) for h in handles]
    else:
        for ax in fig.axes:
            handles, labels = ax.get_legend_handles_labels()
            if labels:
                break
    if not labels:
        return
    # Width of one column: the marker, its line and the gap to the next column (about 0.6 in),
    # and the longest label, at about half the font size per character (DejaVu Sans).
    column_in = 0.6 + max(len(label) for label in labels) * FONT_PT * 0.52 / 72
    ncol = max(1, min(len(labels), int(fig.get_figwidth() // column_in)))
    rows = math.ceil(len(labels) / ncol) + (1 if title else 0)
    fig.set_figheight(fig.get_figheight() + rows * FONT_PT * 1.9 / 72 + 0.2)
    fig.legend(
        handles,
        labels,
        loc="outside lower center",
        ncol=ncol,
        fontsize=FONT_PT,
        title=title,
        title_fontsize=FONT_PT,
        frameon=False,
    )


def add_line(ax: Axes, x: np.ndarray, y: np.ndarray, **style: object) -> Line2D:
    """``ax.plot(x, y, **style)`` without the property cycle and argument parsing of ``plot``
    (every style the report's lines have is given): one line, in the axes' data limits; the
    view follows them at :func:`error_bars`, which each axes gets after its lines."""
    line = Line2D(x, y, **style)  # type: ignore[arg-type]
    ax.add_line(line)
    return line


def error_bars(
    ax: Axes,
    x: Sequence[float],
    lo: Sequence[float],
    hi: Sequence[float],
    colours: Sequence[str],
    width: float = 1.5,
    cap_pt: float = 3.0,
) -> None:
    """Vertical error bars from ``lo`` to ``hi`` at ``x`` with caps, as ``errorbar(capsize=3)``
    draws them, as one collection of bars and one of caps for all the lines of an axes; then
    the view takes in every line and bar."""
    if not len(x):
        ax.autoscale_view()
        return
    xs, los, his = (np.asarray(v, dtype=float) for v in (x, lo, hi))
    segments = np.stack([np.column_stack([xs, los]), np.column_stack([xs, his])], axis=1)
    ax.add_collection(LineCollection(segments, colors=list(colours), linewidths=width, zorder=2))
    ax.scatter(
        np.concatenate([xs, xs]),
        np.concatenate([los, his]),
        marker="_",
        s=(2 * cap_pt) ** 2,
        c=[*colours, *colours],
        linewidths=1.0,
        zorder=2,
    )
    ax.autoscale_view()


def draw_lines(
    ax: Axes,
    lines: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, str]]],
    joined: bool = True,
    ms: float = 4.0,
) -> None:
    """Lines ``(x, y, lo, hi, style)`` as ``plot(x, y, ms=ms, **style)`` with
    ``errorbar(yerr, capsize=3)`` draws them, as few artists: the lines one collection
    (``joined``; else points only), the points one scatter per marker, the error bars and caps
    :func:`error_bars`. A NaN leaves its point out (and breaks its line)."""
    if joined:
        polylines = [np.column_stack([x, y]) for x, y, *_ in lines]
        colours = [style["color"] for *_, style in lines]
        ax.add_collection(LineCollection(polylines, colors=colours, linewidths=1.5, zorder=2))
    by_marker: dict[str, tuple[list[np.ndarray], list[np.ndarray], list[str]]] = {}
    for x, y, _, _, style in lines:
        xs, ys, cs = by_marker.setdefault(style["marker"], ([], [], []))
        xs.append(x)
        ys.append(y)
        cs += [style["color"]] * len(x)
    for marker, (xs, ys, cs) in by_marker.items():
        ax.scatter(
            np.concatenate(xs),
            np.concatenate(ys),
            marker=marker,
            s=ms**2,
            c=cs,
            edgecolors=cs,
            linewidths=1.0,  # the markers' edge, as a line's markers have it
            zorder=2,
        )
    bars = [
        (a, b, c, style["color"])
        for x, y, lo, hi, style in lines
        for a, b, c, ok in zip(
            x, lo, hi, np.isfinite(y) & np.isfinite(lo) & np.isfinite(hi), strict=True
        )
        if ok
    ]
    error_bars(
        ax, [b[0] for b in bars], [b[1] for b in bars], [b[2] for b in bars], [b[3] for b in bars]
    )
