"""Percentile bootstrap intervals of means, many at once and without an index matrix per interval.

Every table of the report gives its means a 95% percentile bootstrap CI. Drawing a matrix of
``n_boot x n`` indices per interval (the old way, :func:`sabench.report.aggregate.bootstrap_ci`)
costs ``n_boot * n`` draws for each of thousands of intervals. Here:

- **A sample of at most** :data:`SHARED_MAX` ``/ n_boot`` **units** (a cell's episodes, a cell's
  pairs) is resampled through one matrix of counts per sample size: ``counts[b, i]``, how often
  resample ``b`` draws unit ``i`` (multinomial, from ``n`` uniform draws per resample), drawn
  once per ``(seed, n, n_boot)`` and shared by every column of that size. A resample's mean is
  then ``counts[b] @ x / n``: one matrix product for all the columns of a table. A unit a column
  has no value for (NaN: the time to destination of a failed episode) is drawn like any other and
  left out of that resample's mean, which averages the units it drew that have a value (a
  resample that drew none has no mean and is left out of the quantiles).
- **A ratio of two sums** over resampled rows (the danger of an age: severity over beliefs of
  the episodes drawn, :func:`resampled_sums`) draws how often each distinct row is drawn where
  the rows take few distinct values, else the shared counts of the rows.
- **A larger sample** (the lead's pools of every pair of a comparison) drops its NaNs and draws
  how often each *distinct value* is drawn (multinomial over the distinct values, exact) where
  they are few; otherwise indices in blocks where ``n_boot * n`` is small enough; otherwise
  :func:`binned_means`: the multinomial over narrow groups of the sorted values, each group's
  spread added as a normal term with the group's own variance (the group count and conditional
  mean and variance of every resample are exact; the groups are cut until their spread holds at
  most :data:`WITHIN_SHARE` of the variance).

Each is the percentile bootstrap of the mean, drawn differently: the intervals agree with the old
formulation up to the Monte Carlo error of ``n_boot`` resamples (``tests/test_report_boot.py``).
The quantiles are ``np.quantile``'s (linear), as before; one observation, or all equal, gives the
value itself; none gives NaNs.
"""

from __future__ import annotations

import zlib
from collections import OrderedDict
from collections.abc import Sequence

import numpy as np

#: Most entries (``n_boot * n``) of one shared matrix of counts (128 MB of float64).
SHARED_MAX = 16_000_000
#: Most draws (``n_boot * n``) of the exact index resampling of one large column.
INDEX_MAX = 20_000_000
#: Most distinct values resampled by the exact multinomial over them.
DISTINCT_MAX = 512
#: Draws of one block of the index resampling.
BLOCK_DRAWS = 4_000_000
#: Groups of :func:`binned_means` to start from, and the most it cuts them into.
GROUPS, MAX_GROUPS = 128, 2048
#: The largest share of the variance the groups of :func:`binned_means` may hold within them.
WITHIN_SHARE = 0.002


def _salt(*parts: object) -> int:
    return zlib.crc32(repr(parts).encode())


#: The shared counts drawn so far, newest last, and the most bytes they may hold together.
_COUNTS: OrderedDict[tuple[int, int, int], np.ndarray] = OrderedDict()
CACHE_BYTES = 400_000_000


def counts(n: int, seed: int, n_boot: int) -> np.ndarray:
    """``(n_boot, n)`` float counts: how often each resample draws each of ``n`` units (kept
    for the next column of that size, within :data:`CACHE_BYTES`)."""
    key = (n, seed, n_boot)
    if key in _COUNTS:
        _COUNTS.move_to_end(key)
        return _COUNTS[key]
    rng = np.random.default_rng([seed, _salt("counts", n, n_boot)])
    dtype = np.uint16 if n <= np.iinfo(np.uint16).max else np.uint32
    idx = rng.integers(0, n, size=(n_boot, n), dtype=dtype).astype(np.intp)
    idx += np.arange(n_boot, dtype=np.intp)[:, None] * n
    table = np.bincount(idx.ravel(), minlength=n_boot * n).astype(float).reshape(n_boot, n)
    table.flags.writeable = False
    _COUNTS[key] = table
    while sum(t.nbytes for t in _COUNTS.values()) > CACHE_BYTES and len(_COUNTS) > 1:
        _COUNTS.popitem(last=False)
    return table


def shared(n: int, n_boot: int) -> bool:
    """Whether a sample of ``n`` units is resampled through the shared counts."""
    return n * n_boot <= SHARED_MAX


def _degenerate(x: np.ndarray) -> tuple[float, float] | None:
    """The interval that needs no resampling: NaNs for no value, the value for one or all
    equal; None otherwise."""
    valid = x[~np.isnan(x)]
    if valid.size == 0:
        return float("nan"), float("nan")
    if valid.size == 1 or np.all(valid == valid[0]):
        return float(valid[0]), float(valid[0])
    return None


def percentiles(means: np.ndarray, level: float = 0.95) -> np.ndarray:
    """``(2, m)``: the lower and upper percentile of each column of ``means`` (NaNs left out;
    NaN for a column of NaNs only)."""
    means = np.asarray(means, dtype=float).reshape(len(means), -1)
    alpha = (1.0 - level) / 2.0
    q = [alpha, 1.0 - alpha]
    out = np.full((2, means.shape[1]), np.nan)
    holes = np.isnan(means).any(axis=0)
    if (~holes).any():
        out[:, ~holes] = np.quantile(means[:, ~holes], q, axis=0)
    for j in np.flatnonzero(holes & ~np.isnan(means).all(axis=0)):
        out[:, j] = np.nanquantile(means[:, j], q)
    return out


def shared_means(x: np.ndarray, seed: int, n_boot: int) -> np.ndarray:
    """``(n_boot, m)`` resampled means of the columns of ``x`` (``(n, m)``, NaN: no value) on the
    shared counts of ``n`` units (NaN where a resample drew no unit with a value)."""
    x = np.asarray(x, dtype=float)
    c = counts(x.shape[0], seed, n_boot)
    valid = ~np.isnan(x)
    means = c @ np.where(valid, x, 0.0)
    holes = np.flatnonzero(~valid.all(axis=0))
    means[:, np.setdiff1d(np.arange(x.shape[1]), holes)] /= x.shape[0]
    if holes.size:
        drawn = c @ valid[:, holes].astype(float)
        with np.errstate(invalid="ignore", divide="ignore"):
            means[:, holes] = np.where(drawn > 0, means[:, holes] / drawn, np.nan)
    return means


def shared_sums(x: np.ndarray, seed: int, n_boot: int) -> np.ndarray:
    """``(n_boot, m)`` resampled sums of the columns of ``x`` (``(n, m)``, no NaN): one resample
    of the ``n`` units for every column, for a statistic of several sums (a ratio). The shared
    counts where ``n`` allows (:func:`shared`), else index draws of the units."""
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    if shared(n, n_boot):
        return counts(n, seed, n_boot) @ x
    rng = np.random.default_rng([seed, _salt("sums", n, n_boot)])
    per_block = max(1, BLOCK_DRAWS // n)
    return np.concatenate(
        [
            x[rng.integers(0, n, size=(min(per_block, n_boot - i), n))].sum(axis=1)
            for i in range(0, n_boot, per_block)
        ]
    )


def resampled_sums(x: np.ndarray, seed: int, n_boot: int) -> np.ndarray:
    """``(n_boot, m)`` sums of the columns of ``x`` (``(n, m)``, no NaN) over resamples of its
    ``n`` rows, every column from the same resample (a ratio of two sums): how often each
    distinct row is drawn (multinomial, exact) where the rows take few distinct values, else
    :func:`shared_sums`."""
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    order = np.lexsort(x.T[::-1])  # the rows sorted, then each distinct one and its count
    ordered = x[order]
    first = np.r_[True, np.any(ordered[1:] != ordered[:-1], axis=1)]
    rows = ordered[first]
    weights = np.diff(np.r_[np.flatnonzero(first), n])
    if len(rows) * 16 <= n:
        rng = np.random.default_rng([seed, _salt("rows", n, n_boot, len(rows))])
        return rng.multinomial(n, weights / n, size=n_boot).astype(float) @ rows
    return shared_sums(x, seed, n_boot)


def binned_means(x: np.ndarray, rng: np.random.Generator, n_boot: int) -> np.ndarray:
    """Resampled means of a large sample of many distinct values (module docstring).

    The sorted values are cut into :data:`GROUPS` contiguous groups, and a group cut in two
    while it holds more than :data:`WITHIN_SHARE` / :data:`GROUPS` of the variance (an outlier
    ends alone; at most :data:`MAX_GROUPS`). A resample draws its count of each group exactly
    (multinomial); the sum of its draws within a group has the group's mean times that count
    and its variance times that count, taken as normal.
    """
    v = np.sort(x)
    n = v.size
    centred = v - v.mean()
    s1 = np.concatenate([[0.0], np.cumsum(centred)])
    s2 = np.concatenate([[0.0], np.cumsum(centred * centred)])

    def spread(a: int, b: int) -> float:  # the sum of squares about the group's own mean
        return float(s2[b] - s2[a] - (s1[b] - s1[a]) ** 2 / (b - a))

    limit = WITHIN_SHARE / GROUPS * float(s2[-1])
    edges = np.unique(np.linspace(0, n, min(GROUPS, n) + 1).astype(int))
    todo = list(zip(edges[:-1].tolist(), edges[1:].tolist(), strict=True))
    cuts = [0]
    while todo:
        a, b = todo.pop(0)
        if b - a > 1 and spread(a, b) > limit and len(cuts) + len(todo) < MAX_GROUPS:
            todo[:0] = [(a, (a + b) // 2), ((a + b) // 2, b)]
        else:
            cuts.append(b)
    starts = np.array(cuts[:-1])
    size = np.diff(cuts).astype(float)
    mean = np.add.reduceat(v, starts) / size
    var = np.add.reduceat((v - np.repeat(mean, np.diff(cuts))) ** 2, starts) / size
    drawn = rng.multinomial(n, size / n, size=n_boot).astype(float)
    spread_draw = np.sqrt(drawn @ var) * rng.standard_normal(n_boot)
    return (drawn @ mean + spread_draw) / n


def column_means(x: np.ndarray, rng: np.random.Generator, n_boot: int) -> np.ndarray:
    """``n_boot`` resampled means of ``x`` (finite values, at least two distinct) drawn one
    column at a time: multinomial over the distinct values where they are few, else index draws
    in blocks where ``n_boot * n`` allows, else :func:`binned_means`."""
    n = x.size
    values, weights = np.unique(x, return_counts=True)
    if values.size <= DISTINCT_MAX and values.size * 12 <= n:
        drawn = rng.multinomial(n, weights / n, size=n_boot).astype(float)
        return drawn @ values / n
    if n * n_boot <= INDEX_MAX:
        per_block = max(1, BLOCK_DRAWS // n)
        return np.concatenate(
            [
                x[rng.integers(0, n, size=(min(per_block, n_boot - i), n))].mean(axis=1)
                for i in range(0, n_boot, per_block)
            ]
        )
    return binned_means(x, rng, n_boot)


def column_ci(
    values: np.ndarray, rng: np.random.Generator, n_boot: int, level: float = 0.95
) -> tuple[float, float]:
    """The interval of one column's mean, NaNs dropped, drawn by :func:`column_means`."""
    x = np.asarray(values, dtype=float)
    fixed = _degenerate(x)
    if fixed is not None:
        return fixed
    lo, hi = percentiles(column_means(x[~np.isnan(x)], rng, n_boot)[:, None], level)[:, 0]
    return float(lo), float(hi)


def intervals(
    columns: Sequence[np.ndarray], seed: int, n_boot: int, level: float = 0.95
) -> list[tuple[float, float]]:
    """The percentile bootstrap interval of the mean of each column (NaN: no value).

    Columns of ``n`` units within :func:`shared` are resampled together on the shared counts of
    their size (so a column gives the same interval wherever it appears); larger ones one at a
    time (:func:`column_ci`, its generator seeded by ``seed`` and its size).
    """
    out: list[tuple[float, float] | None] = []
    by_size: dict[int, list[int]] = {}
    arrays = [np.asarray(c, dtype=float).ravel() for c in columns]
    for i, x in enumerate(arrays):
        fixed = _degenerate(x)
        out.append(fixed)
        if fixed is None:
            by_size.setdefault(x.size, []).append(i)
    for n, members in by_size.items():
        if shared(n, n_boot):
            means = shared_means(np.column_stack([arrays[i] for i in members]), seed, n_boot)
            bounds = percentiles(means, level)
            for j, i in enumerate(members):
                out[i] = (float(bounds[0, j]), float(bounds[1, j]))
        else:
            for i in members:
                rng = np.random.default_rng([seed, _salt("column", n, n_boot)])
                out[i] = column_ci(arrays[i], rng, n_boot, level)
    return [o if o is not None else (float("nan"), float("nan")) for o in out]


def interval(
    values: np.ndarray, seed: int, n_boot: int, level: float = 0.95
) -> tuple[float, float]:
    """:func:`intervals` of one column."""
    return intervals([values], seed, n_boot, level)[0]
