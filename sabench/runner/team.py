"""One episode of many o-agents (``env.n_oagents > 1``): each decides on its own, each measured.

The counterpart of :func:`sabench.runner.episode.run_episode` on
:class:`~sabench.envs.team.TeamGridWorld`. Per step, for every o-agent still on the grid:
its own detections (the agents it sees, other o-agents included) are narrowed to the window its
sensing policy chooses, pooled with its neighbours' under ``perception=shared``
(:func:`sabench.perception.pool`), and handed to its own decision flow
(:class:`~sabench.controllers.SituationalAgent`); then the world moves everyone at once.

Each o-agent's decision CPU (its ``reset`` and every ``act``, the sensing choice included) is
timed with the thread CPU clock on its own; the world, the pooling and the bookkeeping are the
rest of the episode (``env_cpu_s``).

Returns one row of ``episodes.csv`` (the team: :func:`team_row`) and one row per o-agent for
``oagents.csv``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from sabench.conformal.inloop import InloopCoverage
from sabench.controllers import BRANCH_NAMES, Branch, Briefing, Percept, SituationalAgent
from sabench.envs.sight import sight_offsets
from sabench.envs.team import TEAM_COLLISION_KINDS, TeamGridWorld
from sabench.monitor import Monitor
from sabench.perception import pool, pool_tracks
from sabench.runner.danger import DangerTally
from sabench.runner.episode import EpisodeLabels, process_columns
from sabench.runner.seeding import episode_seed
from sabench.sensing import SensingPolicy, Window
from sabench.types import Cell

#: Per-o-agent columns summed into the team's row (``decision_cpu_us_per_step`` and
#: ``sensing_reach_mean`` are recomputed over the team's agent-steps).
SUMMED: tuple[str, ...] = (
    "collisions",
    "collisions_agent",
    "collisions_obstacle",
    "collisions_wall",
    "route_changes",
    "steps_observed",
    "steps_estimating",
    "steps_shortest",
    "sensing_cells",
    "sensing_window_cells",
    "sensing_los_cells",
    "sensing_blind_steps",
    "estimator_calls",
    "estimate_checks",
    "estimate_hits",
    "forced_steps",
    "decision_mem_kb",
    "decision_cpu_s",
    "decision_controller_cpu_s",
    "decision_estimator_cpu_s",
)


class _Tally:
    """One o-agent's counts over an episode."""

    __slots__ = (
        "arrived",
        "before",
        "blind_steps",
        "checks",
        "comm_new",
        "comm_sent",
        "counts",
        "decision_s",
        "hits",
        "last_sensed",
        "los_cells",
        "reach_sum",
        "route_changes",
        "steps",
        "window_cells",
    )

    def __init__(self, before: int) -> None:
        self.counts = dict.fromkeys(TEAM_COLLISION_KINDS, 0)
        self.before = before
        self.arrived = False
        self.steps = 0
        self.route_changes = 0
        self.decision_s = 0.0
        self.checks = self.hits = 0
        self.window_cells = self.los_cells = self.blind_steps = self.reach_sum = 0
        self.comm_sent = self.comm_new = 0
        self.last_sensed: int | None = None


def run_team_episode(
    env: TeamGridWorld,
    agents: Sequence[SituationalAgent],
    seed: int,
    episode: int,
    labels: EpisodeLabels,
    monitor: Monitor,
    perception: Any = None,
    sensing: Sequence[SensingPolicy] | None = None,
    steps_log: list[dict[str, Any]] | None = None,
    inloop: dict[int, list[int]] | None = None,
    danger: DangerTally | None = None,
    coverage: InloopCoverage | None = None,
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Run episode ``episode`` of master seed ``seed`` with one agent per o-agent.

    Args:
        env: The world (reset here with the episode's seed).
        agents: One decision flow per o-agent (``len(agents) == env.n_oagents``).
        seed: Master seed.
        episode: Episode index.
        labels: Config columns of the rows.
        monitor: Process monitor measuring the episode.
        perception: The ``perception`` config (None or ``independent``: no pooling).
        sensing: One sensing policy per o-agent (None: each scans its whole window).
        steps_log: If given, one dict per (step, o-agent) is appended: ``episode``, ``t``,
            ``oagent``, ``branch``, ``action``, its cell after the step, its collisions, the
            number of agents it saw itself (``observed``) and of those it was sent on top
            (``received``), and what it sent (``sent``: ``"i:r,c"`` joined by ``;``).
        inloop: As :func:`~sabench.runner.episode.run_episode`'s, over every o-agent.
        danger: As :func:`~sabench.runner.episode.run_episode`'s, over every o-agent.
        coverage: As :func:`~sabench.runner.episode.run_episode`'s, over every o-agent.

    Returns:
        The team's row of ``episodes.csv`` and the o-agents' rows of ``oagents.csv``.
    """
    m = env.n_oagents
    if len(agents) != m:
        raise ValueError(f"{len(agents)} agents for {m} o-agents")
    clock = time.thread_time
    monitor.start()
    env.reset(episode_seed(seed, episode))
    size, n, radius = env.size, env.n_xagents, env.radius
    grid = env.grid_map
    fields = env.goal_fields
    pos = env.oagent_pos
    goals = env.oagent_goals
    shortest = env.shortest_paths()
    tallies = [_Tally(fields[k].distance(pos[k][0] * size + pos[k][1])) for k in range(m)]
    for k, agent in enumerate(agents):
        t0 = clock()
        agent.reset(Briefing(grid, pos[k], goals[k], radius), env)  # type: ignore[arg-type]
        tallies[k].decision_s += clock() - t0
    if sensing is not None:
        for policy in sensing:
            policy.reset()
    shared = perception is not None and getattr(perception, "name", "independent") == "shared"
    tracks = shared and getattr(perception, "share", "detections") == "tracks"
    blocked, width = grid.blocked, size + 2
    full = Window.square(radius)
    t = 0
    truncated = False
    active = list(env.active)
    while any(active) and not truncated:
        obs, seen = env.observe()
        cells = env.agent_cells()  # the truth by percept index, read by the runner only
        windows: list[Window] = [full] * m
        if sensing is not None:
            for k in range(m):
                own = seen[k]
                if own is None:
                    continue
                agent, p = agents[k], pos[k]
                t0 = clock()
                planned = agent.path.next_action(p[0] * size + p[1])
                last = tallies[k].last_sensed
                window = (
                    sensing[k]
                    .window(t, p, planned, agent.last_beliefs, None if last is None else t - last)
                    .within(radius)
                )
                tallies[k].decision_s += clock() - t0
                kept = {i: c for i, c in own.items() if window.contains(c[0] - p[0], c[1] - p[1])}
                if len(kept) < len(own):
                    unscan(obs[k], p, own, kept, radius)
                seen[k] = kept
                windows[k] = window
        own_counts = [len(s) if s is not None else 0 for s in seen]
        sent: list[tuple[tuple[int, Cell], ...]] = [()] * m
        ages: list[dict[int, int]] = [{}] * m
        if tracks:
            mine = seen
            seen, ages, sent, new = share_tracks(seen, agents, t, n, pos, perception)
        elif shared:
            mine = seen
            seen, sent, new = pool(seen, pos, n, perception.range, perception.budget_cells)
        if shared:
            for k in range(m):
                tallies[k].comm_sent += len(sent[k])
                tallies[k].comm_new += new[k]
                if new[k]:  # what it received now is marked in its window, as what it sees is
                    mark_received(obs[k], pos[k], mine[k], seen[k], radius, ages[k])
        actions: list[int | None] = [None] * m
        branches: list[int] = [Branch.SHORTEST] * m
        for k in range(m):
            visible = seen[k]
            if visible is None:
                continue
            tally, agent = tallies[k], agents[k]
            if visible:
                tally.last_sensed = t
            t0 = clock()
            percept = Percept(t, obs[k], pos[k], visible, ages[k]) if ages[k] else None
            action, branch = agent.act(percept or Percept(t, obs[k], pos[k], visible))
            tally.decision_s += clock() - t0
            actions[k], branches[k] = action, branch
            _sensing_cost(tally, windows[k], pos[k], cells, n + k, blocked, width)
            if branch == Branch.ESTIMATING:
                for belief in agent.last_beliefs:
                    guess = belief.mode()
                    if belief.cell is not None or guess is None:
                        continue
                    true = cells[belief.index]
                    if true is None:
                        continue  # an o-agent that has left the grid: nothing to check
                    err = abs(guess[0] - true[0]) + abs(guess[1] - true[1])
                    tally.checks += 1
                    tally.hits += err == 0
                    if inloop is not None:
                        slot = inloop.setdefault(belief.steps_since_seen, [0, 0, 0])
                        slot[0] += 1
                        slot[1] += err == 0
                        slot[2] += err
        _rewards, collisions, arrived, truncated = env.step(actions)
        after_pos = env.oagent_pos
        checked = coverage is not None and any(a.regions is not None for a in agents)
        after_cells = env.agent_cells() if danger is not None or checked else cells
        if checked:
            for k in range(m):
                regions = agents[k].regions
                if active[k] and regions is not None:
                    coverage.add(episode, regions.issued_by(t), t, cells, after_cells)  # type: ignore[union-attr]
        for k in range(m):
            if not active[k]:
                continue
            tally = tallies[k]
            tally.steps += 1
            p = after_pos[k]
            d = fields[k].distance(p[0] * size + p[1])
            if d >= tally.before:
                tally.route_changes += 1
            tally.before = d
            for kind in collisions[k]:
                tally.counts[kind] += 1
            if danger is not None and agents[k].last_beliefs:
                beliefs = [b for b in agents[k].last_beliefs if after_cells[b.index] is not None]
                danger.add(episode, beliefs, pos[k], p, cells, after_cells)  # type: ignore[arg-type]
            if arrived[k]:
                tally.arrived = True
            if steps_log is not None:
                steps_log.append(
                    {
                        "episode": episode,
                        "t": t,
                        "oagent": k,
                        "branch": BRANCH_NAMES[branches[k]],
                        "action": actions[k],
                        "row": p[0],
                        "col": p[1],
                        "collisions": "+".join(collisions[k]),
                        "observed": own_counts[k],
                        "received": len(seen[k] or ()) - own_counts[k],
                        "sent": ";".join(f"{i}:{r},{c}" for i, (r, c) in sent[k]),
                    }
                )
        pos = after_pos
        active = list(env.active)
        t += 1
    sample = monitor.stop()
    base = {"episode": episode, "seed": seed, "map_id": env.world.map_id, **labels.columns()}
    rows = [_agent_row(base, k, tallies[k], agents[k], shortest[k]) for k in range(m)]
    decision = sum(r["decision_cpu_s"] for r in rows)
    return team_row(base, rows, t, sample, decision), rows


def share_tracks(
    seen: list[dict[int, Cell] | None],
    agents: Sequence[SituationalAgent],
    t: int,
    n: int,
    pos: list[Cell],
    perception: Any,
) -> tuple[
    list[dict[int, Cell] | None],
    list[dict[int, int]],
    list[tuple[tuple[int, Cell], ...]],
    list[int],
]:
    """``perception.share=tracks``: each o-agent sends what it sees now and the last sighting of
    every x-agent its estimator holds within its trust horizon, with its age; a receiver takes a
    sighting fresher than its own (:func:`~sabench.perception.pool_tracks`) and hands it to its
    flow as a sighting of that age (an estimate when older than now).

    Returns:
        Per o-agent the percept's cells and their ages (received sightings older than now),
        what each sent (index, cell) and how many entries each received that were new.
    """
    held: list[dict[int, tuple[Cell, int]] | None] = []
    for k, own in enumerate(seen):
        if own is None:
            held.append(None)
            continue
        mine = {i: (cell, 0) for i, cell in own.items()}
        agent = agents[k]
        for i, track in getattr(agent.estimator, "tracks", {}).items():
            age = t - track.t
            if i < n and i not in mine and 0 < age <= agent.trust_horizon:
                mine[i] = (track.cell, age)
        held.append(mine)
    merged, sent3, new = pool_tracks(held, pos, n, perception.range, perception.budget_cells)
    visible: list[dict[int, Cell] | None] = []
    ages: list[dict[int, int]] = []
    for k, out in enumerate(merged):
        if out is None:
            visible.append(None)
            ages.append({})
            continue
        before = held[k] or {}
        cells = {
            i: cell for i, (cell, age) in out.items() if age == 0 or before.get(i) != (cell, age)
        }
        visible.append(cells)
        ages.append({i: out[i][1] for i in cells if out[i][1] > 0})
    sent = [tuple((i, cell) for i, cell, _age in items) for items in sent3]
    return visible, ages, sent, new


def mark_received(
    row: np.ndarray,
    pos: Cell,
    own: dict[int, Cell] | None,
    merged: dict[int, Cell] | None,
    radius: int,
    ages: dict[int, int] | None = None,
) -> None:
    """Mark in an o-agent's observation ``row`` the cells it received from teammates (in
    ``merged``, not in ``own``, sensed now: an older sighting is an estimate) that lie inside
    its window: a DQN reads them as it reads the agents it sees."""
    if own is None or merged is None:
        return
    w = 2 * radius + 1
    for i, (r, c) in merged.items():
        if i in own or (ages and ages.get(i)):
            continue
        dr, dc = r - pos[0], c - pos[1]
        if -radius <= dr <= radius and -radius <= dc <= radius:
            row[(dr + radius) * w + dc + radius] = 1.0


def unscan(
    row: np.ndarray, pos: Cell, own: dict[int, Cell], kept: dict[int, Cell], radius: int
) -> None:
    """Clear from an o-agent's observation ``row`` the agents sensed outside its paid window
    (``own`` minus ``kept``): the vector marks only what reaches it (agents stand on free cells,
    so a cleared cell is 0 unless a kept agent shares it)."""
    w = 2 * radius + 1
    held = set(kept.values())
    for i, (r, c) in own.items():
        if i not in kept and (r, c) not in held:
            row[(r - pos[0] + radius) * w + c - pos[1] + radius] = 0.0


def _sensing_cost(
    tally: _Tally,
    window: Window,
    pos: Cell,
    cells: list[Cell | None],
    me: int,
    blocked: bytes,
    width: int,
) -> None:
    """One step's window cells and the line-of-sight cells checked for every agent inside
    (an o-agent that has left the grid is not)."""
    if window.blind:
        tally.blind_steps += 1
        return
    tally.window_cells += window.cells
    tally.reach_sum += window.reach
    here = (pos[0] + 1) * width + pos[1] + 1
    for index, cell in enumerate(cells):
        if index == me or cell is None:
            continue
        dr, dc = cell[0] - pos[0], cell[1] - pos[1]
        if not window.contains(dr, dc):
            continue
        for off in sight_offsets(dr, dc, width):
            tally.los_cells += 1
            if blocked[here + off]:
                break


def _agent_row(
    base: dict[str, Any],
    k: int,
    tally: _Tally,
    agent: SituationalAgent,
    shortest: int,
) -> dict[str, Any]:
    """One o-agent's row of ``oagents.csv``: today's per-agent columns and its team columns."""
    steps = tally.steps
    counts = tally.counts
    return {
        **base,
        "oagent": k,
        "success": tally.arrived,
        "steps": steps,
        "shortest_path": shortest,
        "detour": steps - shortest if tally.arrived else float("nan"),
        "collisions": sum(counts.values()),
        **{f"collisions_{kind}": counts[kind] for kind in ("agent", "obstacle", "wall")},
        "route_changes": tally.route_changes,
        **{f"steps_{name}": agent.branch_counts[i] for i, name in enumerate(BRANCH_NAMES)},
        "sensing_cells": tally.window_cells + tally.los_cells,
        "sensing_window_cells": tally.window_cells,
        "sensing_los_cells": tally.los_cells,
        "sensing_blind_steps": tally.blind_steps,
        "sensing_reach_mean": tally.reach_sum / max(steps, 1),
        "estimator_calls": agent.estimator_calls,
        "estimate_checks": tally.checks,
        "estimate_hits": tally.hits,
        "forced_steps": getattr(agent.controller, "forced_steps", 0),
        "decision_mem_kb": agent.memory_bytes() / 1024,
        "decision_cpu_s": tally.decision_s,
        "decision_controller_cpu_s": agent.controller_cpu_s,
        "decision_estimator_cpu_s": agent.estimator_cpu_s,
        "decision_cpu_us_per_step": 1e6 * tally.decision_s / max(steps, 1),
        "collisions_oagent": counts["oagent"],
        "comm_cells_sent": tally.comm_sent,
        "comm_cells_new": tally.comm_new,
    }


def team_row(
    base: dict[str, Any],
    rows: list[dict[str, Any]],
    makespan: int,
    sample: Any,
    decision_s: float,
) -> dict[str, Any]:
    """The team's row of ``episodes.csv``: the o-agents' columns summed, and the team metrics.

    ``success`` is ``csr`` (every o-agent arrived), ``steps`` the makespan, ``shortest_path``
    the sum of the o-agents' shortest paths and ``detour`` ``sum_of_costs - shortest_path`` when
    every one arrived. An o-agent's cost is its arrival step, or the step limit if it did not
    arrive; a meeting of two o-agents counts once for each.
    """
    total = {c: sum(r[c] for r in rows) for c in SUMMED}
    agent_steps = sum(r["steps"] for r in rows)
    reach = sum(r["sensing_reach_mean"] * r["steps"] for r in rows)
    csr = all(r["success"] for r in rows)
    costs = sum(r["steps"] for r in rows)  # an o-agent that did not arrive ran to the limit
    shortest = sum(r["shortest_path"] for r in rows)
    row: dict[str, Any] = {
        **base,
        "success": csr,
        "steps": makespan,
        "shortest_path": shortest,
        "detour": costs - shortest if csr else float("nan"),
        **{c: total[c] for c in SUMMED[:8]},
        **{c: total[c] for c in SUMMED[8:12]},
        "sensing_reach_mean": reach / max(agent_steps, 1),
        **{c: total[c] for c in SUMMED[12:]},
        "decision_cpu_us_per_step": 1e6 * decision_s / max(agent_steps, 1),
        **process_columns(sample, decision_s),
        "collisions_oagent": sum(r["collisions_oagent"] for r in rows),
        "csr": csr,
        "isr": sum(bool(r["success"]) for r in rows) / len(rows),
        "makespan": makespan,
        "sum_of_costs": costs,
        "comm_cells_sent": sum(r["comm_cells_sent"] for r in rows),
        "comm_cells_new": sum(r["comm_cells_new"] for r in rows),
    }
    return row
