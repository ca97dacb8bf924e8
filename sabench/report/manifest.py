"""The report folder's manifest: which files a report wrote, so that nothing else is overwritten.

Every report folder holds ``manifest.json``, the list of the files the report wrote there (those
of its per-source sub-folders included), as paths relative to the folder. A new report into a
folder:

- refuses, before writing anything, a folder that holds a file no manifest lists (a user's own
  README, a sweep's job folders), naming a few, unless forced; an empty or new folder is fine;
- leaves alone a sub-folder holding a manifest of its own: that is another report nested inside
  (``reports/controllers/`` inside ``reports/``), which the outer report neither counts as
  foreign nor deletes from, and which a report into the sub-folder treats as its own;
- compiles into a staging folder inside the target, so a report that fails while it compiles
  changes nothing, then moves its files into place (under a manifest of the old and new files,
  with Ctrl-C held back), removes the files of the old manifest it did not write again, and
  writes the new manifest.

Only a ``manifest.json`` this package wrote counts as a manifest, and only its entries inside the
folder; nothing is written or removed through a symbolic link.

A forced report overwrites files of the same name and deletes nothing that no manifest lists.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TypeVar

from sabench.errors import ResultsError
from sabench.io import atomic_write_text

#: The manifest's file name, in every report folder.
MANIFEST = "manifest.json"
#: Prefix and suffix of the staging folder a report is compiled into (``*.tmp`` is git-ignored).
STAGING_PREFIX, STAGING_SUFFIX = ".sabench-report-", ".tmp"
#: How many foreign files an error names before it gives a count.
SHOWN = 3
#: What a report's manifest says it was written by.
WRITTEN_BY = "python -m sabench.report"
#: The commands of this package that write folders under a manifest: the report, and the
#: gallery of watched episodes (``reports/watch/``, which ``make report`` leaves alone). A
#: ``manifest.json`` that names another writer is a user's file like any other.
WRITERS: tuple[str, ...] = (WRITTEN_BY, "python -m sabench.watch.gallery")

T = TypeVar("T")


class ReportFolderError(ResultsError):
    """The output folder holds files that are not the report's to overwrite."""


def _is_staging(path: Path) -> bool:
    return path.name.startswith(STAGING_PREFIX) and path.name.endswith(STAGING_SUFFIX)


def is_report_manifest(file: Path) -> bool:
    """Whether ``file`` is a manifest this package wrote (a user's ``manifest.json`` is not)."""
    if not file.is_file() or file.is_symlink():
        return False
    try:
        data = json.loads(file.read_text())
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and data.get("written_by") in WRITERS


def _safe_entry(rel: object) -> bool:
    """A manifest entry names a file inside its folder: relative, no ``..``, not the manifest."""
    if not isinstance(rel, str) or not rel or "\\" in rel:
        return False
    path = Path(rel)
    return not path.is_absolute() and ".." not in path.parts and rel != MANIFEST


def read_manifest(folder: Path) -> set[str] | None:
    """The files the manifest of ``folder`` lists (None: the folder has no report manifest).

    A ``manifest.json`` that this package did not write is no manifest: it is one of the
    folder's own files.

    Raises:
        ReportFolderError: if the report manifest cannot be read or names a file outside its
            folder.
    """
    file = folder / MANIFEST
    if not is_report_manifest(file):
        return None
    try:
        files = json.loads(file.read_text())["files"]
        if not isinstance(files, list) or not all(_safe_entry(f) for f in files):
            raise TypeError("'files' is not a list of paths inside the folder")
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
            if _is_staging(entry) or is_report_manifest(entry / MANIFEST):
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
            if is_report_manifest(entry / MANIFEST):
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
    ours = is_report_manifest(folder / MANIFEST)
    for path in _walk(folder):
        rel = path.relative_to(folder).as_posix()
        if (rel != MANIFEST or not ours) and rel not in owned:
            out.append(rel)
    return out


def _inside_nested(folder: Path, rel: str) -> bool:
    """Whether ``folder / rel`` lies in a sub-folder that holds a report of its own."""
    parent = (folder / rel).parent
    while parent != folder and folder in parent.parents:
        if is_report_manifest(parent / MANIFEST):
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
        if name and is_report_manifest(folder / name / MANIFEST):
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


def _through_link(folder: Path, rel: str) -> bool:
    """Whether ``folder / rel`` or a folder on the way to it is a symbolic link."""
    path = folder
    for part in Path(rel).parts:
        path = path / part
        if path.is_symlink():
            return True
    return False


def _write_manifest(
    folder: Path, files: Sequence[str], sources: Sequence[Path], written_by: str = WRITTEN_BY
) -> None:
    manifest = {"written_by": written_by, "sources": [str(s) for s in sources], "files": files}
    atomic_write_text(folder / MANIFEST, json.dumps(manifest, indent=2) + "\n")


@contextlib.contextmanager
def _no_interrupt() -> Iterator[None]:
    """Hold Ctrl-C back while files move (it arrives when they are in place)."""
    try:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    except (AttributeError, ValueError, OSError):  # not the main thread, or no such call
        yield
        return
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def publish(
    staging: Path,
    folder: Path,
    old: set[str],
    sources: Sequence[Path],
    written_by: str = WRITTEN_BY,
) -> list[str]:
    """Move the staged report into ``folder``, remove what only the old report wrote, write the
    manifest; return the files written (relative to ``folder``).

    A manifest of the old and the new files is written first, so that a publish cut short (a
    full disk, a kill) leaves a folder whose every file a manifest lists: the next report
    rewrites it instead of refusing it. Nothing is written or removed through a symbolic link.

    Raises:
        ReportFolderError: if a file to write lies behind a symbolic link.
    """
    new = _staged_files(staging)
    linked = [rel for rel in new if _through_link(folder, rel)]
    if linked:
        raise ReportFolderError(
            f"report folder {folder}: {linked[0]} lies behind a symbolic link; the report does "
            "not write through links: choose a new --out folder"
        )
    with _no_interrupt():
        _write_manifest(folder, sorted(old | set(new)), sources, written_by)
        for rel in new:
            dest = folder / rel
            dest.parent.mkdir(parents=True, exist_ok=True)
            os.replace(staging / rel, dest)
        for rel in sorted(old - set(new)):
            path = folder / rel
            if _inside_nested(folder, rel) or _through_link(folder, rel) or not path.is_file():
                continue
            path.unlink()
            _remove_empty_parents(folder, path)
        _write_manifest(folder, new, sources, written_by)
    return new


def write_report(
    folder: Path,
    sources: Sequence[Path],
    build: Callable[[Path], T],
    subfolders: Sequence[str] = (),
    force: bool = False,
    written_by: str = WRITTEN_BY,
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
        written_by: The command the manifest names (one of :data:`WRITERS`).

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
        publish(staging, folder, old, sources, written_by)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        if created:
            with contextlib.suppress(OSError):
                folder.rmdir()  # only if the report wrote nothing into the new folder
    return result
