"""``controller=ppo_team``: one SB3 PPO policy shared by every o-agent, decided every step.

Description:
    An end-to-end learned policy: ``MlpPolicy`` (an actor and a critic of ``net_arch``, tanh),
    trained with stable-baselines3's PPO on the many-o-agent world (:func:`sabench.parallel_env`)
    through SuperSuit (``black_death_v3`` -> ``pettingzoo_env_to_vec_env_v1`` ->
    ``concat_vec_envs_v1``), so every o-agent of every copy of the world is one slot of SB3's
    vectorised env and all of them update the same weights (parameter sharing). An o-agent that
    has arrived is kept as a slot of zeros with reward 0 until its team's episode ends
    (``black_death_v3``).

Observation, actions:
    Each o-agent's own observation, the single-agent env's ``Box((2r+1)**2 + 2,)`` (its window,
    1 where a wall, an obstacle or an agent it sees is, then its goal offset / size), followed
    by what it knows besides (:class:`Features`): its window of the step before
    (``previous_window``: two frames show which way the agents in sight move) and the one-hot
    of the shortest path's next move on the static map (``planned_move``: the route its
    briefing holds; the window and the goal offset alone leave it to find its way around
    obstacles). The actions ``Discrete(4)`` (``Discrete(5)`` with ``env.stay_action``). In a
    run the controller is handed every step
    (:attr:`~sabench.controllers.base.Controller.every_step`), the shortest-path branch's too:
    it never leaves the decision to the flow. It uses no belief, so it runs with
    ``estimator=none`` only (:meth:`PPOTeamConfig.check_estimator`, before any job). It sees
    the window as ``sensing`` and ``perception=shared`` leave it.

Rewards:
    The training world's rewards (``controller.env.reward_*``), the single-agent env's per
    o-agent: progress toward the goal, a step cost, ``-reward_collision`` per collision (an
    o-agent meeting an x-agent or another o-agent, a wall or an obstacle) and a goal bonus.

Model:
    One per observation radius and training setting: its key is a hash of ``train_seed``,
    ``net_arch``, the input's parts, ``env``, ``train`` and the radius (and ``stay_action``
    when true), saved as a ``.pt`` state dict of the whole SB3 policy with a JSON sidecar
    (:mod:`sabench.models`) that holds the evaluation curve (csr, isr, collisions per o-agent
    on held-out team episodes of the training world), which evaluation was kept and the wall
    time of training. Found in ``model_dir``, ``baselines/models``, then ``outputs/models``;
    trained on demand when missing.

Cost:
    Inference is on the hot path of every sweep, so the actor's weights are multiplied out in
    numpy (:class:`NumpyPolicy`: tanh layers, then the action logits, argmax: SB3's
    ``predict(obs, deterministic=True)``); ``tests/test_ppo_team.py`` checks the actions equal
    SB3's. Training is single-process (``num_cpus=0``) with the run's ``torch_threads``, so it
    repeats exactly from ``train_seed``.
"""

from __future__ import annotations

import functools
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt

from sabench.controllers.base import Briefing, Controller, FlowSettings, Percept, XAgentBelief
from sabench.envs.maps import NextHopField
from sabench.errors import ConfigError, ModelError
from sabench.progress import ProgressLines

#: Hidden layers of the actor and of the critic (each its own).
NET_ARCH: tuple[int, ...] = (128, 128)


def feature_dim(radius: int, previous_window: bool, planned_move: bool) -> int:
    """Length of the policy's input for ``radius`` (:class:`Features`)."""
    ww = (2 * radius + 1) ** 2
    return ww + 2 + (ww if previous_window else 0) + (4 if planned_move else 0)


class Features:
    """The policy's input: the observation, then what the o-agent knows besides it.

    ``[window ((2r+1)**2), goal offset (2), previous window ((2r+1)**2), planned move (4)]``,
    the last two only when asked for. The previous window is the observation's window of the
    step before (at the first step the current one): two frames show which way the agents in
    sight move. The planned move is the one-hot of the shortest path's next move on the static
    map (:class:`~sabench.envs.maps.NextHopField`, what every o-agent is briefed with; zeros at
    the goal). The training env (:func:`team_vec_env`) and :class:`PPOTeamController` both call
    :meth:`of`, so the policy sees in a run what it was trained on.
    """

    def __init__(self, radius: int, previous_window: bool, planned_move: bool) -> None:
        self.ww = (2 * radius + 1) ** 2
        self.previous_window = previous_window
        self.planned_move = planned_move
        self.dim = feature_dim(radius, previous_window, planned_move)

    def of(
        self,
        obs: npt.NDArray[np.float32],
        previous: npt.NDArray[np.float32] | None,
        planned: int | None,
    ) -> npt.NDArray[np.float32]:
        """The input of one o-agent.

        Args:
            obs: Its observation ``((2r+1)**2 + 2,)``.
            previous: Its observation of the step before (None at the first step).
            planned: The shortest path's next move (0-3), None at the goal.
        """
        if not (self.previous_window or self.planned_move):
            return obs
        out = np.zeros(self.dim, dtype=np.float32)
        n = self.ww + 2
        out[:n] = obs
        if self.previous_window:
            out[n : n + self.ww] = (obs if previous is None else previous)[: self.ww]
            n += self.ww
        if self.planned_move and planned is not None:
            out[n + planned] = 1.0
        return out


class NumpyPolicy:
    """SB3's PPO actor as numpy matrices: ``argmax(W3 tanh(W2 tanh(W1 x + b1) + b2) + b3)``."""

    def __init__(
        self, layers: list[tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]]
    ) -> None:
        self.layers = [(np.ascontiguousarray(w.T), b) for w, b in layers]
        self.obs_dim = int(layers[0][0].shape[1])
        #: Actions: 4, or 5 for a model trained with the stay action.
        self.n_actions = int(layers[-1][0].shape[0])

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> NumpyPolicy:
        """From an SB3 ``ActorCriticPolicy`` state dict (``mlp_extractor.policy_net.{i}.*``
        then ``action_net.*``)."""
        prefix = "mlp_extractor.policy_net."
        hidden = sorted(
            {int(k[len(prefix) :].split(".")[0]) for k in state if k.startswith(prefix)}
        )
        names = [f"{prefix}{i}" for i in hidden] + ["action_net"]
        try:
            layers = [
                (
                    state[f"{n}.weight"].detach().cpu().numpy().astype(np.float32),
                    state[f"{n}.bias"].detach().cpu().numpy().astype(np.float32),
                )
                for n in names
            ]
        except KeyError as err:
            raise ModelError(f"not a PPO policy state dict (no {err.args[0]!r})") from None
        return cls(layers)

    def logits(self, obs: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        """Action logits ``(n_actions,)`` of one observation, or ``(n, n_actions)`` of ``n``."""
        x = obs
        last = len(self.layers) - 1
        for i, (w, b) in enumerate(self.layers):
            x = x @ w + b
            if i < last:
                x = np.tanh(x)
        return x

    def act(self, obs: npt.NDArray[np.float32]) -> int:
        """The most likely action (SB3's deterministic action)."""
        return int(np.argmax(self.logits(obs)))

    def nbytes(self) -> int:
        """Bytes of the weights."""
        return int(sum(w.nbytes + b.nbytes for w, b in self.layers))


class PPOTeamController(Controller):
    """The shared policy's most likely action on the o-agent's own observation, every step."""

    name = "ppo_team"
    every_step = True

    def __init__(self, net: NumpyPolicy, radius: int, features: Features | None = None) -> None:
        self.net = net
        self.radius = radius
        self.features = features or Features(radius, False, False)
        self._path: NextHopField | None = None
        self._goal = -1
        self._size = 0
        self._previous: npt.NDArray[np.float32] | None = None

    def reset(self, briefing: Briefing, path: NextHopField) -> None:
        """Keep the shortest-path field (the planned move) and forget the previous window."""
        self._path = path
        self._size = briefing.size
        self._goal = briefing.goal[0] * briefing.size + briefing.goal[1]
        self._previous = None

    def act(self, percept: Percept, beliefs: Sequence[XAgentBelief]) -> int:
        """argmax of the actor's logits on the o-agent's input (:class:`Features`) of
        ``percept.obs`` (``beliefs`` is always empty)."""
        planned = None
        if self.features.planned_move and self._path is not None:
            cell = percept.pos[0] * self._size + percept.pos[1]
            planned = None if cell == self._goal else self._path.next_action(cell)
        x = self.features.of(percept.obs, self._previous, planned)
        self._previous = percept.obs
        return self.net.act(x)

    def memory_bytes(self) -> int:
        """The actor's weights."""
        return self.net.nbytes()


@dataclass
class PPOTeamEnvFamily:
    """The world the policy is trained in (its observation size comes from the run's radius)."""

    #: Grid side of training.
    size: int = 15
    #: Obstacle density.
    obstacle_density: float = 0.1
    #: Number of x-agents.
    n_xagents: int = 4
    #: Number of o-agents in each training world (each one a slot of the shared policy).
    n_oagents: int = 8
    #: x-agent epsilon.
    epsilon: float = 0.1
    #: x-agent behaviour.
    xagent_policy: str = "epsilon_shortest"
    #: Reward per step of shortest-path distance gained.
    reward_progress: float = 1.0
    #: Cost of every step.
    reward_step: float = 0.1
    #: Cost of every collision (x-agent, o-agent, wall, obstacle).
    reward_collision: float = 20.0
    #: Bonus for reaching the goal: twice the single-agent env's (with 10 the held-out csr of
    #: training fell from 0.95 to 0.91 over 1M agent-steps, its episodes from 22 to 28 steps).
    reward_goal: float = 20.0


@dataclass
class PPOTeamTraining:
    """SB3 PPO hyper-parameters (SB3's names) and the evaluation during training."""

    #: Agent-steps of training (every o-agent slot of every world copy counts one per step).
    total_timesteps: int = 2400000
    #: Adam learning rate.
    learning_rate: float = 0.0003
    #: Steps per slot between two updates (a rollout holds n_steps * n_envs * n_oagents).
    n_steps: int = 128
    #: Minibatch size.
    batch_size: int = 1024
    #: Passes over each rollout.
    n_epochs: int = 4
    #: Discount per step.
    gamma: float = 0.98
    #: GAE lambda.
    gae_lambda: float = 0.95
    #: PPO's clip range.
    clip_range: float = 0.2
    #: Entropy bonus coefficient.
    ent_coef: float = 0.01
    #: Value loss coefficient.
    vf_coef: float = 0.5
    #: Gradient norm clip.
    max_grad_norm: float = 0.5
    #: Copies of the training world stepped together (SuperSuit's concat_vec_envs).
    n_envs: int = 4
    #: Evaluate every this many agent-steps (team episodes of the training world, numpy actor).
    eval_freq: int = 400000
    #: Team episodes per evaluation.
    eval_episodes: int = 100
    #: Keep the evaluated policy with the highest csr (then the fewest collisions, then the
    #: latest), not the last one: csr falls again late in training as the policy grows wary.
    keep_best: bool = True


@dataclass
class PPOTeamConfig:
    """Schema of ``conf/controller/ppo_team.yaml``."""

    #: Registry key.
    name: str = "ppo_team"
    #: Seed of the model (SB3 seed=), of its training worlds and of its evaluation worlds.
    train_seed: int = 0
    #: Hidden layers of the actor and of the critic.
    net_arch: list[int] = field(default_factory=lambda: list(NET_ARCH))
    #: Also hand the policy the window of the step before (which way the agents in sight move).
    previous_window: bool = True
    #: Also hand the policy the shortest path's next move (one-hot), from its briefing.
    planned_move: bool = True
    #: Training environment family.
    env: PPOTeamEnvFamily = field(default_factory=PPOTeamEnvFamily)
    #: SB3 hyper-parameters.
    train: PPOTeamTraining = field(default_factory=PPOTeamTraining)
    #: Extra folder searched first for the model (then baselines/models, outputs/models).
    model_dir: str | None = None
    #: Train the model when no file has its key (false: refuse instead).
    train_if_missing: bool = True
    #: A saved model's path (``.pt``): its settings win over these defaults (sabench.adopt).
    model: str | None = None

    def validate(self) -> None:
        """Check ranges.

        Raises:
            ConfigError: naming the key and the value.
        """
        from sabench.envs import check_env_args
        from sabench.envs.team import check_team_args
        from sabench.estimators.settings import check_int, check_positive

        check_int("controller.train_seed", self.train_seed, 0)
        for key in ("previous_window", "planned_move"):
            if not isinstance(getattr(self, key), bool):
                raise ConfigError(
                    f"'controller.{key}' must be true or false (got {getattr(self, key)!r})"
                )
        if not self.net_arch or any(
            isinstance(n, bool) or not isinstance(n, int) or n < 1 for n in self.net_arch
        ):
            raise ConfigError(
                f"'controller.net_arch' must be a list of ints >= 1 (got {self.net_arch!r})"
            )
        e = self.env
        try:
            check_env_args(
                e.size, 0, e.obstacle_density, e.n_xagents, e.epsilon, None, e.xagent_policy
            )
            check_team_args(e.n_oagents, e.size, e.obstacle_density, e.n_xagents)
        except ConfigError as err:
            message = str(err)
            for key in ("size", "obstacle_density", "n_xagents", "n_oagents", "epsilon"):
                message = message.replace(f"'{key}'", f"'controller.env.{key}'")
            message = message.replace("'xagent_policy'", "'controller.env.xagent_policy'")
            raise ConfigError(message) from None
        for key in ("reward_progress", "reward_step", "reward_collision", "reward_goal"):
            if not math.isfinite(getattr(e, key)):
                raise ConfigError(f"'controller.env.{key}' must be finite (got {getattr(e, key)})")
        t = self.train
        for key in ("total_timesteps", "n_steps", "n_epochs", "n_envs", "eval_episodes"):
            check_int(f"controller.train.{key}", getattr(t, key), 1)
        check_int("controller.train.batch_size", t.batch_size, 2)
        check_int("controller.train.eval_freq", t.eval_freq, 0)
        if not isinstance(t.keep_best, bool):
            raise ConfigError(
                f"'controller.train.keep_best' must be true or false (got {t.keep_best!r})"
            )
        for key in ("learning_rate", "clip_range", "max_grad_norm"):
            check_positive(f"controller.train.{key}", getattr(t, key))
        for key in ("ent_coef", "vf_coef"):
            v = getattr(t, key)
            if isinstance(v, bool) or not isinstance(v, int | float) or not v >= 0:
                raise ConfigError(f"'controller.train.{key}' must be a number >= 0 (got {v!r})")
        for key in ("gamma", "gae_lambda"):
            v = getattr(t, key)
            if isinstance(v, bool) or not isinstance(v, int | float) or not 0 < v <= 1:
                raise ConfigError(f"'controller.train.{key}' must be in (0, 1] (got {v!r})")

    def check_estimator(self, estimator: Any) -> None:
        """Refuse any estimator but ``none``: the policy acts on its window alone.

        Raises:
            ConfigError: one line naming ``estimator`` and what to set.
        """
        name = getattr(estimator, "name", "none")
        if name != "none":
            raise ConfigError(
                f"'estimator'={name} with controller=ppo_team: the shared policy decides every "
                "step from its own window and uses no belief about hidden x-agents; set "
                "estimator=none"
            )

    def check_actions(self, stay_action: bool) -> None:
        """Refuse a saved model (``controller.model``) of another action space than the run's.

        Raises:
            ConfigError: one line naming ``env.stay_action``, its value and what to do.
        """
        if not self.model:
            return
        from sabench.adopt import sidecar_of

        trained = bool(sidecar_of(Path(self.model), "controller.model")["spec"].get("stay_action"))
        if trained != bool(stay_action):
            n = 5 if trained else 4
            raise ConfigError(
                f"'env.stay_action'={str(bool(stay_action)).lower()} but the ppo_team model "
                f"{self.model!r} was trained with {n} actions; set env.stay_action="
                f"{str(trained).lower()} or train a model with env.stay_action="
                f"{str(bool(stay_action)).lower()} (python -m sabench.train controller=ppo_team)"
            )

    def spec(self, radius: int, flow: FlowSettings | None = None) -> dict[str, Any]:
        """Everything that changes the model for ``radius`` (its key is a hash of it).

        The flow hands the policy every step and no beliefs, so only its ``stay_action`` counts
        (added when true).
        """
        spec: dict[str, Any] = {
            "radius": radius,
            "train_seed": self.train_seed,
            "net_arch": list(self.net_arch),
            "previous_window": self.previous_window,
            "planned_move": self.planned_move,
            "env": asdict(self.env),
            "train": asdict(self.train),
        }
        if flow is not None and flow.stay_action:
            spec["stay_action"] = True
        return spec

    def model_path(
        self, radius: int, flow: FlowSettings | None = None, out: Path | None = None
    ) -> Path:
        """Where the model of ``radius`` is, or would be saved (``out`` or outputs/models)."""
        from sabench import models

        return models.model_path("ppo_team", self.spec(radius, flow), self.model_dir, out)

    def train_model(
        self,
        radius: int,
        out: Path,
        force: bool = False,
        progress: bool = True,
        flow: FlowSettings | None = None,
    ) -> Path:
        """Train the model of ``radius`` into ``out`` unless a valid one is there."""
        if flow is not None:
            self.check_estimator(flow.estimator)
        path = self.model_path(radius, flow, out)
        if path.exists() and not force:
            load_policy(self, radius, path, flow)
            return path
        train_ppo_team(self, radius, path, progress=progress, flow=flow)
        return path

    def build(self, radius: int, flow: FlowSettings | None = None) -> PPOTeamController:
        """A :class:`PPOTeamController` with the model of ``radius``, trained first if missing.

        Raises:
            ConfigError: with an estimator other than ``none``.
            ModelError: if the model is corrupted, of another observation shape or config, or
                missing while ``train_if_missing`` is false.
        """
        if flow is not None:
            self.check_estimator(flow.estimator)
        path = self.model_path(radius, flow)
        if not path.exists() and not path.with_suffix(".json").exists():
            if not self.train_if_missing:
                raise ModelError(
                    f"no ppo_team model for radius {radius} ({path.name}); run `python -m "
                    f"sabench.train controller=ppo_team estimator=none radius={radius}`, or set "
                    "controller.train_if_missing=true"
                )
            print(
                f"sabench: no ppo_team model for radius {radius} ({path.stem}): training it now "
                f"({self.train.total_timesteps} agent-steps, minutes) into {path.parent}",
                file=sys.stderr,
                flush=True,
            )
            train_ppo_team(self, radius, path, flow=flow)
        return PPOTeamController(
            load_policy(self, radius, path, flow), radius, self.features(radius)
        )

    def features(self, radius: int) -> Features:
        """The policy's input for ``radius``."""
        return Features(radius, self.previous_window, self.planned_move)


def load_policy(
    cfg: PPOTeamConfig, radius: int, path: Path, flow: FlowSettings | None = None
) -> NumpyPolicy:
    """The actor at ``path`` after the store's checks and the observation and action checks.

    Raises:
        ModelError: on any mismatch.
    """
    from sabench import models

    state, sidecar = models.load(path, "ppo_team", cfg.spec(radius, flow))
    try:
        net = NumpyPolicy.from_state(state)
    except ModelError as err:
        raise ModelError(f"{path}: {err}") from None
    want = cfg.features(radius).dim
    if net.obs_dim != want or sidecar.get("obs_dim") != want:
        raise ModelError(
            f"{path}: input size {net.obs_dim} does not fit radius {radius} (needs {want})"
        )
    stay = flow is not None and flow.stay_action
    if net.n_actions != (5 if stay else 4):
        raise ModelError(
            f"{path}: {net.n_actions} actions, but env.stay_action={str(stay).lower()} needs "
            f"{5 if stay else 4}; train a model with env.stay_action={str(stay).lower()}"
        )
    return net


def world_kwargs(cfg: PPOTeamConfig, radius: int, stay_action: bool = False) -> dict[str, Any]:
    """The training world's keyword arguments (:class:`~sabench.envs.team.TeamGridWorld`)."""
    kwargs: dict[str, Any] = {"radius": radius, **asdict(cfg.env)}
    if stay_action:
        kwargs["stay_action"] = True
    return kwargs


def feature_env(kwargs: dict[str, Any], features: Features) -> Any:
    """A PettingZoo ``ParallelEnv`` of the many-o-agent world whose observations are the
    policy's inputs (:class:`Features`: the previous window, the planned move).

    The class is made here, so that pettingzoo is imported only where a policy is trained.
    """
    return _feature_env_class()(kwargs, features)


@functools.cache
def _feature_env_class() -> type:
    from pettingzoo import ParallelEnv

    class FeatureEnv(ParallelEnv):  # type: ignore[misc]
        """A PettingZoo ``ParallelEnv`` of the many-o-agent world whose observations are the
        policy's inputs (:class:`Features`: the previous window, the planned move)."""

        metadata: ClassVar[dict[str, Any]] = {"render_modes": [], "name": "sabench_ppo_team_v0"}
        render_mode = None

        def __init__(self, kwargs: dict[str, Any], features: Features) -> None:
            from gymnasium import spaces

            from sabench.envs.parallel import GridWorldParallelEnv

            self.env = GridWorldParallelEnv(**kwargs)
            self.features = features
            self.possible_agents = list(self.env.possible_agents)
            self._index = {name: k for k, name in enumerate(self.possible_agents)}
            self._space = spaces.Box(-1.0, 1.0, (features.dim,), np.float32)
            self._previous: dict[str, npt.NDArray[np.float32]] = {}

        @property
        def agents(self) -> list[str]:
            """The o-agents still on the grid."""
            return self.env.agents

        @property
        def num_agents(self) -> int:
            return len(self.env.agents)

        @property
        def max_num_agents(self) -> int:
            return len(self.possible_agents)

        def observation_space(self, agent: str) -> Any:
            """``Box(-1, 1, (Features.dim,), float32)``."""
            return self._space

        def action_space(self, agent: str) -> Any:
            """The world's action space."""
            return self.env.action_space(agent)

        def _inputs(self, obs: dict[str, npt.NDArray[np.float32]]) -> dict[str, Any]:
            world = self.env.world
            size = world.size
            fields, goals, cells = world.goal_fields, world.oagent_goals, world.oagent_pos
            out = {}
            for name, o in obs.items():
                k = self._index[name]
                cell = cells[k]
                planned = (
                    None if cell == goals[k] else fields[k].next_action(cell[0] * size + cell[1])
                )
                out[name] = self.features.of(o, self._previous.get(name), planned)
                self._previous[name] = o
            return out

        def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
            obs, infos = self.env.reset(seed=seed, options=options)
            self._previous = {}
            return self._inputs(obs), infos

        def step(self, actions: dict[str, Any]) -> Any:
            obs, rewards, terms, truncs, infos = self.env.step(actions)
            return self._inputs(obs), rewards, terms, truncs, infos

        def state(self) -> Any:
            return self.env.state()

        def close(self) -> None:
            self.env.close()

        @property
        def unwrapped(self) -> Any:
            return self

    return FeatureEnv


def team_vec_env(kwargs: dict[str, Any], n_envs: int, features: Features | None = None) -> Any:
    """``n_envs`` copies of the many-o-agent world as one SB3 ``VecEnv`` of every o-agent slot.

    SuperSuit's recipe: ``black_death_v3`` keeps an arrived o-agent as a slot of zeros until
    its team's episode ends, ``pettingzoo_env_to_vec_env_v1`` makes each o-agent a slot,
    ``concat_vec_envs_v1`` joins the copies (in this process). SuperSuit's vec env has no
    ``seed()``, which SB3 calls; :class:`_SeededVecEnv` takes the seed to the first reset
    (copy ``i`` is seeded ``seed + i``; later resets continue each copy's stream).
    """
    import supersuit as ss
    from stable_baselines3.common.vec_env import VecMonitor

    from sabench.envs.parallel import GridWorldParallelEnv

    par = GridWorldParallelEnv(**kwargs) if features is None else feature_env(kwargs, features)
    env = ss.black_death_v3(par)
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    vec = ss.concat_vec_envs_v1(vec, n_envs, num_cpus=0, base_class="stable_baselines3")
    return VecMonitor(_seeded(vec))


def _seeded(vec: Any) -> Any:
    """``vec`` (SuperSuit's SB3 wrapper) behind a wrapper whose ``seed`` reaches the envs."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class _SeededVecEnv(VecEnvWrapper):
        """Keeps the seed of ``seed()`` for the next ``reset()`` (SB3's contract)."""

        def __init__(self, venv: Any) -> None:
            super().__init__(venv)
            self._seed: int | None = None

        def seed(self, seed: int | None = None) -> list[int | None]:
            self._seed = seed
            return [seed] * self.num_envs

        def reset(self) -> Any:
            if self._seed is None:
                return self.venv.reset()
            inner = self.venv.venv  # SuperSuit's ConcatVecEnv: seeds copy i with seed + i
            obs, infos = inner.reset(seed=self._seed)
            self.venv.reset_infos = infos
            self._seed = None
            return obs

        def step_wait(self) -> Any:
            return self.venv.step_wait()

        def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
            if attr_name == "render_mode":  # SuperSuit's vec env does not answer it: none
                return [None] * self.num_envs
            return self.venv.get_attr(attr_name, indices)  # type: ignore[no-any-return]

    return _SeededVecEnv(vec)


def evaluate(
    net: NumpyPolicy, features: Features, kwargs: dict[str, Any], episodes: int, seed: int
) -> dict[str, float]:
    """Team episodes of the training world, each o-agent a :class:`PPOTeamController` of
    ``net`` (deterministic actions, as in a run).

    Episode ``i`` is seeded from ``(seed, i)``.

    Returns:
        ``csr`` (share of episodes where every o-agent arrived), ``isr`` (share of o-agents that
        arrived), ``collisions`` per o-agent per episode (every kind), ``steps`` (mean episode
        length) and ``mean_reward`` (the mean o-agent's return).
    """
    from sabench.envs.team import TeamGridWorld

    world = TeamGridWorld(**kwargs)
    m, radius = world.n_oagents, world.radius
    agents = [PPOTeamController(net, radius, features) for _ in range(m)]
    arrived_all = arrived = collisions = steps = 0
    reward = 0.0
    for i in range(episodes):
        world.reset(int(np.random.SeedSequence([seed, i]).generate_state(1)[0]))
        pos, goals, fields = world.oagent_pos, world.oagent_goals, world.goal_fields
        for k, agent in enumerate(agents):
            agent.reset(Briefing(world.grid_map, pos[k], goals[k], radius), fields[k])
        t = 0
        while True:
            obs, seen = world.observe()
            pos = world.oagent_pos
            acts: list[int | None] = [
                agents[k].act(Percept(t, obs[k], pos[k], seen[k] or {}), [])
                if seen[k] is not None
                else None
                for k in range(m)
            ]
            rewards, hits, _, truncated = world.step(acts)
            reward += sum(rewards)
            collisions += sum(len(h) for h in hits)
            t += 1
            if truncated or not any(world.active):
                break
        n = m - sum(world.active)
        arrived += n
        arrived_all += n == m
        steps += world.steps
    return {
        "csr": arrived_all / episodes,
        "isr": arrived / (episodes * m),
        "collisions": collisions / (episodes * m),
        "steps": steps / episodes,
        "mean_reward": reward / (episodes * m),
    }


def _callback(
    cfg: PPOTeamConfig,
    kwargs: dict[str, Any],
    lines: ProgressLines,
    curve: list[dict[str, Any]],
    best: dict[str, Any],
) -> Any:
    """An SB3 callback: progress lines, and every ``eval_freq`` agent-steps (and at the end) an
    evaluation of the current actor (:func:`evaluate`) appended to ``curve``; ``best`` keeps
    the policy's state of the best evaluation (``state``, ``row``)."""
    from stable_baselines3.common.callbacks import BaseCallback

    t = cfg.train
    eval_seed = int(np.random.SeedSequence([cfg.train_seed, 1]).generate_state(1)[0])
    started = time.monotonic()

    class _Eval(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self._next = t.eval_freq

        def _evaluate(self) -> None:
            net = NumpyPolicy.from_state(self.model.policy.state_dict())
            row = evaluate(net, cfg.features(kwargs["radius"]), kwargs, t.eval_episodes, eval_seed)
            entry = {
                "timesteps": int(self.num_timesteps),
                "wall_s": round(time.monotonic() - started, 1),
                **row,
            }
            curve.append(entry)
            score = (row["csr"], -row["collisions"])
            if "score" not in best or score >= best["score"]:
                state = self.model.policy.state_dict()
                best.update(
                    score=score, row=entry, state={k: v.detach().clone() for k, v in state.items()}
                )

        def _on_step(self) -> bool:
            lines.update(self.num_timesteps)
            if t.eval_freq and self.num_timesteps >= self._next:
                self._next += t.eval_freq
                self._evaluate()
            return True

        def _on_training_end(self) -> None:
            if not curve or curve[-1]["timesteps"] != self.num_timesteps:
                self._evaluate()

    return _Eval()


def train_ppo_team(
    cfg: PPOTeamConfig,
    radius: int,
    path: Path | None,
    progress: bool = True,
    flow: FlowSettings | None = None,
) -> Any:
    """Train the shared PPO policy for ``radius`` and save it at ``path``.

    torch's threads are the caller's (``python -m sabench.train`` and the runner set the run's
    ``torch_threads``); float sums depend on them, so the weights repeat for equal threads.

    Returns:
        The SB3 model.
    """
    import torch
    from stable_baselines3 import PPO

    from sabench import models

    t = cfg.train
    stay = flow is not None and flow.stay_action
    kwargs = world_kwargs(cfg, radius, stay)
    started = time.monotonic()
    env = team_vec_env(kwargs, t.n_envs, cfg.features(radius))
    model = PPO(
        "MlpPolicy",
        env,
        learning_rate=t.learning_rate,
        n_steps=t.n_steps,
        batch_size=t.batch_size,
        n_epochs=t.n_epochs,
        gamma=t.gamma,
        gae_lambda=t.gae_lambda,
        clip_range=t.clip_range,
        ent_coef=t.ent_coef,
        vf_coef=t.vf_coef,
        max_grad_norm=t.max_grad_norm,
        policy_kwargs={"net_arch": list(cfg.net_arch)},
        seed=cfg.train_seed,
        device="cpu",
        verbose=0,
    )
    curve: list[dict[str, Any]] = []
    best: dict[str, Any] = {}
    lines = ProgressLines(
        f"train ppo_team radius {radius}", t.total_timesteps, "agent-steps", progress
    )
    model.learn(
        total_timesteps=t.total_timesteps,
        callback=_callback(cfg, kwargs, lines, curve, best),
        progress_bar=progress and sys.stderr.isatty(),
    )
    wall = time.monotonic() - started
    if t.keep_best and best:  # the returned model is the saved one
        model.policy.load_state_dict(best["state"])
    last = best["row"] if t.keep_best and best else (curve[-1] if curve else {})
    lines.close(
        int(model.num_timesteps),
        f"csr {last['csr']:.3f}, isr {last['isr']:.3f}, collisions/o-agent {last['collisions']:.3f}"
        if last
        else "",
    )
    env.close()
    if path is not None:
        state = {k: v.detach().cpu().clone() for k, v in model.policy.state_dict().items()}
        models.save(
            path,
            state,
            "ppo_team",
            cfg.spec(radius, flow),
            {
                "obs_dim": cfg.features(radius).dim,
                "training": {
                    "eval_curve": curve,
                    "kept": {"timesteps": last.get("timesteps"), "best": bool(t.keep_best)},
                    "wall_s": round(wall, 1),
                    "timesteps": int(model.num_timesteps),
                    "torch_threads": torch.get_num_threads(),
                },
            },
        )
    return model
