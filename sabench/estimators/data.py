"""x-agent trajectories for training and evaluating estimators, split by seed.

A trajectory is simulated with the env's own pieces (:func:`~sabench.envs.maps.draw_world` and
:func:`~sabench.envs.xagents.spawn_xagents`, drawn exactly as ``GridWorldEnv.reset`` draws them),
so the x-agent of split seed ``s`` moves as it would in the env reset with seed ``s``. Splits are
disjoint by construction: the seed of trajectory ``i`` of split ``name`` under master seed ``m`` is
drawn from ``SeedSequence([m, SPLITS[name], i])``, a stream no episode of a navigation run uses.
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
#: Size of one state vector of the GRU (see :func:`state_features`).
N_FEATURES = 13


def split_seed(seed: int, split: str, i: int) -> int:
    """The world seed of trajectory ``i`` of ``split`` under master seed ``seed``."""
    state = np.random.SeedSequence([seed, SPLITS[split], i]).generate_state(2, dtype=np.uint32)
    return (int(state[0]) << 31) ^ int(state[1])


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
) -> npt.NDArray[np.float32]:
    """The GRU's state vectors ``(n, 13)``: the last move one-hot (4 moves + unknown), then the
    occupancy of the 8 surrounding cells. Scale-free, so one model serves every grid size.

    Args:
        occupancy: :func:`occupancy8` of the map.
        cells: ``(n, 2)`` cells of the x-agent.
        last_actions: ``(n,)`` the move that led into each cell, -1 if unknown.
    """
    n = cells.shape[0]
    out = np.zeros((n, N_FEATURES), dtype=np.float32)
    out[np.arange(n), np.where(last_actions < 0, 4, last_actions)] = 1.0
    out[:, 5:] = occupancy[cells[:, 0], cells[:, 1]]
    return out
