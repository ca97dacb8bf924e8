"""``python -m sabench.watch.gallery SWEEP --out DIR``: GIFs of chosen episodes of a sweep.

The choice is a rule on the sweep's own ``episodes.csv``, never by eye (``make baseline`` runs it
on ``baselines/controllers`` into ``reports/watch/``; ``make report`` leaves that folder alone):

- ``avoided``: among the episodes in which the game controller collides with an x-agent blind
  (radius 0) and not at radius 3, the median by its steps at radius 3 (ties: the smaller
  episode; of ``n`` such episodes, the ``(n - 1) // 2``-th); drawn at radius 3 and, as
  ``blind``, the same episode at radius 0;
- ``estimating``: the radius-3 episode with the most steps in the estimating branch (ties: the
  smaller episode): the estimator at work while an x-agent is hidden.

Each GIF is written by :mod:`sabench.watch` from the job's own config (its overrides), and
``README.md`` beside them says which episode each is and why. The folder is written like a
report's (:mod:`sabench.report.manifest`): under a ``manifest.json`` of its files, refusing a
folder that holds files of someone else's, so a report into the folder above leaves it alone.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path

import pandas as pd

from sabench.errors import ResultsError
from sabench.io import atomic_write_text
from sabench.report.collect import episodes_file
from sabench.report.manifest import WRITERS, write_report
from sabench.text import plain

#: What the gallery's manifest names as its writer.
GALLERY = WRITERS[1]

#: The jobs of the sweep the rule reads: the game controller blind and at radius 3.
BLIND, SEEING = "controller=game,episodes=500,radius=0", "controller=game,episodes=500,radius=3"


def _job(sweep: Path, name: str) -> tuple[pd.DataFrame, list[str]]:
    folder = sweep / name
    file = episodes_file(folder) if folder.is_dir() else None
    if file is None:
        raise ResultsError(f"{folder}: no episodes.csv (the gallery reads {BLIND} and {SEEING})")
    meta = json.loads((folder / "metadata.json").read_text())
    keys = [o for o in meta["overrides"] if o.split("=", 1)[0] not in ("compress", "progress")]
    return pd.read_csv(file).set_index("episode"), keys


def choose(blind: pd.DataFrame, seeing: pd.DataFrame) -> dict[str, tuple[int, str]]:
    """The rule's episodes: name -> (episode, why)."""
    both = seeing.join(blind.add_suffix("_blind"))
    avoided = both[(both["collisions_agent_blind"] > 0) & (both["collisions_agent"] == 0)]
    if avoided.empty:
        raise ResultsError("no episode collides blind and not at radius 3: nothing to show")
    ordered = avoided.reset_index().sort_values(["steps", "episode"])
    pick = ordered.iloc[(len(ordered) - 1) // 2]
    episode = int(pick["episode"])
    why = (
        f"the median by length of the {len(ordered)} episodes with a collision avoided: "
        f"{int(pick['steps'])} steps and no collision at radius 3, "
        f"{int(pick['collisions_agent_blind'])} agent collision(s) blind"
    )
    busy = seeing.reset_index().sort_values(
        ["steps_estimating", "episode"], ascending=[False, True]
    )
    top = busy.iloc[0]
    return {
        "avoided": (episode, why),
        "blind": (episode, "the same episode blind (radius 0)"),
        "estimating": (
            int(top["episode"]),
            f"the most steps in the estimating branch ({int(top['steps_estimating'])})",
        ),
    }


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    parser = argparse.ArgumentParser(
        prog="python -m sabench.watch.gallery",
        description=plain(__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("sweep", type=Path, help="a sweep with the game controller at r = 0, 3")
    parser.add_argument("--out", type=Path, required=True, help="folder of the GIFs")
    args = parser.parse_args(argv)
    from sabench.watch.cli import main as watch

    try:
        blind, blind_keys = _job(args.sweep, BLIND)
        seeing, seeing_keys = _job(args.sweep, SEEING)
        chosen = choose(blind, seeing)
    except (ResultsError, OSError, KeyError) as err:
        print(f"sabench.watch.gallery: error: {err}", file=sys.stderr)
        return 2
    try:
        write_report(
            args.out,
            [args.sweep],
            lambda staging: _draw(staging, args.sweep, chosen, blind_keys, seeing_keys, watch),
            written_by=GALLERY,
        )
    except ResultsError as err:
        print(f"sabench.watch.gallery: error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {args.out / 'README.md'} and {len(chosen)} GIFs")
    return 0


def _draw(
    folder: Path,
    sweep: Path,
    chosen: dict[str, tuple[int, str]],
    blind_keys: list[str],
    seeing_keys: list[str],
    watch: Callable[[list[str]], None],
) -> None:
    """Write each chosen episode's GIF and the README that says why into ``folder``."""
    lines = [
        "# Watched episodes",
        "",
        f"Chosen by rule from `{sweep}` (`python -m sabench.watch.gallery`; the rule is in",
        "its docstring) and drawn by `python -m sabench.watch`:",
        "",
        "| GIF | command | why |",
        "|---|---|---|",
    ]
    for name, (episode, why) in chosen.items():
        keys = blind_keys if name == "blind" else seeing_keys
        gif = folder / f"{name}.gif"
        watch([*keys, "--episode", str(episode), "--out", str(gif)])  # exits on bad input
        command = f"`python -m sabench.watch {' '.join(keys)} --episode {episode} --out {gif.name}`"
        lines.append(f"| ![{name}]({gif.name}) | {command} | {why} |")
    atomic_write_text(folder / "README.md", "\n".join(lines) + "\n")


if __name__ == "__main__":
    sys.exit(main())
