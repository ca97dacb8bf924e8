"""Pictures of a :class:`~sabench.envs.grid.GridWorldEnv`: an RGB array and a text grid.

Both show the observation window (tinted) and the line of sight to every observed x-agent.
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


def _sight_cells(env: GridWorldEnv) -> set[tuple[int, int]]:
    r, c = env.agent_pos
    cells: set[tuple[int, int]] = set()
    for xr, xc in env.visible_xagents.values():
        cells.update((r + dr, c + dc) for dr, dc in bresenham_between(xr - r, xc - c))
    return cells


def _in_window(env: GridWorldEnv, row: int, col: int) -> bool:
    r, c = env.agent_pos
    return abs(row - r) <= env.radius and abs(col - c) <= env.radius


def rgb(env: GridWorldEnv, cell_px: int | None = None) -> npt.NDArray[np.uint8]:
    """An image ``(size * px, size * px, 3)`` uint8; ``px`` defaults to fit about 512 pixels."""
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
    return image


def ansi(env: GridWorldEnv) -> str:
    """A text grid: ``O`` o-agent, ``G`` its goal, ``X``/``x`` observed/hidden x-agent, ``#``
    obstacle, ``*`` line of sight, ``:`` free cell inside the window, ``.`` free cell outside."""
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
    legend = f"step {env.steps}  O o-agent  G goal  X/x x-agent seen/hidden  # obstacle  * sight"
    return "\n".join(["".join(row) for row in rows] + [legend]) + "\n"
