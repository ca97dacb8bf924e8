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
    1 where a wall, an obstacle or an agent it sees is, then its goal offset / size); the
    actions ``Discrete(4)`` (``Discrete(5)`` with ``env.stay_action``). In a run the controller is
    handed every step (:attr:`~sabench.controllers.base.Controller.every_step`), the
    shortest-path branch's too: it never leaves the decision to the flow. It uses no belief, so
    it runs with ``estimator=none`` only (:meth:`PPOTeamConfig.check_estimator`, before any
    job). What ``sensing`` and ``perception=shared`` change of the window it sees as it is.

Rewards:
    The training world's rewards (``controller.env.reward_*``), the single-agent env's per
    o-agent: progress toward the goal, a step cost, ``-reward_collision`` per collision (an
    o-agent meeting an x-agent or another o-agent, a wall or an obstacle) and a goal bonus.

Model:
    One per observation radius and training setting: its key is a hash of ``train_seed``,
    ``net_arch``, ``env``, ``train`` and the radius (and ``stay_action`` when true), saved as a
    ``.pt`` state dict of the whole SB3 policy with a JSON sidecar (:mod:`sabench.models`) that
    holds the evaluation curve and the wall time of training. Found in ``model_dir``,
    ``baselines/models``, then ``outputs/models``; trained on demand when missing.

Cost:
    Inference is on the hot path of every sweep, so the actor's weights are multiplied out in
    numpy (:class:`NumpyPolicy`: tanh layers, then the action logits, argmax: SB3's
    ``predict(obs, deterministic=True)``); ``tests/test_ppo_team.py`` checks the actions equal
    SB3's. Training is single-process (``num_cpus=0``) with the run's ``torch_threads``, so it
    repeats exactly from ``train_seed``.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from sabench.controllers.base import Briefing, Controller, FlowSettings, Percept, XAgentBelief
from sabench.envs.maps import NextHopField
from sabench.errors import ConfigError, ModelError
from sabench.progress import ProgressLines

#: Hidden layers of the actor and of the critic (each its own).
NET_ARCH: tuple[int, ...] = (128, 128)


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

    def __init__(self, net: NumpyPolicy, radius: int) -> None:
        self.net = net
        self.radius = radius

    def reset(self, briefing: Briefing, path: NextHopField) -> None:
        """Nothing to plan: the policy decides from the observation alone."""

    def act(self, percept: Percept, beliefs: Sequence[XAgentBelief]) -> int:
        """argmax of the actor's logits on ``percept.obs`` (``beliefs`` is always empty)."""
        return self.net.act(percept.obs)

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
    #: Bonus for reaching the goal.
    reward_goal: float = 10.0


@dataclass
class PPOTeamTraining:
    """SB3 PPO hyper-parameters (SB3's names) and the evaluation during training."""

    #: Agent-steps of training (every o-agent slot of every world copy counts one per step).
    total_timesteps: int = 4000000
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
    eval_freq: int = 200000
    #: Team episodes per evaluation.
    eval_episodes: int = 50


@dataclass
class PPOTeamConfig:
    """Schema of ``conf/controller/ppo_team.yaml``."""

    #: Registry key.
    name: str = "ppo_team"
    #: Seed of the model (SB3 seed=), of its training worlds and of its evaluation worlds.
    train_seed: int = 0
    #: Hidden layers of the actor and of the critic.
    net_arch: list[int] = field(default_factory=lambda: list(NET_ARCH))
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

        key = models.model_key("ppo_team", self.spec(radius, flow))
        if out is not None:
            return Path(out) / f"{key}.pt"
        found = models.find(key, models.search_dirs(self.model_dir))
        return found if found is not None else models.TRAINED_MODELS / f"{key}.pt"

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
        return PPOTeamController(load_policy(self, radius, path, flow), radius)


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
    want = (2 * radius + 1) ** 2 + 2
    if net.obs_dim != want or sidecar.get("obs_dim") != want:
        raise ModelError(
            f"{path}: observation size {net.obs_dim} does not fit radius {radius} (needs {want})"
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


def team_vec_env(kwargs: dict[str, Any], n_envs: int) -> Any:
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

    env = ss.black_death_v3(GridWorldParallelEnv(**kwargs))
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
    net: NumpyPolicy, kwargs: dict[str, Any], episodes: int, seed: int
) -> dict[str, float]:
    """Team episodes of the training world with ``net``'s deterministic actions.

    Episode ``i`` is seeded from ``(seed, i)``.

    Returns:
        ``csr`` (share of episodes where every o-agent arrived), ``isr`` (share of o-agents that
        arrived), ``collisions`` per o-agent per episode (every kind), ``steps`` (mean episode
        length) and ``mean_reward`` (the mean o-agent's return).
    """
    from sabench.envs.team import TeamGridWorld

    world = TeamGridWorld(**kwargs)
    m = world.n_oagents
    arrived_all = arrived = collisions = steps = 0
    reward = 0.0
    for i in range(episodes):
        world.reset(int(np.random.SeedSequence([seed, i]).generate_state(1)[0]))
        while True:
            obs, _ = world.observe()
            on = world.active
            acts: list[int | None] = [net.act(obs[k]) if on[k] else None for k in range(m)]
            rewards, hits, _, truncated = world.step(acts)
            reward += sum(rewards)
            collisions += sum(len(h) for h in hits)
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
    cfg: PPOTeamConfig, kwargs: dict[str, Any], lines: ProgressLines, curve: list[dict[str, Any]]
) -> Any:
    """An SB3 callback: progress lines, and every ``eval_freq`` agent-steps an evaluation of
    the current actor (:func:`evaluate`) appended to ``curve``."""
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
            row = evaluate(net, kwargs, t.eval_episodes, eval_seed)
            curve.append(
                {
                    "timesteps": int(self.num_timesteps),
                    "wall_s": round(time.monotonic() - started, 1),
                    **row,
                }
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
    env = team_vec_env(kwargs, t.n_envs)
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
    lines = ProgressLines(
        f"train ppo_team radius {radius}", t.total_timesteps, "agent-steps", progress
    )
    model.learn(
        total_timesteps=t.total_timesteps,
        callback=_callback(cfg, kwargs, lines, curve),
        progress_bar=progress and sys.stderr.isatty(),
    )
    wall = time.monotonic() - started
    last = curve[-1] if curve else {}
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
                "obs_dim": (2 * radius + 1) ** 2 + 2,
                "training": {
                    "eval_curve": curve,
                    "wall_s": round(wall, 1),
                    "timesteps": int(model.num_timesteps),
                    "torch_threads": torch.get_num_threads(),
                },
            },
        )
    return model
