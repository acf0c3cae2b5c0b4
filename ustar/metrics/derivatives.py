"""The finite-difference operator of the derivative-consistency metric (SPEC §4).

One operator for predicted and clean sequences alike: second-order central differences
inside, first-order one-sided differences at the two ends (`numpy.gradient` /
`torch.gradient` with ``edge_order=1``). `state_derivatives` (the metric) unwraps the angle
channels first (psi by default), so a heading crossing ±π gives its true rate instead of a
±2π/dt spike; `finite_difference` differences what it is given (the training loss's
``deriv`` term: the dataset's psi is stored unwrapped, SPEC §1.1). Works on numpy arrays and
torch tensors alike (same type out as in).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TypeVar

import numpy as np
import torch
from torch import Tensor

from ustar.channels import PSI_INDEX

ArrayT = TypeVar("ArrayT", np.ndarray, Tensor)

__all__ = ["finite_difference", "state_derivatives", "unwrap"]


def _check(x: np.ndarray | Tensor, dt: float, axis: int) -> int:
    try:
        ok = math.isfinite(float(dt)) and float(dt) > 0
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"finite_difference needs a positive finite sample time dt, got {dt!r}")
    ndim = x.ndim
    if not -ndim <= axis < ndim:
        raise ValueError(f"axis={axis} is out of range for an array of shape {tuple(x.shape)}")
    axis %= ndim
    if x.shape[axis] < 2:
        raise ValueError(
            f"finite_difference needs at least 2 samples along axis {axis}, got shape "
            f"{tuple(x.shape)}"
        )
    return axis


def unwrap(x: ArrayT, axis: int = 0) -> ArrayT:
    """Remove 2π jumps along `axis` (as `numpy.unwrap`, also for torch tensors)."""
    if isinstance(x, np.ndarray):
        return np.unwrap(x, axis=axis)
    d = torch.diff(x, dim=axis)
    wrapped = torch.remainder(d + math.pi, 2 * math.pi) - math.pi
    # keep a true +π step as +π (numpy's convention) instead of mapping it to -π
    wrapped = torch.where((wrapped == -math.pi) & (d > 0), torch.full_like(d, math.pi), wrapped)
    correction = torch.cumsum(wrapped - d, dim=axis)
    zero = torch.zeros_like(x.narrow(axis, 0, 1))
    return x + torch.cat([zero, correction], dim=axis)


def finite_difference(x: ArrayT, dt: float, axis: int = 0) -> ArrayT:
    """Time derivative of uniformly sampled `x` along `axis`.

    Interior samples: ``(x[k+1] - x[k-1]) / (2 dt)`` (second order); ends:
    ``(x[1] - x[0]) / dt`` and ``(x[-1] - x[-2]) / dt`` (first order).

    Args:
        x: samples, numpy array or torch tensor, time along `axis` (at least 2 samples).
        dt: sample time in seconds (0.02 s at 50 Hz).
        axis: the time axis.

    Returns:
        The derivative, same shape and type as `x` (float).
    """
    axis = _check(x, dt, axis)
    if isinstance(x, np.ndarray):
        return np.gradient(np.asarray(x, dtype=np.result_type(x, np.float64)), float(dt), axis=axis,
                           edge_order=1)
    xt = x if x.is_floating_point() else x.double()
    return torch.gradient(xt, spacing=float(dt), dim=axis, edge_order=1)[0]


def state_derivatives(states: ArrayT, dt: float, axis: int = 0,
                      angle_channels: Sequence[int] = (PSI_INDEX,)) -> ArrayT:
    """`finite_difference` of a state sequence with its angle channels unwrapped first.

    Args:
        states: (..., T, ..., 12) states in physical units; channels on the last axis.
        dt: sample time in seconds.
        axis: the time axis (must not be the last, channel, axis).
        angle_channels: channels unwrapped along time before differencing (psi).

    Returns:
        Time derivatives, same shape and type as `states`.
    """
    axis = _check(states, dt, axis)
    if axis == states.ndim - 1:
        raise ValueError("state_derivatives: the time axis must not be the channel (last) axis")
    channels = states.shape[-1]
    for c in angle_channels:
        if not -channels <= c < channels:
            raise ValueError(f"angle channel {c} out of range for {channels} channels")
    if isinstance(states, np.ndarray):
        x = np.array(states, dtype=np.result_type(states, np.float64))
        for c in angle_channels:
            x[..., c] = np.unwrap(x[..., c], axis=axis)
        return finite_difference(x, dt, axis=axis)
    xt = (states if states.is_floating_point() else states.double()).clone()
    for c in angle_channels:
        xt[..., c] = unwrap(xt[..., c], axis=axis)
    return finite_difference(xt, dt, axis=axis)
