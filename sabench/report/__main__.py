"""``python -m sabench.report [PATH ...] [--out DIR] [--force] [--scorecard]``: the report of every
job under each PATH.

PATH defaults to the newest run or sweep under ``outputs/`` (wherever ``hydra.sweep.dir`` or
``hydra.run.dir`` put it inside ``outputs/``). DIR defaults to ``PATH/report/``, the
report of a single PATH beside the jobs it reports; a report of several PATHs needs ``--out DIR``:
each PATH gets a sub-folder of DIR and ``DIR/README.md`` covers them all.

``README.md`` opens with what each PATH varied (keys and values, episodes per cell) and its
headline result, then its sections. The paper-claims scorecard (``scorecard.csv``) comes only
where a PATH has the shape of a paper figure (Fig. 4: sizes x radii; Fig. 5: sizes beside the
shortest path; Fig. 6: a horizon study), as ``make report`` has for the paper presets into
``reports/``, or with ``--scorecard``.

Every report folder holds ``manifest.json``, the files the report wrote. A report never
overwrites what it did not write: it refuses (exit status 2, before writing anything) a DIR that
holds files its manifest does not list, naming them, unless ``--force``; a new or empty DIR, or
one holding an earlier report, is fine (the earlier report's files that the new one does not write
again are removed). A sub-folder holding its own manifest is another report and is left alone.

``--then`` starts another report of the same run: ``PATH... --out DIR --then PATH... --out DIR``
(``make report`` writes its four reports so). The sources of every report are compiled side by
side, and nothing is published before all of them have compiled.

While it runs it prints to stderr one line per source as the source is done (jobs, episodes, and
the seconds spent reading, on tables and on figures) and one per report.

Exit status: 0 all jobs complete; 3 some jobs failed, were interrupted or are missing (the report
says which and still covers the others); 2 the results cannot be reported (none, mixed schemas,
duplicates) or DIR holds files that are not the report's.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sabench.errors import ResultsError
from sabench.report import Report, compile_reports
from sabench.report.manifest import SHOWN, foreign_files, read_manifest
from sabench.text import plain

#: The folder of a report written without ``--out``, inside the reported run or sweep folder.
DEFAULT_SUBFOLDER = "report"


def _updated(folder: Path) -> float:
    """When a run or sweep folder last changed: its newest job marker or sweep file.

    A report written into the folder (``report/``) must not make an old sweep the newest.
    """
    markers = [folder / "multirun.yaml", folder / "status.json", *folder.glob("*/status.json")]
    times = [m.stat().st_mtime for m in markers if m.exists()]
    return max(times) if times else folder.stat().st_mtime


def run_folders(outputs: Path) -> list[Path]:
    """Every run or sweep folder under ``outputs``, wherever ``hydra.run.dir`` or
    ``hydra.sweep.dir`` put it: each folder of ``outputs/multirun/`` and ``outputs/run/`` (the
    default places), a folder with ``multirun.yaml`` (a sweep elsewhere), and a job folder
    (``status.json``) in none of those (a single run elsewhere). Reports and models hold
    neither marker."""
    if not outputs.is_dir():
        return []
    found = {p for kind in ("multirun", "run") for p in (outputs / kind).glob("*") if p.is_dir()}
    found |= {p.parent for p in outputs.rglob("multirun.yaml")}
    runs = [
        p.parent
        for p in outputs.rglob("status.json")
        if p.parent not in found and not any(folder in p.parents for folder in found)
    ]
    return sorted(found | set(runs))


def latest_run(outputs: Path) -> Path:
    """The run or sweep folder under ``outputs`` (:func:`run_folders`) whose jobs changed last.

    Raises:
        ResultsError: if there is none.
    """
    candidates = run_folders(outputs)
    if not candidates:
        raise ResultsError(
            f"no run under {outputs}/ (run `python -m sabench.run` first, or give a PATH)"
        )
    return max(candidates, key=_updated)


def output_folder(sources: list[Path], out: Path | None) -> Path:
    """``--out`` if given, else ``PATH/report/`` of the single PATH.

    Raises:
        ResultsError: for several PATHs without ``--out``.
    """
    if out is not None:
        return out
    if len(sources) > 1:
        raise ResultsError(
            f"{len(sources)} PATHs and no --out: a report of several sources needs its own "
            "folder; add --out DIR (a report of one PATH goes into PATH/report/)"
        )
    return sources[0] / DEFAULT_SUBFOLDER


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m sabench.report",
        description=plain(__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "path", nargs="*", type=Path, help="run or sweep folders (default: the newest in outputs/)"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="the report's folder (default: PATH/report/; required for several PATHs)",
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="write into a folder holding files no report wrote (they are kept, or overwritten "
        "by a report file of the same name)",
    )
    parser.add_argument(
        "--scorecard",
        action="store_true",
        help="add the paper-claims scorecard even where no PATH has a paper figure's shape",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the bootstrap")
    parser.add_argument("--boot", type=int, default=2000, help="bootstrap resamples")
    parser.add_argument(
        "--then",
        action="store_true",
        help="what follows is another report of the same run (its own PATHs and options)",
    )
    return parser


def _segments(argv: list[str]) -> list[list[str]]:
    """The command line cut at each ``--then``: one argument list per report."""
    out: list[list[str]] = [[]]
    for arg in argv:
        if arg == "--then":
            out.append([])
        else:
            out[-1].append(arg)
    return out


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    parser = _parser()
    segments = _segments(sys.argv[1:] if argv is None else list(argv))
    parsed = [parser.parse_args(part) for part in segments]
    try:
        specs = []
        for args in parsed:
            sources = args.path or [latest_run(Path("outputs"))]
            out = output_folder(sources, args.out)
            specs.append(
                Report(tuple(sources), out, args.seed, args.boot, args.force, args.scorecard)
            )
        found = compile_reports(specs)
    except ResultsError as err:
        print(f"sabench.report: error: {err}", file=sys.stderr)
        return 2
    status = 0
    for spec, args, jobs in zip(specs, parsed, found, strict=True):
        bad = [j for j in jobs if j.status != "complete"]
        names = ", ".join(str(s) for s in spec.sources)
        print(f"wrote {spec.out_dir / 'README.md'} and its tables from {names} ({len(jobs)} jobs)")
        if args.force:
            kept = foreign_files(spec.out_dir, read_manifest(spec.out_dir) or set())
            if kept:
                shown = ", ".join(kept[:SHOWN]) + (
                    f" and {len(kept) - SHOWN} more" if len(kept) > SHOWN else ""
                )
                print(
                    f"sabench.report: --force kept {len(kept)} file(s) in {spec.out_dir} that no "
                    f"report wrote ({shown}); the next report there needs --force again",
                    file=sys.stderr,
                )
        for job in bad:
            print(f"sabench.report: job {job.name} is {job.status}: {job.error}", file=sys.stderr)
        status = 3 if bad else status
    return status


if __name__ == "__main__":
    sys.exit(main())
