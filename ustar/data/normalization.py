"""The heading frame and the per-channel statistics fitted on the training episodes (SPEC §2).

Heading frame: dynamics are invariant to where the aircraft is and which way it points in
still air, so a network sees position and heading only relative to the current sample k,
and horizontal vectors (position offsets, wind, position increments) rotated by -psi_k
about the down axis: "north" becomes "ahead" and "east" becomes "right". The wind still
carries its full information (its direction relative to the aircraft); the absolute heading
never reaches a network.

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

from ustar.data.episodes import Episode
from ustar.types import PSI_INDEX, STATE_DIM

#: States taken relative to the current sample (heading and position).
RELATIVE_STATES: tuple[int, ...] = (PSI_INDEX, 9, 10, 11)
NORTH, EAST = 9, 10


def rotate_ne(north: Tensor, east: Tensor, psi: Tensor, inverse: bool = False) -> tuple[
        Tensor, Tensor]:
    """Rotate horizontal NED components into the heading frame (ahead, right) of `psi`.

    ``inverse=True`` maps heading-frame components back to (north, east).
    """
    c, s = torch.cos(psi), torch.sin(psi)
    if inverse:
        return c * north - s * east, s * north + c * east
    return c * north + s * east, -s * north + c * east


def with_ne(x: Tensor, north: Tensor, east: Tensor, at: int) -> Tensor:
    """`x` with channels at, at+1 replaced (out of place: autograd-safe)."""
    return torch.cat([x[..., :at], north[..., None], east[..., None], x[..., at + 2:]], dim=-1)


def heading_frame(states: Tensor, wind: Tensor) -> tuple[Tensor, Tensor]:
    """States and wind of a history in the heading frame of its last (current) sample.

    Shapes: states (..., H, 12), wind (..., H, 3) -> the same shapes.
    """
    offset = torch.zeros_like(states[..., -1:, :])
    offset[..., list(RELATIVE_STATES)] = states[..., -1:, list(RELATIVE_STATES)]
    rel = states - offset
    psi = states[..., -1:, PSI_INDEX]
    rel = with_ne(rel, *rotate_ne(rel[..., NORTH], rel[..., EAST], psi), at=NORTH)
    return rel, with_ne(wind, *rotate_ne(wind[..., 0], wind[..., 1], psi), at=0)


def heading_frame_increment(current: Tensor, nxt: Tensor) -> Tensor:
    """x_{k+1} - x_k with the position increment in the heading frame of x_k.

    Shapes: current, nxt (..., 12) -> (..., 12).
    """
    delta = nxt - current
    psi = current[..., PSI_INDEX]
    return with_ne(delta, *rotate_ne(delta[..., NORTH], delta[..., EAST], psi), at=NORTH)


def apply_increment(current: Tensor, delta: Tensor) -> Tensor:
    """Inverse of `heading_frame_increment`: x_k + the increment rotated back to NED."""
    psi = current[..., PSI_INDEX]
    ned = rotate_ne(delta[..., NORTH], delta[..., EAST], psi, inverse=True)
    return current + with_ne(delta, *ned, at=NORTH)


def ned_marginal_std(std: Tensor, psi: Tensor) -> Tensor:
    """Per-channel std with the horizontal position std turned from heading frame to NED.

    For independent ahead/right errors (sd a, r) the north and east marginals have
    var_n = c^2 a^2 + s^2 r^2 and var_e = s^2 a^2 + c^2 r^2 (exact marginals).
    Shapes: std (..., 12), psi (...,) -> (..., 12).
    """
    c2, s2 = torch.cos(psi) ** 2, torch.sin(psi) ** 2
    a2, r2 = std[..., NORTH] ** 2, std[..., EAST] ** 2
    return with_ne(std, torch.sqrt(c2 * a2 + s2 * r2), torch.sqrt(s2 * a2 + c2 * r2), at=NORTH)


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
        inputs.append(torch.cat([rel, c, wind], dim=-1).reshape(-1, rel.shape[-1] + 7).numpy())
    d = np.concatenate(deltas)
    x_in = np.concatenate(inputs)
    assert x_in.shape[1] == STATE_DIM + 7

    def t(a: np.ndarray, floor: bool = False) -> Tensor:
        return torch.from_numpy(np.maximum(a, min_std) if floor else a).float()

    return Statistics(t(states.mean(0)), t(states.std(0), True), t(x_in.mean(0)),
                      t(x_in.std(0), True), t(d.mean(0)), t(d.std(0), True))
