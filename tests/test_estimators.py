"""The estimators (docs/model.md "Estimators"): known answers, the GRU life cycle, model files."""

from __future__ import annotations

import itertools
import json
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from sabench import models
from sabench.config import HorizonSettings
from sabench.envs.grid import GridWorldEnv
from sabench.envs.maps import GridMap
from sabench.errors import ModelError
from sabench.estimators import (
    ESTIMATORS,
    GRUConfig,
    GRUEstimator,
    KalmanEstimator,
    LastActionEstimator,
    OracleEstimator,
    StationaryEstimator,
)
from sabench.estimators.base import Estimator, Rollout, propagate
from sabench.estimators.data import XAgentSim, simulate
from sabench.estimators.gru import GRUData, GRUNet, load_gru
from sabench.estimators.training import train_gru
from sabench.io import sha256
from sabench.percept import Briefing
from sabench.runner.horizon import evaluate
from sabench.train import main as train_main
from sabench.types import MOVES, Cell
from tests.conftest import grid

# ------------------------------------------------------------------------------------ helpers


def briefing(obstacles: np.ndarray) -> Briefing:
    """A briefing on a hand-built map (the o-agent's start and goal do not matter here)."""
    world = GridMap(obstacles)
    size = world.size
    return Briefing(world, (size - 1, 0), (size - 1, size - 1), 2)


def open_map(size: int) -> np.ndarray:
    return np.zeros((size, size), dtype=bool)


def feed(est: Estimator, cells: list[Cell], t0: int = 0) -> None:
    """Observe x-agent 0 at ``cells`` on consecutive steps from ``t0``."""
    for i, cell in enumerate(cells):
        est.observe(t0 + i, {0: cell})


def free_of(dist: dict[tuple[int, int], float], obstacles: np.ndarray) -> bool:
    size = obstacles.shape[0]
    return all(0 <= r < size and 0 <= c < size and not obstacles[r, c] for r, c in dist)


# ------------------------------------------------------------------------------------ kalman

F4 = np.array([[1.0, 0, 1, 0], [0, 1.0, 0, 1], [0, 0, 1.0, 0], [0, 0, 0, 1.0]])
H2 = np.eye(2, 4)


def white_noise_q(var: float) -> np.ndarray:
    """Discrete white-noise acceleration, dt = 1, state [row, col, v_row, v_col]."""
    return var * np.kron(np.array([[0.25, 0.5], [0.5, 1.0]]), np.eye(2))


def kalman_line(size: int = 12, steps: int = 6) -> tuple[KalmanEstimator, np.ndarray]:
    obstacles = open_map(size)
    obstacles[4, 9] = obstacles[6, 9] = obstacles[5, 11] = True
    est = KalmanEstimator(horizon=6)
    est.reset(briefing(obstacles))
    feed(est, [(5, c) for c in range(steps)])
    return est, obstacles


def test_kalman_posterior_is_the_textbook_filter() -> None:
    est, _ = kalman_line()
    q, r = white_noise_q(0.5), np.eye(2) * 0.05
    x = np.array([5.0, 0.0, 0.0, 0.0])
    p = np.diag([0.05, 0.05, 1.0, 1.0])
    for c in range(1, 6):
        x, p = F4 @ x, F4 @ p @ F4.T + q
        s = H2 @ p @ H2.T + r
        k = p @ H2.T @ np.linalg.inv(s)
        x = x + k @ (np.array([5.0, c]) - H2 @ x)
        p = (np.eye(4) - k @ H2) @ p
    kf, last_t = est.filters[0]
    assert last_t == 5
    np.testing.assert_allclose(kf.x, x, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(kf.P, p, rtol=1e-7, atol=1e-12)


@pytest.mark.parametrize("h", [1, 2, 3, 6])
def test_kalman_moments_closed_form(h: int) -> None:
    est, _ = kalman_line()
    kf, _ = est.filters[0]
    x, p = np.array(kf.x, dtype=float), np.array(kf.P, dtype=float)
    q = white_noise_q(0.5)
    fh = np.linalg.matrix_power(F4, h)
    want_x = fh @ x
    want_p = fh @ p @ fh.T
    for i in range(h):
        fi = np.linalg.matrix_power(F4, i)
        want_p = want_p + fi @ q @ fi.T
    mean, cov = est.moments(0, h)
    np.testing.assert_allclose(mean, want_x, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(cov, want_p, rtol=1e-12, atol=1e-12)
    # after six sightings along the line it has learnt the speed: about h cells ahead
    assert mean[0] == pytest.approx(5.0, abs=1e-9)
    assert mean[1] == pytest.approx(5 + h, abs=0.05 * h)
    assert mean[3] == pytest.approx(1.0, abs=0.01)


def test_kalman_rollout_is_a_distribution_on_free_cells() -> None:
    est, obstacles = kalman_line()
    rollout = est.rollout(0, 5)
    assert rollout is not None
    assert rollout.origin == (5, 5) and rollout.origin_t == 5
    assert rollout.horizon == 6
    for h in range(1, 7):
        dist = rollout.cell_dist(h)
        assert sum(dist.values()) == pytest.approx(1.0)
        assert min(dist.values()) > 0
        assert free_of(dist, obstacles)
    assert rollout.mode(1) == (5, 6)
    assert rollout.mode(3) == (5, 8)
    np.testing.assert_allclose(rollout.action_probs.sum(axis=1), 1.0)
    assert int(np.argmax(rollout.action_probs[0])) == 3  # right


# ------------------------------------------------------------------------------------ oracle


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_oracle_predicts_a_deterministic_xagent_exactly(seed: int) -> None:
    size, horizon = 12, 10
    sim = XAgentSim(size, 0.1, 0.0, "epsilon_shortest", seed)
    est = OracleEstimator(horizon=horizon)
    est.reset(briefing(sim.map.obstacles), sim)  # type: ignore[arg-type]
    compared = 0
    cell = divmod(sim.cell, size)
    for t in range(12):
        if t > 0:
            cell = divmod(sim.step(), size)
        est.observe(t, {0: cell})
        goal = sim.policies[0].goal
        rollout = est.rollout(0, t)
        assert rollout is not None
        future = XAgentSim(size, 0.1, 0.0, "epsilon_shortest", seed)
        for _ in range(t):
            future.step()
        prev = cell
        for h in range(1, horizon + 1):
            flat = future.step()
            true = divmod(flat, size)
            dist = rollout.cell_dist(h)  # epsilon 0: the random moves have probability 0
            assert {c: q for c, q in dist.items() if q > 0} == {true: 1.0}, (t, h)
            assert rollout.mode(h) == true
            move = MOVES.index((true[0] - prev[0], true[1] - prev[1]))
            assert rollout.action_probs[h - 1].tolist() == np.eye(4)[move].tolist()
            prev = true
            compared += 1
            if flat == goal:  # its next goal is a future random draw: stop here
                break
    assert compared >= 40


def test_oracle_needs_the_world() -> None:
    with pytest.raises(ValueError, match="true world"):
        OracleEstimator().reset(briefing(open_map(5)))


# ------------------------------------------------------------------------------------ references


def test_last_action_repeats_until_blocked() -> None:
    obstacles = grid(
        "......",
        "......",
        "....#.",
        "......",
        "......",
        "......",
    )
    est = LastActionEstimator(horizon=4)
    est.reset(briefing(obstacles))
    feed(est, [(2, 1), (2, 2)])
    rollout = est.rollout(0, 1)
    assert rollout is not None
    assert rollout.cells == ({(2, 3): 1.0}, {(2, 3): 1.0}, {(2, 3): 1.0}, {(2, 3): 1.0})
    assert rollout.action_probs.tolist() == [[0.0, 0.0, 0.0, 1.0]] * 4
    # into the wall: up along column 0
    est.reset(briefing(obstacles))
    feed(est, [(2, 0), (1, 0)], t0=7)
    rollout = est.rollout(0, 8)
    assert rollout is not None and rollout.origin_t == 8
    assert [rollout.mode(h) for h in range(5)] == [(1, 0), (0, 0), (0, 0), (0, 0), (0, 0)]
    assert est.predict(0, 8, 1) == {(0, 0): 1.0}
    assert est.predict(0, 10) == {(0, 0): 1.0}
    assert est.predict(0, 8, 5) == {}  # beyond the horizon
    assert est.predict(1, 8) == {}  # never observed


def test_last_action_before_two_consecutive_sightings_is_stationary() -> None:
    est = LastActionEstimator(horizon=3)
    est.reset(briefing(open_map(6)))
    est.observe(0, {0: (3, 3)})
    est.observe(2, {0: (3, 4)})  # one unseen step: the track goes on, its move is unknown
    track = est.tracks[0]
    assert (track.last_action, track.length, track.gap) == (-1, 2, 1)
    rollout = est.rollout(0, 2)
    assert rollout is not None
    assert rollout.cells == ({(3, 4): 1.0},) * 3
    assert rollout.action_probs.tolist() == [[0.25] * 4] * 3


def test_a_gap_keeps_the_move_only_where_the_displacement_says_it() -> None:
    """Across g unseen steps the last move is m where the x-agent went (g + 1) m, else unknown;
    a gap longer than max_gap starts a new track."""
    est = LastActionEstimator(horizon=3)
    est.reset(briefing(open_map(8)))
    est.observe(0, {0: (4, 1)})
    est.observe(3, {0: (4, 4)})  # right three times: nothing else takes (0, 3) in 3 steps
    assert (est.tracks[0].last_action, est.tracks[0].length, est.tracks[0].gap) == (3, 2, 2)
    assert est.predict(0, 3, 1) == {(4, 5): 1.0}
    est.observe(5, {0: (2, 4)})  # up twice in two steps
    assert est.tracks[0].last_action == 0
    est.observe(7, {0: (1, 5)})  # (-1, +1) in 2 steps: no single move
    assert est.tracks[0].last_action == -1
    est.observe(11, {0: (1, 5)})  # 3 unseen steps = max_gap: still one track
    assert est.tracks[0].length == 5
    est.observe(16, {0: (1, 5)})  # 4 unseen steps: too long, a new track
    assert (est.tracks[0].length, est.tracks[0].gap) == (1, 0)
    est.max_gap = 0
    est.observe(18, {0: (1, 7)})  # max_gap 0: every gap starts a new track
    assert est.tracks[0].length == 1


def test_kalman_coasts_within_max_gap_and_restarts_beyond() -> None:
    est = KalmanEstimator(horizon=4)
    est.reset(briefing(open_map(12)))
    feed(est, [(5, c) for c in range(4)])
    est.observe(6, {0: (5, 6)})  # 2 unseen steps: the filter coasts, its velocity kept
    kf, _ = est.filters[0]
    assert kf.x[3] > 0.5
    est.observe(11, {0: (5, 6)})  # 4 unseen steps = H: still coasting
    assert est.filters[0][0] is kf
    est.observe(17, {0: (5, 6)})  # 5 unseen steps, more than H: a new filter at rest
    kf, _ = est.filters[0]
    assert kf.x[2:].tolist() == [0.0, 0.0]


def test_stationary_stays() -> None:
    est = StationaryEstimator(horizon=5)
    est.reset(briefing(open_map(6)))
    feed(est, [(1, 1), (1, 2), (2, 2)])
    rollout = est.rollout(0, 2)
    assert rollout is not None
    assert rollout.cells == ({(2, 2): 1.0},) * 5
    assert rollout.action_probs.tolist() == [[0.25] * 4] * 5
    assert est.predict(0, 4) == {(2, 2): 1.0}


# ------------------------------------------------------------------------------------ propagate


def test_propagate_known_answer() -> None:
    obstacles = grid(
        "....",
        ".#..",
        "....",
        "....",
    )
    world = GridMap(obstacles)
    probs = np.array([0.4, 0.3, 0.2, 0.1])
    # corner (0, 0): up and left are walls; down 0.2 and right 0.1 renormalised
    out = propagate(world, {(0, 0): 1.0}, probs)
    assert out == pytest.approx({(1, 0): 2 / 3, (0, 1): 1 / 3})
    # (0, 1): up is a wall, down is the obstacle
    out = propagate(world, {(0, 1): 0.5, (2, 2): 0.5}, probs)
    want = {(0, 0): 0.5 * 0.75, (0, 2): 0.5 * 0.25}
    for cell, w in {(1, 2): 0.4, (2, 1): 0.3, (3, 2): 0.2, (2, 3): 0.1}.items():
        want[cell] = want.get(cell, 0.0) + 0.5 * w
    assert out == pytest.approx(want)
    # only illegal actions have weight: uniform over the legal ones
    assert propagate(world, {(0, 0): 1.0}, np.array([1.0, 0, 0, 0])) == {
        (1, 0): 0.5,
        (0, 1): 0.5,
    }


def test_propagate_keeps_mass_off_obstacles() -> None:
    rng = np.random.default_rng(0)
    for _ in range(5):
        obstacles = rng.random((9, 9)) < 0.3
        obstacles[4, 4] = False
        world = GridMap(obstacles)
        dist = {(4, 4): 1.0}
        for _ in range(12):
            dist = propagate(world, dist, rng.dirichlet(np.ones(4)))
            assert sum(dist.values()) == pytest.approx(1.0)
            assert free_of(dist, obstacles)


# ------------------------------------------------------------------------------------ GRU


def tiny_gru(**changes: object) -> GRUConfig:
    """A GRU config that trains in about a second."""
    base: dict[str, object] = {
        "hidden": 16,
        "max_epochs": 8,
        "lr": 0.01,
        "batch_size": 32,
        "data": GRUData(n_train=40, n_val=10, length=48),
    }
    return GRUConfig(**{**base, **changes})  # type: ignore[arg-type]


@dataclass
class Trained:
    cfg: GRUConfig
    path: Path
    net: GRUNet
    record: dict[str, object]


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Trained]:
    cfg = tiny_gru()
    path = tmp_path_factory.mktemp("m") / f"{models.model_key('gru', cfg.spec())}.pt"
    net, record = train_gru(cfg, path, progress=False)
    yield Trained(cfg, path, net, record)


def trajectory(seed: int = 5, size: int = 10, length: int = 20) -> tuple[GridMap, list[Cell]]:
    traj = simulate(size, 0.1, 0.1, "epsilon_shortest", seed, length)
    return traj.map, [(int(r), int(c)) for r, c in traj.cells]


def gru_rollout(net: GRUNet, world: GridMap, cells: list[Cell], t0: int = 0) -> Rollout | None:
    est = GRUEstimator(net, horizon=6)
    est.reset(Briefing(world, (0, 0), (1, 1), 2))
    feed(est, cells, t0)
    return est.rollout(0, t0 + len(cells) - 1)


def test_gru_learns_to_beat_stationary(trained: Trained) -> None:
    assert trained.record["val_accuracy"] > 0.45  # type: ignore[operator]
    assert trained.path.exists() and trained.path.with_suffix(".json").exists()
    settings = HorizonSettings(episodes=6)
    h1 = {}
    for est in (GRUEstimator(trained.net), StationaryEstimator()):
        table, cost = evaluate(est, 10, 0.1, 0.1, "epsilon_shortest", 3, 0, settings)
        assert cost["rollouts"] > 0
        h1[est.name] = table.loc[table["horizon"] == 1, "cell_hit"].mean()
    assert h1["stationary"] == 0.0  # x-agents always move
    assert h1["gru"] > 0.45


def test_gru_rollout_is_a_distribution(trained: Trained) -> None:
    world, cells = trajectory()
    rollout = gru_rollout(trained.net, world, cells[:8])
    assert rollout is not None and rollout.horizon == 6
    np.testing.assert_allclose(rollout.action_probs.sum(axis=1), 1.0)
    for h in range(1, 7):
        assert sum(rollout.cell_dist(h).values()) == pytest.approx(1.0)
        assert free_of(rollout.cell_dist(h), world.obstacles)


def test_gru_hidden_state_resets_between_episodes(trained: Trained) -> None:
    world, cells = trajectory()
    other_world, other_cells = trajectory(seed=9)
    est = GRUEstimator(trained.net, horizon=6)
    est.reset(Briefing(other_world, (0, 0), (1, 1), 2))
    feed(est, other_cells[:10])
    est.observe(10, {1: other_cells[10]})
    assert len(est.hidden) == 2 and len(est.tracks) == 2
    est.reset(Briefing(world, (0, 0), (1, 1), 2))
    assert est.hidden == {} and est.tracks == {} and est.calls == 0
    feed(est, cells[:8])
    again = est.rollout(0, 7)
    fresh = gru_rollout(trained.net, world, cells[:8])
    assert again is not None and fresh is not None
    np.testing.assert_array_equal(again.action_probs, fresh.action_probs)
    assert again.cells == fresh.cells


def test_gru_steps_through_a_gap_and_restarts_beyond_max_gap(trained: Trained) -> None:
    """Within max_gap the hidden state goes through one unseen-flag step per unseen step (the
    sequence the network was trained on); beyond it, a new track from the zero state."""
    import torch

    world, cells = trajectory()
    est = GRUEstimator(trained.net, horizon=6)
    est.reset(Briefing(world, (0, 0), (1, 1), 2))
    feed(est, cells[:6])
    est.observe(8, {0: cells[8]})  # not seen at steps 6 and 7
    assert (est.tracks[0].length, est.tracks[0].gap) == (7, 2)
    # The same sequence through torch's GRU: six sightings, two unseen steps, the sighting.
    from sabench.estimators.data import occupancy8, sighted_moves, state_features

    seen = np.array([True] * 6 + [False, False, True])
    track = np.array(cells[:9])
    moves = np.array(
        [-1] + [MOVES.index((b[0] - a[0], b[1] - a[1])) for a, b in itertools.pairwise(cells[:9])]
    )
    x = state_features(occupancy8(world), track, sighted_moves(track, moves, seen), seen)
    with torch.no_grad():
        out, _ = trained.net.gru(torch.from_numpy(x)[None])
    np.testing.assert_allclose(est.hidden[0], out[0, -1].numpy(), atol=1e-5)
    # A gap beyond max_gap: the state of a first sighting.
    est.observe(20, {0: cells[20]})
    alone = GRUEstimator(trained.net, horizon=6)
    alone.reset(Briefing(world, (0, 0), (1, 1), 2))
    alone.observe(20, {0: cells[20]})
    assert est.tracks[0].length == 1
    assert np.array_equal(est.hidden[0], alone.hidden[0])


def test_gru_save_load_identical(trained: Trained, tmp_path: Path) -> None:
    world, cells = trajectory()
    loaded = load_gru(trained.cfg, trained.path)
    a = gru_rollout(trained.net, world, cells[:10])
    b = gru_rollout(loaded, world, cells[:10])
    assert a is not None and b is not None
    np.testing.assert_array_equal(a.action_probs, b.action_probs)
    assert a.cells == b.cells
    sidecar = json.loads(trained.path.with_suffix(".json").read_text())
    assert sidecar["key"] == trained.path.stem
    assert sidecar["sha256"] == sha256(trained.path)


def test_gru_build_finds_the_file(
    trained: Trained, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    cfg = tiny_gru(model_dir=str(trained.path.parent), train_if_missing=False, horizon=6)
    assert models.model_key("gru", cfg.spec()) == trained.path.stem  # horizon is not in the key
    est = cfg.build()
    assert isinstance(est, GRUEstimator) and est.horizon == 6
    world, cells = trajectory()
    est.reset(Briefing(world, (0, 0), (1, 1), 2))
    feed(est, cells[:10])
    got, want = est.rollout(0, 9), gru_rollout(trained.net, world, cells[:10])
    assert got is not None and want is not None
    np.testing.assert_array_equal(got.action_probs, want.action_probs)
    assert not (tmp_path / "outputs").exists()


@pytest.fixture
def copy(trained: Trained, tmp_path: Path) -> Path:
    """A copy of the trained model's two files in a fresh folder."""
    dest = tmp_path / "copy" / trained.path.name
    dest.parent.mkdir()
    shutil.copy(trained.path, dest)
    shutil.copy(trained.path.with_suffix(".json"), dest.with_suffix(".json"))
    return dest


def test_corrupted_model_refused(trained: Trained, copy: Path) -> None:
    blob = bytearray(copy.read_bytes())
    blob[len(blob) // 2] ^= 0xFF
    copy.write_bytes(bytes(blob))
    with pytest.raises(ModelError, match="corrupted"):
        load_gru(trained.cfg, copy)


def test_corrupted_model_not_silently_retrained(
    trained: Trained, copy: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    copy.write_bytes(copy.read_bytes()[:-10])
    cfg = tiny_gru(model_dir=str(copy.parent), train_if_missing=True)
    with pytest.raises(ModelError, match="corrupted"):
        cfg.build()
    assert not (tmp_path / "outputs").exists()


def test_sidecar_of_another_config_refused(trained: Trained, copy: Path) -> None:
    side = copy.with_suffix(".json")
    sidecar = json.loads(side.read_text())
    sidecar["spec"]["hidden"] = 99
    side.write_text(json.dumps(sidecar))
    with pytest.raises(ModelError, match="another config"):
        load_gru(trained.cfg, copy)


def test_model_of_another_config_refused(trained: Trained) -> None:
    with pytest.raises(ModelError, match="another config"):
        load_gru(tiny_gru(lr=0.02), trained.path)


def test_missing_sidecar_refused(trained: Trained, copy: Path) -> None:
    copy.with_suffix(".json").unlink()
    with pytest.raises(ModelError, match="sidecar"):
        load_gru(trained.cfg, copy)


def test_missing_weights_refused(trained: Trained, copy: Path) -> None:
    copy.unlink()
    with pytest.raises(ModelError, match="missing"):
        load_gru(trained.cfg, copy)


def test_no_model_and_no_training_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    cfg = tiny_gru(model_dir=str(tmp_path), train_if_missing=False)
    with pytest.raises(ModelError, match="no GRU model"):
        cfg.build()
    assert list(tmp_path.iterdir()) == []


def test_non_torch_file_refused(trained: Trained, copy: Path) -> None:
    copy.write_bytes(np.random.default_rng(0).bytes(4096))
    side = copy.with_suffix(".json")
    sidecar = json.loads(side.read_text())
    sidecar["sha256"] = sha256(copy)
    side.write_text(json.dumps(sidecar))
    with pytest.raises(ModelError, match="cannot be read"):
        load_gru(trained.cfg, copy)


def test_weights_of_another_shape_refused(trained: Trained, tmp_path: Path) -> None:
    path = tmp_path / trained.path.name
    models.save(path, GRUNet(8).state_dict(), "gru", trained.cfg.spec(), {})
    with pytest.raises(ModelError, match="do not fit"):
        load_gru(trained.cfg, path)


# ------------------------------------------------------------------------------------ NaN guard

BAD = [(np.nan, 3), (np.inf, 1), (2.5, 1), (-1, 0), (0, 8), "ab", (1, 2, 3)]
LIVE = sorted(k for k in ESTIMATORS if k != "none")


def test_pretrained_gru_loads_without_training(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    cfg = GRUConfig(train_if_missing=False)
    path = models.find(models.model_key("gru", cfg.spec()), models.search_dirs())
    assert path is not None and path.parent == models.BASELINE_MODELS
    assert isinstance(cfg.build(), GRUEstimator)
    assert not (tmp_path / "outputs").exists()


@pytest.fixture(scope="module")
def gridworld() -> GridWorldEnv:
    env = GridWorldEnv(size=8, radius=2)
    env.reset(seed=0)
    return env


@pytest.mark.parametrize("name", LIVE)
def test_observe_refuses_bad_numbers(
    name: str, gridworld: GridWorldEnv, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    cfg = ESTIMATORS[name](train_if_missing=False) if name == "gru" else ESTIMATORS[name]()
    est = cfg.build()
    env = gridworld
    est.reset(Briefing(env.grid_map, env.agent_pos, env.goal, env.radius), env)
    start = env.xagent_pos[0]
    est.observe(0, {0: start})
    if isinstance(est, KalmanEstimator):
        kf, _ = est.filters[0]
        x, p = np.array(kf.x, copy=True), np.array(kf.P, copy=True)
    hidden = est.hidden[0].copy() if isinstance(est, GRUEstimator) else None
    for bad in BAD:
        with pytest.raises(ValueError, match="x-agent 0"):
            est.observe(1, {0: bad})  # type: ignore[dict-item]
        track = est.tracks[0]
        assert (track.cell, track.t, track.length) == (start, 0, 1)
        if isinstance(est, KalmanEstimator):
            kf, last_t = est.filters[0]
            assert last_t == 0
            np.testing.assert_array_equal(kf.x, x)
            np.testing.assert_array_equal(kf.P, p)
        if hidden is not None:
            assert np.array_equal(est.hidden[0], hidden)  # type: ignore[attr-defined]
    rollout = est.rollout(0, 0)
    assert rollout is not None
    for h in range(1, rollout.horizon + 1):
        assert all(np.isfinite(p) for p in rollout.cell_dist(h).values())
    assert np.isfinite(rollout.action_probs).all()


# ------------------------------------------------------------------------------------ update_every


@pytest.mark.parametrize(("every", "calls"), [(1, 12), (3, 4), (5, 3)])
def test_update_every_holds_the_rollout(every: int, calls: int) -> None:
    est = KalmanEstimator(horizon=6, update_every=every)
    est.reset(briefing(open_map(15)))
    held = None
    for t in range(12):
        est.observe(t, {0: (7, t)})
        rollout = est.rollout(0, t)
        assert rollout is not None
        if t % every == 0:
            assert rollout.origin_t == t
            held = rollout
        else:
            assert rollout is held and rollout.origin_t < t
        assert est.predict(0, t) == held.cell_dist(t - held.origin_t)  # type: ignore[union-attr]
        assert est.predict(0, t, 1) == held.cell_dist(t + 1 - held.origin_t)  # type: ignore[union-attr]
    assert est.calls == calls


def test_held_rollout_not_refreshed_without_a_new_sighting() -> None:
    est = KalmanEstimator(horizon=6)
    est.reset(briefing(open_map(15)))
    feed(est, [(7, 0), (7, 1), (7, 2)])
    first = est.rollout(0, 2)
    for t in range(3, 8):
        assert est.rollout(0, t) is first
    assert first is not None and first.origin_t == 2
    assert est.predict(0, 8) == first.cell_dist(6)
    assert est.predict(0, 9) == {}
    assert est.calls == 1


# ------------------------------------------------------------------------------------ sabench.train


def test_train_command(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "models"
    args = [
        "estimator=gru",
        "estimator.data.n_train=20",
        "estimator.data.n_val=5",
        "estimator.max_epochs=2",
        "estimator.hidden=8",
    ]
    assert train_main([*args, "--out", str(out)]) == 0
    cfg = GRUConfig(hidden=8, max_epochs=2, data=GRUData(n_train=20, n_val=5))
    key = models.model_key("gru", cfg.spec())
    # The model, then the estimator's calibration made with it (and no model trained elsewhere).
    names = sorted(p.name for p in out.iterdir())
    assert names[2:] == [f"{key}.json", f"{key}.pt"]
    assert names[0].startswith("calib-") and names[1] == names[0].replace(".json", ".npz")
    assert not (tmp_path / "outputs" / "models").exists()
    assert isinstance(load_gru(cfg, out / f"{key}.pt"), GRUNet)
    stamp = (out / f"{key}.pt").stat().st_mtime_ns
    assert train_main([*args, "--out", str(out)]) == 0  # found, checked, not retrained
    assert (out / f"{key}.pt").stat().st_mtime_ns == stamp
    assert not (tmp_path / "outputs").exists()


def test_train_command_refuses_an_untrainable_estimator(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    assert train_main(["estimator=none"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sabench.train: error: ")
    assert "estimator=none" in err[0]
    # An estimator without a model gets its calibration of prediction regions.
    out = tmp_path / "cal"
    args = ["estimator=kalman", "size=8", "conformal.calibration_episodes=200", "--out", str(out)]
    assert train_main(args) == 0
    assert len(list(out.glob("calib-*.npz"))) == 1 and len(list(out.glob("calib-*.json"))) == 1


def test_no_trajectory_of_a_split_is_a_navigation_episode() -> None:
    """Split seeds are salted: numpy pads seed entropy with zeros, so unsalted, trajectory 0 of
    the train split (SeedSequence([0, 101, 0])) was episode 101 of seed 0."""
    from sabench.estimators.data import SPLITS, split_seed
    from sabench.runner.seeding import episode_seed

    episodes = {episode_seed(s, e) for s in range(3) for e in range(1000)}
    for split in SPLITS:
        seeds = {split_seed(s, split, i) for s in range(3) for i in range(200)}
        assert not seeds & episodes, split
    unsalted = np.random.SeedSequence([0, SPLITS["train"], 0]).generate_state(2, dtype=np.uint32)
    assert (int(unsalted[0]) << 31) ^ int(unsalted[1]) == episode_seed(0, SPLITS["train"])


def test_training_sequences_are_seen_through_the_gap_model() -> None:
    """With a scan every second step the odd steps are the unseen flag alone, the move into a
    seen cell is the one its displacement over two steps implies (or unknown), and only seen
    steps are scored."""
    from sabench.estimators.training import loss_terms, sequences

    data = GRUData(n_train=3, n_val=1, length=33, scan_every=[2], detect_prob=[1.0], hide_prob=0.0)
    cfg = GRUConfig(history=8, data=data)
    x, y, legal, seen = sequences(cfg, "train", 3)
    assert x.shape == (12, 8, 14) and seen.shape == (12, 8)
    assert seen[:, ::2].all() and not seen[:, 1::2].any()
    unseen = x[~seen]
    assert (unseen[:, 13] == 1.0).all() and (unseen[:, :13] == 0.0).all()
    assert (x[seen][:, 13] == 0.0).all() and (x[:, 0, 4] == 1.0).all()  # first: move unknown
    known = x[:, 2::2, :4].sum(axis=-1)  # a straight pair of moves is known, a turn is not
    assert set(np.unique(known)) <= {0.0, 1.0} and 0.0 < known.mean() < 1.0
    import torch

    logits = torch.zeros(12, 8, 4, requires_grad=True)
    main, _ = loss_terms(logits, torch.from_numpy(y), torch.from_numpy(legal), "ce",
                         torch.from_numpy(seen))  # fmt: skip
    main.backward()
    assert logits.grad is not None
    assert (logits.grad[torch.from_numpy(~seen)] == 0).all()
    assert (logits.grad[torch.from_numpy(seen)] != 0).any()
