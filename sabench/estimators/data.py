"""x-agent trajectories for training and evaluating estimators, split by seed.

A trajectory is simulated with the env's own pieces (:func:`~sabench.envs.maps.draw_world` and
:func:`~sabench.envs.xagents.spawn_xagents`, drawn exactly as ``GridWorldEnv.reset`` draws them),
so the x-agent of split seed ``s`` moves as it would in the env reset with seed ``s``. Splits are
disjoint by construction: the seed of trajectory ``i`` of split ``name`` under master seed ``m`` is
drawn from ``SeedSequence([m, SPLITS[name], i, DATA_SALT])``, a stream no episode of a navigation
run uses (an episode's is ``SeedSequence([seed, episode])``; numpy pads entropy with zeros, so
without the nonzero last word trajectory 0 of a split would be episode ``SPLITS[name]``).

Gaps (:class:`GapModel`, :func:`seen_mask`): which steps of a trajectory an observer sees, drawn
as the loop makes them: a periodic scan, missed detections, and runs of hidden steps (an x-agent
behind an obstacle or out of the window for a while). A late report (``env.sensing_delay``) is a
sighting of its sensing step, so delays make no gap.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from sabench.envs.maps import GridMap, World, draw_world
from sabench.envs.xagents import XAgentPolicy, spawn_xagents
from sabench.types import MOVES

#: Split name -> salt of its seeds.
SPLITS: dict[str, int] = {"train": 101, "val": 202, "test": 303, "calib": 404}
#: The last word of every split's seed entropy (b"traj"): nonzero, so no split seed is an
#: episode's (module docstring).
DATA_SALT = int.from_bytes(b"traj", "little")
#: Size of one state vector of the GRU (see :func:`state_features`).
N_FEATURES = 14


def split_seed(seed: int, split: str, i: int) -> int:
    """The world seed of trajectory ``i`` of ``split`` under master seed ``seed``."""
    entropy = [seed, SPLITS[split], i, DATA_SALT]
    state = np.random.SeedSequence(entropy).generate_state(2, dtype=np.uint32)
    return (int(state[0]) << 31) ^ int(state[1])


@dataclass(frozen=True)
class GapModel:
    """How an observer's sightings of one trajectory fall (module docstring).

    Attributes:
        scan_every: Sensing steps: every ``k``-th step (1: every step; ``sensing=periodic``).
        detect_prob: Chance that a sensing step sees the x-agent (``env.detect_prob``).
        hide_prob: Chance, after each sighting, that a run of hidden steps follows.
        hide_max: The longest such run; its length is uniform on ``1..hide_max``.
    """

    scan_every: int = 1
    detect_prob: float = 1.0
    hide_prob: float = 0.0
    hide_max: int = 1


def seen_mask(gaps: GapModel, length: int, rng: np.random.Generator) -> npt.NDArray[np.bool_]:
    """Which of ``length`` steps are seen, ``(length,)`` bool; step 0 always (a track's start).

    A scan at steps ``0, k, 2k, ...`` (the first one at step 0), each seeing the x-agent with
    ``detect_prob``; after a sighting, with ``hide_prob``, the next ``1..hide_max`` steps are
    hidden whatever the scan would see.
    """
    seen = np.zeros(length, dtype=bool)
    seen[:: gaps.scan_every] = True
    if gaps.detect_prob < 1.0:
        seen &= rng.random(length) < gaps.detect_prob
    if gaps.hide_prob > 0.0:
        t = 0
        while t < length:
            if seen[t] and rng.random() < gaps.hide_prob:
                run = int(rng.integers(1, gaps.hide_max + 1))
                seen[t + 1 : t + 1 + run] = False
                t += run
            t += 1
    seen[0] = True
    return seen


class XAgentSim:
    """One x-agent moving on a drawn world (the env without the o-agent).

    Args:
        size: Grid side.
        density: Obstacle density.
        epsilon: x-agent randomness.
        policy: x-agent behaviour name.
        seed: World seed.
    """

    def __init__(self, size: int, density: float, epsilon: float, policy: str, seed: int) -> None:
        rng = np.random.default_rng(seed)
        # Two agents, as in an env with one x-agent: agent 0 (the o-agent) is drawn and unused.
        self.world: World = draw_world(rng, size, density, 2)
        self.policies: tuple[XAgentPolicy, ...] = tuple(
            spawn_xagents(self.world, rng, policy, epsilon)
        )
        self.cell = self.world.starts[1]

    @property
    def map(self) -> GridMap:
        """The static map."""
        return self.world.map

    @property
    def xagent_policies(self) -> tuple[XAgentPolicy, ...]:
        """The x-agent's policy (what the oracle reads), as the env exposes it."""
        return self.policies

    def step(self) -> int:
        """Move the x-agent; return its new flat cell."""
        self.cell = self.policies[0].move(self.cell)
        return self.cell


@dataclass(frozen=True)
class Trajectory:
    """An x-agent's path: cells ``(T + 1, 2)`` and the actions between them ``(T,)``."""

    map: GridMap
    cells: npt.NDArray[np.int64]
    actions: npt.NDArray[np.int64]


def simulate(
    size: int, density: float, epsilon: float, policy: str, seed: int, length: int
) -> Trajectory:
    """A trajectory of ``length`` steps of the x-agent of world ``seed``."""
    sim = XAgentSim(size, density, epsilon, policy, seed)
    flat = [sim.cell] + [sim.step() for _ in range(length)]
    cells = np.array([divmod(f, size) for f in flat], dtype=np.int64)
    delta = np.diff(cells, axis=0)
    lookup = {m: a for a, m in enumerate(MOVES)}
    actions = np.array([lookup[(int(d[0]), int(d[1]))] for d in delta], dtype=np.int64)
    return Trajectory(sim.map, cells, actions)


def occupancy8(world: GridMap) -> npt.NDArray[np.float32]:
    """Walls and obstacles around every cell, ``(L, L, 8)``: the 3x3 ring, row-major, no centre."""
    size = world.size
    pad = np.ones((size + 2, size + 2), dtype=np.float32)
    pad[1:-1, 1:-1] = world.obstacles
    ring = [
        pad[1 + dr : 1 + dr + size, 1 + dc : 1 + dc + size]
        for dr in (-1, 0, 1)
        for dc in (-1, 0, 1)
        if (dr, dc) != (0, 0)
    ]
    return np.stack(ring, axis=-1)


def legal_mask(world: GridMap) -> npt.NDArray[np.bool_]:
    """Which of the four moves is legal at every cell, ``(L, L, 4)``."""
    occ = occupancy8(world)
    # Ring order: 0 (-1,-1) 1 (-1,0) 2 (-1,1) 3 (0,-1) 4 (0,1) 5 (1,-1) 6 (1,0) 7 (1,1).
    return occ[..., [1, 3, 6, 4]] == 0


def state_features(
    occupancy: npt.NDArray[np.float32],
    cells: npt.NDArray[np.int64],
    last_actions: npt.NDArray[np.int64],
    seen: npt.NDArray[np.bool_] | None = None,
) -> npt.NDArray[np.float32]:
    """The GRU's state vectors ``(n, 14)``: the last move one-hot (4 moves + unknown), the
    occupancy of the 8 surrounding cells, then the unseen flag. Scale-free, so one model serves
    every grid size.

    An unseen step's vector is the flag alone (1 at index 13, zeros elsewhere): the network is
    told that a step passed without a sighting, and nothing else.

    Args:
        occupancy: :func:`occupancy8` of the map.
        cells: ``(n, 2)`` cells of the x-agent.
        last_actions: ``(n,)`` the move that led into each cell, -1 if unknown.
        seen: ``(n,)`` which steps were seen (None: all).
    """
    n = cells.shape[0]
    out = np.zeros((n, N_FEATURES), dtype=np.float32)
    out[np.arange(n), np.where(last_actions < 0, 4, last_actions)] = 1.0
    out[:, 5:13] = occupancy[cells[:, 0], cells[:, 1]]
    if seen is not None:
        out[~seen] = 0.0
        out[~seen, 13] = 1.0
    return out


def sighted_moves(
    cells: npt.NDArray[np.int64], actions: npt.NDArray[np.int64], seen: npt.NDArray[np.bool_]
) -> npt.NDArray[np.int64]:
    """The move into each seen cell as an estimator knows it, ``(n,)`` (-1: unknown).

    As ``Track.last_action``: after a consecutive sighting the move made, after ``g`` unseen
    steps the move ``m`` where the displacement is ``(g + 1) m``, at the first sighting -1;
    unseen steps get -1.

    Args:
        cells: ``(n, 2)`` cells of the steps.
        actions: ``(n,)`` the move into each cell (entry 0 unused).
        seen: ``(n,)`` which steps were seen.
    """
    from sabench.estimators.base import move_action

    out = np.full(cells.shape[0], -1, dtype=np.int64)
    prev = -1
    for t in np.flatnonzero(seen).tolist():
        if prev >= 0:
            steps = t - prev
            if steps == 1:
                out[t] = actions[t]
            else:
                a = (int(cells[prev, 0]), int(cells[prev, 1]))
                b = (int(cells[t, 0]), int(cells[t, 1]))
                out[t] = move_action(a, b, steps)
        prev = t
    return out
