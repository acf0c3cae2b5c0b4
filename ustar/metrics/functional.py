"""Functional core of the ustar regression and uncertainty metrics (SPEC §4).

Every metric is split TorchMetrics-style into an ``_update`` that reduces one batch to
sums and counts, and a ``_compute`` that turns accumulated sums into the value. The
`Metric` classes in this package only add the states; the public functions here
(`rmse`, `gaussian_nll`, `picp`, `mpiw`, `calibration_error`, `coverage_curve`) are the
one-pass versions of the same formulas.

Conventions: the last axis is the channel (state) axis; every other axis is pooled.
Sums are float64 and counts int64 ("long"): float32 stops counting exactly past 2**24
elements, which windows x horizon x states reaches. Intervals are central Gaussian
intervals ``mean ± z·std`` with ``z = Φ⁻¹((1 + coverage) / 2)``; a target on the edge
counts as covered.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from statistics import NormalDist

import torch
from torch import Tensor

__all__ = [
    "calibration_error",
    "coverage_curve",
    "gaussian_nll",
    "gaussian_z",
    "mpiw",
    "nominal_levels",
    "picp",
    "rmse",
]

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


# --------------------------------------------------------------------------- checks
def gaussian_z(coverage: float) -> float:
    """Half-width, in standard deviations, of the central Gaussian interval of `coverage`.

    Args:
        coverage: nominal coverage in (0, 1), e.g. 0.95.

    Returns:
        ``Φ⁻¹((1 + coverage) / 2)`` (1.959964 for 0.95).

    Raises:
        ValueError: unless 0 < coverage < 1.
    """
    c = float(coverage)
    if not 0.0 < c < 1.0 or math.isnan(c):
        raise ValueError(
            f"coverage must lie strictly between 0 and 1 (a share, e.g. 0.95), got {coverage!r}"
        )
    return NormalDist().inv_cdf(0.5 * (1.0 + c))


def nominal_levels(start: float, stop: float, step: float) -> tuple[float, ...]:
    """Evenly spaced nominal coverage levels ``start, start+step, ..., stop`` (inclusive).

    SPEC §4 uses ``nominal_levels(0.05, 0.95, 0.05)`` (19 levels; the values live in
    conf/eval). Levels are rounded to 10 decimals so that 0.15 is 0.15, not 0.15000000000000002.

    Raises:
        ValueError: if the range is empty, the step is not positive, or a level leaves (0, 1).
    """
    if step <= 0 or stop < start:
        raise ValueError(
            f"nominal levels need step > 0 and stop >= start, got start={start}, "
            f"stop={stop}, step={step}"
        )
    n = math.floor((stop - start) / step + 1e-9) + 1
    levels = tuple(round(start + i * step, 10) for i in range(n))
    for c in levels:
        gaussian_z(c)  # validates 0 < c < 1
    return levels


def _check_same_shape(*tensors: Tensor, names: Sequence[str] = ("preds", "std", "target")) -> None:
    """Raise a ValueError naming the arguments unless all tensors share one shape."""
    shapes = [tuple(t.shape) for t in tensors]
    if any(s != shapes[0] for s in shapes):
        got = ", ".join(f"{n}={s}" for n, s in zip(names, shapes))
        raise ValueError(f"metric inputs must have the same shape (..., channels); got {got}")
    if len(shapes[0]) == 0:
        raise ValueError("metric inputs need at least one axis (the channel axis, last)")


def _check_std(std: Tensor) -> None:
    """Raise unless every predicted standard deviation is positive and finite."""
    bad = ~(torch.isfinite(std) & (std > 0))
    if bool(bad.any()):
        first = std[bad].flatten()[0].item()
        raise ValueError(
            f"std must be positive and finite; {int(bad.sum())} of {std.numel()} entries are "
            f"not (first bad value {first}). Predict log-variance and clamp (head.min_std)."
        )


# --------------------------------------------------------------------------- RMSE
def _rmse_update(preds: Tensor, target: Tensor) -> tuple[Tensor, Tensor]:
    """Per-channel sum of squared errors (float64, (C,)) and per-channel count (long, (C,))."""
    _check_same_shape(preds, target, names=("preds", "target"))
    err = preds.double() - target.double()
    channels = err.shape[-1]
    sum_sq = err.square().reshape(-1, channels).sum(dim=0)
    count = torch.full((channels,), err.numel() // max(channels, 1), dtype=torch.long,
                       device=err.device)
    return sum_sq, count


def _rmse_compute(sum_sq: Tensor, count: Tensor, per_channel: bool = False) -> Tensor:
    """Overall RMSE ``sqrt(Σ e² / N)`` pooled over all channels, or per channel ``(C,)``."""
    if per_channel:
        return (sum_sq / count).sqrt()
    return (sum_sq.sum() / count.sum()).sqrt()


def rmse(preds: Tensor, target: Tensor, per_channel: bool = False) -> Tensor:
    """Root-mean-square error of `preds` against `target`.

    Args:
        preds: predictions, shape (..., C).
        target: targets, same shape.
        per_channel: return one value per channel (last axis) instead of the pooled value.

    Returns:
        float64 scalar ``sqrt(mean over all elements of (preds - target)²)``, or (C,).
    """
    return _rmse_compute(*_rmse_update(preds, target), per_channel=per_channel)


# --------------------------------------------------------------------------- NLL
def _nll_update(preds: Tensor, std: Tensor, target: Tensor,
                validate: bool = True) -> tuple[Tensor, Tensor]:
    """Sum (float64) and count (long) of elementwise Gaussian negative log-likelihoods."""
    _check_same_shape(preds, std, target)
    if validate:
        _check_std(std)
    s = std.double()
    z = (target.double() - preds.double()) / s
    nll = _HALF_LOG_2PI + s.log() + 0.5 * z.square()
    return nll.sum(), torch.tensor(target.numel(), dtype=torch.long, device=target.device)


def _mean_compute(total: Tensor, count: Tensor) -> Tensor:
    return total / count


def gaussian_nll(preds: Tensor, std: Tensor, target: Tensor) -> Tensor:
    """Mean Gaussian negative log-likelihood per element, constant included.

    ``mean( 0.5·log(2π) + log σ + (y - μ)² / (2σ²) )`` over every element (states pooled).
    """
    return _mean_compute(*_nll_update(preds, std, target))


# --------------------------------------------------------------------------- PICP / MPIW
def _picp_update(preds: Tensor, std: Tensor, target: Tensor, z: float,
                 validate: bool = True) -> tuple[Tensor, Tensor]:
    """Number of targets inside ``preds ± z·std`` (long) and the number of targets (long)."""
    _check_same_shape(preds, std, target)
    if validate:
        _check_std(std)
    inside = (target.double() - preds.double()).abs() <= z * std.double()
    return inside.sum(), torch.tensor(target.numel(), dtype=torch.long, device=target.device)


def _ratio_compute(covered: Tensor, total: Tensor) -> Tensor:
    return covered.double() / total


def picp(preds: Tensor, std: Tensor, target: Tensor, coverage: float = 0.95) -> Tensor:
    """Prediction interval coverage probability: share of targets in ``μ ± z(coverage)·σ``."""
    return _ratio_compute(*_picp_update(preds, std, target, gaussian_z(coverage)))


def _mpiw_update(std: Tensor, z: float, validate: bool = True) -> tuple[Tensor, Tensor]:
    """Per-channel sum of widths ``2·z·σ`` (float64, (C,)) and per-channel count (long, (C,))."""
    if std.dim() == 0:
        raise ValueError("std needs at least one axis (the channel axis, last)")
    if validate:
        _check_std(std)
    channels = std.shape[-1]
    width = (2.0 * z) * std.double().reshape(-1, channels)
    count = torch.full((channels,), width.shape[0], dtype=torch.long, device=std.device)
    return width.sum(dim=0), count


def _mpiw_compute(width_sum: Tensor, count: Tensor, per_channel: bool = False) -> Tensor:
    if per_channel:
        return width_sum / count
    return width_sum.sum() / count.sum()


def mpiw(std: Tensor, coverage: float = 0.95, per_channel: bool = False) -> Tensor:
    """Mean prediction interval width ``mean(2·z(coverage)·σ)``, pooled or per channel.

    Pool channels only when they share a unit (normalised states); in physical units use
    ``per_channel=True``.
    """
    return _mpiw_compute(*_mpiw_update(std, gaussian_z(coverage)), per_channel=per_channel)


# --------------------------------------------------------------------------- calibration
def _coverage_update(preds: Tensor, std: Tensor, target: Tensor, zs: Tensor,
                     validate: bool = True) -> tuple[Tensor, Tensor]:
    """Targets covered at each nominal level (long, (L,)) and the number of targets (long).

    Args:
        preds: predicted means, shape (..., C).
        std: predicted standard deviations, same shape.
        target: targets, same shape.
        zs: (L,) half-widths ``z`` of the central intervals, one per nominal level, in
            units of `std`; or (L, C), one per level and channel (a calibrated interval).
        validate: check that `std` is positive and finite.
    """
    _check_same_shape(preds, std, target)
    if validate:
        _check_std(std)
    # |y - μ| / σ once; then one comparison per level keeps memory at O(N), not O(N·L).
    a = (target.double() - preds.double()).abs() / std.double()
    if zs.dim() == 2:
        a = a.reshape(-1, a.shape[-1])
        counts = torch.stack([(a <= z).sum() for z in zs.double().to(a.device)]).to(torch.long)
        return counts, torch.tensor(a.numel(), dtype=torch.long, device=target.device)
    a = a.flatten()
    counts = torch.stack([(a <= z).sum() for z in zs.double().tolist()]).to(torch.long)
    return counts, torch.tensor(a.numel(), dtype=torch.long, device=target.device)


def _calibration_compute(counts: Tensor, total: Tensor, levels: Tensor) -> Tensor:
    """Mean absolute gap between observed and nominal coverage over the levels."""
    observed = counts.double() / total
    return (observed - levels.to(observed)).abs().mean()


def _levels_tensor(levels: Sequence[float]) -> tuple[Tensor, Tensor]:
    if len(levels) == 0:
        raise ValueError("calibration needs at least one nominal level, got an empty list")
    zs = torch.tensor([gaussian_z(c) for c in levels], dtype=torch.float64)
    return torch.tensor([float(c) for c in levels], dtype=torch.float64), zs


def _half_widths(zs: Tensor, factors: Tensor | None, channels: int) -> Tensor:
    """Half-widths in units of the raw std: ``z_c`` (L,), or ``z_c · factors[c, j]`` (L, C)."""
    if factors is None:
        return zs
    f = torch.as_tensor(factors, dtype=torch.float64)
    if f.shape != (zs.numel(), channels):
        raise ValueError(f"factors must have shape (levels={zs.numel()}, channels={channels}), "
                         f"got {tuple(f.shape)}")
    if not bool((torch.isfinite(f) & (f > 0)).all()):
        raise ValueError("factors must be positive and finite")
    return zs[:, None] * f


def coverage_curve(preds: Tensor, std: Tensor, target: Tensor, levels: Sequence[float],
                   factors: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """Nominal and observed coverage of central Gaussian intervals (reliability diagram).

    Args:
        preds: predicted means, shape (..., C).
        std: predicted standard deviations, same shape.
        target: targets, same shape.
        levels: the L nominal coverage levels, each in (0, 1).
        factors: optional (L, C) multipliers of `std` per level and channel: the level-c
            interval of channel j is ``μ ± z_c·factors[c, j]·σ`` (a post-hoc calibration,
            `ustar.eval.calibration`); None: 1.

    Returns:
        (nominal, observed), both float64 (L,).
    """
    nominal, zs = _levels_tensor(levels)
    counts, total = _coverage_update(preds, std, target,
                                     _half_widths(zs, factors, std.shape[-1]))
    return nominal, counts.double() / total


def calibration_error(preds: Tensor, std: Tensor, target: Tensor, levels: Sequence[float],
                      factors: Tensor | None = None) -> Tensor:
    """``mean over levels c of |observed coverage(c) - c|`` for central Gaussian intervals.

    `factors` as in `coverage_curve`.
    """
    nominal, zs = _levels_tensor(levels)
    counts, total = _coverage_update(preds, std, target,
                                     _half_widths(zs, factors, std.shape[-1]))
    return _calibration_compute(counts, total, nominal)
