"""The cluster path on a real Slurm: ``hydra/launcher=submitit_slurm`` on a one-node cluster that
:mod:`sabench.cluster.local_slurm` starts for this module (``make test-cluster``).

- the smoke preset through Slurm gives the same episodes as the basic launcher;
- a job cancelled with ``scancel`` mid-sweep: the same command run again runs that job again and
  keeps the others, and the sweep ends with the episodes of an uninterrupted run;
- a sweep whose submitting process is killed (SIGKILL): its jobs go on under Slurm; the same
  command run while one still runs refuses to touch it, naming the Slurm job; run once they have
  ended, it keeps every job (nothing lost, nothing run twice).

The job caught "mid-run" is suspended (``scontrol suspend``) the moment it is seen running, so it
cannot finish in the instant before it is cancelled or while the command is run again (submitit
ignores SIGTERM, so a cancelled job only dies at SIGKILL, ``KillWait`` later). Without Slurm
installed these tests skip, unless ``SABENCH_SLURM_INSTALL=1`` (what ``make test-cluster`` sets)
allows installing it.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from sabench.cluster import local_slurm
from sabench.compare import compare
from sabench.runner.status import job_state

INSTALL_ENV = "SABENCH_SLURM_INSTALL"
#: What runs every job of a sweep on the cluster (the README's command for a real cluster).
SLURM = (
    "hydra/launcher=submitit_slurm",
    f"hydra.launcher.partition={local_slurm.PARTITION}",
    "hydra.launcher.cpus_per_task=1",
    "hydra.launcher.mem_gb=1",
    "hydra.launcher.timeout_min=10",
    "hydra.launcher.array_parallelism=2",
)
SMOKE = ("experiment=smoke",)
#: Eight of the smoke preset's jobs (the same folders and episodes), for the interrupted sweeps.
PART = ("experiment=smoke", "controller=game,dijkstra", "size=8,16", "radius=0,4")


@pytest.fixture(scope="module")
def cluster() -> Iterator[local_slurm.LocalSlurm]:
    allow = os.environ.get(INSTALL_ENV) == "1"
    missing = local_slurm.missing_programs()
    if missing and not allow:
        pytest.skip(
            f"Slurm is not installed (missing {', '.join(missing)}); `make test-cluster` "
            f"installs it ({INSTALL_ENV}=1: apt-get install slurm-wlm munge, as root)"
        )
    if os.geteuid() != 0 and not allow:
        pytest.skip("the local Slurm runs slurmd as root; run `make test-cluster` as root")
    with local_slurm.running(allow_install=allow) as started:
        yield started


@pytest.fixture(autouse=True)
def _empty_queue(request: pytest.FixtureRequest) -> Iterator[None]:
    """No job of one test is left to run into the next one."""
    yield
    if "cluster" in request.fixturenames:
        started: local_slurm.LocalSlurm = request.getfixturevalue("cluster")
        jobs = started.jobs()
        if jobs:
            started.client("scancel", *jobs)
            started.wait_idle(timeout=60)


def _env(cluster: local_slurm.LocalSlurm) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("SLURM_")}
    return {**env, **cluster.env(), "HYDRA_FULL_ERROR": "0"}


def _cmd(sweep: Path, args: tuple[str, ...], launcher: tuple[str, ...] = SLURM) -> list[str]:
    return [
        sys.executable,
        "-m",
        "sabench.run",
        *args,
        *launcher,
        "progress=false",
        f"hydra.sweep.dir={sweep}",
    ]


def _sweep(
    cluster: local_slurm.LocalSlurm, sweep: Path, args: tuple[str, ...]
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        _cmd(sweep, args),
        cwd=sweep.parent,
        env=_env(cluster),
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )


def _start(cluster: local_slurm.LocalSlurm, sweep: Path, args: tuple[str, ...]) -> subprocess.Popen:
    with open(sweep.parent / f"{sweep.name}.log", "w") as log:  # the child keeps its own copy
        return subprocess.Popen(
            _cmd(sweep, args),
            cwd=sweep.parent,
            env=_env(cluster),
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )


def _end(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=60)


def _job_dirs(sweep: Path) -> list[Path]:
    if not sweep.exists():
        return []
    return sorted(d for d in sweep.iterdir() if d.is_dir() and not d.name.startswith("."))


def _spec(status: dict[str, object] | None) -> str | None:
    """The Slurm id (``ARRAY_TASK``) a ``running`` marker records."""
    slurm = (status or {}).get("slurm")
    if not isinstance(slurm, dict):
        return None
    return f"{slurm['array_job_id']}_{slurm['array_task_id']}"


def _stopped(pid: object, timeout: float = 10) -> bool:
    """Whether process ``pid`` (the job's, on this machine) is stopped within ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            return False  # ended
        if stat.rsplit(")", 1)[1].split()[0] in ("T", "t"):
            return True
        time.sleep(0.01)
    return False


def _catch_running(
    cluster: local_slurm.LocalSlurm, sweep: Path, proc: subprocess.Popen
) -> tuple[Path, str]:
    """Suspend a job of the sweep seen running once another has completed: its folder, its id."""
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:
        assert proc.poll() is None, "the sweep ended before a job could be caught running"
        states = {d: job_state(d) for d in _job_dirs(sweep)}
        if any(s.state == "complete" for s in states.values()):
            for folder, state in states.items():
                spec = _spec(state.status) if state.state == "running" else None
                if spec is None or cluster.client("scontrol", "suspend", spec).returncode != 0:
                    continue  # not a running job (or it ended meanwhile)
                # Slurm stops the job's processes a moment after `scontrol suspend` returns.
                if _stopped(state.status["pid"]) and job_state(folder).state == "running":
                    return folder, spec
                cluster.client("scontrol", "resume", spec)  # it completed before it stopped
        time.sleep(0.05)
    pytest.fail(f"no job of {sweep} was seen running within 300 s")


def _same_as(reference: Path, sweep: Path, jobs: int) -> None:
    found = _job_dirs(sweep)
    assert len(found) == jobs, [d.name for d in found]
    for folder in found:
        assert compare(reference / folder.name, folder) == [], folder.name


@pytest.fixture(scope="module")
def reference(cluster: local_slurm.LocalSlurm, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The smoke preset with Hydra's basic launcher (one job after another, no Slurm)."""
    sweep = tmp_path_factory.mktemp("basic") / "smoke"
    done = subprocess.run(
        _cmd(sweep, SMOKE, launcher=()),
        cwd=sweep.parent,
        env=_env(cluster),
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return sweep


@pytest.mark.slow
@pytest.mark.cluster
def test_the_smoke_preset_through_slurm_gives_the_basic_launchers_episodes(
    cluster: local_slurm.LocalSlurm, reference: Path, tmp_path: Path
) -> None:
    sweep = tmp_path / "smoke"
    done = _sweep(cluster, sweep, SMOKE)
    assert done.returncode == 0, done.stderr[-3000:]
    assert f"27 jobs in {sweep}: 27 to run" in done.stderr
    # Each job ran as an element of a Slurm job array and handed its result back to submitit.
    assert len(list((sweep / ".submitit").rglob("*_result.pkl"))) == 27
    assert all(job_state(d).state == "complete" for d in _job_dirs(sweep))
    assert compare(reference, sweep) == []


@pytest.mark.slow
@pytest.mark.cluster
def test_a_job_cancelled_mid_sweep_runs_again_and_nothing_is_lost(
    cluster: local_slurm.LocalSlurm, reference: Path, tmp_path: Path
) -> None:
    sweep = tmp_path / "cancelled"
    proc = _start(cluster, sweep, PART)
    try:
        folder, spec = _catch_running(cluster, sweep, proc)
        assert cluster.client("scancel", spec).returncode == 0
        cluster.wait_idle(timeout=300)  # the sweep's other jobs run to their end
        # Without accounting submitit cannot see a cancelled job end (sacct fails) and waits on:
        # stopped here as with Ctrl-C.
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
        assert proc.wait(timeout=120) != 0  # a sweep with a cancelled job is no success
    finally:
        _end(proc)
    left = job_state(folder)
    assert left.state == "running" and _spec(left.status) == spec  # the cancelled job's marker
    kept = {d.name: (d / "status.json").read_bytes() for d in _job_dirs(sweep) if d != folder}
    assert all(job_state(sweep / name).state == "complete" for name in kept)

    again = _sweep(cluster, sweep, PART)
    assert again.returncode == 0, again.stderr[-3000:]
    assert f"8 jobs in {sweep}: 1 to run, 7 complete already (kept)" in again.stderr
    for name, status in kept.items():  # the complete jobs were not run again
        assert (sweep / name / "status.json").read_bytes() == status
    assert job_state(folder).state == "complete"
    _same_as(reference, sweep, 8)


@pytest.mark.slow
@pytest.mark.cluster
def test_a_killed_submitter_leaves_its_jobs_to_slurm_and_nothing_is_lost(
    cluster: local_slurm.LocalSlurm, reference: Path, tmp_path: Path
) -> None:
    sweep = tmp_path / "killed"
    proc = _start(cluster, sweep, PART)
    try:
        folder, spec = _catch_running(cluster, sweep, proc)
        proc.send_signal(signal.SIGKILL)  # the submitter alone: its jobs belong to Slurm
        assert proc.wait(timeout=60) == -signal.SIGKILL
    finally:
        _end(proc)
    marker = (folder / "status.json").read_bytes()
    queue = cluster.client("squeue", "--states=all", "--format=%i %T").stdout
    refused = _sweep(cluster, sweep, PART)
    assert refused.returncode == 2, f"{marker!r}\n{queue}\n{refused.stderr[:3000]}"
    assert re.search(r"is being run by Slurm job \d+_\d+ \([A-Z]", refused.stderr), refused.stderr
    assert (folder / "status.json").read_bytes() == marker  # a live job is never cleared

    assert cluster.client("scontrol", "resume", spec).returncode == 0
    cluster.wait_idle(timeout=300)
    assert all(job_state(d).state == "complete" for d in _job_dirs(sweep))
    done = {d.name: (d / "status.json").read_bytes() for d in _job_dirs(sweep)}
    again = _sweep(cluster, sweep, PART)
    assert again.returncode == 0, again.stderr[-3000:]
    assert f"8 jobs in {sweep}: 0 to run, 8 complete already (kept)" in again.stderr
    assert {d.name: (d / "status.json").read_bytes() for d in _job_dirs(sweep)} == done
    _same_as(reference, sweep, 8)


def test_without_slurm_start_names_what_is_missing_and_installs_nothing(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(local_slurm, "program", lambda name: None)

    def no_install() -> None:
        raise AssertionError("nothing is installed without --install")

    monkeypatch.setattr(local_slurm, "install", no_install)
    assert local_slurm.main(["start"]) == 2
    err = capsys.readouterr().err
    assert "munge and slurm-wlm not installed (missing: munged, slurmctld" in err
    assert "apt-get update && apt-get install -y slurm-wlm munge" in err and "--install" in err


def test_stop_refuses_a_folder_start_did_not_make(tmp_path: Path) -> None:
    (tmp_path / "keep.txt").write_text("mine")
    with pytest.raises(local_slurm.ClusterError, match="not a cluster folder made by `start`"):
        local_slurm.stop(tmp_path)
    assert (tmp_path / "keep.txt").read_text() == "mine"
