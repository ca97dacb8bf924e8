"""Replay one episode of a run config as its job runs it, keeping what each step's frame needs."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from sabench.config import RunConfig, register_configs, to_run_config
from sabench.controllers import SituationalAgent
from sabench.errors import ConfigError
from sabench.monitor import EpisodeMonitor
from sabench.paths import CONF_DIR
from sabench.preflight import plan
from sabench.runner.episode import EpisodeLabels, StepView, run_episode
from sabench.runner.job import WARMUP_EPISODE, episode_parts, set_torch_threads
from sabench.types import Cell


@dataclass(frozen=True)
class Replay:
    """A replayed episode: its row of episodes.csv, one :class:`Frame` per step, its map."""

    row: dict[str, Any]
    frames: list[Frame]
    obstacles: np.ndarray


@dataclass(frozen=True)
class Frame:
    """One step as drawn: the :class:`StepView` and, per hidden tracked x-agent, the
    estimator's distribution of its cell now, its mode, and its calibrated region (if any)."""

    view: StepView
    dists: dict[int, dict[Cell, float]]
    modes: dict[int, Cell]
    regions: dict[int, frozenset[Cell]]


def load_config(overrides: list[str]) -> RunConfig:
    """The validated run config of ``overrides``, checked as ``python -m sabench.run`` checks it.

    Raises:
        ConfigError: an unknown key, a bad value, a sweep, a Hydra key, ``task=horizon``.
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    try:
        parsed = OverridesParser.create().parse_overrides(overrides)
    except HydraException as err:
        raise ConfigError(str(err).splitlines()[0]) from None
    for override in parsed:
        if override.get_key_element().lstrip("+~").startswith("hydra"):
            raise ConfigError(
                f"'{override.input_line}': watch writes no run folder; give run keys only"
            )
        if override.is_sweep_override():
            raise ConfigError(
                f"'{override.input_line}' is a sweep; watch replays one config: give one value"
            )
    result = plan(overrides)
    if result is not None and (result.multirun or len(result.points) != 1):
        raise ConfigError(
            f"this command line is a sweep of {len(result.points)} jobs (an experiment preset "
            "sweeps); watch replays one config: give the keys of one of its points instead"
        )
    from hydra import compose, initialize_config_dir

    register_configs()
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        cfg = to_run_config(compose("config", overrides=overrides))
    if cfg.task != "navigate":
        raise ConfigError(f"'task={cfg.task}' has no episodes to watch; use task=navigate")
    if cfg.env.n_oagents > 1:
        raise ConfigError(
            f"'env.n_oagents'={cfg.env.n_oagents}: watch draws one o-agent's episode; use "
            "env.n_oagents=1 (render a team with sabench.parallel_env(render_mode='ansi'))"
        )
    return cfg


def build_agent(cfg: RunConfig) -> tuple[Any, SituationalAgent, EpisodeLabels, Any]:
    """The env, o-agent, row labels and sensing policy of a job of ``cfg``: the job's own
    (:func:`sabench.runner.job.episode_parts`), torch threads set first, as there."""
    set_torch_threads(cfg.torch_threads)
    parts = episode_parts(cfg)
    return parts.env, parts.agent, parts.labels, parts.sensing


def replay(cfg: RunConfig, episode: int) -> Replay:
    """Run episode ``episode`` of ``cfg`` as its job does; its episodes.csv row and its frames."""
    env, agent, labels, sensing = build_agent(cfg)
    run_episode(env, agent, cfg.seed, WARMUP_EPISODE, labels, EpisodeMonitor(), sensing=sensing)
    regions = agent.regions
    if regions is not None and regions.method == "adaptive":  # levels carry over episodes
        for earlier in range(episode):
            run_episode(env, agent, cfg.seed, earlier, labels, EpisodeMonitor(), sensing=sensing)
    frames: list[Frame] = []

    def snapshot(view: StepView) -> None:
        dists: dict[int, dict[Cell, float]] = {}
        shapes: dict[int, frozenset[Cell]] = {}
        for belief in view.beliefs:
            if belief.cell is not None or not belief.cells:
                continue
            if regions is None:
                dist = belief.cells
            else:  # the flow handed the region on; the distribution is the rollout it held
                shapes[belief.index] = frozenset(belief.cells)
                dist = agent.estimator.predict(belief.index, view.t, 0)
            dists[belief.index] = {c: float(p) for c, p in dist.items() if p > 0}
        modes = {i: min(d, key=lambda c: (-d[c], c)) for i, d in dists.items() if d}
        frames.append(Frame(view, dists, modes, shapes))

    row = run_episode(
        env, agent, cfg.seed, episode, labels, EpisodeMonitor(), sensing=sensing, on_step=snapshot
    )
    return Replay(row, frames, env.obstacles.copy())
