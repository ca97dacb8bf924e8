"""Calibrated regions: scores, coverage on synthetic predictions, the adaptive method, the store."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sabench.conformal.adaptive import AdaptiveLevels
from sabench.conformal.calibration import (
    Q_GRID,
    Calibration,
    calibration_key,
    load,
    save,
)
from sabench.conformal.scores import MAX_SCORE, Ranking, conformal_quantile, min_calibration
from sabench.envs.maps import GridMap
from sabench.errors import ModelError
from sabench.estimators.propagation import GridDist
from sabench.risk import RiskModel

OPEN = GridMap(np.zeros((9, 9), dtype=bool))
ORIGIN = (4, 4)


def _dist(
    rng: np.random.Generator, k: int, top: float | None = None
) -> dict[tuple[int, int], float]:
    """A random distribution over ``k`` cells around the origin (``top``: mass of the first)."""
    cells = [(4 + dr, 4 + dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1)][:k]
    p = rng.dirichlet(np.ones(k))
    if top is not None:
        p = np.concatenate(([top], (1 - top) * p[1:] / p[1:].sum()))
    return dict(zip(cells, p.tolist(), strict=True))


def _draw(rng: np.random.Generator, dist: dict[tuple[int, int], float]) -> tuple[int, int]:
    cells = list(dist)
    return cells[rng.choice(len(cells), p=np.array(list(dist.values())))]


def test_region_is_the_prefix_of_cells_scored_below_the_threshold() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        dist = _dist(rng, int(rng.integers(1, 10)))
        ranking = Ranking(dist, ORIGIN, OPEN)
        u = float(rng.random())
        for q in (0.0, 0.3, 0.9, 0.999, 1.0, 1.2, 1.7, MAX_SCORE):
            region = set(ranking.cells(q, u))
            for cell in map(tuple, np.argwhere(~OPEN.obstacles)):
                assert (cell in region) == (ranking.score(cell, u) <= q)
            assert ranking.size(q, u) == len(region)
            assert ranking.sizes(np.array([q]), u)[0] == len(region)
    # At the largest score every free cell is inside.
    assert ranking.size(MAX_SCORE, 0.5) == OPEN.free.shape[0]


def test_zero_cells_rank_by_distance_from_the_last_sighting() -> None:
    ranking = Ranking({ORIGIN: 1.0}, ORIGIN, OPEN)
    tail = ranking.cells(MAX_SCORE)[1:]
    d = [abs(r - 4) + abs(c - 4) for r, c in tail]
    assert d == sorted(d) and d[0] == 1 and len(tail) == 80
    # A GridDist ranks like the dict it stands for.
    window = np.zeros((3, 3))
    window[1, 1], window[0, 1] = 0.7, 0.3
    grid = Ranking(GridDist(3, 3, window), ORIGIN, OPEN)
    plain = Ranking({(4, 4): 0.7, (3, 4): 0.3}, ORIGIN, OPEN)
    assert grid.cells(1.5, 0.2) == plain.cells(1.5, 0.2)


def test_quantile_and_the_union_bound_minimum() -> None:
    scores = np.arange(1, 10) / 10.0  # n = 9
    assert conformal_quantile(scores, 0.1) == pytest.approx(0.9)  # ceil(10 * 0.9) = 9th
    assert conformal_quantile(scores, 0.2) == pytest.approx(0.8)
    assert conformal_quantile(scores, 0.05) == MAX_SCORE  # ceil(9.5) = 10 > n: every cell
    assert conformal_quantile(scores, 0.99) == pytest.approx(0.1)
    assert conformal_quantile(scores, 1.0) == -1.0
    assert conformal_quantile(np.array([np.nan, 0.5]), 0.5) == 0.5  # the NaN is left out
    assert min_calibration(10, 0.1) == 99
    assert min_calibration(10, 0.01) == 999


@pytest.mark.parametrize("top", [None, 0.95])
def test_split_coverage_is_exact_for_calibrated_and_overconfident_predictions(top) -> None:
    """Known error rates: the truth follows the prediction (calibrated) or a flatter law
    (overconfident); either way calibrated regions cover 1 - alpha, the naive ones do not."""
    rng = np.random.default_rng(1)
    alpha = 0.1

    def sample(n: int, overconfident: bool) -> list[tuple[Ranking, tuple[int, int], float]]:
        out = []
        for _ in range(n):
            dist = _dist(rng, 6, top)
            truth_law = dist
            if overconfident:  # the truth is uniform over the same cells
                truth_law = dict.fromkeys(dist, 1 / len(dist))
            out.append((Ranking(dist, ORIGIN, OPEN), _draw(rng, truth_law), float(rng.random())))
        return out

    for overconfident in (False, True):
        cal = sample(3000, overconfident)
        q = conformal_quantile([r.score(y, u) for r, y, u in cal], alpha)
        test = sample(4000, overconfident)
        covered = np.mean([r.score(y, u) <= q for r, y, u in test])
        assert abs(covered - (1 - alpha)) < 0.02, (overconfident, covered)
        if overconfident:
            # The uncalibrated region "cells up to 1 - alpha of the mass" under-covers.
            naive = np.mean([r.score(y, 0.0) <= 1 - alpha for r, y, u in test])
            assert naive < 1 - alpha - 0.05


def test_adaptive_levels_recover_coverage_under_shift() -> None:
    """Calibrated on sharp truths, tested on flat ones: split coverage falls, adaptive holds."""
    rng = np.random.default_rng(2)
    alpha, H = 0.1, 2
    cal_scores = np.full((2000, H), np.nan)
    for i in range(2000):
        for h in range(H):
            dist = _dist(rng, 6)
            cal_scores[i, h] = Ranking(dist, ORIGIN, OPEN).score(_draw(rng, dist), rng.random())
    levels = AdaptiveLevels(cal_scores, alpha, gamma=0.01)
    split = [conformal_quantile(cal_scores[:, h], alpha) for h in range(H)]
    hits_split, hits_adaptive = [], []
    for t in range(6000):
        levels.reveal(t)
        for h in range(1, H + 1):
            dist = _dist(rng, 6)
            truth = _draw(rng, dict.fromkeys(dist, 1 / 6))
            ranking, u = Ranking(dist, ORIGIN, OPEN), float(rng.random())
            s = ranking.score(truth, u)
            hits_split.append(s <= split[h - 1])
            covered = s <= levels.threshold(h)
            hits_adaptive.append(covered)
            levels.record(t, h, not covered)
    levels.reveal(None)
    assert np.mean(hits_split) < 1 - alpha - 0.05
    assert abs(np.mean(hits_adaptive) - (1 - alpha)) < 0.02
    assert levels.revealed.sum() == 6000 * H


def _calibration(horizon: int = 3, n: int = 200) -> Calibration:
    rng = np.random.default_rng(3)
    spec = {"version": 1, "estimator": {"name": "stationary", "horizon": horizon}, "model": None}
    # Manhattan errors: 0 at h = 1, 0/1 at h = 2, 2 at h = 3.
    manhattan = np.zeros((n, horizon), dtype=np.int64)
    manhattan[:, 1] = rng.integers(0, 2, n)
    manhattan[:, 2] = 2
    return Calibration(
        calibration_key(spec),
        spec,
        rng.random((n, horizon)),
        manhattan,
        np.tile(np.linspace(0, 50, len(Q_GRID)), (horizon, 1)),
        np.array([5.0, 12.0, 20.0]),
    )


def test_auto_horizons_from_a_calibration() -> None:
    cal = _calibration()
    model = RiskModel(threshold=0.3)
    assert cal.risk(model) == pytest.approx([0.0, 0.5 * np.mean(cal.manhattan[:, 1]), 1.0])
    # R(1) = 0 <= 0.3, R(2) ~ 0.25 <= 0.3, R(3) = 1: h* = 2, so age 1 is the last trusted.
    assert cal.trust_distribution(model) == 1
    assert cal.trust_distribution(replace(model, threshold=0.1)) == 0
    # Regions at alpha = 0.1 hold ~22.5 cells (the curve at q ~ 0.9): never below 5, 12, 20.
    assert cal.trust_region(0.1) == 0
    cal.reachable = np.array([50.0, 50.0, 10.0])
    assert cal.trust_region(0.1) == 1


def test_store_round_trip_and_refusals(tmp_path: Path) -> None:
    cal = _calibration()
    path = save(cal, tmp_path)
    back = load(path, cal.spec)
    np.testing.assert_allclose(back.scores, cal.scores.astype(np.float32))
    assert back.key == cal.key and back.path == path
    other = {**cal.spec, "model": "gru-000000000000"}
    with pytest.raises(ModelError, match=r"another model or config.*model"):
        load(path, other)
    path.write_bytes(path.read_bytes() + b"x")
    with pytest.raises(ModelError, match="changed"):
        load(path, cal.spec)
    json_path = path.with_suffix(".json")
    json_path.write_text("{")
    with pytest.raises(ModelError, match="unreadable"):
        load(path, cal.spec)
    json.dumps(cal.spec)  # the spec is plain JSON


def test_a_calibration_made_now_equals_the_one_loaded(tmp_path: Path) -> None:
    from sabench.conformal.calibration import calibrate
    from sabench.estimators import StationaryConfig

    spec = {
        "version": 1,
        "estimator": {"name": "stationary", "horizon": 3},
        "model": None,
        "world": {
            "size": 8,
            "obstacle_density": 0.1,
            "epsilon": 0.1,
            "xagent_policy": "epsilon_shortest",
        },
        "episodes": 30,
        "seed": 0,
        "length": 32,
        "min_history": 4,
    }
    made = calibrate(StationaryConfig(horizon=3).build(), spec)
    back = load(save(made, tmp_path), spec)
    np.testing.assert_array_equal(made.scores, back.scores)
    np.testing.assert_array_equal(made.region_curve, back.region_curve)
    assert made.thresholds(0.1).tolist() == back.thresholds(0.1).tolist()
