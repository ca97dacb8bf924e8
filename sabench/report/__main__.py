"""``python -m sabench.report [PATH ...] [--out DIR]``: the report of every job under each PATH.

PATH defaults to the newest run or sweep under ``outputs/``; DIR defaults to ``reports/``. With
several PATHs each gets a sub-folder of DIR and ``DIR/README.md`` covers them all, with the
paper-claims scorecard computed over them (``make report`` does this for the paper presets).
Exit status: 0 all jobs complete; 3 some jobs failed or are missing (the report says which and
still covers the others); 2 the results cannot be reported (none, mixed schemas, duplicates).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sabench.errors import ResultsError
from sabench.report import compile_report


def latest_run(outputs: Path) -> Path:
    """The most recently modified run or sweep folder under ``outputs``.

    Raises:
        ResultsError: if there is none.
    """
    candidates = [
        p for kind in ("multirun", "run") for p in (outputs / kind).glob("*") if p.is_dir()
    ]
    if not candidates:
        raise ResultsError(
            f"no run under {outputs}/ (run `python -m sabench.run` first, or give a PATH)"
        )
    return max(candidates, key=lambda p: p.stat().st_mtime)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m sabench.report", description=__doc__)
    parser.add_argument("path", nargs="*", type=Path, help="run or sweep folders")
    parser.add_argument("--out", type=Path, default=Path("reports"), help="output folder")
    parser.add_argument("--seed", type=int, default=0, help="seed of the bootstrap")
    parser.add_argument("--boot", type=int, default=2000, help="bootstrap resamples")
    args = parser.parse_args(argv)
    try:
        sources = args.path or [latest_run(Path("outputs"))]
        jobs = compile_report(sources, args.out, seed=args.seed, n_boot=args.boot)
    except ResultsError as err:
        print(f"sabench.report: error: {err}", file=sys.stderr)
        return 2
    bad = [j for j in jobs if j.status != "complete"]
    names = ", ".join(str(s) for s in sources)
    print(f"wrote {args.out / 'README.md'} and its tables from {names} ({len(jobs)} jobs)")
    for job in bad:
        print(f"sabench.report: job {job.name} is {job.status}: {job.error}", file=sys.stderr)
    return 3 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
