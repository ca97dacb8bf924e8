"""Training of ``controller=dqn``: the worlds it learns in and SB3's DQN (paper Sec. IV-A).

The DQN is trained where it decides: inside the run's decision flow, with the run's estimator
live. A transition runs from one step the flow hands the DQN (an x-agent observed, or hidden but
seen within ``trust_horizon`` steps) to the next; its reward is the sum of the env's rewards in
between (a semi-MDP: SB3 discounts once per decision).

Training worlds (``controller.env.n_oagents``):

- ``1`` (default): :class:`FlowTrainingEnv`, the single o-agent among x-agents only
  (:class:`~sabench.envs.grid.GridWorldEnv`), the world of every committed model but the team
  preset's.
- ``m > 1``: :class:`TeamFlowTrainingEnv`, the many-o-agent world
  (:class:`~sabench.envs.team.TeamGridWorld`) of ``m`` o-agents among the x-agents. The learner
  is o-agent 0; each of the other ``m - 1`` o-agents runs the run's decision flow with its own
  estimator and, where the flow hands it the decision, the **same q-network being trained**
  (shared-policy self-play), greedy, as every o-agent of a team run does: the network is read
  from SB3's online q-network at every episode's start and kept for that episode. So the learner
  meets teammates that act as it acts (in a run all o-agents share one model), and the way
  two of them get stuck facing each other is in its training data. A meeting of two o-agents
  (``controller.env.oagent_conflicts``, :mod:`sabench.envs.meetings`) costs
  ``reward_collision``, as a collision with an x-agent does. The learner's episode ends when it
  arrives (the others are not needed any more) or at the step limit. Teammates see each other
  and the learner as the run's o-agents do (independent perception) and, with
  ``estimator.track_oagents`` (the default), estimate one another while hidden.

``controller.env.reward_timeout`` (default 0: off) ends the learner's episode at the step limit
as a failure: ``-reward_timeout`` on its last transition and no bootstrap from the state it is
left in (terminated, not truncated). Without it a learner that never arrives pays only the step
costs of its last moves, which makes dithering in front of another agent (two steps back and
forth, a few tenths per pair) cheaper than any risk of a collision.

What the team world changes, and what it does not: the DQN trained among 8 o-agents and
4 x-agents (the team preset's world) loses about as many arrivals in a team run of 8 as the one
trained among x-agents only (every o-agent arrived in 0.918 against 0.914 of the team preset's
500 episodes, seed 0, in development runs). The arrivals are lost to loops, not to
collisions: an o-agent that fears an agent in its window (an x-agent, or another o-agent
doing the same) steps back and forth, or round a few cells, until the step limit, and a greedy
memoryless policy repeats what it did as long as the observation repeats.
``controller.revisit_cost`` (:class:`~sabench.controllers.dqn.DQNController`, at decision
time) is what leaves those loops.

The evaluation env of SB3's ``EvalCallback`` is the same world, seeded from ``train_seed`` (a
stream of its own); with teammates it plays them with the same network as the training env.
"""

from __future__ import annotations

import sys
import tempfile
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
import numpy.typing as npt
from gymnasium import spaces

from sabench.controllers.base import Briefing, FlowSettings, Percept
from sabench.controllers.dqn import DQNController, NumpyQNet, mark_beliefs
from sabench.controllers.flow import Branch
from sabench.progress import ProgressLines

if TYPE_CHECKING:
    from sabench.controllers.dqn import DQNConfig

#: ``controller.env`` keys of the team world only (absent from the single world's kwargs).
TEAM_ENV_KEYS: tuple[str, ...] = ("n_oagents", "oagent_conflicts")
#: ``controller.env`` keys of the training env, not of the world.
TRAINING_ENV_KEYS: tuple[str, ...] = ("reward_timeout",)


class FlowTrainingEnv(gym.Env[npt.NDArray[np.float32], np.int64]):
    """The grid world as the DQN sees it inside the decision flow.

    ``reset`` and ``step`` return only at decision points: the steps where the decision flow
    (:class:`~sabench.controllers.flow.SituationalAgent`) hands the controller the decision,
    with the observation the DQN then decides on. That is the same flow, with the same
    estimator live, as in a run: an x-agent observed (branch ``observed``), or hidden but seen
    within ``trust_horizon`` steps (branch ``estimating``, the estimator's most likely cell of
    each hidden x-agent marked as occupied). Between decision points the shortest-path move is
    played and the rewards are summed. Episodes in which the DQN is never handed a decision are
    skipped (with a cap). At radius 0 every step is a decision (see :meth:`_advance`).

    Args:
        env_kwargs: Keyword arguments of :class:`~sabench.envs.grid.GridWorldEnv`.
        flow: The run's flow settings; None or ``estimator=none``: observed steps only.
        max_skips: Episodes skipped at most in one ``reset``.
        reward_timeout: Reaching the step limit without arriving ends the episode as a failure
            with this cost (module docstring); 0: truncated, as any time limit.
    """

    metadata = {"render_modes": []}  # noqa: RUF012

    def __init__(
        self,
        env_kwargs: dict[str, Any],
        flow: FlowSettings | None = None,
        max_skips: int = 1000,
        reward_timeout: float = 0.0,
    ) -> None:
        from sabench.controllers.dijkstra import DijkstraController
        from sabench.controllers.flow import SituationalAgent
        from sabench.envs import GridWorldEnv
        from sabench.estimators.none import NoEstimator

        flow = flow or FlowSettings()
        # The action space follows the run's world: five actions with env.stay_action.
        self.env = GridWorldEnv(**env_kwargs, stay_action=flow.stay_action)
        self.observation_space = self.env.observation_space
        self.action_space = self.env.action_space
        self.max_skips = max_skips
        self.reward_timeout = float(reward_timeout)
        estimator = flow.estimator.build() if flow.active else NoEstimator()
        # The controller is never asked: the DQN being trained decides where the flow hands over.
        self.agent = SituationalAgent(DijkstraController(), estimator, flow.trust_horizon)
        self._percept: Percept | None = None
        self._branch: Branch | None = None
        self._t = 0

    def _advance(
        self, obs: npt.NDArray[np.float32], info: dict[str, Any]
    ) -> tuple[npt.NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """Play shortest-path moves until the flow hands over a decision or the episode ends."""
        total = 0.0
        env = self.env
        agent = self.agent
        while True:
            cells = env.observed_cells()
            ages = env.observed_ages() if env.sensing_delay else {}
            percept = Percept(self._t, obs, env.agent_pos, cells, ages)
            branch, beliefs, planned = agent.prepare(percept)
            if branch != Branch.SHORTEST or env.radius == 0:
                # Blind (radius 0): the flow never hands the DQN a decision, so the model of
                # radius 0 is never used; training it on every step keeps the setting from
                # spinning without decisions.
                self._percept, self._branch = percept, branch
                return (
                    mark_beliefs(obs, percept.pos, env.radius, beliefs),
                    total,
                    False,
                    False,
                    info,
                )
            agent.record(percept, planned, branch)
            obs, reward, terminated, truncated, info = env.step(planned)
            self._t += 1
            total += reward
            if terminated or truncated:
                reward, terminated, truncated = _timeout(
                    0.0, terminated, truncated, self.reward_timeout
                )
                return obs, total + reward, terminated, truncated, info

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[npt.NDArray[np.float32], dict[str, Any]]:
        super().reset(seed=seed)
        env_seed = None if seed is None else int(seed)
        env = self.env
        for _ in range(self.max_skips):
            obs, info = env.reset(seed=env_seed)
            env_seed = None
            self._t = 0
            self.agent.reset(Briefing(env.grid_map, env.agent_pos, env.goal, env.radius), env)
            obs, _, terminated, truncated, info = self._advance(obs, info)
            if not (terminated or truncated):
                return obs, info
        return obs, info  # a setting with no decisions: hand back a terminal-free start anyway

    def step(
        self, action: Any
    ) -> tuple[npt.NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        if self._percept is not None and self._branch is not None:
            self.agent.record(self._percept, int(action), self._branch)
        self._percept = self._branch = None
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._t += 1
        if terminated or truncated:
            reward, terminated, truncated = _timeout(
                float(reward), terminated, truncated, self.reward_timeout
            )
            return obs, reward, terminated, truncated, info
        obs, more, terminated, truncated, info = self._advance(obs, info)
        return obs, float(reward + more), terminated, truncated, info


def _timeout(
    reward: float, terminated: bool, truncated: bool, cost: float
) -> tuple[float, bool, bool]:
    """A step limit reached without arriving, as ``controller.env.reward_timeout`` makes it: a
    failure (``-cost``, terminated) when ``cost`` > 0, else a plain truncation."""
    if truncated and not terminated and cost > 0:
        return reward - cost, True, False
    return reward, terminated, truncated


class TeamFlowTrainingEnv(gym.Env[npt.NDArray[np.float32], np.int64]):
    """The many-o-agent world as the DQN of o-agent 0 sees it inside its decision flow.

    Description:
        :class:`~sabench.envs.team.TeamGridWorld` with ``n_oagents`` o-agents. Every o-agent
        runs its own decision flow (:class:`~sabench.controllers.flow.SituationalAgent`) with
        its own instance of the run's estimator, as in a team run
        (:mod:`sabench.runner.team_job`). o-agent 0 learns: ``reset`` and ``step`` return at the
        steps its flow hands it the decision, and between them it plays the shortest path. The
        teammates (o-agents 1..m-1) decide with the q-network ``teammates()`` returns at the
        episode's start (in :func:`train_dqn`: the network being trained), greedy, where their
        flows hand them the decision, else the shortest path; without a network they play the
        shortest path throughout.
    Observation space:
        ``Box(-1, 1, ((2r+1)**2 + 2,))``: o-agent 0's window (walls, obstacles, every agent it
        sees, estimated ones marked as in a run) and its goal offset / size.
    Action space:
        ``Discrete(4)``, ``Discrete(5)`` with the run's ``env.stay_action``.
    Rewards:
        o-agent 0's reward of :class:`~sabench.envs.team.TeamGridWorld`, summed from one
        decision to the next (an ``oagent`` meeting costs ``reward_collision``); with
        ``reward_timeout`` the step limit costs that much (module docstring).
    Termination:
        o-agent 0 arrives (terminated), or the step limit (truncated; terminated with
        ``reward_timeout``).
    Info keys:
        ``collisions``: o-agent 0's collision kinds of the last step; ``observed``: the agents it
        sees now (index -> cell).

    Args:
        env_kwargs: Keyword arguments of :class:`~sabench.envs.team.TeamGridWorld`
            (``n_oagents`` and ``oagent_conflicts`` among them; not ``stay_action``, which is
            the flow's).
        flow: The run's flow settings; None or ``estimator=none``: observed steps only.
        teammates: Returns the q-network the teammates decide with, asked at every reset; None
            (or a None returned): they play the shortest path.
        track_oagents: Whether each o-agent's estimator is handed the other o-agents
            (``estimator.track_oagents``); false: they are seen when in sight only.
        max_skips: Episodes skipped at most in one ``reset`` (o-agent 0 never handed a decision).
        reward_timeout: As :class:`FlowTrainingEnv`'s.
    """

    metadata = {"render_modes": []}  # noqa: RUF012

    def __init__(
        self,
        env_kwargs: dict[str, Any],
        flow: FlowSettings | None = None,
        teammates: Callable[[], NumpyQNet | None] | None = None,
        track_oagents: bool = True,
        max_skips: int = 1000,
        reward_timeout: float = 0.0,
    ) -> None:
        from sabench.controllers.dijkstra import DijkstraController
        from sabench.controllers.flow import SituationalAgent
        from sabench.envs.team import TeamGridWorld
        from sabench.estimators.none import NoEstimator

        flow = flow or FlowSettings()
        self.flow = flow
        self.world = TeamGridWorld(**env_kwargs, stay_action=flow.stay_action)
        world = self.world
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(world.obs_len,), dtype=np.float32)
        self.action_space = spaces.Discrete(5 if flow.stay_action else 4)
        self.teammates = teammates
        self.max_skips = max_skips
        self.reward_timeout = float(reward_timeout)
        m, n = world.n_oagents, world.n_xagents
        self._shortest = DijkstraController()
        self.agents = [
            SituationalAgent(
                DijkstraController(),
                flow.estimator.build() if flow.active else NoEstimator(),
                flow.trust_horizon,
            )
            for _ in range(m)
        ]
        if not track_oagents:
            for agent in self.agents:
                agent.untracked = frozenset(range(n, n + m))
        self._pending: tuple[Percept, Branch] | None = None
        self._obs = np.zeros((m, world.obs_len), dtype=np.float32)
        self._seen: list[dict[int, tuple[int, int]] | None] = [None] * m
        self._t = 0

    def _teammates_act(self) -> list[int | None]:
        """Every teammate on the grid decides on the last observation (o-agent 0: None)."""
        world, obs, seen, t = self.world, self._obs, self._seen, self._t
        pos = world.oagent_pos
        actions: list[int | None] = [None] * world.n_oagents
        for k in range(1, world.n_oagents):
            visible = seen[k]
            if visible is None:
                continue
            actions[k] = self.agents[k].act(Percept(t, obs[k], pos[k], visible))[0]
        return actions

    def _move(self, action: int) -> tuple[float, bool, bool, dict[str, Any]]:
        """One step of the world: o-agent 0 takes ``action``, the teammates their own."""
        actions = self._teammates_act()
        actions[0] = action
        rewards, collisions, arrived, truncated = self.world.step(actions)
        self._t += 1
        reward, terminated, truncated = _timeout(
            rewards[0], arrived[0], truncated, self.reward_timeout
        )
        return reward, terminated, truncated, {"collisions": collisions[0]}

    def _look(self) -> None:
        """Every o-agent's observation now (o-agent 0's also once it has arrived)."""
        self._obs, self._seen = self.world.observe(also=(0,))

    def _advance(
        self, info: dict[str, Any]
    ) -> tuple[npt.NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """Play o-agent 0's shortest-path moves until its flow hands it a decision or its
        episode ends."""
        total = 0.0
        world, agent = self.world, self.agents[0]
        while True:
            self._look()
            visible = self._seen[0] or {}
            percept = Percept(self._t, self._obs[0], world.oagent_pos[0], visible)
            branch, beliefs, planned = agent.prepare(percept)
            info = {**info, "observed": dict(visible)}
            if branch != Branch.SHORTEST or world.radius == 0:
                self._pending = (percept, branch)
                obs = mark_beliefs(percept.obs, percept.pos, world.radius, beliefs)
                return obs, total, False, False, info
            agent.record(percept, planned, branch)
            reward, terminated, truncated, more = self._move(planned)
            total += reward
            if terminated or truncated:
                self._look()
                return self._obs[0].copy(), total, terminated, truncated, {**info, **more}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[npt.NDArray[np.float32], dict[str, Any]]:
        super().reset(seed=seed)
        world_seed = None if seed is None else int(seed)
        world = self.world
        radius = world.radius
        net = self.teammates() if self.teammates is not None else None
        stay = self.flow.stay_action
        for k, agent in enumerate(self.agents):
            if k and net is not None:
                agent.controller = DQNController(net, radius, stay_action=stay)
            elif k:
                agent.controller = self._shortest
        obs: npt.NDArray[np.float32] = self._obs[0]
        info: dict[str, Any] = {}
        for _ in range(self.max_skips):
            world.reset(world_seed)
            world_seed = None
            self._t = 0
            self._pending = None
            pos, goals = world.oagent_pos, world.oagent_goals
            for k, agent in enumerate(self.agents):
                agent.reset(Briefing(world.grid_map, pos[k], goals[k], radius))
            obs, _, terminated, truncated, info = self._advance({})
            if not (terminated or truncated):
                return obs, info
        return obs, info  # a setting with no decisions: hand back a terminal-free start anyway

    def step(
        self, action: Any
    ) -> tuple[npt.NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        if self._pending is not None:
            percept, branch = self._pending
            self.agents[0].record(percept, int(action), branch)
        self._pending = None
        reward, terminated, truncated, info = self._move(int(action))
        if terminated or truncated:
            self._look()
            return self._obs[0].copy(), reward, terminated, truncated, info
        obs, more, terminated, truncated, info = self._advance(info)
        return obs, float(reward + more), terminated, truncated, info


def training_env(
    cfg: DQNConfig,
    radius: int,
    flow: FlowSettings | None = None,
    teammates: Callable[[], NumpyQNet | None] | None = None,
) -> FlowTrainingEnv | TeamFlowTrainingEnv:
    """The training world of ``cfg.env`` at ``radius`` (module docstring)."""
    env = asdict(cfg.env)
    timeout = float(env.pop("reward_timeout"))
    team = {k: env.pop(k) for k in TEAM_ENV_KEYS}
    kwargs = {"radius": radius, **env}
    if team["n_oagents"] == 1:
        return FlowTrainingEnv(kwargs, flow, reward_timeout=timeout)
    track = bool(getattr(flow.estimator, "track_oagents", True)) if flow is not None else True
    return TeamFlowTrainingEnv({**kwargs, **team}, flow, teammates, track, reward_timeout=timeout)


def _lines_callback(lines: ProgressLines) -> Any:
    """An SB3 callback that hands ``lines`` the steps done after every step (it stops
    nothing: SB3 imports only where a DQN is trained)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class _Lines(BaseCallback):
        def _on_step(self) -> bool:
            lines.update(self.num_timesteps)
            return True

    return _Lines()


def q_state(model: Any) -> dict[str, Any]:
    """The q-network's state dict of an SB3 DQN (``q_net.0.weight``, ...: what is saved)."""
    state = {k: v for k, v in model.policy.state_dict().items() if k.startswith("q_net.q_net.")}
    return {k.removeprefix("q_net."): v for k, v in state.items()}


def train_dqn(
    cfg: DQNConfig,
    radius: int,
    path: Path | None,
    progress: bool = True,
    flow: FlowSettings | None = None,
) -> Any:
    """Train SB3's DQN for ``radius`` inside ``flow`` and save its q-network at ``path``.

    The evaluation env of SB3's ``EvalCallback`` is seeded from ``train_seed`` (a stream of its
    own), so the learning curve in the sidecar repeats. With ``progress``, SB3's progress bar on
    a terminal, else a plain line now and then (:class:`~sabench.progress.ProgressLines`).

    Returns:
        The SB3 model.
    """
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import CallbackList, EvalCallback
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from sabench import models

    t = cfg.train
    held: list[Any] = []  # the model, once made: the teammates' network is read from it

    def teammates() -> NumpyQNet | None:
        return NumpyQNet.from_state(q_state(held[0])) if held else None

    env = Monitor(training_env(cfg, radius, flow, teammates))
    eval_env = DummyVecEnv([lambda: Monitor(training_env(cfg, radius, flow, teammates))])
    # SB3 seeds the training env from seed=; the evaluation env it leaves unseeded.
    eval_env.seed(int(np.random.SeedSequence([cfg.train_seed, 1]).generate_state(1)[0]))
    model = DQN(
        "MlpPolicy",
        env,
        learning_rate=t.learning_rate,
        buffer_size=t.buffer_size,
        learning_starts=t.learning_starts,
        batch_size=t.batch_size,
        gamma=t.gamma,
        train_freq=t.train_freq,
        target_update_interval=t.target_update_interval,
        exploration_fraction=t.exploration_fraction,
        exploration_final_eps=t.exploration_final_eps,
        policy_kwargs={"net_arch": list(cfg.net_arch)},
        seed=cfg.train_seed,
        device="cpu",
        verbose=0,
    )
    held.append(model)
    with tempfile.TemporaryDirectory() as log_dir:  # EvalCallback keeps its curve only with one
        callback = EvalCallback(
            eval_env,
            n_eval_episodes=t.eval_episodes,
            eval_freq=t.eval_freq,
            log_path=log_dir,
            deterministic=True,
            verbose=0,
        )
        lines = ProgressLines(f"train dqn radius {radius}", t.total_timesteps, "steps", progress)
        model.learn(
            total_timesteps=t.total_timesteps,
            callback=CallbackList([callback, _lines_callback(lines)]),
            progress_bar=progress and sys.stderr.isatty(),
        )
        best = max((float(np.mean(r)) for r in callback.evaluations_results), default=None)
        lines.close(
            int(model.num_timesteps),
            f"best evaluation reward {best:.2f}" if best is not None else "",
        )
    curve = [
        {"timesteps": int(step), "mean_reward": float(np.mean(r))}
        for step, r in zip(
            callback.evaluations_timesteps, callback.evaluations_results, strict=True
        )
    ]
    if path is not None:
        models.save(
            path,
            q_state(model),
            "dqn",
            cfg.spec(radius, flow),
            {"obs_dim": (2 * radius + 1) ** 2 + 2, "training": {"eval_curve": curve}},
        )
    return model
