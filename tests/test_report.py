"""The report: statistics with known answers, refusals, failed and missing jobs."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sabench.controllers import GameConfig
from sabench.errors import ResultsError
from sabench.report import bootstrap_ci, compile_report, find_jobs, load_episodes, summarize
from tests.helpers import run_tiny


def test_bootstrap_ci_known_answers() -> None:
    rng = np.random.default_rng(0)
    assert bootstrap_ci([3.0, 3.0, 3.0], rng) == (3.0, 3.0)
    assert bootstrap_ci([2.5], rng) == (2.5, 2.5)
    lo, hi = bootstrap_ci([np.nan, np.nan], rng)
    assert np.isnan(lo) and np.isnan(hi)
    x = np.random.default_rng(1).normal(10.0, 2.0, size=400)
    lo, hi = bootstrap_ci(x, np.random.default_rng(2))
    half = 1.96 * x.std(ddof=1) / np.sqrt(x.size)
    assert lo < x.mean() < hi
    assert abs((hi - lo) / 2 - half) < 0.1 * half


def test_summarize_means_and_stds_by_cell() -> None:
    episodes = pd.DataFrame(
        {
            "job": ["a"] * 4 + ["b"] * 2,
            "controller": ["dijkstra"] * 6,
            "estimator": ["none"] * 6,
            "size": [8] * 6,
            "radius": [0, 0, 0, 0, 3, 3],
            "steps": [4, 6, 8, 32, 5, 7],
            "success": [True, True, True, False, True, True],
            "collisions": [0, 1, 2, 3, 0, 0],
        }
    )
    s = summarize(episodes, seed=0)
    r0 = s[s["radius"] == 0].iloc[0]
    assert r0["episodes"] == 4
    assert r0["steps_mean"] == pytest.approx(12.5)
    assert r0["time_to_destination_mean"] == pytest.approx(6.0)  # successes only
    assert r0["time_to_destination_std"] == pytest.approx(2.0)
    assert r0["success_mean"] == pytest.approx(0.75)
    assert r0["collisions_std"] == pytest.approx(np.std([0, 1, 2, 3], ddof=1))
    assert summarize(episodes, seed=0).equals(s)  # seeded bootstrap: same report twice


def test_mixed_schemas_are_refused(tmp_path: Path) -> None:
    run_tiny(tmp_path / "sweep" / "a")
    run_tiny(tmp_path / "sweep" / "b", seed=1)
    table = pd.read_csv(tmp_path / "sweep" / "b" / "episodes.csv").drop(columns=["detour"])
    table.to_csv(tmp_path / "sweep" / "b" / "episodes.csv", index=False)
    status_file = tmp_path / "sweep" / "b" / "status.json"
    status = json.loads(status_file.read_text())
    del status["files"]["episodes.csv"]
    status_file.write_text(json.dumps(status))
    with pytest.raises(ResultsError, match="mixed result schemas"):
        load_episodes(find_jobs(tmp_path / "sweep"))


def test_duplicate_episodes_are_refused(tmp_path: Path) -> None:
    run_tiny(tmp_path / "sweep" / "a")
    shutil.copytree(tmp_path / "sweep" / "a", tmp_path / "sweep" / "copy")
    with pytest.raises(ResultsError, match="duplicate episodes"):
        compile_report(tmp_path / "sweep", tmp_path / "rep")


def test_failed_missing_and_corrupt_jobs_are_named(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    run_tiny(sweep / "radius=0", radius=0)
    run_tiny(sweep / "radius=3", radius=3)
    # A job that failed: its cell must not be averaged around.
    (sweep / "radius=3" / "status.json").write_text(
        json.dumps({"status": "failed", "error": "RuntimeError: boom"})
    )
    (sweep / "radius=3" / ".hydra").mkdir()
    (sweep / "radius=3" / ".hydra" / "config.yaml").write_text(
        "size: 8\nradius: 3\ncontroller: {name: dijkstra}\nestimator: {name: none}\n"
    )
    # A job whose file changed after it completed.
    run_tiny(sweep / "radius=5", radius=5)
    with (sweep / "radius=5" / "episodes.csv").open("a") as handle:
        handle.write("garbage\n")
    # A job the sweep asked for that never started.
    (sweep / "multirun.yaml").write_text('hydra:\n  overrides:\n    task: ["radius=0,7"]\n')
    (sweep / "radius=0" / ".hydra").mkdir()
    (sweep / "radius=0" / ".hydra" / "overrides.yaml").write_text("- radius=0\n")
    jobs = compile_report(sweep, tmp_path / "rep")
    states = {j.name: j.status for j in jobs}
    assert states == {
        "radius=0": "complete",
        "radius=3": "failed",
        "radius=5": "corrupt",
        "radius=7": "missing",
    }
    summary = pd.read_csv(tmp_path / "rep" / "summary.csv")
    assert summary.set_index("radius")["status"].to_dict() == {
        0: "ok",
        3: "failed job",
    }
    text = (tmp_path / "rep" / "summary.md").read_text()
    for needle in ("Jobs not in the tables", "RuntimeError: boom", "missing", "checksum"):
        assert needle in text


def test_a_sweep_over_any_key_splits_cells(tmp_path: Path) -> None:
    from dataclasses import replace

    from sabench.controllers import GameConfig
    from sabench.runner import run_job
    from tests.helpers import tiny_config

    for chi in (0.0, 10.0):
        cfg = replace(tiny_config(episodes=5), controller=GameConfig(chi=chi))
        resolved = {"size": 8, "radius": 2, "controller": {"name": "game", "chi": chi}}
        run_job(cfg, tmp_path / "sweep" / f"chi={chi}", resolved=resolved, overrides=[f"chi={chi}"])
    compile_report(tmp_path / "sweep", tmp_path / "rep")
    summary = pd.read_csv(tmp_path / "rep" / "summary.csv")
    assert summary["controller.chi"].tolist() == [0.0, 10.0]
    assert summary["episodes"].tolist() == [5, 5]


def test_a_new_report_leaves_no_file_of_an_old_one(tmp_path: Path) -> None:
    # Two controllers on the same episodes: the first report writes paired_controllers.csv.
    run_tiny(tmp_path / "two" / "a")
    run_tiny(tmp_path / "two" / "b", controller=GameConfig())
    compile_report(tmp_path / "two", tmp_path / "rep")
    assert (tmp_path / "rep" / "paired_controllers.csv").exists()
    # One controller: nothing to pair, and the old report's file goes (its manifest listed it).
    run_tiny(tmp_path / "one" / "a")
    compile_report(tmp_path / "one", tmp_path / "rep")
    assert not (tmp_path / "rep" / "paired_controllers.csv").exists()
    assert (tmp_path / "rep" / "summary.md").exists()
    listed = json.loads((tmp_path / "rep" / "manifest.json").read_text())["files"]
    assert "paired_controllers.csv" not in listed and "summary.md" in listed


def test_an_interrupted_job_is_called_interrupted(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    run_tiny(sweep / "radius=0", radius=0)
    run_tiny(sweep / "radius=3", radius=3)
    (sweep / "radius=3" / "status.json").write_text(
        json.dumps({"status": "interrupted", "error": "KeyboardInterrupt: "})
    )
    (sweep / "radius=3" / ".hydra").mkdir()
    (sweep / "radius=3" / ".hydra" / "config.yaml").write_text(
        "size: 8\nradius: 3\ncontroller: {name: dijkstra}\nestimator: {name: none}\n"
    )
    jobs = compile_report(sweep, tmp_path / "rep")
    assert {j.name: j.status for j in jobs}["radius=3"] == "interrupted"
    summary = pd.read_csv(tmp_path / "rep" / "summary.csv")
    assert summary.set_index("radius")["status"].to_dict() == {0: "ok", 3: "interrupted job"}
    for name in ("README.md", "summary.md"):
        text = (tmp_path / "rep" / name).read_text()
        assert "| radius=3 | interrupted | KeyboardInterrupt" in text, name
        assert "| failed |" not in text and "failed job" not in text, name
