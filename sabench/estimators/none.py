"""``estimator=none``: no estimator, so the o-agent never acts on a hidden x-agent."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from sabench.controllers.base import Briefing
from sabench.estimators.base import Estimator
from sabench.types import Cell


class NoEstimator(Estimator):
    """Believes nothing about hidden x-agents: the decision flow skips its estimating branch."""

    name = "none"
    active = False

    def reset(self, briefing: Briefing) -> None:
        """Nothing to forget."""

    def observe(self, t: int, visible: Mapping[int, Cell]) -> None:
        """Observations are dropped."""

    def predict(self, index: int, steps_ahead: int) -> Mapping[Cell, float]:
        """An empty distribution: nothing is known."""
        return {}


@dataclass
class NoneConfig:
    """Schema of ``conf/estimator/none.yaml``."""

    #: Registry key.
    name: str = "none"

    def validate(self) -> None:
        """Nothing to check."""

    def build(self) -> NoEstimator:
        """A :class:`NoEstimator`."""
        return NoEstimator()
