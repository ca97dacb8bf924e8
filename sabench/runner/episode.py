"""One episode: the env simulates, the o-agent decides, and each is measured on its own."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from sabench.controllers import BRANCH_NAMES, Branch, Briefing, Percept, SituationalAgent
from sabench.envs import COLLISION_KINDS, GridWorldEnv
from sabench.envs.sight import sight_offsets
from sabench.monitor import Monitor
from sabench.runner.danger import DangerTally
from sabench.runner.seeding import episode_seed
from sabench.sensing import SensingPolicy, Window, param_columns

#: Columns of episodes.csv that measure time or memory: they vary between identical runs and
#: are left out when two runs are compared for reproducibility.
TIMING_COLUMNS: tuple[str, ...] = (
    "decision_cpu_s",
    "decision_cpu_us_per_step",
    "decision_controller_cpu_s",
    "decision_estimator_cpu_s",
    "env_cpu_s",
    "episode_cpu_s",
    "cpu_percent",
    "rss_mb",
    "rss_peak_mb",
    "wall_s",
)


@dataclass(frozen=True)
class EpisodeLabels:
    """The config columns every episode row carries, so a row stands on its own."""

    controller: str
    estimator: str
    size: int
    radius: int
    n_xagents: int
    obstacle_density: float
    epsilon: float
    xagent_policy: str
    trust_horizon: int
    #: Imperfect sensors (env keys; 1, 0, 0: perfect).
    detect_prob: float = 1.0
    position_noise: float = 0.0
    sensing_delay: int = 0
    #: The sensing policy's name and its ``sensing_*`` parameter columns.
    sensing: str = "fixed"
    sensing_params: tuple[tuple[str, Any], ...] = ()

    def columns(self) -> dict[str, Any]:
        """The row's config columns, every ``sensing_*`` parameter column included."""
        out = {k: v for k, v in self.__dict__.items() if k != "sensing_params"}
        out.update(param_columns(None))
        out.update(dict(self.sensing_params))
        return out


def run_episode(
    env: GridWorldEnv,
    agent: SituationalAgent,
    seed: int,
    episode: int,
    labels: EpisodeLabels,
    monitor: Monitor,
    steps_log: list[dict[str, Any]] | None = None,
    inloop: dict[int, list[int]] | None = None,
    danger: DangerTally | None = None,
    sensing: SensingPolicy | None = None,
) -> dict[str, Any]:
    """Run episode ``episode`` of master seed ``seed`` and return its row of episodes.csv.

    The o-agent's decision CPU (``agent.reset`` and every ``agent.act``) is timed with the
    thread CPU clock apart from the env's work; ``env_cpu_s`` is the rest of the episode.

    Args:
        env: The environment (reset here with the episode's seed).
        agent: The o-agent.
        seed: Master seed.
        episode: Episode index.
        labels: Config columns of the row.
        monitor: Process monitor measuring the episode.
        steps_log: If given, one dict per step is appended (branch, action, collisions, and in
            estimating steps the steps since the x-agent was seen and whether the predicted
            cell was right).
        inloop: If given, in-loop accuracy of the estimating branch is added up in it: steps
            since last seen -> ``[checks, hits, sum of Manhattan errors]``.
        danger: If given, each step's beliefs are checked against where the x-agents went
            (:mod:`sabench.runner.danger`).
        sensing: The policy choosing each step's scanned window (:mod:`sabench.sensing`);
            None scans the env's whole window every step (``fixed``). The choice is timed as
            decision; its cost (``sensing_cells``) is counted here from the true x-agents.
    """
    clock = time.thread_time
    monitor.start()
    obs, info = env.reset(seed=episode_seed(seed, episode))
    shortest = int(info["shortest_path"])
    briefing = Briefing(env.grid_map, env.agent_pos, env.goal, env.radius)
    t0 = clock()
    agent.reset(briefing, env)
    decision_s = clock() - t0
    counts = dict.fromkeys(COLLISION_KINDS, 0)
    map_id = str(info["map_id"])
    # Route changes are measured here, outside the decision timer: a move that does not shorten
    # the static shortest-path distance to the goal (a step off every shortest path, or a bump
    # into a wall or an obstacle, which leaves the o-agent in place). On a success
    # detour / 2 <= route_changes <= detour. The env's step has memoised the distance of the
    # cell it moved to, so each step's reading is a dict lookup.
    distance = env.goal_field.distance
    size = env.size
    pos = env.agent_pos
    before = distance(pos[0] * size + pos[1])
    route_changes = 0
    est_checks = est_hits = 0
    t = 0
    terminated = truncated = False
    act, step, observed_cells = agent.act, env.step, env.observed_cells
    if sensing is not None:
        sensing.reset()
    cost = SensingCost(env)
    last_sensed: int | None = None
    while not (terminated or truncated):
        # Only the observed x-agents reach the o-agent; the others stay hidden from it.
        visible = observed_cells()
        t0 = clock()
        if sensing is not None:
            planned = agent.path.next_action(pos[0] * size + pos[1])
            since = None if last_sensed is None else t - last_sensed
            window = sensing.window(t, pos, planned, agent.last_beliefs, since)
            visible = {
                i: c for i, c in visible.items() if window.contains(c[0] - pos[0], c[1] - pos[1])
            }
        else:
            window = Window.square(env.radius)
        if visible:
            last_sensed = t
        percept = Percept(t, obs, pos, visible)
        action, branch = act(percept)
        decision_s += clock() - t0
        cost.add(window, pos)
        since, hit = -1, -1
        if branch == Branch.ESTIMATING:
            # Ground truth is read here, in the runner, after the decision: never by the agent.
            xpos = env.xagent_pos
            for belief in agent.last_beliefs:
                guess = belief.mode()
                if belief.cell is not None or guess is None:
                    continue  # observed now, or nothing predicted: nothing to check
                true = xpos[belief.index]
                err = abs(guess[0] - true[0]) + abs(guess[1] - true[1])
                since, hit = belief.steps_since_seen, int(err == 0)
                est_checks += 1
                est_hits += hit
                if inloop is not None:
                    slot = inloop.setdefault(since, [0, 0, 0])
                    slot[0] += 1
                    slot[1] += hit
                    slot[2] += err
        x_before = env.xagent_pos if danger is not None and agent.last_beliefs else None
        obs, _reward, terminated, truncated, info = step(action)
        if x_before is not None:
            danger.add(episode, agent.last_beliefs, pos, env.agent_pos, x_before, env.xagent_pos)  # type: ignore[union-attr]
        pos = env.agent_pos
        after = distance(pos[0] * size + pos[1])
        if after >= before:
            route_changes += 1
        before = after
        collided = info["collisions"]
        if collided:
            for kind in collided:
                counts[kind] += 1
        if steps_log is not None:
            steps_log.append(
                {
                    "episode": episode,
                    "t": t,
                    "branch": BRANCH_NAMES[branch],
                    "action": action,
                    "row": pos[0],
                    "col": pos[1],
                    "collisions": "+".join(collided),
                    "observed": len(info["observed"]),
                    "since_seen": since,
                    "pred_hit": hit,
                }
            )
        t += 1
    sample = monitor.stop()
    success = bool(terminated)
    row: dict[str, Any] = {
        "episode": episode,
        "seed": seed,
        "map_id": map_id,
        **labels.columns(),
        "success": success,
        "steps": t,
        "shortest_path": shortest,
        "detour": t - shortest if success else float("nan"),
        "collisions": sum(counts.values()),
        **{f"collisions_{kind}": counts[kind] for kind in COLLISION_KINDS},
        "route_changes": route_changes,
        **{f"steps_{name}": agent.branch_counts[i] for i, name in enumerate(BRANCH_NAMES)},
        "sensing_cells": cost.window_cells + cost.los_cells,
        "sensing_window_cells": cost.window_cells,
        "sensing_los_cells": cost.los_cells,
        "sensing_blind_steps": cost.blind_steps,
        "sensing_reach_mean": cost.reach_sum / max(t, 1),
        "estimator_calls": agent.estimator_calls,
        "estimate_checks": est_checks,
        "estimate_hits": est_hits,
        "decision_mem_kb": agent.memory_bytes() / 1024,
        "decision_cpu_s": decision_s,
        "decision_controller_cpu_s": agent.controller_cpu_s,
        "decision_estimator_cpu_s": agent.estimator_cpu_s,
        "decision_cpu_us_per_step": 1e6 * decision_s / max(t, 1),
        "env_cpu_s": max(sample.cpu_s - decision_s, 0.0),
        "episode_cpu_s": sample.cpu_s,
        "cpu_percent": sample.cpu_percent,
        "rss_mb": sample.rss_mb,
        "rss_peak_mb": sample.rss_peak_mb,
        "wall_s": sample.wall_s,
    }
    return row


class SensingCost:
    """What the scanned windows of an episode cost: their cells and the line-of-sight cells
    checked for the x-agents inside them (each line up to its first obstacle, as the env scans)."""

    def __init__(self, env: GridWorldEnv) -> None:
        self.env = env
        self.window_cells = 0
        self.los_cells = 0
        self.blind_steps = 0
        self.reach_sum = 0

    def add(self, window: Window, pos: tuple[int, int]) -> None:
        """Count one step's window around ``pos``."""
        if window.blind:
            self.blind_steps += 1
            return
        self.window_cells += window.cells
        self.reach_sum += window.reach
        env = self.env
        width = env.size + 2
        blocked = env.grid_map.blocked
        here = (pos[0] + 1) * width + pos[1] + 1
        for xr, xc in env.xagent_pos:
            dr, dc = xr - pos[0], xc - pos[1]
            if not window.contains(dr, dc):
                continue
            for off in sight_offsets(dr, dc, width):
                self.los_cells += 1
                if blocked[here + off]:
                    break
