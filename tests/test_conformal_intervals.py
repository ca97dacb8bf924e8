"""Coverage intervals with the calibration draw, and region sizes of every method."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sabench.conformal.calibration import CALIBRATION_VERSION, Calibration, calibration_key
from sabench.conformal.intervals import (
    Draws,
    Stream,
    beta_deviations,
    beta_law,
    coverage_intervals,
    replay,
)
from sabench.conformal.scores import Ranking
from sabench.conformal.study import COLUMNS, CoverageScorer
from sabench.envs.maps import GridMap
from sabench.estimators.base import Rollout
from sabench.risk import cluster_bootstrap

OPEN = GridMap(np.zeros((7, 7), dtype=bool))
CENTRE = (3, 3)
NEAR = [(3 + dr, 3 + dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1)]


def _dist(rng: np.random.Generator) -> dict[tuple[int, int], float]:
    return dict(zip(NEAR, rng.dirichlet(np.ones(9)).tolist(), strict=True))


def _draw(rng: np.random.Generator, dist: dict[tuple[int, int], float]) -> tuple[int, int]:
    return NEAR[rng.choice(9, p=np.array([dist.get(c, 0.0) for c in NEAR]))]


def _calibration(n: int, H: int, rng: np.random.Generator) -> Calibration:
    """Scores of predictions whose truth follows them (calibrated)."""
    scores = np.empty((n, H))
    for i in range(n):
        for h in range(H):
            dist = _dist(rng)
            scores[i, h] = Ranking(dist, CENTRE, OPEN).score(_draw(rng, dist), rng.random())
    spec = {"version": CALIBRATION_VERSION, "estimator": {"name": "x", "horizon": H}}
    sizes = np.zeros((n, H))
    return Calibration(
        calibration_key(spec), spec, scores, np.zeros((n, H), int), sizes, np.ones(H)
    )


def _study(cal: Calibration, trajectories: int, shift: bool, seed: int = 0) -> tuple:
    """The scorer driven as :func:`sabench.runner.horizon.evaluate` drives it: per trajectory,
    the errors due by each anchor revealed before it is scored, every one at the end.

    Returns the scorer, the samples, and per sample the sizes of the regions at the split,
    adaptive, joint split and joint adaptive thresholds in use, counted here with the scorer's
    own draws ``u`` (its stream, replayed)."""
    rng = np.random.default_rng(seed + 1)
    H = cal.horizon
    scorer = CoverageScorer(cal, 0.1, 0.05, seed=seed)
    us = np.random.default_rng([seed, 5051])
    rows, sizes = [], []
    for episode in range(trajectories):
        for t in range(3, 15):
            scorer.reveal(t)
            dists = [_dist(rng) for _ in range(H)]
            rollout = Rollout(CENTRE, t, np.full((H, 4), 0.25), dists)
            for h in range(1, H + 1):
                law = dict.fromkeys(NEAR, 1 / 9) if shift else dists[h - 1]
                true = _draw(rng, law)
                q = (
                    scorer.split[0, h - 1],
                    scorer.adaptive.threshold(h),
                    scorer.joint[0, h - 1],
                    scorer.adaptive_joint.threshold(h),
                )
                ranking, u = Ranking(dists[h - 1], CENTRE, OPEN), us.random()
                sizes.append([ranking.size(float(x), u) for x in q])
                rows.append((episode, t, h, *scorer.score(OPEN, rollout, t, h, 0, true)))
        scorer.reveal(None)
    samples = pd.DataFrame(rows, columns=["episode", "anchor", "horizon", *COLUMNS])
    return scorer, samples, np.array(sizes, dtype=float)


def test_replayed_with_the_calibration_itself_the_flags_are_the_scorers() -> None:
    """The bootstrap recomputes thresholds as the run does: the split ones, and the adaptive
    ones with each error applied when the study applied it (shifted truth: levels move)."""
    cal = _calibration(300, 3, np.random.default_rng(0))
    _, samples, _ = _study(cal, 30, shift=True)
    stream = Stream.of(samples, 3)
    draws = Draws.of(cal.scores, None, None, {0}, False, 1, None)
    own = np.ones((2, 3), dtype=bool)
    for target, gamma, column in (
        (0.1, 0.0, "covered_split"),
        (0.1, 0.05, "covered_adaptive"),
        (0.1 / 3, 0.0, "covered_joint_split"),
        (0.1 / 3, 0.05, "covered_joint_adaptive"),
    ):
        flags = replay(stream, draws, own, target, gamma)[0]
        assert flags.tolist() == samples[column].astype(bool).tolist(), column


def test_coverage_intervals_include_the_calibration_draw() -> None:
    """n = 200 calibration scores of exchangeable data: the coverage of the split region is
    Beta(181, 20) given them, sd 0.021; 20,000 test samples in 4,000 trajectories add only
    sd 0.002. The interval must be about +-1.96 x 0.021 wide, not the test draw's +-0.004."""
    rng = np.random.default_rng(4)
    n, m, per = 200, 20_000, 5
    scores = rng.random((n, 1))
    samples = pd.DataFrame(
        {
            "episode": np.repeat(np.arange(m // per), per),
            "anchor": np.tile(np.arange(per), m // per),
            "horizon": 1,
            "score": rng.random(m),
        }
    )
    marginal, joint = coverage_intervals(
        Stream.of(samples, 1), scores, 0.1, 0.0, seed=0, n_boot=1000
    )
    lo, hi = marginal[("split", 1)]
    k, rest = beta_law(n, 0.1)
    assert (k, rest) == (181, 20)
    sd = np.sqrt(k * rest / ((k + rest) ** 2 * (k + rest + 1)) + 0.09 / m)
    assert hi - lo == pytest.approx(2 * 1.96 * sd, rel=0.25)
    covered = (samples["score"] <= np.sort(scores[:, 0])[k - 1]).to_numpy(float)
    assert lo < covered.mean() < hi
    # The test draw alone (what the study reported before) is several times narrower.
    t_lo, t_hi = cluster_bootstrap(covered, samples["episode"].to_numpy(), rng, 1000)
    assert (hi - lo) > 4 * float(t_hi[0] - t_lo[0])
    # One horizon: the joint regions are the marginal ones.
    assert joint["split"] == pytest.approx((lo, hi), abs=0.01)
    # The Beta law's own draws: centred, with the sd above.
    dev = beta_deviations(2000, 0.1, 20_000, rng)
    assert abs(dev.mean()) < 2e-4 and dev.std() == pytest.approx(0.0067, rel=0.05)
    assert beta_law(5, 0.1) is None and not beta_deviations(5, 0.1, 3, rng).any()


def test_every_method_reports_region_sizes_and_whole_map_shares() -> None:
    """Under a shift the adaptive joint regions grow to the whole map (the reason the joint
    sizes must be reported); the tables count them as the samples do."""
    cal = _calibration(300, 3, np.random.default_rng(0))
    scorer, samples, sizes = _study(cal, 30, shift=True)
    assert (samples["free_cells"] == 49).all()
    columns = ["region_split", "region_adaptive", "region_joint_split", "region_joint_adaptive"]
    np.testing.assert_array_equal(samples[columns].to_numpy(), sizes)
    per_h, joint = scorer.tables(samples, seed=0, n_boot=200)
    assert set(per_h["method"]) == {"split", "adaptive"} and len(per_h) == 6
    for _, row in per_h.iterrows():
        g = samples[samples["horizon"] == row.horizon]
        assert row.region_cells == pytest.approx(g[f"region_{row.method}"].mean())
        assert row.region_whole_map == pytest.approx((g[f"region_{row.method}"] == 49).mean())
        assert row.coverage == pytest.approx(g[f"covered_{row.method}"].mean())
        assert row.coverage_lo <= row.coverage <= row.coverage_hi
    adaptive = joint.set_index("method").loc["adaptive"]
    assert adaptive.anchors == 30 * 12
    assert adaptive.region_cells == pytest.approx(samples["region_joint_adaptive"].mean())
    whole = (samples["region_joint_adaptive"] == 49).mean()
    assert adaptive.region_whole_map == pytest.approx(whole) and 0 < whole < 1
    assert adaptive.coverage_lo <= adaptive.coverage <= adaptive.coverage_hi
