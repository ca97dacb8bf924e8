"""One episode: the env simulates, the o-agent decides, and each is measured on its own."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from sabench.conformal.inloop import InloopCoverage
from sabench.controllers import BRANCH_NAMES, Branch, Briefing, Percept, SituationalAgent
from sabench.envs import COLLISION_KINDS, GridWorldEnv
from sabench.envs.sight import bresenham_between, sight_offsets
from sabench.monitor import Monitor
from sabench.percept import XAgentBelief
from sabench.runner.danger import DangerTally
from sabench.runner.labels import TIMING_COLUMNS, EpisodeLabels
from sabench.runner.scan import ScanFilter
from sabench.runner.seeding import episode_seed
from sabench.sensing import FixedSensing, SensingPolicy, Window
from sabench.types import Cell

#: The labels live in :mod:`sabench.runner.labels` (the danger tally reads them too); they are
#: re-exported here, where a row is made.
__all__ = ["TIMING_COLUMNS", "EpisodeLabels", "StepView", "run_episode"]


@dataclass(frozen=True)
class StepView:
    """What one step of an episode looked like, handed to ``run_episode``'s ``on_step`` hook.

    The decision of step ``t`` is made at the cells *before* the move (``pos``, ``x_before``);
    ``pos_after`` and ``x_after`` are where the env's step put everyone.

    Attributes:
        t: The step (0-based; the episode has ``t + 1`` steps once this one is done).
        pos: The o-agent's cell when it decided.
        pos_after: Its cell after the step.
        goal: Its goal.
        window: The window scanned at this step, relative to ``pos``
            (:class:`~sabench.sensing.Window`; blind at radius 0 or on a periodic off-step).
        sight: The line-of-sight cells the scan checked: for every x-agent inside the window,
            the Bresenham cells from ``pos`` towards it, each line up to and including its first
            obstacle (what ``sensing_los_cells`` counts).
        x_before: Every x-agent's true cell when the o-agent decided, in index order.
        x_after: Every x-agent's true cell after the step.
        in_window: The x-agents whose true cell is inside the window.
        seen: The x-agents handed to the o-agent at this step: index -> the cell it was given
            (the true cell with perfect sensors; a detection, possibly displaced or late, else).
        beliefs: ``agent.last_beliefs`` of this step (empty in the shortest branch).
        branch: The branch that decided (:data:`~sabench.controllers.BRANCH_NAMES`).
        action: The action taken (0 up, 1 left, 2 down, 3 right).
        collisions: The collisions of this step, by kind (``wall``, ``obstacle``, ``agent``).
        collisions_total: Collisions of the episode so far, this step's included.
        terminated: The o-agent reached its goal at this step.
        truncated: The step limit was reached at this step.
    """

    t: int
    pos: Cell
    pos_after: Cell
    goal: Cell
    window: Window
    sight: frozenset[Cell]
    x_before: tuple[Cell, ...]
    x_after: tuple[Cell, ...]
    in_window: frozenset[int]
    seen: Mapping[int, Cell]
    beliefs: tuple[XAgentBelief, ...]
    branch: str
    action: int
    collisions: tuple[str, ...]
    collisions_total: int
    terminated: bool
    truncated: bool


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
    on_step: Callable[[StepView], None] | None = None,
    coverage: InloopCoverage | None = None,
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
        steps_log: If given, one dict per step is appended (branch, action, the o-agent's cell
            after the step, collisions, the x-agents observed, in estimating steps the steps
            since the x-agent was seen and whether the predicted cell was right; then every
            x-agent's true cell after the step ``x_cells`` as ``"r,c;r,c"``, the reach of the
            scanned window ``radius_used`` (0: blind) and ``beliefs``: per belief handed to the
            controller, ``"i:r,c:p:a"`` joined by ``;`` - x-agent ``i``, its believed (mode)
            cell at the decision, that cell's probability and the steps since it was seen).
        inloop: If given, in-loop accuracy of the estimating branch is added up in it: steps
            since last seen -> ``[checks, hits, sum of Manhattan errors]``.
        danger: If given, each step's beliefs are checked against where the x-agents went
            (:mod:`sabench.runner.danger`).
        sensing: The policy choosing each step's scanned window (:mod:`sabench.sensing`);
            None scans the env's whole window every step (``fixed``). The choice is timed as
            decision; its cost (``sensing_cells``) is counted here from the true x-agents.
        on_step: If given, called once per step after the env's step with a :class:`StepView`
            (outside the decision timer; its time lands in the episode's CPU and wall figures).
            None (the default) computes nothing of it.
        coverage: If given (and the agent hands regions over, ``controller.belief=region``),
            every region handed over is checked against the x-agent's true cell at the step
            it is about (:mod:`sabench.conformal.inloop`), read here after the decision.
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
    act, step = agent.act, env.step
    if sensing is None:
        sensing = FixedSensing(env.radius)
    sensing.reset()
    scan = ScanFilter(env)
    cost = SensingCost(env)
    last_sensed: int | None = None
    regions = agent.regions if coverage is not None else None
    while not (terminated or truncated):
        t0 = clock()
        planned = agent.path.next_action(pos[0] * size + pos[1])
        since = None if last_sensed is None else t - last_sensed
        window = sensing.window(t, pos, planned, agent.last_beliefs, since).within(env.radius)
        decision_s += clock() - t0
        # The world's sensing, outside the decision timer: only the x-agents sensed inside the
        # window paid for at their sensing step reach the o-agent, and obs shows nothing else.
        visible, ages, obs = scan.deliver(t, pos, window, obs)
        if visible:
            last_sensed = t
        t0 = clock()
        percept = Percept(t, obs, pos, visible, ages) if ages else Percept(t, obs, pos, visible)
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
        issued = regions.issued_by(t) if regions is not None else ()
        x_now = env.xagent_pos if issued else None
        if on_step is not None:
            x_then, pos_then = tuple(env.xagent_pos), pos
        obs, _reward, terminated, truncated, info = step(action)
        if x_before is not None:
            danger.add(episode, agent.last_beliefs, pos, env.agent_pos, x_before, env.xagent_pos)  # type: ignore[union-attr]
        if x_now is not None:
            coverage.add(episode, issued, t, x_now, env.xagent_pos)  # type: ignore[union-attr]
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
                    "x_cells": ";".join(f"{r},{c}" for r, c in env.xagent_pos),
                    "radius_used": window.reach,
                    "beliefs": belief_text(agent.last_beliefs),
                }
            )
        if on_step is not None:
            inside, sight = window_sight(env, window, pos_then, x_then)
            on_step(
                StepView(
                    t=t,
                    pos=pos_then,
                    pos_after=pos,
                    goal=briefing.goal,
                    window=window,
                    sight=sight,
                    x_before=x_then,
                    x_after=tuple(env.xagent_pos),
                    in_window=inside,
                    seen=dict(visible),
                    beliefs=tuple(agent.last_beliefs),
                    branch=BRANCH_NAMES[branch],
                    action=action,
                    collisions=tuple(collided),
                    collisions_total=sum(counts.values()),
                    terminated=bool(terminated),
                    truncated=bool(truncated),
                )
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
        # Steps at which every move exceeded the risk budget (controller.max_risk); a controller
        # without a budget (a plugin's) forces none.
        "forced_steps": getattr(agent.controller, "forced_steps", 0),
        "decision_mem_kb": agent.memory_bytes() / 1024,
        "decision_cpu_s": decision_s,
        "decision_controller_cpu_s": agent.controller_cpu_s,
        "decision_estimator_cpu_s": agent.estimator_cpu_s,
        "decision_cpu_us_per_step": 1e6 * decision_s / max(t, 1),
        **process_columns(sample, decision_s),
    }
    return add_team_columns(row)


def process_columns(sample: Any, decision_s: float) -> dict[str, Any]:
    """The episode's process figures (the monitor's ``sample``), the decisions' CPU taken out
    of ``env_cpu_s``."""
    return {
        "env_cpu_s": max(sample.cpu_s - decision_s, 0.0),
        "episode_cpu_s": sample.cpu_s,
        "cpu_percent": sample.cpu_percent,
        "rss_mb": sample.rss_mb,
        "rss_peak_mb": sample.rss_peak_mb,
        "wall_s": sample.wall_s,
    }


#: Columns of episodes.csv that many o-agents add (docs/model.md "Many o-agents"); with one
#: o-agent they are 0 or equal to the single agent's value.
TEAM_COLUMNS: tuple[str, ...] = (
    "collisions_oagent",
    "csr",
    "isr",
    "makespan",
    "sum_of_costs",
    "comm_cells_sent",
    "comm_cells_new",
)


def add_team_columns(row: dict[str, Any]) -> dict[str, Any]:
    """A single o-agent's row with the team columns: one agent is the whole team."""
    success = bool(row["success"])
    row["collisions_oagent"] = 0
    row["csr"] = success
    row["isr"] = float(success)
    row["makespan"] = row["steps"]
    row["sum_of_costs"] = row["steps"]
    row["comm_cells_sent"] = 0
    row["comm_cells_new"] = 0
    return row


def belief_text(beliefs: list[XAgentBelief]) -> str:
    """``steps.csv``'s ``beliefs``: ``"i:r,c:p:a"`` per belief, joined by ``;`` (empty: none).

    ``r,c`` is the belief's mode (:meth:`~sabench.percept.XAgentBelief.mode`: the
    observed cell when seen now), ``p`` its probability to 4 significant digits, ``a`` the steps
    since the x-agent was seen (0: seen now). Under ``controller.belief=region`` every cell of a
    hidden x-agent's region has probability 1, so ``p`` is 1 and the mode its smallest cell. A
    belief with nothing predicted reads ``"i:::a"``.
    """
    parts = []
    for belief in beliefs:
        mode = belief.mode()
        if mode is None:
            parts.append(f"{belief.index}:::{belief.steps_since_seen}")
            continue
        p = 1.0 if belief.cell is not None else float(belief.cells.get(mode, 0.0))
        parts.append(f"{belief.index}:{mode[0]},{mode[1]}:{p:.4g}:{belief.steps_since_seen}")
    return ";".join(parts)


def window_sight(
    env: GridWorldEnv, window: Window, pos: Cell, xcells: tuple[Cell, ...]
) -> tuple[frozenset[int], frozenset[Cell]]:
    """The x-agents inside ``window`` around ``pos`` and the line-of-sight cells checked for them
    (each Bresenham line up to and including its first obstacle, as :class:`SensingCost` counts).
    """
    inside: set[int] = set()
    sight: set[Cell] = set()
    if window.blind:
        return frozenset(), frozenset()
    obstacles = env.obstacles
    for i, (xr, xc) in enumerate(xcells):
        dr, dc = xr - pos[0], xc - pos[1]
        if not window.contains(dr, dc):
            continue
        inside.add(i)
        for or_, oc in bresenham_between(dr, dc):
            cell = (pos[0] + or_, pos[1] + oc)
            sight.add(cell)
            if obstacles[cell]:
                break
    return frozenset(inside), frozenset(sight)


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
