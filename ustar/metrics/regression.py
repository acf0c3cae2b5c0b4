"""Root-mean-square error as a TorchMetrics `Metric`, exact over any batching (SPEC §4)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric

from ustar.metrics.functional import _rmse_compute, _rmse_update
from ustar.types import STATE_DIM


class RMSE(Metric):
    """RMSE pooled over every element, or one value per channel (the last axis).

    The state is the per-channel sum of squared errors (float64) and per-channel count
    (long), both sum-reduced, so chunked updates, `merge_state` and DDP all give the
    one-pass value exactly (up to float64 summation order). The metric computes the RMSE
    of whatever it is given: pass normalised states for "one-step RMSE", physical ones for
    grouped or per-state RMSE.

    Args:
        num_channels: size of the last axis of `preds` and `target` (12 states).
        per_channel: compute one RMSE per channel instead of the pooled one.
        channel_names: with `per_channel`, return ``{f"{key_prefix}{name}": value}``
            (one scalar per channel, what `MetricCollection` flattens into log keys)
            instead of a (C,) tensor.
        key_prefix: prefix of the per-channel keys.
        kwargs: passed to `torchmetrics.Metric`.

    Shapes:
        update: preds, target (..., C); compute: () or (C,) or a dict of ()
    """

    is_differentiable = True
    higher_is_better = False
    full_state_update = False
    sum_sq: Tensor
    count: Tensor

    def __init__(self, num_channels: int = STATE_DIM, per_channel: bool = False,
                 channel_names: Sequence[str] | None = None, key_prefix: str = "rmse_",
                 **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if num_channels < 1:
            raise ValueError(f"RMSE num_channels must be >= 1, got {num_channels}")
        if channel_names is not None and len(channel_names) != num_channels:
            raise ValueError(
                f"RMSE channel_names has {len(channel_names)} names for num_channels="
                f"{num_channels}; give one name per channel"
            )
        self.num_channels = int(num_channels)
        self.per_channel = bool(per_channel)
        self.channel_names = tuple(channel_names) if channel_names is not None else None
        self.key_prefix = key_prefix
        self.add_state("sum_sq", default=torch.zeros(num_channels, dtype=torch.float64),
                       dist_reduce_fx="sum")
        self.add_state("count", default=torch.zeros(num_channels, dtype=torch.long),
                       dist_reduce_fx="sum")

    def update(self, preds: Tensor, target: Tensor) -> None:
        """Accumulate one batch."""
        if preds.shape[-1:] != (self.num_channels,):
            raise ValueError(
                f"RMSE expects {self.num_channels} channels on the last axis, got preds of "
                f"shape {tuple(preds.shape)}; set num_channels"
            )
        sum_sq, count = _rmse_update(preds, target)
        self.sum_sq += sum_sq
        self.count += count

    def compute(self) -> Tensor | dict[str, Tensor]:
        """Pooled RMSE, or per-channel RMSE as a tensor or a dict of named scalars."""
        if not self.per_channel:
            return _rmse_compute(self.sum_sq, self.count)
        values = _rmse_compute(self.sum_sq, self.count, per_channel=True)
        if self.channel_names is None:
            return values
        return {f"{self.key_prefix}{n}": v for n, v in zip(self.channel_names, values)}
