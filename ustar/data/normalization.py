"""Per-channel statistics fitted on the training episodes (SPEC §2).

Three sets, all from the training episodes only, and saved with every checkpoint:

- ``state``: z-score of the clean states. Metrics called "normalised" divide errors by
  ``state_std`` (the paper's one-step RMSE).
- ``input``: z-score of the network inputs per history sample: states with position and
  heading taken relative to the current sample (never absolute), controls and wind.
- ``delta``: the standard deviation of one-step increments x_{k+1} - x_k per state. Networks
  output increments (or derivative residuals) in these units, and the training losses weigh
  errors by them, so every state matters to the optimiser whatever its range.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from ustar.channels import PSI_INDEX, STATE_DIM
from ustar.data.episodes import Episode

#: States that enter a network relative to the current sample (heading and position).
RELATIVE_STATES: tuple[int, ...] = (PSI_INDEX, 9, 10, 11)


def relative_history(states: Tensor) -> Tensor:
    """Heading and position relative to the last (current) sample of the history.

    Shapes: states (..., H, 12) -> (..., H, 12)
    """
    rel = states.clone()
    idx = list(RELATIVE_STATES)
    rel[..., idx] = states[..., idx] - states[..., -1:, idx]
    return rel


@dataclass
class Statistics:
    """Fitted statistics as float32 tensors; see the module docstring."""

    state_mean: Tensor  # (12,)
    state_std: Tensor  # (12,)
    input_mean: Tensor  # (19,)
    input_std: Tensor  # (19,)
    delta_std: Tensor  # (12,)

    def to_dict(self) -> dict[str, list[float]]:
        """Plain lists (for JSON files)."""
        return {k: v.tolist() for k, v in self.__dict__.items()}


def fit_statistics(episodes: Sequence[Episode], history: int, stride: int = 10,
                   min_std: float = 1e-6) -> Statistics:
    """Fit every statistic on training episodes.

    Args:
        episodes: the training episodes.
        history: H, for the relative-input statistics.
        stride: use every `stride`-th window for the input statistics (exact enough, cheap).
        min_std: floor on every standard deviation (a constant channel must not divide by 0).
    """
    states = np.concatenate([e.states for e in episodes])
    deltas = np.concatenate([np.diff(e.states, axis=0) for e in episodes])
    rel_parts = []
    for e in episodes:
        x = torch.from_numpy(e.states)
        ends = range(history - 1, e.length, stride)
        windows = torch.stack([x[k - history + 1: k + 1] for k in ends])  # (n, H, 12)
        rel_parts.append(relative_history(windows).reshape(-1, STATE_DIM).numpy())
    rel = np.concatenate(rel_parts)
    # controls and wind carry no frame dependence: plain statistics over all samples
    cw = np.concatenate([np.concatenate([e.controls, e.wind], axis=1) for e in episodes])
    input_mean = np.concatenate([rel.mean(0), cw.mean(0)])
    input_std = np.concatenate([rel.std(0), cw.std(0)])

    def t(a: np.ndarray, floor: bool = False) -> Tensor:
        return torch.from_numpy(np.maximum(a, min_std) if floor else a).float()

    return Statistics(t(states.mean(0)), t(states.std(0), True), t(input_mean),
                      t(input_std, True), t(deltas.std(0), True))
