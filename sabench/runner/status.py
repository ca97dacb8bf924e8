"""The runner's writing side of a job folder's ``status.json``: the ``failed`` and
``interrupted`` markers, and clearing what an unfinished run left.

What a folder's state is (:func:`job_state`, :func:`check_folder`, the recorded config and git
commit, who runs a ``running`` job and whether it still does: :func:`live_owner`) lives on the
ground floor, in :mod:`sabench.jobfolder`, where the preflight and the report read it without
importing the runner. Its names are re-exported here for the importers of before.
"""

from __future__ import annotations

import datetime as dt
import traceback
from pathlib import Path

from sabench.io import atomic_write_json
from sabench.jobfolder import (
    ADDED_DEFAULTS,
    JOB_FILES,
    RESULT_NAMES,
    RESUME_NEUTRAL,
    SLURM_ENDED,
    JobState,
    check_folder,
    config_changes,
    job_state,
    live_owner,
    owner,
    recorded_config,
    recorded_git,
    slurm_ids,
)

__all__ = [
    "ADDED_DEFAULTS",
    "JOB_FILES",
    "RESULT_NAMES",
    "RESUME_NEUTRAL",
    "SLURM_ENDED",
    "JobState",
    "check_folder",
    "clear_job",
    "config_changes",
    "job_state",
    "live_owner",
    "mark_failed",
    "owner",
    "recorded_config",
    "recorded_git",
    "slurm_ids",
]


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
