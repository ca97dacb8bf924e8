"""Tuning with Hydra's sweepers: ``objective`` is what a job returns; optuna chooses the points."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml

from sabench.errors import ConfigError
from sabench.objective import evaluate
from sabench.preflight import plan, preflight


def test_the_objective_is_the_mean_or_a_weighted_sum() -> None:
    episodes = pd.DataFrame({"steps": [10, 12], "collisions_agent": [0, 1]})
    assert evaluate("collisions_agent", episodes) == 0.5
    assert evaluate("collisions_agent+0.01*steps", episodes) == pytest.approx(0.61)
    assert evaluate("-(steps - 2) / 2", episodes) == -4.5


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["objective=colisions"], "unknown column 'colisions'"),
        (["objective=steps**2"], "only + - * / and parentheses"),
        (["objective=steps", "task=horizon"], "'objective' is a navigation job's return value"),
        (
            ["-m", "hydra/sweeper=optuna", "env.epsilon=interval(0,2)"],
            "'env.epsilon' must be in [0, 1] (got 2.0)",
        ),
        (["-m", "hydra/sweeper=optuna", "radius=-1", "controller.chi=interval(1,5)"], "'radius'"),
    ],
)
def test_bad_tuning_input_is_one_line(argv, needle) -> None:
    with pytest.raises(ConfigError) as err:
        preflight(argv)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_another_sweeper_s_points_are_checked_not_planned() -> None:
    result = plan(["-m", "hydra/sweeper=optuna", "controller.chi=interval(1,20)", "radius=2,3"])
    assert result is not None and result.sweeper == "OptunaSweeper"
    assert not result.job_dirs
    checked = {tuple(sorted(p for p in point if "=optuna" not in p)) for point in result.points}
    # Each end of the interval and each value of the choice, one swept key at a time.
    assert checked == {
        ("controller.chi=1", "radius=2"),
        ("controller.chi=20", "radius=2"),
        ("controller.chi=1", "radius=3"),
    }


def test_optuna_minimises_the_objective_end_to_end(tmp_path: Path) -> None:
    sweep = tmp_path / "tune"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "sabench.run",
            "-m",
            "hydra/sweeper=optuna",
            "hydra.sweeper.n_trials=3",
            "hydra.sweeper.sampler.seed=0",
            "controller.chi=interval(1,20)",
            "controller=game",
            "size=8",
            "radius=2",
            "episodes=8",
            "objective=collisions_agent+0.01*steps",
            "progress=false",
            f"hydra.sweep.dir={sweep}",
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert "a sweep by OptunaSweeper" in done.stderr
    jobs = [d for d in sweep.iterdir() if (d / "episodes.csv").exists()]
    assert len(jobs) == 3
    best = yaml.safe_load((sweep / "optimization_results.yaml").read_text())
    values = [
        evaluate("collisions_agent+0.01*steps", pd.read_csv(d / "episodes.csv")) for d in jobs
    ]
    assert best["best_value"] == pytest.approx(min(values))


@pytest.mark.parametrize(
    ("argv", "seed"),
    [
        (["seed=3"], 3),
        ([], 0),
        (["seed=3", "hydra/sweeper/sampler=random"], 3),
        (["seed=3", "hydra.sweeper.sampler.seed=7"], None),  # the user's own stays
        (["seed=3", "hydra.sweeper.sampler.seed=null"], None),
        (["seed=3", "hydra/sweeper/sampler=grid"], None),  # a sampler without a seed
    ],
)
def test_the_sampler_is_seeded_from_the_run_s_seed(argv: list[str], seed: int | None) -> None:
    result = plan(["-m", "hydra/sweeper=optuna", "controller.chi=choice(1,20)", *argv])
    assert result is not None and result.sweeper == "OptunaSweeper"
    assert result.sampler_seed == seed
    basic = plan(["-m", "radius=1,2", "seed=3"])
    assert basic is not None and basic.sampler_seed is None


def _tune(folder: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "sabench.run",
            "-m",
            "hydra/sweeper=optuna",
            "hydra.sweeper.n_trials=4",
            "controller.chi=interval(1,20)",
            "controller=game",
            "estimator=none",
            "size=6",
            "radius=2",
            "episodes=2",
            "objective=collisions_agent+0.01*steps",
            "progress=false",
            f"hydra.sweep.dir={folder}",
            *extra,
        ],
        capture_output=True,
        text=True,
        cwd=folder.parent,
        check=False,
    )


def test_the_same_tuning_command_chooses_the_same_points(tmp_path: Path) -> None:
    points = []
    for name in ("first", "second"):
        done = _tune(tmp_path / name, "seed=3")
        assert done.returncode == 0, done.stderr[-2000:]
        assert "its sampler seeded with seed=3" in done.stderr
        jobs = sorted(d for d in (tmp_path / name).iterdir() if d.is_dir())
        for job in jobs:  # what Hydra recorded of the sweeper that chose the job
            hydra = yaml.safe_load((job / ".hydra" / "hydra.yaml").read_text())["hydra"]
            assert hydra["sweeper"]["sampler"]["seed"] == 3
        points.append([d.name for d in jobs])
    assert len(points[0]) == 4
    assert points[0] == points[1]
