"""Estimators of hidden x-agents (docs/model.md, "Estimators").

:data:`ESTIMATORS` is the one registry: the key is the option of the ``estimator`` config group
(``conf/estimator/<key>.yaml``), the value the schema dataclass whose ``build()`` makes it.
"""

from __future__ import annotations

from sabench.estimators.base import CellDist, Estimator, EstimatorConfig, Rollout, Track
from sabench.estimators.goal import GoalConfig, GoalEstimator
from sabench.estimators.gru import GRUConfig, GRUEstimator
from sabench.estimators.kalman import KalmanConfig, KalmanEstimator
from sabench.estimators.none import NoEstimator, NoneConfig
from sabench.estimators.reference import (
    LastActionConfig,
    LastActionEstimator,
    OracleConfig,
    OracleEstimator,
    StationaryConfig,
    StationaryEstimator,
)

#: Option name -> config schema (a dataclass with ``validate()`` and ``build()``).
ESTIMATORS: dict[str, type] = {
    "none": NoneConfig,
    "stationary": StationaryConfig,
    "last_action": LastActionConfig,
    "oracle": OracleConfig,
    "goal": GoalConfig,
    "kalman": KalmanConfig,
    "gru": GRUConfig,
}

__all__ = [
    "ESTIMATORS",
    "CellDist",
    "Estimator",
    "EstimatorConfig",
    "GRUConfig",
    "GRUEstimator",
    "GoalConfig",
    "GoalEstimator",
    "KalmanConfig",
    "KalmanEstimator",
    "LastActionConfig",
    "LastActionEstimator",
    "NoEstimator",
    "NoneConfig",
    "OracleConfig",
    "OracleEstimator",
    "Rollout",
    "StationaryConfig",
    "StationaryEstimator",
    "Track",
]
