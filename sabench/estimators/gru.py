"""``estimator=gru``: a torch GRU over the x-agent's observed states (paper Sec. III-E, IV-C).

Each step of a track gives one state vector (:func:`~sabench.estimators.data.state_features`): at
a sighting, the move that led into the cell (one-hot, or "unknown" at the first sighting of a
track or where a gap hides it) and the occupancy of the 8 cells around it; at an unseen step
between two sightings of one track, an input of its own, the unseen flag, alone. The GRU is
trained to predict the next move from the states of a track, on sequences of ``history`` (the
paper's ``k``) steps starting from a zero hidden state, the way a track starts when an x-agent is
(re)acquired, seen through gaps drawn as the loop makes them (:class:`GRUData`: periodic scans,
missed detections, hidden runs); the loss counts the seen steps.

Online, the hidden state of each track is advanced by one GRU cell step per step of the track
(one per sighting, and one per unseen step before it): the sequence is never re-run. The
online steps run in numpy (:class:`GRUCellNumpy`, the trained weights, the arithmetic of torch's
``GRUCell``): a torch call costs more than the arithmetic of a
64-unit cell. A rollout feeds predictions back (paper Sec. IV-C): the most likely move becomes the
next state, up to ``H`` times, giving the action distribution per horizon; the cell distribution
is propagated from the last seen cell with those action distributions, illegal moves renormalised
away at each cell, in a window of ``H`` cells around it
(:class:`~sabench.estimators.propagation.WindowPropagator`). Both are made horizon by horizon,
when first asked for.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import numpy.typing as npt

from sabench.envs.maps import GridMap
from sabench.errors import ConfigError, ModelError
from sabench.estimators.base import Estimator, Rollout, Track, attr_dict_bytes
from sabench.estimators.propagation import PATTERN_LEGAL, GridDist, WindowPropagator
from sabench.estimators.settings import EstimatorSettings, check_int, check_positive
from sabench.percept import Briefing
from sabench.types import MOVES

if TYPE_CHECKING:
    from sabench.envs.grid import GridWorldEnv
    from sabench.estimators.data import GapModel
    from sabench.estimators.gru_net import GRUNet


def __getattr__(name: str) -> Any:
    """``GRUNet``, from :mod:`sabench.estimators.gru_net` on first use (it imports torch)."""
    if name == "GRUNet":
        from sabench.estimators.gru_net import GRUNet

        return GRUNet
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class GRUCellNumpy:
    """The trained ``GRUCell`` and head in numpy float32, for the online steps (no torch call).

    The same arithmetic as torch's ``GRUCell`` (gates ``r, z, n``; ``h' = (1 - z) * n + z * h``)
    and ``Linear`` head. A state vector is a one-hot last move (or "unknown") and the occupancy of
    the 8 neighbours, so the input half of the gates, ``W_ih x + b_ih``, is the column of the
    move (bias included; 6 x 192 with the unseen flag's column as move 5, whose occupancy is
    pattern 0, all zeros) plus the occupancy's part, looked up among the 256 possible patterns
    (256 x 192 float32, 196 KB, made once per network); the recurrent half and the
    head's logits are one matrix-vector product of ``[W_hh; W_head]`` with ``h``. A hidden state
    is an ``(hidden,)`` float32 array, never changed in place.
    """

    #: The logistic function, scipy's ``expit``: bound by the first network made, so that
    #: importing this module (a config check) does not import scipy.special (0.4 s).
    _expit: ClassVar[Callable[..., Any]]

    def __init__(self, net: GRUNet) -> None:
        from scipy.special import expit

        GRUCellNumpy._expit = expit
        # detach(): the copies hold no autograd history (no torch.no_grad needed, so no torch).
        w_ih = net.gru.weight_ih_l0.detach().numpy().astype(np.float32)
        b_ih = net.gru.bias_ih_l0.detach().numpy().astype(np.float32)
        w_hh = net.gru.weight_hh_l0.detach().numpy().astype(np.float32)
        b_hh = net.gru.bias_hh_l0.detach().numpy().astype(np.float32)
        w_head = net.head.weight.detach().numpy().astype(np.float32)
        b_head = net.head.bias.detach().numpy().astype(np.float32)
        self.hidden = int(w_hh.shape[1])
        #: Row ``pattern``: ``W_ih`` times the occupancy bits of ``pattern`` (bit k: neighbour k).
        bits = ((np.arange(256)[:, None] >> np.arange(8)) & 1).astype(np.float32)
        self.occupancy = np.ascontiguousarray(bits @ w_ih[:, 5:13].T)
        #: Row ``move`` (4: unknown, :data:`UNSEEN`: the unseen flag): its column of ``W_ih``
        #: plus ``b_ih``.
        self.moves = np.ascontiguousarray(np.concatenate([w_ih[:, :5], w_ih[:, 13:14]], 1).T + b_ih)
        #: ``[W_hh; W_head]`` ``(3 hidden + 4, hidden)`` and its bias.
        self.recurrent = np.ascontiguousarray(np.concatenate([w_hh, w_head]))
        self.recurrent_bias = np.concatenate([b_hh, b_head])
        self.zero = np.zeros(self.hidden, dtype=np.float32)
        #: What the zero hidden state gives: ``[b_hh; head(0)]``.
        self.zero_out = self.recurrent_bias.copy()

    @property
    def nbytes(self) -> int:
        """Bytes of the tables and the matrices."""
        arrays = (
            self.occupancy,
            self.moves,
            self.recurrent,
            self.recurrent_bias,
            self.zero,
            self.zero_out,
        )
        return int(sum(a.nbytes for a in arrays))

    def out(self, h: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        """``[W_hh h + b_hh; head(h)]``, ``(3 hidden + 4,)``."""
        return self.recurrent @ h + self.recurrent_bias

    def step(
        self, h: npt.NDArray[np.float32], out: npt.NDArray[np.float32], pattern: int, move: int
    ) -> npt.NDArray[np.float32]:
        """The next hidden state from ``h`` (with ``out = self.out(h)``), on entering a cell of
        occupancy ``pattern`` by ``move`` (4: unknown; :data:`UNSEEN` with pattern 0: a step
        without a sighting)."""
        n = self.hidden
        gi = self.occupancy[pattern] + self.moves[move]
        rz = self._expit(gi[: 2 * n] + out[: 2 * n])
        new = np.tanh(gi[2 * n :] + rz[:n] * out[2 * n : 3 * n])
        return new + rz[n:] * (h - new)


#: The "move" of an unseen step in :class:`GRUCellNumpy`'s tables (the unseen flag's column).
UNSEEN = 5
#: Ring order of :func:`~sabench.estimators.data.occupancy8` per move: the neighbour each move
#: enters (up: 1, left: 3, down: 6, right: 4).
_RING_OF_MOVE = (1, 3, 6, 4)
#: The legal-move pattern (bit a: move a is legal) of each 8-neighbour occupancy pattern.
LEGAL_OF_OCCUPANCY = np.array(
    [
        sum((((k >> ring) & 1) == 0) << a for a, ring in enumerate(_RING_OF_MOVE))
        for k in range(256)
    ],
    dtype=np.intp,
)
#: The logit mask of each legal-move pattern: 0 for a legal move, -inf for an illegal one.
MASK_OF_LEGAL = np.where(PATTERN_LEGAL, np.float32(0.0), np.float32(-np.inf))


def occupancy_patterns(world: GridMap) -> npt.NDArray[np.intp]:
    """Every flat cell's 8-neighbour occupancy as a number ``0..255``, ``(L * L,)``.

    Bit ``k`` is neighbour ``k`` of :func:`~sabench.estimators.data.occupancy8` (the 3 x 3 ring,
    row-major, no centre; walls count as occupied), read from the map's padded ``blocked`` bytes.
    """
    size = world.size
    pad = np.frombuffer(world.blocked, dtype=np.uint8).reshape(size + 2, size + 2)
    pad = pad.astype(np.intp)
    out = pad[:-2, :-2] + (pad[:-2, 1:-1] << 1) + (pad[:-2, 2:] << 2) + (pad[1:-1, :-2] << 3)
    out += (pad[1:-1, 2:] << 4) + (pad[2:, :-2] << 5) + (pad[2:, 1:-1] << 6) + (pad[2:, 2:] << 7)
    return out.ravel()


class GRUEstimator(Estimator):
    """Online GRU: one hidden state per track, advanced once per observation (numpy)."""

    name = "gru"

    def __init__(self, net: GRUNet, horizon: int = 10, update_every: int = 1) -> None:
        super().__init__(horizon, update_every)
        self.net = net.eval()
        self.cell = GRUCellNumpy(self.net)
        tensors = [*self.net.parameters(), *self.net.buffers()]
        #: Bytes of the weights, torch's and the numpy copy's (fixed: counted once).
        self._weight_bytes = sum(t.numel() * t.element_size() for t in tensors) + self.cell.nbytes
        self._weight_bytes += sys.getsizeof(self.cell) + attr_dict_bytes(self.cell)
        #: Per track: the hidden state ``(hidden,)`` float32.
        self.hidden: dict[int, npt.NDArray[np.float32]] = {}
        #: Per track: ``self.cell.out`` of the hidden state, for its next step and its logits.
        self._out: dict[int, npt.NDArray[np.float32]] = {}
        self._rows = np.zeros(0, dtype=np.intp)
        self._size = 0
        self._mask = np.zeros((0, 4), dtype=np.float32)
        self._propagator: WindowPropagator | None = None

    def _reset(self, briefing: Briefing, env: GridWorldEnv | None) -> None:
        self.hidden = {}
        self._out = {}
        world = briefing.map
        size = self._size = world.size
        pattern = occupancy_patterns(world)
        legal = LEGAL_OF_OCCUPANCY[pattern]
        # The occupancy pattern of every flat cell (its row of the cell's occupancy table).
        self._rows = pattern
        self._mask = np.take(MASK_OF_LEGAL, legal, axis=0)
        self._propagator = WindowPropagator(legal, size)

    def _update(self, index: int, track: Track, new_track: bool) -> None:
        cell = self.cell
        r, c = track.cell
        if new_track:
            h, out, last = cell.zero, cell.zero_out, 4
        else:
            h, out = self.hidden[index], self._out[index]
            for _ in range(track.gap):  # the unseen steps since the last sighting
                h = cell.step(h, out, 0, UNSEEN)
                out = cell.out(h)
            last = track.last_action if track.last_action >= 0 else 4
        h = self.hidden[index] = cell.step(h, out, self._rows.item(r * self._size + c), last)
        self._out[index] = cell.out(h)

    def _rollout(self, index: int, track: Track) -> Rollout:
        assert self._propagator is not None  # made at reset
        return Rollout.lazy(track, self.horizon, _Feedback(self, index, track.cell))

    def _model_bytes(self) -> int:
        """Bytes of the weights, the hidden states and the per-map arrays.

        Counted: the parameters of the network (GRU and head, kept for training and checks) and
        of its numpy copy used online (:class:`GRUCellNumpy`: the input tables and
        ``[W_hh; W_head]``, with its object by ``sys.getsizeof``); every track's hidden state
        ``(hidden,)`` float32 and the ``(3 hidden + 4,)`` float32 product kept with it, with the
        dicts holding them by ``sys.getsizeof``; and the arrays built from the briefing's map at
        reset: the occupancy pattern of every cell ``(L * L,)`` intp, the legal-move mask
        ``(L * L, 4)`` float32 and the propagation's arrays (its pattern and neighbours, with its
        object). Not counted: the map itself (the briefing's, borrowed), the Python objects of
        the torch modules, and the rollouts' distributions and feedback states, counted by
        :meth:`Estimator.memory_bytes`.

        Returns:
            Bytes.
        """
        size = sys.getsizeof
        weights = self._weight_bytes
        states = size(self.hidden) + size(self._out)
        states += sum(h.nbytes for h in self.hidden.values())
        states += sum(o.nbytes for o in self._out.values())
        per_map = self._rows.nbytes + self._mask.nbytes
        if self._propagator is not None:
            propagator = self._propagator
            per_map += propagator.nbytes + size(propagator) + attr_dict_bytes(propagator)
        return int(weights + states + per_map)


@dataclass
class GRUData:
    """Where the GRU's training trajectories come from (docs/model.md "x-agents"; seeds by name)."""

    #: Grid side of the training worlds.
    size: int = 15
    #: Obstacle density of the training worlds.
    obstacle_density: float = 0.1
    #: x-agent epsilon of the training trajectories.
    epsilon: float = 0.1
    #: x-agent behaviour of the training trajectories.
    xagent_policy: str = "epsilon_shortest"
    #: Training trajectories.
    n_train: int = 2000
    #: Validation trajectories (early stopping).
    n_val: int = 300
    #: Steps per trajectory.
    length: int = 96
    #: The gap model (:class:`~sabench.estimators.data.GapModel`): each trajectory is seen
    #: through one pair (scan_every, detect_prob) drawn uniformly from these two lists, with
    #: hidden runs of 1..hide_max steps after a sighting with hide_prob. ``[1]``, ``[1.0]``
    #: and 0 see every step.
    scan_every: list[int] = field(default_factory=lambda: [1, 2, 3])
    detect_prob: list[float] = field(default_factory=lambda: [1.0, 0.8, 0.5])
    hide_prob: float = 0.05
    hide_max: int = 10

    def gap_models(self) -> list[GapModel]:
        """Every pair of the two lists, as a gap model (scan first, then detection)."""
        from sabench.estimators.data import GapModel

        return [
            GapModel(int(k), float(p), float(self.hide_prob), int(self.hide_max))
            for k in self.scan_every
            for p in self.detect_prob
        ]


@dataclass
class GRUConfig(EstimatorSettings):
    """Schema of ``conf/estimator/gru.yaml``."""

    #: Registry key.
    name: str = "gru"
    #: Hidden units of the GRU.
    hidden: int = 64
    #: k: states per training sequence (paper eq. 10).
    history: int = 16
    #: Main loss: "mse" (paper eq. 13, RMSE of the move distribution) or "ce" (cross-entropy).
    loss: str = "mse"
    #: Weight of the physics-informed loss (paper eq. 12; 0 in the paper's basic dynamics).
    zeta: float = 0.0
    #: Weight of the main loss.
    delta: float = 1.0
    #: Adam learning rate.
    lr: float = 0.003
    #: Sequences per batch.
    batch_size: int = 128
    #: Epoch limit.
    max_epochs: int = 40
    #: Epochs without a better validation loss before training stops.
    patience: int = 5
    #: Seed of the training data split and of torch.
    train_seed: int = 0
    #: Training data.
    data: GRUData = field(default_factory=GRUData)
    #: Extra folder searched first for the model (then baselines/models, outputs/models).
    model_dir: str | None = None
    #: Train the model when no file has its key (False: refuse instead).
    train_if_missing: bool = True
    #: A saved model's path (``.pt``): its settings win over these defaults (sabench.adopt).
    model: str | None = None

    def validate(self) -> None:
        """Check ranges."""
        super().validate()
        for key, minimum in (("hidden", 1), ("history", 1), ("batch_size", 1), ("max_epochs", 1)):
            check_int(f"estimator.{key}", getattr(self, key), minimum)
        check_int("estimator.patience", self.patience, 0)
        check_int("estimator.train_seed", self.train_seed, 0)
        if self.loss not in ("mse", "ce"):
            raise ConfigError(f"'estimator.loss' must be one of ['ce', 'mse'] (got {self.loss!r})")
        check_positive("estimator.lr", self.lr)
        if self.zeta < 0 or self.delta < 0 or self.zeta + self.delta <= 0:
            raise ConfigError(
                f"'estimator.zeta' and 'estimator.delta' must be >= 0 and not both 0 "
                f"(got {self.zeta}, {self.delta})"
            )
        from sabench.envs import check_env_args

        d = self.data
        check_env_args(d.size, 0, d.obstacle_density, 1, d.epsilon, None, d.xagent_policy)
        for key in ("n_train", "n_val", "length", "hide_max"):
            check_int(f"estimator.data.{key}", getattr(d, key), 1)
        if not list(d.scan_every) or not list(d.detect_prob):
            raise ConfigError("'estimator.data.scan_every' and 'detect_prob' must not be empty")
        for k in d.scan_every:
            check_int("estimator.data.scan_every", k, 1)
        for p in d.detect_prob:
            if isinstance(p, bool) or not isinstance(p, int | float) or not 0.0 < p <= 1.0:
                raise ConfigError(
                    f"'estimator.data.detect_prob' values must be in (0, 1] (got {p!r})"
                )
        hide = d.hide_prob
        if isinstance(hide, bool) or not isinstance(hide, int | float) or not 0.0 <= hide < 1.0:
            raise ConfigError(f"'estimator.data.hide_prob' must be in [0, 1) (got {hide!r})")

    def spec(self) -> dict[str, Any]:
        """Everything that changes the trained model (the model's key is a hash of it)."""
        keys = ("hidden", "history", "loss", "zeta", "delta", "lr", "batch_size", "max_epochs")
        return {
            **{k: getattr(self, k) for k in keys},
            "patience": self.patience,
            "train_seed": self.train_seed,
            "data": {
                **asdict(self.data),
                "scan_every": [int(k) for k in self.data.scan_every],
                "detect_prob": [float(p) for p in self.data.detect_prob],
            },
        }

    def model_path(self) -> Any:
        """Where this config's model is (the first folder that has it), or would be trained to."""
        from sabench import models

        return models.model_path("gru", self.spec(), self.model_dir)

    def train_model(self, out: Any, force: bool = False) -> Any:
        """Train the model of this config into folder ``out`` unless a valid one exists there.

        Returns:
            The path of the model file.
        """
        from pathlib import Path

        from sabench import models
        from sabench.estimators.training import train_gru

        path = Path(out) / f"{models.model_key('gru', self.spec())}.pt"
        if path.exists() and not force:
            load_gru(self, path)  # refuses a corrupted or mismatched file
            return path
        train_gru(self, path)
        return path

    def build(self) -> GRUEstimator:
        """A :class:`GRUEstimator` with the model of this config, trained first if missing.

        Raises:
            ModelError: if the model file is corrupted or mismatched, or missing while
                ``train_if_missing`` is false.
        """
        from sabench import models
        from sabench.estimators.training import train_gru

        key = models.model_key("gru", self.spec())
        path = models.find(key, models.search_dirs(self.model_dir))
        if path is None:
            if not self.train_if_missing:
                raise ModelError(
                    f"no GRU model {key} in {[str(d) for d in models.search_dirs(self.model_dir)]}"
                    "; run `python -m sabench.train estimator=gru` or set "
                    "estimator.train_if_missing=true"
                )
            print(
                f"sabench: no GRU model {key} for these estimator settings: training it now "
                f"({self.data.n_train} trajectories, up to {self.max_epochs} epochs) into "
                f"{models.TRAINED_MODELS}",
                file=sys.stderr,
                flush=True,
            )
            net, _ = train_gru(self, models.TRAINED_MODELS / f"{key}.pt")
        else:
            net = load_gru(self, path)
        return self.shared(GRUEstimator(net, self.horizon, self.update_every))


class _Feedback:
    """A GRU rollout's next horizons (paper Sec. IV-C): the most likely move is fed back.

    Called, it gives the next horizon's action distribution; :meth:`cells` gives a horizon's
    cell distribution, propagated in the window around the last sighting.
    """

    __slots__ = (
        "a",
        "c",
        "gru",
        "h",
        "horizon",
        "index",
        "mask",
        "origin",
        "out",
        "propagator",
        "r",
        "rows",
        "size",
    )

    def __init__(self, est: GRUEstimator, index: int, cell: tuple[int, int]) -> None:
        self.gru, self.mask, self.rows, self.size = est.cell, est._mask, est._rows, est._size
        assert est._propagator is not None  # made at reset
        self.propagator = est._propagator
        self.index = index
        self.h, self.out = est.hidden[index], est._out[index]
        self.r, self.c = cell
        self.a = -1  # the move to feed back before the next horizon (none before the first)
        self.origin, self.horizon = cell, est.horizon

    def __call__(self) -> npt.NDArray[np.float64]:
        r, c, a = self.r, self.c, self.a
        if a >= 0:  # the move predicted last becomes the next state
            dr, dc = MOVES[a]
            r, c = r + dr, c + dc
            self.h = self.gru.step(self.h, self.out, self.rows.item(r * self.size + c), a)
            self.out = self.gru.out(self.h)
            self.r, self.c = r, c
        # The softmax of four logits, illegal moves masked to -inf: cheaper in Python.
        logits = (self.out[3 * self.gru.hidden :] + self.mask[r * self.size + c]).tolist()
        top = max(logits)
        self.a = logits.index(top)
        e = [math.exp(x - top) for x in logits]
        total = sum(e)
        return np.array([x / total for x in e])

    def cells(self, h: int, previous: Any, action_probs: npt.NDArray[np.float64]) -> GridDist:
        """Horizon ``h``'s cell distribution from horizon ``h - 1``'s."""
        if h == 1:
            return self.propagator.first(self.origin, self.horizon, action_probs)
        return self.propagator.step(previous, action_probs)

    def held_bytes(self, est: GRUEstimator) -> int:
        """Bytes of this object and of the cell and hidden state it no longer shares with its
        track (once the track has moved on)."""
        size = sys.getsizeof
        total = size(self)
        track = est.tracks.get(self.index)
        if track is None or self.origin is not track.cell:
            total += size(self.origin)
        if self.h is not est.hidden.get(self.index):
            total += self.h.nbytes
        if self.out is not est._out.get(self.index):
            total += self.out.nbytes
        return total


def load_gru(cfg: GRUConfig, path: Any) -> GRUNet:
    """The network saved at ``path`` for ``cfg``, after the store's checks and a shape check.

    Raises:
        ModelError: on any mismatch.
    """
    from sabench import models
    from sabench.estimators.gru_net import GRUNet

    state, _ = models.load(path, "gru", cfg.spec())
    net = GRUNet(cfg.hidden)
    try:
        net.load_state_dict(state)
    except (RuntimeError, KeyError) as err:
        first = str(err).splitlines()[0]
        raise ModelError(f"{path}: weights do not fit a GRU of this config ({first})") from None
    return net.eval()
