"""The many-o-agent world as a PettingZoo ``ParallelEnv`` (:func:`sabench.parallel_env`).

PettingZoo's module layout (``env``, ``parallel_env``, ``raw_env``) is :mod:`sabench.envs.team`'s.
"""

from __future__ import annotations

import functools
import inspect
import operator
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from sabench.envs.render import COLOURS
from sabench.envs.team import TeamGridWorld
from sabench.errors import ConfigError

#: What an action may be (the error of a refused one says it).
ACTION_TYPES = "a Python int, a numpy integer scalar or 0-d array, or a 0-d torch integer tensor"


def agent_name(k: int) -> str:
    """The PettingZoo id of o-agent ``k``."""
    return f"oagent_{k}"


def as_int(action: Any) -> int | None:
    """An integer action as an ``int`` (:data:`ACTION_TYPES`); None for anything else, bools
    and floats included. torch is imported only for an action of its own."""
    if isinstance(action, bool | np.bool_):
        return None
    if isinstance(action, int | np.integer):
        return int(action)
    if isinstance(action, np.ndarray):
        return int(action) if action.ndim == 0 and action.dtype.kind in "iu" else None
    if type(action).__module__.partition(".")[0] == "torch":
        import torch

        if isinstance(action, torch.Tensor) and action.ndim == 0:
            dtype = action.dtype
            if not (dtype.is_floating_point or dtype.is_complex or dtype == torch.bool):
                return int(action.item())
    return None


class GridWorldParallelEnv(ParallelEnv[str, np.ndarray, int]):
    """m o-agents among n x-agents (:class:`~sabench.envs.team.TeamGridWorld`), in parallel.

    ## Agents
    ``possible_agents`` are the o-agents ``oagent_0 .. oagent_{m-1}``; an o-agent that reaches
    its goal leaves the grid and is dropped from ``agents``. The x-agents belong to the
    environment: they are in :meth:`state` (and in every info with ``info_truth=True``).

    ## Spaces
    Each o-agent's observation and action spaces are the single-agent env's
    (``sabench/GridWorld-v0``): ``Box(-1, 1, ((2r+1)**2 + 2,), float32)`` (its window, 1 where a
    wall, an obstacle or an agent it sees is, then its goal offset / size) and ``Discrete(4)``
    (0 up, 1 left, 2 down, 3 right). An action is :data:`ACTION_TYPES`; a bool or a float is
    refused.

    ## State
    ``state()``: ``float32 (3, size, size)``: obstacles, active o-agents, x-agents (1 where one
    is).

    ## Rewards, ends
    Each o-agent's reward is the single-agent env's; a meeting of two o-agents (same cell or
    swap) costs each ``reward_collision``. An o-agent terminates at its goal (its last
    observation is what it sees from there, as the single-agent env's); every one left is
    truncated at ``max_steps`` (``max_cycles``). Once every agent is done, ``step({})`` returns
    five empty dicts (SuperSuit's ``black_death_v3`` steps so); ``reset()`` starts the next
    episode. With one o-agent every step and every reset, seeded or not, is the single-agent
    env's.

    ## Infos
    ``reset``: ``shortest_path``, ``map_id``, ``observed``. ``step``: ``collisions`` (the
    o-agent's collision kinds of the step: ``agent``, ``obstacle``, ``wall``, ``oagent``) and
    ``observed`` (percept indices of the agents it sees: x-agent ``i`` is ``i``, o-agent ``j``
    is ``n_xagents + j``). With ``info_truth=True`` both also carry ``xagents``, every
    x-agent's true cell (ground truth: no key holds it otherwise).

    Args:
        **kwargs: The single-agent env's keyword arguments (``size``, ``radius``,
            ``obstacle_density``, ``n_xagents``, ``epsilon``, ``max_steps``, ``xagent_policy``,
            the rewards, ``stay_action``; the imperfect sensors only at their perfect values)
            plus ``n_oagents`` (default 2), ``max_cycles`` (PettingZoo's name of ``max_steps``),
            ``info_truth`` (default False) and ``render_mode`` (``"human"``: the ``ansi`` grid
            printed at every reset and step and by :meth:`render`; ``"ansi"``, ``"rgb_array"``
            or None).

    Raises:
        ConfigError: on an unknown or out-of-range argument, or ``max_cycles`` and
            ``max_steps`` both given and different.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "sabench_gridworld_v0",
        "render_modes": ["human", "ansi", "rgb_array"],
        "is_parallelizable": True,
    }

    def __init__(
        self,
        n_oagents: int = 2,
        render_mode: str | None = None,
        *,
        max_cycles: int | None = None,
        info_truth: bool = False,
        **kwargs: Any,
    ) -> None:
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
            extra = {"n_oagents", "render_mode", "max_cycles", "info_truth", *perfect}
            raise ConfigError(
                f"unknown argument(s) {unknown} of sabench.parallel_env; allowed: "
                f"{sorted(known | extra)}"
            )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(
                f"'render_mode' must be one of {self.metadata['render_modes']} or None "
                f"(got {render_mode!r})"
            )
        if not isinstance(info_truth, bool):
            raise ConfigError(f"'info_truth' must be True or False (got {info_truth!r})")
        if max_cycles is not None:
            steps = kwargs.get("max_steps")
            if steps is not None and steps != max_cycles:
                raise ConfigError(
                    f"'max_cycles' is PettingZoo's name of 'max_steps': give one of them, or "
                    f"both equal (got max_cycles={max_cycles!r}, max_steps={steps!r})"
                )
            kwargs["max_steps"] = max_cycles
        self.world = TeamGridWorld(n_oagents=n_oagents, **kwargs)
        self.render_mode = render_mode
        self.info_truth = info_truth
        self.possible_agents = [agent_name(k) for k in range(self.world.n_oagents)]
        self._index = {name: k for k, name in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        self._live: set[str] = set()
        self._ks: list[int] = []
        self._everyone = False
        self._pick: Any = tuple
        self._started = False
        self._n_actions = 5 if self.world.stay_action else 4
        size = self.world.size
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
        return spaces.Discrete(self._n_actions)

    @property
    def state_space(self) -> spaces.Box:
        """The space of :meth:`state`."""
        return self._state_space

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Draw a new world (``seed`` fixes it; as the single-agent env's for o-agent 0, and an
        unseeded reset draws as the single-agent env's does)."""
        world = self.world
        world.reset(seed)
        self._started = True
        self._set_agents(self.possible_agents[:])
        obs, seen = world.observe()
        shortest = world.shortest_paths()
        map_id = world.world.map_id
        observations = {name: obs[k] for k, name in enumerate(self.agents)}
        infos: dict[str, dict[str, Any]] = {
            name: {"shortest_path": shortest[k], "map_id": map_id, "observed": tuple(seen[k] or ())}
            for k, name in enumerate(self.agents)
        }
        if self.info_truth:
            xagents = tuple(world.xagent_pos)
            for info in infos.values():
                info["xagents"] = xagents
        if self.render_mode == "human":
            self.render()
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

        Once every agent is done, ``step({})`` returns five empty dicts.

        Raises:
            RuntimeError: before the first :meth:`reset`.
            ValueError: on an action for an agent not in ``agents``, a live agent without one,
                or an action that is not an integer 0, 1, 2 or 3 (4 too with ``stay_action``)
                of :data:`ACTION_TYPES`; the world is left as it was.
        """
        world = self.world
        live = self.agents
        if actions.keys() != self._live:
            if not self._started:
                raise RuntimeError("call reset() before step()")
            unknown = sorted(set(actions) - set(live))
            missing = sorted(set(live) - set(actions))
            ended = "; every agent is done: call reset()" if not live else ""
            raise ValueError(
                f"actions must name every live agent once: unknown or done {unknown}, missing "
                f"{missing} (agents: {live}){ended}"
            )
        if not live:
            if not self._started:
                raise RuntimeError("call reset() before step()")
            return {}, {}, {}, {}, {}
        ks = self._ks
        n = self._n_actions
        everyone = self._everyone
        if everyone:  # every o-agent live: the world's lists are the dicts' values in order
            moves: list[int | None] = [actions[name] for name in live]
            for a in moves:
                if type(a) is not int or not 0 <= a < n:  # some other type, or refused
                    moves = [
                        b if type(b) is int and 0 <= b < n else self._action(name, b)
                        for name, b in zip(live, moves)  # noqa: B905
                    ]
                    break
        else:
            moves = [None] * world.n_oagents
            for name, k in zip(live, ks):  # noqa: B905 - equal lengths by construction
                a = actions[name]
                if type(a) is not int or not 0 <= a < n:
                    a = self._action(name, a)
                moves[k] = a
        rewards, collisions, arrived, truncated = world.step(moves)
        # An o-agent that arrived looks once more, from its goal (the single-agent env's last
        # observation); it has left the grid, so nobody sees it.
        gone = [k for k in ks if arrived[k]] if any(arrived) else ()
        obs, seen = world.observe(gone)
        if everyone:
            observations = dict(zip(live, obs))  # noqa: B905 - one row per o-agent
            rew = dict(zip(live, rewards))  # noqa: B905
            terms = dict(zip(live, arrived))  # noqa: B905
            sights = seen
        else:
            pick = self._pick  # the live o-agents' entries of a list, in order
            observations = dict(zip(live, pick(list(obs))))  # noqa: B905
            rew = dict(zip(live, pick(rewards)))  # noqa: B905
            terms = dict(zip(live, pick(arrived)))  # noqa: B905
            collisions = pick(collisions)
            sights = pick(seen)
        if not truncated:
            truncs = dict.fromkeys(live, False)
        else:
            truncs = {name: not arrived[k] for name, k in zip(live, ks)}  # noqa: B905
        infos: dict[str, dict[str, Any]] = {
            name: {"collisions": col, "observed": tuple(vis) if vis else ()}
            for name, col, vis in zip(live, collisions, sights)  # noqa: B905
        }
        if self.info_truth:
            xagents = tuple(world.xagent_pos)
            for info in infos.values():
                info["xagents"] = xagents
        if truncated:
            self._set_agents([])
        elif gone:
            self._set_agents([name for name, k in zip(live, ks) if not arrived[k]])  # noqa: B905
        if self.render_mode == "human":
            self.render()
        return observations, rew, terms, truncs, infos

    def _action(self, name: str, action: Any) -> int:
        """``action`` as an ``int`` of the action space, or a ValueError naming the agent."""
        a = as_int(action)
        if a is None or not 0 <= a < self._n_actions:
            last = ", 3 right or 4 stay" if self.world.stay_action else " or 3 right"
            raise ValueError(
                f"{name}'s action must be 0 up, 1 left, 2 down{last}, as {ACTION_TYPES} (got "
                f"{action!r} of type {type(action).__name__})"
            )
        return a

    def _set_agents(self, agents: list[str]) -> None:
        """``agents``, and the index and key set that :meth:`step` reads."""
        self.agents = agents
        self._live = set(agents)
        self._ks = [self._index[name] for name in agents]
        self._everyone = len(agents) == len(self.possible_agents)
        ks = self._ks
        if len(ks) > 1:
            self._pick = operator.itemgetter(*ks)
        else:  # itemgetter of one index returns the item, not a tuple of it
            self._pick = lambda values: tuple(values[k] for k in ks)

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

    def render(self) -> str | np.ndarray | None:
        """``ansi``: the grid as text (``#`` obstacle, digits o-agents, ``x`` x-agents, ``g``
        goals); ``human``: that text printed (returns None); ``rgb_array``: the grid as a
        ``uint8 (size * px, size * px, 3)`` picture in the single-agent env's colours."""
        if self.render_mode == "human":
            print(self._ansi(), end="\n\n")
            return None
        if self.render_mode == "ansi":
            return self._ansi()
        if self.render_mode == "rgb_array":
            return self._rgb()
        return None

    def _ansi(self) -> str:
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

    def _rgb(self) -> np.ndarray:
        world = self.world
        size = world.size
        px = max(4, 512 // size)
        colours = np.empty((size, size, 3), dtype=np.uint8)
        colours[:] = COLOURS["free"]
        colours[world.obstacles] = COLOURS["obstacle"]
        on = world.active
        for k, cell in enumerate(world.oagent_goals):
            if on[k]:
                colours[cell] = COLOURS["goal"]
        for cell in world.xagent_pos:
            colours[cell] = COLOURS["xagent"]
        for k, cell in enumerate(world.oagent_pos):
            if on[k]:
                colours[cell] = COLOURS["oagent"]
        return np.repeat(np.repeat(colours, px, axis=0), px, axis=1)

    def close(self) -> None:
        """Nothing to release."""


def parallel_env(**kwargs: Any) -> GridWorldParallelEnv:
    """A PettingZoo ``ParallelEnv`` of ``n_oagents`` o-agents (:class:`GridWorldParallelEnv`)."""
    return GridWorldParallelEnv(**kwargs)
