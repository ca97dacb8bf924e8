"""The keys every estimator config shares."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, TypeVar

from sabench.errors import ConfigError

if TYPE_CHECKING:
    from sabench.estimators.base import Estimator

E = TypeVar("E", bound="Estimator")


def check_int(key: str, value: object, minimum: int) -> None:
    """Raise :class:`ConfigError` unless ``value`` is an int >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"'{key}' must be an integer (got {value!r})")
    if value < minimum:
        raise ConfigError(f"'{key}' must be >= {minimum} (got {value})")


def check_positive(key: str, value: float) -> None:
    """Raise :class:`ConfigError` unless ``value`` is a finite number > 0."""
    ok = not isinstance(value, bool) and isinstance(value, int | float)
    if not (ok and math.isfinite(value) and value > 0):
        raise ConfigError(f"'{key}' must be a finite number > 0 (got {value!r})")


@dataclass
class EstimatorSettings:
    """Keys of every estimator: its name, the rollout horizon ``H`` and ``update_every``."""

    #: Registry key (sabench/estimators/__init__.py).
    name: str = "none"
    #: Horizons 1..H of every rollout (docs/model.md default 10).
    horizon: int = 10
    #: Steps between two rollouts of one x-agent (paper Sec. III-A: predict n, update every n).
    update_every: int = 1
    #: With several o-agents (env.n_oagents > 1): whether the estimator tracks the other
    #: o-agents too (false: they are seen when in sight, and forgotten when hidden). It changes
    #: no model: it stays out of every model's and calibration's key.
    track_oagents: bool = True
    #: The most unseen steps between two sightings of one track (null: ``horizon``); a sighting
    #: after a longer gap starts a new track (docs/model.md "Tracks and gaps"). It changes no
    #: model: it stays out of every model's key.
    max_gap: int | None = None

    def validate(self) -> None:
        """Check the shared keys."""
        check_int("estimator.horizon", self.horizon, 1)
        check_int("estimator.update_every", self.update_every, 1)
        if self.max_gap is not None:
            check_int("estimator.max_gap", self.max_gap, 0)
        if not isinstance(self.track_oagents, bool):
            raise ConfigError(
                f"'estimator.track_oagents' must be true or false (got {self.track_oagents!r})"
            )

    @property
    def gap_limit(self) -> int:
        """:attr:`max_gap`, or ``horizon`` where it is null."""
        return self.horizon if self.max_gap is None else int(self.max_gap)

    def shared(self, estimator: E) -> E:
        """``estimator`` with the shared keys its constructor does not take (``max_gap``)."""
        estimator.max_gap = self.gap_limit
        return estimator
