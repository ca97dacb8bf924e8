"""Pictures of a :class:`~sabench.envs.grid.GridWorldEnv`: an RGB array and a text grid.

Both show the observation window (tinted) and the line of sight to every observed x-agent, and
both carry a legend naming every colour or mark they draw (:data:`LEGEND`): the RGB array a strip
under the grid, the text grid a last line. An animated replay of a whole episode, with the
estimator's beliefs drawn in, is ``python -m sabench.watch``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from sabench.envs.sight import bresenham_between

if TYPE_CHECKING:
    from sabench.envs.grid import GridWorldEnv

_FREE = (255, 255, 255)
_WINDOW = (255, 240, 170)
_OBSTACLE = (60, 60, 60)
_SIGHT = (120, 200, 255)
_GOAL = (40, 170, 60)
_OAGENT = (30, 80, 220)
_XSEEN = (220, 30, 30)
_XHIDDEN = (240, 160, 160)

#: The colours by name (RGB 0..255), for pictures drawn elsewhere (``python -m sabench.watch``).
COLOURS: dict[str, tuple[int, int, int]] = {
    "free": _FREE,
    "window": _WINDOW,
    "obstacle": _OBSTACLE,
    "sight": _SIGHT,
    "goal": _GOAL,
    "oagent": _OAGENT,
    "xagent": _XSEEN,
    "xhidden": _XHIDDEN,
}
#: What each picture draws, in legend order: ``(ansi mark, rgb colour, name)``.
LEGEND: tuple[tuple[str, tuple[int, int, int], str], ...] = (
    ("O", _OAGENT, "o-agent"),
    ("G", _GOAL, "goal"),
    ("X", _XSEEN, "x-agent seen"),
    ("x", _XHIDDEN, "x-agent hidden"),
    ("#", _OBSTACLE, "obstacle"),
    ("*", _SIGHT, "line of sight"),
    (":", _WINDOW, "in window"),
    (".", _FREE, "outside window"),
)
#: Height in pixels of one row of the RGB legend strip.
LEGEND_ROW_PX = 18


def _sight_cells(env: GridWorldEnv) -> set[tuple[int, int]]:
    r, c = env.agent_pos
    cells: set[tuple[int, int]] = set()
    for xr, xc in env.visible_xagents.values():
        cells.update((r + dr, c + dc) for dr, dc in bresenham_between(xr - r, xc - c))
    return cells


def _in_window(env: GridWorldEnv, row: int, col: int) -> bool:
    r, c = env.agent_pos
    return abs(row - r) <= env.radius and abs(col - c) <= env.radius


def rgb(
    env: GridWorldEnv, cell_px: int | None = None, *, legend: bool = True
) -> npt.NDArray[np.uint8]:
    """The env as an RGB image, uint8.

    Args:
        env: The env (after ``reset``).
        cell_px: Pixels per cell; None fits the grid into about 512 pixels (at least 4).
        legend: Add the legend strip under the grid (:func:`legend_strip`).

    Returns:
        ``(size * px + legend_height(size * px), size * px, 3)``: the grid on top (cell
        ``(i, j)`` in rows ``i * px .. (i + 1) * px - 1``), the legend strip below it;
        ``(size * px, size * px, 3)`` with ``legend=False``.
    """
    size = env.size
    px = cell_px or max(4, 512 // size)
    colours = np.empty((size, size, 3), dtype=np.uint8)
    colours[:] = _FREE
    r, c = env.agent_pos
    lo_r, hi_r = max(0, r - env.radius), min(size, r + env.radius + 1)
    lo_c, hi_c = max(0, c - env.radius), min(size, c + env.radius + 1)
    colours[lo_r:hi_r, lo_c:hi_c] = _WINDOW
    colours[env.obstacles] = _OBSTACLE
    for cell in _sight_cells(env):
        colours[cell] = _SIGHT
    colours[env.goal] = _GOAL
    visible = set(env.visible_xagents)
    for i, cell in enumerate(env.xagent_pos):
        colours[cell] = _XSEEN if i in visible else _XHIDDEN
    colours[env.agent_pos] = _OAGENT
    image = np.repeat(np.repeat(colours, px, axis=0), px, axis=1)
    if px >= 4:  # thin grid lines so cells can be counted
        image[::px, :] = (image[::px, :] * 0.85).astype(np.uint8)
        image[:, ::px] = (image[:, ::px] * 0.85).astype(np.uint8)
    if legend:
        image = np.concatenate([image, legend_strip(image.shape[1])], axis=0)
    return image


def _legend_layout(width: int) -> tuple[int, int]:
    """Entries per row and rows of the legend strip of an image ``width`` pixels wide."""
    per_row = max(1, min(len(LEGEND), width // 120))
    return per_row, -(-len(LEGEND) // per_row)


def legend_height(width: int) -> int:
    """Height in pixels of the legend strip under a grid ``width`` pixels wide: as many rows of
    :data:`LEGEND_ROW_PX` as its entries need (four a row at 512 pixels), plus 4."""
    return _legend_layout(width)[1] * LEGEND_ROW_PX + 4


def legend_strip(width: int) -> npt.NDArray[np.uint8]:
    """The RGB legend strip ``(legend_height(width), width, 3)``: a swatch of each colour of
    :data:`LEGEND` with its name, left to right and row by row (names clipped at the edge)."""
    from PIL import Image, ImageDraw, ImageFont  # lazy: only a picture with a legend needs it

    per_row = _legend_layout(width)[0]
    strip = Image.new("RGB", (width, legend_height(width)), (255, 255, 255))
    draw = ImageDraw.Draw(strip)
    draw.line([0, 0, width, 0], fill=(160, 160, 160))  # closes the grid's last row
    font = ImageFont.load_default(size=11)
    slot = width // per_row
    box = LEGEND_ROW_PX - 6
    for k, (_mark, colour, name) in enumerate(LEGEND):
        x = (k % per_row) * slot + 3
        y = 2 + (k // per_row) * LEGEND_ROW_PX + 3
        draw.rectangle([x, y, x + box, y + box], fill=colour, outline=(90, 90, 90))
        draw.text((x + box + 4, y - 1), name, fill=(0, 0, 0), font=font)
    return np.asarray(strip, dtype=np.uint8).copy()


def ansi(env: GridWorldEnv) -> str:
    """A text grid: ``O`` o-agent, ``G`` its goal, ``X``/``x`` observed/hidden x-agent, ``#``
    obstacle, ``*`` line of sight, ``:`` free cell inside the window, ``.`` free cell outside;
    then one legend line, ``step <n>`` and every mark with its name (:data:`LEGEND`)."""
    size = env.size
    rows = [[":" if _in_window(env, i, j) else "." for j in range(size)] for i in range(size)]
    for i, j in zip(*np.nonzero(env.obstacles), strict=True):
        rows[i][j] = "#"
    for i, j in _sight_cells(env):
        rows[i][j] = "*"
    gr, gc = env.goal
    rows[gr][gc] = "G"
    visible = set(env.visible_xagents)
    for k, (i, j) in enumerate(env.xagent_pos):
        rows[i][j] = "X" if k in visible else "x"
    r, c = env.agent_pos
    rows[r][c] = "O"
    marks = "  ".join(f"{mark} {name}" for mark, _colour, name in LEGEND)
    legend = f"step {env.steps}  {marks}"
    return "\n".join(["".join(row) for row in rows] + [legend]) + "\n"
