"""The fast estimators predict what the reference arithmetic predicts, at every horizon.

The GRU runs online in numpy and the Kalman filter's rollout in closed-form Python, and cell
distributions are propagated over a band of rows around the last sighting. Each is checked here
against a reference written out step by step: the GRU against torch's own ``GRUCell`` and
``Linear`` head stepped by hand, its predicted move fed back at every horizon, and cell
distributions against :func:`sabench.estimators.base.propagate`, the cell-by-cell dict version.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from filterpy.kalman import KalmanFilter

from sabench.envs.grid import GridWorldEnv
from sabench.envs.maps import GridMap
from sabench.estimators import ESTIMATORS, GRUEstimator, KalmanEstimator
from sabench.estimators.base import Rollout, propagate
from sabench.estimators.data import legal_mask, occupancy8, simulate, state_features
from sabench.estimators.gru import occupancy_patterns
from sabench.estimators.propagation import GridDist, WindowPropagator, dist_mode
from sabench.percept import Briefing
from sabench.types import MOVES, Cell

#: Horizon of every rollout checked.
H = 10
#: Float tolerance: torch computes in float32, the numpy GRU too, in another summation order.
ATOL = 2e-5


def pretrained_gru() -> GRUEstimator:
    """The committed default GRU (baselines/models), the one every run uses."""
    cfg = ESTIMATORS["gru"](train_if_missing=False, horizon=H)
    est = cfg.build()
    assert isinstance(est, GRUEstimator)
    return est


def trajectories(n: int, length: int = 24) -> list[tuple[GridMap, list[Cell]]]:
    """x-agent paths on maps of several sizes and densities (obstacles make masks matter)."""
    out = []
    for i in range(n):
        size = (8, 12, 15, 21)[i % 4]
        traj = simulate(size, (0.0, 0.1, 0.25)[i % 3], 0.2, "epsilon_shortest", 1000 + i, length)
        out.append((traj.map, [(int(r), int(c)) for r, c in traj.cells]))
    return out


class TorchReference:
    """Today's GRU arithmetic in torch, one hand-made step at a time.

    The hidden state is advanced by the network's own ``GRUCell`` (its weights copied from the
    trained ``nn.GRU``) once per observation; a rollout takes the head's softmax over the legal
    moves at the current predicted cell, feeds the most likely move back as the next state, and
    propagates the cell distribution with the dict reference.
    """

    def __init__(self, est: GRUEstimator, world: GridMap) -> None:
        self.net = est.net
        self.cell = est.net.cell().eval()
        self.world = world
        self.occ = occupancy8(world)
        self.legal = legal_mask(world)
        self.h: torch.Tensor | None = None

    def features(self, cell: Cell, last: int) -> torch.Tensor:
        x = state_features(self.occ, np.array([cell]), np.array([last]))
        return torch.from_numpy(x)

    def observe(self, cell: Cell, last: int) -> None:
        with torch.inference_mode():
            self.h = self.cell(self.features(cell, last), self.h)

    def probs(self, h: torch.Tensor, cell: Cell) -> np.ndarray:
        with torch.inference_mode():
            logits = self.net.head(h)[0].numpy().astype(np.float64)
        logits[~self.legal[cell]] = -np.inf
        p = np.exp(logits - logits.max())
        return p / p.sum()

    def rollout(self, origin: Cell) -> tuple[np.ndarray, list[dict[Cell, float]], list[int]]:
        """Action distributions ``(H, 4)``, cell distributions and the moves fed back."""
        assert self.h is not None
        h, cell = self.h, origin
        probs, fed = np.zeros((H, 4)), []
        for k in range(H):
            probs[k] = self.probs(h, cell)
            a = int(np.argmax(probs[k]))
            fed.append(a)
            dr, dc = MOVES[a]
            cell = (cell[0] + dr, cell[1] + dc)
            with torch.inference_mode():
                h = self.cell(self.features(cell, a), h)
        dists, dist = [], {origin: 1.0}
        for k in range(H):
            dist = propagate(self.world, dist, probs[k])
            dists.append(dist)
        return probs, dists, fed


def assert_same_dist(got: object, want: dict[Cell, float], what: str) -> None:
    """Same probability at every cell either one holds, to float tolerance."""
    assert isinstance(got, (dict, GridDist))
    cells = set(want) | set(got)
    for cell in cells:
        assert got.get(cell, 0.0) == pytest.approx(want.get(cell, 0.0), abs=1e-9), (what, cell)
    assert sum(got.values()) == pytest.approx(1.0)


def test_the_numpy_gru_steps_like_torch_at_every_horizon() -> None:
    """Hidden states, action distributions and cells match torch stepped by hand, h = 1..H."""
    est = pretrained_gru()
    checked = flips = 0
    for world, cells in trajectories(24):
        est.reset(Briefing(world, (0, 0), (1, 1), 2))
        ref = TorchReference(est, world)
        last = -1
        for t, cell in enumerate(cells):
            est.observe(t, {0: cell})
            if t > 0:
                delta = (cell[0] - cells[t - 1][0], cell[1] - cells[t - 1][1])
                last = MOVES.index(delta) if delta in MOVES else -1
            ref.observe(cell, last if t > 0 else -1)
            assert ref.h is not None
            np.testing.assert_allclose(est.hidden[0], ref.h[0].numpy(), atol=ATOL)
            if t < 4 or t % 3:
                continue
            rollout = est.rollout(0, t)
            assert rollout is not None
            probs, dists, fed = ref.rollout(cell)
            for h in range(1, H + 1):
                got = rollout.action_dist(h)
                if int(np.argmax(got)) != fed[h - 1]:
                    # A near-tie may pick the other move; after it the two roll out different
                    # futures, so only what came before is comparable.
                    top2 = np.sort(probs[h - 1])[-2:]
                    assert top2[1] - top2[0] < 1e-4, (h, probs[h - 1], got)
                    flips += 1
                    break
                np.testing.assert_allclose(got, probs[h - 1], atol=ATOL, err_msg=f"h={h}")
                want = dists[h - 1]
                got_cells = rollout.cell_dist(h)
                for c in set(want) | set(got_cells):
                    assert got_cells.get(c, 0.0) == pytest.approx(want.get(c, 0.0), abs=1e-4)
                checked += 1
    assert checked > 400
    assert flips <= 2, f"{flips} near-ties flipped a fed-back move"


def test_the_gru_feeds_back_the_predicted_move() -> None:
    """A fed-back previous move instead of the predicted one is visible at h >= 2.

    The reference above steps the cell with the *predicted* move; this checks that the check has
    teeth: feeding back the move observed last changes the predictions past h = 1.
    """
    est = pretrained_gru()
    world, cells = trajectories(1, length=30)[0]
    est.reset(Briefing(world, (0, 0), (1, 1), 2))
    for t, cell in enumerate(cells[:20]):
        est.observe(t, {0: cell})
    rollout = est.rollout(0, 19)
    assert rollout is not None
    ref = TorchReference(est, world)
    for t, cell in enumerate(cells[:20]):
        delta = (cell[0] - cells[t - 1][0], cell[1] - cells[t - 1][1]) if t else None
        ref.observe(cell, MOVES.index(delta) if delta in MOVES else -1)
    probs, _, _ = ref.rollout(cells[19])
    np.testing.assert_allclose(rollout.action_probs, probs, atol=ATOL)
    # The mutant: the last observed move fed back at every horizon.
    assert ref.h is not None
    h, cell, last = ref.h, cells[19], est.tracks[0].last_action
    worst = 0.0
    for k in range(H):
        p = ref.probs(h, cell)
        worst = max(worst, float(np.abs(p - probs[k]).max()))
        a = int(np.argmax(p))
        cell = (cell[0] + MOVES[a][0], cell[1] + MOVES[a][1])
        with torch.inference_mode():
            h = ref.cell(ref.features(cell, last), h)
    assert worst > 1e-3


def test_the_occupancy_patterns_are_the_gru_features() -> None:
    """The table row of a cell is the state vector :func:`state_features` makes."""
    for world, _ in trajectories(6):
        size = world.size
        occ = occupancy8(world)
        pattern = occupancy_patterns(world).reshape(size, size)
        bits = (pattern[..., None] >> np.arange(8)) & 1
        np.testing.assert_array_equal(bits, occ)


def random_probs(rng: np.random.Generator) -> np.ndarray:
    """An action distribution, sometimes with zeros and sometimes one-hot."""
    p = rng.dirichlet(np.ones(4))
    if rng.random() < 0.3:
        p[rng.integers(4)] = 0.0
        p /= p.sum()
    if rng.random() < 0.1:
        p = np.eye(4)[rng.integers(4)]
    return p


def test_the_band_propagation_is_the_dict_propagation() -> None:
    """Every horizon of the band version equals the cell-by-cell reference, cell by cell."""
    rng = np.random.default_rng(0)
    for seed in range(120):
        size = int(rng.integers(3, 24))
        env = GridWorldEnv(size=size, radius=1, obstacle_density=float(rng.choice([0, 0.2, 0.35])))
        env.reset(seed=seed)
        world = env.grid_map
        origin = env.xagent_pos[0]
        horizon = int(rng.integers(1, 14))
        prop = WindowPropagator.of(world)
        got, want = prop.start(origin, horizon), {origin: 1.0}
        for h in range(horizon):
            probs = random_probs(rng)
            if h == 0:  # horizon 1 move by move, as the estimators make it, is the band step
                first = prop.first(origin, horizon, probs)
                np.testing.assert_array_equal(first.p, prop.step(got, probs).p)
            got, want = prop.step(got, probs), propagate(world, want, probs)
            assert_same_dist(got, want, f"seed {seed} h {h + 1}")
            assert (
                dist_mode(got) == dist_mode(want)
                or abs(got[dist_mode(got)] - want[dist_mode(want)]) < 1e-12
            )


def test_an_enclosed_cell_keeps_its_mass() -> None:
    """A cell with no legal move: the x-agent stays (the reference's rule)."""
    obstacles = np.zeros((5, 5), dtype=bool)
    obstacles[1, 2] = obstacles[3, 2] = obstacles[2, 1] = obstacles[2, 3] = True
    world = GridMap(obstacles)
    prop = WindowPropagator.of(world)
    dist = prop.start((2, 2), 3)
    for probs in (np.array([0.1, 0.2, 0.3, 0.4]), np.array([0.0, 1.0, 0.0, 0.0])):
        dist = prop.step(dist, probs)
        assert dict(dist.items()) == {(2, 2): 1.0}
        assert propagate(world, {(2, 2): 1.0}, probs) == {(2, 2): 1.0}


def test_a_grid_dist_reads_like_a_dict() -> None:
    """Mapping behaviour: keys are the positive cells, outside the window is absent."""
    p = np.zeros((2, 3))
    p[0, 1], p[1, 2] = 0.25, 0.75
    dist = GridDist(4, 2, p)
    assert dict(dist) == {(4, 3): 0.25, (5, 4): 0.75}
    assert len(dist) == 2 and (4, 3) in dist and (4, 2) not in dist and (0, 0) not in dist
    assert dist.get((9, 9), 0.0) == 0.0 and dist[(5, 4)] == 0.75
    assert dist.mode() == (5, 4) == dist_mode(dict(dist))
    with pytest.raises(KeyError):
        dist[(4, 2)]
    tie = GridDist(0, 0, np.array([[0.0, 0.5], [0.5, 0.0]]))
    assert tie.mode() == (0, 1) == dist_mode({(1, 0): 0.5, (0, 1): 0.5})


# ------------------------------------------------------------------------------ Kalman filter


def reference_kalman(
    est: KalmanEstimator, kf: KalmanFilter
) -> tuple[np.ndarray, list[dict[Cell, float]]]:
    """Today's Kalman rollout written out: numpy inverses and the dict of the 3-sigma box."""
    x, p = np.asarray(kf.x, float), np.asarray(kf.P, float)
    free = est._free
    probs, dists = np.zeros((H, 4)), []
    for k in range(H):
        x = est_f() @ x
        p = est_f() @ p @ est_f().T + est.q
        c = p[2:, 2:] + np.eye(2) * 0.25
        d = np.array(MOVES, float) - x[2:]
        w = np.exp(-0.5 * np.einsum("ni,ij,nj->n", d, np.linalg.inv(c), d))
        probs[k] = w / w.sum()
        dists.append(reference_gaussian(free, x[:2], p[:2, :2]))
    return probs, dists


def reference_gaussian(free: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> dict[Cell, float]:
    """Today's Gaussian over the free cells of the 3-sigma box, as a dict (numpy inverse)."""
    size = free.shape[0]
    cov = cov + np.eye(2) * 1e-6
    sd = np.sqrt(np.maximum(np.diag(cov), 0.25))
    lo = np.maximum(np.floor(mean - 3 * sd).astype(int), 0)
    hi = np.minimum(np.ceil(mean + 3 * sd).astype(int), size - 1)
    if np.any(lo > hi):
        lo = hi = np.clip(np.rint(mean), 0, size - 1).astype(int)
    rows, cols = np.mgrid[lo[0] : hi[0] + 1, lo[1] : hi[1] + 1]
    dd = np.stack([rows.ravel() - mean[0], cols.ravel() - mean[1]], axis=1)
    dens = np.exp(-0.5 * np.einsum("ni,ij,nj->n", dd, np.linalg.inv(cov), dd))
    dens *= free[rows.ravel(), cols.ravel()]
    total = dens.sum()
    keep = dens > 1e-9 * total
    return {
        (int(r), int(c)): float(v / total)
        for r, c, v in zip(rows.ravel()[keep], cols.ravel()[keep], dens[keep], strict=True)
    }


def test_a_correlated_gaussian_is_todays_too() -> None:
    """The general branch (correlated rows and columns), not taken by the filter itself."""
    from sabench.estimators.kalman import gaussian_cells

    rng = np.random.default_rng(3)
    free = rng.random((15, 15)) > 0.2
    for _ in range(200):
        a = rng.normal(size=(2, 2)) * rng.uniform(0.2, 3)
        cov = a @ a.T + np.eye(2) * 0.01
        mean = rng.uniform(-1, 16, size=2)
        want = reference_gaussian(free, mean, cov)
        if len(want) == 0:
            continue
        got = gaussian_cells(free, mean, cov)
        assert set(got) == set(want)
        for c, v in want.items():
            assert got[c] == pytest.approx(v, rel=1e-9, abs=1e-15)


def est_f() -> np.ndarray:
    from sabench.estimators.kalman import F

    return F


def test_the_kalman_rollout_is_todays_at_every_horizon() -> None:
    """Action and cell distributions of the closed-form rollout match the numpy reference."""
    est = ESTIMATORS["kalman"](horizon=H).build()
    assert isinstance(est, KalmanEstimator)
    checked = 0
    for world, cells in trajectories(12):
        est.reset(Briefing(world, (0, 0), (1, 1), 2))
        for t, cell in enumerate(cells):
            if t % 5 == 3:
                continue  # gaps: the filter coasts
            est.observe(t, {0: cell})
            rollout = est.rollout(0, t)
            assert isinstance(rollout, Rollout)
            probs, dists = reference_kalman(est, est.filters[0][0])
            np.testing.assert_allclose(rollout.action_probs, probs, rtol=1e-9, atol=1e-12)
            for h in range(1, H + 1):
                got = rollout.cell_dist(h)
                want = dists[h - 1]
                assert set(got) == {c for c, v in want.items() if v > 0}, (t, h)
                for c, v in want.items():
                    assert got.get(c, 0.0) == pytest.approx(v, rel=1e-9, abs=1e-15)
                checked += 1
    assert checked > 1000


def test_the_filters_inverse_is_numpys() -> None:
    """The closed-form 2 x 2 inverse filterpy's update uses, against ``numpy.linalg.inv``."""
    from sabench.estimators.kalman import inverse_2x2

    rng = np.random.default_rng(4)
    for _ in range(500):
        a = rng.normal(size=(2, 2))
        m = a @ a.T + np.eye(2) * rng.uniform(0.01, 2)
        np.testing.assert_allclose(inverse_2x2(m), np.linalg.inv(m), rtol=1e-10, atol=1e-12)
    est = ESTIMATORS["kalman"](horizon=H).build()
    world, cells = trajectories(1)[0]
    est.reset(Briefing(world, (0, 0), (1, 1), 2))
    ref = None
    for t, cell in enumerate(cells):
        est.observe(t, {0: cell})
        kf = est.filters[0][0]
        if ref is None:
            ref = KalmanFilter(dim_x=4, dim_z=2)
            ref.F, ref.H, ref.Q, ref.R = kf.F.copy(), kf.H.copy(), kf.Q.copy(), kf.R.copy()
            ref.x, ref.P = kf.x.copy(), kf.P.copy()
        else:
            ref.predict()
            ref.update(np.array(cell, dtype=float))
        np.testing.assert_allclose(kf.x, ref.x, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(kf.P, ref.P, rtol=1e-10, atol=1e-12)
