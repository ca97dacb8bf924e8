"""``estimator=kalman``: a constant-velocity Kalman filter on the position (filterpy).

State ``[row, col, v_row, v_col]``, transition ``F`` with ``dt = 1``, the position observed with
variance ``measurement_var``, and white-noise acceleration of variance ``process_var``
(``filterpy.common.Q_discrete_white_noise``). A track starts at the first sighting with zero
velocity and variances ``init_pos_var`` / ``init_vel_var``; steps without a sighting are
predictions only, so a re-acquired x-agent is one filter that coasted through the gap.

A rollout predicts the moments ``(mean_h, P_h)`` for ``h = 1..H`` in closed form and turns each
into a cell distribution: the Gaussian density at the free cells within three standard
deviations of the mean, normalised. The action distribution at ``h`` weighs each unit move by the
Gaussian of the predicted velocity (covariance ``P_h[2:, 2:] + I / 4``).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from sabench.controllers.base import Briefing
from sabench.estimators.base import CellDist, Estimator, Rollout, Track, attr_dict_bytes
from sabench.estimators.settings import EstimatorSettings, check_positive
from sabench.types import MOVES

if TYPE_CHECKING:
    from sabench.envs.grid import GridWorldEnv

#: Constant-velocity transition, dt = 1.
F = np.array([[1.0, 0, 1, 0], [0, 1.0, 0, 1], [0, 0, 1.0, 0], [0, 0, 0, 1.0]])
#: The position is observed.
H = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
_MOVES = np.array(MOVES, dtype=float)


def predict_moments(
    x: npt.NDArray[np.float64], p: npt.NDArray[np.float64], q: npt.NDArray[np.float64], h: int
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Mean and covariance ``h`` prediction steps ahead of ``(x, p)``."""
    for _ in range(h):
        x = F @ x
        p = F @ p @ F.T + q
    return x, p


def gaussian_cells(
    free: npt.NDArray[np.bool_], mean: npt.NDArray[np.float64], cov: npt.NDArray[np.float64]
) -> CellDist:
    """A 2-D Gaussian over the free cells of ``free`` (``(L, L)``) within 3 sigma of ``mean``."""
    size = free.shape[0]
    cov = cov + np.eye(2) * 1e-6
    sd = np.sqrt(np.maximum(np.diag(cov), 0.25))
    lo = np.maximum(np.floor(mean - 3 * sd).astype(int), 0)
    hi = np.minimum(np.ceil(mean + 3 * sd).astype(int), size - 1)
    if np.any(lo > hi):
        lo = hi = np.clip(np.rint(mean), 0, size - 1).astype(int)
    rows, cols = np.mgrid[lo[0] : hi[0] + 1, lo[1] : hi[1] + 1]
    d = np.stack([rows.ravel() - mean[0], cols.ravel() - mean[1]], axis=1)
    dens = np.exp(-0.5 * np.einsum("ni,ij,nj->n", d, np.linalg.inv(cov), d))
    dens *= free[rows.ravel(), cols.ravel()]
    total = dens.sum()
    if not total > 0:
        # The mean sits among obstacles: fall back to the nearest free cell.
        fr, fc = np.nonzero(free)
        k = int(np.argmin((fr - mean[0]) ** 2 + (fc - mean[1]) ** 2))
        return {(int(fr[k]), int(fc[k])): 1.0}
    keep = dens > 1e-9 * total
    return {
        (int(r), int(c)): float(v / total)
        for r, c, v in zip(rows.ravel()[keep], cols.ravel()[keep], dens[keep], strict=True)
    }


def action_probs(
    velocity: npt.NDArray[np.float64], cov: npt.NDArray[np.float64]
) -> npt.NDArray[np.float64]:
    """Probability of each unit move under a Gaussian velocity, ``(4,)``."""
    c = cov + np.eye(2) * 0.25
    d = _MOVES - velocity
    w = np.exp(-0.5 * np.einsum("ni,ij,nj->n", d, np.linalg.inv(c), d))
    return w / w.sum()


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
        held = self.filters.get(index)
        if held is None:
            kf = KalmanFilter(dim_x=4, dim_z=2)
            kf.F, kf.H, kf.Q, kf.R = F.copy(), H.copy(), self.q.copy(), self.r.copy()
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
        x, p = np.asarray(kf.x, float), np.asarray(kf.P, float)
        probs = np.zeros((self.horizon, 4))
        # The position moments per horizon, kept by the rollout for its lazy cell distributions:
        # two arrays of their own (not views of each step's x and P), so they count as such.
        means = np.empty((self.horizon, 2))
        covs = np.empty((self.horizon, 2, 2))
        for h in range(self.horizon):
            x, p = predict_moments(x, p, self.q, 1)
            probs[h] = action_probs(x[2:], p[2:, 2:])
            means[h], covs[h] = x[:2], p[:2, :2]
        free = self._free
        return Rollout(
            track.cell,
            track.t,
            probs,
            extend=lambda h, _prev: gaussian_cells(free, means[h - 1], covs[h - 1]),
        )

    def _model_bytes(self) -> int:
        """Bytes of the filters, the free-cell grid and the moments the rollouts hold.

        Counted: the noise and prior matrices ``q``, ``r``, ``p0``; the free-cell grid ``(L, L)``
        bool made from the briefing's map at reset; every filter's arrays (filterpy keeps about
        17 small ones: state, covariances, gain, priors, posteriors) by ``nbytes``, and its
        object, attribute dict and floats by ``sys.getsizeof``; and per held rollout the means
        ``(H, 2)`` and covariances ``(H, 2, 2)`` float64 its lazy cell distributions read (the
        closure holding them is not counted). The map itself is the briefing's, borrowed, and is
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
        # Shapes fixed by _rollout: (H, 2) + (H, 2, 2) float64 per held rollout.
        total += len(self._rollouts) * self.horizon * (2 + 4) * 8
        return int(total)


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
        return KalmanEstimator(
            self.horizon,
            self.update_every,
            self.process_var,
            self.measurement_var,
            self.init_pos_var,
            self.init_vel_var,
        )
