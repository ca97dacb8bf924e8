"""Non-inferiority of rare paired events: "A is as safe as B" within an absolute margin.

The question the frontier asks of a sensing setting A against the widest fixed radius B, on the
same episodes: is A's mean excess of agent collisions per episode, ``mu = E[a_i - b_i]``, below
a margin ``delta`` fixed in advance (:data:`MARGIN`)? Collisions are rare (a few per hundred
episodes), most pairs are equal, and a percentile bootstrap of the paired differences gives
``[0, 0]`` whenever no pair differs, which claims safety from no evidence at all. So:

**The data.** Per pair the excess ``d_i = a_i - b_i``; the *discordant collisions* are
``U = sum max(d_i, 0)`` (A's extra collisions) and ``V = sum max(-d_i, 0)`` (B's). Equal pairs
carry no information on ``mu`` and drop out. ``U`` and ``V`` are modelled as independent
Poisson counts with means ``n * lu`` and ``n * lv`` (rare events; ``mu = lu - lv``): for
counts of 0 or 1 per episode the binomial variance is below the Poisson one, so the model errs
on the safe side, and the report states how many discordant pairs differ by more than one.

**The test** of ``H0: mu >= delta`` against ``mu < delta`` is the score test for a difference of
two Poisson means (the Miettinen-Nurminen form): with ``D0 = n * delta`` and ``b~`` the
maximum-likelihood ``n * lv`` under ``H0``'s boundary,

    Z = (U - V - D0) / sqrt(2 b~ + D0),

made **exact** by its critical value: ``z*(D0)`` is the largest threshold whose size,
``max_b P(Z <= z*)`` with ``U ~ Poisson(b + D0)``, ``V ~ Poisson(b)``, is at most
:data:`ALPHA` over a grid of the nuisance ``b`` from 0 to :data:`B_MAX` (beyond it the normal
limit holds). A is **as safe** when ``Z <= z*``. Why this test: it needs no events to decide
(with ``U = V = 0`` it passes once ``n * delta`` is large enough, about 2.7 for ``alpha =
0.05``, and not before), it uses the pairing (equal pairs drop out), and its size holds for
every value of the unknown rate, which the conditional binomial test on the discordant
collisions does not (with B never colliding it passes a true excess of ``delta`` more than half
the time). The mirror test of ``mu <= delta`` (``Z >= z_{1-alpha}``, the normal critical value: it
backs no claim) says **worse**; neither: **inconclusive**.

**Power** against a true excess of 0 at a discordance rate ``q`` (discordant collisions per
episode): ``P(Z <= z*)`` with ``U, V ~ Poisson(n q / 2)``, summed exactly; :func:`episodes_for`
gives the ``n`` for a power.

There is no random draw anywhere in a verdict: it cannot depend on a seed or on the order of
the tests.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

#: The absolute margin, agent collisions per episode, fixed in advance.
MARGIN = 0.005
#: One-sided level of each test (the 90% two-sided interval's bounds).
ALPHA = 0.05
#: The nuisance grid's top (expected discordant collisions of B); beyond it the score test's
#: size is its normal limit, ``Phi(z*) < alpha``.
B_MAX = 400.0
#: Verdicts.
AS_SAFE, WORSE, INCONCLUSIVE = "as safe", "worse", "inconclusive"


def _nuisance(u: np.ndarray, v: np.ndarray, d0: float) -> np.ndarray:
    """The restricted MLE of V's mean under ``E[U] - E[V] = d0`` (>= 0)."""
    n = u + v
    bb = 2.0 * d0 - n
    disc = bb * bb + 8.0 * v * d0
    return np.maximum((-bb + np.sqrt(disc)) / 4.0, 0.0)


def score(u: np.ndarray | int, v: np.ndarray | int, d0: float) -> np.ndarray:
    """The score statistic ``Z`` of ``H0: E[U] - E[V] = d0`` (module docstring)."""
    u = np.asarray(u, dtype=float)
    v = np.asarray(v, dtype=float)
    b = _nuisance(u, v, d0) if d0 > 0 else (u + v) / 2.0
    var = 2.0 * b + d0
    with np.errstate(divide="ignore", invalid="ignore"):
        z = (u - v - d0) / np.sqrt(var)
    # No discordant collision and no margin: nothing to tell apart.
    return np.where(var > 0, z, 0.0)


def _grid() -> np.ndarray:
    """Nuisance values: dense near 0, where discreteness makes the size swing."""
    return np.unique(np.concatenate([np.linspace(0, 10, 101), np.geomspace(10, B_MAX, 60)]))


@functools.lru_cache(maxsize=256)
def critical(d0: float, alpha: float = ALPHA) -> float:
    """``z*(d0)``: the largest threshold with ``max_b P(Z <= z*) <= alpha`` (module docstring).

    Computed over a support ``u, v < K`` that holds all but a negligible tail of the largest
    nuisance, by bisection on the threshold; cached per ``(d0, alpha)``.
    """
    top = B_MAX + d0
    k = int(top + 12 * math.sqrt(top) + 20)
    grid = np.arange(k)
    z = score(grid[:, None], grid[None, :], d0)  # z[u, v]
    bs = _grid()
    pv = stats.poisson.pmf(grid[None, :], bs[:, None])  # (n_b, k): P(V = v)
    means_u = bs + d0

    def size(threshold: float) -> float:
        # For each v, the u's with Z <= threshold (Z rises with u): u <= u*(v).
        inside = z <= threshold
        ustar = np.where(inside.any(axis=0), k - 1 - np.argmax(inside[::-1, :], axis=0), -1)
        cdf = stats.poisson.cdf(ustar[None, :], means_u[:, None])  # P(U <= u*(v))
        cdf = np.where(ustar[None, :] < 0, 0.0, cdf)
        return float((pv * cdf).sum(axis=1).max())

    lo, hi = -12.0, stats.norm.ppf(alpha)  # size(lo) ~ 0; the normal limit's bound at hi
    if size(hi) <= alpha:
        return float(hi)
    for _ in range(30):
        mid = (lo + hi) / 2
        if size(mid) <= alpha:
            lo = mid
        else:
            hi = mid
    return float(lo)


@dataclass(frozen=True)
class Comparison:
    """One non-inferiority comparison of A against B on ``pairs`` paired episodes."""

    #: Paired episodes.
    pairs: int
    #: Mean paired excess of A over B (collisions per episode).
    excess: float
    #: A's and B's discordant collisions (module docstring).
    up: int
    down: int
    #: Discordant pairs that differ by more than one collision.
    multi: int
    #: Score interval of the excess, each bound one-sided at ALPHA (display only).
    lower: float
    upper: float
    #: The statistic and the exact critical values of both tests.
    z: float
    verdict: str
    #: Power against a true excess of 0 at this comparison's discordance rate.
    power: float
    margin: float = MARGIN

    @property
    def rate(self) -> float:
        """Discordant collisions per episode."""
        return (self.up + self.down) / max(self.pairs, 1)


@functools.lru_cache(maxsize=16)
def _z(p: float) -> float:
    """The normal quantile (cached: scipy's call costs more than everything else here)."""
    return float(stats.norm.ppf(p))


def _score_bound(u: int, v: int, n: int, upper: bool, alpha: float) -> float:
    """The score interval's bound: the ``d0 / n`` at which ``Z`` crosses ``-z`` (upper) or
    ``+z`` (lower), ``z`` the normal ``1 - alpha`` quantile; ``Z`` falls as ``d0`` rises."""
    zc = _z(1 - alpha)
    target = -zc if upper else zc
    reach = u + v + 10.0 + 5.0 * math.sqrt(u + v + 1.0)
    lo, hi = -reach, reach
    for _ in range(50):
        mid = (lo + hi) / 2
        if _signed_score(u, v, mid) > target:
            lo = mid
        else:
            hi = mid
    return (lo + hi) / 2 / n


def _scalar_score(u: float, v: float, d0: float) -> float:
    """:func:`score` of one pair of counts (plain floats: the bisections call it often)."""
    if d0 > 0:
        bb = 2.0 * d0 - u - v
        b = max((-bb + math.sqrt(bb * bb + 8.0 * v * d0)) / 4.0, 0.0)
    else:
        b = (u + v) / 2.0
    var = 2.0 * b + d0
    return (u - v - d0) / math.sqrt(var) if var > 0 else 0.0


def _signed_score(u: int, v: int, d0: float) -> float:
    """``Z`` for any sign of ``d0`` (a negative margin swaps the roles of U and V)."""
    if d0 >= 0:
        return _scalar_score(u, v, d0)
    return -_scalar_score(v, u, -d0)


def power(n: int, rate: float, margin: float = MARGIN, alpha: float = ALPHA) -> float:
    """Power of the as-safe test at ``n`` pairs against a true excess of 0, discordant
    collisions arriving at ``rate`` per episode (half each way)."""
    d0 = n * margin
    zc = critical(round(d0, 9), alpha)
    mean = n * rate / 2
    k = int(mean + 12 * math.sqrt(mean + 1) + 20)
    grid = np.arange(k)
    p = stats.poisson.pmf(grid, mean) if mean > 0 else (grid == 0).astype(float)
    z = score(grid[:, None], grid[None, :], d0)
    return float((p[:, None] * p[None, :] * (z <= zc)).sum())


def episodes_for(
    rate: float, target: float = 0.8, margin: float = MARGIN, alpha: float = ALPHA
) -> int:
    """About how many pairs give :func:`power` ``target`` at ``rate``: the normal
    approximation ``n = rate (z_alpha + z_power)^2 / margin^2``, to the next 50 (the exact
    power at the ``n`` used is :func:`power`)."""
    za = _z(1 - alpha)
    z = za + _z(target)
    # With no discordance at all the test still needs n * margin > za^2 to pass.
    n = max(rate * z * z / (margin * margin), za * za / margin)
    return int(50 * math.ceil(n / 50))


def compare(
    a: np.ndarray, b: np.ndarray, margin: float = MARGIN, alpha: float = ALPHA
) -> Comparison:
    """Test "A is as safe as B" on paired per-episode counts ``a``, ``b`` (module docstring)."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    n = len(d)
    if n == 0:
        return Comparison(0, math.nan, 0, 0, 0, math.nan, math.nan, math.nan, INCONCLUSIVE, 0.0)
    u = int(np.clip(d, 0, None).sum())
    v = int(np.clip(-d, 0, None).sum())
    multi = int((np.abs(d) > 1).sum())
    d0 = n * margin
    z = _scalar_score(u, v, d0)
    if z <= critical(round(d0, 9), alpha):
        verdict = AS_SAFE
    elif z >= _z(1 - alpha):  # the mirror test, normal critical value
        verdict = WORSE
    else:
        verdict = INCONCLUSIVE
    return Comparison(
        pairs=n,
        excess=float(d.mean()),
        up=u,
        down=v,
        multi=multi,
        lower=_score_bound(u, v, n, upper=False, alpha=alpha),
        upper=_score_bound(u, v, n, upper=True, alpha=alpha),
        z=z,
        verdict=verdict,
        power=power(n, (u + v) / n, margin, alpha),
        margin=margin,
    )
