"""Hydra's joblib and submitit_local launchers give the same episodes as the basic one."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from sabench.runner import TIMING_COLUMNS

JOBS = ("episodes=6,radius=0,size=8", "episodes=6,radius=3,size=8")


def _sweep(tmp_path: Path, name: str, *launcher: str) -> Path:
    out = tmp_path / name
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "sabench.run",
            "-m",
            *launcher,
            "radius=0,3",
            "size=8",
            "episodes=6",
            f"hydra.sweep.dir={out}",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "HYDRA_FULL_ERROR": "0"},
    )
    assert done.returncode == 0, done.stderr
    return out


@pytest.fixture(scope="module")
def basic(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _sweep(tmp_path_factory.mktemp("basic"), "basic")


@pytest.mark.parametrize("launcher", ["joblib", "submitit_local"])
def test_launcher_gives_the_same_episodes(basic: Path, tmp_path: Path, launcher: str) -> None:
    other = _sweep(tmp_path, launcher, f"hydra/launcher={launcher}")
    for job in JOBS:
        a = pd.read_csv(basic / job / "episodes.csv").drop(columns=list(TIMING_COLUMNS))
        b = pd.read_csv(other / job / "episodes.csv").drop(columns=list(TIMING_COLUMNS))
        pd.testing.assert_frame_equal(a, b)
