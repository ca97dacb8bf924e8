"""``controller=dqn``: a stable-baselines3 DQN inside the decision flow (paper Sec. III-D, IV-A).

``MlpPolicy`` with two hidden layers of 128 (paper Sec. IV-A), one model per observation radius
and environment family (the observation size depends on the radius). The DQN decides only in the
steps where the flow hands it the decision, and it is trained the same way
(:mod:`sabench.controllers.dqn_train`): the training env runs the run's decision flow, with the
run's estimator live, plays the shortest-path branch itself and stops at each step the flow hands
over (an x-agent observed, or hidden but seen within ``trust_horizon`` steps); a DQN transition
runs from one such decision to the next, its reward the sum of the env's rewards in between (a
semi-MDP: SB3 discounts once per decision). The model's key therefore holds the flow's settings
(estimator, ``trust_horizon``, ``estimator.update_every``): a model trained for one flow is never
used in another. The env's reward is documented in :class:`~sabench.envs.grid.GridWorldEnv`:
progress toward the goal, a step cost, ``-chi`` per collision and a goal bonus.

With ``controller.env.n_oagents=m`` (default 1: the single o-agent among x-agents, the world of
every committed model before it) the DQN is trained in the world of ``m`` o-agents, as one of
them among teammates that share its network (:class:`~sabench.controllers.dqn_train.
TeamFlowTrainingEnv`); the key holds ``n_oagents``, ``oagent_conflicts`` and the estimator's
``track_oagents`` only when ``m > 1``, and ``reward_timeout`` only when it is not 0, so that the
keys of the models trained before these keys existed stay as they were.

With the stay action (``env.stay_action=true``) the DQN has five actions (4 = stay): it is
trained in a world with the fifth action, and its model's key holds ``stay_action`` (only when
true, so that the keys of the four-action models stay as they were). A model of four actions is
refused in a run with the stay action, and the other way round (:meth:`DQNConfig.check_actions`
before any job, :func:`load_qnet` at load).

In the estimating branch the DQN sees its observation with the estimator's most likely cell of
each hidden x-agent marked as occupied: it acts on the prediction.

Inference is on the hot path of every sweep, so the q-network's weights are multiplied out in
numpy (float32, same layer order as SB3's ``QNetwork``); ``tests`` check that the actions equal
``model.predict(obs, deterministic=True)``.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from sabench.controllers.base import (
    Briefing,
    Controller,
    FlowSettings,
    Percept,
    XAgentBelief,
)
from sabench.controllers.shield import RiskShield, collision_probs
from sabench.envs.maps import GridMap, NextHopField
from sabench.errors import ConfigError, ModelError
from sabench.types import oagent_moves

#: The paper's network: two hidden layers of 128 (Sec. IV-A).
NET_ARCH: tuple[int, ...] = (128, 128)


class NumpyQNet:
    """SB3's q-network as numpy matrices: ``argmax(W3 relu(W2 relu(W1 x + b1) + b2) + b3)``."""

    def __init__(
        self, layers: list[tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]]
    ) -> None:
        self.layers = [(np.ascontiguousarray(w.T), b) for w, b in layers]
        self.obs_dim = int(layers[0][0].shape[1])
        #: Actions: 4, or 5 for a model trained with the stay action.
        self.n_actions = int(layers[-1][0].shape[0])

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> NumpyQNet:
        """From a q-network state dict (``q_net.0.weight``, ``q_net.0.bias``, ...)."""
        names = sorted(
            {k.rsplit(".", 1)[0] for k in state if k.startswith("q_net.")},
            key=lambda s: int(s.split(".")[1]),
        )
        layers = [
            (
                state[f"{n}.weight"].detach().cpu().numpy().astype(np.float32),
                state[f"{n}.bias"].detach().cpu().numpy().astype(np.float32),
            )
            for n in names
        ]
        return cls(layers)

    def q_values(self, obs: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        """Q-values ``(n_actions,)`` of one observation (4, or 5 with stay)."""
        x = obs
        last = len(self.layers) - 1
        for i, (w, b) in enumerate(self.layers):
            x = x @ w + b
            if i < last:
                np.maximum(x, 0.0, out=x)
        return x

    def act(self, obs: npt.NDArray[np.float32]) -> int:
        """The greedy action."""
        return int(np.argmax(self.q_values(obs)))

    def nbytes(self) -> int:
        """Bytes of the weights."""
        return int(sum(w.nbytes + b.nbytes for w, b in self.layers))


def mark_beliefs(
    obs: npt.NDArray[np.float32],
    pos: tuple[int, int],
    radius: int,
    beliefs: Sequence[XAgentBelief],
    region: bool = False,
) -> npt.NDArray[np.float32]:
    """``obs`` with the most likely cell of each estimated x-agent set to 1 in the window.

    With ``region`` (``controller.belief=region``: the beliefs hold calibrated regions), every
    cell of each estimated x-agent's region and of every x-agent's next-move region is set.
    """
    if not beliefs:
        return obs
    w = 2 * radius + 1
    out = obs
    for b in beliefs:
        if region:
            marks = list(b.next_cells) + ([] if b.cell is not None else list(b.cells))
        elif b.cell is not None:
            continue
        else:
            guess = b.mode()
            if guess is None:
                continue
            marks = [guess]
        for cell in marks:
            dr, dc = cell[0] - pos[0], cell[1] - pos[1]
            if -radius <= dr <= radius and -radius <= dc <= radius and (dr, dc) != (0, 0):
                if out is obs:
                    out = obs.copy()
                out[(dr + radius) * w + dc + radius] = 1.0
    return out


class DQNController(Controller):
    """Greedy actions of a trained q-network, computed in numpy.

    With ``revisit_cost`` > 0 the argmax is over ``q[a] - revisit_cost * visits(a)``, where
    ``visits(a)`` counts the decisions of this episode taken on the cell that action ``a`` leads
    to (the o-agent's own cell for a move into a wall or an obstacle, or for stay). A memoryless
    greedy policy that steps back and forth in front of an agent it fears repeats itself as long
    as the observation does; the count grows by one per pass, so the loop is left once its
    penalty outweighs the q-gap to another move. Moves to cells not yet decided on are not
    touched, and at 0 (the default) the actions are the network's.
    """

    name = "dqn"

    def __init__(
        self,
        net: NumpyQNet,
        radius: int,
        belief: str = "distribution",
        max_risk: float | None = None,
        stay_action: bool = False,
        revisit_cost: float = 0.0,
    ) -> None:
        self.net = net
        self.radius = radius
        self.stay_action = stay_action
        self.region = belief == "region"
        self.shield = RiskShield.of(max_risk)
        self.revisit_cost = float(revisit_cost)
        self._moves = oagent_moves(stay_action)
        self._visits: dict[tuple[int, int], int] = {}
        self._world: GridMap | None = None
        self._path: NextHopField | None = None

    def reset(self, briefing: Briefing, path: NextHopField) -> None:
        """Nothing to plan: the network decides from the observation (the map and the path are
        kept for the risk budget's moves and the revisit counts)."""
        self._world, self._path = briefing.map, path
        self._visits = {}
        if self.shield is not None:
            self.shield.reset()

    def _q(self, obs: npt.NDArray[np.float32], pos: tuple[int, int]) -> npt.NDArray[np.float32]:
        """The q-values, less ``revisit_cost`` per earlier decision on each move's cell."""
        q = self.net.q_values(obs)
        visits = self._visits
        visits[pos] = visits.get(pos, 0) + 1
        world = self._world
        if world is None:
            raise RuntimeError("reset() the controller before act()")
        size, blocked = world.size, world.blocked
        r, c = pos
        q = q.copy()
        for a, (dr, dc) in enumerate(self._moves):
            nr, nc = r + dr, c + dc
            inside = 0 <= nr < size and 0 <= nc < size
            cell = (nr, nc) if inside and not blocked[(nr + 1) * (size + 2) + nc + 1] else pos
            q[a] -= self.revisit_cost * visits.get(cell, 0)
        return q

    def act(self, percept: Percept, beliefs: Sequence[XAgentBelief]) -> int:
        """argmax of the q-values of the (belief-marked) observation (less the revisit cost),
        over the moves within the risk budget when there is one."""
        obs = mark_beliefs(percept.obs, percept.pos, self.radius, beliefs, self.region)
        revisits = self.revisit_cost > 0
        if self.shield is None or not beliefs:
            if not revisits:
                return self.net.act(obs)
            return int(np.argmax(self._q(obs, percept.pos)))
        world, path = self._world, self._path
        if world is None or path is None:
            raise RuntimeError("reset() the controller before act()")
        planned = path.next_action(percept.pos[0] * world.size + percept.pos[1])
        risks = collision_probs(world, percept.pos, beliefs, self.stay_action)
        allowed = self.shield.allowed(risks, planned)
        q = self._q(obs, percept.pos) if revisits else self.net.q_values(obs)
        return max(allowed, key=lambda a: (q[a], -a))

    @property
    def forced_steps(self) -> int:
        """Steps of this episode at which every move exceeded the risk budget."""
        return 0 if self.shield is None else self.shield.forced_steps

    def memory_bytes(self) -> int:
        """Bytes of the q-network's weights (and of the shield of a risk budget, and the revisit
        counts). The map and the plan kept at reset are borrowed (the world's and the flow's)."""
        shield = 0 if self.shield is None else self.shield.memory_bytes()
        visits = sys.getsizeof(self._visits) if self.revisit_cost > 0 else 0
        return self.net.nbytes() + shield + visits


@dataclass
class DQNTraining:
    """SB3 DQN hyper-parameters (SB3's names)."""

    #: Environment steps of training (decisions of the DQN, not env steps).
    total_timesteps: int = 100000
    #: Adam learning rate.
    learning_rate: float = 0.0005
    #: Replay buffer size.
    buffer_size: int = 50000
    #: Transitions collected before learning starts.
    learning_starts: int = 1000
    #: Minibatch size.
    batch_size: int = 64
    #: Discount per decision.
    gamma: float = 0.95
    #: Gradient step every train_freq decisions.
    train_freq: int = 4
    #: Target network update interval (decisions).
    target_update_interval: int = 1000
    #: Fraction of training over which epsilon decays.
    exploration_fraction: float = 0.3
    #: Final exploration epsilon.
    exploration_final_eps: float = 0.05
    #: Evaluate every this many decisions (SB3 EvalCallback).
    eval_freq: int = 5000
    #: Episodes per evaluation.
    eval_episodes: int = 20


@dataclass
class DQNEnvFamily:
    """The world the DQN is trained in (its observation size comes from the run's radius)."""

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
    #: Reward per step of shortest-path distance gained.
    reward_progress: float = 1.0
    #: Cost of every step.
    reward_step: float = 0.1
    #: Cost of every collision. 20, twice the game controller's chi: trained inside the flow with
    #: the GRU live, 10 left the DQN colliding as often as the shortest path at size 15, r 3
    #: (0.072 against 0.066 per episode, seed 0); 20 gave 0.046 and 0.048 on seeds 0 and 1.
    reward_collision: float = 20.0
    #: Bonus for reaching the goal.
    reward_goal: float = 10.0
    #: o-agents of the training world: 1, the single o-agent among x-agents; m > 1, the DQN is
    #: one of m o-agents whose teammates decide with the network being trained
    #: (sabench.controllers.dqn_train). In the key only when not 1.
    n_oagents: int = 1
    #: When two o-agents of the training world collide (sabench.envs.meetings): meet or
    #: every_step; a meeting costs reward_collision. In the key only with n_oagents > 1.
    oagent_conflicts: str = "meet"
    #: Cost of reaching the step limit without arriving, which then ends the episode as a
    #: failure (no bootstrap); 0: a plain time limit. In the key only when not 0.
    reward_timeout: float = 0.0


#: ``controller.env`` keys added after models were committed, with the values that leave a
#: model's key as it was (they are left out of :meth:`DQNConfig.spec` at these values).
KEY_DEFAULTS: dict[str, Any] = {"n_oagents": 1, "oagent_conflicts": "meet", "reward_timeout": 0.0}


@dataclass
class DQNConfig:
    """Schema of ``conf/controller/dqn.yaml``."""

    #: Registry key.
    name: str = "dqn"
    #: Seed of the model (SB3 seed=) and of its training worlds.
    train_seed: int = 0
    #: Hidden layers of the q-network (paper: two of 128).
    net_arch: list[int] = field(default_factory=lambda: list(NET_ARCH))
    #: Training environment family.
    env: DQNEnvFamily = field(default_factory=DQNEnvFamily)
    #: SB3 hyper-parameters.
    train: DQNTraining = field(default_factory=DQNTraining)
    #: Extra folder searched first for the model (then baselines/models, outputs/models).
    model_dir: str | None = None
    #: Train the model when no file has its key (false: refuse instead).
    train_if_missing: bool = True
    #: A saved model's path (``.pt``): its settings win over these defaults (sabench.adopt).
    model: str | None = None
    #: What is marked in the window: the mode of each hidden x-agent's distribution, or every
    #: cell of its calibrated region (and of each x-agent's next-move region). Not part of the
    #: model's key: the model trained on the flow's marked modes is used either way.
    belief: str = "distribution"
    #: The risk budget delta (sabench.controllers.shield): the argmax over the moves within it;
    #: null: none. Not part of the model's key (a shield at decision time only).
    max_risk: float | None = None
    #: Subtracted from a move's q-value per decision of this episode already taken on the cell
    #: it leads to (DQNController): leaves the loops of a memoryless greedy policy; 0: off. Not
    #: part of the model's key (decision time only).
    revisit_cost: float = 0.0

    def validate(self) -> None:
        """Check ranges."""
        from sabench.controllers.base import check_belief
        from sabench.controllers.shield import check_max_risk
        from sabench.envs import check_env_args
        from sabench.envs.team import check_team_args
        from sabench.estimators.settings import check_int, check_positive

        check_belief(self.belief)
        check_max_risk(self.max_risk)
        rc = self.revisit_cost
        if (
            isinstance(rc, bool)
            or not isinstance(rc, int | float)
            or not (math.isfinite(rc) and rc >= 0)
        ):
            raise ConfigError(
                f"'controller.revisit_cost' must be a finite number >= 0 (0: off) (got {rc!r})"
            )
        check_int("controller.train_seed", self.train_seed, 0)
        if not self.net_arch or any(
            isinstance(n, bool) or not isinstance(n, int) or n < 1 for n in self.net_arch
        ):
            raise ConfigError(
                f"'controller.net_arch' must be a list of ints >= 1 (got {self.net_arch!r})"
            )
        e = self.env
        check_env_args(e.size, 0, e.obstacle_density, e.n_xagents, e.epsilon, None, e.xagent_policy)
        for key in ("reward_progress", "reward_step", "reward_collision", "reward_goal"):
            if not math.isfinite(getattr(e, key)):
                raise ConfigError(f"'controller.env.{key}' must be finite (got {getattr(e, key)})")
        check_team_keys(e.n_oagents, e.oagent_conflicts, e.reward_timeout)
        try:
            check_team_args(e.n_oagents, e.size, e.obstacle_density, e.n_xagents)
        except ConfigError as err:
            raise ConfigError(
                str(err).replace("'n_oagents'", "'controller.env.n_oagents'", 1)
            ) from None
        t = self.train
        for key in (
            "total_timesteps",
            "buffer_size",
            "batch_size",
            "train_freq",
            "target_update_interval",
            "eval_freq",
            "eval_episodes",
        ):
            check_int(f"controller.train.{key}", getattr(t, key), 1)
        check_int("controller.train.learning_starts", t.learning_starts, 0)
        check_positive("controller.train.learning_rate", t.learning_rate)
        if not 0 < t.gamma <= 1:
            raise ConfigError(f"'controller.train.gamma' must be in (0, 1] (got {t.gamma})")

    def spec(self, radius: int, flow: FlowSettings | None = None) -> dict[str, Any]:
        """Everything that changes the model for ``radius`` (its key is a hash of it).

        With an estimator, the flow's settings are part of it (:meth:`FlowSettings.spec`): they
        decide which steps the DQN is handed and what it sees there. Without one the spec is
        what it was before estimating steps were trained, so such models keep their keys. The
        keys of :data:`KEY_DEFAULTS` are in it only away from those values; with
        ``n_oagents > 1`` it also holds ``oagent_conflicts`` and the estimator's
        ``track_oagents`` (which agents each o-agent's estimator is handed).
        """
        env = asdict(self.env)
        team = env["n_oagents"] != 1
        for key, default in KEY_DEFAULTS.items():
            # oagent_conflicts: in the key with n_oagents > 1, at any value; with one o-agent
            # it changes nothing, so it is left out at any value.
            if key == "oagent_conflicts" and team:
                continue
            if env[key] == default or key == "oagent_conflicts":
                del env[key]
        spec: dict[str, Any] = {
            "radius": radius,
            "train_seed": self.train_seed,
            "net_arch": list(self.net_arch),
            "env": env,
            "train": asdict(self.train),
        }
        flow = flow or FlowSettings()
        flow_spec = flow.spec()
        if flow_spec is not None:
            spec["flow"] = flow_spec
        if team:
            spec["track_oagents"] = bool(getattr(flow.estimator, "track_oagents", True))
        if flow.stay_action:  # only when true: the four-action models keep their keys
            spec["stay_action"] = True
        return spec

    def check_actions(self, stay_action: bool) -> None:
        """Refuse a saved model (``controller.model``) of another action space than the run's.

        Without ``model`` the model is looked up by its key, which holds ``stay_action``, so a
        model of the other action space is never found; nothing to check.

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
                f"'env.stay_action'={str(bool(stay_action)).lower()} but the DQN model "
                f"{self.model!r} was trained with {n} actions (env.stay_action="
                f"{str(trained).lower()}); set env.stay_action={str(trained).lower()} or train a "
                f"model with env.stay_action={str(bool(stay_action)).lower()} "
                "(python -m sabench.train controller=dqn ...)"
            )

    def model_path(
        self, radius: int, flow: FlowSettings | None = None, out: Path | None = None
    ) -> Path:
        """Where the model of ``radius`` is, or would be saved (``out`` or outputs/models)."""
        from sabench import models

        return models.model_path("dqn", self.spec(radius, flow), self.model_dir, out)

    def train_model(
        self,
        radius: int,
        out: Path,
        force: bool = False,
        progress: bool = True,
        flow: FlowSettings | None = None,
    ) -> Path:
        """Train the model of ``radius`` into ``out`` unless a valid one is there."""
        from sabench.controllers.dqn_train import train_dqn

        path = self.model_path(radius, flow, out)
        if path.exists() and not force:
            load_qnet(self, radius, path, flow)
            return path
        train_dqn(self, radius, path, progress=progress, flow=flow)
        return path

    def build(self, radius: int, flow: FlowSettings | None = None) -> DQNController:
        """A :class:`DQNController` with the model of ``radius``, trained first if missing.

        Raises:
            ModelError: if the model is corrupted, of another observation shape or config, or
                missing while ``train_if_missing`` is false.
        """
        path = self.model_path(radius, flow)
        if not path.exists() and not path.with_suffix(".json").exists():
            if not self.train_if_missing:
                raise ModelError(
                    f"no DQN model for radius {radius} ({path.name}); run `python -m sabench.train "
                    f"controller=dqn radius={radius}` with the run's estimator keys, or set "
                    "controller.train_if_missing=true"
                )
            from sabench.controllers.dqn_train import train_dqn

            est = flow.estimator.name if flow is not None and flow.active else "none"
            print(
                f"sabench: no DQN model for radius {radius} with estimator={est} "
                f"({path.stem}): training it now ({self.train.total_timesteps} decisions, "
                f"minutes) into {path.parent}",
                file=sys.stderr,
                flush=True,
            )
            train_dqn(self, radius, path, flow=flow)
        stay = flow is not None and flow.stay_action
        return DQNController(
            load_qnet(self, radius, path, flow),
            radius,
            self.belief,
            self.max_risk,
            stay,
            self.revisit_cost,
        )


def check_team_keys(n_oagents: object, oagent_conflicts: object, reward_timeout: object) -> None:
    """Raise :class:`ConfigError` on a bad ``controller.env.n_oagents``, ``oagent_conflicts`` or
    ``reward_timeout`` (one line naming the key, the value and what is allowed)."""
    from sabench.envs.meetings import CONFLICTS

    if isinstance(n_oagents, bool) or not isinstance(n_oagents, int) or n_oagents < 1:
        raise ConfigError(
            f"'controller.env.n_oagents' must be an integer >= 1 (1: the single o-agent among "
            f"x-agents; m > 1: one of m o-agents) (got {n_oagents!r})"
        )
    if oagent_conflicts not in CONFLICTS:
        raise ConfigError(
            f"'controller.env.oagent_conflicts' must be one of {', '.join(CONFLICTS)} "
            f"(got {oagent_conflicts!r})"
        )
    ok = not isinstance(reward_timeout, bool) and isinstance(reward_timeout, int | float)
    if not (ok and math.isfinite(reward_timeout) and reward_timeout >= 0):  # type: ignore[arg-type]
        raise ConfigError(
            f"'controller.env.reward_timeout' must be a finite number >= 0 (0: off) "
            f"(got {reward_timeout!r})"
        )


def load_qnet(
    cfg: DQNConfig, radius: int, path: Path, flow: FlowSettings | None = None
) -> NumpyQNet:
    """The q-network at ``path`` after the store's checks and an observation-shape check.

    Raises:
        ModelError: on any mismatch.
    """
    from sabench import models

    state, sidecar = models.load(path, "dqn", cfg.spec(radius, flow))
    net = NumpyQNet.from_state(state)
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


def __getattr__(name: str) -> Any:
    """The training env and :func:`train_dqn`, from :mod:`sabench.controllers.dqn_train` (where
    they live since the training moved there; imported on first use: SB3 only when trained)."""
    if name in ("FlowTrainingEnv", "TeamFlowTrainingEnv", "train_dqn"):
        from sabench.controllers import dqn_train

        return getattr(dqn_train, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
