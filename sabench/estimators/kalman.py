"""``estimator=kalman``: a constant-velocity Kalman filter on the position (filterpy).

State ``[row, col, v_row, v_col]``, transition ``F`` with ``dt = 1``, the position observed with
variance ``measurement_var``, and white-noise acceleration of variance ``process_var``
(``filterpy.common.Q_discrete_white_noise``). A track starts at the first sighting with zero
velocity and variances ``init_pos_var`` / ``init_vel_var``; steps without a sighting are
predictions only, so an x-agent re-sighted within ``max_gap`` unseen steps is one filter that
coasted through the gap; after a longer gap (a new track) it starts afresh.

A rollout predicts the moments ``(mean_h, P_h)`` for ``h = 1..H`` one step at a time, each when
first asked for, and turns each into a cell distribution: the Gaussian density at the free cells
within three standard deviations of the mean, normalised. The action distribution at ``h`` weighs
each unit move by the Gaussian of the predicted velocity (covariance ``P_h[2:, 2:] + I / 4``).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from sabench.estimators.base import CellDist, Estimator, Rollout, Track, attr_dict_bytes
from sabench.estimators.propagation import GridDist
from sabench.estimators.settings import EstimatorSettings, check_positive
from sabench.percept import Briefing
from sabench.types import MOVES

if TYPE_CHECKING:
    from filterpy.kalman import KalmanFilter

    from sabench.envs.grid import GridWorldEnv

#: Constant-velocity transition, dt = 1.
F = np.array([[1.0, 0, 1, 0], [0, 1.0, 0, 1], [0, 0, 1.0, 0], [0, 0, 0, 1.0]])
#: The position is observed.
H = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])


def predict_moments(
    x: npt.NDArray[np.float64], p: npt.NDArray[np.float64], q: npt.NDArray[np.float64], h: int
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Mean and covariance ``h`` prediction steps ahead of ``(x, p)``."""
    for _ in range(h):
        x = F @ x
        p = F @ p @ F.T + q
    return x, p


def inverse_2x2(m: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """The inverse of a 2 x 2 matrix in closed form (filterpy's ``KalmanFilter.inv`` hook).

    filterpy inverts the innovation covariance ``S`` (2 x 2 here: the position is observed)
    with ``numpy.linalg.inv`` by default, whose call costs more than the arithmetic.
    """
    (a, b), (c, d) = m.tolist()
    det = a * d - b * c
    return np.array([[d / det, -b / det], [-c / det, a / det]])


def _inverse2(m00: float, m01: float, m11: float) -> tuple[float, float, float]:
    """``(a, b, d)`` of the inverse ``[[a, b], [b, d]]`` of the symmetric ``[[m00, m01], [m01,
    m11]]``."""
    det = m00 * m11 - m01 * m01
    return m11 / det, -m01 / det, m00 / det


def gaussian_cells(
    free: npt.NDArray[np.bool_], mean: npt.NDArray[np.float64], cov: npt.NDArray[np.float64]
) -> CellDist:
    """A 2-D Gaussian over the free cells of ``free`` (``(L, L)``) within 3 sigma of ``mean``.

    Cells below ``1e-9`` of the total density are left out. Returns a
    :class:`~sabench.estimators.propagation.GridDist` over the 3-sigma box.
    """
    size = free.shape[0]
    (c00, c01), (_, c11) = cov.tolist()
    c00, c11 = c00 + 1e-6, c11 + 1e-6
    m0, m1 = mean.tolist()
    s0 = math.sqrt(max(c00, 0.25))
    s1 = math.sqrt(max(c11, 0.25))
    lo0, hi0 = max(math.floor(m0 - 3 * s0), 0), min(math.ceil(m0 + 3 * s0), size - 1)
    lo1, hi1 = max(math.floor(m1 - 3 * s1), 0), min(math.ceil(m1 + 3 * s1), size - 1)
    if lo0 > hi0 or lo1 > hi1:
        lo0 = hi0 = min(max(round(m0), 0), size - 1)
        lo1 = hi1 = min(max(round(m1), 0), size - 1)
    i00, i01, i11 = _inverse2(c00, c01, c11)
    d0 = np.arange(lo0 - m0, hi0 + 0.5 - m0)[:, None]
    d1 = np.arange(lo1 - m1, hi1 + 0.5 - m1)[None, :]
    if c01 == 0.0:
        # Rows and columns independent (the filter's case: both axes move apart): a product.
        dens = np.exp((-0.5 * i00) * d0 * d0) * np.exp((-0.5 * i11) * d1 * d1)
    else:
        dens = np.exp((-0.5 * i00) * d0 * d0 + (-i01) * d0 * d1 + (-0.5 * i11) * d1 * d1)
    dens *= free[lo0 : hi0 + 1, lo1 : hi1 + 1]
    total = float(dens.sum())
    if not total > 0:
        # The mean sits among obstacles: fall back to the nearest free cell.
        fr, fc = np.nonzero(free)
        k = int(np.argmin((fr - mean[0]) ** 2 + (fc - mean[1]) ** 2))
        return {(int(fr[k]), int(fc[k])): 1.0}
    dens[dens <= 1e-9 * total] = 0.0
    dens /= total
    return GridDist(lo0, lo1, dens)


def action_probs(
    velocity: npt.NDArray[np.float64], cov: npt.NDArray[np.float64]
) -> npt.NDArray[np.float64]:
    """Probability of each unit move under a Gaussian velocity, ``(4,)``."""
    (c00, c01), (_, c11) = cov.tolist()
    i00, i01, i11 = _inverse2(c00 + 0.25, c01, c11 + 0.25)
    v0, v1 = velocity.tolist()
    w = []
    for m0, m1 in MOVES:
        d0, d1 = m0 - v0, m1 - v1
        w.append(math.exp(-0.5 * (i00 * d0 * d0 + 2.0 * i01 * d0 * d1 + i11 * d1 * d1)))
    total = sum(w)
    return np.array([x / total for x in w])


class KalmanEstimator(Estimator):
    """One constant-velocity Kalman filter per x-agent."""

    name = "kalman"

    def __init__(
        self,
        horizon: int = 10,
        update_every: int = 1,
        process_var: float = 0.5,
        measurement_var: float = 0.05,
        init_pos_var: float = 0.05,
        init_vel_var: float = 1.0,
    ) -> None:
        # filterpy is imported where a filter is made, not with the config (it imports
        # scipy.stats: 0.5 s of a command's config check).
        from filterpy.common import Q_discrete_white_noise

        super().__init__(horizon, update_every)
        self.q = Q_discrete_white_noise(
            dim=2, dt=1.0, var=process_var, block_size=2, order_by_dim=False
        )
        self.r = np.eye(2) * measurement_var
        self.p0 = np.diag([init_pos_var, init_pos_var, init_vel_var, init_vel_var])
        self.filters: dict[int, tuple[KalmanFilter, int]] = {}
        self._free = np.zeros((0, 0), dtype=bool)

    def _reset(self, briefing: Briefing, env: GridWorldEnv | None) -> None:
        self.filters = {}
        self._free = ~briefing.map.obstacles

    def _update(self, index: int, track: Track, new_track: bool) -> None:
        z = np.array(track.cell, dtype=float)
        held = None if new_track else self.filters.get(index)
        if held is None:
            from filterpy.kalman import KalmanFilter  # a new track only; see __init__

            kf = KalmanFilter(dim_x=4, dim_z=2)
            kf.F, kf.H, kf.Q, kf.R = F.copy(), H.copy(), self.q.copy(), self.r.copy()
            kf.inv = inverse_2x2  # filterpy's hook for the innovation's inverse
            kf.x = np.array([z[0], z[1], 0.0, 0.0])
            kf.P = self.p0.copy()
        else:
            kf, last_t = held
            for _ in range(track.t - last_t):
                kf.predict()
            kf.update(z)
        self.filters[index] = (kf, track.t)

    def moments(
        self, index: int, h: int
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Predicted mean ``(4,)`` and covariance ``(4, 4)`` ``h`` steps after the last sighting."""
        kf, _ = self.filters[index]
        return predict_moments(np.asarray(kf.x, float), np.asarray(kf.P, float), self.q, h)

    def _rollout(self, index: int, track: Track) -> Rollout:
        kf, _ = self.filters[index]
        steps = _Prediction(np.array(kf.x, float), np.array(kf.P, float), self.q, self._free)
        return Rollout.lazy(track, self.horizon, steps)

    def _model_bytes(self) -> int:
        """Bytes of the filters, the free-cell grid and the moments the rollouts hold.

        Counted: the noise and prior matrices ``q``, ``r``, ``p0``; the free-cell grid ``(L, L)``
        bool made from the briefing's map at reset; every filter's arrays (filterpy keeps about
        17 small ones: state, covariances, gain, priors, posteriors) by ``nbytes``, and its
        object, attribute dict and floats by ``sys.getsizeof``. The held rollouts' predicted
        moments are counted by :meth:`Estimator.memory_bytes` (``_Prediction.held_bytes``). The
        map itself is the briefing's, borrowed, and is
        not counted (see :meth:`Estimator.memory_bytes`).

        Returns:
            Bytes.
        """
        size = sys.getsizeof
        total = self.q.nbytes + self.r.nbytes + self.p0.nbytes + self._free.nbytes
        total += size(self.filters)
        for held in self.filters.values():
            kf = held[0]
            attrs = vars(kf)
            total += size(held) + size(kf) + attr_dict_bytes(kf)
            for v in attrs.values():
                if isinstance(v, np.ndarray):
                    total += v.nbytes
                elif isinstance(v, float):
                    total += size(v)
        return int(total)


class _Prediction:
    """A Kalman rollout's next horizons: the moments predicted one step further per call.

    Called, it gives the next horizon's action distribution; :meth:`cells` gives a horizon's
    cell distribution from its position moments.
    """

    __slots__ = ("covs", "free", "means", "p", "q", "x")

    def __init__(
        self,
        x: npt.NDArray[np.float64],
        p: npt.NDArray[np.float64],
        q: npt.NDArray[np.float64],
        free: npt.NDArray[np.bool_],
    ) -> None:
        self.x, self.p, self.q, self.free = x, p, q, free
        #: Position moments per horizon made (views of that horizon's state).
        self.means: list[npt.NDArray[np.float64]] = []
        self.covs: list[npt.NDArray[np.float64]] = []

    def __call__(self) -> npt.NDArray[np.float64]:
        x = self.x = F @ self.x
        p = self.p = F @ self.p @ F.T + self.q
        self.means.append(x[:2])
        self.covs.append(p[:2, :2])
        return action_probs(x[2:], p[2:, 2:])

    def cells(self, h: int, previous: CellDist, action_probs: npt.NDArray[np.float64]) -> CellDist:
        """Horizon ``h``'s cell distribution (its moments are made with its action row)."""
        return gaussian_cells(self.free, self.means[h - 1], self.covs[h - 1])

    def held_bytes(self, est: object) -> int:
        """Bytes of this object, its lists and the states ``(4,)`` and ``(4, 4)`` float64 it
        keeps: the one it started from until a horizon is made, then one per horizon made (the
        moments are views of them)."""
        size = sys.getsizeof
        states = max(len(self.means), 1) * (4 + 16) * 8
        return size(self) + size(self.means) + size(self.covs) + states


@dataclass
class KalmanConfig(EstimatorSettings):
    """Schema of ``conf/estimator/kalman.yaml``."""

    #: Registry key.
    name: str = "kalman"
    #: Variance of the white-noise acceleration (cells^2 / step^4).
    process_var: float = 0.5
    #: Variance of an observed position (cells^2); observations are exact cells.
    measurement_var: float = 0.05
    #: Initial position variance of a new track.
    init_pos_var: float = 0.05
    #: Initial velocity variance of a new track (its velocity is unknown).
    init_vel_var: float = 1.0

    def validate(self) -> None:
        """Check the variances."""
        super().validate()
        for key in ("process_var", "measurement_var", "init_pos_var", "init_vel_var"):
            check_positive(f"estimator.{key}", getattr(self, key))

    def build(self) -> KalmanEstimator:
        """A :class:`KalmanEstimator`."""
        estimator = KalmanEstimator(
            self.horizon,
            self.update_every,
            self.process_var,
            self.measurement_var,
            self.init_pos_var,
            self.init_vel_var,
        )
        return self.shared(estimator)
