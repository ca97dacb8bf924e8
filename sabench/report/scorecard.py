"""The paper-claims scorecard: each claim of the paper's results section as a computed check.

Every check reads result tables, states its criterion, gives the measured figure and a verdict:
``supported``, ``not supported``, ``inconclusive`` (the data cannot tell at the stated
confidence), ``not a test`` (the data are such that no outcome could have failed the criterion:
the verdict would read the configuration, not the result;
:func:`sabench.report.coverage.bound_by_config`), or ``not measured`` (no result of the needed
shape was given to the report). Nothing here is typed in:
change the results and the verdicts follow.

=================================================  ==========================================
claim (paper Sec. IV)                              check
=================================================  ==========================================
time to destination grows linearly with size       per controller, least squares of the mean
                                                   time over size: slope > 0, R^2 >= 0.95 and a
                                                   quadratic that hardly bends (curvature share
                                                   <= 0.2; not supported: slope <= 0, R^2 < 0.8
                                                   or share > 0.5)
collisions fall as size grows                      fall of the line fitted to the per-size means
                                                   over the size range, as a share of their
                                                   mean: 95% CI above 10% (below 10%: not
                                                   supported)
learning controllers converge to the shortest      the paired excess (t - t_sp) / t_sp shrinks
path as size grows                                 with size (slope CI below 0) and is within 2%
                                                   at the largest size (not supported: no
                                                   shrink and still above 2%)
time to destination and collisions roughly         spread (max - min) over radius of the pooled
constant over radius                               mean relative to its mean, basic bootstrap
                                                   95% CI within 10% (beyond 10%: not
                                                   supported); radius >= 1 also apart
memory and CPU grow with radius                    relative growth over the radius range from
                                                   a least-squares slope of per-size normalised
                                                   figures: CI above 5% (within +-5%, or below:
                                                   not supported)
the estimator stays within the risk threshold      GRU trust horizon h* at R_max: |h* - 7| <= 1
for about seven steps                              (h* <= 4 or >= 10: not supported)
=================================================  ==========================================

Trends over size are fitted on one mean per size, never on episodes as if independent: in a
Fig. 4 sweep episode i of a size is the same world at every radius.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd
from scipy import stats

#: Verdicts, in the order the report sorts them.
VERDICTS: tuple[str, ...] = (
    "supported",
    "not supported",
    "inconclusive",
    "not a test",
    "not measured",
)
#: The verdict of a check whose data could not have failed it.
NOT_A_TEST = "not a test"
#: R^2 above which a linear fit counts as linear, and below which it does not.
LINEAR_R2: tuple[float, float] = (0.95, 0.8)
#: Curvature share (:func:`_curvature_share`) up to which a fit is straight, and beyond which
#: it is curved.
CURVATURE: tuple[float, float] = (0.2, 0.5)
#: Smallest fall of collisions over the size range (relative to their mean) that counts.
FALL_MIN = 0.10
#: Relative excess over the shortest path that counts as converged.
CONVERGED = 0.02
#: Largest spread over radius (relative) that still reads as "roughly constant".
CONSTANT_TOLERANCE = 0.10
#: Smallest growth over the radius range (relative) that counts as growing.
GROWTH_MIN = 0.05
#: The paper's trust horizon and the tolerance of "about".
PAPER_HORIZON, HORIZON_TOLERANCE = 7, 1


@dataclass(frozen=True)
class Check:
    """One row of the scorecard.

    Attributes:
        claim: The paper's claim, in words.
        subject: What was checked (a controller, a figure), or ``all``.
        measured: The measured figure, in words with numbers.
        criterion: The rule that gives the verdict.
        verdict: One of :data:`VERDICTS`.
        source: The results it was computed from.
    """

    claim: str
    subject: str
    measured: str
    criterion: str
    verdict: str
    source: str = ""


def _fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float, float]:
    """Least squares ``y = a + b x``: ``(a, b, se_b, r2)``."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    keep = ~(np.isnan(x) | np.isnan(y))
    x, y = x[keep], y[keep]
    if x.size < 3 or np.ptp(x) == 0:
        return float("nan"), float("nan"), float("nan"), float("nan")
    b, a = np.polyfit(x, y, 1)
    resid = y - (a + b * x)
    ss_res = float(resid @ resid)
    ss_tot = float(((y - y.mean()) ** 2).sum())
    se = float(np.sqrt(ss_res / (x.size - 2) / ((x - x.mean()) ** 2).sum()))
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else 1.0
    return float(a), float(b), se, r2


def _sign_verdict(lo: float, hi: float, want: str) -> str:
    """``supported`` if the CI lies on the wanted side of 0, ``not supported`` if on the other."""
    if np.isnan(lo) or np.isnan(hi):
        return "inconclusive"
    below, above = hi < 0, lo > 0
    if want == "negative":
        return "supported" if below else "not supported" if above else "inconclusive"
    return "supported" if above else "not supported" if below else "inconclusive"


def _combine(verdicts: list[str]) -> str:
    """One verdict of several subjects: all supported, any not supported, else inconclusive."""
    if not verdicts:
        return "not measured"
    if all(v == "supported" for v in verdicts):
        return "supported"
    if any(v == "not supported" for v in verdicts):
        return "not supported"
    return "inconclusive"


def values_label(values: Iterable[float]) -> str:
    """The values a check ran over, as a reader needs them: a range only when contiguous.

    ``0..7`` for 0, 1, ..., 7; ``15, 20, ..., 100`` for an even step; ``0, 3, 7`` otherwise.
    """
    vals = sorted({float(v) for v in values})
    text = [f"{v:g}" for v in vals]
    steps = {round(b - a, 9) for a, b in itertools.pairwise(vals)}
    if len(vals) >= 3 and steps == {1.0}:
        return f"{text[0]}..{text[-1]}"
    if len(vals) >= 5 and len(steps) == 1:
        return f"{text[0]}, {text[1]}, ..., {text[-1]}"
    return ", ".join(text)


def not_measured(claim: str, why: str) -> Check:
    """The row of a claim no given result can check."""
    return Check(claim, "all", why, "", "not measured")


def _time(episodes: pd.DataFrame) -> pd.Series:
    return episodes["steps"].where(episodes["success"].astype(bool))


CLAIM_LINEAR = "time to destination grows linearly with size"


def _curvature_share(x: np.ndarray, y: np.ndarray) -> float:
    """How far a quadratic bends over the range of ``x``, relative to the line's rise.

    ``|c| (x_max - x_min)^2 / |b| (x_max - x_min)`` for the quadratic ``a + b x + c x^2`` and the
    line's slope ``b``: 0 for a straight line, 0.74 for ``t = 0.004 L^2`` over 15..100.
    """
    span = float(np.ptp(x))
    c = float(np.polyfit(x, y, 2)[0])
    b = float(np.polyfit(x, y, 1)[0])
    return abs(c) * span**2 / (abs(b) * span) if b else float("inf")


def linear_time(episodes: pd.DataFrame, source: str = "") -> list[Check]:
    """Per controller: least squares of the mean time to destination against size.

    Linear means a rising line that explains the means (R^2) and a quadratic that hardly bends
    away from it (curvature share, :func:`_curvature_share`): a parabola can have a high R^2.
    """
    (r2_ok, r2_bad), (bend_ok, bend_bad) = LINEAR_R2, CURVATURE
    criterion = (
        f"slope > 0, R^2 >= {r2_ok} and curvature share <= {bend_ok} (not supported: slope <= 0, "
        f"R^2 < {r2_bad} or curvature share > {bend_bad})"
    )
    rows, verdicts = [], []
    frame = episodes.assign(time=_time(episodes))
    for controller, group in frame.groupby("controller", sort=True):
        means = group.groupby("size")["time"].mean().dropna()
        a, b, _, r2 = _fit(means.index.to_numpy(), means.to_numpy())
        bend = (
            _curvature_share(means.index.to_numpy(float), means.to_numpy())
            if means.size >= 4
            else float("nan")
        )
        if np.isnan(b) or np.isnan(bend):
            verdict = "inconclusive"
        elif b > 0 and r2 >= r2_ok and bend <= bend_ok:
            verdict = "supported"
        elif b <= 0 or r2 < r2_bad or bend > bend_bad:
            verdict = "not supported"
        else:
            verdict = "inconclusive"
        verdicts.append(verdict)
        measured = (
            f"{b:.3f} steps per cell of L (intercept {a:.1f}), R^2 = {r2:.4f}, curvature share "
            f"{bend:.2f}, over {means.size} sizes {values_label(means.index)}"
        )
        rows.append(Check(CLAIM_LINEAR, str(controller), measured, criterion, verdict, source))
    if not rows:
        return [not_measured(CLAIM_LINEAR, "no navigation results over several sizes")]
    return [_summary_row(CLAIM_LINEAR, rows, criterion, source), *rows]


def _summary_row(claim: str, rows: list[Check], criterion: str, source: str) -> Check:
    verdict = _combine([r.verdict for r in rows])
    counts = ", ".join(f"{r.subject}: {r.verdict}" for r in rows)
    return Check(claim, "all", counts, criterion, verdict, source)


def _change_over_range(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float, float]:
    """Fitted change of ``y`` from ``min(x)`` to ``max(x)`` with a 95% t-interval: ``(d, lo, hi,
    mean of y)``. The fit runs on one point per ``x`` (a per-size mean), so episodes that share a
    world across radii never count as independent and a bent trend widens the interval."""
    b, lo, hi = _slope_ci(x, y)
    span = float(np.ptp(x))
    return b * span, lo * span, hi * span, float(np.nanmean(y))


def _slope_ci(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Least-squares slope of ``y`` over ``x`` with its 95% t-interval: ``(b, lo, hi)``."""
    _, b, se, _ = _fit(x, y)
    q = float(stats.t.ppf(0.975, max(x.size - 2, 1)))
    return b, b - q * se, b + q * se


CLAIM_COLLISIONS = "collisions fall as size grows"


def collisions_fall(
    episodes: pd.DataFrame, source: str = "", controllers: list[str] | None = None
) -> list[Check]:
    """Per controller: the fitted relative change of collisions per episode over the sizes."""
    m = FALL_MIN
    criterion = (
        f"the fall of the line fitted to the per-size mean collisions per episode, from the "
        f"smallest to the largest size, as a share of their mean over sizes: 95% CI above "
        f"{m:.0%} (CI below {m:.0%}: not supported)"
    )
    rows = []
    for controller, group in episodes.groupby("controller", sort=True):
        if controllers is not None and controller not in controllers:
            continue
        by_size = group.groupby("size")["collisions"].mean()
        if by_size.size < 3:
            continue
        d, lo, hi, mean = _change_over_range(by_size.index.to_numpy(float), by_size.to_numpy())
        if mean > 0:
            rel, rlo, rhi = d / mean, lo / mean, hi / mean
            verdict = "supported" if rhi < -m else "not supported" if rlo > -m else "inconclusive"
        else:
            rel = rlo = rhi = float("nan")
            verdict = "inconclusive"  # no collision at any size: nothing to fall
        measured = _fall_text(by_size, d, lo, hi, rel, rlo, rhi, mean, len(group))
        rows.append(Check(CLAIM_COLLISIONS, str(controller), measured, criterion, verdict, source))
    if not rows:
        return [not_measured(CLAIM_COLLISIONS, "no navigation results over several sizes")]
    return [_summary_row(CLAIM_COLLISIONS, rows, criterion, source), *rows]


def _fall_text(
    by_size: pd.Series,
    d: float,
    lo: float,
    hi: float,
    rel: float,
    rlo: float,
    rhi: float,
    mean: float,
    episodes: int,
) -> str:
    """The collisions check in words: the measured ends, then the fitted line's fall (or rise)
    over the size range, per episode and as a share of the mean over sizes."""
    first, last = int(by_size.index[0]), int(by_size.index[-1])
    ends = (
        f"collisions per episode: {by_size.iloc[0]:.3f} at L={first}, {by_size.iloc[-1]:.3f} "
        f"at L={last}, mean {mean:.4f} over the {by_size.size} sizes {values_label(by_size.index)}"
    )
    # The check is on the change; it reads as a fall (a positive number) when it is one.
    word, s = ("falls", -1.0) if d <= 0 else ("rises", 1.0)
    lo_, hi_ = sorted((s * lo, s * hi))
    fitted = (
        f"the line fitted to the per-size means {word} by {s * d:.4f} [{lo_:.4f}, {hi_:.4f}] "
        f"collisions per episode from L={first} to L={last}"
    )
    if np.isnan(rel):
        return f"{ends}; {fitted} ({episodes} episodes)"
    rlo_, rhi_ = sorted((s * rlo, s * rhi))
    share = f"{s * rel:.0%} [{rlo_:.0%}, {rhi_:.0%}] of that mean"
    return f"{ends}; {fitted}, {share} ({episodes} episodes)"


CLAIM_CONVERGE = "learning controllers converge to the shortest path as size grows"


def converge(episodes: pd.DataFrame, source: str = "", baseline: str = "dijkstra") -> list[Check]:
    """Per learning controller: does its paired relative excess over the baseline shrink to ~0?"""
    near = CONVERGED
    criterion = (
        f"the paired excess (t - t_{baseline}) / t_{baseline} shrinks with size (95% CI of the "
        f"slope of its per-size means below 0) and is within {near:.0%} at the largest size "
        f"(upper 95% bound); not supported: the slope's CI is not below 0 and the excess at the "
        f"largest size stays above {near:.0%}"
    )
    if baseline not in set(episodes["controller"]):
        return [not_measured(CLAIM_CONVERGE, f"no {baseline} episodes to pair with")]
    keys = ["size", "radius", "seed", "episode"]
    base = episodes[episodes["controller"] == baseline][[*keys, "steps", "map_id"]]
    rows = []
    for controller, group in episodes.groupby("controller", sort=True):
        if controller == baseline:
            continue
        both = group[[*keys, "steps", "map_id"]].merge(base, on=keys, suffixes=("", "_base"))
        if not (both["map_id"] == both["map_id_base"]).all():
            raise ValueError("paired episodes with different worlds: the pairing is broken")
        excess = (both["steps"] - both["steps_base"]) / both["steps_base"]
        by_size = excess.groupby(both["size"]).mean()
        if by_size.size < 3:
            continue
        b, lo, hi = _slope_ci(by_size.index.to_numpy(float), by_size.to_numpy())
        last = excess[both["size"] == by_size.index[-1]]
        end_hi = float(last.mean() + 1.96 * last.std(ddof=1) / np.sqrt(last.size))
        end_lo = float(last.mean() - 1.96 * last.std(ddof=1) / np.sqrt(last.size))
        if hi < 0 and end_hi <= near:
            verdict = "supported"
        elif lo >= 0 or (hi >= 0 and end_lo > near):
            verdict = "not supported"
        else:
            verdict = "inconclusive"
        # The slope of a fraction per cell, as percentage points per 10 cells of L.
        pp = [100 * 10 * v for v in (b, lo, hi)]
        measured = (
            f"excess over {baseline} {by_size.iloc[0]:.1%} at L={int(by_size.index[0])}, "
            f"{by_size.iloc[-1]:.1%} [{end_lo:.1%}, {end_hi:.1%}] at "
            f"L={int(by_size.index[-1])}; its fitted trend {pp[0]:+.2f} [{pp[1]:+.2f}, "
            f"{pp[2]:+.2f}] percentage points per 10 cells of L ({len(both)} pairs)"
        )
        rows.append(Check(CLAIM_CONVERGE, str(controller), measured, criterion, verdict, source))
    if not rows:
        return [not_measured(CLAIM_CONVERGE, "no learning controller beside the shortest path")]
    return [_summary_row(CLAIM_CONVERGE, rows, criterion, source), *rows]


CLAIM_CONSTANT = "time to destination and collisions roughly constant over radius"


def radius_spread(
    episodes: pd.DataFrame, column: str, seed: int = 0, n_boot: int = 400
) -> tuple[float, float, float, np.ndarray]:
    """Spread over radius of a metric's mean, relative to its mean over radii, with a 95% CI.

    The per-radius mean is pooled over sizes (every size weighs as much as its own mean, so rare
    events at large sizes do not make noisy ratios), divided by its mean over radius; the spread
    is ``max - min`` of that profile. A maximum minus a minimum of noisy means is biased upward,
    so the interval is the basic bootstrap interval ``[2s - q97.5, 2s - q2.5]``, which corrects
    that bias to first order. The bootstrap resamples episode indices, the same at every radius
    and size, keeping the pairing (episode i is one world at every radius).

    Returns:
        ``(spread, lo, hi, profile)`` with the profile indexed by the sorted radii.
    """
    frame = episodes[["size", "radius", "episode", column]].dropna()
    cube = frame.pivot_table(index=["size", "radius"], columns="episode", values=column)
    sizes = sorted(frame["size"].unique())
    radii = sorted(frame["radius"].unique())
    full = pd.MultiIndex.from_product([sizes, radii], names=["size", "radius"])
    values = cube.reindex(full).to_numpy().reshape(len(sizes), len(radii), -1)

    def profile(v: np.ndarray) -> np.ndarray:
        means = np.nanmean(v, axis=-1)  # (..., size, radius)
        pooled = np.nansum(means, axis=-2)  # (..., radius)
        norm = pooled.mean(axis=-1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(norm > 0, pooled / norm, 1.0)

    point = profile(values)
    rng = np.random.default_rng([seed, 7])
    n = values.shape[-1]
    spreads = []
    for _ in range(0, n_boot, 50):
        idx = rng.integers(0, n, size=(50, n))
        sample = np.moveaxis(values[:, :, idx], 2, 0)  # (50, size, radius, n)
        prof = profile(sample)
        spreads.append(prof.max(axis=-1) - prof.min(axis=-1))
    boot = np.concatenate(spreads)
    q_lo, q_hi = np.quantile(boot, [0.025, 0.975])
    spread = float(point.max() - point.min())
    return spread, max(0.0, 2 * spread - float(q_hi)), 2 * spread - float(q_lo), point


def constant_over_radius(episodes: pd.DataFrame, source: str = "", seed: int = 0) -> list[Check]:
    """Per controller and metric: is the spread over radius within the tolerance?

    Checked over every radius, and over radius >= 1 apart: radius 0 is blind (the o-agent never
    sees an x-agent), so it can drive a verdict on its own.
    """
    tol = CONSTANT_TOLERANCE
    criterion = (
        f"the 95% CI (basic bootstrap) of the spread over radius of the pooled mean, relative to "
        f"its mean over radius, within {tol:.0%} (CI beyond {tol:.0%}: not supported)"
    )
    frame = episodes.assign(time=_time(episodes))
    rows = []
    for controller, group in frame.groupby("controller", sort=True):
        for where, part in (("", group), (", r >= 1", group[group["radius"] >= 1])):
            if part["radius"].nunique() < 3:
                continue
            for column, label in (("time", "time to destination"), ("collisions", "collisions")):
                spread, lo, hi, prof = radius_spread(part, column, seed=seed)
                verdict = (
                    "supported" if hi <= tol else "not supported" if lo > tol else "inconclusive"
                )
                shape = ", ".join(f"{p:.2f}" for p in prof)
                measured = (
                    f"spread {spread:.1%} [{lo:.1%}, {hi:.1%}]; relative mean by radius "
                    f"{values_label(part['radius'].unique())}: {shape}"
                )
                subject = f"{controller}: {label}{where}"
                rows.append(Check(CLAIM_CONSTANT, subject, measured, criterion, verdict, source))
    if not rows:
        return [not_measured(CLAIM_CONSTANT, "no navigation results over three or more radii")]
    every = [r for r in rows if "r >= 1" not in r.subject]
    return [_summary_row(CLAIM_CONSTANT, every, criterion, source), *rows]


CLAIM_GROWTH = "memory and CPU grow with radius"
#: The figures the growth claim is checked on: (column of the cell table, label).
GROWTH_FIGURES: tuple[tuple[str, str], ...] = (
    ("cpu_percent_psutil", "CPU, psutil cpu_percent over the job"),
    ("memory_percent_psutil", "memory, psutil memory_percent at the job's end"),
    ("decision_cpu_us_per_step", "CPU, the o-agent's decision CPU per step"),
    ("decision_mem_kb", "memory, the o-agent's decision memory"),
)


def radius_growth(cells: pd.DataFrame, column: str) -> tuple[float, float, float]:
    """Relative growth over the radius range of a per-size normalised figure, with a 95% CI.

    Each size's figures are divided by their mean over radius, and a least-squares line over
    radius through all the cells gives the slope; growth = slope x (r_max - r_min).
    """
    frame = cells[["size", "radius", column]].dropna()
    norm = frame.groupby("size")[column].transform("mean")
    y = (frame[column] / norm.where(norm > 0)).to_numpy()
    x = frame["radius"].to_numpy(float)
    _, b, se, _ = _fit(x, y)
    span = float(np.ptp(x)) if x.size else float("nan")
    return b * span, (b - 1.96 * se) * span, (b + 1.96 * se) * span


def grows_with_radius(cells: pd.DataFrame, source: str = "") -> list[Check]:
    """Per controller and figure: does it grow over the radius range by more than GROWTH_MIN?"""
    g = GROWTH_MIN
    criterion = (
        f"95% CI of the relative growth over the radius range above {g:.0%} "
        f"(CI within +-{g:.0%}, or below 0: not supported)"
    )
    rows = []
    for controller, group in cells.groupby("controller", sort=True):
        if group["radius"].nunique() < 3:
            continue
        for column, label in GROWTH_FIGURES:
            if column not in group or group[column].isna().all():
                continue
            growth, lo, hi = radius_growth(group, column)
            if lo > g:
                verdict = "supported"
            elif hi < 0 or (-g < lo and hi < g):
                verdict = "not supported"
            else:
                verdict = "inconclusive"
            measured = (
                f"{growth:+.1%} [{lo:+.1%}, {hi:+.1%}] from the smallest to the largest radius"
            )
            rows.append(
                Check(CLAIM_GROWTH, f"{controller}: {label}", measured, criterion, verdict, source)
            )
    if not rows:
        return [not_measured(CLAIM_GROWTH, "no navigation results over three or more radii")]
    # The paper's psutil figures and the o-agent's own figures answer the claim separately.
    summaries = []
    for kind, label in (("psutil", "psutil figures"), ("o-agent", "the o-agent's own figures")):
        part = [r for r in rows if (kind == "psutil") == ("psutil" in r.subject)]
        if part:
            row = _summary_row(CLAIM_GROWTH, part, criterion, source)
            summaries.append(Check(CLAIM_GROWTH, f"all: {label}", *_rest(row)))
    return [*summaries, *rows]


def _rest(row: Check) -> tuple[str, str, str, str]:
    return row.measured, row.criterion, row.verdict, row.source


CLAIM_HORIZON = "the estimator stays within the risk threshold for about seven steps"


def horizon_claim(trust: pd.DataFrame, r_max: float, source: str = "") -> list[Check]:
    """The GRU's trust horizon at ``r_max`` against the paper's seven steps."""
    criterion = (
        f"|h* - {PAPER_HORIZON}| <= {HORIZON_TOLERANCE} at R_max = {r_max:g} "
        f"(h* <= {PAPER_HORIZON - 3} or >= {PAPER_HORIZON + 3}: not supported)"
    )
    if trust.empty or "gru" not in set(trust.get("estimator", [])):
        return [not_measured(CLAIM_HORIZON, "no horizon study of the GRU")]
    rows = trust[(trust["estimator"] == "gru") & np.isclose(trust["threshold"], r_max)]
    if rows.empty:
        return [not_measured(CLAIM_HORIZON, f"no trust horizon at R_max = {r_max:g}")]
    out = []
    for _, row in rows.iterrows():
        h, h_ci = int(row["trust_horizon"]), int(row["trust_horizon_upper_ci"])
        if abs(h - PAPER_HORIZON) <= HORIZON_TOLERANCE:
            verdict = "supported"
        elif h <= PAPER_HORIZON - 3 or h >= PAPER_HORIZON + 3:
            verdict = "not supported"
        else:
            verdict = "inconclusive"
        measured = f"h* = {h} (from the risk's upper 95% bound: {h_ci}) at R_max = {r_max:g}"
        out.append(Check(CLAIM_HORIZON, "gru", measured, criterion, verdict, source))
    return out


def table(checks: list[Check]) -> pd.DataFrame:
    """The scorecard as a table, one row per check."""
    return pd.DataFrame([asdict(c) for c in checks])
