"""Calibrated regions: scores, coverage on synthetic predictions, the adaptive method, the store."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sabench.conformal.adaptive import AdaptiveLevels
from sabench.conformal.calibration import (
    CALIBRATION_VERSION,
    Calibration,
    calibration_key,
    load,
    save,
)
from sabench.conformal.scores import (
    MAX_SCORE,
    Ranking,
    SizeTally,
    conformal_quantile,
    min_calibration,
)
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
    spec = {
        "version": CALIBRATION_VERSION,
        "estimator": {"name": "stationary", "horizon": horizon},
        "model": None,
    }
    # Manhattan errors: 0 at h = 1, 0/1 at h = 2, 2 at h = 3.
    manhattan = np.zeros((n, horizon), dtype=np.int64)
    manhattan[:, 1] = rng.integers(0, 2, n)
    manhattan[:, 2] = 2
    scores = rng.random((n, horizon))
    # Mean region sizes of 25 cells per unit of threshold; every cell (50) at MAX_SCORE.
    return Calibration(
        calibration_key(spec),
        spec,
        scores,
        manhattan,
        25.0 * scores,
        np.array([5.0, 12.0, 20.0]),
        free_cells=np.full(n, 50),
    )


def _stored(cal: Calibration) -> Calibration:
    """``cal`` with every array a file holds: one bin (the first) holding every anchor."""
    n = cal.scores.shape[0]
    return replace(
        cal,
        scores0=cal.scores.copy(),
        group=np.zeros(n, dtype=np.int64),
        trajectory=np.arange(n),
        length=np.ones(n, dtype=np.int64),
        pooled_sizes=cal.region_sizes.copy(),
    )


def test_auto_horizons_from_a_calibration() -> None:
    cal = _calibration()
    model = RiskModel(threshold=0.3)
    assert cal.risk(model) == pytest.approx([0.0, 0.5 * np.mean(cal.manhattan[:, 1]), 1.0])
    # R(1) = 0 <= 0.3, R(2) ~ 0.25 <= 0.3, R(3) = 1: h* = 2, so age 1 is the last trusted.
    assert cal.trust_distribution(model) == 1
    assert cal.trust_distribution(replace(model, threshold=0.1)) == 0
    # Regions at alpha = 0.1 hold ~22.5 cells (25 q at q ~ 0.9): never below 5, 12, 20.
    assert cal.region_cells(0.1) == pytest.approx(25.0 * cal.thresholds(0.1)[0])
    assert cal.region_cells(0.001).tolist() == [50.0] * 3  # past the largest score: every cell
    assert cal.trust_region(0.1) == 0
    cal.reachable = np.array([50.0, 50.0, 10.0])
    assert cal.trust_region(0.1) == 1


def test_store_round_trip_and_refusals(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="needs"):
        save(_calibration(), tmp_path)  # a hand-made one without the bins' arrays
    cal = _stored(_calibration())
    path = save(cal, tmp_path)
    back = load(path, cal.spec)
    for name in ("scores", "scores0", "group", "trajectory", "length", "region_sizes"):
        np.testing.assert_array_equal(getattr(back, name), getattr(cal, name))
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
        "version": CALIBRATION_VERSION,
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
    np.testing.assert_array_equal(made.region_sizes, back.region_sizes)
    assert made.thresholds(0.1).tolist() == back.thresholds(0.1).tolist()
    assert made.thresholds(0.1, loop=True).tolist() == back.thresholds(0.1, loop=True).tolist()


def _calibration_spec(episodes: int = 40) -> dict:
    return {
        "version": CALIBRATION_VERSION,
        "estimator": {"name": "kalman", "horizon": 4},
        "model": None,
        "world": {
            "size": 8,
            "obstacle_density": 0.1,
            "epsilon": 0.1,
            "xagent_policy": "epsilon_shortest",
        },
        "episodes": episodes,
        "seed": 0,
        "length": 32,
        "min_history": 4,
    }


def test_region_cells_are_the_exact_mean_size_of_the_calibration_regions(monkeypatch) -> None:
    """Every ranking the calibration scores is recorded with its draw ``u`` and at ``u = 0``:
    the scores are kept as computed (float64), and the calibration's region size at each level
    is the mean size of the loop's regions (``u = 0``) of each track-length bin at that bin's
    threshold, weighted by the bin's anchors (what the loop hands over), not a grid point."""
    from sabench.conformal.calibration import calibrate
    from sabench.estimators import KalmanConfig

    seen: list[tuple[Ranking, float, float]] = []
    score = Ranking.score

    def recording(self: Ranking, cell: tuple[int, int], u: float) -> float:
        s = score(self, cell, u)
        seen.append((self, u, s))
        return s

    monkeypatch.setattr(Ranking, "score", recording)
    n, H = 40, 4
    cal = calibrate(KalmanConfig(horizon=H).build(), _calibration_spec(n), progress=False)
    N = cal.scores.shape[0]
    assert len(seen) == 2 * N * H  # update_every = 1: every anchor scores every horizon, twice
    by = np.array(seen, dtype=object).reshape(N, H, 2, 3)
    assert cal.scores.dtype == np.float64
    assert cal.scores.tolist() == by[:, :, 0, 2].astype(float).tolist()  # not rounded
    assert (by[:, :, 1, 1] == 0.0).all()
    assert cal.scores0.tolist() == by[:, :, 1, 2].astype(float).tolist()
    table = cal.table(loop=True)
    for alpha in (0.05, 0.1, 0.3, 0.6):
        q, own = cal.thresholds(alpha, loop=True), table.own(alpha)
        exact = []
        for h in range(H):
            sizes = [
                r.size(q[b if own[b, h] else table.pooled, h], 0.0)
                for (r, _, _), b in zip(by[:, h, 1], cal.group, strict=True)
            ]
            exact.append(np.mean(sizes))
        np.testing.assert_allclose(cal.region_cells(alpha), exact, rtol=1e-12)
    # The tally is the mean of Ranking.sizes at any thresholds, in any order.
    tally = SizeTally()
    for r, u, _ in by[:, 2, 0]:
        tally.add(r, u)
    qs = np.array([1.7, -0.5, 0.0, 0.31, 0.999, 1.0, 1.02, MAX_SCORE])
    want = np.mean([r.sizes(np.sort(qs), u) for r, u, _ in by[:, 2, 0]], axis=0)
    np.testing.assert_allclose(tally.mean(np.sort(qs)), want, rtol=1e-12)
    np.testing.assert_allclose(tally.mean(qs), want[np.argsort(np.argsort(qs))], rtol=1e-12)


def test_scores_near_one_keep_their_float64_value_in_the_file(tmp_path: Path) -> None:
    """Scores just below 1 (a true cell of tiny probability) are distinct calibration scores:
    in float32 they round to 1.0 and tie with each other and the thresholds move."""
    cal = _calibration(n=40)
    near = 1.0 - np.arange(1, 41) * 1e-9
    cal.scores[:, 0] = near
    cal.region_sizes[:, 0] = np.arange(40.0)
    back = load(save(_stored(cal), tmp_path), cal.spec)
    assert back.scores.dtype == back.scores0.dtype == np.float64
    np.testing.assert_array_equal(back.scores0[:, 0], near)
    assert back.thresholds(0.1, loop=True)[0, 0] == near[3] < 1.0  # the 37th smallest of 40
    assert back.region_cells(0.1)[0] == 3.0


def test_calibration_files_of_an_older_format_are_refused(tmp_path: Path) -> None:
    import io

    from sabench.io import sha256

    cal = _stored(_calibration())
    path = save(cal, tmp_path)
    sidecar = path.with_suffix(".json")
    data = json.loads(sidecar.read_text())
    # A float32 file under the current version (arrays rewritten, checksum updated) ...
    buf = io.BytesIO()
    with np.load(path) as arrays:
        kept = {k: arrays[k] for k in arrays.files}
    np.savez_compressed(buf, **{**kept, "scores": cal.scores.astype(np.float32)})
    path.write_bytes(buf.getvalue())
    sidecar.write_text(json.dumps({**data, "sha256": sha256(path)}))
    with pytest.raises(ModelError, match=r"'scores' is float32.*stores float64.*sabench\.train"):
        load(path, cal.spec)
    # ... and a version-1 sidecar (float32 scores, sizes on a grid): one line, what to do.
    old = {**data, "spec": {**data["spec"], "version": 1}}
    sidecar.write_text(json.dumps(old))
    needle = rf"of version 1 .*reads version {CALIBRATION_VERSION}: remake it"
    with pytest.raises(ModelError, match=needle) as err:
        load(path, cal.spec)
    assert "\n" not in str(err.value)
