"""Sweeps that resume: SIGKILL mid-sweep, a changed config, a failing job, the smoke preset."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from sabench.report.collect import find_jobs, load_episodes
from sabench.runner.status import job_state
from tests.helpers import without_timing

ROOT = Path(__file__).resolve().parents[1]


def _cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "sabench.run", *args, "progress=false"]


def _run(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        _cmd(*args), cwd=cwd, capture_output=True, text=True, timeout=600, check=False
    )


def _episodes(sweep: Path) -> pd.DataFrame:
    table = without_timing(load_episodes(find_jobs(sweep)))
    return table.sort_values(["job", "episode"]).reset_index(drop=True)


SWEEP = ("-m", "radius=0,1,2,3,4,5", "size=30", "episodes=400", "controller=game")


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT], ids=["SIGKILL", "Ctrl-C"])
def test_resume_after_a_kill_reruns_only_unfinished_jobs(tmp_path: Path, sig: int) -> None:
    sweep = tmp_path / "sweep"
    proc = subprocess.Popen(
        _cmd(*SWEEP, f"hydra.sweep.dir={sweep}"),
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.monotonic() + 300
    done: list[Path] = []
    while time.monotonic() < deadline and proc.poll() is None:
        done = [d for d in sweep.glob("*") if d.is_dir() and job_state(d).state == "complete"]
        if len(done) >= 2:
            break
        time.sleep(0.02)
    os.killpg(proc.pid, sig)
    code = proc.wait(timeout=120)
    assert 2 <= len(done) < 6, "the sweep must be killed in the middle"
    if sig == signal.SIGINT:  # Ctrl-C: the running job says so, and the command exits 130
        states = {d.name: job_state(d).state for d in sweep.glob("*") if d.is_dir()}
        assert code == 130, states
        # The job under way says interrupted (unless the signal fell between two jobs).
        assert set(states.values()) <= {"complete", "interrupted", "empty"}, states
    kept = {d.name: (d / "status.json").read_bytes() for d in done}

    again = _run(*SWEEP, f"hydra.sweep.dir={sweep}", cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert "complete already (kept)" in again.stderr
    for name, status in kept.items():  # complete jobs were not run again
        assert (sweep / name / "status.json").read_bytes() == status
    assert all(job_state(d).state == "complete" for d in sweep.glob("*") if d.is_dir())

    straight = tmp_path / "straight"
    assert _run(*SWEEP, f"hydra.sweep.dir={straight}", cwd=tmp_path).returncode == 0
    pd.testing.assert_frame_equal(_episodes(sweep), _episodes(straight))


def test_the_same_command_names_the_same_folder_and_resumes(tmp_path: Path) -> None:
    first = _run("-m", "radius=0,2", "size=8", "episodes=3", cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    folder = tmp_path / "outputs" / "multirun" / "episodes=3,radius=0,2,size=8"
    assert sorted(p.name for p in folder.iterdir() if p.is_dir()) == [
        "episodes=3,radius=0,size=8",
        "episodes=3,radius=2,size=8",
    ]
    again = _run("-m", "radius=0,2", "size=8", "episodes=3", cwd=tmp_path)
    assert again.returncode == 0
    assert "0 to run, 2 complete already (kept)" in again.stderr


def test_a_changed_config_is_refused_before_anything_runs(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    # seed is left out of the folder names, so a new seed maps onto the same job folders.
    names = "hydra.job.config.override_dirname.exclude_keys=[progress,compress,seed]"
    common = ("-m", "radius=0,2", "size=8", "episodes=3", names, f"hydra.sweep.dir={sweep}")
    assert _run(*common, "seed=1", cwd=tmp_path).returncode == 0
    before = {p: p.read_bytes() for p in sorted(sweep.rglob("*")) if p.is_file()}
    refused = _run(*common, "seed=2", cwd=tmp_path)
    assert refused.returncode == 2
    assert "holds a complete job of another config (seed: 1 -> 2)" in refused.stderr
    assert {p: p.read_bytes() for p in sorted(sweep.rglob("*")) if p.is_file()} == before


def test_a_failing_job_is_isolated_and_reported(tmp_path: Path) -> None:
    from sabench.controllers import DQNConfig, FlowSettings
    from sabench.estimators import GRUConfig

    models = tmp_path / "models"
    models.mkdir()
    weights = DQNConfig().model_path(3, FlowSettings(GRUConfig(), 7))  # the default flow's
    for suffix in (".pt", ".json"):
        shutil.copy(weights.with_suffix(suffix), models / weights.with_suffix(suffix).name)
    with open(models / weights.name, "ab") as handle:  # the radius-3 model is corrupted
        handle.write(b"garbage")
    sweep = tmp_path / "sweep"
    done = _run(
        "-m",
        "radius=3,0",
        "controller=dqn",
        f"controller.model_dir={models}",
        "controller.train_if_missing=false",
        "size=8",
        "episodes=3",
        f"hydra.sweep.dir={sweep}",
        cwd=tmp_path,
    )
    assert done.returncode == 1
    assert "failed" in done.stderr and "1 of 2 jobs are not complete" in done.stderr
    failed = next(d for d in sweep.iterdir() if "radius=3" in d.name)
    ok = next(d for d in sweep.iterdir() if "radius=0" in d.name)
    assert job_state(ok).state == "complete"  # the job after the failing one still ran
    status = json.loads((failed / "status.json").read_text())
    assert status["status"] == "failed" and "ModelError" in status["traceback"]

    report = subprocess.run(
        [sys.executable, "-m", "sabench.report", str(sweep), "--out", str(tmp_path / "rep")],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=False,
    )
    assert report.returncode == 3
    text = (tmp_path / "rep" / "README.md").read_text()
    assert "Jobs not complete" in text and "radius=3" in text and "failed" in text
    summary = pd.read_csv(tmp_path / "rep" / "summary.csv")
    assert set(summary.loc[summary["radius"] == 0, "status"]) == {"ok"}


def test_the_smoke_presets_end_to_end_match_the_baseline(tmp_path: Path) -> None:
    out = tmp_path / "smoke"
    for preset in ("smoke", "smoke_horizon"):
        done = _run(f"experiment={preset}", f"hydra.sweep.dir={out / preset}", cwd=tmp_path)
        assert done.returncode == 0, done.stderr
    compare = subprocess.run(
        [
            sys.executable,
            "-m",
            "sabench.compare",
            "--check",
            str(ROOT / "baselines" / "smoke"),
            str(out),
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=False,
    )
    assert compare.returncode == 0, compare.stdout + compare.stderr
    report = subprocess.run(
        [
            sys.executable,
            "-m",
            "sabench.report",
            str(out / "smoke"),
            str(out / "smoke_horizon"),
            "--out",
            str(tmp_path / "rep"),
            "--boot",
            "200",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=False,
    )
    assert report.returncode == 0, report.stderr
    text = (tmp_path / "rep" / "README.md").read_text()
    for needle in ("Paper-claims scorecard", "Fig. 4 analogue", "Fig. 5 analogue", "trust horizon"):
        assert needle in text
    assert (tmp_path / "rep" / "smoke" / "fig4_dqn.png").exists()
    assert (tmp_path / "rep" / "smoke" / "fig5.png").exists()
    card = pd.read_csv(tmp_path / "rep" / "scorecard.csv")
    assert set(card["verdict"]) <= {"supported", "not supported", "inconclusive", "not a test"}


def test_a_job_still_running_elsewhere_is_not_cleared(tmp_path: Path) -> None:
    from sabench.errors import ConfigError
    from sabench.preflight import plan
    from sabench.runner.status import owner

    job = tmp_path / "sweep" / "radius=1,size=8"
    job.mkdir(parents=True)
    alive = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        marker = {"status": "running", **owner(), "pid": alive.pid}
        (job / "status.json").write_text(json.dumps(marker))
        argv = ["-m", "radius=1", "size=8", f"hydra.sweep.dir={tmp_path / 'sweep'}"]
        with pytest.raises(ConfigError, match=f"is being run by pid {alive.pid}"):
            plan(argv)
    finally:
        alive.kill()
        alive.wait()
    # Once its process is gone (as after a SIGKILL) the job is simply run again.
    result = plan(argv)
    assert result is not None and result.states == ["running"] and result.to_run == 1
