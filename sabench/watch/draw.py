"""Draw a replayed episode's frames (matplotlib, Agg) and write them as a GIF or an .mp4."""

from __future__ import annotations

import io
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from sabench.envs.render import COLOURS
from sabench.sensing import Window
from sabench.types import Cell
from sabench.watch.replay import Frame

#: Pixels per inch of a frame (its figure is 6 x 6.9 inches).
DPI = 100
#: Colours (RGB 0..1): the env's pictures' (:data:`sabench.envs.render.COLOURS`) and two more.
_COLOURS = {k: tuple(v / 255 for v in rgb) for k, rgb in COLOURS.items()}
_COLOURS |= {"belief": (0.55, 0.15, 0.75), "collision": (1.0, 0.55, 0.0)}


class FrameDrawer:
    """Draws the :class:`Frame` s of one episode on one matplotlib figure (Agg): the grid lines
    and the legend are made once, :meth:`draw` redraws the rest, :meth:`image` is the picture.

    Args:
        obstacles: The episode's map, bool ``(size, size)``.
        heading: The title's first line.
        regions: Whether beliefs carry calibrated regions (their legend entry).
        noisy: Whether detections may be displaced (the legend entry of a reported cell).
    """

    def __init__(self, obstacles: np.ndarray, heading: str, regions: bool, noisy: bool) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.lines import Line2D
        from matplotlib.patches import Patch

        self.obstacles, self.heading = np.asarray(obstacles, dtype=bool), heading
        self.size = size = self.obstacles.shape[0]
        self.fig = Figure(figsize=(6.0, 6.9), dpi=DPI)
        self.canvas = FigureCanvasAgg(self.fig)
        ax = self.ax = self.fig.add_axes((0.04, 0.115, 0.92, 0.92 * 6.0 / 6.9))
        ax.set(xlim=(-0.5, size - 0.5), ylim=(size - 0.5, -0.5))
        ax.set(xticks=np.arange(-0.5, size, 1.0), yticks=np.arange(-0.5, size, 1.0))
        ax.tick_params(length=0, labelbottom=False, labelleft=False)
        ax.grid(color=(0.8, 0.8, 0.8), linewidth=0.5)
        box = {"extent": (-0.5, size - 0.5, size - 0.5, -0.5), "interpolation": "nearest"}
        self.base = ax.imshow(np.ones((size, size, 3)), **box)
        self.heat = ax.imshow(np.zeros((size, size, 4)), **box)
        self.dynamic: list[Any] = []
        c = _COLOURS

        def mark(marker: str, face: Any, edge: Any, label: str, ms: float = 9) -> Line2D:
            return Line2D([], [], ls="", marker=marker, ms=ms, mfc=face, mec=edge, label=label)

        handles = [
            mark("o", c["oagent"], c["oagent"], "o-agent (arrow: its move)"),
            mark("*", c["goal"], c["goal"], "its goal", 12),
            mark("o", c["xagent"], c["xagent"], "x-agent seen (arrow: its move)"),
            mark("o", "white", c["xagent"], "x-agent hidden (true cell)"),
            Patch(fc=c["obstacle"], label="obstacle"),
            Patch(fc=c["window"], ec=(0.6, 0.6, 0.6), label="scanned window"),
            Patch(fc=c["sight"], label="line of sight checked"),
            Patch(fc=(*c["belief"], 0.6), label="estimated cell (darker: likelier)"),
            mark("P", c["belief"], "white", "estimate's most likely cell"),
            mark("X", c["collision"], "black", "collision at this step", 11),
        ]
        if regions:
            handles.append(
                Line2D([], [], color=c["belief"], ls="--", lw=2, label="calibrated region")
            )
        if noisy:
            handles.append(mark("x", "none", "black", "reported detection (noisy)"))
        self.fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=7, frameon=False)

    def draw(self, frame: Frame, steps: int) -> None:
        """Draw ``frame``, one of an episode's ``steps``."""
        for artist in self.dynamic:
            artist.remove()
        self.dynamic = []
        v, ax, c, size, add = frame.view, self.ax, _COLOURS, self.size, self.dynamic.append
        image = np.empty((size, size, 3))
        image[:] = c["free"]
        image[_window_mask(v.window, v.pos, size)] = c["window"]
        for cell in v.sight:
            image[cell] = c["sight"]
        image[self.obstacles] = c["obstacle"]
        self.base.set_data(image)
        heat = np.zeros((size, size, 4))
        heat[..., :3] = c["belief"]
        for dist in frame.dists.values():
            top = max(dist.values())
            for cell, p in dist.items():
                heat[cell][3] = max(heat[cell][3], 0.8 * p / top)
        self.heat.set_data(heat)
        for region in frame.regions.values():
            add(self._outline(region))
        add(ax.plot(v.goal[1], v.goal[0], "*", ms=18, color=c["goal"])[0])
        for i, (cell, after) in enumerate(zip(v.x_before, v.x_after, strict=True)):
            self._arrow(cell, after, c["xagent"], 1.2)
            face = c["xagent"] if i in v.seen else "white"
            add(ax.plot(cell[1], cell[0], "o", ms=14, mfc=face, mec=c["xagent"], mew=2)[0])
            if i in v.seen and tuple(v.seen[i]) != tuple(cell):
                add(ax.plot(v.seen[i][1], v.seen[i][0], "x", ms=10, color="black")[0])
            if len(v.x_before) > 1:
                add(ax.text(cell[1], cell[0], str(i), ha="center", va="center", fontsize=7))
        for mode in frame.modes.values():
            add(ax.plot(mode[1], mode[0], "P", ms=10, mfc=c["belief"], mec="white")[0])
        self._arrow(v.pos, v.pos_after, c["oagent"], 2.0)
        add(ax.plot(v.pos[1], v.pos[0], "o", ms=14, color=c["oagent"])[0])
        if v.collisions:
            add(ax.plot(*v.pos_after[::-1], "X", ms=16, mfc=c["collision"], mec="black")[0])
        hit = f" (+{'+'.join(v.collisions)})" if v.collisions else ""
        end = "  goal reached" if v.terminated else "  step limit" if v.truncated else ""
        title = (
            f"{self.heading}\nstep {v.t + 1}/{steps}  |  branch: {v.branch}  |  "
            f"collisions so far: {v.collisions_total}{hit}{end}"
        )
        add(self.fig.suptitle(title, fontsize=9, y=0.985, va="top"))

    def _arrow(self, a: Cell, b: Cell, colour: Any, width: float) -> None:
        if a != b:
            style = {"arrowstyle": "-|>", "color": colour, "lw": width}
            self.dynamic.append(self.ax.annotate("", b[::-1], a[::-1], arrowprops=style))

    def _outline(self, region: frozenset[Cell]) -> Any:
        """The region's boundary: every cell side that no other cell of it shares."""
        from matplotlib.collections import LineCollection

        sides = (((-1, 0), (-1, -1, 1, -1)), ((1, 0), (-1, 1, 1, 1)))
        sides += (((0, -1), (-1, -1, -1, 1)), ((0, 1), (1, -1, 1, 1)))
        edges = [
            ((col + x0 / 2, r + y0 / 2), (col + x1 / 2, r + y1 / 2))
            for r, col in region
            for (dr, dc), (x0, y0, x1, y1) in sides
            if (r + dr, col + dc) not in region
        ]
        style = {"colors": [_COLOURS["belief"]], "linewidths": 2, "linestyles": "--"}
        return self.ax.add_collection(LineCollection(edges, **style))

    def image(self) -> Any:
        """The figure as drawn now, a PIL RGB image."""
        from PIL import Image

        self.canvas.draw()
        return Image.fromarray(np.asarray(self.canvas.buffer_rgba())[..., :3].copy())


def _window_mask(window: Window, pos: Cell, size: int) -> np.ndarray:
    """Bool ``(size, size)``: the cells of ``window`` around ``pos`` (:meth:`Window.contains`)."""
    dr, dc = np.indices((size, size))
    dr, dc = dr - pos[0], dc - pos[1]
    mask = (-window.up <= dr) & (dr <= window.down) & (-window.left <= dc) & (dc <= window.right)
    if window.manhattan is not None:
        mask &= np.abs(dr) + np.abs(dc) <= window.manhattan
    return mask & (not window.blind)


def gif_bytes(images: list[Any], fps: float) -> bytes:
    """An animated GIF of ``images``: one frame each, looping, ``1000 / fps`` ms a frame.

    Every frame is mapped, undithered, onto one palette of 255 colours (the symbols' exactly,
    then those of a sample of the frames), so that Pillow's optimizer stores only the pixels a
    frame changes. Pillow merges consecutive identical frames; a step's frame never equals the
    next (its title names the step).
    """
    from PIL import Image

    sample = images[:: max(1, len(images) // 8)][:8]
    mosaic = Image.new("RGB", (images[0].width, images[0].height * len(sample)))
    for k, image in enumerate(sample):
        mosaic.paste(image, (0, k * image.height))
    fixed = [round(255 * v) for rgb in (*_COLOURS.values(), (0, 0, 0), (0.8,) * 3) for v in rgb]
    rest = 255 - len(fixed) // 3
    common = mosaic.quantize(colors=rest, method=Image.Quantize.FASTOCTREE).getpalette() or []
    palette = Image.new("P", (1, 1))
    palette.putpalette(fixed + common[: 3 * rest])
    frames = [image.quantize(palette=palette, dither=Image.Dither.NONE) for image in images]
    buf = io.BytesIO()
    options = {"save_all": True, "append_images": frames[1:], "loop": 0, "optimize": True}
    frames[0].save(buf, format="GIF", duration=max(20, round(1000 / fps)), **options)
    return buf.getvalue()


def _write_mp4(path: Path, drawer: FrameDrawer, frames: list[Frame], fps: float) -> None:
    """The frames as an .mp4 through matplotlib's ffmpeg writer, into a temporary file renamed
    into place."""
    from matplotlib.animation import FFMpegWriter

    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".mp4", dir=path.parent)
    os.close(fd)
    try:
        writer = FFMpegWriter(fps=fps)
        with writer.saving(drawer.fig, tmp, DPI):
            for frame in frames:
                drawer.draw(frame, len(frames))
                writer.grab_frame()
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
