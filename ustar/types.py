"""The batch and prediction containers, plus the channel schema of `ustar.channels`."""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import torch
from torch import Tensor

from ustar.channels import (  # noqa: F401  (re-exported: one import for models)
    ATTITUDE,
    CONTROL_DIM,
    CONTROL_NAMES,
    DOWN_INDEX,
    DYNAMIC,
    DYNAMIC_DIM,
    INPUT_DIM,
    JSB_POSITION_NAMES,
    POSITION_SLICE,
    PSI_INDEX,
    RATES,
    STATE_DIM,
    STATE_GROUPS,
    STATE_NAMES,
    UNITS,
    VELOCITY,
    WIND_DIM,
    WIND_NAMES,
)


@dataclass
class Window:
    """A batch of history windows with multi-step targets, in physical units (SPEC §2).

    Shapes:
        states:   (B, H, 12)      clean states at k-H+1 .. k
        controls: (B, H+K-1, 4)   controls at k-H+1 .. k+K-1 (the record during a rollout)
        wind:     (B, H+K-1, 3)   NED wind, same samples as controls
        future:   (B, K, 12)      clean states at k+1 .. k+K
        episode:  (B,) int64      the id of the episode each window comes from (None for
                                  windows built by hand), for messages about a batch
    """

    states: Tensor
    controls: Tensor
    wind: Tensor
    future: Tensor
    episode: Tensor | None = None

    @property
    def size(self) -> int:
        """Batch size."""
        return int(self.states.shape[0])

    @property
    def history(self) -> int:
        """History length H."""
        return int(self.states.shape[1])

    @property
    def horizon(self) -> int:
        """Number of future targets K."""
        return int(self.future.shape[1])

    def to(self, device: torch.device | str) -> Window:
        """Move every tensor to `device`."""
        return Window(**{f.name: None if getattr(self, f.name) is None
                         else getattr(self, f.name).to(device) for f in fields(self)})

    @staticmethod
    def collate(items: list[Window]) -> Window:
        """Stack single windows (batch dim 1 or none) into one batch."""
        def cat(name: str, dims: int) -> Tensor | None:
            parts = [getattr(w, name) for w in items]
            if any(p is None for p in parts):
                return None
            return torch.cat([p if p.dim() == dims else p.unsqueeze(0) for p in parts])

        return Window(**{f.name: cat(f.name, 1 if f.name == "episode" else 3)
                         for f in fields(Window)})


@dataclass
class Prediction:
    """A model's next-state prediction in physical units.

    Shapes:
        mean:   (B, 12)
        std:    (B, 12) or None for deterministic models
        extras: named diagnostics, e.g. ``gate`` (B, 6), ``physics`` (B, 6), ``residual`` (B, 6)
    """

    mean: Tensor
    std: Tensor | None = None
    extras: dict[str, Tensor] = field(default_factory=dict)
