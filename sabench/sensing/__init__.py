"""Which window the o-agent scans at each step, and what it costs (docs/model.md, "Sensing").

:data:`SENSING` is the registry of the ``sensing`` config group (``conf/sensing/<key>.yaml``).
"""

from sabench.sensing.config import (
    PARAM_COLUMNS,
    SENSING,
    DiamondSensingConfig,
    FixedSensingConfig,
    HeadingSensingConfig,
    PeriodicSensingConfig,
    RiskSensingConfig,
    param_columns,
)
from sabench.sensing.policies import (
    SHAPES,
    DiamondSensing,
    FixedSensing,
    HeadingSensing,
    PeriodicSensing,
    RiskSensing,
    SensingPolicy,
    Window,
)

__all__ = [
    "PARAM_COLUMNS",
    "SENSING",
    "SHAPES",
    "DiamondSensing",
    "DiamondSensingConfig",
    "FixedSensing",
    "FixedSensingConfig",
    "HeadingSensing",
    "HeadingSensingConfig",
    "PeriodicSensing",
    "PeriodicSensingConfig",
    "RiskSensing",
    "RiskSensingConfig",
    "SensingPolicy",
    "Window",
    "param_columns",
]
