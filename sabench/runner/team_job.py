"""A navigation job's episodes with many o-agents (``env.n_oagents > 1``).

Each o-agent runs its own decision flow: its own controller, estimator, calibrated regions and
sensing policy, built from the job's config like o-agent 0's (:func:`team_agents`). A learned
controller shares one model: the DQN's q-network (trained alone or, with
``controller.env.n_oagents``, among o-agents: ``python -m sabench.train``) is loaded once and
used by every o-agent, which reads the other o-agents in its window as it reads x-agents; every
other controller is built per o-agent (``ppo_team``'s shared policy, ``recurrent_ppo``'s own
memory).
"""

from __future__ import annotations

import copy
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

from sabench.config import RunConfig, controller_config, estimator_config, flow_settings
from sabench.controllers import SituationalAgent
from sabench.controllers.dqn import DQNController
from sabench.monitor import EpisodeMonitor
from sabench.runner.calibrated import region_beliefs, sensing_policy
from sabench.runner.danger import DangerTally
from sabench.runner.parts import INTERRUPT, WARMUP_EPISODE, EpisodeParts
from sabench.runner.team import run_team_episode

if TYPE_CHECKING:
    from sabench.conformal.inloop import InloopCoverage


def team_agents(cfg: RunConfig, parts: EpisodeParts) -> tuple[list[SituationalAgent], list[Any]]:
    """One decision flow and one sensing policy per o-agent; o-agent 0's are ``parts``'."""
    m, n = cfg.env.n_oagents, cfg.env.n_xagents
    radius = parts.labels.radius
    first = parts.agent
    agents = [first]
    sensing = [parts.sensing]
    controller_cfg, estimator_cfg = controller_config(cfg), estimator_config(cfg)
    for _ in range(1, m):
        estimator = estimator_cfg.build()
        if isinstance(first.controller, DQNController):
            controller = copy.copy(first.controller)  # the same q-network
        else:
            controller = controller_cfg.build(radius, flow_settings(cfg))
        agents.append(
            SituationalAgent(controller, estimator, parts.trust, region_beliefs(cfg, estimator))
        )
        sensing.append(sensing_policy(cfg, estimator, radius))
    if not getattr(estimator_cfg, "track_oagents", True):
        for agent in agents:
            agent.untracked = frozenset(range(n, n + m))
    return agents, sensing


def team_episodes(
    cfg: RunConfig,
    parts: EpisodeParts,
    bar: Iterable[int],
    monitor: EpisodeMonitor,
    steps_log: list[dict[str, Any]] | None,
    inloop: dict[int, list[int]],
    danger: DangerTally,
    agent_rows: list[dict[str, Any]],
    coverage: InloopCoverage | None = None,
) -> list[dict[str, Any]]:
    """Run the job's episodes; return the team rows and append the o-agents' rows to
    ``agent_rows`` (and, with regions, tally their in-loop coverage into ``coverage``)."""
    env = cfg.env.build_team(cfg.size, parts.labels.radius)
    agents, sensing = team_agents(cfg, parts)
    policies = None if sensing[0] is None else sensing
    perception = cfg.perception
    labels = parts.labels
    # The untimed warm-up episode, as in the single-agent job.
    run_team_episode(
        env, agents, cfg.seed, WARMUP_EPISODE, labels, EpisodeMonitor(), perception, policies
    )
    rows = []
    for episode in bar:
        if INTERRUPT.is_set():
            raise KeyboardInterrupt
        row, per_agent = run_team_episode(
            env,
            agents,
            cfg.seed,
            episode,
            labels,
            monitor,
            perception,
            policies,
            steps_log,
            inloop,
            danger,
            coverage=coverage,
        )
        rows.append(row)
        agent_rows.extend(per_agent)
    return rows
