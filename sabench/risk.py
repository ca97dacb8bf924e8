"""Risk of acting on an estimate (paper eq. 14; docs/model.md, "Risk"). Pure functions on arrays.

``R(h) = sum_i P(E_i) * S(E_i)``: at horizon ``h`` the estimator's point prediction (the mode of
its cell distribution) is compared with the x-agent's true cell and falls in one event by the
Manhattan distance between them: ``hit`` (0), ``near`` (at most ``near_distance``) or ``miss``
(farther). ``P(E_i)`` is the event's frequency over held-out samples and ``S(E_i)`` its severity
(defaults 0, 0.5, 1). The trust horizon ``h*`` is the largest ``h`` such that ``R(h') <= R_max``
for every ``h' <= h``. Read as "the largest h with R(h) <= R_max" the two agree whenever risk
grows with the horizon; the prefix reading never trusts a horizon beyond one that failed
(docs/model.md, "Risk").
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from sabench.errors import ConfigError


@dataclass(frozen=True)
class RiskModel:
    """Events, their severities and the threshold ``R_max``.

    Attributes:
        events: Event names, nearest first.
        severities: Severity of each event, same order.
        near_distance: Largest Manhattan distance that counts as ``near``.
        threshold: ``R_max``.
    """

    events: tuple[str, ...] = ("hit", "near", "miss")
    severities: tuple[float, ...] = (0.0, 0.5, 1.0)
    near_distance: int = 1
    threshold: float = 0.3

    def __post_init__(self) -> None:
        if len(self.events) != 3 or len(self.severities) != 3:
            raise ConfigError(
                f"'risk.events' and 'risk.severities' must have 3 entries (hit, near, miss) "
                f"(got {list(self.events)} and {list(self.severities)})"
            )
        if not all(s >= 0 for s in self.severities):  # also refuses NaN
            raise ConfigError(f"'risk.severities' must be >= 0 (got {list(self.severities)})")
        if self.near_distance < 1:
            raise ConfigError(f"'risk.near_distance' must be >= 1 (got {self.near_distance})")
        if not self.threshold >= 0:
            raise ConfigError(f"'risk.threshold' must be >= 0 (got {self.threshold})")


def classify(distance: npt.ArrayLike, near_distance: int = 1) -> npt.NDArray[np.int64]:
    """Event index (0 hit, 1 near, 2 miss) of each Manhattan distance."""
    d = np.asarray(distance)
    return np.where(d == 0, 0, np.where(d <= near_distance, 1, 2)).astype(np.int64)


def event_probabilities(events: npt.ArrayLike, n_events: int = 3) -> npt.NDArray[np.float64]:
    """Frequency of each event index, shape ``(n_events,)``; NaNs if there is no sample."""
    e = np.asarray(events, dtype=np.int64)
    if e.size == 0:
        return np.full(n_events, np.nan)
    return np.bincount(e, minlength=n_events)[:n_events] / e.size


def risk(probabilities: npt.ArrayLike, severities: Sequence[float]) -> float:
    """``sum_i P(E_i) * S(E_i)``."""
    return float(np.dot(np.asarray(probabilities, dtype=float), np.asarray(severities, float)))


@dataclass
class HorizonRisk:
    """Event probabilities and risk at one horizon, each with a 95% CI."""

    n: int
    probabilities: npt.NDArray[np.float64]
    probabilities_lo: npt.NDArray[np.float64]
    probabilities_hi: npt.NDArray[np.float64]
    risk: float
    risk_lo: float
    risk_hi: float
    extra: dict[str, float] = field(default_factory=dict)


def cluster_bootstrap(
    values: npt.NDArray[np.float64],
    clusters: npt.NDArray[np.int64],
    rng: np.random.Generator,
    n_boot: int = 1000,
    level: float = 0.95,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Percentile CI of the column means of ``values`` (``(n, k)``), resampling whole clusters.

    Samples of one episode are correlated (one x-agent, consecutive steps), so the episode is the
    unit that is resampled, not the sample.

    Returns:
        ``(lo, hi)``, each of shape ``(k,)``.
    """
    values = np.asarray(values, dtype=float)
    if values.ndim == 1:
        values = values[:, None]
    ids, inverse = np.unique(clusters, return_inverse=True)
    n_clusters = ids.size
    sums = np.zeros((n_clusters, values.shape[1]))
    np.add.at(sums, inverse, values)
    counts = np.bincount(inverse, minlength=n_clusters).astype(float)
    if n_clusters < 2:
        mean = sums.sum(axis=0) / max(counts.sum(), 1.0)
        return mean, mean
    draw = rng.integers(0, n_clusters, size=(n_boot, n_clusters))
    weights = np.zeros((n_boot, n_clusters))
    np.add.at(weights, (np.repeat(np.arange(n_boot), n_clusters), draw.ravel()), 1.0)
    means = (weights @ sums) / (weights @ counts)[:, None]
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(means, [alpha, 1.0 - alpha], axis=0)
    return lo, hi


def horizon_risk(
    distances: npt.ArrayLike,
    clusters: npt.ArrayLike,
    model: RiskModel,
    rng: np.random.Generator,
    n_boot: int = 1000,
) -> HorizonRisk:
    """Events, risk and their cluster-bootstrap CIs from Manhattan errors at one horizon.

    Args:
        distances: Manhattan distance between predicted and true cell per sample, ``(n,)``.
        clusters: Episode of each sample, ``(n,)``.
        model: Severities and the near distance.
        rng: Generator of the bootstrap.
        n_boot: Bootstrap resamples.
    """
    events = classify(distances, model.near_distance)
    n = events.size
    if n == 0:
        nan3 = np.full(3, np.nan)
        return HorizonRisk(0, nan3, nan3, nan3, np.nan, np.nan, np.nan)
    onehot = np.eye(3)[events]
    severity = onehot @ np.asarray(model.severities, dtype=float)
    table = np.column_stack([onehot, severity])
    lo, hi = cluster_bootstrap(table, np.asarray(clusters), rng, n_boot)
    probs = onehot.mean(axis=0)
    return HorizonRisk(
        n=n,
        probabilities=probs,
        probabilities_lo=lo[:3],
        probabilities_hi=hi[:3],
        risk=risk(probs, model.severities),
        risk_lo=float(lo[3]),
        risk_hi=float(hi[3]),
    )


def trust_horizon(risks: Sequence[float], threshold: float) -> int:
    """Largest ``h`` (1-based) with ``R(h') <= threshold`` for all ``h' <= h``; 0 if ``R(1)`` fails.

    NaN risks (no samples at that horizon) end the trusted prefix.
    """
    h_star = 0
    for h, r in enumerate(risks, start=1):
        if not (r <= threshold):  # also False for NaN
            break
        h_star = h
    return h_star
