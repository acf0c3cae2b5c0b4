"""Gaussian negative log-likelihood as a TorchMetrics `Metric` (SPEC §4)."""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric

from ustar.metrics.functional import _mean_compute, _nll_update


class GaussianNLL(Metric):
    """Mean elementwise Gaussian NLL ``0.5·log(2π) + log σ + (y - μ)²/(2σ²)``.

    The constant ``0.5·log(2π) ≈ 0.9189`` is included, so a perfectly calibrated standard
    normal error gives 1.4189, and values are comparable with other papers that include it.
    Lower is better; states are pooled (use normalised states).

    Args:
        validate_args: check that every std is positive and finite (one device sync).
        kwargs: passed to `torchmetrics.Metric`.
    """

    is_differentiable = True
    higher_is_better = False
    full_state_update = False
    total: Tensor
    count: Tensor

    def __init__(self, validate_args: bool = True, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.validate_args = validate_args
        self.add_state("total", default=torch.tensor(0.0, dtype=torch.float64),
                       dist_reduce_fx="sum")
        self.add_state("count", default=torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")

    def update(self, preds: Tensor, std: Tensor, target: Tensor) -> None:
        """Accumulate one batch."""
        total, count = _nll_update(preds, std, target, validate=self.validate_args)
        self.total += total
        self.count += count

    def compute(self) -> Tensor:
        """Mean NLL per element."""
        return _mean_compute(self.total, self.count)
