"""Training losses (SPEC §3, §3.1). Errors are divided by per-state scales first.

Horizontal position errors are taken in the heading frame of the window's current sample
(ahead, right), like the increments the scales were fitted on, so no loss depends on which
way the aircraft points (SPEC §2). The exception is ``nll``: the variance head gives one std
per NED axis, so it scores NED errors against NED stds (the heading-frame scale only sets
the units of its log-std term).

- one-step terms (``mse``, ``nll``) use the one-step increment scale ``delta_std``: every
  state's next-step error then counts alike, whatever its range;
- the ``rollout`` term divides the error at step j by ``j * delta_std`` (the first-order
  spread of j-step motion), so every state and every step of the rollout counts comparably;
- ``deriv`` (derivative consistency) compares the finite-difference time derivative of the
  predicted sequence [x_k, x^_{k+1}, ..., x^_{k+K}] with that of the clean sequence, using
  the evaluation's operator, in units of ``delta_std / dt``;
- ``prior_deviation`` (``model.prior_penalty``, residual variants) pulls the hybrid's
  derivative toward the physics prior's, in the same derivative units.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from ustar.frames import heading_error
from ustar.metrics.derivatives import finite_difference

TERMS = ("mse", "rollout", "nll", "deriv")


def mse(pred: Tensor, target: Tensor, scale: Tensor, current: Tensor | None = None) -> Tensor:
    """Mean squared scaled error (heading-frame position error when `current` is given).

    Shapes: pred, target (B, ..., 12); scale (..., 12) broadcastable; current (B, 12).
    """
    err = pred - target if current is None else heading_error(pred, target, current)
    return ((err / scale) ** 2).mean()


def gaussian_nll(mean: Tensor, std: Tensor, target: Tensor, scale: Tensor) -> Tensor:
    """Gaussian negative log-likelihood per element, in scaled units (incl. 0.5 log 2 pi)."""
    z = (target - mean) / std
    log_std = torch.log(std / scale)
    return (0.5 * z**2 + log_std + 0.5 * math.log(2 * math.pi)).mean()


def derivative_consistency(current: Tensor, pred: Tensor, target: Tensor, dt: float,
                           scale: Tensor) -> Tensor:
    """MSE between finite-difference derivatives of predicted and clean sequences.

    Shapes: current (B, 12) the clean x_k; pred, target (B, K, 12) with K >= 2.
    """
    seq_pred = torch.cat([current[:, None], pred], dim=1)
    seq_true = torch.cat([current[:, None], target], dim=1)
    d_pred = finite_difference(seq_pred, dt, axis=1)
    d_true = finite_difference(seq_true, dt, axis=1)
    return mse(d_pred, d_true, scale / dt, current)


def prior_deviation(physics: Tensor, residual: Tensor, physics_raw: Tensor,
                    scale: Tensor) -> Tensor:
    """Mean squared deviation of the hybrid's derivative from the bare prior's.

    The hybrid's drift is lambda F + g r and the prior's F, so the deviation is
    (lambda - 1) F + g r, in the residual head's units ``delta_std / dt``: a ridge penalty
    that pulls the learned correction toward the physics prior.

    Shapes: physics (lambda F), residual (g r), physics_raw (F): (B, K, 6); scale (6,).
    """
    return (((physics + residual - physics_raw) / scale) ** 2).mean()


def weighted(mean: Tensor, std: Tensor | None, current: Tensor, future: Tensor,
             weights: dict[str, float], delta_std: Tensor, dt: float) -> dict[str, Tensor]:
    """Every term with a non-zero weight, and their weighted sum ``total``.

    Shapes: mean, std (B, K, 12) predicted over K steps; current (B, 12); future (B, K, 12).
    """
    unknown = set(weights) - set(TERMS)
    if unknown:
        raise ValueError(f"unknown loss terms {sorted(unknown)}; known: {TERMS}")
    terms: dict[str, Tensor] = {}
    if weights.get("mse", 0.0):
        terms["mse"] = mse(mean[:, 0], future[:, 0], delta_std, current)
    if weights.get("rollout", 0.0):
        steps = torch.arange(1, mean.shape[1] + 1, device=mean.device, dtype=mean.dtype)
        terms["rollout"] = mse(mean, future[:, : mean.shape[1]],
                               steps[:, None] * delta_std, current)
    if weights.get("nll", 0.0):
        if std is None:
            raise ValueError("loss term 'nll' needs a model with a variance head "
                             "(model.net.uncertainty)")
        terms["nll"] = gaussian_nll(mean[:, 0], std[:, 0], future[:, 0], delta_std)
    if weights.get("deriv", 0.0):  # StageSchedule holds such stages to horizon >= 2
        terms["deriv"] = derivative_consistency(current, mean, future[:, : mean.shape[1]],
                                                dt, delta_std)
    if not terms:
        raise ValueError(f"no loss term has a non-zero weight in {weights}")
    terms["total"] = sum(weights[k] * v for k, v in terms.items())  # type: ignore[assignment]
    return terms
