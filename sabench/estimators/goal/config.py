"""Schema of ``conf/estimator/goal.yaml``."""

from __future__ import annotations

from dataclasses import dataclass, field

from sabench.errors import ConfigError
from sabench.estimators.goal.estimator import GoalEstimator
from sabench.estimators.goal.state import HOPS
from sabench.estimators.settings import EstimatorSettings, check_int, check_positive


@dataclass
class GoalConfig(EstimatorSettings):
    """Schema of ``conf/estimator/goal.yaml``."""

    #: Registry key.
    name: str = "goal"
    #: The model's eps in [0, 1] (known), or null: estimated online per episode.
    epsilon: float | None = None
    #: Beta prior (a0, b0) of an inferred eps (pseudo-counts of random and shortest moves).
    epsilon_prior: list[float] = field(default_factory=lambda: [1.0, 9.0])
    #: Number of values an inferred eps takes, evenly spaced on [0, 1] (both ends included).
    epsilon_grid: int = 11
    #: exact (the env's tie-broken next hops), relaxed (distances) or auto.
    hops: str = "auto"
    #: With hops=auto: exact hops on maps of at most this many free cells.
    exact_max_free: int = 1500
    #: Share of the goal posterior a rollout keeps, in (0, 1]; null: 1 (exact) / 0.95 (relaxed).
    goal_mass: float | None = None
    #: Most goals a rollout keeps; null: all (exact) / 256 (relaxed).
    max_goals: int | None = None
    #: With relaxed hops: the exact next hop for the goals whose field a rollout built.
    cached_hops: bool = True

    def validate(self) -> None:
        """Check the goal estimator's keys.

        Raises:
            ConfigError: one line naming the key, the value and what is allowed.
        """
        super().validate()
        eps = self.epsilon
        if eps is not None and not (
            not isinstance(eps, bool) and isinstance(eps, int | float) and 0.0 <= eps <= 1.0
        ):
            raise ConfigError(f"'estimator.epsilon' must be null or in [0, 1] (got {eps!r})")
        prior = list(self.epsilon_prior)
        if len(prior) != 2:
            raise ConfigError(
                f"'estimator.epsilon_prior' must be two numbers [a0, b0] > 0 (got {prior!r})"
            )
        for value in prior:
            try:
                check_positive("estimator.epsilon_prior", value)
            except ConfigError:
                raise ConfigError(
                    f"'estimator.epsilon_prior' must be two finite numbers [a0, b0] > 0 "
                    f"(got {prior!r})"
                ) from None
        check_int("estimator.epsilon_grid", self.epsilon_grid, 2)
        if self.hops not in HOPS:
            raise ConfigError(f"'estimator.hops' must be one of {list(HOPS)} (got {self.hops!r})")
        check_int("estimator.exact_max_free", self.exact_max_free, 0)
        mass = self.goal_mass
        if mass is not None:
            ok = not isinstance(mass, bool) and isinstance(mass, int | float)
            if not (ok and 0.0 < mass <= 1.0):
                raise ConfigError(f"'estimator.goal_mass' must be null or in (0, 1] (got {mass!r})")
        if self.max_goals is not None:
            check_int("estimator.max_goals", self.max_goals, 1)
        if not isinstance(self.cached_hops, bool):
            raise ConfigError(
                f"'estimator.cached_hops' must be true or false (got {self.cached_hops!r})"
            )

    def build(self) -> GoalEstimator:
        """A :class:`GoalEstimator`."""
        a0, b0 = self.epsilon_prior
        estimator = GoalEstimator(
            self.horizon,
            self.update_every,
            epsilon=self.epsilon,
            epsilon_prior=(a0, b0),
            epsilon_grid=self.epsilon_grid,
            hops=self.hops,
            exact_max_free=self.exact_max_free,
            goal_mass=self.goal_mass,
            max_goals=self.max_goals,
            cached_hops=self.cached_hops,
        )
        return self.shared(estimator)
