"""A user's own encoder, outside the library (docs/api.md "Your own encoder")."""

from __future__ import annotations

import torch
from torch import Tensor, nn


class MeanEncoder(nn.Module):
    """The history's per-channel mean and last sample through one linear layer."""

    def __init__(self, in_features: int, width: int = 16) -> None:
        super().__init__()
        self.proj = nn.Linear(2 * in_features, width)
        self.out_features = width  # the predictor sizes its heads from this

    def forward(self, x: Tensor) -> Tensor:
        """Shapes: x (B, H, F) -> (B, width)."""
        return self.proj(torch.cat([x.mean(dim=1), x[:, -1]], dim=-1))
