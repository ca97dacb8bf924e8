"""``task=horizon``: how far ahead an estimator can be trusted (paper Sec. IV-C, Fig. 6).

Held-out x-agent trajectories of the run's world settings (the ``test`` split of the master seed:
the same trajectories for every estimator, none of them seen in training) are played step by
step. The estimator observes the x-agent at every step, as when it is in sight, and, as in
navigation (:class:`~sabench.controllers.flow.SituationalAgent` asks for a prediction at every
step where an x-agent is observed), its rollout is requested at every step from
``min_history - 1`` on while ``t + H`` is inside the trajectory. :meth:`Estimator.rollout
<sabench.estimators.base.Estimator.rollout>` recomputes it only every ``update_every`` steps and
hands back the held one in between, so with ``update_every = n > 1`` the rollout in use at step
``t`` is ``lag = 0 .. n - 1`` steps old (paper Sec. III-A: predict ``n`` steps, update every ``n``).

With gaps (``horizon_study.scan_every > 1`` or ``detect_prob < 1``; a
:class:`~sabench.estimators.data.GapModel` drawn per trajectory from the master seed) the
estimator observes the x-agent only at the steps it is seen, the rollout is requested at those
steps from the ``min_history``-th sighting on, and every later step is scored against the true
cell, seen or not: ``horizon`` ``h`` is then ``h`` steps after a sighting of a track with gaps,
what the loop's estimating branch uses ``h`` steps after the last sighting.

Anchors are the steps whose rollout is scored: every ``anchor_every`` steps from the first
request (``horizon_study.anchor_every``, default 1: every step). ``anchor_every`` must share no
factor with ``update_every`` (1 shares none with anything): otherwise every anchor would meet a
rollout of the same few ages (``anchor_every = update_every`` only fresh ones) and the table would
hide what ``update_every`` costs. At an anchor, ``h`` counts steps after ``t``: step ``t + h`` is
the rollout's horizon ``h + lag`` and only ``h <= H - lag`` is predicted, so at ``h > H - n + 1``
only the younger rollouts are scored (the ``n`` column of ``horizons.csv`` says how many samples
each horizon has). For each horizon ``h`` are scored: the predicted action (argmax of the action
distribution) against the true move at ``t + h``, the mode of the cell distribution against the
true cell, their Manhattan distance, and the risk events of :mod:`sabench.risk`. CIs are
cluster-bootstrap intervals over trajectories.

Costs (thread CPU, :func:`time.thread_time`): ``observe_us`` per observation (one per step);
``rollout_us`` per *computed* rollout, all ``H`` cell distributions made (``horizons.csv``'s
``rollout_cpu_us``; requests answered with the held rollout are not in it); ``rollout_step_us``
per *step* with a rollout request, computed or held (what ``update_every`` saves shows here);
``step_us`` = ``observe_us + rollout_step_us``; ``rollouts`` (computed) and ``rollout_requests``
(steps) are counts over all trajectories.

Files of a horizon job: ``horizons.csv`` (one row per horizon), ``horizon_episodes.csv`` (per
trajectory and horizon, for paired comparisons), ``metadata.json`` (the cost figures under
``cost``), ``status.json``.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pandas as pd

from sabench.config import HorizonSettings
from sabench.conformal.study import COLUMNS as COVERAGE_COLUMNS
from sabench.conformal.study import CoverageScorer
from sabench.estimators.base import Estimator, Rollout
from sabench.estimators.data import SPLITS, GapModel, XAgentSim, seen_mask, split_seed
from sabench.percept import Briefing
from sabench.risk import RiskModel, cluster_bootstrap, horizon_risk
from sabench.types import MOVES

#: The last word of the entropy of a study trajectory's gaps (b"gaps").
GAP_SALT = int.from_bytes(b"gaps", "little")


def check_phase(anchor_every: int, update_every: int) -> None:
    """Refuse anchors that would meet rollouts of only some ages.

    With rollouts refreshed every ``update_every`` steps, anchors every ``anchor_every`` steps see
    every age ``0 .. update_every - 1`` equally often only if the two share no factor.

    Raises:
        ValueError: if ``gcd(anchor_every, update_every) > 1``.
    """
    if math.gcd(anchor_every, update_every) > 1:
        raise ValueError(
            f"'horizon_study.anchor_every' ({anchor_every}) and 'estimator.update_every' "
            f"({update_every}) share a factor: every anchor would meet a rollout of the same few "
            "ages and the table would hide what update_every costs; choose an anchor_every "
            "coprime with update_every (1 always is)"
        )


def evaluate(
    estimator: Estimator,
    size: int,
    density: float,
    epsilon: float,
    policy: str,
    radius: int,
    seed: int,
    settings: HorizonSettings,
    scorer: CoverageScorer | None = None,
) -> tuple[pd.DataFrame, dict[str, float]]:
    """Score ``estimator`` on the held-out trajectories.

    The rollout is requested at every step of the study (as the decision flow asks for one at
    every step the x-agent is seen) and scored at the anchors (module docstring).

    Args:
        estimator: The estimator; its ``update_every`` sets how often a rollout is recomputed.
        size: Grid side (cells).
        density: Obstacle density.
        epsilon: x-agent randomness.
        policy: x-agent behaviour name.
        radius: Observation radius (only for the briefing).
        seed: Master seed; trajectory ``i`` is ``split_seed(seed, "test", i)``.
        settings: Trajectories, their length, ``anchor_every`` and ``min_history``.
        scorer: If given, each (anchor, horizon) is also scored against the calibrated regions
            (:mod:`sabench.conformal.study`): the columns of its ``COLUMNS`` are added.

    Returns:
        One row per (trajectory, anchor, horizon) with ``episode``, ``anchor`` (its step),
        ``horizon``, ``action_hit``, ``cell_hit``, ``manhattan`` (and the scorer's columns);
        and the estimator's cost figures (thread CPU in µs:
        ``observe_us`` per step, ``rollout_us`` per computed rollout, ``rollout_step_us`` per
        step with a rollout request, ``step_us`` their sum; counts ``rollouts`` computed,
        ``rollout_requests``, ``anchors``; ``memory_kb``).

    Raises:
        ValueError: if ``settings.anchor_every`` shares a factor with ``update_every``.
    """
    check_phase(settings.anchor_every, estimator.update_every)
    H = estimator.horizon
    length = settings.length or 4 * size
    gaps = GapModel(settings.scan_every, float(settings.detect_prob))
    gapped = gaps != GapModel()
    rows: list[tuple[float, ...]] = []
    observe_s = computed_s = held_s = 0.0
    n_observe = n_requests = n_computed = n_anchors = 0
    memory = 0
    clock = time.thread_time
    for episode in range(settings.episodes):
        sim = XAgentSim(size, density, epsilon, policy, split_seed(seed, "test", episode))
        world = sim.map
        start = divmod(sim.world.starts[0], size)
        goal = divmod(sim.world.goals[0], size)
        estimator.reset(Briefing(world, start, goal, radius), sim if estimator.privileged else None)  # type: ignore[arg-type]
        cells = [divmod(sim.cell, size)]
        anchors: list[tuple[int, Rollout, int]] = []
        seen = np.ones(length + 1, dtype=bool)
        if gapped:
            rng = np.random.default_rng([seed, SPLITS["test"], episode, GAP_SALT])
            seen = seen_mask(gaps, length + 1, rng)
        sightings = 0
        requests = 0
        for t in range(length + 1):
            if t > 0:
                cells.append(divmod(sim.step(), size))
            if not seen[t]:
                continue
            t0 = clock()
            estimator.observe(t, {0: cells[t]})
            observe_s += clock() - t0
            n_observe += 1
            sightings += 1
            if sightings < settings.min_history or t + H > length:
                continue
            calls = estimator.calls
            t0 = clock()
            rollout = estimator.rollout(0, t)
            if rollout is None:  # cannot happen: the x-agent was observed at this very step
                raise RuntimeError(f"{estimator.name}: no rollout at step {t}")
            _ = rollout.cells  # all H cell distributions inside the timer: the full cost
            spent = clock() - t0
            n_requests += 1
            if estimator.calls > calls:
                computed_s += spent
                n_computed += 1
            else:
                held_s += spent
            if requests % settings.anchor_every == 0:
                anchors.append((t, rollout, estimator.tracks[0].length))
            requests += 1
        memory = max(memory, estimator.memory_bytes())
        n_anchors += len(anchors)
        for t, rollout, sightings_then in anchors:
            # The rollout in use may come from an earlier observation: step t + h is then its
            # horizon h + lag, and what lies past H is not predicted.
            lag = t - rollout.origin_t
            if scorer is not None:
                scorer.reveal(t)
            for h in range(1, H + 1 - lag):
                true = cells[t + h]
                prev = cells[t + h - 1]
                move = (true[0] - prev[0], true[1] - prev[1])
                guess = rollout.mode(h + lag)
                dist = abs(guess[0] - true[0]) + abs(guess[1] - true[1])
                act = int(np.argmax(rollout.action_probs[h + lag - 1]))
                row = (episode, t, h, int(MOVES[act] == move), int(dist == 0), dist)
                if scorer is not None:
                    row += scorer.score(world, rollout, t, h, lag, true, sightings_then)
                rows.append(row)
        if scorer is not None:
            scorer.reveal(None)  # the trajectory is over: every error is revealed
    columns = ["episode", "anchor", "horizon", "action_hit", "cell_hit", "manhattan"]
    if scorer is not None:
        columns += list(COVERAGE_COLUMNS)
    table = pd.DataFrame(rows, columns=columns)
    observe_us = 1e6 * observe_s / max(n_observe, 1)
    rollout_step_us = 1e6 * (computed_s + held_s) / max(n_requests, 1)
    cost = {
        "observe_us": observe_us,
        "rollout_us": 1e6 * computed_s / max(n_computed, 1),
        "rollout_step_us": rollout_step_us,
        "step_us": observe_us + rollout_step_us,
        "rollouts": float(n_computed),
        "rollout_requests": float(n_requests),
        "anchors": float(n_anchors),
        "memory_kb": memory / 1024,
    }
    return table, cost


def horizon_table(
    samples: pd.DataFrame,
    model: RiskModel,
    seed: int,
    n_boot: int = 1000,
    coverage: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """One row per horizon: accuracies, Manhattan error, event probabilities and risk, with CIs.

    Args:
        samples: The study's samples (:func:`evaluate`).
        model: The risk model.
        seed: The bootstrap's seed.
        n_boot: Bootstrap replicates.
        coverage: With calibrated regions, the per-method and per-horizon coverage table of
            :meth:`~sabench.conformal.study.CoverageScorer.tables`: one row per (method,
            horizon) then, with its columns added.
    """
    rng = np.random.default_rng(seed)
    out = []
    for h, group in samples.groupby("horizon", sort=True):
        clusters = group["episode"].to_numpy()
        vals = group[["action_hit", "cell_hit", "manhattan"]].to_numpy(dtype=float)
        lo, hi = cluster_bootstrap(vals, clusters, rng, n_boot)
        mean = vals.mean(axis=0)
        r = horizon_risk(group["manhattan"].to_numpy(), clusters, model, rng, n_boot)
        row: dict[str, Any] = {"horizon": int(h), "n": len(group), "episodes": len(set(clusters))}
        for i, name in enumerate(("action_accuracy", "cell_accuracy", "manhattan_error")):
            row[name], row[f"{name}_lo"], row[f"{name}_hi"] = mean[i], lo[i], hi[i]
        for i, event in enumerate(model.events):
            row[f"p_{event}"] = r.probabilities[i]
            row[f"p_{event}_lo"] = r.probabilities_lo[i]
            row[f"p_{event}_hi"] = r.probabilities_hi[i]
        row["risk"], row["risk_lo"], row["risk_hi"] = r.risk, r.risk_lo, r.risk_hi
        if coverage is None:
            out.append(row)
            continue
        for c in coverage[coverage["horizon"] == h].to_dict("records"):
            method = c.pop("method")
            out.append({"method": method, **row, **{k: v for k, v in c.items() if k != "horizon"}})
    return pd.DataFrame(out)


def per_episode(samples: pd.DataFrame) -> pd.DataFrame:
    """Sums per (trajectory, horizon): the unit of paired comparisons between estimators."""
    return (
        samples.groupby(["episode", "horizon"], sort=True)
        .agg(
            n=("cell_hit", "size"),
            action_hits=("action_hit", "sum"),
            cell_hits=("cell_hit", "sum"),
            manhattan_sum=("manhattan", "sum"),
        )
        .reset_index()
    )
