"""Many o-agents through PettingZoo: a shortest-path team, and one that waits out close calls.

Run from anywhere with the project's virtualenv: ``python examples/team/team_loop.py``. It plays
the same 20 episodes (seeds 0..19) with two policies over ``sabench.parallel_env`` and prints,
per policy, the o-agent meetings per episode and how many o-agents arrived. The policies see
only what PettingZoo hands them: each o-agent's observation (its window, 1 where a wall, an
obstacle or an agent it sees is, then its goal offset / size) and its info.
"""

from __future__ import annotations

import numpy as np

import sabench

SIZE, RADIUS, M, N = 20, 3, 6, 4


def towards_goal(obs: np.ndarray) -> int:
    """The action along the larger goal offset (0 up, 1 left, 2 down, 3 right)."""
    dr, dc = obs[-2], obs[-1]
    if abs(dr) >= abs(dc):
        return 2 if dr > 0 else 0
    return 3 if dc > 0 else 1


def sidestep_when_crowded(obs: np.ndarray, rng: np.random.Generator) -> int:
    """Towards the goal, unless the cell it leads to is occupied: then a random free move."""
    w = 2 * RADIUS + 1
    window = obs[: w * w].reshape(w, w)
    moves = {0: (-1, 0), 1: (0, -1), 2: (1, 0), 3: (0, 1)}
    a = towards_goal(obs)
    dr, dc = moves[a]
    if window[RADIUS + dr, RADIUS + dc] == 0:
        return a
    free = [b for b, (r, c) in moves.items() if window[RADIUS + r, RADIUS + c] == 0]
    return int(rng.choice(free)) if free else a


def play(policy: str) -> tuple[float, float]:
    """Meetings between o-agents per episode, and the share of o-agents that arrived."""
    env = sabench.parallel_env(size=SIZE, radius=RADIUS, n_oagents=M, n_xagents=N)
    rng = np.random.default_rng(0)
    meetings = arrived = 0
    for seed in range(20):
        obs, _ = env.reset(seed=seed)
        while env.agents:
            if policy == "greedy":
                actions = {a: towards_goal(obs[a]) for a in env.agents}
            else:
                actions = {a: sidestep_when_crowded(obs[a], rng) for a in env.agents}
            obs, _, terminations, _, infos = env.step(actions)
            meetings += sum(info["collisions"].count("oagent") for info in infos.values())
            arrived += sum(terminations.values())
    return meetings / 20, arrived / (20 * M)


if __name__ == "__main__":
    for name in ("greedy", "sidestep"):
        per_episode, share = play(name)
        print(f"{name:9s} o-agent meetings per episode {per_episode:.2f}, arrived {share:.2f}")
