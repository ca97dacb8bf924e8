"""What the single-o-agent job (:mod:`sabench.runner.job`) and the team job
(:mod:`sabench.runner.team_job`) share: the pieces every episode runs with, the warm-up
episode's index and the Ctrl-C flag checked between episodes.

Both import them from here, so neither imports the other back (the job still calls the team
job's episodes, one way).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any

from sabench.controllers import SituationalAgent
from sabench.runner.labels import EpisodeLabels

__all__ = ["INTERRUPT", "WARMUP_EPISODE", "EpisodeParts"]

#: Episode index of the untimed warm-up episode (never recorded).
WARMUP_EPISODE = 2**31 - 1


#: Set by the command line's Ctrl-C handler (:mod:`sabench.run`) and checked between episodes:
#: a KeyboardInterrupt raised while Python runs a finalizer is only printed, never propagated, so
#: without this a Ctrl-C could be lost and the sweep run on to its end.
INTERRUPT = threading.Event()


@dataclass
class EpisodeParts:
    """What every episode of a navigation job runs with (:func:`sabench.runner.job.episode_parts`).

    Attributes:
        env: The environment.
        agent: The o-agent (its controller, estimator, trust horizon and calibrated regions).
        labels: The config columns of each episodes.csv row.
        sensing: The sensing policy (None: the whole window every step).
        trust: The trust horizon in steps.
        trust_source: Where it came from (``trust_horizon=auto``: the calibration).
    """

    env: Any
    agent: SituationalAgent
    labels: EpisodeLabels
    sensing: Any
    trust: int
    trust_source: dict[str, Any]
