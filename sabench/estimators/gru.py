"""``estimator=gru``: a torch GRU over the x-agent's observed states (paper Sec. III-E, IV-C).

Each observed step gives one state vector (:func:`~sabench.estimators.data.state_features`): the
move that led into the cell (one-hot, or "unknown" at the first sighting of a track) and the
occupancy of the 8 cells around it. The GRU is trained to predict the next move from the states
of a track, on sequences of ``history`` (the paper's ``k``) states starting from a zero hidden
state, the way a track starts when an x-agent is (re)acquired.

Online, the hidden state of each track is advanced by one ``GRUCell`` step per observation: the
sequence is never re-run. A rollout feeds predictions back (paper Sec. IV-C): the most likely move
becomes the next state, ``H`` times, giving the action distribution per horizon; the cell
distribution is propagated from the last seen cell with those action distributions, illegal moves
renormalised away at each cell.
"""

from __future__ import annotations

import sys
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import nn

from sabench.controllers.base import Briefing
from sabench.errors import ConfigError, ModelError
from sabench.estimators.base import Estimator, Rollout, Track, propagate
from sabench.estimators.data import N_FEATURES, legal_mask, occupancy8, state_features
from sabench.estimators.settings import EstimatorSettings, check_int, check_positive
from sabench.types import MOVES

if TYPE_CHECKING:
    from sabench.envs.grid import GridWorldEnv


class GRUNet(nn.Module):
    """GRU over state vectors ``(batch, k, 13)`` and a linear head to 4 move logits."""

    def __init__(self, hidden: int = 64) -> None:
        super().__init__()
        self.hidden = hidden
        self.gru = nn.GRU(N_FEATURES, hidden, batch_first=True)
        self.head = nn.Linear(hidden, 4)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Logits ``(batch, k, 4)`` of the next move after each state."""
        out, _ = self.gru(x)
        return self.head(out)

    def cell(self) -> nn.GRUCell:
        """A ``GRUCell`` with the same weights, for one-step online updates."""
        cell = nn.GRUCell(N_FEATURES, self.hidden)
        with torch.no_grad():
            cell.weight_ih.copy_(self.gru.weight_ih_l0)
            cell.weight_hh.copy_(self.gru.weight_hh_l0)
            cell.bias_ih.copy_(self.gru.bias_ih_l0)
            cell.bias_hh.copy_(self.gru.bias_hh_l0)
        return cell


class GRUEstimator(Estimator):
    """Online GRU: one hidden state per track, advanced once per observation."""

    name = "gru"

    def __init__(self, net: GRUNet, horizon: int = 10, update_every: int = 1) -> None:
        super().__init__(horizon, update_every)
        self.net = net.eval()
        self.cell = net.cell().eval()
        self.hidden: dict[int, torch.Tensor] = {}
        self._occ = np.zeros((0, 0, 8), dtype=np.float32)
        self._legal = np.zeros((0, 0, 4), dtype=bool)

    def _reset(self, briefing: Briefing, env: GridWorldEnv | None) -> None:
        self.hidden = {}
        self._occ = occupancy8(briefing.map)
        self._legal = legal_mask(briefing.map)

    def _features(self, cell: tuple[int, int], last_action: int) -> torch.Tensor:
        x = state_features(
            self._occ, np.array([cell], dtype=np.int64), np.array([last_action], dtype=np.int64)
        )
        return torch.from_numpy(x)

    def _probs(self, h: torch.Tensor, cell: tuple[int, int]) -> np.ndarray:
        logits = self.net.head(h)[0].numpy().astype(np.float64)
        legal = self._legal[cell]
        logits[~legal] = -np.inf
        logits -= logits.max()
        p = np.exp(logits)
        return p / p.sum()

    def _update(self, index: int, track: Track, new_track: bool) -> None:
        h = None if new_track else self.hidden.get(index)
        last = -1 if new_track else track.last_action
        with torch.inference_mode():
            self.hidden[index] = self.cell(self._features(track.cell, last), h)

    def _rollout(self, index: int, track: Track) -> Rollout:
        h = self.hidden[index]
        cell = track.cell
        probs = np.zeros((self.horizon, 4))
        with torch.inference_mode():
            for k in range(self.horizon):
                p = self._probs(h, cell)
                probs[k] = p
                if k + 1 == self.horizon:
                    break
                a = int(np.argmax(p))
                dr, dc = MOVES[a]
                cell = (cell[0] + dr, cell[1] + dc)
                h = self.cell(self._features(cell, a), h)
        world = self.world
        return Rollout(
            track.cell, track.t, probs, extend=lambda h, prev: propagate(world, prev, probs[h - 1])
        )

    def _model_bytes(self) -> int:
        """Bytes of the weights, the hidden states and the per-map arrays.

        Counted: the parameters of the network (GRU and head) and of the ``GRUCell`` copy of
        the GRU's weights used online; every track's hidden state ``(1, hidden)`` float32, with
        the dict holding them by ``sys.getsizeof``; and the arrays built from the briefing's map
        at reset: the neighbour occupancy ``(L, L, 8)`` float32 and the legal-move mask
        ``(L, L, 4)`` bool. Not counted: the map itself (the briefing's, borrowed), the Python
        objects of the torch modules, and the rollouts' action distributions, counted by
        :meth:`Estimator.memory_bytes` (each rollout's lazy cell step reads that same array).

        Returns:
            Bytes.
        """
        tensors = [*self.net.parameters(), *self.net.buffers()]
        tensors += [*self.cell.parameters(), *self.cell.buffers(), *self.hidden.values()]
        weights_and_states = sum(t.numel() * t.element_size() for t in tensors)
        per_map = self._occ.nbytes + self._legal.nbytes
        return int(weights_and_states + sys.getsizeof(self.hidden) + per_map)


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
    n_train: int = 400
    #: Validation trajectories (early stopping).
    n_val: int = 100
    #: Steps per trajectory.
    length: int = 96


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
        for key in ("n_train", "n_val", "length"):
            check_int(f"estimator.data.{key}", getattr(d, key), 1)

    def spec(self) -> dict[str, Any]:
        """Everything that changes the trained model (the model's key is a hash of it)."""
        keys = ("hidden", "history", "loss", "zeta", "delta", "lr", "batch_size", "max_epochs")
        return {
            **{k: getattr(self, k) for k in keys},
            "patience": self.patience,
            "train_seed": self.train_seed,
            "data": asdict(self.data),
        }

    def model_path(self) -> Any:
        """Where this config's model is (the first folder that has it), or would be trained to."""
        from sabench import models

        key = models.model_key("gru", self.spec())
        found = models.find(key, models.search_dirs(self.model_dir))
        return found if found is not None else models.TRAINED_MODELS / f"{key}.pt"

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
        return GRUEstimator(net, self.horizon, self.update_every)


def load_gru(cfg: GRUConfig, path: Any) -> GRUNet:
    """The network saved at ``path`` for ``cfg``, after the store's checks and a shape check.

    Raises:
        ModelError: on any mismatch.
    """
    from sabench import models

    state, _ = models.load(path, "gru", cfg.spec())
    net = GRUNet(cfg.hidden)
    try:
        net.load_state_dict(state)
    except (RuntimeError, KeyError) as err:
        first = str(err).splitlines()[0]
        raise ModelError(f"{path}: weights do not fit a GRU of this config ({first})") from None
    return net.eval()
