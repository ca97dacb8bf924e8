"""The state of a job folder, read from its ``status.json`` and checked against its checksums.

``status.json`` is the completion marker. It is written first as ``running``, and last as
``complete`` with the SHA-256 of every result file. A job that raised writes ``failed`` with its
traceback, and one stopped by Ctrl-C writes ``interrupted``. A job killed with SIGKILL stays
``running``. So a folder whose marker does not say ``complete``, or whose files no longer match
their checksums, holds no result, and a resumed sweep runs that job again.

States:

==============  =============================================================================
``empty``       no ``status.json``: the job never started (or only Hydra's ``.hydra/`` exists)
``running``     started and never finished: killed, or still running in another process
``failed``      raised an exception (``error`` and ``traceback`` in status.json)
``interrupted`` stopped by Ctrl-C (KeyboardInterrupt)
``corrupt``     status.json unreadable, or a result file missing or not matching its checksum
``complete``    every result file is present and matches its checksum
==============  =============================================================================
"""

from __future__ import annotations

import datetime as dt
import json
import os
import socket
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sabench.errors import ResultsError
from sabench.runner.io import atomic_write_json, sha256

#: Files a job may write besides Hydra's ``.hydra/`` folder; removed before a job is re-run.
JOB_FILES: tuple[str, ...] = (
    "status.json",
    "episodes.csv",
    "episodes.csv.xz",
    "metadata.json",
    "steps.csv",
    "inloop.csv",
    "horizons.csv",
    "horizon_episodes.csv",
)

#: Config keys that change no result and may differ when a sweep is resumed.
RESUME_NEUTRAL: frozenset[str] = frozenset({"progress", "compress"})


@dataclass(frozen=True)
class JobState:
    """What a job folder holds.

    Attributes:
        state: One of the states in the module docstring.
        reason: Why it is not complete (empty when it is).
        status: The parsed status.json (empty when there is none or it is unreadable).
    """

    state: str
    reason: str = ""
    status: dict[str, Any] | None = None


def job_state(folder: Path) -> JobState:
    """Read and verify the completion marker of ``folder``."""
    marker = folder / "status.json"
    if not marker.exists():
        return JobState("empty", "no status.json: the job never started")
    try:
        status = json.loads(marker.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        return JobState("corrupt", f"status.json unreadable: {err}")
    state = status.get("status")
    if state in ("failed", "interrupted"):
        return JobState(state, str(status.get("error", "")), status)
    if state != "complete":
        return JobState("running", "started but never finished", status)
    files = status.get("files") or {}
    if not files:
        return JobState("corrupt", "status.json lists no result files", status)
    for name, digest in files.items():
        file = folder / name
        if not file.exists():
            return JobState("corrupt", f"{name} is missing", status)
        if sha256(file) != digest:
            return JobState("corrupt", f"{name} does not match its checksum", status)
    return JobState("complete", "", status)


def _metadata(folder: Path) -> dict[str, Any]:
    try:
        meta = json.loads((folder / "metadata.json").read_text())
    except (OSError, json.JSONDecodeError):
        return {}
    return meta if isinstance(meta, dict) else {}


def recorded_config(folder: Path) -> dict[str, Any] | None:
    """The resolved config a complete job recorded in its metadata.json (None: none readable)."""
    config = _metadata(folder).get("config")
    return config if isinstance(config, dict) else None


def recorded_git(folder: Path) -> dict[str, Any] | None:
    """The git commit and dirty flag a complete job recorded (None: none readable)."""
    git = _metadata(folder).get("git")
    return git if isinstance(git, dict) else None


def _flat(node: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(node, dict):
        out: dict[str, Any] = {}
        for key, value in node.items():
            out.update(_flat(value, f"{prefix}{key}."))
        return out
    return {prefix[:-1]: node}


def config_changes(old: dict[str, Any], new: dict[str, Any], limit: int = 3) -> list[str]:
    """``key: old -> new`` for every setting that differs, leaving out :data:`RESUME_NEUTRAL`."""
    a, b = _flat(old), _flat(new)
    changes = []
    for key in sorted(set(a) | set(b)):
        if key.split(".", 1)[0] in RESUME_NEUTRAL:
            continue
        if a.get(key, "<absent>") != b.get(key, "<absent>"):
            changes.append(f"{key}: {a.get(key, '<absent>')!r} -> {b.get(key, '<absent>')!r}")
    return (
        changes if len(changes) <= limit else [*changes[:limit], f"... {len(changes) - limit} more"]
    )


#: Result files that only a job writes; a folder with one and no status.json is not sabench's.
RESULT_NAMES: tuple[str, ...] = ("episodes.csv", "episodes.csv.xz", "horizons.csv")


def check_folder(folder: Path, config: dict[str, Any]) -> JobState:
    """The state of a job folder about to run a job of ``config``, refusing what must be kept.

    Raises:
        ResultsError: if the folder holds a complete job of another config (naming the keys
            that changed), is being run by a live process on this machine, or holds result
            files with no completion marker.
    """
    state = job_state(folder)
    if state.state == "complete":
        old = recorded_config(folder)
        changes = config_changes(old or {}, config)
        if old is None or changes:
            raise ResultsError(
                f"{folder} holds a complete job of another config"
                f" ({'; '.join(changes) or 'no readable config'}); results are never "
                "overwritten: choose a new hydra.sweep.dir (or hydra.run.dir) or remove that folder"
            )
    elif (alive := live_owner(state)) is not None:
        raise ResultsError(
            f"{folder} is being run by {alive}: is the same sweep running already? Wait for it "
            "or stop it, then run this command again"
        )
    elif state.state == "empty" and any((folder / n).exists() for n in RESULT_NAMES):
        raise ResultsError(
            f"{folder} holds result files but no status.json; they are not sabench's to "
            "overwrite: choose another folder or remove them"
        )
    return state


def mark_failed(folder: Path, err: BaseException, started: str | None = None) -> None:
    """Write the ``failed`` (or, for Ctrl-C, ``interrupted``) marker with the traceback.

    Call it from the ``except`` block that caught ``err``.
    """
    marker = {
        "status": "interrupted" if isinstance(err, KeyboardInterrupt) else "failed",
        "error": f"{type(err).__name__}: {err}",
        "traceback": traceback.format_exc(),
    }
    if started is not None:
        marker["started"] = started
    marker["ended"] = dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
    atomic_write_json(folder / "status.json", marker)


def clear_job(folder: Path) -> None:
    """Remove what an unfinished or failed run of a job left (never Hydra's ``.hydra/``)."""
    for name in JOB_FILES:
        (folder / name).unlink(missing_ok=True)
    for tmp in folder.glob(".*.tmp"):
        tmp.unlink(missing_ok=True)


def owner() -> dict[str, Any]:
    """Who runs a job: written into the ``running`` marker."""
    return {"host": socket.gethostname(), "pid": os.getpid()}


def live_owner(state: JobState) -> str | None:
    """``pid N on HOST`` if a ``running`` job's process is alive on this machine, else None.

    A job killed by SIGKILL leaves ``running`` behind with a dead pid: that one may be re-run.
    One whose process still lives (the same sweep started twice) must not be cleared under it.
    A marker from another host cannot be checked from here and is treated as stale.
    """
    status = state.status or {}
    if state.state != "running" or status.get("host") != socket.gethostname():
        return None
    pid = status.get("pid")
    if not isinstance(pid, int) or pid == os.getpid():
        return None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return None
    except PermissionError:
        pass  # alive, owned by someone else
    return f"pid {pid} on {status['host']}"
