"""The grid world of the paper as a Gymnasium environment."""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sabench.envs import render
from sabench.envs.maps import GridMap, NextHopField, World, draw_world
from sabench.envs.sight import sight_offsets
from sabench.envs.xagents import XAGENT_POLICIES, XAgentPolicy, spawn_xagents
from sabench.errors import ConfigError
from sabench.types import MOVES, BoolGrid, Cell, ObsArray, oagent_moves

#: Collision kinds, as they appear in ``info["collisions"]`` and in the results.
COLLISION_KINDS: tuple[str, ...] = ("agent", "obstacle", "wall")


def check_sensor_args(detect_prob: float, position_noise: float, sensing_delay: int) -> None:
    """Raise :class:`ConfigError` naming the first imperfect-sensor argument out of range."""
    for key, value in (("detect_prob", detect_prob), ("position_noise", position_noise)):
        ok = not isinstance(value, bool) and isinstance(value, int | float)
        if not (ok and 0.0 <= value <= 1.0):
            raise ConfigError(f"'{key}' must be a probability in [0, 1] (got {value!r})")
    if isinstance(sensing_delay, bool) or not isinstance(sensing_delay, int) or sensing_delay < 0:
        raise ConfigError(f"'sensing_delay' must be an integer >= 0 (got {sensing_delay!r})")


def check_env_args(
    size: int,
    radius: int,
    obstacle_density: float,
    n_xagents: int,
    epsilon: float,
    max_steps: int | None,
    xagent_policy: str,
) -> None:
    """Raise :class:`ConfigError` naming the first argument that is out of range."""

    def bad(key: str, value: object, rule: str) -> ConfigError:
        return ConfigError(f"'{key}' must be {rule} (got {value!r})")

    for key, value in (("size", size), ("radius", radius), ("n_xagents", n_xagents)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer):
            raise bad(key, value, "an integer")
    if size < 2:
        raise bad("size", size, ">= 2 (a grid needs room for a start and a goal)")
    if radius < 0:
        raise bad("radius", radius, ">= 0")
    if n_xagents < 0:
        raise bad("n_xagents", n_xagents, ">= 0")
    if not 0.0 <= obstacle_density < 1.0:
        raise bad("obstacle_density", obstacle_density, "in [0, 1)")
    if not 0.0 <= epsilon <= 1.0:
        raise bad("epsilon", epsilon, "in [0, 1]")
    if max_steps is not None and (isinstance(max_steps, bool) or max_steps < 1):
        raise bad("max_steps", max_steps, ">= 1 or null (null: 4 * size)")
    if xagent_policy not in XAGENT_POLICIES:
        raise bad("xagent_policy", xagent_policy, f"one of {sorted(XAGENT_POLICIES)}")
    n_free = size * size - round(obstacle_density * size * size)
    if n_free < n_xagents + 2:
        raise ConfigError(
            f"'obstacle_density'={obstacle_density} leaves {n_free} free cells on a {size}x{size} "
            f"grid, too few for {n_xagents + 1} agents' starts and a goal; lower it or raise 'size'"
        )


def check_stay_action(stay_action: object) -> None:
    """Raise :class:`ConfigError` unless ``stay_action`` is a bool."""
    if not isinstance(stay_action, bool | np.bool_):
        raise ConfigError(f"'stay_action' must be true or false (got {stay_action!r})")


class GridWorldEnv(gym.Env[ObsArray, np.int64]):
    """An o-agent crossing an ``L x L`` grid among non-coordinating x-agents.

    ## Description
    The model of Alcorn & Hammad as described in ``docs/model.md``. Each episode draws a map with
    ``round(obstacle_density * L**2)`` static obstacles, then a start and a goal for the o-agent and
    for each of ``n_xagents`` x-agents, redrawing any start/goal pair without a static path. Moves
    are simultaneous. x-agents follow a fixed policy (``xagent_policy``, default
    ``epsilon_shortest``) that never reacts to the o-agent.

    ## Observation space
    ``Box(-1, 1, ((2r+1)**2 + 2,), float32)`` with ``r = radius``: the ``(2r+1) x (2r+1)`` window
    centred on the o-agent, row-major, 1 = occupied (wall, obstacle or *observed* x-agent) and
    0 = empty, followed by ``d_rel``, the (row, col) offset to the goal divided by ``size``. The
    paper writes the dimension as ``r**2 + 1``; its own matrix (eq. 3-5) has ``(2r+1)**2`` entries
    plus ``d_rel``, which is the reading taken here. An x-agent is observed when it is inside the
    window and the Bresenham line from the o-agent to it crosses no obstacle. With ``r = 0`` the
    window is the o-agent's own cell and nothing is ever observed (docs/model.md). With imperfect
    sensors the window marks the detections sensed at this step only: a late one
    (``sensing_delay``) is no current occupancy, and reaches the o-agent through
    :meth:`observed_cells` with its age (:meth:`observed_ages`).

    ## Action space
    ``Discrete(4)``: 0 up, 1 left, 2 down, 3 right (paper, Sec. III-C). With ``stay_action``
    (off by default) ``Discrete(5)``: 4 = stay, the o-agent keeps its cell (POGEMA's idle
    action); collisions are judged as for any move (an x-agent entering its cell collides).
    x-agents never stay.

    ## Rewards
    ``reward_progress * (d_before - d_after) - reward_step - reward_collision * n_collisions
    + reward_goal * reached``, where ``d`` is the o-agent's static shortest-path distance to its
    goal and ``n_collisions`` counts every collision of the step. Defaults 1, 0.1, 10 (the paper's
    ``chi``), 10.

    ## Starting state
    Distinct random free starts; goals are free cells with a static path from their start.

    ## Episode end
    Terminated when the o-agent reaches its goal; truncated after ``max_steps`` steps
    (default ``4 * size``). Collisions never end an episode.

    ## Collisions
    A move of the o-agent off the grid (``wall``) or into an obstacle (``obstacle``) leaves it in
    place. After all moves, an o-agent on the same cell as an x-agent, or that swapped cells with
    one, has an ``agent`` collision (one per x-agent involved). x-agents never block anyone.

    ## Info keys
    ``reset``: ``shortest_path`` (static path length start -> goal, steps), ``map_id`` (hash of
    obstacles, starts and goals), ``observed``. ``step``: ``collisions`` (tuple of the step's
    collision kinds, empty when none), ``observed`` (tuple of indices of the x-agents observed
    after the step).

    ## Registered ids
    ``sabench/GridWorld-v0``.

    Args:
        size: Grid side ``L`` (>= 2).
        radius: Observation radius ``r`` (>= 0; larger than the grid is allowed).
        obstacle_density: Fraction of cells that are obstacles, in [0, 1).
        n_xagents: Number of x-agents (>= 0).
        epsilon: x-agents' probability of a random legal move.
        max_steps: Step limit; None means ``4 * size``.
        xagent_policy: A key of :data:`sabench.envs.xagents.XAGENT_POLICIES`.
        render_mode: ``"rgb_array"``, ``"ansi"`` or None.
        reward_progress: Reward per step of shortest-path distance gained.
        reward_step: Cost of every step.
        reward_collision: Cost of every collision (``chi``).
        reward_goal: Bonus for reaching the goal.
        detect_prob: Probability that a visible x-agent is detected at a step.
        position_noise: Probability that a detection is reported in a random free neighbour.
        sensing_delay: Steps by which detections arrive late: a detection sensed at step ``s``
            is reported at ``s + sensing_delay``, with its age (:meth:`observed_ages`).
        stay_action: Give the o-agent a fifth action, 4 = stay (``Discrete(5)``); False: the
            paper's four moves.

    Raises:
        ConfigError: if an argument is out of range (before anything is built).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "ansi"], "render_fps": 4}

    def __init__(
        self,
        size: int = 15,
        radius: int = 3,
        obstacle_density: float = 0.1,
        n_xagents: int = 1,
        epsilon: float = 0.1,
        max_steps: int | None = None,
        xagent_policy: str = "epsilon_shortest",
        render_mode: str | None = None,
        reward_progress: float = 1.0,
        reward_step: float = 0.1,
        reward_collision: float = 10.0,
        reward_goal: float = 10.0,
        detect_prob: float = 1.0,
        position_noise: float = 0.0,
        sensing_delay: int = 0,
        stay_action: bool = False,
    ) -> None:
        check_env_args(size, radius, obstacle_density, n_xagents, epsilon, max_steps, xagent_policy)
        check_sensor_args(detect_prob, position_noise, sensing_delay)
        check_stay_action(stay_action)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(
                f"'render_mode' must be one of {self.metadata['render_modes']} or None "
                f"(got {render_mode!r})"
            )
        self.size = int(size)
        self.radius = int(radius)
        self.obstacle_density = float(obstacle_density)
        self.n_xagents = int(n_xagents)
        self.epsilon = float(epsilon)
        self.max_steps = int(max_steps) if max_steps is not None else 4 * self.size
        self.xagent_policy = xagent_policy
        self.render_mode = render_mode
        self.rewards = (
            float(reward_progress),
            float(reward_step),
            float(reward_collision),
            float(reward_goal),
        )
        self.detect_prob = float(detect_prob)
        self.position_noise = float(position_noise)
        self.sensing_delay = int(sensing_delay)
        self._imperfect = detect_prob < 1.0 or position_noise > 0.0 or sensing_delay > 0
        self._noise: np.random.Generator | None = None
        self._pending: deque[tuple[int, dict[int, Cell], dict[int, Cell]]] = deque()
        self._reported: dict[int, Cell] = {}
        #: The true cells (at the sensing step) of the detections reported now.
        self._reported_true: dict[int, Cell] = {}
        #: The step at which the detections reported now were sensed.
        self._reported_t = 0
        w = 2 * self.radius + 1
        self._window = w
        self._obs_len = w * w + 2
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(self._obs_len,), dtype=np.float32)
        self.stay_action = stay_action
        self._moves = oagent_moves(stay_action)
        self.action_space = spaces.Discrete(len(self._moves))
        self._world: World | None = None
        self._occ = np.zeros((0, 0), dtype=np.float32)
        self._pos: Cell = (0, 0)
        self._xpos: list[Cell] = []
        self._xpolicies: list[XAgentPolicy] = []
        self._visible: tuple[int, ...] = ()
        self._t = 0
        # Hot-path copies of the current world's pieces, set by reset().
        self._blocked = b""
        self._goal_field: NextHopField | None = None
        self._goal_cell = -1
        self._goal_rc: Cell = (0, 0)
        self._dist = 0

    # ----------------------------------------------------------------- read-only state
    @property
    def world(self) -> World:
        """The drawn world of the current episode (map, starts, goals, goal fields)."""
        if self._world is None:
            raise RuntimeError("call reset() before reading the world")
        return self._world

    @property
    def obstacles(self) -> BoolGrid:
        """Bool array ``(size, size)``, True at static obstacles (read-only)."""
        return self.world.map.obstacles

    @property
    def grid_map(self) -> GridMap:
        """The static map of the current episode."""
        return self.world.map

    @property
    def agent_pos(self) -> Cell:
        """The o-agent's cell ``(row, col)``."""
        return self._pos

    @property
    def goal(self) -> Cell:
        """The o-agent's goal ``(row, col)``."""
        return divmod(self.world.goals[0], self.size)

    @property
    def goal_field(self) -> NextHopField:
        """Shortest-path field to the o-agent's goal on the static map."""
        return self.world.fields[0]

    @property
    def xagent_pos(self) -> list[Cell]:
        """Cells ``(row, col)`` of the x-agents, in index order (a copy)."""
        return list(self._xpos)

    @property
    def xagent_goals(self) -> list[Cell]:
        """Current goals of the x-agents (they change when one is reached)."""
        return [divmod(p.goal, self.size) for p in self._xpolicies]

    @property
    def xagent_policies(self) -> tuple[XAgentPolicy, ...]:
        """The x-agents' policy objects (their true behaviour: what ``oracle`` may read)."""
        return tuple(self._xpolicies)

    @property
    def visible_xagents(self) -> MappingProxyType[int, Cell]:
        """The x-agents observed this step: index -> cell (read-only)."""
        return MappingProxyType(self.observed_cells())

    def observed_cells(self) -> dict[int, Cell]:
        """The x-agents observed this step as a new dict: index -> cell (with imperfect sensors:
        the detections reported now, possibly missed, displaced or late)."""
        if self._imperfect:
            return dict(self._reported)
        return {i: self._xpos[i] for i in self._visible}

    def observed_ages(self) -> dict[int, int]:
        """Per x-agent reported this step (:meth:`observed_cells`), the steps since it was
        sensed: 0 for a detection of this step, ``sensing_delay`` for a late one."""
        if self._imperfect:
            age = self._t - self._reported_t
            return dict.fromkeys(self._reported, age)
        return dict.fromkeys(self._visible, 0)

    def observed_truth(self) -> dict[int, Cell]:
        """Per x-agent reported this step (:meth:`observed_cells`), its true cell at the step it
        was sensed: ground truth for the runner's window filter (a sensor scans a cell, then
        reports, possibly displaced), never for the o-agent."""
        if self._imperfect:
            return dict(self._reported_true)
        return {i: self._xpos[i] for i in self._visible}

    def view(self, marks: Mapping[int, Cell]) -> ObsArray:
        """The observation vector of this step with only ``marks`` (index -> cell) as x-agents:
        the static window (walls and obstacles, which the o-agent knows from its briefing) and
        ``d_rel``, plus a 1 at each of ``marks``' cells inside the window. What the runner hands
        the o-agent when a sensing policy scans less than the env's whole window."""
        r, c = self._pos
        w, rad = self._window, self.radius
        obs = np.empty(self._obs_len, dtype=np.float32)
        obs[: w * w].reshape(w, w)[...] = self._occ[r : r + w, c : c + w]
        gr, gc = self._goal_rc
        obs[-2] = (gr - r) / self.size
        obs[-1] = (gc - c) / self.size
        for xr, xc in marks.values():
            dr, dc = xr - r, xc - c
            if -rad <= dr <= rad and -rad <= dc <= rad:
                obs[(dr + rad) * w + dc + rad] = 1.0
        return obs

    @property
    def steps(self) -> int:
        """Steps taken in the current episode."""
        return self._t

    # ----------------------------------------------------------------- gym API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsArray, dict[str, Any]]:
        """Draw a new world. ``seed`` fixes the map, starts, goals and all x-agent randomness."""
        super().reset(seed=seed)
        rng = self.np_random
        world = draw_world(rng, self.size, self.obstacle_density, self.n_xagents + 1)
        self._world = world
        # The x-agents' randomness is one stream spawned from the episode's generator after the
        # world is drawn, so it does not depend on anything the o-agent does.
        self._xpolicies = spawn_xagents(world, rng, self.xagent_policy, self.epsilon)
        if self._imperfect:
            # The sensors' own stream, drawn after everything else: the world and the x-agents'
            # paths are those of perfect sensing.
            self._noise = np.random.default_rng(rng.integers(2**63))
            self._pending = deque()
        size = self.size
        self._pos = divmod(world.starts[0], size)
        self._xpos = [divmod(s, size) for s in world.starts[1:]]
        pad = self.radius
        occ = np.ones((size + 2 * pad, size + 2 * pad), dtype=np.float32)
        occ[pad : pad + size, pad : pad + size] = world.map.obstacles
        self._occ = occ
        self._t = 0
        self._blocked = world.map.blocked
        self._goal_field = world.fields[0]
        self._goal_cell = world.goals[0]
        self._goal_rc = divmod(world.goals[0], size)
        self._dist = world.fields[0].distance(world.starts[0])
        obs = self._observe()
        info = {
            "shortest_path": self._dist,
            "map_id": world.map_id,
            "observed": self._visible,
        }
        return obs, info

    def step(self, action: Any) -> tuple[ObsArray, float, bool, bool, dict[str, Any]]:
        """Move every agent once; see the class docstring for the rules."""
        if self._world is None:
            raise RuntimeError("call reset() before step()")
        a = int(action)
        moves = self._moves
        if not 0 <= a < len(moves):
            stay = ", 3 right or 4 stay" if self.stay_action else " or 3 right"
            raise ValueError(f"action must be 0 up, 1 left, 2 down{stay} (got {action!r})")
        size = self.size
        old = self._pos
        r, c = old
        dr, dc = moves[a]  # stay: (0, 0), a free cell, so neither a wall nor an obstacle
        nr, nc = r + dr, c + dc
        collisions: list[str] = []
        if not (0 <= nr < size and 0 <= nc < size):
            collisions.append("wall")
            nr, nc = r, c
        elif self._blocked[(nr + 1) * (size + 2) + nc + 1]:
            collisions.append("obstacle")
            nr, nc = r, c
        new = (nr, nc)
        xpos = self._xpos
        for i, policy in enumerate(self._xpolicies):
            before = xpos[i]
            moved = divmod(policy.move(before[0] * size + before[1]), size)
            if moved == new or (moved == old and before == new):
                collisions.append("agent")
            xpos[i] = moved
        cell = nr * size + nc
        d_before = self._dist
        d_after = self._dist = self._goal_field.distance(cell)
        self._pos = new
        self._t += 1
        terminated = cell == self._goal_cell
        truncated = not terminated and self._t >= self.max_steps
        w_prog, w_step, w_col, w_goal = self.rewards
        reward = w_prog * (d_before - d_after) - w_step - w_col * len(collisions)
        if terminated:
            reward += w_goal
        obs = self._observe()
        info = {"collisions": tuple(collisions) if collisions else (), "observed": self._visible}
        return obs, reward, terminated, truncated, info

    def _observe(self) -> ObsArray:
        """Build the observation of the o-agent and the set of observed x-agents."""
        r, c = self._pos
        w = self._window
        obs = np.empty(self._obs_len, dtype=np.float32)
        obs[: w * w].reshape(w, w)[...] = self._occ[r : r + w, c : c + w]
        gr, gc = self._goal_rc
        obs[-2] = (gr - r) / self.size
        obs[-1] = (gc - c) / self.size
        rad = self.radius
        if rad == 0 or not self._xpos:  # r = 0 observes nothing (docs/model.md)
            self._visible = ()
            return obs
        visible: list[int] = []
        blocked = self._blocked
        width = self.size + 2
        here = (r + 1) * width + c + 1
        for i, (xr, xc) in enumerate(self._xpos):
            dr, dc = xr - r, xc - c
            if -rad <= dr <= rad and -rad <= dc <= rad:
                for off in sight_offsets(dr, dc, width):
                    if blocked[here + off]:
                        break
                else:
                    visible.append(i)
                    if not self._imperfect:
                        obs[(dr + rad) * w + dc + rad] = 1.0
        if self._imperfect:
            self._report(visible, obs)
            self._visible = tuple(self._reported)
            return obs
        self._visible = tuple(visible)
        return obs

    def _report(self, visible: list[int], obs: ObsArray) -> None:
        """Imperfect sensors: detect, displace and delay this step's sightings, then mark what
        is reported now in the window."""
        noise = self._noise
        assert noise is not None  # made at reset
        size = self.size
        blocked, width = self._blocked, size + 2
        now: dict[int, Cell] = {}
        true: dict[int, Cell] = {}
        for i in visible:
            if self.detect_prob < 1.0 and noise.random() >= self.detect_prob:
                continue  # missed
            cell = self._xpos[i]
            if self.position_noise > 0.0 and noise.random() < self.position_noise:
                r0, c0 = cell
                free = [
                    (r0 + dr, c0 + dc)
                    for dr, dc in MOVES
                    if not blocked[(r0 + dr + 1) * width + c0 + dc + 1]
                ]
                if free:
                    cell = free[int(noise.integers(len(free)))]
            now[i] = cell
            true[i] = self._xpos[i]
        self._pending.append((self._t, now, true))
        if len(self._pending) > self.sensing_delay:
            self._reported_t, self._reported, self._reported_true = self._pending.popleft()
        else:
            self._reported_t, self._reported, self._reported_true = self._t, {}, {}
        if self._reported_t != self._t:
            return  # late detections are no current occupancy: the window shows none of them
        r, c = self._pos
        rad, w = self.radius, self._window
        for xr, xc in self._reported.values():
            dr, dc = xr - r, xc - c
            if -rad <= dr <= rad and -rad <= dc <= rad:
                obs[(dr + rad) * w + dc + rad] = 1.0

    def render(self) -> Any:
        """An RGB array ``(H, W, 3)`` (``rgb_array``) or a string (``ansi``) per ``render_mode``."""
        if self.render_mode == "rgb_array":
            return render.rgb(self)
        if self.render_mode == "ansi":
            return render.ansi(self)
        return None
