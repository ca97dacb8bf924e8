"""Episodes, seeding, provenance and result writing (no Hydra in here: tests and notebooks use it
directly)."""

from __future__ import annotations

from sabench.runner.episode import TIMING_COLUMNS, EpisodeLabels, run_episode
from sabench.runner.job import (
    RESULT_FILES,
    RESULT_SCHEMA,
    prepare_job_dir,
    run_job,
    summary_line,
)
from sabench.runner.seeding import component_seed, episode_seed

__all__ = [
    "RESULT_FILES",
    "RESULT_SCHEMA",
    "TIMING_COLUMNS",
    "EpisodeLabels",
    "component_seed",
    "episode_seed",
    "prepare_job_dir",
    "run_episode",
    "run_job",
    "summary_line",
]
