"""Schema of the ``conformal`` block of ``conf/config.yaml``: calibrated prediction regions."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from sabench.errors import ConfigError

#: Values of ``conformal.method``.
METHODS: tuple[str, ...] = ("split", "adaptive")


@dataclass
class CalibrationWorld:
    """The worlds calibration trajectories are drawn in (``conformal.data``).

    Fixed by default at the standard world, so that a run with other ``env.*`` values tests a
    calibration made elsewhere (a distribution shift), as the GRU's training data does.
    """

    #: Grid side; null means the run's ``size``.
    size: int | None = None
    #: Obstacle density.
    obstacle_density: float = 0.1
    #: x-agent epsilon.
    epsilon: float = 0.1
    #: x-agent behaviour.
    xagent_policy: str = "epsilon_shortest"


@dataclass
class ConformalConfig:
    """Schema of the ``conformal`` block (docs/model.md, "Prediction regions")."""

    #: Miscoverage alpha: regions cover the true cell with probability 1 - alpha per horizon.
    alpha: float = 0.1
    #: Regions used in the loop (controller.belief=region): split (fixed calibrated thresholds
    #: per horizon and track-length bin) or adaptive (each one's level updated from the errors
    #: revealed h steps later).
    method: str = "split"
    #: Calibration trajectories (a split of their own, disjoint from training and test), seen
    #: through the run's gap model; each gives one anchor per track-length bin.
    calibration_episodes: int = 2000
    #: Seed of the calibration trajectories and of their anchors.
    seed: int = 0
    #: Step size of the adaptive method.
    gamma: float = 0.005
    #: Make a missing calibration on demand (false: refuse instead).
    calibrate_if_missing: bool = True
    data: CalibrationWorld = field(default_factory=CalibrationWorld)

    def validate(self, horizon: int) -> None:
        """Check the ranges; ``horizon`` is the estimator's ``H`` (for the union bound).

        Raises:
            ConfigError: on the first bad value.
        """
        a = self.alpha
        if isinstance(a, bool) or not (isinstance(a, int | float) and 0 < a < 1):
            raise ConfigError(f"'conformal.alpha' must be a number in (0, 1) (got {a!r})")
        if self.method not in METHODS:
            raise ConfigError(
                f"'conformal.method' must be one of {list(METHODS)} (got {self.method!r})"
            )
        n = self.calibration_episodes
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ConfigError(
                f"'conformal.calibration_episodes' must be an integer >= 1 (got {n!r})"
            )
        need = math.ceil(horizon / a - 1 - 1e-9)
        if n < need:
            raise ConfigError(
                f"'conformal.calibration_episodes' is {n}, too few for conformal.alpha={a} over "
                f"estimator.horizon={horizon}: the joint level 1 - alpha/H needs at least "
                f"H/alpha - 1 = {need} calibration trajectories"
            )
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"'conformal.seed' must be an integer >= 0 (got {self.seed!r})")
        g = self.gamma
        if isinstance(g, bool) or not (isinstance(g, int | float) and 0 < g < 1):
            raise ConfigError(f"'conformal.gamma' must be a number in (0, 1) (got {g!r})")
        from sabench.envs import check_env_args

        d = self.data
        try:
            check_env_args(d.size or 15, 0, d.obstacle_density, 1, d.epsilon, None, d.xagent_policy)
        except ConfigError as err:
            message = str(err)
            for key in ("size", "obstacle_density", "epsilon", "xagent_policy"):
                message = message.replace(f"'{key}'", f"'conformal.data.{key}'")
            raise ConfigError(message) from None

    def world(self, size: int) -> dict[str, Any]:
        """The calibration world with ``size`` filled in where it is null."""
        out = asdict(self.data)
        if out["size"] is None:
            out["size"] = size
        return out
