"""Coverage intervals of calibrated regions that include the calibration draw.

What: the 95% interval of a region's coverage on the test trajectories of the horizon study
(``horizons.csv``'s ``coverage_lo``/``coverage_hi`` per method and horizon, the same columns of
``coverage_joint.csv``), as a share of test samples (0..1).

Why: a measured coverage varies with the test trajectories played *and* with the calibration
trajectories that set the thresholds. Given ``n`` calibration scores and exchangeable data, the
coverage of a split-conformal region is ``Beta(k, n + 1 - k)`` with ``k = ceil((n + 1)(1 -
alpha))`` (Vovk 2012, "Conditional validity of inductive conformal predictors"; Angelopoulos &
Bates, "A gentle introduction to conformal prediction", the section on the size of the
calibration set): its standard deviation is about ``sqrt(alpha (1 - alpha) / n)``, 0.0067 at
``n = 2000`` and ``alpha = 0.1`` (+-0.013 at 95%), as large as the test draw of a few hundred
trajectories. An interval over test trajectories alone leaves it out.

How: a two-sample bootstrap. Replicate ``b`` draws the test trajectories with replacement (whole
trajectories, whose samples are correlated) and, independently, the calibration trajectories
(every anchor of a trajectory, one per track-length bin, and every horizon of each, together:
rows of :attr:`Calibration.scores <sabench.conformal.calibration.Calibration.scores>` grouped
by :attr:`~sabench.conformal.calibration.Calibration.trajectory`, so that the joint thresholds
keep their dependence; :class:`Draws`). The thresholds are recomputed from the drawn calibration
scores as the run computes them, per (track-length bin, horizon) (the bins the test anchors
fall in; a bin the run let fall back to the pooled scores reads the drawn pooled ones), and the
test samples' stored scores (``score``, drawn with the run's ``u``) are compared with them:

- ``split``: per (bin, horizon) the ``ceil((n + 1)(1 - alpha))``-th smallest drawn score;
- ``adaptive``: the online levels (:class:`~sabench.conformal.adaptive.AdaptiveLevels`), one per
  (bin, horizon), replayed over the test stream in the order it was scored, each error revealed
  ``h`` steps later and every error revealed at the end of its trajectory;
- ``joint``: both at ``1 - alpha / H``, an anchor covered when every horizon ``1..H`` is.

The interval is the percentile interval of the replicates' pooled coverage (covered samples of
the drawn trajectories over their samples); the point estimate stays the run's own coverage.
This needs no exchangeability between calibration and test: under a shift the bootstrap moves
the thresholds through the test scores' own distribution. Replayed with the calibration itself,
the thresholds are the run's and the covered flags the scorer's, to the bit.

Cost: :data:`CALIBRATION_DRAWS` calibration draws, each replayed once over the stream (test draw
``b`` is paired with calibration draw ``b mod CALIBRATION_DRAWS``); their sorted scores take
``8 * draws * U * H * n`` bytes for the ``U`` bins the test anchors use (64 MB at ``U = 2``, the
study's 4-7 and 8+, ``H = 10``, ``n = 2000`` trajectories), and ``G`` times one bin's more where
the pooled scores are needed.

Where the test scores are not kept (regions in the loop), :func:`beta_deviations` gives the
calibration term from the Beta law instead, to add to a test-set bootstrap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pandas as pd

from sabench.conformal.mondrian import GroupedScores
from sabench.conformal.scores import MAX_SCORE

#: Calibration draws of the bootstrap (each is one replay of the test stream).
CALIBRATION_DRAWS = 200


@dataclass(frozen=True)
class Stream:
    """The scored test samples of a horizon study, in the order they were scored.

    Attributes:
        cluster: ``(m,)`` index of each sample's trajectory, ``0..C-1``.
        anchor: ``(m,)`` step of the anchor.
        horizon: ``(m,)`` horizon ``1..H``.
        score: ``(m,)`` score of the true cell (float64).
        starts: ``(A + 1,)`` first sample of each anchor, then ``m``.
        horizons: ``H``.
        row: ``(m,)`` the track-length bin of the sample's anchor (its threshold row, the
            pooled row ``G`` for an unknown length; all 0 without bins).
    """

    cluster: npt.NDArray[np.int64]
    anchor: npt.NDArray[np.int64]
    horizon: npt.NDArray[np.int64]
    score: npt.NDArray[np.float64]
    starts: npt.NDArray[np.int64]
    horizons: int
    row: npt.NDArray[np.int64] | None = None

    @property
    def clusters(self) -> int:
        """``C``, the trajectories."""
        return int(self.cluster.max()) + 1 if self.cluster.size else 0

    @property
    def rows(self) -> npt.NDArray[np.int64]:
        """:attr:`row`, zeros where it is not given."""
        return np.zeros_like(self.horizon) if self.row is None else self.row

    @classmethod
    def of(cls, samples: pd.DataFrame, horizons: int) -> Stream:
        """The stream of the study's samples (columns ``episode, anchor, horizon, score`` and,
        with bins, ``length_bin``, in the order of :func:`~sabench.runner.horizon.evaluate`)."""
        episode = samples["episode"].to_numpy(np.int64)
        anchor = samples["anchor"].to_numpy(np.int64)
        _, cluster = np.unique(episode, return_inverse=True)
        new = np.ones(len(samples), dtype=bool)
        new[1:] = (episode[1:] != episode[:-1]) | (anchor[1:] != anchor[:-1])
        starts = np.append(np.flatnonzero(new), len(samples))
        row = samples["length_bin"].to_numpy(np.int64) if "length_bin" in samples else None
        return cls(
            cluster.astype(np.int64),
            anchor,
            samples["horizon"].to_numpy(np.int64),
            samples["score"].to_numpy(np.float64),
            starts,
            horizons,
            row,
        )


def calibration_draws(
    scores: npt.NDArray[np.float64], draws: int, rng: np.random.Generator | None
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """Calibration scores drawn by rows with replacement, sorted per column.

    Args:
        scores: ``(n, K)`` calibration scores (NaN where not predicted).
        draws: Number of draws ``B``.
        rng: The draws' generator; None: one draw, the calibration itself.

    Returns:
        ``(sorted, counts)``: ``(B, K, n)`` each draw's scores per column in ascending order
        (NaN last) and ``(B, K)`` how many are not NaN.
    """
    n = scores.shape[0]
    rows = np.arange(n)[None, :] if rng is None else rng.integers(0, n, size=(draws, n))
    return _sorted(scores[rows])


def _sorted(
    drawn: npt.NDArray[np.float64],
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """``(B, n, K)`` drawn rows -> ``(B, K, n)`` sorted per column, and the non-NaN counts."""
    out = np.sort(np.transpose(drawn, (0, 2, 1)), axis=-1)
    return out, (~np.isnan(out)).sum(axis=-1)


@dataclass(frozen=True)
class Draws:
    """Calibration trajectories drawn with replacement, the scores of each draw sorted per
    (track-length bin, horizon) and, where a bin falls back, per horizon over every bin.

    Attributes:
        bins: ``(B, U * H, T)`` sorted scores of the ``U`` bins in use, column ``u * H + h - 1``.
        bin_counts: ``(B, U * H)`` their non-NaN counts.
        slot: bin row -> ``u``.
        pooled: ``(B, H, T * G)`` sorted scores of every bin per horizon (None: not needed).
        pooled_counts: ``(B, H)`` their counts.
        horizons: ``H``.
    """

    bins: npt.NDArray[np.float64]
    bin_counts: npt.NDArray[np.int64]
    slot: dict[int, int]
    pooled: npt.NDArray[np.float64] | None
    pooled_counts: npt.NDArray[np.int64] | None
    horizons: int

    @classmethod
    def of(
        cls,
        scores: npt.NDArray[np.float64],
        group: npt.NDArray[np.int64] | None,
        trajectory: npt.NDArray[np.int64] | None,
        rows: set[int],
        pooled: bool,
        draws: int,
        rng: np.random.Generator | None,
    ) -> Draws:
        """Draw the calibration ``scores`` (``(N, H)``; anchors of trajectory ``trajectory``
        in bin ``group``, None: one anchor per trajectory and no bins) for the bin ``rows``
        the test samples use, with the pooled columns if ``pooled``; ``rng`` None: one draw,
        the calibration itself."""
        N, H = scores.shape
        traj = np.arange(N) if trajectory is None else trajectory
        grp = np.zeros(N, dtype=np.int64) if group is None else group
        T, G = int(traj.max()) + 1 if N else 0, int(grp.max()) + 1 if N else 1
        dense = np.full((T, G, H), np.nan)
        dense[traj, grp] = scores
        pick = np.arange(T)[None, :] if rng is None else rng.integers(0, T, size=(draws, T))
        used = sorted(r for r in rows if r < G)
        part = dense[:, used, :].reshape(T, len(used) * H)
        sorted_bins, counts = _sorted(part[pick])
        p_sorted = p_counts = None
        if pooled:
            by_h = dense.transpose(0, 2, 1)[pick]  # (B, T, H, G)
            by_h = by_h.transpose(0, 1, 3, 2).reshape(pick.shape[0], T * G, H)
            p_sorted, p_counts = _sorted(by_h)
        slot = {r: u for u, r in enumerate(used)}
        return cls(sorted_bins, counts, slot, p_sorted, p_counts, H)

    def thresholds(
        self,
        rows: npt.NDArray[np.int64],
        hs: npt.NDArray[np.int64],
        alpha: npt.NDArray[np.float64],
        own: npt.NDArray[np.bool_],
    ) -> npt.NDArray[np.float64]:
        """Every draw's threshold for samples of bin ``rows`` at horizons ``hs`` (0-based), at
        levels ``alpha`` (``(B, g)``): the bin's own scores where ``own[row, h]``, the pooled
        ones elsewhere, as :meth:`GroupedScores.threshold` computes them: ``(B, g)``."""
        mine = own[rows, hs] & np.isin(rows, list(self.slot))
        out = np.empty(alpha.shape)
        if mine.any():
            slots = np.array([self.slot.get(int(r), 0) for r in rows[mine]], dtype=np.int64)
            cols = slots * self.horizons + hs[mine]
            out[:, mine] = _thresholds(self.bins, self.bin_counts, cols, alpha[:, mine])
        if not mine.all():
            assert self.pooled is not None and self.pooled_counts is not None
            rest = ~mine
            out[:, rest] = _thresholds(self.pooled, self.pooled_counts, hs[rest], alpha[:, rest])
        return out


def _thresholds(
    drawn: npt.NDArray[np.float64],
    counts: npt.NDArray[np.int64],
    cols: npt.NDArray[np.int64],
    alpha: npt.NDArray[np.float64],
) -> npt.NDArray[np.float64]:
    """:func:`~sabench.conformal.scores.conformal_quantile` of every draw at columns ``cols``
    and levels ``alpha`` (``(B, g)``), the same arithmetic: ``(B, g)``."""
    n = counts[:, cols]
    k = np.ceil((n + 1) * (1.0 - alpha))
    idx = np.clip(k - 1, 0, drawn.shape[-1] - 1).astype(np.int64)
    q = drawn[np.arange(drawn.shape[0])[:, None], cols[None, :], idx]
    q = np.where(k > n, MAX_SCORE, q)
    return np.where((k < 1) | (alpha >= 1.0), -1.0, q)


def replay(
    stream: Stream,
    draws: Draws,
    own: npt.NDArray[np.bool_],
    target: float,
    gamma: float,
) -> npt.NDArray[np.bool_]:
    """The covered flag of every test sample under every calibration draw, ``(B, m)``.

    ``own``: ``(G + 1, H)`` where a bin's own scores set its threshold at ``target`` (the run's
    assignment, :meth:`GroupedScores.own`). ``gamma = 0`` keeps each level at ``target``: the
    split thresholds. Otherwise the levels, one per (bin, horizon), move as
    :class:`~sabench.conformal.adaptive.AdaptiveLevels` moves them in the study: before an
    anchor's samples every error due by its step is applied, oldest first, each as
    ``alpha(row, h) += gamma * (target - miss)``, and at a trajectory's end every pending one.
    """
    B, H = draws.bins.shape[0], stream.horizons
    rows_all = stream.rows
    alpha = np.full((B, own.shape[0], H), target, dtype=np.float64)
    out = np.zeros((B, stream.score.shape[0]), dtype=bool)
    if not gamma:  # fixed levels: each (bin, horizon) at once
        key = rows_all * H + stream.horizon - 1
        for k in np.unique(key):
            at = np.flatnonzero(key == k)
            r, h = np.array([k // H]), np.array([k % H])
            q = draws.thresholds(r, h, alpha[:, r[0], h], own)
            out[:, at] = stream.score[None, at] <= q
        return out
    pending: list[tuple[int, int, int, npt.NDArray[np.bool_]]] = []

    def reveal(now: int | None) -> None:
        keep = []
        for item in pending:
            at, r, h, miss = item
            if now is not None and at > now:
                keep.append(item)
                continue
            alpha[:, r, h] += gamma * (target - miss.astype(np.float64))
        pending[:] = keep

    starts = stream.starts
    for a in range(starts.shape[0] - 1):
        lo, hi = int(starts[a]), int(starts[a + 1])
        t = int(stream.anchor[lo])
        if a and stream.cluster[lo] != stream.cluster[lo - 1]:
            reveal(None)  # the previous trajectory is over
        reveal(t)
        hs = stream.horizon[lo:hi] - 1
        rs = rows_all[lo:hi]
        q = draws.thresholds(rs, hs, alpha[:, rs, hs], own)
        covered = stream.score[None, lo:hi] <= q
        out[:, lo:hi] = covered
        pending.extend(
            (t + int(h) + 1, int(r), int(h), ~covered[:, j])
            for j, (r, h) in enumerate(zip(rs, hs, strict=True))
        )
    return out


def _sums(
    flags: npt.NDArray[np.bool_], keys: npt.NDArray[np.int64], n_keys: int
) -> npt.NDArray[np.float64]:
    """Per draw, the covered flags summed per key (0..n_keys-1): ``(B, n_keys)``."""
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    out = np.zeros((flags.shape[0], n_keys))
    if not sorted_keys.size:
        return out
    first = np.flatnonzero(np.r_[True, sorted_keys[1:] != sorted_keys[:-1]])
    for lo in range(0, flags.shape[0], 16):  # a few draws at a time: (16, m) counts in memory
        chunk = flags[lo : lo + 16][:, order].astype(np.int32)
        out[lo : lo + 16, sorted_keys[first]] = np.add.reduceat(chunk, first, axis=1)
    return out


def _interval(
    covered: npt.NDArray[np.float64],
    total: npt.NDArray[np.float64],
    rng: np.random.Generator,
    n_boot: int,
    level: float,
) -> tuple[float, float]:
    """Percentile interval of ``sum_c w_c covered[j, c] / sum_c w_c total[c]`` over test draws
    ``w`` (whole clusters) paired with calibration draws ``j`` (``covered``: ``(B, C)``)."""
    C = total.shape[0]
    if C == 0 or total.sum() == 0:
        return float("nan"), float("nan")
    draw = rng.integers(0, C, size=(n_boot, C))
    weights = np.zeros((n_boot, C))
    np.add.at(weights, (np.repeat(np.arange(n_boot), C), draw.ravel()), 1.0)
    j = np.arange(n_boot) % covered.shape[0]
    share = (weights * covered[j]).sum(axis=1) / np.maximum(weights @ total, 1.0)
    tail = (1.0 - level) / 2.0
    lo, hi = np.quantile(share, [tail, 1.0 - tail])
    return float(lo), float(hi)


def coverage_intervals(
    stream: Stream,
    scores: npt.NDArray[np.float64],
    alpha: float,
    gamma: float,
    seed: int,
    n_boot: int = 1000,
    draws: int = CALIBRATION_DRAWS,
    level: float = 0.95,
    group: npt.NDArray[np.int64] | None = None,
    trajectory: npt.NDArray[np.int64] | None = None,
) -> tuple[dict[tuple[str, int], tuple[float, float]], dict[str, tuple[float, float]]]:
    """The intervals of the module docstring for every method.

    Args:
        stream: The scored test samples.
        scores: ``(N, H)`` the calibration's scores (one row per anchor).
        alpha: Miscoverage per horizon (the joint regions use ``alpha / H``).
        gamma: Step size of the adaptive method.
        seed: Seed of the draws (the run's).
        n_boot: Bootstrap replicates.
        draws: Calibration draws.
        level: Coverage of the interval.
        group: ``(N,)`` track-length bin of each anchor (None: no bins).
        trajectory: ``(N,)`` calibration trajectory of each anchor, drawn whole (None: one
            anchor per trajectory).

    Returns:
        ``({(method, h): (lo, hi)}, {method: (lo, hi)})``: per method (``split``,
        ``adaptive``) and horizon with samples, pooled over the bins, and of the joint regions
        over the anchors scored at every horizon (NaN where there are none).
    """
    if not stream.score.size:
        return {}, {}
    H, C = stream.horizons, stream.clusters
    table = GroupedScores(scores, group)
    owns = {a: table.own(a) for a in (alpha, alpha / H)}
    if not table.grouped:  # the one bin is the pooled row: no fallback needed
        owns = {a: np.ones_like(o) for a, o in owns.items()}
    rows = set(np.unique(stream.rows).tolist())
    bins = {r for r in rows if r < table.bins}
    hs = stream.horizon - 1
    need = any((~o[stream.rows, hs]).any() for o in owns.values()) or rows != bins
    calib = Draws.of(
        scores, group, trajectory, bins, need, draws, np.random.default_rng([seed, 2, 1])
    )
    rng = np.random.default_rng([seed, 2, 2])
    keys = (stream.horizon - 1) * C + stream.cluster
    total = np.bincount(keys, minlength=H * C).astype(np.float64).reshape(H, C)
    full = np.flatnonzero(np.diff(stream.starts) == H)
    full_cluster = stream.cluster[stream.starts[full]]
    full_total = np.bincount(full_cluster, minlength=C).astype(np.float64)
    marginal: dict[tuple[str, int], tuple[float, float]] = {}
    joint: dict[str, tuple[float, float]] = {}
    for method, g in (("split", 0.0), ("adaptive", gamma)):
        flags = replay(stream, calib, owns[alpha], alpha, g)
        sums = _sums(flags, keys, H * C).reshape(-1, H, C)
        for h in range(H):
            if total[h].sum() > 0:
                marginal[(method, h + 1)] = _interval(sums[:, h], total[h], rng, n_boot, level)
        flags = replay(stream, calib, owns[alpha / H], alpha / H, g)
        every = np.logical_and.reduceat(flags, stream.starts[:-1], axis=1)[:, full]
        joint[method] = _interval(_sums(every, full_cluster, C), full_total, rng, n_boot, level)
    return marginal, joint


def beta_law(n: int, alpha: float) -> tuple[int, int] | None:
    """``(k, n + 1 - k)`` of the Beta law of a split-conformal region's coverage given ``n``
    calibration scores; None where the region is every cell (``k > n``: coverage 1) or none."""
    if alpha >= 1.0:
        return None
    k = math.ceil((n + 1) * (1.0 - alpha))
    return (k, n + 1 - k) if 1 <= k <= n else None


def beta_deviations(
    n: int, alpha: float, size: int, rng: np.random.Generator
) -> npt.NDArray[np.float64]:
    """``size`` draws of the calibration draw's effect on coverage under exchangeability: the
    Beta law of :func:`beta_law` less its mean (zeros where it has none), to add to the
    replicates of a test-set bootstrap."""
    law = beta_law(n, alpha)
    if law is None:
        return np.zeros(size)
    a, b = law
    return rng.beta(a, b, size) - a / (a + b)
