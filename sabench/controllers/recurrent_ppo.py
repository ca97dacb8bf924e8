"""``controller=recurrent_ppo``: an end-to-end memory policy, sb3-contrib's RecurrentPPO.

``MlpLstmPolicy`` (an LSTM over the observation, then an actor MLP) on the o-agent's own
observations and nothing else: no estimator, no beliefs, no fallback to the flow's shortest-path
branch (the planned move is one of its inputs). The flow
hands it every step (:attr:`~sabench.controllers.base.Controller.every_step`), so its memory is
what carries a hidden x-agent across blind, missed or late steps. It is the baseline the
explicit pipeline (an estimator's prediction acted on by the game controller) is measured
against: it runs only with ``estimator=none`` (:meth:`RecurrentPPOConfig.check_run` refuses
any other before any work).

What it sees each step (:meth:`RecurrentPPOConfig.features`, ppo_team's
:class:`~sabench.controllers.ppo_team.Features` on :func:`policy_input`): the observation vector
the runner hands over (``Percept.obs``: the window with the x-agents delivered at this step, then
``d_rel``), with the reported cell of every late detection (``env.sensing_delay``) marked too
(the window marks only detections sensed now, so without the mark a policy under a sensing delay
would never see an x-agent); then, with ``planned_move`` (the default), the one-hot of the
shortest path's next move on the static map (the ``path`` handed to
:meth:`RecurrentPPOController.reset`; zeros at the goal), and with ``previous_window`` that
input's window of the step before. Without the planned move the window and the goal offset
leave it to find its way around obstacles alone: trained 200,000 steps on those, it reached the
goal in 6-44% of episodes (a first training, its models and runs not kept).

It is trained in the world it runs in (:class:`SensedWorldEnv`): the grid world of
``controller.env`` (size, obstacles, x-agents, rewards) at the run's radius, with the run's
sensing (``controller.env.sensing_k``: a scan every k steps, blind in between, as
``sensing=periodic``; ``detect_prob``, ``position_noise`` and ``sensing_delay`` of the
sensors), each step's observation filtered by the runner's own
:class:`~sabench.runner.scan.ScanFilter`. ``conf/controller/recurrent_ppo.yaml`` reads the
sensor keys from the run's (``env.detect_prob``, ``sensing.k``...), so a regime's run asks for
the model trained in that regime. The model's key holds every one of these settings and the
radius: one model per radius and world.

Many o-agents (``env.n_oagents > 1``): the team runner builds one controller per o-agent
(:func:`sabench.runner.team_job.team_agents` calls :meth:`RecurrentPPOConfig.build` for each),
so each has its own LSTM state, zeroed at its reset and carried along its own steps. The model
is the one trained alone (a single o-agent among the training world's x-agents): the other
o-agents are obstacles in its window it has never been trained beside.

The LSTM state is zero at :meth:`RecurrentPPOController.reset` and carried from one
:meth:`~RecurrentPPOController.act` to the next. Inference is numpy (float32): one LSTM cell
step (PyTorch's gate order i, f, g, o) and the actor MLP (tanh, SB3's default), argmax of the
logits, the same as ``model.predict(obs, state, episode_start, deterministic=True)``
(``tests/test_recurrent_ppo.py`` checks the actions over episodes).
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
import numpy.typing as npt

from sabench.controllers.base import Briefing, Controller, FlowSettings, Percept, XAgentBelief
from sabench.controllers.ppo_team import Features
from sabench.envs.maps import NextHopField
from sabench.errors import ConfigError, ModelError
from sabench.progress import ProgressLines

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from sabench.types import Cell

Array = npt.NDArray[np.float32]

#: The sensing options it runs under: the square of the radius every step or every k steps
#: (the scan schedule is part of its training world).
SENSINGS: tuple[str, ...] = ("fixed", "periodic")


def policy_input(
    obs: Array,
    pos: Cell,
    visible: Mapping[int, Cell],
    ages: Mapping[int, int],
    radius: int,
) -> Array:
    """``obs`` with the reported cell of every late detection (age > 0) in the window set to 1.

    A detection of this step is in ``obs`` already; without ``ages`` (no sensing delay) ``obs``
    is returned as it is.
    """
    if not ages:
        return obs
    w = 2 * radius + 1
    out = obs
    for i, cell in visible.items():
        if not ages.get(i):
            continue
        dr, dc = cell[0] - pos[0], cell[1] - pos[1]
        if -radius <= dr <= radius and -radius <= dc <= radius and (dr, dc) != (0, 0):
            if out is obs:
                out = obs.copy()
            out[(dr + radius) * w + dc + radius] = 1.0
    return out


class NumpyLstmPolicy:
    """The actor of SB3-contrib's ``MlpLstmPolicy`` in numpy: an LSTM cell, then the actor MLP.

    ``h, c = LSTM(x, (h, c))``; ``logits = W_a tanh(... tanh(W_1 h + b_1) ...) + b_a``; the
    action is ``argmax(logits)`` (the deterministic action of a categorical policy).

    Args:
        w_ih, w_hh, b: The LSTM's input and hidden weights ``(4H, in)``, ``(4H, H)`` and the
            sum of its two biases ``(4H,)``, gates in PyTorch's order (i, f, g, o).
        layers: The actor MLP's (weight, bias) pairs, the action head last.
    """

    def __init__(
        self, w_ih: Array, w_hh: Array, b: Array, layers: list[tuple[Array, Array]]
    ) -> None:
        self.w_ih = np.ascontiguousarray(w_ih.T)
        self.w_hh = np.ascontiguousarray(w_hh.T)
        self.b = b
        self.hidden = int(w_hh.shape[1])
        self.obs_dim = int(w_ih.shape[1])
        self.layers = [(np.ascontiguousarray(w.T), bb) for w, bb in layers]
        #: Actions: 4, or 5 for a model trained with the stay action.
        self.n_actions = int(layers[-1][0].shape[0])

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> NumpyLstmPolicy:
        """From the actor's part of the policy's state dict (``lstm_actor.*``,
        ``mlp_extractor.policy_net.*``, ``action_net.*``)."""

        def arr(key: str) -> Array:
            if key not in state:
                raise ModelError(f"the state dict has no {key!r}: not an MlpLstmPolicy actor")
            return state[key].detach().cpu().numpy().astype(np.float32)

        if "lstm_actor.weight_ih_l1" in state:
            raise ModelError("an LSTM of more than one layer is not supported (n_lstm_layers=1)")
        names = sorted(
            {
                k.rsplit(".", 1)[0]
                for k in state
                if k.startswith("mlp_extractor.policy_net.") and k.endswith(".weight")
            },
            key=lambda s: int(s.rsplit(".", 1)[1]),
        )
        layers = [(arr(f"{n}.weight"), arr(f"{n}.bias")) for n in names]
        layers.append((arr("action_net.weight"), arr("action_net.bias")))
        return cls(
            arr("lstm_actor.weight_ih_l0"),
            arr("lstm_actor.weight_hh_l0"),
            arr("lstm_actor.bias_ih_l0") + arr("lstm_actor.bias_hh_l0"),
            layers,
        )

    def zero_state(self) -> tuple[Array, Array]:
        """``(h, c)`` of an episode's start."""
        return np.zeros(self.hidden, np.float32), np.zeros(self.hidden, np.float32)

    def step(self, x: Array, h: Array, c: Array) -> tuple[Array, Array, Array]:
        """One step: the logits and the new ``(h, c)``."""
        gates = x @ self.w_ih + h @ self.w_hh + self.b
        n = self.hidden
        i = 1.0 / (1.0 + np.exp(-gates[:n]))
        f = 1.0 / (1.0 + np.exp(-gates[n : 2 * n]))
        g = np.tanh(gates[2 * n : 3 * n])
        o = 1.0 / (1.0 + np.exp(-gates[3 * n :]))
        c = f * c + i * g
        h = o * np.tanh(c)
        z = h
        last = len(self.layers) - 1
        for k, (w, b) in enumerate(self.layers):
            z = z @ w + b
            if k < last:
                z = np.tanh(z)
        return z, h, c

    def nbytes(self) -> int:
        """Bytes of the weights."""
        mats = [self.w_ih, self.w_hh, self.b, *(a for wb in self.layers for a in wb)]
        return int(sum(a.nbytes for a in mats))


class RecurrentPPOController(Controller):
    """The trained LSTM policy's deterministic action every step, its memory carried along.

    Args:
        net: The policy.
        radius: The run's observation radius.
        features: The input's parts after the observation (None: the observation alone).
    """

    name = "recurrent_ppo"
    every_step = True

    def __init__(self, net: NumpyLstmPolicy, radius: int, features: Features | None = None) -> None:
        self.net = net
        self.radius = radius
        self.features = features or Features(radius, False, False)
        self.h, self.c = net.zero_state()
        self._path: NextHopField | None = None
        self._goal = -1
        self._size = 0
        self._previous: Array | None = None

    def reset(self, briefing: Briefing, path: NextHopField) -> None:
        """Zero the LSTM's state, keep the shortest-path field (the planned move), forget the
        previous window."""
        self.h, self.c = self.net.zero_state()
        self._path = path
        self._previous = None
        if briefing is not None:
            self._size = briefing.size
            self._goal = briefing.goal[0] * briefing.size + briefing.goal[1]

    def act(self, percept: Percept, beliefs: Sequence[XAgentBelief]) -> int:
        """argmax of the policy's logits on this step's input (:func:`policy_input`, then
        :class:`~sabench.controllers.ppo_team.Features`)."""
        obs = policy_input(percept.obs, percept.pos, percept.visible, percept.ages, self.radius)
        planned = None
        if self.features.planned_move and self._path is not None:
            cell = percept.pos[0] * self._size + percept.pos[1]
            planned = None if cell == self._goal else self._path.next_action(cell)
        x = self.features.of(obs, self._previous, planned)
        self._previous = obs
        logits, self.h, self.c = self.net.step(x, self.h, self.c)
        return int(np.argmax(logits))

    def memory_bytes(self) -> int:
        """Bytes of the weights and of the LSTM's state."""
        return self.net.nbytes() + int(self.h.nbytes + self.c.nbytes)


class SensedWorldEnv(gym.Env[Array, np.int64]):
    """The grid world as the policy sees it in a run: the runner's sensing applied to each step.

    Each step the window paid for (the square of the radius, at every ``sensing_k``-th step
    only) filters the env's detections through :class:`~sabench.runner.scan.ScanFilter`, as the
    runner does, and the policy gets :func:`policy_input` of the result, then ``features``
    (:class:`~sabench.controllers.ppo_team.Features`: the planned move from the env's
    shortest-path field, the one a run hands the controller at reset, and the previous window),
    as :class:`RecurrentPPOController` builds it. Rewards and episode ends are the env's
    (:class:`~sabench.envs.grid.GridWorldEnv`).

    Args:
        env_kwargs: Keyword arguments of :class:`~sabench.envs.grid.GridWorldEnv`.
        sensing_k: Steps between two scans (1: every step).
        features: The input's parts after the observation (None: the observation alone).
    """

    metadata = {"render_modes": []}  # noqa: RUF012

    def __init__(
        self, env_kwargs: dict[str, Any], sensing_k: int = 1, features: Features | None = None
    ) -> None:
        from gymnasium import spaces

        from sabench.envs import GridWorldEnv
        from sabench.sensing import FixedSensing
        from sabench.sensing.policies import PeriodicSensing

        self.env = GridWorldEnv(**env_kwargs)
        r = self.env.radius
        self.features = features or Features(r, False, False)
        self.observation_space = spaces.Box(-1.0, 1.0, (self.features.dim,), np.float32)
        self.action_space = self.env.action_space
        self._previous: Array | None = None
        self.sensing = FixedSensing(r) if sensing_k == 1 else PeriodicSensing(r, sensing_k)
        self._scan: Any = None
        self._t = 0
        self._obs: Array | None = None

    def _input(self, obs: Array) -> Array:
        from sabench.runner.scan import ScanFilter

        env = self.env
        if self._t == 0:
            self._scan = ScanFilter(env)
        pos = env.agent_pos
        window = self.sensing.window(self._t, pos, 0, [], None).within(env.radius)
        visible, ages, obs = self._scan.deliver(self._t, pos, window, obs)
        obs = policy_input(obs, pos, visible, ages, env.radius)
        if self._t == 0:
            self._previous = None
        planned = None
        if self.features.planned_move and pos != env.goal:
            planned = env.goal_field.next_action(pos[0] * env.size + pos[1])
        x = self.features.of(obs, self._previous, planned)
        self._previous = obs
        return x

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Array, dict[str, Any]]:
        super().reset(seed=seed)
        obs, info = self.env.reset(seed=None if seed is None else int(seed))
        self._t = 0
        self.sensing.reset()
        return self._input(obs), info

    def step(self, action: Any) -> tuple[Array, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._t += 1
        return self._input(obs), float(reward), terminated, truncated, info


@dataclass
class RecurrentPPOTraining:
    """sb3-contrib RecurrentPPO hyper-parameters (SB3's names)."""

    #: Env steps of training (over all parallel envs).
    total_timesteps: int = 300000
    #: Parallel envs (DummyVecEnv, one process).
    n_envs: int = 16
    #: Steps per env per rollout.
    n_steps: int = 64
    #: Minibatch size (sequences are cut from it).
    batch_size: int = 256
    #: Epochs per rollout.
    n_epochs: int = 4
    #: Adam learning rate.
    learning_rate: float = 0.0003
    #: Discount per step.
    gamma: float = 0.95
    #: GAE lambda.
    gae_lambda: float = 0.95
    #: PPO clip range.
    clip_range: float = 0.2
    #: Entropy bonus.
    ent_coef: float = 0.01
    #: Value loss weight.
    vf_coef: float = 0.5
    #: Gradient clipping.
    max_grad_norm: float = 0.5
    #: Evaluate every this many env steps (over all envs; SB3 EvalCallback).
    eval_freq: int = 20000
    #: Episodes per evaluation.
    eval_episodes: int = 50


@dataclass
class RecurrentPPOWorld:
    """The world the policy is trained in (its radius is the run's).

    The sensor keys follow the run's by default (``conf/controller/recurrent_ppo.yaml`` reads
    them from ``env.*`` and ``sensing.k``).
    """

    #: Grid side of training (d_rel is scaled by size, the window is not).
    size: int = 15
    #: Obstacle density.
    obstacle_density: float = 0.1
    #: Number of x-agents.
    n_xagents: int = 1
    #: x-agent epsilon.
    epsilon: float = 0.1
    #: x-agent behaviour.
    xagent_policy: str = "epsilon_shortest"
    #: Probability that a visible x-agent is detected at a scanned step.
    detect_prob: float = 1.0
    #: Probability that a detection is reported in a random free neighbour.
    position_noise: float = 0.0
    #: Steps by which detections arrive late.
    sensing_delay: int = 0
    #: Steps between two scans (1: every step; k: ``sensing=periodic`` with that k).
    sensing_k: int = 1
    #: Reward per step of shortest-path distance gained.
    reward_progress: float = 1.0
    #: Cost of every step.
    reward_step: float = 0.1
    #: Cost of every collision (the DQN's 20, twice the game controller's chi).
    reward_collision: float = 20.0
    #: Bonus for reaching the goal.
    reward_goal: float = 10.0

    def env_kwargs(self, radius: int, stay_action: bool = False) -> dict[str, Any]:
        """Keyword arguments of :class:`~sabench.envs.grid.GridWorldEnv` at ``radius``."""
        kw = {k: v for k, v in asdict(self).items() if k != "sensing_k"}
        return {"radius": radius, **kw, "stay_action": stay_action}


@dataclass
class RecurrentPPOConfig:
    """Schema of ``conf/controller/recurrent_ppo.yaml``."""

    #: Registry key.
    name: str = "recurrent_ppo"
    #: Seed of the model (SB3 seed=), of its training worlds and of its evaluation worlds.
    train_seed: int = 0
    #: Units of the LSTM (one layer; the critic has its own LSTM of the same size).
    lstm_hidden_size: int = 64
    #: Hidden layers of the actor and of the critic after the LSTM (tanh).
    net_arch: list[int] = field(default_factory=lambda: [64])
    #: Add the input's window of the step before (ppo_team's ``previous_window``).
    previous_window: bool = False
    #: Add the one-hot of the shortest path's next move on the static map (ppo_team's).
    planned_move: bool = True
    #: Training world.
    env: RecurrentPPOWorld = field(default_factory=RecurrentPPOWorld)
    #: SB3 hyper-parameters.
    train: RecurrentPPOTraining = field(default_factory=RecurrentPPOTraining)
    #: Extra folder searched first for the model (then baselines/models, outputs/models).
    model_dir: str | None = None
    #: Train the model when no file has its key (false: refuse instead).
    train_if_missing: bool = True

    def validate(self) -> None:
        """Check ranges.

        Raises:
            ConfigError: naming the key, the value and the rule.
        """
        from sabench.envs.grid import check_env_args, check_sensor_args
        from sabench.estimators.settings import check_int, check_positive

        check_int("controller.train_seed", self.train_seed, 0)
        check_int("controller.lstm_hidden_size", self.lstm_hidden_size, 1)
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
            check_sensor_args(e.detect_prob, e.position_noise, e.sensing_delay)
        except ConfigError as err:
            message = str(err)
            for key in (
                "size",
                "obstacle_density",
                "n_xagents",
                "epsilon",
                "xagent_policy",
                "detect_prob",
                "position_noise",
                "sensing_delay",
            ):
                message = message.replace(f"'{key}'", f"'controller.env.{key}'")
            raise ConfigError(message) from None
        check_int("controller.env.sensing_k", e.sensing_k, 1)
        for key in ("reward_progress", "reward_step", "reward_collision", "reward_goal"):
            if not math.isfinite(getattr(e, key)):
                raise ConfigError(f"'controller.env.{key}' must be finite (got {getattr(e, key)})")
        t = self.train
        for key in ("total_timesteps", "n_envs", "n_steps", "n_epochs", "eval_freq"):
            check_int(f"controller.train.{key}", getattr(t, key), 1)
        check_int("controller.train.eval_episodes", t.eval_episodes, 1)
        check_int("controller.train.batch_size", t.batch_size, 2)
        for key in ("learning_rate", "clip_range", "max_grad_norm"):
            check_positive(f"controller.train.{key}", getattr(t, key))
        for key in ("gamma", "gae_lambda"):
            value = getattr(t, key)
            if isinstance(value, bool) or not 0 < value <= 1:
                raise ConfigError(f"'controller.train.{key}' must be in (0, 1] (got {value!r})")
        for key in ("ent_coef", "vf_coef"):
            value = getattr(t, key)
            if isinstance(value, bool) or not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"'controller.train.{key}' must be >= 0 (got {value!r})")

    def check_run(self, cfg: Any) -> None:
        """Refuse a run it cannot be part of, before any work (``cfg``: the run's RunConfig).

        Raises:
            ConfigError: with ``estimator`` other than none (it has no estimator: its memory is
                its own) or a sensing option other than :data:`SENSINGS`. Many o-agents are
                allowed: each gets a controller and an LSTM state of its own.
        """
        if cfg.estimator.name != "none":
            raise ConfigError(
                f"'estimator={cfg.estimator.name}': controller=recurrent_ppo decides from its own "
                "observations and memory, with no estimator; set estimator=none"
            )
        if cfg.sensing.name not in SENSINGS:
            raise ConfigError(
                f"'sensing={cfg.sensing.name}': controller=recurrent_ppo is trained under "
                f"{' or '.join(SENSINGS)} sensing only (its scan schedule is part of its world)"
            )

    def spec(self, radius: int, flow: FlowSettings | None = None) -> dict[str, Any]:
        """Everything that changes the model for ``radius`` (its key is a hash of it)."""
        spec: dict[str, Any] = {
            "radius": radius,
            "train_seed": self.train_seed,
            "lstm_hidden_size": self.lstm_hidden_size,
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

        return models.model_path("recurrent_ppo", self.spec(radius, flow), self.model_dir, out)

    def train_model(
        self,
        radius: int,
        out: Path,
        force: bool = False,
        progress: bool = True,
        flow: FlowSettings | None = None,
    ) -> Path:
        """Train the model of ``radius`` into ``out`` unless a valid one is there."""
        _refuse_estimator(flow)
        path = self.model_path(radius, flow, out)
        if path.exists() and not force:
            load_policy(self, radius, path, flow)
            return path
        train_recurrent_ppo(self, radius, path, progress=progress, flow=flow)
        return path

    def build(self, radius: int, flow: FlowSettings | None = None) -> RecurrentPPOController:
        """A :class:`RecurrentPPOController` with the model of ``radius``, trained first if
        missing.

        Raises:
            ConfigError: if ``flow`` runs an estimator.
            ModelError: if the model is corrupted, of another shape or config, or missing while
                ``train_if_missing`` is false.
        """
        _refuse_estimator(flow)
        path = self.model_path(radius, flow)
        if not path.exists() and not path.with_suffix(".json").exists():
            if not self.train_if_missing:
                raise ModelError(
                    f"no RecurrentPPO model for radius {radius} ({path.name}); run `python -m "
                    f"sabench.train controller=recurrent_ppo estimator=none radius={radius}` with "
                    "the run's regime keys, or set controller.train_if_missing=true"
                )
            print(
                f"sabench: no RecurrentPPO model for radius {radius} ({path.stem}): training it "
                f"now ({self.train.total_timesteps} steps, minutes) into {path.parent}",
                file=sys.stderr,
                flush=True,
            )
            train_recurrent_ppo(self, radius, path, flow=flow)
        net = load_policy(self, radius, path, flow)
        return RecurrentPPOController(net, radius, self.features(radius))

    def features(self, radius: int) -> Features:
        """The input's parts at ``radius`` (the training env's and the controller's)."""
        return Features(radius, self.previous_window, self.planned_move)


def _refuse_estimator(flow: FlowSettings | None) -> None:
    if flow is not None and flow.active:
        raise ConfigError(
            f"'estimator={flow.estimator.name}': controller=recurrent_ppo runs with no "
            "estimator; set estimator=none"
        )


def load_policy(
    cfg: RecurrentPPOConfig, radius: int, path: Path, flow: FlowSettings | None = None
) -> NumpyLstmPolicy:
    """The policy at ``path`` after the store's checks and a shape check.

    Raises:
        ModelError: on any mismatch.
    """
    from sabench import models

    state, sidecar = models.load(path, "recurrent_ppo", cfg.spec(radius, flow))
    net = NumpyLstmPolicy.from_state(state)
    want = cfg.features(radius).dim
    if net.obs_dim != want or sidecar.get("obs_dim") != want:
        raise ModelError(
            f"{path}: observation size {net.obs_dim} does not fit radius {radius} (needs {want})"
        )
    stay = flow is not None and flow.stay_action
    if net.n_actions != (5 if stay else 4):
        raise ModelError(
            f"{path}: {net.n_actions} actions, but env.stay_action={str(stay).lower()} needs "
            f"{5 if stay else 4}"
        )
    return net


#: The policy's state-dict entries the controller needs (the actor: LSTM, MLP, action head).
ACTOR_PREFIXES: tuple[str, ...] = ("lstm_actor.", "mlp_extractor.policy_net.", "action_net.")


def make_model(cfg: RecurrentPPOConfig, radius: int, flow: FlowSettings | None = None) -> Any:
    """An untrained sb3-contrib RecurrentPPO on the training world (its envs seeded)."""
    from sb3_contrib import RecurrentPPO
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    e, t = cfg.env, cfg.train
    stay = flow is not None and flow.stay_action
    kwargs = e.env_kwargs(radius, stay)

    features = cfg.features(radius)

    def one() -> gym.Env[Any, Any]:
        return Monitor(SensedWorldEnv(kwargs, e.sensing_k, features), info_keywords=())

    env = DummyVecEnv([one for _ in range(t.n_envs)])
    return RecurrentPPO(
        "MlpLstmPolicy",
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
        policy_kwargs={
            "lstm_hidden_size": cfg.lstm_hidden_size,
            "n_lstm_layers": 1,
            "net_arch": {"pi": list(cfg.net_arch), "vf": list(cfg.net_arch)},
        },
        seed=cfg.train_seed,
        device="cpu",
        verbose=0,
    )


def train_recurrent_ppo(
    cfg: RecurrentPPOConfig,
    radius: int,
    path: Path | None,
    progress: bool = True,
    flow: FlowSettings | None = None,
) -> Any:
    """Train RecurrentPPO for ``radius`` and save its actor at ``path``.

    The evaluation env of SB3's ``EvalCallback`` is seeded from ``train_seed`` (a stream of its
    own), so the learning curve in the sidecar repeats. The sidecar also holds the training
    episodes' mean reward per rollout and the wall time of training.

    Returns:
        The SB3 model.
    """
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EvalCallback
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from sabench import models

    t = cfg.train
    started = time.perf_counter()
    model = make_model(cfg, radius, flow)
    stay = flow is not None and flow.stay_action
    kwargs = cfg.env.env_kwargs(radius, stay)
    features = cfg.features(radius)
    eval_env = DummyVecEnv([lambda: Monitor(SensedWorldEnv(kwargs, cfg.env.sensing_k, features))])
    eval_env.seed(int(np.random.SeedSequence([cfg.train_seed, 1]).generate_state(1)[0]))
    rollouts: list[dict[str, float]] = []
    lines = ProgressLines(
        f"train recurrent_ppo radius {radius}", t.total_timesteps, "steps", progress
    )

    class _Record(BaseCallback):
        """Each rollout's mean training-episode reward and collisions; progress lines."""

        def _on_step(self) -> bool:
            lines.update(self.num_timesteps)
            return True

        def _on_rollout_end(self) -> None:
            buf = self.model.ep_info_buffer
            if buf:
                rollouts.append(
                    {
                        "timesteps": int(self.num_timesteps),
                        "mean_reward": float(np.mean([ep["r"] for ep in buf])),
                        "mean_length": float(np.mean([ep["l"] for ep in buf])),
                    }
                )

    with tempfile.TemporaryDirectory() as log_dir:
        callback = EvalCallback(
            eval_env,
            n_eval_episodes=t.eval_episodes,
            eval_freq=max(t.eval_freq // t.n_envs, 1),
            log_path=log_dir,
            deterministic=True,
            verbose=0,
        )
        model.learn(
            total_timesteps=t.total_timesteps,
            callback=CallbackList([callback, _Record()]),
            progress_bar=False,
        )
        best = max((float(np.mean(r)) for r in callback.evaluations_results), default=None)
        lines.close(
            int(model.num_timesteps),
            f"best evaluation reward {best:.2f}" if best is not None else "",
        )
    wall = time.perf_counter() - started
    curve = [
        {"timesteps": int(step), "mean_reward": float(np.mean(r))}
        for step, r in zip(
            callback.evaluations_timesteps, callback.evaluations_results, strict=True
        )
    ]
    if path is not None:
        state = {
            k: v.detach().cpu().clone()
            for k, v in model.policy.state_dict().items()
            if k.startswith(ACTOR_PREFIXES)
        }
        models.save(
            path,
            state,
            "recurrent_ppo",
            cfg.spec(radius, flow),
            {
                "obs_dim": features.dim,
                "training": {
                    "eval_curve": curve,
                    "rollout_curve": rollouts,
                    "timesteps": int(model.num_timesteps),
                    "wall_s": round(wall, 1),
                },
            },
        )
    return model
