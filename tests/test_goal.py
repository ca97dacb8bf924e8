"""The goal estimator: its posterior and posterior predictive against brute force, its modes,
its epsilon, its config and its runs.

The reference enumerates the x-agent's own rules independently of the estimator: an initial
goal uniform over the other free cells reachable from the first cell, every goal redrawn on
arrival (uniformly among the other free cells reachable from there), every move (the map's own
next hop ``field_to(g).pred`` with ``1 - eps``, a uniformly random legal one with ``eps``). It
sums the probability of every goal sequence that explains the observed track, then of every
future move and redraw, cell by cell.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hydra import compose, initialize_config_dir
from scipy.special import betainc

from sabench import models
from sabench.config import register_configs, to_run_config
from sabench.envs.maps import GridMap
from sabench.errors import ConfigError
from sabench.estimators import ESTIMATORS, GoalConfig, GoalEstimator
from sabench.estimators.data import XAgentSim, simulate
from sabench.percept import Briefing
from sabench.preflight import CONF_DIR, preflight
from sabench.runner import run_job
from sabench.types import MOVES, Cell

# ------------------------------------------------------------------------------ brute force


class Brute:
    """The x-agent's model on one map, enumerated (module docstring)."""

    def __init__(self, world: GridMap) -> None:
        self.world = world
        self.size = world.size
        self.free = [int(c) for c in world.free]
        self._pred: dict[int, np.ndarray] = {}

    def pred(self, goal: int) -> np.ndarray:
        if goal not in self._pred:
            self._pred[goal] = self.world.field_to(goal).pred
        return self._pred[goal]

    def goals_from(self, cell: int) -> list[int]:
        """The goals an x-agent at ``cell`` may hold (or draw on arriving there)."""
        return [g for g in self.free if g != cell and self.pred(g)[cell] >= 0]

    def legal(self, cell: int) -> list[int]:
        r, c = divmod(cell, self.size)
        out = []
        for dr, dc in MOVES:
            if self.world.is_free((r + dr, c + dc)):
                out.append((r + dr) * self.size + c + dc)
        return out

    def move(self, cell: int, goal: int, to: int, eps: float) -> float:
        p = eps / len(self.legal(cell))
        if int(self.pred(goal)[cell]) == to:
            p += 1.0 - eps
        return p

    def joint(self, track: list[Cell], eps: float) -> dict[int, float]:
        """``P(goal after the track, track)`` for every goal, summed over goal sequences."""
        flat = [r * self.size + c for r, c in track]
        out: dict[int, float] = {}

        def walk(t: int, goal: int, p: float) -> None:
            if p == 0.0:
                return
            if t == len(flat) - 1:
                out[goal] = out.get(goal, 0.0) + p
                return
            here, to = flat[t], flat[t + 1]
            q = p * self.move(here, goal, to, eps)
            if to == goal:
                redraws = self.goals_from(to)
                for nxt in redraws:
                    walk(t + 1, nxt, q / len(redraws))
            else:
                walk(t + 1, goal, q)

        first = self.goals_from(flat[0])
        for goal in first:
            walk(0, goal, 1.0 / len(first))
        return out

    def joint_gaps(self, track: list[Cell | None], eps: float) -> tuple[dict[int, float], float]:
        """As :meth:`joint`, with ``None`` for an unseen step: forward over (cell, goal).

        Returns:
            ``P(goal after the track, track)`` per goal, and the part of that probability of
            paths on which the x-agent reached a goal at an unseen step.
        """
        flat = [None if c is None else c[0] * self.size + c[1] for c in track]
        assert flat[0] is not None and flat[-1] is not None
        first = self.goals_from(flat[0])
        # (cell, goal, arrived unseen) -> probability
        state: dict[tuple[int, int, bool], float] = {
            (flat[0], g, False): 1.0 / len(first) for g in first
        }
        for t in range(1, len(flat)):
            seen = flat[t]
            nxt: dict[tuple[int, int, bool], float] = {}
            for (here, goal, mark), p in state.items():
                for to in self.legal(here):
                    if seen is not None and to != seen:
                        continue
                    q = p * self.move(here, goal, to, eps)
                    if q == 0.0:
                        continue
                    if to == goal:
                        redraws = self.goals_from(to)
                        for g in redraws:
                            key = (to, g, mark or seen is None)
                            nxt[key] = nxt.get(key, 0.0) + q / len(redraws)
                    else:
                        key = (to, goal, mark)
                        nxt[key] = nxt.get(key, 0.0) + q
            state = nxt
        out: dict[int, float] = {}
        arrived = 0.0
        for (_, goal, mark), p in state.items():
            out[goal] = out.get(goal, 0.0) + p
            arrived += p if mark else 0.0
        return out, arrived

    def predictive(
        self, cell: Cell, posterior: dict[int, float], eps: float, horizon: int
    ) -> tuple[list[dict[Cell, float]], np.ndarray]:
        """Cell and action distributions of horizons ``1..horizon``, every branch enumerated."""
        size = self.size
        cells: list[dict[Cell, float]] = [{} for _ in range(horizon)]
        actions = np.zeros((horizon, 4))

        def future(h: int, here: int, goal: int, p: float) -> None:
            if h == horizon or p == 0.0:
                return
            for to in self.legal(here):
                q = p * self.move(here, goal, to, eps)
                if q == 0.0:
                    continue
                delta = (to // size - here // size, to % size - here % size)
                actions[h, MOVES.index(delta)] += q
                key = divmod(to, size)
                cells[h][key] = cells[h].get(key, 0.0) + q
                if to == goal:
                    redraws = self.goals_from(to)
                    for nxt in redraws:
                        future(h + 1, to, nxt, q / len(redraws))
                else:
                    future(h + 1, to, goal, q)

        start = cell[0] * size + cell[1]
        for goal, p in posterior.items():
            future(0, start, goal, p)
        return cells, actions


def _normalised(joint: dict[int, float]) -> dict[int, float]:
    total = sum(joint.values())
    return {g: p / total for g, p in joint.items()}


def _max_diff(mine: dict[Cell, float], ref: dict[Cell, float]) -> float:
    keys = set(mine) | set(ref)
    return max(abs(mine.get(k, 0.0) - ref.get(k, 0.0)) for k in keys)


def _map(rows: list[str]) -> GridMap:
    return GridMap(np.array([[ch == "#" for ch in row] for row in rows]))


#: 5 x 5 with three obstacles; 7 x 7 with a few more (goals beyond H = 3 of the last cell).
SMALL = _map([".....", ".#...", "...#.", ".#...", "....."])
MEDIUM = _map(["#...#..", "..#....", "......#", ".......", "#..#...", ".......", ".....#."])
TRACKS = [
    (SMALL, [(0, 0), (0, 1), (0, 2), (1, 2)]),
    (SMALL, [(4, 4), (3, 4), (3, 3), (3, 2), (2, 2), (2, 1)]),
    (SMALL, [(2, 0)]),  # one sighting: the prior
    (SMALL, [(2, 2), (1, 2), (2, 2), (3, 2)]),  # back and forth
    (MEDIUM, [(3, 3), (3, 2), (2, 2), (2, 1), (1, 1)]),
    (MEDIUM, [(6, 0), (5, 0), (5, 1), (5, 2), (5, 3), (5, 4), (4, 4)]),
]


def _observe(est: GoalEstimator, world: GridMap, track: list[Cell]) -> None:
    est.reset(Briefing(world, track[0], track[0], 2))
    for t, cell in enumerate(track):
        est.observe(t, {0: cell})


@pytest.mark.parametrize(("world", "track"), TRACKS)
def test_exact_posterior_and_predictive_match_brute_force(
    world: GridMap, track: list[Cell]
) -> None:
    H, eps = 3, 0.2
    brute = Brute(world)
    posterior = _normalised(brute.joint(track, eps))
    est = GoalEstimator(horizon=H, epsilon=eps, hops="exact")
    _observe(est, world, track)
    ref = {divmod(g, world.size): p for g, p in posterior.items()}
    assert _max_diff(est.posterior(0), ref) < 1e-9
    rollout = est.rollout(0, len(track) - 1)
    assert rollout is not None
    cells, actions = brute.predictive(track[-1], posterior, eps, H)
    for h in range(1, H + 1):
        assert _max_diff(dict(rollout.cell_dist(h).items()), cells[h - 1]) < 1e-9, h
    np.testing.assert_allclose(rollout.action_probs, actions, atol=1e-9)


def test_far_goals_are_merged_and_near_goals_kept() -> None:
    """On the 7 x 7 map the rollout has fewer rows than goals (goals beyond H in classes)."""
    world, track = TRACKS[4]
    est = GoalEstimator(horizon=3, epsilon=0.2, hops="exact")
    _observe(est, world, track)
    rollout = est.rollout(0, len(track) - 1)
    assert rollout is not None
    steps = rollout._next_actions
    rows = steps.shape[1]  # type: ignore[union-attr]
    n_goals = len(est.posterior(0))
    assert len(steps.near) < rows < n_goals  # type: ignore[union-attr]


@pytest.mark.parametrize("max_gap", [1, 2])
def test_tracks_of_two_x_agents_and_a_gap(max_gap: int) -> None:
    """A gap longer than max_gap starts a new track (the prior again), a shorter one continues
    it; another x-agent's track does not interfere."""
    world = SMALL
    brute = Brute(world)
    est = GoalEstimator(horizon=2, epsilon=0.2, hops="exact")
    est.max_gap = max_gap
    est.reset(Briefing(world, (0, 0), (0, 0), 2))
    first, second = [(0, 0), (0, 1), (0, 2)], [(4, 4), (4, 3), (4, 2), (3, 2)]
    for t in range(3):
        est.observe(t, {0: first[t], 1: second[t]})
    est.observe(3, {1: second[3]})
    est.observe(5, {0: (1, 2)})  # x-agent 0 re-sighted after 2 unseen steps
    again: list[Cell | None] = [(1, 2)] if max_gap < 2 else [*first, None, None, (1, 2)]
    for index, track in ((0, again), (1, second)):
        ref = _normalised(brute.joint_gaps(track, 0.2)[0])
        mine = est.posterior(index)
        assert _max_diff(mine, {divmod(g, world.size): p for g, p in ref.items()}) < 1e-9
    assert est.tracks[0].length == (1 if max_gap < 2 else 4)


#: Tracks with unseen steps (None): gaps of 1, 2 and 3 steps, one at the start of a track,
#: several in one track, a displacement that takes every step of the gap.
GAP_TRACKS = [
    (SMALL, [(0, 0), None, (0, 2), (1, 2)]),
    (SMALL, [(4, 4), (3, 4), None, None, (2, 2), (2, 1)]),
    (SMALL, [(2, 2), None, None, None, (2, 0)]),
    (SMALL, [(0, 0), (0, 1), None, (0, 3), None, None, (2, 4)]),
    (MEDIUM, [(3, 3), (3, 2), None, None, None, (2, 1)]),
    (MEDIUM, [(6, 0), None, None, (5, 2), (5, 3), None, (4, 4)]),
]


def _observe_gaps(est: GoalEstimator, world: GridMap, track: list[Cell | None]) -> None:
    first = track[0]
    assert first is not None
    est.reset(Briefing(world, first, first, 2))
    for t, cell in enumerate(track):
        if cell is not None:
            est.observe(t, {0: cell})


@pytest.mark.parametrize(("world", "track"), GAP_TRACKS)
def test_gaps_are_exact_bayes(world: GridMap, track: list[Cell | None]) -> None:
    """Across unseen steps the posterior and predictive are the model's, enumerated."""
    H, eps = 3, 0.2
    brute = Brute(world)
    joint, _ = brute.joint_gaps(track, eps)
    posterior = _normalised(joint)
    assert joint, "a track the x-agent can make"
    est = GoalEstimator(horizon=H, epsilon=eps, hops="exact")
    _observe_gaps(est, world, track)
    assert est.tracks[0].length == sum(c is not None for c in track)
    ref = {divmod(g, world.size): p for g, p in posterior.items()}
    assert _max_diff(est.posterior(0), ref) < 1e-9
    last = track[-1]
    assert last is not None
    rollout = est.rollout(0, len(track) - 1)
    assert rollout is not None
    cells, actions = brute.predictive(last, posterior, eps, H)
    for h in range(1, H + 1):
        assert _max_diff(dict(rollout.cell_dist(h).items()), cells[h - 1]) < 1e-9, h
    np.testing.assert_allclose(rollout.action_probs, actions, atol=1e-9)


def test_a_goal_reached_inside_a_gap_is_redrawn() -> None:
    """The x-agent may reach its goal at an unseen step and draw the next one there: a tenth
    of the track's probability comes from such paths here, and the posterior is still exact."""
    world = SMALL
    track: list[Cell | None] = [(0, 0), (0, 1), None, None, (0, 2), None, (0, 4)]
    brute = Brute(world)
    joint, arrived = brute.joint_gaps(track, 0.2)
    assert arrived / sum(joint.values()) > 0.05
    est = GoalEstimator(horizon=3, epsilon=0.2, hops="exact")
    _observe_gaps(est, world, track)
    ref = {divmod(g, world.size): p for g, p in _normalised(joint).items()}
    assert _max_diff(est.posterior(0), ref) < 1e-9


def test_unknown_epsilon_across_gaps_matches_brute_force() -> None:
    """The weights of eps multiply by each sighting's likelihood, gaps included."""
    world, track = GAP_TRACKS[3]
    grid, (a0, b0) = 3, (1.0, 9.0)
    values = np.linspace(0.0, 1.0, grid)
    edges = np.clip(np.append(values - 0.25, 1.0), 0.0, 1.0)
    prior = np.diff(betainc(a0, b0, edges))
    brute = Brute(world)
    joints = [brute.joint_gaps(track, float(e))[0] for e in values]
    evidence = np.array([sum(j.values()) for j in joints]) * prior
    weights = evidence / evidence.sum()
    est = GoalEstimator(horizon=2, epsilon=None, epsilon_prior=(a0, b0), epsilon_grid=grid)
    _observe_gaps(est, world, track)
    np.testing.assert_allclose(est.eps_posterior(), weights, atol=1e-12)


def test_a_re_sighting_too_far_for_the_gap_starts_afresh() -> None:
    """A cell no path of gap + 1 moves reaches (the env makes no such jump) is the prior."""
    world = SMALL
    est = GoalEstimator(horizon=3, epsilon=0.2, hops="exact")
    _observe_gaps(est, world, [(0, 0), (0, 1), None, (4, 4)])
    ref = _normalised(Brute(world).joint([(4, 4)], 0.2))
    mine = est.posterior(0)
    assert _max_diff(mine, {divmod(g, world.size): p for g, p in ref.items()}) < 1e-9


def test_unknown_epsilon_posterior_matches_brute_force() -> None:
    """With epsilon null the grid's weights and the goal posterior averaged over them are exact."""
    world, track = TRACKS[1]
    grid, (a0, b0) = 3, (1.0, 9.0)
    values = np.linspace(0.0, 1.0, grid)
    edges = np.clip(np.append(values - 0.25, 1.0), 0.0, 1.0)
    prior = np.diff(betainc(a0, b0, edges))
    brute = Brute(world)
    joints = [brute.joint(track, float(e)) for e in values]
    evidence = np.array([sum(j.values()) for j in joints]) * prior
    weights = evidence / evidence.sum()
    goals: dict[Cell, float] = {}
    for w, joint in zip(weights, joints, strict=True):
        total = sum(joint.values())
        if total == 0.0:  # eps = 0 cannot explain the track
            continue
        for g, p in joint.items():
            key = divmod(g, world.size)
            goals[key] = goals.get(key, 0.0) + w * p / total
    est = GoalEstimator(horizon=2, epsilon=None, epsilon_prior=(a0, b0), epsilon_grid=grid)
    _observe(est, world, track)
    np.testing.assert_allclose(est.eps_posterior(), weights, atol=1e-12)
    assert est.epsilon_estimate == pytest.approx(float(weights @ values), abs=1e-12)
    assert _max_diff(est.posterior(0), goals) < 1e-9


# ------------------------------------------------------------------------------ modes

#: A comb: every pair of free cells has one shortest path, so the tie rule cannot matter.
COMB = _map([".....", ".#.#.", ".#.#.", ".#.#.", ".#.#."])


@pytest.mark.parametrize("track", [[(4, 0), (3, 0), (2, 0)], [(0, 1), (0, 2), (1, 2), (2, 2)]])
def test_relaxed_equals_exact_where_ties_cannot_matter(track: list[Cell]) -> None:
    exact = GoalEstimator(horizon=1, epsilon=0.2, hops="exact")
    relaxed = GoalEstimator(horizon=1, epsilon=0.2, hops="relaxed", goal_mass=1.0, max_goals=99)
    for est in (exact, relaxed):
        _observe(est, COMB, track)
    assert not relaxed.exact
    assert _max_diff(relaxed.posterior(0), exact.posterior(0)) < 1e-12
    a, b = exact.rollout(0, len(track) - 1), relaxed.rollout(0, len(track) - 1)
    assert a is not None and b is not None
    # Horizon 1 comes before any arrival's redraw, the one place the two rollouts differ.
    assert _max_diff(dict(a.cell_dist(1).items()), dict(b.cell_dist(1).items())) < 1e-12
    np.testing.assert_allclose(a.action_probs, b.action_probs, atol=1e-12)


def test_relaxed_with_every_field_cached_is_exact() -> None:
    """With ``cached_hops`` the goals whose fields are held use their exact next hop: all of
    them held, the relaxed posterior is the exact one (on a map with ties)."""
    world, track = TRACKS[1]
    exact = GoalEstimator(horizon=2, epsilon=0.2, hops="exact")
    relaxed = GoalEstimator(horizon=2, epsilon=0.2, hops="relaxed", max_goals=99)
    plain = GoalEstimator(horizon=2, epsilon=0.2, hops="relaxed", cached_hops=False)
    _observe(exact, world, track)
    for est in (relaxed, plain):
        est.reset(Briefing(world, track[0], track[0], 2))
        for goal in range(world.free.shape[0]):
            est._goal_field(goal)
        for t, cell in enumerate(track):
            est.observe(t, {0: cell})
    assert _max_diff(relaxed.posterior(0), exact.posterior(0)) < 1e-12
    assert _max_diff(plain.posterior(0), exact.posterior(0)) > 1e-3  # the ties do matter here


def _is_distribution(dist: object) -> bool:
    values = np.array(list(dict(dist.items()).values()))  # type: ignore[attr-defined]
    return bool(np.all(values >= 0) and abs(values.sum() - 1.0) < 1e-9)


@pytest.mark.parametrize(
    "settings",
    [
        {"hops": "relaxed"},
        {"hops": "relaxed", "goal_mass": 0.5, "max_goals": 5},
        {"hops": "exact", "goal_mass": 0.5},
        {"hops": "exact", "max_goals": 3},
    ],
)
def test_relaxed_and_truncated_rollouts_are_distributions(settings: dict[str, object]) -> None:
    trajectory = simulate(12, 0.15, 0.1, "epsilon_shortest", 4, 40)
    est = GoalEstimator(horizon=6, **settings)  # type: ignore[arg-type]
    est.reset(Briefing(trajectory.map, (0, 0), (0, 0), 2))
    for t, (r, c) in enumerate(trajectory.cells.tolist()):
        est.observe(t, {0: (r, c)})
        if t % 7 == 3:
            rollout = est.rollout(0, t)
            assert rollout is not None
            for h in range(1, rollout.horizon + 1):
                dist = rollout.cell_dist(h)
                assert _is_distribution(dist)
                assert all(trajectory.map.is_free(cell) for cell in dist)
                assert all(abs(cell[0] - r) + abs(cell[1] - c) <= h for cell in dist)
            np.testing.assert_allclose(rollout.action_probs.sum(axis=1), 1.0, atol=1e-9)


def test_relaxed_distances_follow_the_track() -> None:
    """The distances carried from step to step equal a fresh BFS from the current cell."""
    trajectory = simulate(14, 0.2, 0.3, "epsilon_shortest", 2, 120)
    world = trajectory.map
    est = GoalEstimator(horizon=2, hops="relaxed")
    _observe(est, world, [(int(r), int(c)) for r, c in trajectory.cells])
    held = est._beliefs[0]
    assert held is not None and held.dist is not None
    r, c = (int(x) for x in trajectory.cells[-1])
    truth = world.field_to(r * world.size + c).distances()[world.free]
    inside = truth >= 0
    np.testing.assert_array_equal(held.dist[inside], truth[inside])


# ------------------------------------------------------------------------------ epsilon


@pytest.mark.parametrize("hops", ["exact", "relaxed"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_epsilon_is_inferred_from_long_tracks(hops: str, seed: int) -> None:
    trajectory = simulate(15, 0.1, 0.3, "epsilon_shortest", seed, 400)
    est = GoalEstimator(horizon=2, hops=hops)
    assert est.epsilon_estimate == pytest.approx(0.1, abs=0.02)  # the prior's mean (bins)
    _observe(est, trajectory.map, [(int(r), int(c)) for r, c in trajectory.cells])
    assert abs(est.epsilon_estimate - 0.3) <= 0.05, est.epsilon_estimate
    est.reset(Briefing(trajectory.map, (0, 0), (0, 0), 2))
    assert est.epsilon_estimate == pytest.approx(0.1, abs=0.02)  # reset per episode


def test_known_epsilon_zero_falls_back_to_the_prior() -> None:
    """A move no goal explains with eps = 0 leaves no mass: the new cell's prior instead.

    Rare in the env: the cell moved to is itself a candidate goal, reached by its shortest path,
    until the posterior gives it nothing, as here (all the mass on one goal, (4, 4)).
    """
    world = SMALL
    est = GoalEstimator(horizon=2, epsilon=0.0, hops="exact")
    _observe(est, world, [(0, 0), (0, 1)])
    held = est._beliefs[0]
    assert held is not None
    held.post[:] = 0.0
    held.post[:, int(est._index[4 * 5 + 4])] = 1.0
    est.observe(2, {0: (0, 0)})  # away from (4, 4)
    fresh = GoalEstimator(horizon=2, epsilon=0.0, hops="exact")
    _observe(fresh, world, [(0, 0)])
    assert _max_diff(est.posterior(0), fresh.posterior(0)) < 1e-12
    rollout = est.rollout(0, 2)
    assert rollout is not None and _is_distribution(rollout.cell_dist(2))


@pytest.mark.parametrize("policy", ["patrol", "random_walk"])
@pytest.mark.parametrize("hops", ["exact", "relaxed"])
def test_other_policies_run(policy: str, hops: str) -> None:
    trajectory = simulate(10, 0.1, 0.1, policy, 3, 60)
    est = GoalEstimator(horizon=4, hops=hops)
    est.reset(Briefing(trajectory.map, (0, 0), (0, 0), 2))
    for t, (r, c) in enumerate(trajectory.cells.tolist()):
        est.observe(t, {0: (r, c)})
        rollout = est.rollout(0, t)
        assert rollout is not None and _is_distribution(rollout.cell_dist(4))
    if policy == "random_walk":  # far above the prior's 0.1 after 60 random moves
        assert est.epsilon_estimate > 0.3


def test_a_cell_without_goals_is_predicted_to_stay() -> None:
    world = _map(["#.#..", "###..", ".....", ".....", "....."])  # (0, 1): a free cell, walled in
    est = GoalEstimator(horizon=3)
    est.reset(Briefing(world, (4, 4), (4, 4), 2))
    est.observe(0, {0: (0, 1)})
    rollout = est.rollout(0, 0)
    assert rollout is not None and rollout.cell_dist(3) == {(0, 1): 1.0}
    assert est.posterior(0) == {}


# ------------------------------------------------------------------------------ memory


def test_memory_counts_the_fields_it_builds() -> None:
    trajectory = simulate(12, 0.1, 0.1, "epsilon_shortest", 1, 30)
    cells = [(int(r), int(c)) for r, c in trajectory.cells]
    exact = GoalEstimator(horizon=5, hops="exact")
    exact.reset(Briefing(trajectory.map, (0, 0), (0, 0), 2))
    exact.observe(0, {0: cells[0]})
    before = exact.memory_bytes()
    assert before > 0
    exact.observe(1, {0: cells[1]})  # the first move builds every goal's field
    n_free = trajectory.map.free.shape[0]
    assert exact.memory_bytes() >= before + 144 * n_free  # (L * L, n_free) int8 at least
    relaxed = GoalEstimator(horizon=5, hops="relaxed")
    relaxed.reset(Briefing(trajectory.map, (0, 0), (0, 0), 2))
    for t in range(3):
        relaxed.observe(t, {0: cells[t]})
    before = relaxed.memory_bytes()
    relaxed._rollout(0, relaxed.tracks[0]).cell_dist(5)  # builds the kept goals' fields
    assert relaxed.memory_bytes() >= before + 144 * len(relaxed._fields)
    assert len(relaxed._fields) > 0


# ------------------------------------------------------------------------------ config


def test_registered_with_its_yaml() -> None:
    assert ESTIMATORS["goal"] is GoalConfig
    assert (CONF_DIR / "estimator" / "goal.yaml").exists()
    est = GoalConfig().build()
    assert isinstance(est, GoalEstimator) and est.epsilon is None and est.hops == "auto"


@pytest.mark.parametrize(
    ("changes", "needle"),
    [
        ({"epsilon": 1.5}, "'estimator.epsilon' must be null or in [0, 1] (got 1.5)"),
        ({"epsilon": -0.1}, "'estimator.epsilon' must be null or in [0, 1]"),
        ({"epsilon": math.nan}, "'estimator.epsilon' must be null or in [0, 1]"),
        ({"epsilon_prior": [1.0]}, "'estimator.epsilon_prior' must be two"),
        ({"epsilon_prior": [0.0, 9.0]}, "'estimator.epsilon_prior' must be two finite numbers"),
        ({"epsilon_grid": 1}, "'estimator.epsilon_grid' must be >= 2 (got 1)"),
        ({"hops": "fast"}, "'estimator.hops' must be one of ['auto', 'exact', 'relaxed']"),
        ({"exact_max_free": -1}, "'estimator.exact_max_free' must be >= 0 (got -1)"),
        ({"goal_mass": 0.0}, "'estimator.goal_mass' must be null or in (0, 1] (got 0.0)"),
        ({"goal_mass": 1.5}, "'estimator.goal_mass' must be null or in (0, 1]"),
        ({"max_goals": 0}, "'estimator.max_goals' must be >= 1 (got 0)"),
        ({"cached_hops": "yes"}, "'estimator.cached_hops' must be true or false (got 'yes')"),
        ({"horizon": 0}, "'estimator.horizon' must be >= 1 (got 0)"),
    ],
)
def test_bad_values_are_refused(changes: dict[str, object], needle: str) -> None:
    with pytest.raises(ConfigError) as err:
        GoalConfig(**changes).validate()  # type: ignore[arg-type]
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_bad_value_on_the_command_line_is_one_line() -> None:
    register_configs()
    with pytest.raises(ConfigError) as err:
        preflight(["estimator=goal", "estimator.goal_mass=2"])
    assert "'estimator.goal_mass' must be null or in (0, 1] (got 2.0)" in str(err.value)


# ------------------------------------------------------------------------------ runs


def _job(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, *overrides: str) -> Path:
    """Compose ``overrides`` as ``python -m sabench.run`` does and run the job in-process."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(models, "TRAINED_MODELS", tmp_path / "models")
    register_configs()
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        cfg = to_run_config(compose("config", overrides=list(overrides)))
    out = tmp_path / "job"
    run_job(cfg, out, overrides=list(overrides))
    return out


def test_horizon_study_job(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = _job(
        tmp_path,
        monkeypatch,
        "task=horizon",
        "estimator=goal",
        "horizon_study.episodes=3",
        "size=10",
    )
    table = pd.read_csv(out / "horizons.csv")
    assert (table["estimator"] == "goal").all()
    accuracy = table.groupby("horizon")["cell_accuracy"].first()  # one row per horizon (+ keys)
    assert accuracy.index.tolist() == list(range(1, 11))
    assert accuracy[1] > 0.5 and accuracy[1] > accuracy[10]


def test_navigation_job(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = _job(tmp_path, monkeypatch, "estimator=goal", "episodes=3", "size=10")
    episodes = pd.read_csv(out / "episodes.csv")
    assert len(episodes) == 3 and (episodes["estimator"] == "goal").all()
    assert (episodes["decision_cpu_s"] > 0).all()


def test_navigation_with_several_x_agents_and_gaps() -> None:
    """In the env: sightings come and go; every x-agent's belief stays a distribution."""
    sim = XAgentSim(10, 0.1, 0.1, "epsilon_shortest", 0)
    est = GoalConfig(horizon=4).build()
    est.reset(Briefing(sim.map, (0, 0), (0, 0), 2))
    cell = divmod(sim.cell, 10)
    for t in range(60):
        if t:
            cell = divmod(sim.step(), 10)
        seen = {0: cell} if t % 9 < 6 else {}  # gaps of three steps
        mirror = (9 - cell[0], 9 - cell[1])  # a second x-agent, seen three steps in four
        if t % 4 and sim.map.is_free(mirror):
            seen[1] = mirror
        est.observe(t, seen)
        for index in est.tracks:
            dist = est.predict(index, t, 1)
            assert dist == {} or _is_distribution(dist)


@pytest.mark.parametrize("hops", ["exact", "relaxed"])
def test_memory_matches_the_independent_count(hops: str) -> None:
    """``memory_bytes()`` is what the walk of tests/test_memory.py finds held, byte for byte
    (the walk does not know scipy's sparse graphs: they are counted here by their arrays)."""
    from sabench.config import controller_config, estimator_config
    from sabench.controllers import CONTROLLERS, SituationalAgent
    from sabench.estimators.base import attr_dict_bytes
    from tests.helpers import tiny_config
    from tests.test_memory import SLACK_BYTES, held_bytes, play_until_tracked

    cfg = tiny_config(
        controller=CONTROLLERS["game"](),
        estimator=GoalConfig(hops=hops),
        size=15,
        radius=3,
        env={"n_xagents": 6},
    )
    agent = SituationalAgent(
        controller_config(cfg).build(cfg.radius), estimator_config(cfg).build(), cfg.trust_horizon
    )
    play_until_tracked(agent, cfg.env.build(cfg.size, cfg.radius))
    est = agent.estimator
    assert isinstance(est, GoalEstimator) and est._rollouts
    graphs = tuple(g for g in (est._graph, est._dag) if g is not None)
    assert bool(graphs) == (hops == "relaxed")
    counted = held_bytes(est, borrowed=(agent.path, *graphs)).total
    owners: dict[int, int] = {}
    for graph in graphs:
        counted += sys.getsizeof(graph) + attr_dict_bytes(graph)
        for a in (graph.data, graph.indices, graph.indptr):
            while isinstance(a.base, np.ndarray):
                a = a.base
            owners[id(a)] = a.nbytes
    counted += sum(owners.values())
    assert abs(est.memory_bytes() - counted) <= SLACK_BYTES
