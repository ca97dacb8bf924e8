"""Known answers on hand-built inputs for pieces a one-line change could break unnoticed.

Each test pins one rule, with the numbers worked out by hand in its comments:

- a calibration with ``update_every = 3`` scores a rollout at its own lag;
- the adaptive level of a horizon moves down after a miss, up after a hit, and not at all for
  a step at which the x-agent is unseen;
- the danger tally meets an x-agent only by a shared cell or a true swap;
- the goal estimator keeps the smallest top set of goals holding the requested mass;
- tied cells of the APS ranking go nearer the last sighting first, then by flat index.
"""

from __future__ import annotations

import numpy as np
import pytest

from sabench.conformal.calibration import Q_GRID, Calibration, calibrate, calibration_key
from sabench.conformal.regions import RegionBeliefs
from sabench.conformal.scores import Ranking
from sabench.envs.maps import GridMap
from sabench.estimators import GoalEstimator, OracleConfig
from sabench.estimators.goal.state import RELAXED_GOAL_MASS, _Belief
from sabench.percept import Briefing, XAgentBelief
from sabench.runner.danger import DangerTally
from sabench.runner.episode import EpisodeLabels

#: An open 5 x 5 map (flat index = 5 * row + col).
OPEN5 = GridMap(np.zeros((5, 5), dtype=bool))


# ------------------------------------------------------------------------------ calibration lag


def test_calibration_scores_each_rollout_at_its_own_lag() -> None:
    """With ``update_every = 3`` the rollout held at the anchor was made ``lag`` steps earlier
    (``lag = (anchor - first) % 3``, the x-agent being seen every step), so horizon ``h`` of the
    anchor is horizon ``h + lag`` of that rollout, and horizons past ``H - lag`` are not scored.

    The oracle of a greedy x-agent (``epsilon = 0``) is the exact law of its future: the true
    cell at the right horizon always has positive probability, so its score is in ``[0, 1)``.
    Read at horizon ``h`` instead of ``h + lag``, the rollout speaks of a step ``lag`` earlier,
    where the x-agent was elsewhere: the true cell has probability 0 and scores in ``[1, 2)``.
    """
    H = 4
    spec = {
        "version": 1,
        "estimator": {"name": "oracle", "horizon": H, "update_every": 3},
        "model": None,
        "world": {
            "size": 7,
            "obstacle_density": 0.0,
            "epsilon": 0.0,
            "xagent_policy": "epsilon_shortest",
        },
        "episodes": 12,
        "seed": 0,
        "length": 20,
        "min_history": 2,
    }
    cal = calibrate(OracleConfig(horizon=H, update_every=3).build(), spec, progress=False)
    scored = ~np.isnan(cal.scores)
    # Each row: the first H - lag horizons scored, the last lag (0, 1 or 2) not.
    lags = H - scored.sum(axis=1)
    for row, lag in zip(scored, lags, strict=True):
        assert row.tolist() == [True] * (H - lag) + [False] * lag
    assert set(lags.tolist()) == {0, 1, 2}  # every lag occurs, so the lag is exercised
    # The exact model never gives the true cell probability 0 at its own lag.
    assert (cal.scores[scored] < 1.0).all(), cal.scores
    # The mode errs only where a goal is reached and redrawn within the horizon: 0 at h = 1 of a
    # fresh rollout (with a lag, h = 1 is the rollout's 1 + lag, where an arrival redraws).
    assert (cal.manhattan[lags == 0, 0] == 0).all()


# ------------------------------------------------------------------------------ adaptive regions


def _hand_calibration(horizon: int = 2) -> Calibration:
    """Scores 0.1, 0.2, ..., 0.9 at every horizon (n = 9)."""
    spec = {"version": 1, "estimator": {"name": "stationary", "horizon": horizon}, "model": None}
    scores = np.tile((np.arange(1, 10) / 10.0)[:, None], (1, horizon))
    return Calibration(
        calibration_key(spec),
        spec,
        scores,
        np.zeros((9, horizon), dtype=np.int64),
        np.zeros((horizon, len(Q_GRID))),
        np.ones(horizon),
    )


def test_adaptive_levels_move_on_hits_and_misses_and_not_on_unseen_steps() -> None:
    """ACI (Gibbs & Candes 2021): ``alpha(h) <- alpha(h) + gamma (alpha - err)``.

    With ``alpha = 0.2`` and ``gamma = 0.05``: a hit moves the level up by ``0.05 * 0.2 =
    0.01``, a miss down by ``0.05 * 0.8 = 0.04``. A region whose target step passes unseen
    moves nothing. Thresholds on the 9 scores 0.1..0.9: the ``ceil(10 (1 - alpha))``-th.
    """
    alpha, gamma = 0.2, 0.05
    beliefs = RegionBeliefs(_hand_calibration(), alpha, "adaptive", gamma)
    beliefs.reset(OPEN5)
    origin = (2, 2)
    dist = {(2, 2): 0.5, (2, 3): 0.5}
    assert beliefs.levels() == pytest.approx([0.2, 0.2])
    assert beliefs.threshold(1) == pytest.approx(0.8)  # ceil(8.0) = 8th score

    # Horizon 1, about step 1: at q = 0.8 the region is both cells (mass above them 0, 0.5).
    region = beliefs.region(0, dist, 1, origin, 1)
    assert set(region) == {(2, 2), (2, 3)}
    beliefs.seen(0, 1, (2, 3))  # inside: a hit
    assert beliefs.levels() == pytest.approx([0.21, 0.2])

    # Horizon 2, about step 3: seen at step 3 outside the region, a miss.
    beliefs.region(0, dist, 2, origin, 3)
    beliefs.seen(0, 2, (0, 0))  # an earlier step reveals nothing yet
    assert beliefs.levels() == pytest.approx([0.21, 0.2])
    beliefs.seen(0, 3, (0, 0))
    assert beliefs.levels() == pytest.approx([0.21, 0.16])
    # A lower level, a higher threshold: ceil(10 * 0.84) = 9th score.
    assert beliefs.threshold(2) == pytest.approx(0.9)
    assert beliefs.threshold(1) == pytest.approx(0.8)  # ceil(7.9) = 8th

    # Regions about step 5, at both horizons; the x-agent is unseen at step 5 and seen at 6,
    # once inside and once outside them: neither moves a level.
    beliefs.region(0, dist, 1, origin, 5)
    beliefs.region(0, dist, 2, origin, 5)
    beliefs.seen(0, 6, (2, 2))
    beliefs.seen(0, 7, (0, 0))
    assert beliefs.levels() == pytest.approx([0.21, 0.16])
    # Those regions are gone: a late report of step 5 finds nothing pending.
    beliefs.seen(0, 5, (0, 0))
    assert beliefs.levels() == pytest.approx([0.21, 0.16])
    # Another x-agent seen where x-agent 0's region pointed moves nothing either.
    beliefs.region(0, dist, 1, origin, 8)
    beliefs.seen(1, 8, (4, 4))
    assert beliefs.levels() == pytest.approx([0.21, 0.16])
    beliefs.seen(0, 8, (4, 4))  # x-agent 0 itself, outside: a miss at horizon 1
    assert beliefs.levels() == pytest.approx([0.17, 0.16])


# ------------------------------------------------------------------------------ danger tally


def test_danger_meets_only_a_shared_cell_or_a_true_swap() -> None:
    """Follow-the-leader moves are not meetings: the x-agent leaving the cell the o-agent
    enters (or entering the one it leaves) ends next to it, a near miss."""
    tally = DangerTally(flag_prob=0.2)
    o_before, o_after = (2, 2), (2, 3)
    beliefs = [XAgentBelief(i, None, age, {}, {}) for i, age in ((0, 1), (1, 2), (2, 3), (3, 4))]
    x_before = [
        (2, 3),  # 0: leaves the o-agent's new cell, ahead of it
        (2, 1),  # 1: enters the o-agent's old cell, behind it
        (2, 3),  # 2: swaps with it
        (1, 3),  # 3: moves onto its new cell
    ]
    x_after = [(2, 4), (2, 2), (2, 2), (2, 3)]
    tally.add(0, beliefs, o_before, o_after, x_before, x_after)
    labels = EpisodeLabels("game", "stationary", 5, 2, 3, 0.1, 0.1, "epsilon_shortest", 0)
    table = tally.table(labels).set_index("age")
    assert table["beliefs"].tolist() == [1, 1, 1, 1]
    assert table["met"].tolist() == [0, 0, 1, 1]
    # 0 ends at distance 1 from (2, 3); 1 at (2, 2), distance 1: both near. A meeting is not.
    assert table["near"].tolist() == [1, 1, 0, 0]


# ------------------------------------------------------------------------------ kept goals


def _goal_estimator(**settings: object) -> GoalEstimator:
    """A goal estimator reset on the open 3 x 3 map (free index = flat index = 3 row + col)."""
    est = GoalEstimator(horizon=1, epsilon=0.1, hops="relaxed", **settings)  # type: ignore[arg-type]
    world = GridMap(np.zeros((3, 3), dtype=bool))
    est.reset(Briefing(world, (0, 0), (2, 2), 1))
    assert not est.exact
    return est


def _kept(est: GoalEstimator, post: dict[int, float]) -> list[int]:
    vec = np.zeros(9)
    for goal, p in post.items():
        vec[goal] = p
    return est._kept_goals(_Belief(0, vec[None, :], np.array([0])), vec).tolist()


def test_kept_goals_are_the_smallest_top_set_with_the_mass() -> None:
    """Goals in posterior order until their sum reaches ``goal_mass`` of the total (dyadic
    numbers, so every sum is exact)."""
    est = _goal_estimator(goal_mass=0.75)
    post = {3: 0.5, 5: 0.25, 7: 0.125, 8: 0.125}  # cumulative 0.5, 0.75, 0.875, 1
    # 0.75 is reached exactly by the first two: the boundary goal is the last one kept.
    assert _kept(est, post) == [3, 5]
    est.goal_mass = 0.625  # between 0.5 and 0.75: still two
    assert _kept(est, post) == [3, 5]
    est.goal_mass = 0.5  # reached exactly by the first alone
    assert _kept(est, post) == [3]
    est.goal_mass = 0.875
    assert _kept(est, post) == [3, 5, 7]
    # Unnormalised posteriors: the mass is a share of their total (0.75 of 2 = 1.5 = 1 + 0.5).
    est.goal_mass = 0.75
    assert _kept(est, {g: 2 * p for g, p in post.items()}) == [3, 5]


def test_kept_goals_keep_one_goal_holding_the_default_mass() -> None:
    """Relaxed hops keep :data:`RELAXED_GOAL_MASS` (0.95) by default: one goal holding 95% or
    more is kept alone; one holding 94% needs the next."""
    assert RELAXED_GOAL_MASS == 0.95
    est = _goal_estimator()
    assert _kept(est, {4: 0.95, 6: 0.05}) == [4]  # 0.95 * (0.95 + 0.05) == 0.95 exactly
    assert _kept(est, {4: 0.96, 6: 0.03, 2: 0.01}) == [4]
    assert _kept(est, {4: 0.94, 6: 0.04, 2: 0.02}) == [4, 6]


# ------------------------------------------------------------------------------ APS ties


def test_tied_cells_rank_nearer_the_sighting_first_then_by_index() -> None:
    """On the open 5 x 5 map, seen last at (2, 2)."""
    origin = (2, 2)
    # Equal mass at (0, 4) (flat 4, distance 4) and (2, 3) (flat 13, distance 1): the nearer
    # one first although its index is larger. (1, 2) and (2, 1) tie in distance too (flat 7
    # before flat 11).
    ranking = Ranking({(0, 4): 0.25, (2, 3): 0.25, (2, 1): 0.25, (1, 2): 0.25}, origin, OPEN5)
    assert ranking.cells(0.999) == [(1, 2), (2, 1), (2, 3), (0, 4)]
    assert ranking.score((1, 2), 0.5) == pytest.approx(0.125)
    assert ranking.score((2, 3), 0.5) == pytest.approx(0.625)
    assert ranking.score((0, 4), 0.5) == pytest.approx(0.875)
    two = Ranking({(0, 4): 0.5, (2, 3): 0.5}, origin, OPEN5)
    assert two.cells(0.0) == [(2, 3)]
    assert two.score((2, 3), 0.0) == 0.0 and two.score((0, 4), 0.0) == 0.5
    # The zero tail: distance 1 by index, then distance 2 by index; N0 = 24.
    point = Ranking({origin: 1.0}, origin, OPEN5)
    ring1 = [(1, 2), (2, 1), (2, 3), (3, 2)]
    ring2 = [(0, 2), (1, 1), (1, 3), (2, 0), (2, 4), (3, 1), (3, 3), (4, 2)]
    assert point.cells(2.0)[:13] == [origin, *ring1, *ring2]
    assert point.score((0, 2), 0.0) == pytest.approx(1.0 + 4 / 24)
    assert point.score((4, 0), 0.0) > point.score((0, 4), 0.0)  # both distance 4: flat 20 > 4
