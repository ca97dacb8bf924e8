"""The report's bootstrap (:mod:`sabench.report.boot`) against the old formulation, an index
matrix per interval (:func:`sabench.report.aggregate.bootstrap_ci`): both are the percentile
bootstrap of a mean drawn differently, so their intervals agree up to the Monte Carlo error of
``n_boot`` resamples. The check (:func:`_agree`) compares the average bounds over several seeds
within four standard errors, and fails for a routine that is off (one that resamples half the
sample, or shifts its draws)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pandas as pd
import pytest

from sabench.report import boot
from sabench.report.aggregate import bootstrap_ci

SEEDS = range(6)
N_BOOT = 1000


def _old(x: np.ndarray, seed: int) -> tuple[float, float]:
    return bootstrap_ci(x, np.random.default_rng([seed, 99]), N_BOOT)


def _shared(x: np.ndarray, seed: int) -> tuple[float, float]:
    return boot.interval(x, seed, N_BOOT)


def _column(x: np.ndarray, seed: int) -> tuple[float, float]:
    return boot.column_ci(x, np.random.default_rng([seed, 7]), N_BOOT)


def _agree(
    x: np.ndarray, new: Callable[[np.ndarray, int], tuple[float, float]], z: float = 4.0
) -> None:
    """The bounds of ``new`` and of the old formulation, averaged over :data:`SEEDS`, differ by
    at most ``z`` standard errors (their spread over the seeds), and the widths by 10%."""
    old = np.array([_old(x, s) for s in SEEDS])
    got = np.array([new(x, s) for s in SEEDS])
    se = np.sqrt((old.var(axis=0, ddof=1) + got.var(axis=0, ddof=1)) / len(SEEDS))
    width = float(old[:, 1].mean() - old[:, 0].mean())
    gap = np.abs(old.mean(axis=0) - got.mean(axis=0))
    assert np.all(gap <= z * se + 0.01 * width), (old.mean(axis=0), got.mean(axis=0), se)
    assert got[:, 1].mean() - got[:, 0].mean() == pytest.approx(width, rel=0.1)


RNG = np.random.default_rng(2024)
#: Samples of the shapes the report resamples: rare counts, steps, CPU times, a difference of
#: paired steps, time to destination with failures (NaN).
SAMPLES: dict[str, np.ndarray] = {
    "collisions": RNG.poisson(0.2, 400).astype(float),
    "steps": RNG.integers(10, 60, 400).astype(float),
    "cpu": RNG.lognormal(3.0, 1.0, 400),
    "paired": (RNG.integers(10, 30, 400) - RNG.integers(10, 30, 400)).astype(float),
    "time": np.where(RNG.random(400) < 0.3, np.nan, RNG.integers(10, 40, 400)).astype(float),
}


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_the_shared_counts_give_the_old_intervals(name: str) -> None:
    _agree(SAMPLES[name], _shared)


@pytest.mark.parametrize(
    "x",
    [
        RNG.integers(-3, 4, 30_000).astype(float),  # few distinct values: multinomial over them
        RNG.lognormal(2.0, 1.0, 30_000),  # many: the binned draw
        np.concatenate([RNG.normal(100.0, 10.0, 29_990), RNG.normal(1e4, 1e3, 10)]),  # outliers
    ],
    ids=["distinct", "binned", "outliers"],
)
def test_a_large_pool_gives_the_old_intervals(x: np.ndarray) -> None:
    assert x.size * N_BOOT > boot.SHARED_MAX or x.size > boot.INDEX_MAX // N_BOOT
    _agree(x, _column)


def test_the_check_fails_for_a_routine_that_is_off() -> None:
    x = SAMPLES["steps"]

    def half(v: np.ndarray, seed: int) -> tuple[float, float]:  # resamples n / 2: too wide
        rng = np.random.default_rng(seed)
        means = v[rng.integers(0, v.size, size=(N_BOOT, v.size // 2))].mean(axis=1)
        lo, hi = np.quantile(means, [0.025, 0.975])
        return float(lo), float(hi)

    def shifted(v: np.ndarray, seed: int) -> tuple[float, float]:  # a draw that leans high
        lo, hi = boot.interval(v, seed, N_BOOT)
        return lo + 0.2 * (hi - lo), hi + 0.2 * (hi - lo)

    for wrong in (half, shifted):
        with pytest.raises(AssertionError):
            _agree(x, wrong)


def test_the_counts_are_a_multinomial_draw_of_n_units() -> None:
    c = boot.counts(50, 3, 400)
    assert c.shape == (400, 50) and np.all(c.sum(axis=1) == 50) and np.all(c >= 0)
    assert c.mean() == pytest.approx(1.0) and c.var() == pytest.approx(1 - 1 / 50, rel=0.1)
    assert boot.counts(50, 3, 400) is c  # drawn once
    assert not np.array_equal(boot.counts(50, 4, 400), c)
    x = np.arange(50.0)
    assert np.allclose(boot.shared_means(x[:, None], 3, 400)[:, 0], c @ x / 50)


def test_a_unit_without_a_value_is_drawn_and_left_out_of_its_resample_mean() -> None:
    x = np.array([1.0, np.nan, 3.0, np.nan, 7.0])
    c = boot.counts(5, 0, 300)
    got = boot.shared_means(x[:, None], 0, 300)[:, 0]
    valid = ~np.isnan(x)
    drawn = c[:, valid].sum(axis=1)
    want = np.where(drawn > 0, c[:, valid] @ x[valid] / np.maximum(drawn, 1), np.nan)
    assert np.allclose(got, want, equal_nan=True)


def test_a_column_has_one_interval_wherever_it_is() -> None:
    x, y = SAMPLES["steps"], SAMPLES["cpu"]
    alone = boot.interval(x, 0, N_BOOT)
    assert boot.intervals([y, x, y[:100]], 0, N_BOOT)[1] == alone
    big = np.tile(x, 40)
    assert boot.intervals([big, x], 0, N_BOOT)[0] == boot.interval(big, 0, N_BOOT)


def test_what_needs_no_resampling_is_what_it_was() -> None:
    for values in ([], [np.nan, np.nan], [2.5], [3.0, 3.0, np.nan]):
        x = np.array(values, dtype=float)
        old = bootstrap_ci(x, np.random.default_rng(0))
        new = boot.interval(x, 0, 100)
        assert new == old or (np.isnan(new).all() and np.isnan(old).all())


def test_an_outlier_is_a_group_of_its_own_in_the_binned_draw() -> None:
    """A resample holds the one outlier k times with P = e^-1 / k! (k draws of 1 / n each): the
    binned draw counts it exactly, so the upper tail is the outlier's."""
    x = np.concatenate([np.random.default_rng(1).normal(0.0, 1.0, 99_999), [1e5]])
    means = boot.binned_means(x, np.random.default_rng(2), 4000)
    jump = means > 0.5  # the outlier adds 1 to the mean
    assert jump.mean() == pytest.approx(1 - np.exp(-1), abs=0.03)


@pytest.mark.parametrize("episodes", [30, 600])
def test_a_ratio_of_sums_gives_the_old_intervals(episodes: int) -> None:
    """The danger of an age (severity over beliefs of the drawn episodes) as the old
    ``danger_table`` drew it: an index matrix over the episodes that hold a belief of it."""
    rng = np.random.default_rng(5)
    beliefs = rng.integers(1, 4, episodes).astype(float)
    sev = rng.binomial(beliefs.astype(int), 0.2) + 0.5 * rng.binomial(1, 0.3, episodes)

    def old(x: np.ndarray, seed: int) -> tuple[float, float]:
        idx = np.random.default_rng([seed, 99]).integers(0, episodes, size=(N_BOOT, episodes))
        lo, hi = np.quantile(sev[idx].sum(1) / np.maximum(beliefs[idx].sum(1), 1), [0.025, 0.975])
        return float(lo), float(hi)

    def new(x: np.ndarray, seed: int) -> tuple[float, float]:
        sums = boot.resampled_sums(np.column_stack([sev, beliefs]), seed, N_BOOT)
        lo, hi = boot.percentiles(sums[:, 0] / np.maximum(sums[:, 1], 1))[:, 0]
        return float(lo), float(hi)

    olds = np.array([old(sev, s) for s in SEEDS])
    news = np.array([new(sev, s) for s in SEEDS])
    se = np.sqrt((olds.var(axis=0, ddof=1) + news.var(axis=0, ddof=1)) / len(SEEDS))
    width = olds[:, 1].mean() - olds[:, 0].mean()
    assert np.all(np.abs(olds.mean(axis=0) - news.mean(axis=0)) <= 4 * se + 0.01 * width)


def test_the_danger_table_reads_sums_and_holds_them_in_its_intervals() -> None:
    """As ``tests/test_trust.py`` reads it: the points are sums, the CI holds them."""
    from sabench.report import coverage

    rows = []
    for episode in range(40):
        for age in range(8):
            met = 2 if age == 5 else 0  # age 5 is dangerous: every belief met the x-agent
            rows.append(
                {
                    **{"estimator": "gru", "controller": "game", "size": 15, "radius": 3},
                    **{"trust_horizon": 7, "episode": episode, "age": age, "beliefs": 2},
                    **{"met": met, "near": int(age == 2), "met_flagged": met // 2},
                    **{"near_flagged": 0, "flagged": 1},
                }
            )
    table = coverage.danger_table(pd.DataFrame(rows), near_severity=0.5, r_max=0.3, seed=0)
    by_age = table.set_index("age")
    assert by_age.loc[5, "danger"] == 1.0 and by_age.loc[4, "danger"] == 0.0
    assert by_age.loc[2, "danger"] == 0.25 and by_age.loc[5, "danger_unflagged"] == 0.5
    assert (by_age["episodes"] == 40).all() and (by_age["beliefs"] == 80).all()
    assert (by_age["danger_lo"] <= by_age["danger"]).all()
    assert (by_age["danger"] <= by_age["danger_hi"]).all()
    ages = coverage.danger_horizon(table)
    assert ages["danger_trust_age"].tolist() == [4] and ages["ages_seen"].tolist() == [7]


def test_the_trust_evidence_pairs_each_setting_with_no_estimator() -> None:
    from sabench.report import trust

    rows = []
    for episode in range(50):
        base = {"seed": 0, "episode": episode, "size": 15, "radius": 3, "controller": "game"}
        rows.append({**base, "job": "a", "estimator": "none", "trust_horizon": 0})
        rows[-1] |= {"collisions_agent": 0, "steps": 20}
        rows.append({**base, "job": "b", "estimator": "gru", "trust_horizon": 7})
        rows[-1] |= {"collisions_agent": int(episode % 10 == 0), "steps": 18}
    (row,) = trust.evidence(pd.DataFrame(rows), [], seed=0, n_boot=200).to_dict("records")
    assert row["collisions_agent_diff"] == pytest.approx(0.1)
    assert row["steps_diff"] == pytest.approx(-2.0)
    assert (row["steps_diff_lo"], row["steps_diff_hi"]) == (-2.0, -2.0)
    assert 0 < row["collisions_agent_diff_lo"] < 0.1 < row["collisions_agent_diff_hi"]
