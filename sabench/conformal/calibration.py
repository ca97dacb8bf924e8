"""Calibrations: an estimator's conformity scores on a split of their own, saved and found by key.

A calibration plays ``conformal.calibration_episodes`` x-agent trajectories of the ``calib``
split (seeds disjoint from the ``train``, ``val`` and ``test`` splits by construction) in the
calibration world (``conformal.data``), seen as the loop sees x-agents: from a step of their
walk on, through the run's gap model, one anchor per track-length bin per trajectory
(:mod:`sabench.conformal.anchors`). Per anchor and horizon it keeps:

- the randomized score of the true cell (:mod:`sabench.conformal.scores`), what the horizon
  study's regions use, and its score at ``u = 0``, what the loop's (conservative) regions use;
- the anchor's track-length bin (:mod:`sabench.conformal.mondrian`): thresholds are computed per
  (bin, horizon), Mondrian split conformal, a bin with too few scores for its quantile taking
  the pooled threshold of its horizon;
- the Manhattan error of the distribution's mode (the prediction risk ``R(h)`` of
  ``trust_horizon=auto``, over every anchor, every bin equally);
- the mean size of the loop's regions at every threshold a run can use: at each score of the
  bin's (every split and adaptive threshold of the bin is one of them) and, over every bin's
  anchors, at each pooled score; counted exactly (:class:`~sabench.conformal.scores.SizeTally`
  at ``u = 0``); and the size of the x-agent's reachable set (free cells within ``h`` steps of
  the same parity), for the region reading of ``trust_horizon=auto``.

Files: ``<dir>/<key>.npz`` (the arrays; scores and sizes in float64: a score of ``1 - 1e-9``
must not round to 1 and tie with the zero-probability tail) and ``<dir>/<key>.json`` (the key,
the spec that made it, the code version and the SHA-256 of the arrays). A file of an older
calibration version is refused with a line that says to remake it; its key differs anyway (the
version is part of the spec). The key (``calib-<12 hex>``) hashes the estimator's settings (and
its model's key, if it has a model), the calibration world, the gap model, the length bins, the
number of trajectories, their seed and length: loading refuses a file made for another model or
config. A GRU's calibration is saved beside its model; every estimator's is looked for in the
model folders (``estimator.model_dir``, ``baselines/models``, ``outputs/models``).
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

from sabench import models
from sabench.conformal.anchors import score_anchors
from sabench.conformal.mondrian import LENGTH_BINS, GroupedScores
from sabench.conformal.scores import MAX_SCORE
from sabench.conformal.settings import ConformalConfig
from sabench.errors import ModelError
from sabench.estimators.base import Estimator
from sabench.io import atomic_write_bytes, atomic_write_json, sha256
from sabench.risk import RiskModel, classify, risk, trust_horizon
from sabench.types import KEY_NEUTRAL_KEYS

#: The threshold grid of version-1 calibrations, whose region sizes were read at the grid point
#: at or below the threshold (an under-count). Nothing here uses it any more; kept only so that
#: code importing it still imports.
Q_GRID = np.linspace(0.0, 2.0, 201)
#: Bump when what a calibration holds or how it is made changes (2: float64 scores, exact
#: region sizes at every calibration score; 3: anchors drawn as the loop draws them, one per
#: track-length bin, through the run's gap model, with the loop's u = 0 scores and sizes).
CALIBRATION_VERSION = 3
#: Arrays of a calibration file and the dtype each must have.
_ARRAYS: dict[str, type] = {
    "scores": np.float64,
    "scores0": np.float64,
    "manhattan": np.int16,
    "group": np.int8,
    "trajectory": np.int32,
    "length": np.int32,
    "free_cells": np.int32,
    "region_sizes": np.float64,
    "pooled_sizes": np.float64,
    "reachable": np.float64,
}
#: Arrays with one value per anchor (the others: per anchor and horizon; ``reachable``: per
#: horizon).
_PER_ANCHOR = frozenset({"group", "trajectory", "length", "free_cells"})
#: What each version changed, for the line that refuses an older file.
_VERSIONS = {
    1: "float32 scores, region sizes on a grid",
    2: "anchors after 4 sightings of fully seen trajectories, one threshold per horizon",
}


@dataclass
class Calibration:
    """An estimator's calibration (module docstring). Rows are calibration anchors.

    Attributes:
        key: ``calib-<12 hex>``.
        spec: What made it.
        scores: ``(N, H)`` randomized scores of the true cell (NaN where not predicted), float64.
        manhattan: ``(N, H)`` Manhattan error of the mode (-1 where not predicted).
        region_sizes: ``(N, H)`` mean size (cells) of the loop's regions over the anchors of
            the row's bin at horizon ``h`` at the threshold ``scores0[i, h]`` (NaN where that
            is NaN).
        reachable: ``(H,)`` mean size of the x-agent's reachable set (cells).
        info: Provenance (code version, when made, how long it took).
        path: The file it was loaded from or saved to.
        scores0: ``(N, H)`` scores at ``u = 0`` (the loop's regions); None: ``scores``.
        group: ``(N,)`` track-length bin of each anchor (:data:`LENGTH_BINS`); None: no bins.
        trajectory: ``(N,)`` the calibration trajectory of each anchor.
        length: ``(N,)`` the track length (sightings) at each anchor.
        free_cells: ``(N,)`` free cells of each anchor's map (a region at ``MAX_SCORE``).
        pooled_sizes: ``(N, H)`` as ``region_sizes``, over every bin's anchors.
    """

    key: str
    spec: dict[str, Any]
    scores: npt.NDArray[np.float64]
    manhattan: npt.NDArray[np.int64]
    region_sizes: npt.NDArray[np.float64]
    reachable: npt.NDArray[np.float64]
    info: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None
    scores0: npt.NDArray[np.float64] | None = None
    group: npt.NDArray[np.int64] | None = None
    trajectory: npt.NDArray[np.int64] | None = None
    length: npt.NDArray[np.int64] | None = None
    free_cells: npt.NDArray[np.int64] | None = None
    pooled_sizes: npt.NDArray[np.float64] | None = None
    _tables: dict[bool, GroupedScores] = field(default_factory=dict, repr=False, compare=False)

    @property
    def horizon(self) -> int:
        """``H``."""
        return int(self.scores.shape[1])

    @property
    def loop_scores(self) -> npt.NDArray[np.float64]:
        """The scores the loop's regions (``u = 0``) are calibrated on, ``(N, H)``."""
        return self.scores if self.scores0 is None else self.scores0

    def table(self, loop: bool = False) -> GroupedScores:
        """The scores per (bin, horizon): the loop's (``u = 0``) or the randomized ones."""
        if loop not in self._tables:
            scores = self.loop_scores if loop else self.scores
            self._tables[loop] = GroupedScores(scores, self.group)
        return self._tables[loop]

    def thresholds(self, alpha: float, loop: bool = False) -> npt.NDArray[np.float64]:
        """The split-conformal thresholds at level ``1 - alpha``, ``(G + 1, H)``: per bin (its
        own, or the pooled one where it falls back), then pooled."""
        return self.table(loop).thresholds(alpha)

    def region_cells(self, alpha: float) -> npt.NDArray[np.float64]:
        """Mean size (cells) of the loop's regions per horizon at level ``1 - alpha``, over
        every calibration anchor at its bin's threshold, ``(H,)``: exact, since every threshold
        is a calibration score (or no cell, or every cell) and the size at each is kept. A bin
        that falls back counts at the pooled mean size at the pooled threshold."""
        table = self.table(loop=True)
        own, q = table.own(alpha), table.thresholds(alpha)
        out = []
        for h in range(1, self.horizon + 1):
            total = weight = 0.0
            for b in range(table.bins):
                n = float(table.counts[b, h - 1])
                if not n:
                    continue
                row = b if own[b, h - 1] else table.pooled
                total += n * self.cells_at(h, float(q[row, h - 1]), row)
                weight += n
            out.append(total / weight if weight else float("nan"))
        return np.array(out)

    def cells_at(self, h: int, q: float, row: int | None = None) -> float:
        """Mean size (cells) of the loop's regions of horizon ``h`` (``1..H``) at threshold
        ``q`` over the anchors of bin ``row`` (None or the pooled row: every anchor); ``q`` is
        one of the thresholds a run can use: a score of that horizon, ``MAX_SCORE`` or below 0.

        Raises:
            ValueError: if ``q`` is none of them (a threshold from another calibration).
        """
        if q < 0.0:
            return 0.0
        scores = self.loop_scores[:, h - 1]
        pooled = self.group is None or row is None or row >= self.table(loop=True).bins
        mine = ~np.isnan(scores)
        if not pooled:
            mine &= self.group == row
        if q >= MAX_SCORE:
            if self.free_cells is None:
                raise ValueError("this calibration keeps no free-cell counts")
            return float(np.mean(self.free_cells[mine]))
        hit = np.flatnonzero(mine & (scores == q))
        if not hit.size:
            raise ValueError(f"threshold {q!r} is no calibration score of horizon {h}")
        sizes = self.pooled_sizes if pooled and self.pooled_sizes is not None else self.region_sizes
        return float(sizes[hit[0], h - 1])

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
    estimator_cfg: Any,
    conformal: ConformalConfig,
    size: int,
    length: int,
    min_history: int | None = None,
    gaps: tuple[int, float] = (1, 1.0),
) -> dict[str, Any]:
    """Everything that changes a calibration (its key is a hash of this).

    Args:
        estimator_cfg: The estimator's config.
        conformal: The ``conformal`` block.
        size: The run's grid side.
        length: Steps per calibration trajectory.
        min_history: Accepted for older callers; anchors are drawn from the first sighting
            (version 3), so it changes nothing and is not in the spec.
        gaps: ``(scan_every, detect_prob)`` of the run's sensing (:func:`run_gaps`).
    """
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
        "gaps": {"scan_every": int(gaps[0]), "detect_prob": float(gaps[1])},
        "bins": [list(b) for b in LENGTH_BINS],
    }


def calibration_key(spec: dict[str, Any]) -> str:
    """``calib-<12 hex>`` of a spec."""
    return models.model_key("calib", spec)


def calibrate(estimator: Estimator, spec: dict[str, Any], progress: bool = True) -> Calibration:
    """Score ``estimator`` on the calibration split described by ``spec``
    (:mod:`sabench.conformal.anchors`).

    With ``progress``, a bar over the trajectories on a terminal, else a plain line now and
    then (:class:`~sabench.progress.ProgressLines`).

    Raises:
        ValueError: if the trajectories are too short for the horizon.
    """
    arrays, seconds = score_anchors(estimator, spec, progress)
    info = {
        "made": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "seconds": round(seconds, 2),
        "code": {"sabench": _version(), "git": _git()},
        "estimator": estimator.name,
    }
    return _from_arrays(calibration_key(spec), spec, arrays, info, None)


def _from_arrays(
    key: str, spec: dict[str, Any], a: Any, info: dict[str, Any], path: Path | None
) -> Calibration:
    return Calibration(
        key,
        spec,
        np.asarray(a["scores"], dtype=np.float64),
        np.asarray(a["manhattan"]).astype(np.int64),
        np.asarray(a["region_sizes"], dtype=np.float64),
        np.asarray(a["reachable"], dtype=np.float64),
        info,
        path,
        scores0=np.asarray(a["scores0"], dtype=np.float64),
        group=np.asarray(a["group"]).astype(np.int64),
        trajectory=np.asarray(a["trajectory"]).astype(np.int64),
        length=np.asarray(a["length"]).astype(np.int64),
        free_cells=np.asarray(a["free_cells"]).astype(np.int64),
        pooled_sizes=np.asarray(a["pooled_sizes"], dtype=np.float64),
    )


def save(calibration: Calibration, folder: Path) -> Path:
    """Write ``<folder>/<key>.npz`` then its sidecar ``<key>.json`` (atomically, sidecar last).

    Raises:
        ValueError: for a calibration without the arrays of this version (one made by hand).
    """
    path = Path(folder) / f"{calibration.key}.npz"
    values = {name: getattr(calibration, name) for name in _ARRAYS}
    missing = [name for name, v in values.items() if v is None]
    if missing:
        raise ValueError(f"a calibration of version {CALIBRATION_VERSION} needs {missing}")
    buf = io.BytesIO()
    np.savez_compressed(buf, **{k: np.asarray(v).astype(_ARRAYS[k]) for k, v in values.items()})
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
        what = _VERSIONS.get(made, "unknown") if isinstance(made, int) else "unknown"
        raise ModelError(
            f"{path}: a calibration of version {made} ({what}); this sabench reads version "
            f"{CALIBRATION_VERSION}: remake it with `python -m sabench.train estimator=NAME` (or "
            "delete both files to have it made on demand)"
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
        info = {k: v for k, v in sidecar.items() if k not in ("key", "kind", "spec", "sha256")}
        out = _from_arrays(want, spec, {k: arrays[k] for k in _ARRAYS}, info, path)
    n, H = out.scores.shape
    for name in _ARRAYS:
        shape = np.shape(getattr(out, name))
        expect = (H,) if name == "reachable" else (n,) if name in _PER_ANCHOR else (n, H)
        if shape != expect:
            raise ModelError(f"{path}: array {name!r} of shape {shape} does not fit {(n, H)}")
    if int(spec["estimator"].get("horizon", H)) != H:
        raise ModelError(f"{path}: holds {H} horizons, the estimator has another H")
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
    min_history: int | None = None,
    estimator: Estimator | None = None,
    out: Path | None = None,
    gaps: tuple[int, float] = (1, 1.0),
) -> Calibration:
    """The calibration of these settings: loaded, or made (and saved) if missing and allowed.

    Args:
        estimator_cfg: The estimator's config.
        conformal: The ``conformal`` block.
        size: The run's grid side (the calibration world's, where ``conformal.data.size`` is null).
        length: Steps per calibration trajectory.
        min_history: Not used (:func:`calibration_spec`).
        estimator: The estimator to calibrate if one must be made (built from the config if None).
        out: Where a new calibration goes (default: beside the GRU's model, else outputs/models).
        gaps: ``(scan_every, detect_prob)`` the calibration trajectories are seen through.

    Raises:
        ModelError: if a file is broken or mismatched, or none exists and
            ``conformal.calibrate_if_missing`` is false.
    """
    spec = calibration_spec(estimator_cfg, conformal, size, length, gaps=gaps)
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
    seen = "" if tuple(gaps) == (1, 1.0) else f", scan_every {gaps[0]}, detect_prob {gaps[1]:g}"
    print(
        f"sabench: no calibration {key} for estimator={estimator_cfg.name}: making it now "
        f"({conformal.calibration_episodes} trajectories{seen}) into {out}",
        file=sys.stderr,
        flush=True,
    )
    calibration = calibrate(estimator if estimator is not None else estimator_cfg.build(), spec)
    save(calibration, out)
    return calibration


def run_gaps(cfg: Any) -> tuple[int, float]:
    """The gap model a run's calibration is seen through, ``(scan_every, detect_prob)``: a
    horizon study's ``horizon_study.scan_every`` / ``detect_prob`` (the gaps it scores with);
    a navigation run's own sensing, ``sensing.k`` under ``sensing=periodic`` (1 otherwise) and
    ``env.detect_prob``. Other sensing policies scan every step and make no regular gap."""
    if getattr(cfg, "task", "navigate") == "horizon":
        hs = cfg.horizon_study
        return int(hs.scan_every), float(hs.detect_prob)
    k = int(getattr(cfg.sensing, "k", 1)) if cfg.sensing.name == "periodic" else 1
    return k, float(cfg.env.detect_prob)


def obtain_for(cfg: Any, estimator: Estimator | None = None) -> Calibration:
    """:func:`obtain` for a run config (its estimator, ``conformal`` block, size, the horizon
    study's trajectory length and the run's gaps, :func:`run_gaps`): what every run that
    needs one calls."""
    hs = cfg.horizon_study
    return obtain(
        cfg.estimator,
        cfg.conformal,
        cfg.size,
        hs.length or 4 * cfg.size,
        estimator=estimator,
        gaps=run_gaps(cfg),
    )


def _version() -> str:
    from sabench import __version__

    return __version__


def _git() -> dict[str, Any]:
    from sabench.provenance import git_info

    return git_info()
