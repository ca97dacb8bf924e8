"""The command line of ``python -m sabench.watch`` (its data sheet: :mod:`sabench.watch`)."""

from __future__ import annotations

import argparse
import io
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn

from sabench.errors import ConfigError, SabenchError
from sabench.io import atomic_write_bytes
from sabench.preflight import check_folder_can_be_made
from sabench.text import plain
from sabench.watch.draw import FrameDrawer, _write_mp4, gif_bytes
from sabench.watch.replay import Frame, load_config, replay


@dataclass(frozen=True)
class WatchArgs:
    """The command line: the run keys and the flags (validated by :func:`parse_args`)."""

    overrides: list[str]
    episode: int
    out: Path | None
    frames: Path | None
    fps: float


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise ConfigError(message)


def parse_args(argv: list[str]) -> WatchArgs:
    """The flags and run keys of ``argv``, checked (nothing is read or written but probes).

    Raises:
        ConfigError: a bad flag, a bad value, an unwritable or unknown output.
    """
    from sabench import watch  # the package's docstring is the command's data sheet

    parser = _Parser(
        prog="python -m sabench.watch",
        description=plain(watch.__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
        allow_abbrev=False,
    )
    parser.add_argument("overrides", nargs="*", help="run keys, e.g. controller=game radius=3")
    parser.add_argument("--episode", type=int, default=0, help="episode index (default 0)")
    parser.add_argument("--out", type=Path, help="animation to write: .gif (or .mp4 with ffmpeg)")
    parser.add_argument("--frames", type=Path, help="folder for one PNG per frame")
    parser.add_argument("--fps", type=float, default=4.0, help="frames per second (default 4)")
    ns = parser.parse_intermixed_args(argv)
    if ns.episode < 0:
        raise ConfigError(f"'--episode' must be >= 0 (got {ns.episode})")
    if not 0 < ns.fps <= 50:
        raise ConfigError(f"'--fps' must be in (0, 50] (got {ns.fps:g})")
    if ns.out is None and ns.frames is None:
        raise ConfigError("nothing to write: give --out PATH.gif and/or --frames DIR")
    if ns.out is not None:
        suffix = ns.out.suffix.lower()
        if suffix not in (".gif", ".mp4"):
            raise ConfigError(
                f"'--out' must end in .gif or .mp4 (got {str(ns.out)!r}); --frames DIR writes PNGs"
            )
        if suffix == ".mp4" and not _ffmpeg_available():
            raise ConfigError(
                f"'--out' {str(ns.out)!r}: an .mp4 needs ffmpeg, which matplotlib cannot find "
                "here; write a .gif instead"
            )
        if ns.out.is_dir():
            raise ConfigError(f"'--out' {str(ns.out)!r} is a folder; name a file")
        check_folder_can_be_made(ns.out.parent, "--out")
    if ns.frames is not None:
        if ns.frames.exists() and not ns.frames.is_dir():
            raise ConfigError(f"'--frames' {str(ns.frames)!r} is a file; name a folder")
        check_folder_can_be_made(ns.frames, "--frames")
    return WatchArgs(list(ns.overrides), ns.episode, ns.out, ns.frames, ns.fps)


def _ffmpeg_available() -> bool:
    from matplotlib import animation

    return bool(animation.writers.is_available("ffmpeg"))


def write_outputs(args: WatchArgs, drawer: FrameDrawer, frames: list[Frame]) -> list[str]:
    """Draw every frame and write ``--out`` and ``--frames``; what was written, for the log."""
    wrote = []
    kind = args.out.suffix.lower() if args.out is not None else None
    if args.out is not None and kind == ".mp4":
        _write_mp4(args.out, drawer, frames, args.fps)
        wrote.append(f"{args.out} ({len(frames)} frames, {args.out.stat().st_size // 1024} KB)")
    if args.frames is None and kind != ".gif":
        return wrote
    images = []
    for frame in frames:
        drawer.draw(frame, len(frames))
        images.append(drawer.image())
    if args.out is not None and kind == ".gif":
        data = gif_bytes(images, args.fps)
        atomic_write_bytes(args.out, data)
        wrote.append(f"{args.out} ({len(images)} frames, {len(data) // 1024} KB)")
    if args.frames is not None:
        for t, image in enumerate(images):
            buf = io.BytesIO()
            image.save(buf, format="PNG", optimize=True)
            atomic_write_bytes(args.frames / f"step-{t:04d}.png", buf.getvalue())
        for old in args.frames.glob("step-*.png"):  # a longer episode's frames, written before
            number = old.stem.removeprefix("step-")
            if number.isdigit() and int(number) >= len(images):
                old.unlink()
        wrote.append(f"{args.frames}/step-0000.png .. step-{len(images) - 1:04d}.png")
    return wrote


def _say(message: str) -> None:
    print(f"sabench: {message}", file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> None:
    """Check the command line (one line and exit status 2 if bad), replay, write."""
    try:
        args = parse_args(sys.argv[1:] if argv is None else argv)
        cfg = load_config(args.overrides)
        if args.episode >= cfg.episodes:
            raise ConfigError(
                f"'--episode' {args.episode} is not an episode of this config (episodes="
                f"{cfg.episodes}: 0..{cfg.episodes - 1}); raise episodes to watch it"
            )
        done = replay(cfg, args.episode)
    except SabenchError as err:
        _say(f"error: {err}")
        raise SystemExit(2) from None
    row = done.row
    belief = getattr(cfg.controller, "belief", "distribution")
    heading = (
        f"episode {args.episode} of seed {cfg.seed}: {row['controller']}+{row['estimator']}"
        + (f" (belief {belief})" if belief != "distribution" else "")
        + f", sensing {row['sensing']}, size {row['size']}, radius {row['radius']}"
    )
    noisy = cfg.env.position_noise > 0 or cfg.env.sensing_delay > 0
    drawer = FrameDrawer(done.obstacles, heading, belief == "region", noisy)
    wrote = write_outputs(args, drawer, done.frames)
    n = row["collisions"]
    _say(
        f"wrote {'; '.join(wrote)}: {heading}: {row['steps']} steps "
        f"({'reached the goal' if row['success'] else 'step limit'}), "
        f"{n} collision{'' if n == 1 else 's'}"
    )
