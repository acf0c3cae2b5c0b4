"""Prediction-interval coverage (PICP) and width (MPIW) as TorchMetrics `Metric`s (SPEC §4)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric

from ustar.metrics.functional import (
    _mpiw_compute,
    _mpiw_update,
    _picp_update,
    _ratio_compute,
    gaussian_z,
)
from ustar.types import STATE_DIM


class PICP(Metric):
    """Share of targets inside ``mean ± z(coverage)·std``. Ideal value: `coverage`.

    Read it next to MPIW: over-wide intervals reach PICP 1 trivially.

    Args:
        coverage: nominal coverage of the central Gaussian interval, in (0, 1).
        validate_args: check that every std is positive and finite (one device sync).
        kwargs: passed to `torchmetrics.Metric`.
    """

    is_differentiable = False
    higher_is_better = None  # the goal is nominal coverage, not 1.0
    full_state_update = False
    covered: Tensor
    total: Tensor

    def __init__(self, coverage: float = 0.95, validate_args: bool = True,
                 **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.coverage = float(coverage)
        self.z = gaussian_z(coverage)  # raises unless 0 < coverage < 1
        self.validate_args = validate_args
        self.add_state("covered", default=torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")
        self.add_state("total", default=torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")

    def update(self, preds: Tensor, std: Tensor, target: Tensor) -> None:
        """Accumulate one batch."""
        covered, n = _picp_update(preds, std, target, self.z, validate=self.validate_args)
        self.covered += covered
        self.total += n

    def compute(self) -> Tensor:
        """Observed coverage (float64)."""
        return _ratio_compute(self.covered, self.total)


class MPIW(Metric):
    """Mean width ``2·z(coverage)·std`` of the central Gaussian interval.

    Pooled over channels by default (meaningful for normalised states, which share a
    unit); with `per_channel` one width per channel, in that channel's unit.

    Args:
        coverage: nominal coverage in (0, 1).
        num_channels: size of the last axis of `std`.
        per_channel: one width per channel instead of the pooled mean.
        channel_names: with `per_channel`, return ``{f"{key_prefix}{name}": value}``.
        key_prefix: prefix of the per-channel keys.
        validate_args: check that every std is positive and finite.
        kwargs: passed to `torchmetrics.Metric`.
    """

    is_differentiable = True
    higher_is_better = False
    full_state_update = False
    width_sum: Tensor
    count: Tensor

    def __init__(self, coverage: float = 0.95, num_channels: int = STATE_DIM,
                 per_channel: bool = False, channel_names: Sequence[str] | None = None,
                 key_prefix: str = "mpiw_", validate_args: bool = True,
                 **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if channel_names is not None and len(channel_names) != num_channels:
            raise ValueError(
                f"MPIW channel_names has {len(channel_names)} names for num_channels="
                f"{num_channels}; give one name per channel"
            )
        self.coverage = float(coverage)
        self.z = gaussian_z(coverage)
        self.num_channels = int(num_channels)
        self.per_channel = bool(per_channel)
        self.channel_names = tuple(channel_names) if channel_names is not None else None
        self.key_prefix = key_prefix
        self.validate_args = validate_args
        self.add_state("width_sum", default=torch.zeros(num_channels, dtype=torch.float64),
                       dist_reduce_fx="sum")
        self.add_state("count", default=torch.zeros(num_channels, dtype=torch.long),
                       dist_reduce_fx="sum")

    def update(self, std: Tensor) -> None:
        """Accumulate one batch (only the predicted std matters)."""
        if std.shape[-1:] != (self.num_channels,):
            raise ValueError(
                f"MPIW expects {self.num_channels} channels on the last axis, got std of "
                f"shape {tuple(std.shape)}; set num_channels"
            )
        width_sum, count = _mpiw_update(std, self.z, validate=self.validate_args)
        self.width_sum += width_sum
        self.count += count

    def compute(self) -> Tensor | dict[str, Tensor]:
        """Mean width, pooled or per channel."""
        if not self.per_channel:
            return _mpiw_compute(self.width_sum, self.count)
        values = _mpiw_compute(self.width_sum, self.count, per_channel=True)
        if self.channel_names is None:
            return values
        return {f"{self.key_prefix}{n}": v for n, v in zip(self.channel_names, values)}
