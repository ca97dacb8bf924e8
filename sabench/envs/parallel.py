"""The many-o-agent world as a PettingZoo ``ParallelEnv`` (:func:`sabench.parallel_env`)."""

from __future__ import annotations

import functools
import inspect
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from sabench.envs.team import TeamGridWorld
from sabench.errors import ConfigError


def agent_name(k: int) -> str:
    """The PettingZoo id of o-agent ``k``."""
    return f"oagent_{k}"


class GridWorldParallelEnv(ParallelEnv[str, np.ndarray, int]):
    """m o-agents among n x-agents (:class:`~sabench.envs.team.TeamGridWorld`), in parallel.

    ## Agents
    ``possible_agents`` are the o-agents ``oagent_0 .. oagent_{m-1}``; an o-agent that reaches
    its goal leaves the grid and is dropped from ``agents``. The x-agents belong to the
    environment: they are in :meth:`state` and in every info (``xagents``).

    ## Spaces
    Each o-agent's observation and action spaces are the single-agent env's
    (``sabench/GridWorld-v0``): ``Box(-1, 1, ((2r+1)**2 + 2,), float32)`` (its window, 1 where a
    wall, an obstacle or an agent it sees is, then its goal offset / size) and ``Discrete(4)``
    (0 up, 1 left, 2 down, 3 right).

    ## State
    ``state()``: ``float32 (3, size, size)``: obstacles, active o-agents, x-agents (1 where one
    is).

    ## Rewards, ends
    Each o-agent's reward is the single-agent env's; a meeting of two o-agents (same cell or
    swap) costs each ``reward_collision``. An o-agent terminates at its goal; every one left is
    truncated at ``max_steps``.

    ## Infos
    ``reset``: ``shortest_path``, ``map_id``, ``observed``, ``xagents``. ``step``:
    ``collisions`` (the o-agent's collision kinds of the step: ``agent``, ``obstacle``, ``wall``,
    ``oagent``), ``observed`` (percept indices of the agents it sees: x-agent ``i`` is ``i``,
    o-agent ``j`` is ``n_xagents + j``) and ``xagents`` (every x-agent's cell, shared by all
    infos of the step).

    Args:
        **kwargs: The single-agent env's keyword arguments (``size``, ``radius``,
            ``obstacle_density``, ``n_xagents``, ``epsilon``, ``max_steps``, ``xagent_policy``,
            the rewards; the imperfect sensors only at their perfect values) plus ``n_oagents``
            (default 2) and ``render_mode`` (``"ansi"`` or None).

    Raises:
        ConfigError: on an unknown or out-of-range argument.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "sabench_gridworld_v0",
        "render_modes": ["ansi"],
        "is_parallelizable": True,
    }

    def __init__(self, n_oagents: int = 2, render_mode: str | None = None, **kwargs: Any) -> None:
        perfect = {"detect_prob": 1.0, "position_noise": 0.0, "sensing_delay": 0}
        for key, value in perfect.items():
            if key in kwargs and kwargs.pop(key) != value:
                raise ConfigError(
                    f"'{key}' must be {value} in the many-o-agent env (imperfect sensors are the "
                    "single-agent env's)"
                )
        known = set(inspect.signature(TeamGridWorld).parameters) - {"n_oagents"}
        unknown = sorted(set(kwargs) - known)
        if unknown:
            raise ConfigError(
                f"unknown argument(s) {unknown} of sabench.parallel_env; allowed: "
                f"{sorted({*known, 'n_oagents', 'render_mode', *perfect})}"
            )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(
                f"'render_mode' must be one of {self.metadata['render_modes']} or None "
                f"(got {render_mode!r})"
            )
        self.world = TeamGridWorld(n_oagents=n_oagents, **kwargs)
        self.render_mode = render_mode
        self.possible_agents = [agent_name(k) for k in range(self.world.n_oagents)]
        self._index = {name: k for k, name in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        self._live: set[str] = set()
        self._ks: list[int] = []
        size = self.world.size
        self._obs_space = spaces.Box(-1.0, 1.0, shape=(self.world.obs_len,), dtype=np.float32)
        self._state_space = spaces.Box(0.0, 1.0, shape=(3, size, size), dtype=np.float32)

    @functools.cache  # noqa: B019 - one space object per agent, as PettingZoo asks
    def observation_space(self, agent: str) -> spaces.Box:
        """The agent's observation space (the single-agent env's)."""
        if agent not in self._index:
            raise KeyError(f"no agent {agent!r}; agents are {self.possible_agents}")
        return spaces.Box(-1.0, 1.0, shape=(self.world.obs_len,), dtype=np.float32)

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Discrete:
        """``Discrete(4)``: 0 up, 1 left, 2 down, 3 right (``Discrete(5)`` with ``stay_action``:
        4 stay)."""
        if agent not in self._index:
            raise KeyError(f"no agent {agent!r}; agents are {self.possible_agents}")
        return spaces.Discrete(5 if self.world.stay_action else 4)

    @property
    def state_space(self) -> spaces.Box:
        """The space of :meth:`state`."""
        return self._state_space

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Draw a new world (``seed`` fixes it; as the single-agent env's for o-agent 0)."""
        world = self.world
        world.reset(seed)
        self._set_agents(self.possible_agents[:])
        obs, seen = world.observe()
        xagents = tuple(world.xagent_pos)
        shortest = world.shortest_paths()
        map_id = world.world.map_id
        observations = {name: obs[k] for k, name in enumerate(self.agents)}
        infos = {
            name: {
                "shortest_path": shortest[k],
                "map_id": map_id,
                "observed": tuple(seen[k] or ()),
                "xagents": xagents,
            }
            for k, name in enumerate(self.agents)
        }
        return observations, infos

    def step(
        self, actions: dict[str, Any]
    ) -> tuple[
        dict[str, np.ndarray],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """Move every agent once: ``actions`` holds one action per agent in ``agents``.

        Raises:
            ValueError: on an action for an agent not in ``agents``, a live agent without one,
                or an action that is not 0, 1, 2 or 3 (4 too with ``stay_action``); the world is
                left as it was.
        """
        world = self.world
        live = self.agents
        if not live:
            raise RuntimeError("every agent is done: call reset()")
        if actions.keys() != self._live:
            unknown = sorted(set(actions) - set(live))
            missing = sorted(set(live) - set(actions))
            raise ValueError(
                f"actions must name every live agent once: unknown or done {unknown}, missing "
                f"{missing} (agents: {live})"
            )
        ks = self._ks
        moves: list[int | None] = [None] * world.n_oagents
        for name, k in zip(live, ks):  # noqa: B905 - equal lengths by construction
            moves[k] = actions[name]
        rewards, collisions, arrived, truncated = world.step(moves)
        obs, seen = world.observe()
        xagents = tuple(world.xagent_pos)
        rows = list(obs)
        pairs = list(zip(live, ks))  # noqa: B905
        observations = {name: rows[k] for name, k in pairs}
        rew = {name: rewards[k] for name, k in pairs}
        terms = {name: arrived[k] for name, k in pairs}
        truncs = {name: truncated and not arrived[k] for name, k in pairs}
        infos = {
            name: {
                "collisions": collisions[k],
                "observed": tuple(seen[k] or ()),
                "xagents": xagents,
            }
            for name, k in pairs
        }
        if truncated:
            self._set_agents([])
        elif any(arrived):
            self._set_agents([n for n, k in pairs if not arrived[k]])
        return observations, rew, terms, truncs, infos

    def _set_agents(self, agents: list[str]) -> None:
        """``agents``, and the index and key set that :meth:`step` reads."""
        self.agents = agents
        self._live = set(agents)
        self._ks = [self._index[name] for name in agents]

    def state(self) -> np.ndarray:
        """The whole grid: obstacles, active o-agents, x-agents, as ``float32 (3, size, size)``."""
        world = self.world
        size = world.size
        out = np.zeros((3, size, size), dtype=np.float32)
        out[0] = world.obstacles
        for k, (r, c) in enumerate(world.oagent_pos):
            if world.active[k]:
                out[1, r, c] = 1.0
        for r, c in world.xagent_pos:
            out[2, r, c] = 1.0
        return out

    def render(self) -> str | None:
        """``ansi``: the grid as text (``#`` obstacle, digits o-agents, ``x`` x-agents,
        ``g`` goals)."""
        if self.render_mode != "ansi":
            return None
        world = self.world
        size = world.size
        grid = [["#" if world.obstacles[r, c] else "." for c in range(size)] for r in range(size)]
        for k, (r, c) in enumerate(world.oagent_goals):
            if world.active[k]:
                grid[r][c] = "g"
        for r, c in world.xagent_pos:
            grid[r][c] = "x"
        for k, (r, c) in enumerate(world.oagent_pos):
            if world.active[k]:
                grid[r][c] = str(k % 10)
        return "\n".join("".join(row) for row in grid)

    def close(self) -> None:
        """Nothing to release."""


def parallel_env(**kwargs: Any) -> GridWorldParallelEnv:
    """A PettingZoo ``ParallelEnv`` of ``n_oagents`` o-agents (:class:`GridWorldParallelEnv`)."""
    return GridWorldParallelEnv(**kwargs)
