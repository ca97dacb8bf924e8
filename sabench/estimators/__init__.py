"""Estimators of hidden x-agents (SPEC.md, "Estimators").

:data:`ESTIMATORS` is the one registry: the key is the option of the ``estimator`` config group
(``conf/estimator/<key>.yaml``), the value the schema dataclass whose ``build()`` makes it.
"""

from __future__ import annotations

from sabench.estimators.base import Estimator, EstimatorConfig
from sabench.estimators.none import NoEstimator, NoneConfig

#: Option name -> config schema (a dataclass with ``validate()`` and ``build()``).
ESTIMATORS: dict[str, type] = {"none": NoneConfig}

__all__ = ["ESTIMATORS", "Estimator", "EstimatorConfig", "NoEstimator", "NoneConfig"]
