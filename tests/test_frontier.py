"""The frontier's verdicts: an exact non-inferiority test, selection then confirmation.

Each of these failed, or was not checked, before: the bootstrap's upper bound could be replaced
by the lower one and the old unit test still passed; a mean of per-episode ratios passed for
cells per step; r* = 0 (no cells) divided by zero; and the verdicts moved with the bootstrap
seed.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from sabench.report import frontier
from sabench.report import noninferiority as ni

ROOT = Path(__file__).resolve().parents[1]


def _episodes(settings, n: int = 2000, seeds=(0, 1), steps=None) -> pd.DataFrame:
    """Episodes of ``settings``: (sensing, radius, cells per step, collision prob, params)."""
    rows = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        for episode in range(n):
            length = 10 if steps is None else steps[episode % len(steps)]
            base = {
                "seed": seed,
                "episode": episode,
                "size": 15,
                "steps": length,
                "decision_cpu_s": 1e-4,
            }
            draw = rng.random()
            for sensing, radius, cells, p, params in settings:
                row = {**base, "sensing": sensing, "radius": radius}
                row.update(dict.fromkeys(frontier.PARAM_COLUMNS))
                row.update(params)
                # The same draw for every setting: collisions nest (a rarer one implies the
                # commoner ones), as paired episodes of similar policies do.
                row["collisions_agent"] = int(draw < p)
                row["sensing_cells"] = cells * length
                rows.append(row)
    return pd.DataFrame(rows)


SETTINGS = [
    ("fixed", 0, 0, 0.30, {}),
    ("fixed", 1, 9, 0.20, {}),
    ("fixed", 2, 25, 0.01, {}),
    ("fixed", 3, 49, 0.01, {}),
    ("periodic", 3, 24.5, 0.01, {"sensing_k": 2}),
    ("heading", 3, 30, 0.30, {"sensing_shape": "diamond"}),
]


def test_r_star_is_selected_confirmed_and_carries_the_ratio() -> None:
    table = frontier.frontier_table(_episodes(SETTINGS), seed=0, n_boot=200)
    assert set(table["stage"]) == {"selection", "confirmation"}
    sel = table[table["stage"] == "selection"].set_index("policy")
    assert (sel["widest"] == "fixed r=3").all()
    assert sel.loc["fixed r=2", "verdict"] == ni.AS_SAFE
    assert sel.loc["fixed r=1", "verdict"] == ni.WORSE
    assert sel.loc["heading r=3 shape=diamond", "verdict"] == ni.WORSE
    chosen = frontier.selection_table(table).set_index("family")
    assert chosen.loc["fixed", "policy"] == "fixed r=2" and chosen.loc["fixed", "confirmed"]
    assert chosen.loc["periodic", "iso_safety_ratio"] == pytest.approx(24.5 / 25)
    assert chosen.loc["heading (diamond)", "policy"] == ""  # never as safe: no choice


def test_a_straddling_excess_above_the_margin_is_not_as_safe() -> None:
    """An excess whose interval holds 0 but reaches above the margin is no evidence of
    safety: the verdict reads the upper bound (the lower one would pass this)."""
    n = 2000
    a = np.zeros(n)
    b = np.zeros(n)
    a[:12] = 1  # A's 12 extra collisions, B's 7: excess 0.0025 per episode
    b[100:107] = 1
    test = ni.compare(a, b)
    assert test.lower < 0 < test.upper and test.upper > ni.MARGIN
    assert test.lower <= ni.MARGIN  # a test of the lower bound would call it safe
    assert test.verdict == ni.INCONCLUSIVE
    table = frontier.frontier_table(
        _episodes([("fixed", 3, 49, 0.0, {}), ("fixed", 7, 225, 0.0, {})], n=n, seeds=(0,)),
        n_boot=50,
    )
    assert table.loc[table["policy"] == "fixed r=3", "verdict"].item() == ni.AS_SAFE


def test_no_events_decide_only_with_enough_episodes() -> None:
    """No discordant collision at all passes only once n * margin exceeds z_alpha^2 (about
    2.7): 500 episodes are not evidence at a margin of 0.005, 600 are."""
    assert ni.compare(np.zeros(500), np.zeros(500)).verdict == ni.INCONCLUSIVE
    assert ni.compare(np.zeros(600), np.zeros(600)).verdict == ni.AS_SAFE
    assert ni.power(500, 0.0) == 0.0 and ni.power(600, 0.0) == 1.0


@pytest.mark.parametrize("b", [0.0, 0.5, 2.0, 6.0, 15.0, 40.0])
def test_the_size_holds_at_the_margin_for_every_rate(b: float) -> None:
    """At a true excess of exactly the margin, the test passes at most ALPHA of the time,
    summed exactly over Poisson counts, whatever B's own rate: the conditional binomial test
    on the discordant collisions passed about 58% at b = 0."""
    n = 2000
    d0 = n * ni.MARGIN
    k = int(b + d0 + 15 * math.sqrt(b + d0) + 30)
    grid = np.arange(k)
    pu = stats.poisson.pmf(grid, b + d0)
    pv = stats.poisson.pmf(grid, b)
    z = ni.score(grid[:, None], grid[None, :], d0)
    size = float((pu[:, None] * pv[None, :] * (z <= ni.critical(d0))).sum())
    assert size <= ni.ALPHA + 1e-9
    # The conditional test it replaces: U | N ~ Bin(N, theta), upper bound (N/n)(2 theta_U - 1).
    # With B never colliding every discordant collision is A's (theta_U = 1): the bound is U/n,
    # which passes whenever U <= n * margin, more than half the time at the margin.
    if b == 0.0:
        assert stats.poisson.cdf(d0, d0) > 0.5


def test_power_matches_a_simulation() -> None:
    rng = np.random.default_rng(1)
    n, rate = 2000, 0.01
    u = rng.poisson(n * rate / 2, 20000)
    v = rng.poisson(n * rate / 2, 20000)
    simulated = float((ni.score(u, v, n * ni.MARGIN) <= ni.critical(n * ni.MARGIN)).mean())
    assert ni.power(n, rate) == pytest.approx(simulated, abs=0.015)
    assert ni.episodes_for(0.016) >= 3500  # a pilot's estimate: 2,000-4,000 at size 15


def test_cells_per_step_is_the_sum_over_the_sum_of_steps() -> None:
    """Episodes of 10 and 90 steps: 100 and 90 cells. Sum over sum: 1.9; a mean of the
    per-episode ratios would say 5.5."""
    g = pd.DataFrame({"sensing_cells": [100, 90], "steps": [10, 90]})
    assert frontier.cells_per_step(g) == pytest.approx(1.9)
    eps = _episodes([("fixed", 0, 0, 0.0, {}), ("fixed", 2, 25, 0.0, {})], n=10, steps=[10, 90])
    eps.loc[eps["radius"] == 2, "sensing_cells"] = np.where(
        eps.loc[eps["radius"] == 2, "steps"] == 10, 100, 90
    )
    table = frontier.frontier_table(eps, n_boot=20)
    got = table.loc[(table["policy"] == "fixed r=2") & (table["stage"] == "selection")]
    assert got["cells_per_step"].item() == pytest.approx(1.9)


def test_r_star_of_no_cells_gives_no_ratio_and_no_division() -> None:
    settings = [
        ("fixed", 0, 0, 0.0, {}),
        ("fixed", 3, 49, 0.0, {}),
        ("periodic", 3, 24.5, 0.0, {"sensing_k": 2}),
    ]
    chosen = frontier.selection_table(frontier.frontier_table(_episodes(settings), n_boot=20))
    chosen = chosen.set_index("family")
    assert chosen.loc["fixed", "policy"] == "fixed r=0" and chosen.loc["fixed", "confirmed"]
    assert pd.isna(chosen.loc["periodic", "iso_safety_ratio"])
    assert chosen.loc["periodic", "note"] == "r* senses nothing: no ratio"


def test_no_fixed_radius_below_the_widest_says_so() -> None:
    settings = [("fixed", 1, 9, 0.3, {}), ("fixed", 3, 49, 0.0, {}), ("diamond", 3, 25, 0.0, {})]
    chosen = frontier.selection_table(frontier.frontier_table(_episodes(settings), n_boot=20))
    chosen = chosen.set_index("family")
    assert chosen.loc["fixed", "note"] == "no fixed radius below the widest is as safe"
    assert chosen.loc["diamond", "note"] == "no r*: no fixed radius below the widest is as safe"
    assert pd.isna(chosen.loc["diamond", "iso_safety_ratio"])


def _committed(name: str) -> pd.DataFrame:
    """The committed frontier's episodes, only the columns the verdicts read (fast)."""
    columns = {
        "seed", "episode", "size", "sensing", "radius", "collisions_agent", "sensing_cells",
        "steps", "decision_cpu_s", *frontier.PARAM_COLUMNS,
    }  # fmt: skip
    frames = []
    for status in sorted((ROOT / "baselines" / name).glob("*/status.json")):
        if '"complete"' not in status.read_text():
            continue  # a job still running (when the baselines are being made)
        found = list(status.parent.glob("episodes.csv*"))
        frames.append(pd.read_csv(found[0], usecols=lambda c: c in columns))
    return pd.concat(frames, ignore_index=True)


@pytest.mark.parametrize("name", ["frontier", "frontier_noise"])
def test_the_committed_verdicts_do_not_move_with_the_seed(name: str) -> None:
    """The committed frontier's verdicts and choices under 10 bootstrap seeds, each with the
    episodes in another order: identical."""
    episodes = _committed(name)
    cols = ["stage", "size", "policy", "verdict"]
    ref = frontier.frontier_table(episodes, seed=0, n_boot=20)
    ref_choice = frontier.selection_table(ref)
    for seed in range(1, 10):
        shuffled = episodes.sample(frac=1.0, random_state=seed)
        table = frontier.frontier_table(shuffled, seed=seed, n_boot=20)
        assert table[cols].equals(ref[cols]), seed
        pd.testing.assert_frame_equal(frontier.selection_table(table), ref_choice)


def test_the_confirmation_runs_what_the_selection_chose() -> None:
    """``python -m sabench.report.confirm`` lists, per size, the widest fixed radius, r* and
    each family's choice, as Hydra overrides, from the selection seed's episodes only."""
    from sabench.report.confirm import overrides

    eps = _episodes(SETTINGS, seeds=(0,))
    lines = overrides(eps)
    assert lines == [
        "size=15 radius=3 sensing=fixed",
        "size=15 radius=2 sensing=fixed",
        "size=15 radius=3 sensing=periodic sensing.k=2",
    ]
    # A confirmation seed already present changes nothing: the choice is the selection's.
    assert overrides(_episodes(SETTINGS)) == lines
