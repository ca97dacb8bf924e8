"""Shared helpers of the tests (plain functions, no fixtures)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pandas as pd

from sabench.config import EnvConfig, RunConfig, validate
from sabench.controllers import DijkstraConfig
from sabench.estimators import NoneConfig
from sabench.perception import IndependentPerceptionConfig
from sabench.runner import TIMING_COLUMNS, run_job
from sabench.sensing import FixedSensingConfig


def tiny_config(**changes: object) -> RunConfig:
    """A validated run config on a tiny grid; ``changes`` replace top-level fields."""
    env_changes = changes.pop("env", {})
    cfg = RunConfig(
        size=8,
        radius=2,
        episodes=6,
        progress=False,
        env=replace(EnvConfig(), **env_changes),  # type: ignore[arg-type]
        controller=DijkstraConfig(),
        estimator=NoneConfig(),
        sensing=FixedSensingConfig(),
        perception=IndependentPerceptionConfig(),
    )
    cfg = replace(cfg, **changes)  # type: ignore[arg-type]
    validate(cfg)
    return cfg


def run_tiny(out: Path, **changes: object) -> pd.DataFrame:
    """Run a tiny job into ``out`` and return the episodes.csv it wrote."""
    overrides = [
        f"{k}={v}" for k, v in changes.items() if k not in ("env", "sensing", "perception")
    ]
    run_job(tiny_config(**changes), out, overrides=overrides)
    return pd.read_csv(out / "episodes.csv")


def without_timing(table: pd.DataFrame) -> pd.DataFrame:
    """The table less the columns that measure time or memory."""
    return table.drop(columns=[c for c in TIMING_COLUMNS if c in table.columns])
