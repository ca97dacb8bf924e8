"""A job folder's contract: what its ``status.json`` says, checked against its checksums, and
whether the job a ``running`` marker names still runs.

The ground floor of the package (the standard library, :mod:`sabench.errors` and
:mod:`sabench.io`): the runner writes job folders (:mod:`sabench.runner.job`, with the markers
of :mod:`sabench.runner.status`), while the preflight (:mod:`sabench.preflight`,
:mod:`sabench.sweeps`) and the report (:mod:`sabench.report.collect`) read them from here,
without importing the runner.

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

A ``running`` marker names who runs the job: host, pid and, under Slurm, the Slurm job
(:func:`owner`). Before a job is cleared to run again, :func:`live_owner` asks the pid (same
host) or Slurm (``squeue``) whether that owner still runs it, and refuses a marker it cannot tell
about (another host and no Slurm job) instead of clearing a job that may still be running
(:func:`check_folder`).
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sabench.errors import ResultsError
from sabench.io import sha256

__all__ = [
    "ADDED_DEFAULTS",
    "JOB_FILES",
    "RESULT_NAMES",
    "RESUME_NEUTRAL",
    "SLURM_ENDED",
    "JobState",
    "check_folder",
    "config_changes",
    "job_state",
    "live_owner",
    "owner",
    "recorded_config",
    "recorded_git",
    "slurm_ids",
]

#: Files a job may write besides Hydra's ``.hydra/`` folder; removed before a job is re-run.
JOB_FILES: tuple[str, ...] = (
    "status.json",
    "episodes.csv",
    "episodes.csv.xz",
    "metadata.json",
    "steps.csv",
    "inloop.csv",
    "coverage_inloop.csv",
    "horizons.csv",
    "horizon_episodes.csv",
)

#: Config keys that change no result and may differ when a sweep is resumed.
RESUME_NEUTRAL: frozenset[str] = frozenset({"progress", "compress", "objective"})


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


#: Keys added since results were first recorded, with the value that gives the episodes of
#: before: a job recorded without one is the same job as one with it at this value.
ADDED_DEFAULTS: dict[str, Any] = {
    "env.n_oagents": 1,
    "estimator.track_oagents": True,
    # Before tracks survived gaps every gap started a new track (kalman excepted: its filter
    # coasted across any gap, which no value of max_gap reproduces).
    "estimator.max_gap": 0,
    "env.stay_action": False,
    "perception.name": "independent",
    "perception.share": "detections",
    # Before meetings were events a shared ride collided at every step.
    "env.oagent_conflicts": "every_step",
}
#: Keys added since that change no episode while another key has a value: the same job at any
#: value then (the o-agent conflict rule with one o-agent).
ADDED_NEUTRAL_WHEN: dict[str, tuple[str, Any]] = {"env.oagent_conflicts": ("env.n_oagents", 1)}


def config_changes(old: dict[str, Any], new: dict[str, Any], limit: int = 3) -> list[str]:
    """``key: old -> new`` for every setting that differs, leaving out :data:`RESUME_NEUTRAL`."""
    a, b = _flat(old), _flat(new)
    changes = []
    for key in sorted(set(a) | set(b)):
        if key.split(".", 1)[0] in RESUME_NEUTRAL:
            continue
        old_value, new_value = a.get(key, "<absent>"), b.get(key, "<absent>")
        if (old_value, new_value) in (("<absent>", None), (None, "<absent>")):
            continue  # a key added since (or dropped), left null: the same job
        if (
            "<absent>" in (old_value, new_value)
            and key in ADDED_DEFAULTS
            and ADDED_DEFAULTS[key] in (old_value, new_value)
        ):
            continue  # a key added since, at the value that gives the jobs of before
        if "<absent>" in (old_value, new_value) and key in ADDED_NEUTRAL_WHEN:
            other, value = ADDED_NEUTRAL_WHEN[key]
            if a.get(other, value) == value and b.get(other, value) == value:
                continue  # a key added since that changes nothing here
        if old_value != new_value:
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
            that changed), is still being run (a live process on this machine, a live Slurm
            job) or cannot be told not to be (:func:`live_owner`), or holds result files with
            no completion marker.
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
    elif (alive := live_owner(state, folder)) is not None:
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


# Who runs a ``running`` job, and whether it still runs.


def slurm_ids() -> dict[str, Any] | None:
    """This process's Slurm job, from the environment Slurm sets (None: not in a Slurm job).

    ``job_id`` is ``SLURM_JOB_ID``; an element of a job array adds ``array_job_id`` and
    ``array_task_id``, a requeued job its ``restart_count``, and ``cluster`` the cluster's name.
    """
    job = os.environ.get("SLURM_JOB_ID")
    if not job:
        return None
    ids: dict[str, Any] = {"job_id": job}
    array, task = os.environ.get("SLURM_ARRAY_JOB_ID"), os.environ.get("SLURM_ARRAY_TASK_ID")
    if array and task:
        ids.update(array_job_id=array, array_task_id=task)
    restarts = os.environ.get("SLURM_RESTART_COUNT", "")
    ids["restart_count"] = int(restarts) if restarts.isdigit() else 0
    if os.environ.get("SLURM_CLUSTER_NAME"):
        ids["cluster"] = os.environ["SLURM_CLUSTER_NAME"]
    return ids


def owner() -> dict[str, Any]:
    """Who runs a job: written into the ``running`` marker (host, pid and any Slurm job)."""
    out: dict[str, Any] = {"host": socket.gethostname(), "pid": os.getpid()}
    slurm = slurm_ids()
    if slurm is not None:
        out["slurm"] = slurm
    return out


#: Slurm job states after which none of the job's processes runs (``squeue -o %T``).
SLURM_ENDED: frozenset[str] = frozenset(
    {
        "BOOT_FAIL",
        "CANCELLED",
        "COMPLETED",
        "DEADLINE",
        "FAILED",
        "NODE_FAIL",
        "OUT_OF_MEMORY",
        "PREEMPTED",
        "REVOKED",
        "TIMEOUT",
    }
)


#: The way out of a marker whose liveness cannot be told.
_REMOVE = "if you know that job has ended, remove that status.json and run this command again"


def _slurm_spec(slurm: dict[str, Any]) -> str:
    """The id ``squeue -j`` takes: ``ARRAY_TASK`` for an array element, else the job id."""
    if slurm.get("array_job_id") and slurm.get("array_task_id") not in (None, ""):
        return f"{slurm['array_job_id']}_{slurm['array_task_id']}"
    return str(slurm["job_id"])


def _squeue(spec: str) -> subprocess.CompletedProcess[str] | None:
    """``squeue`` on one job, in every state (None: no ``squeue`` on PATH)."""
    exe = shutil.which("squeue")
    if exe is None:
        return None
    return subprocess.run(
        [exe, "--noheader", "--states=all", f"--jobs={spec}", "--format=%T"],
        capture_output=True,
        text=True,
        timeout=90,
        check=False,
    )


def _slurm_cluster() -> str | None:
    """The ClusterName of the Slurm this machine's clients talk to (None: cannot be read)."""
    exe = shutil.which("scontrol")
    if exe is None:
        return None
    try:
        done = subprocess.run(
            [exe, "show", "config"], capture_output=True, text=True, timeout=90, check=False
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    for line in done.stdout.splitlines():
        key, _, value = line.partition("=")
        if key.strip() == "ClusterName":
            return value.strip()
    return None


def _slurm_owner(status: dict[str, Any], marker: str) -> str | None:
    """Ask Slurm whether the job of a ``running`` marker still runs (see :func:`live_owner`)."""
    slurm = status["slurm"]
    if not isinstance(slurm, dict) or not slurm.get("job_id"):
        raise ResultsError(f"{marker} holds an unreadable Slurm job ({slurm!r}); {_REMOVE}")
    spec = _slurm_spec(slurm)
    host = status.get("host", "an unknown host")
    where = f"{marker} says Slurm job {spec} runs this job (on host {host})"
    try:
        done = _squeue(spec)
    except (OSError, subprocess.TimeoutExpired) as err:
        raise ResultsError(f"{where}, and squeue could not be asked ({err}); {_REMOVE}") from None
    if done is None:
        raise ResultsError(
            f"{where}, and there is no squeue here to ask whether it still runs: run this "
            f"command where the Slurm commands reach that cluster; {_REMOVE}"
        )
    err = done.stderr.strip()
    if done.returncode != 0 and "invalid job id" not in err.lower():
        why = err.splitlines()[-1] if err else f"exit status {done.returncode}"
        raise ResultsError(f"{where}, and squeue failed ({why}); {_REMOVE}")
    states = {line.split()[0].rstrip("+").upper() for line in done.stdout.splitlines() if line}
    alive = sorted(states - SLURM_ENDED)
    if alive:
        return f"Slurm job {spec} ({', '.join(alive)}, host {host}; `scancel {spec}` stops it)"
    cluster = slurm.get("cluster")
    if cluster and (here := _slurm_cluster()) != cluster:
        raise ResultsError(
            f"{where} of cluster {cluster}, but the Slurm reached from here is "
            f"{here or 'unknown (scontrol show config failed)'}: run this command where the "
            f"Slurm commands reach {cluster}; {_REMOVE}"
        )
    return None


def live_owner(state: JobState, folder: Path | None = None) -> str | None:
    """Who still runs a ``running`` job (``pid N on HOST``, ``Slurm job J (RUNNING, host H; ...)``),
    or None if nobody does and the job may be cleared and run again.

    - A marker with a Slurm job (written by a job under Slurm, :func:`owner`) is asked of Slurm
      (``squeue``): pending, running, suspended or completing is alive; ended (completed,
      cancelled, failed, timed out...) or unknown to Slurm is not. When the job is this
      process's own (the same ``SLURM_JOB_ID``), the pid is checked on the same host instead.
    - A marker without one, from this host: alive while its pid lives. A job killed by SIGKILL
      leaves ``running`` behind with a dead pid: that one may be re-run.
    - A marker without one from another host cannot be checked from here. One that names no
      host at all (no sabench job writes such a marker) is stale.

    Raises:
        ResultsError: when liveness cannot be told (another host and no Slurm job; no
            ``squeue`` here or ``squeue`` failing; a marker of another Slurm cluster), naming the
            file, the host and what to do, rather than clearing a job that may still run.
    """
    status = state.status or {}
    if state.state != "running":
        return None
    marker = str(folder / "status.json") if folder is not None else "status.json"
    host = status.get("host")
    here = socket.gethostname()
    slurm = status.get("slurm")
    if slurm is not None:
        mine = slurm_ids()
        same_job = (
            isinstance(slurm, dict)
            and slurm.get("job_id")
            and mine is not None
            and _slurm_spec(slurm) == _slurm_spec(mine)
            and slurm.get("cluster") == mine.get("cluster")
        )
        if not same_job:
            return _slurm_owner(status, marker)
        if host != here:
            if int(slurm.get("restart_count") or 0) < mine["restart_count"]:
                return None  # written before this job was requeued: that run has ended
            raise ResultsError(
                f"{marker} says this very Slurm job ({_slurm_spec(mine)}) runs it on host "
                f"{host}, which cannot be checked from {here}; {_REMOVE}"
            )
    elif host is None:
        return None  # names no owner at all: not written by a job that could still run
    elif host != here:
        raise ResultsError(
            f"{marker} says the job is running on host {host} (pid "
            f"{status.get('pid', '?')}) with no Slurm job to ask, which cannot be checked from "
            f"{here}: if it still runs there, wait for it; {_REMOVE}"
        )
    pid = status.get("pid")
    if not isinstance(pid, int) or pid == os.getpid():
        return None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return None
    except PermissionError:
        pass  # alive, owned by someone else
    return f"pid {pid} on {host}"
