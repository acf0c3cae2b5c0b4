"""Calibration error and coverage curve of central Gaussian intervals (SPEC §4)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric

from ustar.metrics.functional import _calibration_compute, _coverage_update, _levels_tensor


class CalibrationError(Metric):
    """``mean over nominal levels c of |observed coverage(c) - c|`` (0 is ideal).

    For each nominal level ``c`` the central interval ``mean ± Φ⁻¹((1+c)/2)·std`` is
    checked, and a (L,) long counter keeps how many targets fell inside. SPEC §4 uses the
    19 levels 0.05, 0.10, ..., 0.95 (see `ustar.metrics.functional.nominal_levels`).
    `coverage_curve()` gives the (nominal, observed) pair for the reliability diagram.

    Args:
        levels: nominal coverage levels, each in (0, 1).
        validate_args: check that every std is positive and finite.
        kwargs: passed to `torchmetrics.Metric`.
    """

    is_differentiable = False
    higher_is_better = False
    full_state_update = False
    covered: Tensor
    total: Tensor
    nominal: Tensor
    zs: Tensor

    def __init__(self, levels: Sequence[float], validate_args: bool = True,
                 **kwargs: Any) -> None:
        super().__init__(**kwargs)
        nominal, zs = _levels_tensor(levels)
        self.levels = tuple(float(c) for c in levels)
        self.validate_args = validate_args
        self.register_buffer("nominal", nominal, persistent=False)
        self.register_buffer("zs", zs, persistent=False)
        self.add_state("covered", default=torch.zeros(len(self.levels), dtype=torch.long),
                       dist_reduce_fx="sum")
        self.add_state("total", default=torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")

    def update(self, preds: Tensor, std: Tensor, target: Tensor) -> None:
        """Accumulate one batch."""
        covered, n = _coverage_update(preds, std, target, self.zs, validate=self.validate_args)
        self.covered += covered.to(self.covered.device)
        self.total += n

    def compute(self) -> Tensor:
        """Calibration error (float64 scalar)."""
        return _calibration_compute(self.covered, self.total, self.nominal)

    def coverage_curve(self) -> tuple[Tensor, Tensor]:
        """(nominal, observed) coverage, float64 (L,), from the accumulated state."""
        return self.nominal.clone(), self.covered.double() / self.total
