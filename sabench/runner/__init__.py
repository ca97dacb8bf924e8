"""Episodes, seeding and job folders (no Hydra in here: tests and notebooks use it directly;
atomic writing and provenance sit lower, in :mod:`sabench.io` and :mod:`sabench.provenance`)."""

from __future__ import annotations

from sabench.runner.episode import TIMING_COLUMNS, EpisodeLabels, run_episode
from sabench.runner.job import (
    RESULT_FILES,
    RESULT_SCHEMA,
    prepare_job_dir,
    run_job,
)
from sabench.runner.seeding import component_seed, episode_seed
from sabench.runner.summary import summary_line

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
