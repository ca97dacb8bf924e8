"""Reference estimators that make the table honest: ``stationary``, ``last_action``, ``oracle``.

- ``stationary``: the x-agent stays where it was last seen; its action is uniformly unknown.
- ``last_action``: it repeats its last observed move (while that move stays legal; once blocked
  it stays put); unknown before two consecutive sightings, then it acts like ``stationary``.
- ``oracle``: the x-agent's true policy (its goal, shortest-path field and ``epsilon``),
  propagated exactly; the only unknown is the goal it will draw on reaching the current one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from sabench.controllers.base import Briefing
from sabench.estimators.base import CellDist, Estimator, Rollout, Track
from sabench.estimators.settings import EstimatorSettings
from sabench.types import MOVES, Cell

if TYPE_CHECKING:
    from sabench.envs.grid import GridWorldEnv
    from sabench.envs.xagents import XAgentPolicy


class StationaryEstimator(Estimator):
    """The last seen cell at every horizon."""

    name = "stationary"

    def _update(self, index: int, track: Track, new_track: bool) -> None:
        """Only the track is kept."""

    def _rollout(self, index: int, track: Track) -> Rollout:
        probs = np.full((self.horizon, 4), 0.25)
        return Rollout(track.cell, track.t, probs, tuple({track.cell: 1.0} for _ in probs))


class LastActionEstimator(Estimator):
    """Repeats the last observed move."""

    name = "last_action"

    def _update(self, index: int, track: Track, new_track: bool) -> None:
        """Only the track (with its last action) is kept."""

    def _rollout(self, index: int, track: Track) -> Rollout:
        a = track.last_action
        probs = np.full((self.horizon, 4), 0.25)
        if a < 0:
            return Rollout(track.cell, track.t, probs, tuple({track.cell: 1.0} for _ in probs))
        probs[:] = 0.0
        probs[:, a] = 1.0
        dr, dc = MOVES[a]
        cell = track.cell
        cells: list[CellDist] = []
        for _ in range(self.horizon):
            nxt = (cell[0] + dr, cell[1] + dc)
            if self.world.is_free(nxt):
                cell = nxt
            cells.append({cell: 1.0})
        return Rollout(track.cell, track.t, probs, tuple(cells))


class OracleEstimator(Estimator):
    """The true policy of each x-agent, read from the env (a privileged estimator)."""

    name = "oracle"
    privileged = True

    def __init__(self, horizon: int = 10, update_every: int = 1) -> None:
        super().__init__(horizon, update_every)
        self._policies: tuple[XAgentPolicy, ...] = ()

    def _reset(self, briefing: Briefing, env: GridWorldEnv | None) -> None:
        if env is None:
            raise ValueError("the oracle estimator needs the true world: pass env to reset()")
        self._policies = env.xagent_policies

    def _update(self, index: int, track: Track, new_track: bool) -> None:
        """The truth needs no memory."""

    def _rollout(self, index: int, track: Track) -> Rollout:
        policy = self._policies[index]
        size = self.world.size
        dist: dict[int, float] = {track.cell[0] * size + track.cell[1]: 1.0}
        probs = np.zeros((self.horizon, 4))
        cells: list[CellDist] = []
        for h in range(self.horizon):
            nxt: dict[int, float] = {}
            for cell, p in dist.items():
                for to, q in policy.transition(cell).items():
                    if q <= 0.0:
                        continue
                    nxt[to] = nxt.get(to, 0.0) + p * q
                    probs[h, _action(to - cell, size)] += p * q
            dist = nxt
            cells.append({_cell(c, size): p for c, p in dist.items()})
        return Rollout(track.cell, track.t, probs, tuple(cells))


def _cell(flat: int, size: int) -> Cell:
    r, c = divmod(flat, size)
    return (r, c)


def _action(delta: int, size: int) -> int:
    return {-size: 0, -1: 1, size: 2, 1: 3}[delta]


@dataclass
class StationaryConfig(EstimatorSettings):
    """Schema of ``conf/estimator/stationary.yaml``."""

    #: Registry key.
    name: str = "stationary"

    def build(self) -> StationaryEstimator:
        """A :class:`StationaryEstimator`."""
        return StationaryEstimator(self.horizon, self.update_every)


@dataclass
class LastActionConfig(EstimatorSettings):
    """Schema of ``conf/estimator/last_action.yaml``."""

    #: Registry key.
    name: str = "last_action"

    def build(self) -> LastActionEstimator:
        """A :class:`LastActionEstimator`."""
        return LastActionEstimator(self.horizon, self.update_every)


@dataclass
class OracleConfig(EstimatorSettings):
    """Schema of ``conf/estimator/oracle.yaml``."""

    #: Registry key.
    name: str = "oracle"

    def build(self) -> OracleEstimator:
        """An :class:`OracleEstimator`."""
        return OracleEstimator(self.horizon, self.update_every)
