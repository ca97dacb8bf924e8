"""Calibration anchors drawn as the loop draws them, and their scores.

What: per calibration trajectory (``conformal.calibration_episodes`` of the ``calib`` split,
drawn in ``conformal.data``), one anchor per track-length bin
(:data:`~sabench.conformal.mondrian.LENGTH_BINS`) and its scores at every horizon ``1..H``.

How a trajectory is seen, as in the loop:

- the x-agent walks ``entry`` steps unseen first, ``entry`` uniform on ``0..L-1`` (``L`` the
  grid side; an episode of the loop lasts about ``L`` steps and its x-agents are first seen
  anywhere in it): the track starts at a step of the x-agent's walk, not at its spawn;
- from then on the run's gap model (:class:`~sabench.estimators.data.GapModel`, ``gaps`` of the
  spec: ``sensing.k`` of ``sensing=periodic`` and ``env.detect_prob`` for a navigation run,
  ``horizon_study.scan_every`` / ``detect_prob`` for a horizon study) says which steps are
  seen; a sighting within ``estimator.max_gap`` unseen steps continues the track, as
  :meth:`Estimator.observe <sabench.estimators.base.Estimator.observe>` counts it;
- the anchor of bin ``b`` is drawn uniformly among the sightings whose track length falls in
  ``b`` and that leave ``H`` steps (from the first sighting on: a length-1 anchor is a first
  sighting, what the loop acts on right after an x-agent appears). A bin no sighting of the
  trajectory falls in gets no anchor.

Within a bin, anchors are one per trajectory, independent and exchangeable with a belief of that
bin drawn at random from a fresh trajectory seen the same way: the split-conformal guarantee
holds per (bin, horizon). The estimator observes the sightings; its rollout is requested at
every anchor (with ``update_every > 1`` at every step from the first sighting, as the flow asks
at every step, so the rollout held at an anchor is as old as in the loop: horizon ``h`` after
the anchor is the rollout's ``h + lag``, and past ``H - lag`` nothing is scored).

Per anchor and horizon: the randomized score of the true cell (draw ``u``), its score at
``u = 0`` (the regions of the loop, :mod:`sabench.conformal.regions`), the Manhattan error of
the mode, and, for the loop's regions, the exact mean region size per bin at every score
(:class:`~sabench.conformal.scores.SizeTally` at ``u = 0``) and over all bins.
"""

from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np
from tqdm import tqdm

from sabench.conformal.mondrian import LENGTH_BINS, length_bin
from sabench.conformal.scores import Ranking, SizeTally
from sabench.estimators.base import Estimator
from sabench.estimators.data import GapModel, XAgentSim, seen_mask, split_seed
from sabench.percept import Briefing
from sabench.progress import ProgressLines

#: Salt of the uniform draws of the calibration anchors and scores (beside the split's own).
DRAWS_SALT = 4041
#: Salt of the calibration trajectories' gaps.
GAPS_SALT = 4042


def gap_model(spec: dict[str, Any]) -> GapModel:
    """The spec's gap model (every step seen when it names none)."""
    gaps = spec.get("gaps") or {}
    return GapModel(int(gaps.get("scan_every", 1)), float(gaps.get("detect_prob", 1.0)))


def track_lengths(steps: list[int], max_gap: int) -> list[int]:
    """The track length at each sighting step (ascending), a gap of more than ``max_gap``
    unseen steps starting a new track (:meth:`Estimator.observe`'s rule)."""
    out: list[int] = []
    last = None
    for t in steps:
        out.append(out[-1] + 1 if last is not None and t - last - 1 <= max_gap else 1)
        last = t
    return out


def score_anchors(
    estimator: Estimator, spec: dict[str, Any], progress: bool = True
) -> tuple[dict[str, np.ndarray], float]:
    """Draw and score every anchor of the spec's calibration trajectories (module docstring).

    Returns:
        The arrays of a :class:`~sabench.conformal.calibration.Calibration` (rows: anchors,
        trajectory-major, bins in order): ``scores``, ``scores0``, ``manhattan`` ``(N, H)``,
        ``group``, ``trajectory``, ``length``, ``free_cells`` ``(N,)``, ``region_sizes``,
        ``pooled_sizes`` ``(N, H)``, ``reachable`` ``(H,)``; and the seconds it took.

    Raises:
        ValueError: if the trajectories are too short for the horizon.
    """
    H = estimator.horizon
    world_spec = spec["world"]
    size = int(world_spec["size"])
    length = int(spec["length"])
    if length < H + 1:
        raise ValueError(f"calibration trajectories of {length} steps are too short for H={H}")
    n = int(spec["episodes"])
    seed = int(spec["seed"])
    gaps = gap_model(spec)
    gapped = gaps != GapModel()
    every = estimator.update_every
    B = len(LENGTH_BINS)
    rows: list[tuple[int, int, int, int]] = []  # (trajectory, bin, track length, free cells)
    scores: list[np.ndarray] = []
    scores0: list[np.ndarray] = []
    manhattan: list[np.ndarray] = []
    tallies = [[SizeTally() for _ in range(H)] for _ in range(B)]
    reachable = np.zeros(H)
    started = time.time()
    bar = tqdm(
        total=n,
        desc=f"calibrate {estimator.name}",
        unit="trajectory",
        disable=not (progress and sys.stderr.isatty()),
    )
    lines = ProgressLines(f"calibrate {estimator.name}", n, "trajectories", enabled=progress)
    for i in range(n):
        draws = np.random.default_rng([seed, DRAWS_SALT, i])
        sim = XAgentSim(
            size,
            float(world_spec["obstacle_density"]),
            float(world_spec["epsilon"]),
            str(world_spec["xagent_policy"]),
            split_seed(seed, "calib", i),
        )
        world = sim.map
        entry = int(draws.integers(max(min(size, length - H), 1)))
        seen = np.zeros(length + 1, dtype=bool)
        seen[entry] = True
        if gapped:
            gap_rng = np.random.default_rng([seed, GAPS_SALT, i])
            seen[entry:] = seen_mask(gaps, length + 1 - entry, gap_rng)
        else:
            seen[entry:] = True
        steps = np.flatnonzero(seen).tolist()
        lengths = dict(zip(steps, track_lengths(steps, estimator.max_gap), strict=True))
        anchors: dict[int, int] = {}  # step -> bin
        for b in range(B):
            fits = [t for t in steps if t + H <= length and length_bin(lengths[t]) == b]
            if fits:
                anchors[fits[int(draws.integers(len(fits)))]] = b
        start, goal = divmod(sim.world.starts[0], size), divmod(sim.world.goals[0], size)
        estimator.reset(Briefing(world, start, goal, 0), sim if estimator.privileged else None)  # type: ignore[arg-type]
        cells = [divmod(sim.cell, size)]
        held = {}
        for t in range(max(anchors, default=entry) + H + 1):
            if t > 0:
                cells.append(divmod(sim.step(), size))
            if t > max(anchors, default=-1):
                continue
            if seen[t]:
                estimator.observe(t, {0: cells[t]})
            # With update_every = 1 only the anchors' own requests make the rollouts scored
            # (each is fresh); otherwise every step asks, as the flow does.
            if t >= entry and (every > 1 or t in anchors):
                rollout = estimator.rollout(0, t)
                if t in anchors:
                    held[t] = rollout
        free = int(world.free.shape[0])
        for t in sorted(anchors, key=anchors.__getitem__):  # bins in order
            b, rollout = anchors[t], held[t]
            assert rollout is not None  # the x-agent was seen at the anchor itself
            lag = t - rollout.origin_t
            here = cells[t]
            d = world.field_to(here[0] * size + here[1]).distances()
            row = np.full(H, np.nan)
            row0 = np.full(H, np.nan)
            err = np.full(H, -1, dtype=np.int64)
            for h in range(1, H + 1):
                u = draws.random()
                reachable[h - 1] += np.count_nonzero((d >= 0) & (d <= h) & (d % 2 == h % 2))
                if h + lag > H:
                    continue
                true = cells[t + h]
                ranking = Ranking(rollout.cell_dist(h + lag), rollout.origin, world)
                row[h - 1] = ranking.score(true, u)
                row0[h - 1] = ranking.score(true, 0.0)
                guess = rollout.mode(h + lag)
                err[h - 1] = abs(guess[0] - true[0]) + abs(guess[1] - true[1])
                tallies[b][h - 1].add(ranking, 0.0)
            rows.append((i, b, lengths[t], free))
            scores.append(row)
            scores0.append(row0)
            manhattan.append(err)
        bar.update(1)
        lines.update(i + 1)
    bar.close()
    lines.close(n)
    meta = np.array(rows, dtype=np.int64).reshape(-1, 4)
    s0 = np.array(scores0).reshape(-1, H)
    group = meta[:, 1]
    region = np.full(s0.shape, np.nan)
    pooled = np.full(s0.shape, np.nan)
    for h in range(H):
        scored = ~np.isnan(s0[:, h])
        qs = s0[scored, h]
        total = np.zeros(qs.shape)
        for b in range(B):
            tally = tallies[b][h]
            if not len(tally):
                continue
            mine = scored & (group == b)
            region[mine, h] = tally.mean(s0[mine, h])
            total += len(tally) * tally.mean(qs)
        pooled[scored, h] = total / max(int(scored.sum()), 1)
    arrays = {
        "scores": np.array(scores).reshape(-1, H),
        "scores0": s0,
        "manhattan": np.array(manhattan, dtype=np.int64).reshape(-1, H),
        "group": group,
        "trajectory": meta[:, 0],
        "length": meta[:, 2],
        "free_cells": meta[:, 3],
        "region_sizes": region,
        "pooled_sizes": pooled,
        "reachable": reachable / max(meta.shape[0], 1),
    }
    return arrays, time.time() - started
