"""Risk of acting on an estimate (docs/model.md "Risk", paper eq. 14): hand-computed answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sabench.errors import ConfigError
from sabench.risk import (
    RiskModel,
    classify,
    cluster_bootstrap,
    event_probabilities,
    horizon_risk,
    risk,
    trust_horizon,
)

DISTANCES = [0, 0, 1, 2, 5]


def test_classify_hit_near_miss() -> None:
    assert classify(DISTANCES).tolist() == [0, 0, 1, 2, 2]
    assert classify(DISTANCES, near_distance=2).tolist() == [0, 0, 1, 1, 2]
    assert classify(np.array([3, 0, 1])).dtype == np.int64


def test_event_probabilities_and_risk() -> None:
    probs = event_probabilities(classify(DISTANCES))
    assert probs.tolist() == pytest.approx([0.4, 0.2, 0.4])
    assert risk(probs, (0.0, 0.5, 1.0)) == pytest.approx(0.5)
    assert risk(probs, (0.0, 0.0, 1.0)) == pytest.approx(0.4)
    assert risk([1.0, 0.0, 0.0], (0.0, 0.5, 1.0)) == 0.0
    # an event that never happens still has its slot
    assert event_probabilities([2, 2]).tolist() == [0.0, 0.0, 1.0]


def test_event_probabilities_of_nothing_are_nan() -> None:
    probs = event_probabilities([])
    assert probs.shape == (3,)
    assert np.isnan(probs).all()


@pytest.mark.parametrize(
    ("risks", "threshold", "expected"),
    [
        ([0.1, 0.2, 0.3, 0.4], 0.3, 3),  # monotone; equality is trusted (<=)
        ([0.1, 0.2, 0.25, 0.4, 0.2, 0.1], 0.3, 3),  # non-monotone: h=5,6 pass but follow a fail
        ([0.1, math.nan, 0.1], 0.3, 1),  # NaN (no samples) ends the prefix
        ([math.nan, 0.1], 0.3, 0),
        ([0.5, 0.1, 0.1], 0.3, 0),  # R(1) fails
        ([0.1, 0.1, 0.1], 0.3, 3),  # every horizon trusted
        ([], 0.3, 0),
        ([0.0, 0.0], 0.0, 2),
    ],
)
def test_trust_horizon(risks: list[float], threshold: float, expected: int) -> None:
    assert trust_horizon(risks, threshold) == expected


def test_cluster_bootstrap_contains_the_mean() -> None:
    rng = np.random.default_rng(0)
    clusters = np.repeat(np.arange(20), 5)
    values = rng.random((100, 2))
    lo, hi = cluster_bootstrap(values, clusters, np.random.default_rng(1), n_boot=500)
    mean = values.mean(axis=0)
    assert lo.shape == hi.shape == (2,)
    assert np.all(lo < mean) and np.all(mean < hi)
    assert np.all(hi - lo < 0.3)


def test_cluster_bootstrap_degenerate_for_a_constant() -> None:
    values = np.full(12, 0.7)
    clusters = np.repeat(np.arange(4), 3)
    lo, hi = cluster_bootstrap(values, clusters, np.random.default_rng(0), n_boot=200)
    assert lo.tolist() == pytest.approx([0.7])
    assert hi.tolist() == pytest.approx([0.7])


def test_cluster_bootstrap_one_cluster_is_its_mean() -> None:
    values = np.array([0.0, 1.0, 1.0, 0.0])
    lo, hi = cluster_bootstrap(values, np.zeros(4, dtype=np.int64), np.random.default_rng(0))
    assert lo.tolist() == hi.tolist() == [0.5]


def test_cluster_bootstrap_resamples_whole_clusters_pooled() -> None:
    # Cluster 0: three samples of 1; cluster 1: one sample of 0. A resample is {00, 01, 10, 11}:
    # pooled means 1, 0.75, 0.75, 0, so the median is 0.75 (a mean of cluster means: 0.5).
    values = np.array([1.0, 1.0, 1.0, 0.0])
    clusters = np.array([0, 0, 0, 1])
    lo, hi = cluster_bootstrap(values, clusters, np.random.default_rng(0), n_boot=1001, level=0.0)
    assert lo.tolist() == hi.tolist() == [0.75]
    lo, hi = cluster_bootstrap(values, clusters, np.random.default_rng(0), n_boot=1000)
    assert (lo.tolist(), hi.tolist()) == ([0.0], [1.0])


def test_horizon_risk_small_array() -> None:
    clusters = np.array([0, 0, 1, 1, 2])
    r = horizon_risk(DISTANCES, clusters, RiskModel(), np.random.default_rng(0), n_boot=400)
    assert r.n == 5
    assert r.probabilities.tolist() == pytest.approx([0.4, 0.2, 0.4])
    assert r.risk == pytest.approx(0.5)
    assert np.all(r.probabilities_lo <= r.probabilities + 1e-12)
    assert np.all(r.probabilities <= r.probabilities_hi + 1e-12)
    assert 0.0 <= r.risk_lo < 0.5 < r.risk_hi <= 1.0


def test_horizon_risk_custom_model() -> None:
    model = RiskModel(severities=(0.0, 0.2, 1.0), near_distance=2)
    r = horizon_risk(DISTANCES, np.arange(5), model, np.random.default_rng(0), n_boot=100)
    assert r.probabilities.tolist() == pytest.approx([0.4, 0.4, 0.2])
    assert r.risk == pytest.approx(0.28)


def test_horizon_risk_of_nothing() -> None:
    r = horizon_risk([], [], RiskModel(), np.random.default_rng(0))
    assert r.n == 0
    assert math.isnan(r.risk) and math.isnan(r.risk_lo) and math.isnan(r.risk_hi)
    assert np.isnan(r.probabilities).all()


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"severities": (0.0, 1.0)}, "risk.severities"),
        ({"severities": (0.0, 0.5, 1.0, 2.0)}, "risk.severities"),
        ({"severities": (0.0, -0.5, 1.0)}, "risk.severities"),
        ({"events": ("hit", "miss")}, "risk.events"),
        ({"threshold": -0.1}, "risk.threshold"),
        ({"near_distance": 0}, "risk.near_distance"),
    ],
)
def test_risk_model_refuses_bad_values(kwargs: dict[str, object], key: str) -> None:
    with pytest.raises(ConfigError, match=f"'{key}'"):
        RiskModel(**kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"severities": (0.0, math.nan, 1.0)}, "risk.severities"),
        ({"threshold": math.nan}, "risk.threshold"),
    ],
)
def test_risk_model_refuses_nan(kwargs: dict[str, object], key: str) -> None:
    with pytest.raises(ConfigError, match=f"'{key}'"):
        RiskModel(**kwargs)  # type: ignore[arg-type]


def test_risk_model_defaults() -> None:
    model = RiskModel()
    assert model.events == ("hit", "near", "miss")
    assert model.severities == (0.0, 0.5, 1.0)
    assert model.near_distance == 1
    assert model.threshold == 0.3
