"""The two commands as a user types them: a multirun sweep, then the report."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "HYDRA_FULL_ERROR": "0"}
    return subprocess.run(
        [sys.executable, "-m", *args], cwd=cwd, capture_output=True, text=True, env=env, timeout=300
    )


def test_multirun_then_report(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    done = _run(
        "sabench.run",
        "-m",
        "radius=0,3,7",
        "size=8",
        "episodes=5",
        f"hydra.sweep.dir={sweep}",
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr
    jobs = sorted(p.name for p in sweep.iterdir() if p.is_dir())
    assert jobs == [
        "episodes=5,radius=0,size=8",
        "episodes=5,radius=3,size=8",
        "episodes=5,radius=7,size=8",
    ]
    for job in jobs:
        assert (sweep / job / "episodes.csv").exists()
        assert (sweep / job / "metadata.json").exists()
    report = _run("sabench.report", str(sweep), "--out", str(tmp_path / "rep"), cwd=tmp_path)
    assert report.returncode == 0, report.stderr
    summary = pd.read_csv(tmp_path / "rep" / "summary.csv")
    assert summary["radius"].tolist() == [0, 3, 7]
    assert summary["episodes"].tolist() == [5, 5, 5]
    assert (summary["status"] == "ok").all()
    text = (tmp_path / "rep" / "summary.md").read_text()
    assert "time to destination" in text and "| game | gru | 8 | 7 |" in text


def test_report_defaults_to_the_latest_run(tmp_path: Path) -> None:
    done = _run("sabench.run", "size=6", "episodes=2", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    report = _run("sabench.report", cwd=tmp_path)
    assert report.returncode == 0, report.stderr
    (run_dir,) = (tmp_path / "outputs" / "run").iterdir()
    assert (run_dir / "report" / "summary.md").exists()
    assert (run_dir / "report" / "manifest.json").exists()
    assert not (tmp_path / "reports").exists()


@pytest.mark.parametrize(
    "args",
    [
        ["radius=-1"],
        ["-m", "radius=0,3", "size=1"],
        ["episodes=0"],
        ["env.obstacle_density=1.5"],
        ["controller=foo"],
        ["radus=3"],
    ],
)
def test_bad_input_one_line_no_traceback_no_folder(tmp_path: Path, args: list[str]) -> None:
    done = _run("sabench.run", *args, cwd=tmp_path)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith("sabench: error: ")
    assert "Traceback" not in done.stderr
    assert not (tmp_path / "outputs").exists()


def test_report_refuses_a_folder_without_jobs(tmp_path: Path) -> None:
    done = _run("sabench.report", str(tmp_path), cwd=tmp_path)
    assert done.returncode == 2
    assert "no sabench job" in done.stderr


def test_multirun_with_all_three_controllers(tmp_path: Path) -> None:
    """Uses the pretrained DQN models of baselines/models: nothing is trained here."""
    sweep = tmp_path / "sweep"
    done = _run(
        "sabench.run",
        "-m",
        "controller=dijkstra,game,dqn",
        "radius=0,3",
        "size=8",
        "episodes=4",
        f"hydra.sweep.dir={sweep}",
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr
    report = _run("sabench.report", str(sweep), "--out", str(tmp_path / "rep"), cwd=tmp_path)
    assert report.returncode == 0, report.stderr
    summary = pd.read_csv(tmp_path / "rep" / "summary.csv")
    assert sorted(summary["controller"].unique()) == ["dijkstra", "dqn", "game"]
    assert len(summary) == 6
    assert (summary["episodes"] == 4).all()


def test_a_single_run_says_where_it_wrote_and_what_it_measured(tmp_path: Path) -> None:
    out = tmp_path / "one"
    done = _run("sabench.run", "size=6", "episodes=3", f"hydra.run.dir={out}", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    line = [x for x in done.stderr.splitlines() if x.startswith("sabench: wrote")]
    assert (
        line == [line[0]]
        and f"wrote {out}: 3 episodes of game+gru at size 6, radius 3: success" in line[0]
    )
    assert (out / "episodes.csv").exists()


def test_settings_without_effect_get_a_note(tmp_path: Path) -> None:
    done = _run(
        "sabench.run",
        "-m",
        "controller=dijkstra",
        "estimator=kalman",
        "radius=0,2",
        "size=6",
        "episodes=2",
        f"hydra.sweep.dir={tmp_path / 's'}",
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr
    notes = [x for x in done.stderr.splitlines() if x.startswith("sabench: note:")]
    assert len(notes) == 2  # once each per command, not once per job
    assert "estimator=kalman changes no outcome under controller=dijkstra" in notes[0]
    assert "radius changes no outcome under controller=dijkstra" in notes[1]


@pytest.mark.parametrize("folder", ["/proc/sabench-x/y", "/proc"])
@pytest.mark.parametrize("key", ["hydra.run.dir", "hydra.sweep.dir"])
def test_an_output_folder_that_cannot_be_written_is_one_line(
    tmp_path: Path, key: str, folder: str
) -> None:
    args = ["-m", "radius=1,2"] if key == "hydra.sweep.dir" else []
    done = _run("sabench.run", *args, f"{key}={folder}", "episodes=2", cwd=tmp_path)
    assert done.returncode == 2
    (line,) = done.stderr.strip().splitlines()
    assert line.startswith(f"sabench: error: '{key}' '{folder}': nothing can be written in /proc (")
    assert line.endswith("); choose a folder you can write to")


def test_ctrl_c_during_the_preflight_is_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import sabench.run

    def interrupted(argv: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(sabench.run, "plan", interrupted)
    monkeypatch.setattr(sys, "argv", ["sabench.run", "-m", "radius=0,3"])
    handler = signal.getsignal(signal.SIGINT)  # main() installs its own: give pytest its back
    try:
        with pytest.raises(SystemExit) as exit_info:
            sabench.run.main()
    finally:
        signal.signal(signal.SIGINT, handler)
    assert exit_info.value.code == 130
    assert capsys.readouterr().err.splitlines() == [
        "sabench: interrupted while checking the command line; nothing was run or written"
    ]


def test_job_labels_leave_out_the_keys_folder_names_leave_out(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    done = _run(
        "sabench.run",
        "-m",
        "radius=0,1",
        "size=6",
        "episodes=2",
        "progress=false",
        "compress=true",
        "objective=steps",
        f"hydra.sweep.dir={sweep}",
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr
    jobs = [x for x in done.stderr.splitlines() if x.startswith("sabench: job ")]
    assert len(jobs) == 4  # a summary and an objective line per job
    labels = {x.removeprefix("sabench: job ").split(":", 1)[0] for x in jobs}
    assert labels == {"radius=0,size=6,episodes=2", "radius=1,size=6,episodes=2"}
    assert sorted(p.name for p in sweep.iterdir() if p.is_dir()) == [
        "episodes=2,radius=0,size=6",
        "episodes=2,radius=1,size=6",
    ]


@pytest.mark.parametrize(
    ("command", "needle"),
    [
        ("sabench.run", "== Config groups (group=option) =="),
        ("sabench.train", "Trains the model a config asks for"),
        ("sabench.watch", "replay one episode of a run config"),
        ("sabench.bench", "python -m sabench.bench --sections micro"),
        ("sabench.cluster.local_slurm", "A real one-node Slurm cluster on this machine"),
        ("sabench.report", "the report of every"),
        ("sabench.compare", "how do the results of B differ from A's"),
        ("sabench.watch.gallery", "GIFs of chosen episodes of a sweep"),
    ],
)
def test_help_has_no_restructuredtext_markup(tmp_path: Path, command: str, needle: str) -> None:
    done = _run(command, "--help", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert needle in done.stdout
    for markup in ("``", ":mod:", ":func:", ":class:", ":meth:", "**"):
        assert markup not in done.stdout, markup
