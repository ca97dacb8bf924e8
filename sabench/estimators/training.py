"""Training of the GRU estimator on simulated x-agent trajectories.

The loss is the paper's ``zeta * PI + delta * MSE`` (eq. 11-13): ``MSE`` is the root mean
squared error between the one-hot next move and the predicted move distribution (``ce`` swaps in
the cross-entropy), ``PI`` the distance from the expected displacement to the nearest legal move.
Moves into walls or obstacles are masked out of the prediction (x-agents never make them).
Training stops early when the validation loss has not improved for ``patience`` epochs; the best
epoch's weights are kept.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
import torch
from tqdm import tqdm

from sabench.estimators.data import (
    SPLITS,
    legal_mask,
    occupancy8,
    seen_mask,
    sighted_moves,
    simulate,
    split_seed,
    state_features,
)
from sabench.progress import ProgressLines
from sabench.types import MOVES

if TYPE_CHECKING:
    from sabench.estimators.gru import GRUConfig
    from sabench.estimators.gru_net import GRUNet

_MOVES = torch.tensor(MOVES, dtype=torch.float32)


def sequences(
    cfg: GRUConfig, split: str, n: int
) -> tuple[
    npt.NDArray[np.float32], npt.NDArray[np.int64], npt.NDArray[np.bool_], npt.NDArray[np.bool_]
]:
    """States ``(N, k, 14)``, next moves ``(N, k)``, legal masks ``(N, k, 4)`` and seen masks
    ``(N, k)`` of a split.

    Each trajectory is seen through one gap model drawn uniformly from ``cfg.data``
    (:meth:`~sabench.estimators.gru.GRUData.gap_models`) and cut into consecutive sequences of
    ``k = cfg.history`` steps; the first step of each sequence is seen, with an unknown last
    move, like the first sighting of a track. An unseen step is the unseen flag alone; its next
    move is not scored (the loss and the accuracy count seen steps only, the steps a rollout
    starts from).
    """
    d = cfg.data
    k = cfg.history
    models = d.gap_models()
    xs, ys, ms, ss = [], [], [], []
    for i in range(n):
        traj = simulate(
            d.size, d.obstacle_density, d.epsilon, d.xagent_policy,
            split_seed(cfg.train_seed, split, i), d.length,
        )  # fmt: skip
        rng = np.random.default_rng([cfg.train_seed, SPLITS[split], i, 0x676170])  # b"gap"
        gaps = models[int(rng.integers(len(models)))]
        occ, legal = occupancy8(traj.map), legal_mask(traj.map)
        cells = traj.cells[:-1]
        last = np.concatenate([[-1], traj.actions[:-1]])
        seen = seen_mask(gaps, cells.shape[0], rng)
        n_seq = cells.shape[0] // k
        for j in range(n_seq):
            sl = slice(j * k, (j + 1) * k)
            sj = seen[sl].copy()
            sj[0] = True
            lj = sighted_moves(cells[sl], last[sl], sj)
            xs.append(state_features(occ, cells[sl], lj, sj))
            ys.append(traj.actions[sl])
            ms.append(legal[cells[sl, 0], cells[sl, 1]])
            ss.append(sj)
    return np.stack(xs), np.stack(ys), np.stack(ms), np.stack(ss)


def loss_terms(
    logits: torch.Tensor,
    target: torch.Tensor,
    legal: torch.Tensor,
    kind: str,
    seen: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(main, pi)`` losses of a batch over its seen steps (``seen`` None: every step);
    ``main`` is RMSE (``mse``) or cross-entropy (``ce``)."""
    if seen is not None:
        logits, target, legal = logits[seen], target[seen], legal[seen]
    masked = logits.masked_fill(~legal, -1e9)
    p = torch.softmax(masked, dim=-1)
    if kind == "ce":
        main = torch.nn.functional.cross_entropy(masked.reshape(-1, 4), target.reshape(-1))
    else:
        onehot = torch.nn.functional.one_hot(target, 4).float()
        main = torch.sqrt(torch.mean((onehot - p) ** 2))
    # PI (eq. 12): distance of the expected displacement to the nearest legal next state.
    expected = torch.softmax(logits, dim=-1) @ _MOVES
    gap = torch.linalg.norm(expected.unsqueeze(-2) - _MOVES, dim=-1)
    pi = gap.masked_fill(~legal, 1e9).min(dim=-1).values.mean()
    return main, pi


def train_gru(
    cfg: GRUConfig, path: Path | None, progress: bool = True
) -> tuple[GRUNet, dict[str, Any]]:
    """Train a GRU for ``cfg`` and save it (with its sidecar) at ``path`` if given.

    With ``progress``, a bar over the epochs on a terminal, else a plain line now and then
    (:class:`~sabench.progress.ProgressLines`).

    Returns:
        The trained network (best validation epoch) and the training record.
    """
    from sabench import models
    from sabench.estimators.gru_net import GRUNet

    torch.manual_seed(cfg.train_seed)
    rng = np.random.default_rng(cfg.train_seed)
    t0 = time.perf_counter()
    x_tr, y_tr, m_tr, s_tr = (
        torch.from_numpy(a) for a in sequences(cfg, "train", cfg.data.n_train)
    )
    x_va, y_va, m_va, s_va = (torch.from_numpy(a) for a in sequences(cfg, "val", cfg.data.n_val))
    net = GRUNet(cfg.hidden)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    best = (float("inf"), 0, {k: v.clone() for k, v in net.state_dict().items()})
    curve: list[dict[str, float]] = []
    bar = tqdm(
        range(cfg.max_epochs),
        desc="train gru",
        unit="epoch",
        disable=not (progress and sys.stderr.isatty()),
    )
    lines = ProgressLines("train gru", cfg.max_epochs, "epochs", enabled=progress)
    for epoch in bar:
        net.train()
        order = rng.permutation(x_tr.shape[0])
        total = 0.0
        for start in range(0, order.size, cfg.batch_size):
            idx = torch.from_numpy(order[start : start + cfg.batch_size])
            main, pi = loss_terms(net(x_tr[idx]), y_tr[idx], m_tr[idx], cfg.loss, s_tr[idx])
            loss = cfg.zeta * pi + cfg.delta * main
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * idx.numel()
        net.eval()
        with torch.no_grad():
            logits = net(x_va)
            main, pi = loss_terms(logits, y_va, m_va, cfg.loss, s_va)
            val = float(cfg.zeta * pi + cfg.delta * main)
            hits = logits.masked_fill(~m_va, -1e9).argmax(-1) == y_va
            acc = float(hits[s_va].float().mean())
        curve.append(
            {
                "epoch": epoch,
                "train_loss": total / x_tr.shape[0],
                "val_loss": val,
                "val_accuracy": acc,
            }
        )
        bar.set_postfix(val_loss=f"{val:.4f}", val_acc=f"{acc:.3f}")
        lines.update(epoch + 1)
        if val < best[0] - 1e-6:
            best = (val, epoch, {k: v.clone() for k, v in net.state_dict().items()})
        elif epoch - best[1] >= cfg.patience:
            break
    stopped = len(curve) < cfg.max_epochs
    lines.close(
        len(curve),
        f"best validation loss {best[0]:.4f} at epoch {best[1]}"
        + (f"; stopped early, none better in {cfg.patience} epochs" if stopped else ""),
    )
    net.load_state_dict(best[2])
    net.eval()
    record = {
        "best_epoch": best[1],
        "best_val_loss": best[0],
        "val_accuracy": curve[best[1]]["val_accuracy"],
        "curve": curve,
        "train_sequences": int(x_tr.shape[0]),
        "val_sequences": int(x_va.shape[0]),
        "train_seconds": time.perf_counter() - t0,
    }
    if path is not None:
        models.save(path, net.state_dict(), "gru", cfg.spec(), {"training": record})
    return net, record
