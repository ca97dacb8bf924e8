"""The oracle estimator is exact, also once the x-agent may reach its goal and draw a new one.

The reference here enumerates the x-agent's own rules by brute force: every random move and,
on arrival, every goal it may draw (``_new_goal``: uniformly among the other free cells it can
reach), as a distribution over (cell, goal) kept in a dict.
"""

from __future__ import annotations

import numpy as np
import pytest

from sabench.envs.xagents import XAgentPolicy
from sabench.estimators.data import XAgentSim
from sabench.estimators.reference import OracleEstimator
from sabench.percept import Briefing

SIZE = 7
H = 6


def _enumerate(policy: XAgentPolicy, cell: int, goal: int, horizon: int) -> list[dict[int, float]]:
    """Cell distributions of horizons 1..horizon by brute-force enumeration of the policy."""
    world = policy.world
    free = set(int(c) for c in world.free)
    fields: dict[int, np.ndarray] = {}

    def pred(g: int) -> np.ndarray:
        if g not in fields:
            fields[g] = world.field_to(g).pred
        return fields[g]

    def redraws(arrived: int) -> list[int]:
        if policy.name == "patrol":
            return [int(g) for g in policy.next_goals(arrived)]
        # the env's rule: a free cell other than this one with a path to it
        return sorted(g for g in free if g != arrived and pred(g)[arrived] >= 0)

    state = {(cell, goal): 1.0}
    out = []
    for _ in range(horizon):
        nxt: dict[tuple[int, int], float] = {}
        for (c, g), p in state.items():
            legal = policy.legal_cells(c)
            moves = {to: policy.epsilon / len(legal) for to in legal}
            hop = int(pred(g)[c])
            moves[hop] = moves.get(hop, 0.0) + 1.0 - policy.epsilon
            for to, q in moves.items():
                if to == g:
                    news = redraws(g)
                    for g2 in news:
                        nxt[(to, g2)] = nxt.get((to, g2), 0.0) + p * q / len(news)
                else:
                    nxt[(to, g)] = nxt.get((to, g), 0.0) + p * q
        state = nxt
        cells: dict[int, float] = {}
        for (c, _), p in state.items():
            cells[c] = cells.get(c, 0.0) + p
        out.append(cells)
    return out


def _near_goal(policy: str, seed: int) -> tuple[XAgentSim, int]:
    """A trajectory walked until its x-agent is 1..3 steps from its goal."""
    sim = XAgentSim(SIZE, 0.15, 0.2, policy, seed)
    pol = sim.policies[0]
    for _ in range(80):
        if 1 <= pol.path.distance(sim.cell) <= 3:
            return sim, pol.goal
        sim.step()
    raise AssertionError("no approach to the goal in this trajectory: the check would be empty")


@pytest.mark.parametrize("policy", ["epsilon_shortest", "patrol"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_oracle_matches_enumeration_across_arrivals(policy: str, seed: int) -> None:
    sim, goal = _near_goal(policy, seed)
    est = OracleEstimator(horizon=H)
    est.reset(Briefing(sim.map, (0, 0), (0, 0), 2), sim)  # type: ignore[arg-type]
    est.observe(0, {0: divmod(sim.cell, SIZE)})
    rollout = est.rollout(0, 0)
    want = _enumerate(sim.policies[0], sim.cell, goal, H)
    for h in range(1, H + 1):
        got = {r * SIZE + c: p for (r, c), p in rollout.cell_dist(h).items() if p > 1e-15}
        ref = {c: p for c, p in want[h - 1].items() if p > 1e-15}
        assert set(got) == set(ref), h
        for c, p in ref.items():
            assert got[c] == pytest.approx(p, abs=1e-12), (h, divmod(c, SIZE))
        assert rollout.action_probs[h - 1].sum() == pytest.approx(1.0)


def test_oracle_uses_the_goal_of_the_last_sighting() -> None:
    """A goal drawn while the x-agent was hidden is a future the oracle cannot know."""
    sim, goal = _near_goal("epsilon_shortest", 0)
    est = OracleEstimator(horizon=H)
    est.reset(Briefing(sim.map, (0, 0), (0, 0), 2), sim)  # type: ignore[arg-type]
    seen_at = sim.cell
    est.observe(0, {0: divmod(seen_at, SIZE)})
    for _ in range(20):
        sim.step()  # hidden: it reaches its goal and draws new ones
    assert sim.policies[0].goal != goal
    rollout = est.rollout(0, 20)
    want = _enumerate(sim.policies[0], seen_at, goal, H)
    got = {r * SIZE + c: p for (r, c), p in rollout.cell_dist(H).items()}
    for c, p in want[H - 1].items():
        assert got.get(c, 0.0) == pytest.approx(p, abs=1e-12)
