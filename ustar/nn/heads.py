"""Output heads and the state-dependent gate."""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn


def mlp(in_features: int, hidden: int, out_features: int, layers: int = 1) -> nn.Sequential:
    """`layers` hidden layers of width `hidden` with GELU, then a linear output."""
    dims = [in_features] + [hidden] * layers
    mods: list[nn.Module] = []
    for a, b in zip(dims[:-1], dims[1:]):
        mods += [nn.Linear(a, b), nn.GELU()]
    mods.append(nn.Linear(dims[-1], out_features))
    return nn.Sequential(*mods)


class ResidualHead(nn.Module):
    """Features -> an output in normalised units; the last layer starts near zero.

    So a residual model starts as its physics prior and a data model as persistence.
    """

    def __init__(self, in_features: int, out_features: int, hidden: int = 128,
                 layers: int = 1) -> None:
        super().__init__()
        self.net = mlp(in_features, hidden, out_features, layers)
        last = self.net[-1]
        assert isinstance(last, nn.Linear)
        nn.init.normal_(last.weight, std=1e-3)
        nn.init.zeros_(last.bias)

    def forward(self, features: Tensor) -> Tensor:
        """Shapes: (B, E) -> (B, out)."""
        return self.net(features)


class SigmoidGate(nn.Module):
    """g = sigmoid(MLP(features, physics, state)) in (0, 1)^6, one value per dynamic state.

    The output bias starts at `init_logit`, so the gate starts almost open (sigmoid(4) = 0.98)
    and the model starts where its un-gated residual form is.
    """

    def __init__(self, in_features: int, out_features: int = 6, hidden: int = 64,
                 init_logit: float = 4.0) -> None:
        super().__init__()
        self.net = mlp(in_features, hidden, out_features)
        last = self.net[-1]
        assert isinstance(last, nn.Linear)
        nn.init.normal_(last.weight, std=1e-3)
        nn.init.constant_(last.bias, init_logit)

    def forward(self, x: Tensor) -> Tensor:
        """Shapes: (B, in) -> (B, 6) in (0, 1)."""
        return torch.sigmoid(self.net(x))


class GaussianHead(nn.Module):
    """Features -> log-variance per state, floored softly at log(min_std^2).

    The std is in normalised units (multiples of the one-step increment scale);
    ``logvar = floor + softplus(raw - floor)`` keeps it differentiable and above the floor.
    """

    def __init__(self, in_features: int, out_features: int, hidden: int = 128,
                 min_std: float = 1e-3, init_std: float = 0.1) -> None:
        super().__init__()
        self.net = mlp(in_features, hidden, out_features)
        self.floor = 2.0 * math.log(min_std)
        last = self.net[-1]
        assert isinstance(last, nn.Linear)
        nn.init.normal_(last.weight, std=1e-3)
        nn.init.constant_(last.bias, 2.0 * math.log(init_std))

    def forward(self, features: Tensor) -> Tensor:
        """Shapes: (B, E) -> std (B, out) > min_std."""
        raw = self.net(features)
        logvar = self.floor + nn.functional.softplus(raw - self.floor)
        return torch.exp(0.5 * logvar)
