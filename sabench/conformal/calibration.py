"""Calibrations: an estimator's conformity scores on a split of its own, saved and found by key.

A calibration plays ``conformal.calibration_episodes`` x-agent trajectories of the ``calib``
split (seeds disjoint from the ``train``, ``val`` and ``test`` splits by construction) in the
calibration world (``conformal.data``). As in the horizon study, the estimator observes every
step and its rollout is requested at every step from ``min_history - 1`` on; one anchor per
trajectory, drawn uniformly among the steps with ``H`` steps left, is scored, so the calibration
samples are independent and exchangeable with an anchor drawn at random from a test trajectory
(the split-conformal guarantee holds per horizon, not only asymptotically). Per anchor and
horizon it keeps:

- the randomized score of the true cell (:mod:`sabench.conformal.scores`);
- the Manhattan error of the distribution's mode (the prediction risk ``R(h)`` of
  ``trust_horizon=auto``);
- the mean region size over the anchors at every threshold a run can use: each calibration
  score of the horizon (every threshold of the split and adaptive methods is one of them) and
  :data:`~sabench.conformal.scores.MAX_SCORE` (every free cell), counted exactly
  (:class:`~sabench.conformal.scores.SizeTally`, the same draws ``u`` as the scores, so it is
  what ``horizons.csv``'s ``region_cells`` measures on the test trajectories); and the size of
  the x-agent's reachable set (free cells within ``h`` steps of the same parity), for the
  region reading of ``trust_horizon=auto``.

Files: ``<dir>/<key>.npz`` (the arrays, scores and sizes in float64: a score of ``1 - 1e-9``
must not round to 1 and tie with the zero-probability tail) and ``<dir>/<key>.json`` (the key,
the spec that made it, the code version and the SHA-256 of the arrays). A file of an older
calibration version (float32 scores, sizes on a grid of thresholds) is refused with a line
that says to remake it; its key differs anyway (the version is part of the spec). The key
(``calib-<12 hex>``) hashes the estimator's settings (and its model's key, if it has a model),
the calibration world, the number of trajectories, their seed and length: loading refuses a
file made for another model or config. A GRU's calibration is saved beside its model; every
estimator's is looked for in the model folders (``estimator.model_dir``, ``baselines/models``,
``outputs/models``).
"""

from __future__ import annotations

import io
import json
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from tqdm import tqdm

from sabench import models
from sabench.conformal.scores import MAX_SCORE, Ranking, SizeTally, conformal_quantile
from sabench.conformal.settings import ConformalConfig
from sabench.errors import ModelError
from sabench.estimators.base import Estimator
from sabench.estimators.data import XAgentSim, split_seed
from sabench.io import atomic_write_bytes, atomic_write_json, sha256
from sabench.percept import Briefing
from sabench.progress import ProgressLines
from sabench.risk import RiskModel, classify, risk, trust_horizon
from sabench.types import KEY_NEUTRAL_KEYS

#: The threshold grid of version-1 calibrations, whose region sizes were read at the grid point
#: at or below the threshold (an under-count). Nothing here uses it any more; kept only so that
#: code importing it still imports.
Q_GRID = np.linspace(0.0, 2.0, 201)
#: Bump when what a calibration holds or how it is made changes (2: float64 scores, exact
#: region sizes at every calibration score).
CALIBRATION_VERSION = 2
#: Arrays of a calibration file and the dtype each must have.
_ARRAYS: dict[str, type] = {
    "scores": np.float64,
    "manhattan": np.int16,
    "region_sizes": np.float64,
    "reachable": np.float64,
}
#: Salt of the uniform draws of the calibration anchors and scores (beside the split's own).
_DRAWS = 4041


@dataclass
class Calibration:
    """An estimator's calibration (module docstring).

    Attributes:
        key: ``calib-<12 hex>``.
        spec: What made it.
        scores: ``(n, H)`` randomized scores of the true cell (NaN where not predicted), float64.
        manhattan: ``(n, H)`` Manhattan error of the mode (-1 where not predicted).
        region_sizes: ``(n + 1, H)`` mean region size in cells over the anchors of horizon
            ``h``: row ``i < n`` at the threshold ``scores[i, h]`` (NaN where that is NaN), row
            ``n`` at :data:`~sabench.conformal.scores.MAX_SCORE` (every free cell).
        reachable: ``(H,)`` mean size of the x-agent's reachable set (cells).
        info: Provenance (code version, when made, how long it took).
    """

    key: str
    spec: dict[str, Any]
    scores: npt.NDArray[np.float64]
    manhattan: npt.NDArray[np.int64]
    region_sizes: npt.NDArray[np.float64]
    reachable: npt.NDArray[np.float64]
    info: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None

    @property
    def horizon(self) -> int:
        """``H``."""
        return int(self.scores.shape[1])

    def thresholds(self, alpha: float) -> npt.NDArray[np.float64]:
        """The split-conformal threshold of every horizon at level ``1 - alpha``, ``(H,)``."""
        return np.array([conformal_quantile(col, alpha) for col in self.scores.T])

    def region_cells(self, alpha: float) -> npt.NDArray[np.float64]:
        """Mean region size per horizon at level ``1 - alpha`` on the calibration anchors, in
        cells, ``(H,)``: exact, since every threshold is a calibration score (or no cell, or
        every cell) and the size at each score is kept."""
        return np.array([self.cells_at(h, q) for h, q in enumerate(self.thresholds(alpha), 1)])

    def cells_at(self, h: int, q: float) -> float:
        """Mean region size (cells) of horizon ``h`` (``1..H``) at threshold ``q``, one of the
        thresholds a run can use: a score of that horizon, ``MAX_SCORE`` or below 0.

        Raises:
            ValueError: if ``q`` is none of them (a threshold from another calibration).
        """
        if q < 0.0:
            return 0.0
        if q >= MAX_SCORE:
            return float(self.region_sizes[-1, h - 1])
        hit = np.flatnonzero(self.scores[:, h - 1] == q)
        if not hit.size:
            raise ValueError(f"threshold {q!r} is no calibration score of horizon {h}")
        return float(self.region_sizes[hit[0], h - 1])

    def risk(self, model: RiskModel) -> npt.NDArray[np.float64]:
        """The prediction risk ``R(h)`` per horizon on the calibration anchors, ``(H,)``."""
        out = []
        for col in self.manhattan.T:
            d = col[col >= 0]
            events = classify(d, model.near_distance)
            probs = np.bincount(events, minlength=3)[:3] / max(d.size, 1)
            out.append(risk(probs, model.severities))
        return np.array(out)

    def trust_distribution(self, model: RiskModel) -> int:
        """The ``auto`` trust horizon under ``belief=distribution``: the largest age ``a`` with
        ``R(a' + 1) <= R_max`` for every ``a' <= a`` (0 when even ``R(1)`` fails)."""
        return max(trust_horizon(self.risk(model).tolist(), model.threshold) - 1, 0)

    def trust_region(self, alpha: float) -> int:
        """The ``auto`` trust horizon under ``belief=region``: the largest age ``a`` whose
        next-cell regions (horizons ``a' + 1 <= a + 1``) are smaller than the reachable set."""
        smaller = self.region_cells(alpha) < self.reachable
        h = 0
        while h < self.horizon and smaller[h]:
            h += 1
        return max(h - 1, 0)


def calibration_spec(
    estimator_cfg: Any, conformal: ConformalConfig, size: int, length: int, min_history: int
) -> dict[str, Any]:
    """Everything that changes a calibration (its key is a hash of this)."""
    est = {k: v for k, v in asdict(estimator_cfg).items() if k not in KEY_NEUTRAL_KEYS}
    model = None
    if hasattr(estimator_cfg, "model_path"):
        model = Path(estimator_cfg.model_path()).stem
    return {
        "version": CALIBRATION_VERSION,
        "estimator": est,
        "model": model,
        "world": conformal.world(size),
        "episodes": conformal.calibration_episodes,
        "seed": conformal.seed,
        "length": length,
        "min_history": min_history,
    }


def calibration_key(spec: dict[str, Any]) -> str:
    """``calib-<12 hex>`` of a spec."""
    return models.model_key("calib", spec)


def calibrate(estimator: Estimator, spec: dict[str, Any], progress: bool = True) -> Calibration:
    """Score ``estimator`` on the calibration split described by ``spec``.

    With ``progress``, a bar over the trajectories on a terminal, else a plain line now and
    then (:class:`~sabench.progress.ProgressLines`).

    Raises:
        ValueError: if the trajectories are too short for the horizon and ``min_history``.
    """
    H = estimator.horizon
    world_spec = spec["world"]
    size = int(world_spec["size"])
    length, first = int(spec["length"]), int(spec["min_history"]) - 1
    if length < first + H:
        raise ValueError(f"calibration trajectories of {length} steps are too short for H={H}")
    n = int(spec["episodes"])
    every = estimator.update_every
    scores = np.full((n, H), np.nan)
    manhattan = np.full((n, H), -1, dtype=np.int64)
    tallies = [SizeTally() for _ in range(H)]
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
        seed = split_seed(int(spec["seed"]), "calib", i)
        draws = np.random.default_rng([int(spec["seed"]), _DRAWS, i])
        anchor = first + int(draws.integers(length - H - first + 1))
        sim = XAgentSim(
            size,
            float(world_spec["obstacle_density"]),
            float(world_spec["epsilon"]),
            str(world_spec["xagent_policy"]),
            seed,
        )
        world = sim.map
        start, goal = divmod(sim.world.starts[0], size), divmod(sim.world.goals[0], size)
        estimator.reset(Briefing(world, start, goal, 0), sim if estimator.privileged else None)  # type: ignore[arg-type]
        cells = [divmod(sim.cell, size)]
        rollout = None
        for t in range(anchor + H + 1):
            if t > 0:
                cells.append(divmod(sim.step(), size))
            if t > anchor:
                continue
            estimator.observe(t, {0: cells[t]})
            # Requested every step as in the study; with update_every = 1 only the anchor's
            # request makes the rollout scored (each one is fresh), so the others are skipped.
            if t >= first and (every > 1 or t == anchor):
                rollout = estimator.rollout(0, t)
        assert rollout is not None  # anchor >= first: requested at the anchor itself
        lag = anchor - rollout.origin_t
        here = cells[anchor]
        dist_from = world.field_to(here[0] * size + here[1]).distances()
        for h in range(1, H + 1):
            us = draws.random()
            d = dist_from
            reachable[h - 1] += np.count_nonzero((d >= 0) & (d <= h) & (d % 2 == h % 2))
            if h + lag > H:
                continue
            true = cells[anchor + h]
            dist = rollout.cell_dist(h + lag)
            ranking = Ranking(dist, rollout.origin, world)
            scores[i, h - 1] = ranking.score(true, us)
            guess = rollout.mode(h + lag)
            manhattan[i, h - 1] = abs(guess[0] - true[0]) + abs(guess[1] - true[1])
            tallies[h - 1].add(ranking, us)
        bar.update(1)
        lines.update(i + 1)
    bar.close()
    lines.close(n)
    sizes = np.full((n + 1, H), np.nan)
    for h, tally in enumerate(tallies):
        scored = ~np.isnan(scores[:, h])
        sizes[np.append(scored, True), h] = tally.mean(np.append(scores[scored, h], MAX_SCORE))
    info = {
        "made": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "seconds": round(time.time() - started, 2),
        "code": {"sabench": _version(), "git": _git()},
        "estimator": estimator.name,
    }
    return Calibration(calibration_key(spec), spec, scores, manhattan, sizes, reachable / n, info)


def save(calibration: Calibration, folder: Path) -> Path:
    """Write ``<folder>/<key>.npz`` then its sidecar ``<key>.json`` (atomically, sidecar last)."""
    path = Path(folder) / f"{calibration.key}.npz"
    buf = io.BytesIO()
    np.savez_compressed(
        buf,
        scores=calibration.scores.astype(np.float64),
        manhattan=calibration.manhattan.astype(np.int16),
        region_sizes=calibration.region_sizes.astype(np.float64),
        reachable=calibration.reachable.astype(np.float64),
    )
    atomic_write_bytes(path, buf.getvalue())
    sidecar = {
        "key": calibration.key,
        "kind": "calib",
        "spec": calibration.spec,
        "sha256": sha256(path),
        **calibration.info,
    }
    atomic_write_json(path.with_suffix(".json"), sidecar)
    calibration.path = path
    return path


def load(path: Path, spec: dict[str, Any]) -> Calibration:
    """The calibration at ``path`` (``.npz``), after checking it was made for ``spec``.

    Raises:
        ModelError: if the sidecar is missing or unreadable, was made by an older calibration
            version, names another model or config, or the arrays are missing, changed since
            they were saved, stored in another dtype (float32 scores) or do not fit the horizon.
    """
    path = Path(path)
    sidecar_path = path.with_suffix(".json")
    if not sidecar_path.exists():
        raise ModelError(f"{path}: no sidecar {sidecar_path.name}; remake it with sabench.train")
    try:
        sidecar = json.loads(sidecar_path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ModelError(f"{sidecar_path}: unreadable sidecar ({err}); delete both files") from None
    want = calibration_key(spec)
    made = sidecar.get("spec", {}).get("version")
    if made != CALIBRATION_VERSION:
        raise ModelError(
            f"{path}: a calibration of version {made} (float32 scores, region sizes on a grid); "
            f"this sabench reads version {CALIBRATION_VERSION}: remake it with `python -m "
            "sabench.train estimator=NAME` (or delete both files to have it made on demand)"
        )
    if sidecar.get("key") != want or calibration_key(sidecar.get("spec", {})) != want:
        theirs = sidecar.get("spec", {})
        differ = sorted(k for k in set(spec) | set(theirs) if spec.get(k) != theirs.get(k))
        raise ModelError(
            f"{path}: the calibration was made for another model or config (it has key "
            f"{sidecar.get('key')!r}, this run asks for {want!r}; differing: {differ}); remake it "
            "with `python -m sabench.train estimator=NAME`"
        )
    if not path.exists() or sha256(path) != sidecar.get("sha256"):
        raise ModelError(f"{path}: missing or changed since it was saved; delete both files")
    with np.load(path) as arrays:
        for name, dtype in _ARRAYS.items():
            if name not in arrays.files or arrays[name].dtype != dtype:
                got = arrays[name].dtype if name in arrays.files else "missing"
                raise ModelError(
                    f"{path}: array {name!r} is {got}, a calibration of version "
                    f"{CALIBRATION_VERSION} stores {np.dtype(dtype)}; remake it with `python -m "
                    "sabench.train estimator=NAME`"
                )
        scores = arrays["scores"]
        out = Calibration(
            want,
            spec,
            scores,
            arrays["manhattan"].astype(np.int64),
            arrays["region_sizes"],
            arrays["reachable"],
            {k: v for k, v in sidecar.items() if k not in ("key", "kind", "spec", "sha256")},
            path,
        )
    if out.region_sizes.shape != (scores.shape[0] + 1, scores.shape[1]):
        raise ModelError(f"{path}: region sizes of shape {out.region_sizes.shape} do not fit")
    if scores.shape[1] != int(spec["estimator"].get("horizon", scores.shape[1])):
        raise ModelError(f"{path}: holds {scores.shape[1]} horizons, the estimator has another H")
    return out


def find(key: str, model_dir: str | None) -> Path | None:
    """The first ``<dir>/<key>.npz`` or sidecar in the model folders, or None."""
    for d in models.search_dirs(model_dir):
        if (d / f"{key}.npz").exists() or (d / f"{key}.json").exists():
            return d / f"{key}.npz"
    return None


def obtain(
    estimator_cfg: Any,
    conformal: ConformalConfig,
    size: int,
    length: int,
    min_history: int,
    estimator: Estimator | None = None,
    out: Path | None = None,
) -> Calibration:
    """The calibration of these settings: loaded, or made (and saved) if missing and allowed.

    Args:
        estimator_cfg: The estimator's config.
        conformal: The ``conformal`` block.
        size: The run's grid side (the calibration world's, where ``conformal.data.size`` is null).
        length: Steps per calibration trajectory.
        min_history: Observations before the first rollout request.
        estimator: The estimator to calibrate if one must be made (built from the config if None).
        out: Where a new calibration goes (default: beside the GRU's model, else outputs/models).

    Raises:
        ModelError: if a file is broken or mismatched, or none exists and
            ``conformal.calibrate_if_missing`` is false.
    """
    spec = calibration_spec(estimator_cfg, conformal, size, length, min_history)
    key = calibration_key(spec)
    model_dir = getattr(estimator_cfg, "model_dir", None)
    path = find(key, model_dir)
    if path is not None:
        return load(path, spec)
    if not conformal.calibrate_if_missing:
        raise ModelError(
            f"no calibration {key} for estimator={estimator_cfg.name} in "
            f"{[str(d) for d in models.search_dirs(model_dir)]}; run `python -m sabench.train "
            f"estimator={estimator_cfg.name}` or set conformal.calibrate_if_missing=true"
        )
    if out is None:
        out = models.TRAINED_MODELS
    print(
        f"sabench: no calibration {key} for estimator={estimator_cfg.name}: making it now "
        f"({conformal.calibration_episodes} trajectories) into {out}",
        file=sys.stderr,
        flush=True,
    )
    calibration = calibrate(estimator if estimator is not None else estimator_cfg.build(), spec)
    save(calibration, out)
    return calibration


def obtain_for(cfg: Any, estimator: Estimator | None = None) -> Calibration:
    """:func:`obtain` for a run config (its estimator, ``conformal`` block, size and the horizon
    study's trajectory length and ``min_history``): what every run that needs one calls."""
    hs = cfg.horizon_study
    return obtain(
        cfg.estimator,
        cfg.conformal,
        cfg.size,
        hs.length or 4 * cfg.size,
        hs.min_history,
        estimator=estimator,
    )


def _version() -> str:
    from sabench import __version__

    return __version__


def _git() -> dict[str, Any]:
    from sabench.provenance import git_info

    return git_info()
