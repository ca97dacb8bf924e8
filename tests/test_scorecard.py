"""The paper-claims scorecard on synthetic tables whose answers are known."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sabench.report import coverage, scorecard


def _episodes(
    time_of, collisions_of, controllers=("dqn",), sizes=(15, 30, 45, 60), radii=(0,), n=200
) -> pd.DataFrame:
    """Episodes with ``steps = time_of(controller, size, radius, rng)`` and Poisson collisions."""
    rng = np.random.default_rng(0)
    rows = []
    for c in controllers:
        for size in sizes:
            for radius in radii:
                for episode in range(n):
                    rows.append(
                        {
                            "controller": c,
                            "size": size,
                            "radius": radius,
                            "seed": 0,
                            "episode": episode,
                            "map_id": f"{size}-{episode}",
                            "success": True,
                            "steps": max(1.0, time_of(c, size, radius, episode, rng)),
                            "collisions": rng.poisson(collisions_of(c, size, radius)),
                        }
                    )
    return pd.DataFrame(rows)


def _verdict(checks: list[scorecard.Check], subject: str = "all") -> str:
    return next(c.verdict for c in checks if c.subject == subject)


def test_linear_time_is_supported_for_a_line_and_refused_for_a_curve() -> None:
    line = _episodes(lambda c, L, r, e, rng: 0.7 * L + rng.normal(0, 2), lambda c, L, r: 0.1)
    assert _verdict(scorecard.linear_time(line)) == "supported"
    # A U-shape over size: not linear (R^2 of the line far below 0.8).
    curve = _episodes(
        lambda c, L, r, e, rng: 0.05 * (L - 37.5) ** 2 + 10 + rng.normal(0, 1), lambda c, L, r: 0.1
    )
    assert _verdict(scorecard.linear_time(curve)) == "not supported"
    falling = _episodes(lambda c, L, r, e, rng: 100 - L + rng.normal(0, 1), lambda c, L, r: 0.1)
    assert _verdict(scorecard.linear_time(falling)) == "not supported"


@pytest.mark.parametrize(
    ("rate", "expected"),
    [
        (lambda c, L, r: 0.5 * 15 / L, "supported"),
        (lambda c, L, r: 0.01 * L, "not supported"),
        # Constant: the fall is known to be smaller than 10% of the mean.
        (lambda c, L, r: 0.2, "not supported"),
        # Too rare to tell a fall of 10% from none.
        (lambda c, L, r: 0.003, "inconclusive"),
    ],
)
def test_collisions_fall(rate, expected: str) -> None:
    sizes = (15, 25, 35, 45, 55, 65, 75, 85)
    episodes = _episodes(lambda c, L, r, e, rng: L, rate, sizes=sizes, n=10_000)
    assert _verdict(scorecard.collisions_fall(episodes)) == expected


def _collisions(means: dict[int, float], n: int = 10) -> pd.DataFrame:
    """``n`` episodes per size whose collisions average exactly ``means[size]``."""
    rows = [
        {"controller": "dqn", "size": size, "radius": 0, "seed": 0, "episode": e, "steps": size}
        | {"map_id": f"{size}-{e}", "success": True, "collisions": int(e < round(mean * n))}
        for size, mean in means.items()
        for e in range(n)
    ]
    return pd.DataFrame(rows)


def test_the_collisions_check_reads_as_a_fall_per_episode() -> None:
    falling = scorecard.collisions_fall(_collisions({10: 0.3, 20: 0.2, 30: 0.1}))
    assert falling[1].measured == (
        "collisions per episode: 0.300 at L=10, 0.100 at L=30, mean 0.2000 over the 3 sizes "
        "10, 20, 30; the line fitted to the per-size means falls by 0.2000 [0.2000, 0.2000] "
        "collisions per episode from L=10 to L=30, 100% [100%, 100%] of that mean (30 episodes)"
    )
    rising = scorecard.collisions_fall(_collisions({10: 0.1, 20: 0.2, 30: 0.3}))[1]
    assert "rises by 0.2000 [0.2000, 0.2000]" in rising.measured
    assert " -" not in rising.measured and "[-" not in rising.measured
    assert rising.verdict == "not supported"
    assert "as a share of their mean over sizes: 95% CI above 10%" in rising.criterion


def test_convergence_to_the_shortest_path_is_paired() -> None:
    # The learning controller's detour shrinks with size: 20% at L=15, ~0 at L=60.
    def time_of(c: str, L: int, r: int, e: int, rng: np.random.Generator) -> float:
        world = 0.7 * L + (e % 7)  # the same world for both controllers
        return world * (1.0 + (0.3 * 15 / L - 0.075 if c == "dqn" else 0.0))

    sizes = (15, 20, 30, 40, 50, 60)
    episodes = _episodes(time_of, lambda c, L, r: 0.1, controllers=("dijkstra", "dqn"), sizes=sizes)
    checks = scorecard.converge(episodes)
    assert _verdict(checks) == "supported"
    assert "dqn" in {c.subject for c in checks}
    measured = next(c.measured for c in checks if c.subject == "dqn")
    assert measured.startswith("excess over dijkstra 22.5% at L=15, ")
    assert "percentage points per 10 cells of L (1200 pairs)" in measured
    assert "e-0" not in measured and "e+0" not in measured
    # A constant detour does not converge.
    flat = _episodes(
        lambda c, L, r, e, rng: (
            (0.7 * L + e % 7) * (1.1 if c == "dqn" else 1.0) + rng.normal(0, 0.5)
        ),
        lambda c, L, r: 0.1,
        controllers=("dijkstra", "dqn"),
        sizes=sizes,
    )
    assert _verdict(scorecard.converge(flat)) == "not supported"  # 10% at every size
    assert _verdict(scorecard.converge(flat.assign(controller="dqn"))) == "not measured"


def test_constant_over_radius() -> None:
    radii = (0, 1, 2, 3)
    flat = _episodes(
        lambda c, L, r, e, rng: 0.7 * L + (e % 5), lambda c, L, r: 0.3, radii=radii, n=300
    )
    checks = scorecard.constant_over_radius(flat)
    assert _verdict(checks, "dqn: time to destination") == "supported"
    # Time doubles from radius 0 to 3: far from constant.
    rising = _episodes(
        lambda c, L, r, e, rng: (0.7 * L + e % 5) * (1 + r / 3), lambda c, L, r: 0.3, radii=radii
    )
    assert _verdict(scorecard.constant_over_radius(rising), "dqn: time to destination") == (
        "not supported"
    )
    few = _episodes(lambda c, L, r, e, rng: L, lambda c, L, r: 0.3, radii=(0, 1))
    assert _verdict(scorecard.constant_over_radius(few)) == "not measured"


def test_growth_with_radius_on_cell_tables() -> None:
    rows = []
    for size in (15, 30, 60):
        for radius in range(8):
            rows.append(
                {
                    "controller": "game",
                    "size": size,
                    "radius": radius,
                    "decision_cpu_us_per_step": 5.0 * (1 + 0.2 * radius) * (size / 15) ** 0.1,
                    "decision_mem_kb": 10.0 + 0.001 * (radius % 2),  # flat
                    "cpu_percent_psutil": 99.0 + (radius * 7 % 3),  # flat with noise
                    "memory_percent_psutil": 1.0,
                }
            )
    checks = scorecard.grows_with_radius(pd.DataFrame(rows))
    by = {c.subject: c.verdict for c in checks}
    assert by["game: CPU, the o-agent's decision CPU per step"] == "supported"
    assert by["game: memory, the o-agent's decision memory"] == "not supported"
    assert by["game: CPU, psutil cpu_percent over the job"] == "not supported"
    assert by["all: the o-agent's own figures"] == "not supported"  # memory is flat
    assert by["all: psutil figures"] == "not supported"


@pytest.mark.parametrize(
    ("h", "expected"),
    [
        (7, "supported"),
        (6, "supported"),
        (5, "inconclusive"),
        (1, "not supported"),
        (10, "not supported"),
    ],
)
def test_horizon_claim(h: int, expected: str) -> None:
    trust = pd.DataFrame(
        [
            {"estimator": "gru", "threshold": 0.3, "trust_horizon": h, "trust_horizon_upper_ci": h},
            {"estimator": "gru", "threshold": 0.5, "trust_horizon": 9, "trust_horizon_upper_ci": 9},
        ]
    )
    checks = scorecard.horizon_claim(trust, 0.3)
    assert [c.verdict for c in checks] == [expected]
    assert f"h* = {h}" in checks[0].measured
    assert (
        scorecard.horizon_claim(trust.assign(estimator="kalman"), 0.3)[0].verdict == "not measured"
    )


def test_a_parabola_with_a_high_r2_is_not_linear() -> None:
    sizes = tuple(range(15, 101, 5))
    parabola = _episodes(
        lambda c, L, r, e, rng: 0.004 * L**2, lambda c, L, r: 0.1, sizes=sizes, n=5
    )
    checks = scorecard.linear_time(parabola)
    assert "R^2 = 0.96" in checks[1].measured  # a high R^2 alone would have passed it
    assert _verdict(checks) == "not supported"


def test_a_constant_but_rare_collision_rate_is_not_refused_as_varying() -> None:
    # 0.06 -> 0.009 collisions per episode over size, the same at every radius (as in Fig. 4).
    sizes = tuple(range(15, 101, 5))
    episodes = _episodes(
        lambda c, L, r, e, rng: L,
        lambda c, L, r: 0.9 / L,
        sizes=sizes,
        radii=tuple(range(8)),
        n=500,
    )
    row = next(
        c for c in scorecard.constant_over_radius(episodes) if c.subject == "dqn: collisions"
    )
    assert row.verdict != "not supported", row.measured


def test_values_are_labelled_as_they_are() -> None:
    assert scorecard.values_label([0, 3, 7]) == "0, 3, 7"
    assert scorecard.values_label(range(8)) == "0..7"
    assert scorecard.values_label(range(15, 101, 5)) == "15, 20, ..., 100"
    assert scorecard.values_label([1, 2]) == "1, 2"


def test_exactly_three_radii_are_measured() -> None:
    from pathlib import Path

    from sabench.report import SourceResult, _scorecard

    episodes = _episodes(
        lambda c, L, r, e, rng: 0.7 * L + (e % 5),
        lambda c, L, r: 0.3,
        controllers=("game",),
        sizes=(15,),
        radii=(0, 3, 7),
        n=50,
    )
    episodes = episodes.assign(
        collisions_agent=episodes["collisions"],
        decision_cpu_s=1e-6 * episodes["steps"] * (1 + episodes["radius"]),
        decision_mem_kb=1.0 + episodes["radius"],
    )
    empty = pd.DataFrame()
    result = SourceResult(Path("sweep"), [], episodes, empty, empty, empty, 0.3, "")
    checks = _scorecard([result], seed=0)
    for claim in (scorecard.CLAIM_CONSTANT, scorecard.CLAIM_GROWTH):
        rows = [c for c in checks if c.claim == claim]
        assert all(c.verdict != "not measured" for c in rows), rows
    growth = {c.subject: c.verdict for c in checks if c.claim == scorecard.CLAIM_GROWTH}
    assert growth["game: CPU, the o-agent's decision CPU per step"] == "supported"
    constant = next(c for c in checks if c.subject == "game: time to destination")
    assert "relative mean by radius 0, 3, 7:" in constant.measured


def _danger_ages(trust_horizons: tuple[int, ...], dangerous_age: int | None) -> pd.DataFrame:
    """Per-cell danger ages from a tally of 40 episodes: beliefs of every age up to each cell's
    trust horizon; in sight (age 0) some meet the x-agent, hidden ones never do (r = 3), except
    at ``dangerous_age`` where every belief does."""
    from sabench.report import coverage

    rows = []
    for th in trust_horizons:
        for episode in range(40):
            for age in range(th + 1):
                met = int(age == 0 and episode % 8 == 0) + 2 * int(age == dangerous_age)
                rows.append(
                    {
                        "estimator": "gru",
                        "controller": "game",
                        "size": 15,
                        "radius": 3,
                        "trust_horizon": th,
                        "episode": episode,
                        "age": age,
                        "beliefs": 2,
                        "met": min(met, 2),
                        "near": 0,
                        "met_flagged": 0,
                        "near_flagged": 0,
                        "flagged": 0,
                    }
                )
    table = coverage.danger_table(pd.DataFrame(rows), near_severity=0.5, r_max=0.3, seed=0)
    return coverage.danger_horizon(table)


def test_a_danger_reading_that_cannot_fail_is_not_a_test() -> None:
    """At r = 3 every cell's danger holds at every age it acted on, up to its configured
    trust_horizon: the seven steps read off it are the configuration's (the reading said
    "supported" for trust_horizon >= 6, whatever the estimate)."""
    ages = _danger_ages((7, 9), dangerous_age=None)
    assert ages["danger_trust_age"].tolist() == ages["trust_horizon"].tolist() == [7, 9]
    why = coverage.bound_by_config(ages)
    assert why is not None and "all 2 cells" in why and "trust_horizon in 2 of them" in why
    assert scorecard.NOT_A_TEST in scorecard.VERDICTS
    # A cell whose danger fails at an age it acted on measures something: a test again.
    failing = pd.concat([ages, _danger_ages((9,), dangerous_age=8)], ignore_index=True)
    assert failing["danger_trust_age"].tolist() == [7, 9, 7]
    assert coverage.bound_by_config(failing) is None
    assert coverage.bound_by_config(ages.iloc[0:0]) is None
