"""Channel names, units and the batch/prediction containers shared by every ustar package.

State order (SPEC §1.1, §3): the dynamic states d = (u, v, w, p, q, r) first, then the
kinematic states (phi, theta, psi, pos_n, pos_e, pos_d) that follow from d by rigid-body
kinematics. Every array with a state axis uses this order.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import torch
from torch import Tensor

STATE_NAMES: tuple[str, ...] = (
    "u", "v", "w", "p", "q", "r", "phi", "theta", "psi", "pos_n", "pos_e", "pos_d",
)  # fmt: skip
CONTROL_NAMES: tuple[str, ...] = ("elevator", "aileron", "rudder", "throttle")
WIND_NAMES: tuple[str, ...] = ("wind_n", "wind_e", "wind_d")
JSB_POSITION_NAMES: tuple[str, ...] = ("jsb_pos_n", "jsb_pos_e", "jsb_pos_d")

STATE_DIM = len(STATE_NAMES)
CONTROL_DIM = len(CONTROL_NAMES)
WIND_DIM = len(WIND_NAMES)
DYNAMIC_DIM = 6  # u v w p q r

#: Physical unit of every stored column (SPEC §1.1).
UNITS: dict[str, str] = {
    **dict.fromkeys(("u", "v", "w"), "m/s"),
    **dict.fromkeys(("p", "q", "r"), "rad/s"),
    **dict.fromkeys(("phi", "theta", "psi"), "rad"),
    **dict.fromkeys(("pos_n", "pos_e", "pos_d"), "m"),
    **dict.fromkeys(JSB_POSITION_NAMES, "m"),
    **dict.fromkeys(("elevator", "aileron", "rudder"), "1 (normalised, [-1, 1])"),
    "throttle": "1 (normalised, [0, 1])",
    **dict.fromkeys(WIND_NAMES, "m/s"),
    "t": "s",
    "obs_available": "{0, 1}",
}

#: State groups for grouped RMSE in physical units (SPEC §4): name -> state indices.
STATE_GROUPS: dict[str, tuple[int, ...]] = {
    "velocity_mps": (0, 1, 2),
    "rates_radps": (3, 4, 5),
    "attitude_rad": (6, 7, 8),
    "position_m": (9, 10, 11),
}
PSI_INDEX = STATE_NAMES.index("psi")
POSITION_SLICE = slice(9, 12)


@dataclass
class Window:
    """A batch of history windows with multi-step targets, in physical units (SPEC §2).

    Shapes:
        states:   (B, H, 12)      clean states at k-H+1 .. k
        controls: (B, H+K-1, 4)   controls at k-H+1 .. k+K-1 (the record during a rollout)
        wind:     (B, H+K-1, 3)   NED wind, same samples as controls
        future:   (B, K, 12)      clean states at k+1 .. k+K
    """

    states: Tensor
    controls: Tensor
    wind: Tensor
    future: Tensor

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
        return Window(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})

    @staticmethod
    def collate(items: list[Window]) -> Window:
        """Stack single windows (batch dim 1 or none) into one batch."""
        def cat(name: str) -> Tensor:
            parts = [getattr(w, name) for w in items]
            return torch.cat([p if p.dim() == 3 else p.unsqueeze(0) for p in parts])

        return Window(**{f.name: cat(f.name) for f in fields(Window)})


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
