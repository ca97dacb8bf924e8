"""``estimator=none``: no estimator, so the o-agent never acts on a hidden x-agent."""

from __future__ import annotations

from dataclasses import dataclass

from sabench.estimators.base import Estimator, Rollout, Track
from sabench.estimators.settings import EstimatorSettings


class NoEstimator(Estimator):
    """Believes nothing: :meth:`predict` is always empty and the flow never estimates.

    Its :meth:`~Estimator.memory_bytes` is the base's: in the flow, which never calls
    :meth:`observe` on it, only the two empty dicts of tracks and rollouts (128 B).
    """

    name = "none"
    active = False

    def _update(self, index: int, track: Track, new_track: bool) -> None:
        """Nothing is kept."""

    def rollout(self, index: int, t: int) -> Rollout | None:
        """Never a rollout."""
        return None

    def _rollout(self, index: int, track: Track) -> Rollout:
        raise RuntimeError("the 'none' estimator makes no rollout")


@dataclass
class NoneConfig(EstimatorSettings):
    """Schema of ``conf/estimator/none.yaml``."""

    #: Registry key.
    name: str = "none"

    def build(self) -> NoEstimator:
        """A :class:`NoEstimator`."""
        return self.shared(NoEstimator(self.horizon, self.update_every))
