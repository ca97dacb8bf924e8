"""The estimator interface: what the o-agent believes about an x-agent it cannot see."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import ClassVar, Protocol

from sabench.controllers.base import Briefing
from sabench.types import Cell


class Estimator(ABC):
    """Predicts hidden x-agents from the o-agent's past observations (SPEC.md, "Estimators").

    The decision flow calls :meth:`observe` once per step with the x-agents observed at that step
    (possibly none) and, when it needs a belief, :meth:`predict`. ``active`` is False for the
    ``none`` estimator: then the flow never enters its estimating branch.
    """

    name: ClassVar[str]
    active: ClassVar[bool] = True

    @abstractmethod
    def reset(self, briefing: Briefing) -> None:
        """Forget everything: a new episode starts on ``briefing``'s map."""

    @abstractmethod
    def observe(self, t: int, visible: Mapping[int, Cell]) -> None:
        """Record step ``t``'s observations: x-agent index -> observed cell."""

    @abstractmethod
    def predict(self, index: int, steps_ahead: int) -> Mapping[Cell, float]:
        """Distribution of x-agent ``index``'s cell ``steps_ahead`` steps after the last observe."""

    def memory_bytes(self) -> int:
        """Bytes of state this estimator holds (buffers, weights); 0 if it holds none."""
        return 0


class EstimatorConfig(Protocol):
    """What every schema of the ``estimator`` config group provides (a dataclass per option)."""

    #: Registry key (``sabench/estimators/__init__.py``).
    name: str

    def validate(self) -> None:
        """Raise :class:`~sabench.errors.ConfigError` on an out-of-range value."""

    def build(self) -> Estimator:
        """The estimator this config describes."""
