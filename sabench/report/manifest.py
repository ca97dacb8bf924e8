"""The report folder's manifest: which files a report wrote, so that nothing else is overwritten.

Every report folder holds ``manifest.json``, the list of the files the report wrote there (those
of its per-source sub-folders included), as paths relative to the folder. A new report into a
folder:

- refuses, before writing anything, a folder that holds a file no manifest lists (a user's own
  README, a sweep's job folders), naming a few, unless forced; an empty or new folder is fine;
- leaves alone a sub-folder holding a manifest of its own: that is another report nested inside
  (``reports/controllers/`` inside ``reports/``), which the outer report neither counts as
  foreign nor deletes from, and which a report into the sub-folder treats as its own;
- compiles into a staging folder inside the target, so a report that fails half-way changes
  nothing, then moves its files into place, removes the files of the old manifest it did not
  write again, and writes the new manifest.

A forced report overwrites files of the same name and deletes nothing that no manifest lists.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TypeVar

from sabench.errors import ResultsError
from sabench.runner.io import atomic_write_text

#: The manifest's file name, in every report folder.
MANIFEST = "manifest.json"
#: Prefix and suffix of the staging folder a report is compiled into (``*.tmp`` is git-ignored).
STAGING_PREFIX, STAGING_SUFFIX = ".sabench-report-", ".tmp"
#: How many foreign files an error names before it gives a count.
SHOWN = 3

T = TypeVar("T")


class ReportFolderError(ResultsError):
    """The output folder holds files that are not the report's to overwrite."""


def _is_staging(path: Path) -> bool:
    return path.name.startswith(STAGING_PREFIX) and path.name.endswith(STAGING_SUFFIX)


def read_manifest(folder: Path) -> set[str] | None:
    """The files the manifest of ``folder`` lists (None: the folder has no manifest).

    Raises:
        ReportFolderError: if the manifest cannot be read.
    """
    file = folder / MANIFEST
    if not file.exists():
        return None
    try:
        data = json.loads(file.read_text())
        files = data["files"]
        if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
            raise TypeError("'files' is not a list of paths")
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ReportFolderError(
            f"{file} is unreadable ({type(err).__name__}: {err}); remove it, or pass --force to "
            "write the report anyway"
        ) from err
    return set(files)


def _walk(folder: Path) -> Iterator[Path]:
    """Every file under ``folder``, skipping nested reports (a sub-folder with a manifest) and
    staging folders; the folder's own manifest included."""
    for entry in sorted(folder.iterdir()):
        if entry.is_dir() and not entry.is_symlink():
            if _is_staging(entry) or (entry / MANIFEST).exists():
                continue
            yield from _walk(entry)
        else:
            yield entry


def nested_reports(folder: Path) -> list[Path]:
    """The sub-folders of ``folder`` (at any depth) that hold a report of their own."""
    found: list[Path] = []

    def visit(directory: Path) -> None:
        for entry in sorted(directory.iterdir()):
            if not entry.is_dir() or entry.is_symlink() or _is_staging(entry):
                continue
            if (entry / MANIFEST).exists():
                found.append(entry)
            else:
                visit(entry)

    visit(folder)
    return found


def foreign_files(folder: Path, owned: set[str]) -> list[str]:
    """Files under ``folder`` that neither ``owned`` nor a nested report's manifest lists."""
    if not folder.is_dir():
        return []
    out = []
    for path in _walk(folder):
        rel = path.relative_to(folder).as_posix()
        if rel != MANIFEST and rel not in owned:
            out.append(rel)
    return out


def _inside_nested(folder: Path, rel: str) -> bool:
    """Whether ``folder / rel`` lies in a sub-folder that holds a report of its own."""
    parent = (folder / rel).parent
    while parent != folder and folder in parent.parents:
        if (parent / MANIFEST).exists():
            return True
        parent = parent.parent
    return False


def check_folder(folder: Path, subfolders: Sequence[str] = (), force: bool = False) -> set[str]:
    """Check that a report may be written into ``folder``; return the files it owns there.

    Args:
        folder: The output folder (it may not exist yet).
        subfolders: The sub-folders the report will write (one per source of a report of
            several).
        force: Write into a folder that holds files no manifest lists.

    Returns:
        The files the folder's manifest lists (empty for a new folder or none).

    Raises:
        ReportFolderError: if ``folder`` is a file, a sub-folder to write holds another report,
            or (unless ``force``) the folder holds files no manifest lists.
    """
    if folder.exists() and not folder.is_dir():
        raise ReportFolderError(
            f"report folder {folder} is a file; give --out a folder (a new one or a report's)"
        )
    if not folder.exists():
        return set()
    try:
        owned = read_manifest(folder)
    except ReportFolderError:
        if not force:
            raise
        owned = None
    for name in subfolders:
        if name and (folder / name / MANIFEST).exists():
            raise ReportFolderError(
                f"{folder / name} holds another report (its own {MANIFEST}), and this report "
                f"writes its source '{name}' there; choose another --out or remove that folder"
            )
    foreign = foreign_files(folder, owned or set())
    if foreign and not force:
        shown = ", ".join(foreign[:SHOWN]) + (
            f" and {len(foreign) - SHOWN} more" if len(foreign) > SHOWN else ""
        )
        what = (
            f"{len(foreign)} file(s) and no {MANIFEST}"
            if owned is None
            else f"{len(foreign)} file(s) that its {MANIFEST} does not list"
        )
        raise ReportFolderError(
            f"report folder {folder} holds {what} ({shown}); they are not the report's to "
            "overwrite: choose a new or empty --out folder, or pass --force to write into it anyway"
        )
    return owned or set()


def _staged_files(staging: Path) -> list[str]:
    return sorted(p.relative_to(staging).as_posix() for p in staging.rglob("*") if p.is_file())


def _remove_empty_parents(folder: Path, path: Path) -> None:
    parent = path.parent
    while parent != folder and folder in parent.parents:
        try:
            parent.rmdir()
        except OSError:
            return
        parent = parent.parent


def publish(staging: Path, folder: Path, old: set[str], sources: Sequence[Path]) -> list[str]:
    """Move the staged report into ``folder``, remove what only the old report wrote, write the
    manifest; return the files written (relative to ``folder``)."""
    new = _staged_files(staging)
    for rel in new:
        dest = folder / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.replace(staging / rel, dest)
    for rel in sorted(old - set(new)):
        path = folder / rel
        if rel == MANIFEST or _inside_nested(folder, rel) or not path.is_file():
            continue
        path.unlink()
        _remove_empty_parents(folder, path)
    manifest = {
        "written_by": "python -m sabench.report",
        "sources": [str(s) for s in sources],
        "files": new,
    }
    atomic_write_text(folder / MANIFEST, json.dumps(manifest, indent=2) + "\n")
    return new


def write_report(
    folder: Path,
    sources: Sequence[Path],
    build: Callable[[Path], T],
    subfolders: Sequence[str] = (),
    force: bool = False,
) -> T:
    """Check ``folder``, run ``build(staging)`` and publish what it wrote there into ``folder``.

    Nothing in ``folder`` changes unless ``build`` returns: a report that raises half-way leaves
    the folder (and an earlier report in it) as it was.

    Args:
        folder: The output folder.
        sources: The reported folders (recorded in the manifest).
        build: Writes the report into the folder it is given; its result is returned.
        subfolders: The sub-folders the report will write (see :func:`check_folder`).
        force: See :func:`check_folder`.

    Raises:
        ReportFolderError: see :func:`check_folder`.
    """
    old = check_folder(folder, subfolders, force)
    created = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    for leftover in folder.iterdir():  # a staging folder of a report killed over an hour ago
        if (
            leftover.is_dir()
            and _is_staging(leftover)
            and leftover.stat().st_mtime < time.time() - 3600
        ):
            shutil.rmtree(leftover, ignore_errors=True)
    staging = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, suffix=STAGING_SUFFIX, dir=folder))
    try:
        result = build(staging)
        publish(staging, folder, old, sources)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        if created:
            with contextlib.suppress(OSError):
                folder.rmdir()  # only if the report wrote nothing into the new folder
    return result
