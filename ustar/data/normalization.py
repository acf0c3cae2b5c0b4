"""The per-channel statistics fitted on the training episodes (SPEC §2).

Inputs and increments are taken in the heading frame (`ustar.frames`).

Statistics, all from the training episodes only, saved with every checkpoint:

- ``state``: z-score of the clean states. Metrics called "normalised" divide errors by
  ``state_std`` (the paper's one-step RMSE).
- ``input``: z-score of the network inputs per history sample, in the heading frame
  (states, controls, wind).
- ``delta``: mean and standard deviation of the one-step increments x_{k+1} - x_k per state
  (position increments in the heading frame). Networks output increments (or derivative
  residuals) in these units, and the one-step losses weigh errors by ``delta_std``, so every
  state matters to the optimiser whatever its range.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from ustar.channels import INPUT_DIM
from ustar.data.episodes import Episode
from ustar.frames import heading_frame, heading_frame_increment


@dataclass
class Statistics:
    """Fitted statistics as float32 tensors; see the module docstring."""

    state_mean: Tensor  # (12,)
    state_std: Tensor  # (12,)
    input_mean: Tensor  # (19,)
    input_std: Tensor  # (19,)
    delta_mean: Tensor  # (12,)
    delta_std: Tensor  # (12,)

    def to_dict(self) -> dict[str, list[float]]:
        """Plain lists (for JSON files)."""
        return {k: v.tolist() for k, v in self.__dict__.items()}


def fit_statistics(episodes: Sequence[Episode], history: int, stride: int = 10,
                   min_std: float = 1e-6) -> Statistics:
    """Fit every statistic on training episodes.

    Args:
        episodes: the training episodes.
        history: H, for the heading-frame input statistics.
        stride: use every `stride`-th window for the input statistics (exact enough, cheap).
        min_std: floor on every standard deviation (a constant channel must not divide by 0).
    """
    states = np.concatenate([e.states for e in episodes])
    deltas, inputs = [], []
    for e in episodes:
        x = torch.from_numpy(e.states)
        deltas.append(heading_frame_increment(x[:-1], x[1:]).numpy())
        ends = range(history - 1, e.length, stride)
        s = torch.stack([x[k - history + 1: k + 1] for k in ends])  # (n, H, 12)
        w = torch.stack([torch.from_numpy(e.wind[k - history + 1: k + 1]) for k in ends])
        c = torch.stack([torch.from_numpy(e.controls[k - history + 1: k + 1]) for k in ends])
        rel, wind = heading_frame(s, w)
        inputs.append(torch.cat([rel, c, wind], dim=-1).reshape(-1, INPUT_DIM).numpy())
    d = np.concatenate(deltas)
    x_in = np.concatenate(inputs)

    def t(a: np.ndarray, floor: bool = False) -> Tensor:
        return torch.from_numpy(np.maximum(a, min_std) if floor else a).float()

    return Statistics(t(states.mean(0)), t(states.std(0), True), t(x_in.mean(0)),
                      t(x_in.std(0), True), t(d.mean(0)), t(d.std(0), True))
