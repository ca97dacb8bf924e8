"""The torch network of ``estimator=gru`` (:class:`GRUNet`), in a module of its own.

:mod:`sabench.estimators.gru` holds the config and the online estimator, which run in numpy;
torch (about a second to import) is imported only where a network is made, loaded or trained,
so a command's config check never waits for it.
"""

from __future__ import annotations

import torch
from torch import nn

from sabench.estimators.data import N_FEATURES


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
