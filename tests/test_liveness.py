"""Who still runs a ``running`` job: its pid on this host, Slurm for a job under Slurm, and a
refusal for a marker from another host that names no Slurm job. No Slurm needed: ``squeue`` is
faked (``jobfolder._squeue``, or a script named ``squeue`` on PATH); ``make test-cluster`` runs the
real one (tests/test_cluster.py)."""

from __future__ import annotations

import json
import os
import socket
import stat
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from sabench import jobfolder
from sabench.errors import ConfigError, ResultsError
from sabench.jobfolder import JobState, check_folder, job_state, live_owner, owner
from sabench.runner import job as job_module
from sabench.runner import run_job
from tests.helpers import tiny_config

FOREIGN = "node-elsewhere-17"
SLURM_ENV = (
    "SLURM_JOB_ID",
    "SLURM_ARRAY_JOB_ID",
    "SLURM_ARRAY_TASK_ID",
    "SLURM_RESTART_COUNT",
    "SLURM_CLUSTER_NAME",
)
#: An element of a job array, as a job under Slurm records it.
ARRAY_TASK = {"job_id": "105", "array_job_id": "100", "array_task_id": "5", "restart_count": 0}


@pytest.fixture(autouse=True)
def _outside_slurm(monkeypatch: pytest.MonkeyPatch) -> None:
    """The same results when the tests themselves run inside a Slurm job."""
    for name in SLURM_ENV:
        monkeypatch.delenv(name, raising=False)


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", ""])
    proc.wait()
    return proc.pid


def _running(folder: Path, **fields: object) -> JobState:
    folder.mkdir(parents=True, exist_ok=True)
    marker = {"status": "running", "started": "2026-01-01T00:00:00+00:00", **fields}
    (folder / "status.json").write_text(json.dumps(marker))
    return job_state(folder)


def _squeue(
    monkeypatch: pytest.MonkeyPatch, returncode: int = 0, stdout: str = "", stderr: str = ""
) -> list[str]:
    """Fake ``squeue``; returns the list of job ids it is asked about."""
    asked: list[str] = []

    def fake(spec: str) -> subprocess.CompletedProcess[str]:
        asked.append(spec)
        return subprocess.CompletedProcess(["squeue"], returncode, stdout, stderr)

    monkeypatch.setattr(jobfolder, "_squeue", fake)
    return asked


def _no_squeue(monkeypatch: pytest.MonkeyPatch) -> None:
    def fail(spec: str) -> None:
        raise AssertionError(f"squeue must not be asked (about {spec})")

    monkeypatch.setattr(jobfolder, "_squeue", fail)


def test_a_job_under_slurm_records_its_slurm_job(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    seen: list[dict[str, object]] = []

    def fake_run(cfg: object, out_dir: Path, *args: object) -> pd.DataFrame:
        seen.append(json.loads((out_dir / "status.json").read_text()))
        return pd.DataFrame()

    monkeypatch.setattr(job_module, "_run", fake_run)
    run_job(tiny_config(), tmp_path / "plain")
    assert "slurm" not in seen[-1] and seen[-1]["pid"] == os.getpid()
    env = {"SLURM_JOB_ID": "105", "SLURM_ARRAY_JOB_ID": "100", "SLURM_ARRAY_TASK_ID": "5"}
    for name, value in {**env, "SLURM_RESTART_COUNT": "2", "SLURM_CLUSTER_NAME": "c1"}.items():
        monkeypatch.setenv(name, value)
    run_job(tiny_config(), tmp_path / "under-slurm")
    assert seen[-1]["status"] == "running" and seen[-1]["host"] == socket.gethostname()
    assert seen[-1]["slurm"] == {**ARRAY_TASK, "restart_count": 2, "cluster": "c1"}
    monkeypatch.delenv("SLURM_ARRAY_JOB_ID")
    assert owner()["slurm"] == {"job_id": "105", "restart_count": 2, "cluster": "c1"}


def test_a_marker_from_another_host_without_slurm_is_refused_not_cleared(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    from sabench.preflight import plan

    _no_squeue(monkeypatch)
    sweep = tmp_path / "sweep"
    folder = sweep / "radius=1,size=8"
    state = _running(folder, host=FOREIGN, pid=4242)
    before = (folder / "status.json").read_bytes()
    marker = str(folder / "status.json")
    with pytest.raises(ResultsError) as err:
        live_owner(state, folder)
    message = str(err.value)
    assert marker in message and f"host {FOREIGN}" in message and "pid 4242" in message
    assert "no Slurm job" in message and "remove that status.json" in message
    with pytest.raises(ConfigError, match=f"running on host {FOREIGN}"):
        plan(["-m", "radius=1", "size=8", f"hydra.sweep.dir={sweep}"])
    assert (folder / "status.json").read_bytes() == before  # not cleared


def test_the_command_line_refuses_a_foreign_marker_in_one_line(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    folder = sweep / "radius=1,size=8"
    _running(folder, host=FOREIGN, pid=4242)
    env = {k: v for k, v in os.environ.items() if k not in SLURM_ENV}
    argv = ["-m", "radius=1", "size=8", f"hydra.sweep.dir={sweep}", "progress=false"]
    done = subprocess.run(
        [sys.executable, "-m", "sabench.run", *argv],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
        check=False,
    )
    assert done.returncode == 2, done.stderr
    assert done.stderr.startswith("sabench: error: ") and len(done.stderr.splitlines()) == 1
    assert f"{folder / 'status.json'} says the job is running on host {FOREIGN}" in done.stderr
    assert job_state(folder).state == "running"


@pytest.mark.parametrize("host", [FOREIGN, socket.gethostname()], ids=["foreign", "this-host"])
@pytest.mark.parametrize("state", ["RUNNING", "PENDING", "SUSPENDED", "COMPLETING", "REQUEUED"])
def test_a_live_slurm_job_is_not_cleared(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, host: str, state: str
) -> None:
    asked = _squeue(monkeypatch, stdout=f"{state}\n")
    folder = tmp_path / "job"
    # The pid is dead: under Slurm the pid says nothing, Slurm does.
    _running(folder, host=host, pid=_dead_pid(), slurm=ARRAY_TASK)
    with pytest.raises(ResultsError, match=rf"is being run by Slurm job 100_5 \({state}, host"):
        check_folder(folder, {})
    assert asked == ["100_5"]  # the array element, not the whole array
    assert job_state(folder).state == "running"


@pytest.mark.parametrize(
    ("returncode", "stdout", "stderr"),
    [
        *[
            (0, f"{s}\n", "")
            for s in ("COMPLETED", "CANCELLED", "FAILED", "TIMEOUT", "NODE_FAIL", "OUT_OF_MEMORY")
        ],
        (0, "", ""),  # no longer in the controller's memory
        (1, "", "slurm_load_jobs error: Invalid job id specified"),
    ],
    ids=["completed", "cancelled", "failed", "timeout", "node-fail", "oom", "gone", "unknown-id"],
)
def test_an_ended_slurm_job_is_cleared_and_run_again(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, returncode: int, stdout: str, stderr: str
) -> None:
    asked = _squeue(monkeypatch, returncode, stdout, stderr)
    folder = tmp_path / "job"
    state = _running(folder, host=FOREIGN, pid=4242, slurm={"job_id": "77", "restart_count": 0})
    assert live_owner(state, folder) is None
    assert asked == ["77"]
    assert job_module.prepare_job_dir(folder, {}) is False
    assert not (folder / "status.json").exists()  # cleared for the re-run


def test_a_job_id_of_another_cluster_is_refused(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    _squeue(monkeypatch, 1, "", "slurm_load_jobs error: Invalid job id specified")
    folder = tmp_path / "job"
    state = _running(folder, host=FOREIGN, pid=1, slurm={"job_id": "77", "cluster": "big"})
    monkeypatch.setattr(jobfolder, "_slurm_cluster", lambda: "small")
    with pytest.raises(ResultsError, match="of cluster big, but the Slurm reached from here is sm"):
        live_owner(state, folder)
    monkeypatch.setattr(jobfolder, "_slurm_cluster", lambda: "big")
    assert live_owner(state, folder) is None


def test_a_failing_squeue_is_refused_with_its_message(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    why = "squeue: error: Unable to contact slurm controller (connect failure)"
    _squeue(monkeypatch, 1, "", why)
    folder = tmp_path / "job"
    state = _running(folder, host=FOREIGN, pid=1, slurm=ARRAY_TASK)
    with pytest.raises(ResultsError) as err:
        live_owner(state, folder)
    message = str(err.value)
    assert f"{folder / 'status.json'} says Slurm job 100_5 runs this job (on host {FOREIGN})" in (
        message
    )
    assert f"squeue failed ({why})" in message and "remove that status.json" in message


def test_without_squeue_a_slurm_marker_is_refused(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    empty = tmp_path / "bin"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    folder = tmp_path / "job"
    state = _running(folder, host=socket.gethostname(), pid=_dead_pid(), slurm=ARRAY_TASK)
    with pytest.raises(ResultsError, match="there is no squeue here to ask whether it still runs"):
        live_owner(state, folder)


def test_squeue_is_asked_about_that_job_in_every_state(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """The real call, to a script named squeue on PATH that records its arguments."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    args = tmp_path / "args"
    script = bin_dir / "squeue"
    script.write_text(f'#!/bin/sh\necho "$@" > {args}\necho SUSPENDED\n')
    script.chmod(script.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    folder = tmp_path / "job"
    state = _running(folder, host=FOREIGN, pid=1, slurm=ARRAY_TASK)
    assert live_owner(state, folder) == (
        f"Slurm job 100_5 (SUSPENDED, host {FOREIGN}; `scancel 100_5` stops it)"
    )
    assert args.read_text().split() == ["--noheader", "--states=all", "--jobs=100_5", "--format=%T"]


def test_this_very_slurm_job_checks_the_pid_on_this_host(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """A marker of the job this process runs in (a sweep run twice in one allocation)."""
    _no_squeue(monkeypatch)
    monkeypatch.setenv("SLURM_JOB_ID", "77")
    folder = tmp_path / "job"
    here = socket.gethostname()
    state = _running(folder, host=here, pid=_dead_pid(), slurm={"job_id": "77"})
    assert live_owner(state, folder) is None
    alive = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        state = _running(folder, host=here, pid=alive.pid, slurm={"job_id": "77"})
        assert live_owner(state, folder) == f"pid {alive.pid} on {here}"
    finally:
        alive.kill()
        alive.wait()


def test_this_very_slurm_job_on_another_host(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    _no_squeue(monkeypatch)
    monkeypatch.setenv("SLURM_JOB_ID", "77")
    monkeypatch.setenv("SLURM_RESTART_COUNT", "1")
    folder = tmp_path / "job"
    # Written before this job was requeued onto this host: that run has ended.
    before = _running(folder, host=FOREIGN, pid=1, slurm={"job_id": "77", "restart_count": 0})
    assert live_owner(before, folder) is None
    same = _running(folder, host=FOREIGN, pid=1, slurm={"job_id": "77", "restart_count": 1})
    with pytest.raises(ResultsError, match=rf"very Slurm job \(77\) runs it on host {FOREIGN}"):
        live_owner(same, folder)


def test_this_host_without_slurm_keeps_the_pid_check(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    _no_squeue(monkeypatch)
    folder = tmp_path / "job"
    assert live_owner(_running(folder, host=socket.gethostname(), pid=_dead_pid()), folder) is None
    for marker in ({"status": "failed"}, {"status": "interrupted"}):
        (folder / "status.json").write_text(json.dumps({**marker, "host": FOREIGN}))
        assert live_owner(job_state(folder), folder) is None  # only `running` is asked about


def test_an_unreadable_slurm_field_is_refused(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    _no_squeue(monkeypatch)
    folder = tmp_path / "job"
    state = _running(folder, host=socket.gethostname(), pid=1, slurm="garbage")
    with pytest.raises(ResultsError, match="holds an unreadable Slurm job"):
        live_owner(state, folder)
