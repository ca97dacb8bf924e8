"""Typed schemas of the Hydra configuration and their validation.

The YAML files under ``conf/`` name these schemas in their defaults lists (``base_config``,
``base_grid``, ``base_<controller>``, ``base_<estimator>``); Hydra checks types and unknown keys
against them, and :func:`validate` checks ranges. :func:`to_run_config` is the boundary: past it
only plain dataclasses exist, no ``DictConfig`` reaches the env, torch or SB3.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf

from sabench.conformal.settings import ConformalConfig
from sabench.controllers import CONTROLLERS, ControllerConfig, FlowSettings
from sabench.errors import ConfigError
from sabench.estimators import ESTIMATORS, EstimatorConfig
from sabench.perception import PERCEPTION
from sabench.plugins import PluginConfig, plugins_of
from sabench.risk import RiskModel
from sabench.sensing import SENSING

if TYPE_CHECKING:
    # The worlds are imported where they are built or checked: a config check of the command
    # line starts before gymnasium's spaces and scipy's sparse graphs (sabench.envs.grid).
    from sabench.envs.grid import GridWorldEnv
    from sabench.envs.team import TeamGridWorld


@dataclass
class EnvConfig:
    """Schema of the ``env`` group (``conf/env/grid.yaml``): the world besides size and radius."""

    #: Fraction of cells that are static obstacles, in [0, 1).
    obstacle_density: float = 0.1
    #: Number of x-agents (0 or more).
    n_xagents: int = 1
    #: Probability that an x-agent takes a random legal move instead of its policy's move.
    epsilon: float = 0.1
    #: Step limit of an episode; null means 4 * size.
    max_steps: int | None = None
    #: x-agent behaviour, a key of sabench.envs.XAGENT_POLICIES.
    xagent_policy: str = "epsilon_shortest"
    #: Reward per step of shortest-path distance gained.
    reward_progress: float = 1.0
    #: Cost of every step.
    reward_step: float = 0.1
    #: Cost of every collision (the paper's chi).
    reward_collision: float = 10.0
    #: Bonus for reaching the goal.
    reward_goal: float = 10.0
    #: Probability that a visible x-agent is detected at a step (1: perfect sensing).
    detect_prob: float = 1.0
    #: Probability that a detection is reported in a random free neighbouring cell.
    position_noise: float = 0.0
    #: Steps by which detections arrive late.
    sensing_delay: int = 0
    #: Number of o-agents (1: the paper's single o-agent; more: sabench.envs.team).
    n_oagents: int = 1
    #: Give the o-agent a fifth action, 4 = stay in place (POGEMA's idle action); false: the
    #: paper's four moves. x-agents never stay.
    stay_action: bool = False
    #: When two o-agents collide: meet or every_step (sabench.envs.meetings).
    oagent_conflicts: str = "meet"

    def _world_keys(self, team: bool = False) -> dict[str, Any]:
        """The world's keys: all but the imperfect sensors, the team's own only for a team."""
        own = ("detect_prob", "position_noise", "sensing_delay")
        skip = own if team else (*own, "n_oagents", "oagent_conflicts")
        return {k: v for k, v in asdict(self).items() if k not in skip}

    def build_team(self, size: int, radius: int) -> TeamGridWorld:
        """The world of ``n_oagents`` o-agents (:class:`~sabench.envs.team.TeamGridWorld`)."""
        from sabench.envs.team import TeamGridWorld

        return TeamGridWorld(size=size, radius=radius, **self._world_keys(team=True))

    def build(self, size: int, radius: int) -> GridWorldEnv:
        """The environment for grid side ``size`` and observation radius ``radius``."""
        from sabench.envs.grid import GridWorldEnv

        return GridWorldEnv(
            size=size,
            radius=radius,
            detect_prob=self.detect_prob,
            position_noise=self.position_noise,
            sensing_delay=self.sensing_delay,
            **self._world_keys(),
        )


@dataclass
class HorizonSettings:
    """Schema of the ``horizon_study`` block of ``conf/config.yaml`` (used by ``task=horizon``)."""

    #: Held-out trajectories (test split of the master seed).
    episodes: int = 100
    #: Steps per trajectory; null means 4 * size.
    length: int | None = None
    #: Score the rollout in use every this many steps (1: every step). The rollout is requested
    #: at every step whatever this is; must share no factor with estimator.update_every.
    anchor_every: int = 1
    #: Observations before the first rollout request (and the first anchor).
    min_history: int = 4
    #: Gaps, drawn as the loop makes them (sabench.estimators.data.GapModel): the x-agent is
    #: sensed every scan_every steps (sensing=periodic's k), each time seen with detect_prob
    #: (env.detect_prob). With gaps the rollout is requested at the sightings and every later
    #: step is scored against the true cell, seen or not. 1 and 1.0: every step seen.
    scan_every: int = 1
    detect_prob: float = 1.0


@dataclass
class RiskConfig:
    """Schema of the ``risk`` block (docs/model.md "Risk"; paper eq. 14)."""

    #: Severity of the events hit (predicted cell right), near (within near_distance), miss.
    severities: list[float] = field(default_factory=lambda: [0.0, 0.5, 1.0])
    #: Largest Manhattan distance that counts as near.
    near_distance: int = 1
    #: R_max: the trust horizon h* is the last h with R(h') <= R_max for all h' <= h.
    threshold: float = 0.3
    #: Further thresholds the report shows h* for, so no conclusion hangs on one value.
    thresholds: list[float] = field(default_factory=lambda: [0.1, 0.2, 0.3, 0.5])
    #: In the loop, an estimate "flagged" a cell when it gave it at least this probability
    #: (the danger table says whether the cell where danger met the o-agent was flagged).
    flag_prob: float = 0.1

    def model(self, threshold: float | None = None) -> RiskModel:
        """The :class:`~sabench.risk.RiskModel` of this block."""
        return RiskModel(
            severities=tuple(float(s) for s in self.severities),
            near_distance=self.near_distance,
            threshold=self.threshold if threshold is None else threshold,
        )


#: Values of the top-level ``task`` key.
TASKS: tuple[str, ...] = ("navigate", "horizon")


@dataclass
class RunConfig:
    """Schema of ``conf/config.yaml``: one job of ``python -m sabench.run``."""

    #: navigate: episodes of the o-agent; horizon: the estimator's accuracy and risk per horizon.
    task: str = "navigate"
    #: Master seed; episode i of seed s is the same world for every controller, estimator, radius.
    seed: int = 0
    #: Episodes per job.
    episodes: int = 100
    #: Grid side L.
    size: int = 15
    #: Observation radius r (0 = blind: always the shortest path).
    radius: int = 3
    #: Steps after the last sighting during which the estimator's prediction is acted on: a
    #: non-negative integer, or "auto" (resolved per estimator from its calibration).
    trust_horizon: Any = 7
    #: Also write steps.csv with every step's branch, action and collisions.
    record_steps: bool = False
    #: torch threads of the job (set and recorded; parallel jobs must not fight over cores).
    torch_threads: int = 1
    #: Show a progress bar over episodes (only ever on a terminal).
    progress: bool = True
    #: Write episodes.csv.xz instead of episodes.csv (the committed baselines use it).
    compress: bool = False
    #: What a navigation job returns for Hydra's sweepers to minimise: an episodes.csv column
    #: averaged over the job, or a weighted sum (``collisions_agent+0.01*steps``); null: none.
    objective: str | None = None
    env: EnvConfig = field(default_factory=EnvConfig)
    horizon_study: HorizonSettings = field(default_factory=HorizonSettings)
    risk: RiskConfig = field(default_factory=RiskConfig)
    conformal: ConformalConfig = field(default_factory=ConformalConfig)
    controller: Any = MISSING
    estimator: Any = MISSING
    sensing: Any = MISSING
    perception: Any = MISSING


def register_configs() -> None:
    """Store every schema in Hydra's ConfigStore (idempotent)."""
    cs = ConfigStore.instance()
    cs.store(name="base_config", node=RunConfig)
    cs.store(group="env", name="base_grid", node=EnvConfig)
    for name, schema in CONTROLLERS.items():
        cs.store(group="controller", name=f"base_{name}", node=schema)
    for name, schema in ESTIMATORS.items():
        cs.store(group="estimator", name=f"base_{name}", node=schema)
    for name, schema in SENSING.items():
        cs.store(group="sensing", name=f"base_{name}", node=schema)
    for name, schema in PERCEPTION.items():
        cs.store(group="perception", name=f"base_{name}", node=schema)


def to_run_config(cfg: DictConfig) -> RunConfig:
    """Convert a composed config into plain dataclasses and validate it.

    Raises:
        ConfigError: on any out-of-range value.
    """
    from sabench.adopt import adopt_models, check_adopted

    # estimator.model / controller.model: the saved model's settings, written into cfg itself
    # so that the job records them.
    adopt_models(cfg, {"estimator": ESTIMATORS, "controller": CONTROLLERS})
    plain = OmegaConf.to_object(cfg)
    if not isinstance(plain, RunConfig):
        raise ConfigError(f"the config is not a RunConfig (got {type(plain).__name__})")
    plugins_of(plain)  # a YAML with _target_: the user's own class (sabench.plugins)
    validate(plain)
    check_adopted(plain, flow_settings)
    return plain


def _int(key: str, value: object, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"'{key}' must be an integer (got {value!r})")
    if value < minimum:
        raise ConfigError(f"'{key}' must be >= {minimum} (got {value})")


def validate(cfg: RunConfig) -> None:
    """Check every range of a run config; the message names the key, the value and the rule.

    Raises:
        ConfigError: on the first bad value.
    """
    from sabench.envs.grid import check_env_args, check_sensor_args, check_stay_action
    from sabench.envs.meetings import check_conflicts
    from sabench.envs.team import check_team_args

    if cfg.task not in TASKS:
        raise ConfigError(f"'task' must be one of {list(TASKS)} (got {cfg.task!r})")
    _int("seed", cfg.seed, 0)
    _int("episodes", cfg.episodes, 1)
    if cfg.trust_horizon != "auto":
        th = cfg.trust_horizon
        if isinstance(th, bool) or not isinstance(th, int) or th < 0:
            raise ConfigError(
                f"'trust_horizon' must be a non-negative integer or 'auto' (got {th!r})"
            )
    _int("torch_threads", cfg.torch_threads, 1)
    try:
        check_env_args(
            cfg.size,
            cfg.radius,
            cfg.env.obstacle_density,
            cfg.env.n_xagents,
            cfg.env.epsilon,
            cfg.env.max_steps,
            cfg.env.xagent_policy,
        )
    except ConfigError as err:
        # Name the key as the user types it: size and radius are top level, the rest under env.
        message = str(err)
        for key in ("obstacle_density", "n_xagents", "epsilon", "max_steps", "xagent_policy"):
            message = message.replace(f"'{key}'", f"'env.{key}'")
        raise ConfigError(message) from None
    for key in ("reward_progress", "reward_step", "reward_collision", "reward_goal"):
        value = getattr(cfg.env, key)
        if not math.isfinite(value):
            raise ConfigError(f"'env.{key}' must be finite (got {value})")
    try:
        check_stay_action(cfg.env.stay_action)
        check_conflicts(cfg.env.oagent_conflicts)
    except ConfigError as err:
        message = str(err).replace("'stay_action'", "'env.stay_action'")
        raise ConfigError(message.replace("'oagent_", "'env.oagent_")) from None
    check_actions = getattr(cfg.controller, "check_actions", None)
    if check_actions is not None:  # a learned controller's action space is its model's
        check_actions(cfg.env.stay_action)
    check_estimator = getattr(cfg.controller, "check_estimator", None)
    if check_estimator is not None:  # a policy that uses no beliefs (ppo_team) refuses one
        check_estimator(cfg.estimator)
    try:
        check_sensor_args(cfg.env.detect_prob, cfg.env.position_noise, cfg.env.sensing_delay)
    except ConfigError as err:
        message = str(err)
        for key in ("detect_prob", "position_noise", "sensing_delay"):
            message = message.replace(f"'{key}'", f"'env.{key}'")
        raise ConfigError(message) from None
    try:
        check_team_args(cfg.env.n_oagents, cfg.size, cfg.env.obstacle_density, cfg.env.n_xagents)
    except ConfigError as err:
        message = str(err).replace("'n_oagents'", "'env.n_oagents'", 1)
        for key in ("n_xagents", "obstacle_density"):
            message = message.replace(f" {key}=", f" env.{key}=")
        raise ConfigError(message) from None
    validate_team(cfg)
    hs = cfg.horizon_study
    _int("horizon_study.episodes", hs.episodes, 1)
    _int("horizon_study.anchor_every", hs.anchor_every, 1)
    _int("horizon_study.min_history", hs.min_history, 1)
    _int("horizon_study.scan_every", hs.scan_every, 1)
    p = hs.detect_prob
    if isinstance(p, bool) or not isinstance(p, int | float) or not 0.0 < p <= 1.0:
        raise ConfigError(f"'horizon_study.detect_prob' must be in (0, 1] (got {p!r})")
    if hs.length is not None:
        _int("horizon_study.length", hs.length, 1)
    try:
        cfg.risk.model()
    except ConfigError as err:
        raise ConfigError(str(err)) from None
    for t in [cfg.risk.threshold, *cfg.risk.thresholds]:
        if not t >= 0:
            raise ConfigError(f"'risk.thresholds' must be >= 0 (got {cfg.risk.thresholds})")
    for group, registry, choice in (
        ("controller", CONTROLLERS, cfg.controller),
        ("estimator", ESTIMATORS, cfg.estimator),
        ("sensing", SENSING, cfg.sensing),
    ):
        name = getattr(choice, "name", None)
        if isinstance(choice, PluginConfig):
            if name in registry:
                raise ConfigError(
                    f"'{group}.name' {name!r} of the plugin {choice.target} is a built-in "
                    f"option's name; name it otherwise (built-ins: {sorted(registry)})"
                )
            choice.validate()
            continue
        if name not in registry:
            raise ConfigError(f"'{group}' must be one of {sorted(registry)} (got {name!r})")
        if not isinstance(choice, registry[name]):
            raise ConfigError(
                f"'{group}.name' is {name!r} but its keys are those of "
                f"{type(choice).__name__}; choose the option with {group}={name}"
            )
        if group == "sensing":
            choice.validate(cfg.radius)
        else:
            choice.validate()
    if cfg.controller.name == "recurrent_ppo":  # no estimator, fixed or periodic sensing
        cfg.controller.check_run(cfg)
    if cfg.sensing.name != "fixed" and cfg.controller.name == "dqn":
        raise ConfigError(
            f"'sensing={cfg.sensing.name}' needs a controller that reads beliefs, not the window "
            "(the DQN's input is its fixed radius's window); use controller=game or sensing=fixed"
        )
    if cfg.objective is not None:
        from sabench.objective import parse

        if cfg.task != "navigate":
            raise ConfigError(
                f"'objective' is a navigation job's return value (got task={cfg.task})"
            )
        parse(str(cfg.objective))
    fp = cfg.risk.flag_prob
    if isinstance(fp, bool) or not (isinstance(fp, int | float) and 0 < fp <= 1):
        raise ConfigError(f"'risk.flag_prob' must be a number in (0, 1] (got {fp!r})")
    est = cfg.estimator
    cfg.conformal.validate(est.horizon)
    belief = getattr(cfg.controller, "belief", "distribution")
    if belief == "region" and est.name == "none":
        raise ConfigError(
            "'controller.belief=region' needs an estimator's calibrated regions (got "
            "estimator=none); choose an estimator or controller.belief=distribution"
        )
    if (
        est.name != "none"
        and cfg.trust_horizon != "auto"
        and cfg.trust_horizon + est.update_every > est.horizon
    ):
        # In the estimating branch the belief about the next cell is horizon age + 1 of a rollout
        # that may be update_every - 1 steps old: past H there is no prediction to act on.
        raise ConfigError(
            f"'trust_horizon' + 'estimator.update_every' must be <= 'estimator.horizon' "
            f"(got {cfg.trust_horizon} + {est.update_every} > {est.horizon}); lower trust_horizon "
            "or raise estimator.horizon"
        )
    if cfg.task == "horizon":
        H = cfg.estimator.horizon
        length = hs.length or 4 * cfg.size
        if cfg.estimator.name == "none":
            raise ConfigError(
                "'task=horizon' needs an estimator (got estimator=none); choose one of "
                f"{sorted(k for k in ESTIMATORS if k != 'none')}"
            )
        if length < H + hs.min_history:
            raise ConfigError(
                f"'horizon_study.length' {length} is too short for estimator.horizon={H} and "
                f"horizon_study.min_history={hs.min_history}"
            )
        if math.gcd(hs.anchor_every, cfg.estimator.update_every) > 1:
            # Anchors in step with the refresh meet rollouts of only some ages (anchor_every =
            # update_every: only fresh ones) and would hide what update_every costs.
            raise ConfigError(
                f"'horizon_study.anchor_every' ({hs.anchor_every}) and 'estimator.update_every' "
                f"({cfg.estimator.update_every}) share a factor, so anchors would line up with the "
                "rollout refresh; choose an anchor_every coprime with update_every (1 always is)"
            )


def validate_team(cfg: RunConfig) -> None:
    """The keys of many o-agents: ``perception`` and what does not work with ``n_oagents > 1``.

    Raises:
        ConfigError: naming the key, the value and what is allowed.
    """
    perception = cfg.perception
    name = getattr(perception, "name", None)
    if name not in PERCEPTION or not isinstance(perception, PERCEPTION[name]):
        raise ConfigError(f"'perception' must be one of {sorted(PERCEPTION)} (got {name!r})")
    perception.validate()
    m = cfg.env.n_oagents
    if m == 1:
        return
    sensors = {"detect_prob": 1.0, "position_noise": 0.0, "sensing_delay": 0}
    for key, perfect in sensors.items():
        if getattr(cfg.env, key) != perfect:
            raise ConfigError(
                f"'env.{key}'={getattr(cfg.env, key)} with env.n_oagents={m}: imperfect sensors "
                f"are built for one o-agent; set env.{key}={perfect} or env.n_oagents=1"
            )
    if cfg.task != "navigate":
        raise ConfigError(
            f"'env.n_oagents'={m} is a navigation setting (got task={cfg.task}); the horizon "
            "study follows single x-agents"
        )
    est = cfg.estimator
    if getattr(est, "name", None) == "oracle" and getattr(est, "track_oagents", True):
        raise ConfigError(
            f"'estimator=oracle' with env.n_oagents={m} knows the x-agents' policies, not the "
            "other o-agents'; set estimator.track_oagents=false"
        )


def run_radius(cfg: RunConfig) -> int:
    """The env's radius: the largest the sensing policy may use (``sensing.r_max``, else
    ``radius``); ``episodes.csv``'s ``radius`` holds it."""
    return int(cfg.sensing.radius(cfg.radius))


def controller_config(cfg: RunConfig) -> ControllerConfig:
    """The run's controller schema, typed."""
    return cfg.controller  # type: ignore[no-any-return]


def estimator_config(cfg: RunConfig) -> EstimatorConfig:
    """The run's estimator schema, typed."""
    return cfg.estimator  # type: ignore[no-any-return]


def flow_settings(cfg: RunConfig) -> FlowSettings:
    """What decides which steps the run's decision flow hands the controller.

    ``trust_horizon=auto`` is resolved here (:func:`resolve_trust_horizon`).
    """
    return FlowSettings(
        estimator=cfg.estimator,
        trust_horizon=resolve_trust_horizon(cfg)[0],
        stay_action=cfg.env.stay_action,
    )


def resolve_trust_horizon(cfg: RunConfig) -> tuple[int, dict[str, Any]]:
    """The trust horizon the run acts with, and where it came from (for metadata.json).

    An integer is taken as it is. ``auto`` reads the estimator's calibration (made first if
    missing and ``conformal.calibrate_if_missing``): with ``controller.belief=distribution``,
    the largest age ``a`` with prediction risk ``R(a' + 1) <= R_max`` for every ``a' <= a``; with
    ``region``, the largest age whose next-cell regions at level ``1 - alpha`` are smaller than
    the x-agent's reachable set; at most ``H - update_every`` (the horizons a rollout predicts).
    ``estimator=none`` has nothing to trust: 0.
    """
    cached = getattr(cfg, "_trust_resolved", None)
    if cached is not None:
        return cached  # type: ignore[no-any-return]
    if cfg.trust_horizon != "auto":
        out: tuple[int, dict[str, Any]] = (int(cfg.trust_horizon), {"source": "config"})
    elif cfg.estimator.name == "none":
        out = (0, {"source": "auto", "rule": "estimator=none: nothing to trust"})
    else:
        from sabench.conformal.calibration import obtain_for

        est = cfg.estimator
        cal = obtain_for(cfg)
        belief = getattr(cfg.controller, "belief", "distribution")
        if belief == "region":
            value = cal.trust_region(cfg.conformal.alpha)
            rule = (
                f"largest age whose next-cell region at level 1 - {cfg.conformal.alpha} is "
                "smaller than the reachable set"
            )
        else:
            value = cal.trust_distribution(cfg.risk.model())
            rule = f"largest age a with R(a' + 1) <= R_max = {cfg.risk.threshold} for all a' <= a"
        cap = est.horizon - est.update_every
        out = (
            min(value, cap),
            {
                "source": "auto",
                "rule": rule,
                "belief": belief,
                "calibration": cal.key,
                "calibration_path": str(cal.path) if cal.path else None,
                "uncapped": value,
                "cap": cap,
            },
        )
    object.__setattr__(cfg, "_trust_resolved", out)
    return out
