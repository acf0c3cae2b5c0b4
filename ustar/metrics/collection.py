"""The regression metric collection every split and subset uses (SPEC §4)."""

from __future__ import annotations

from collections.abc import Sequence

from torch import Tensor
from torchmetrics import MetricCollection

from ustar.metrics.calibration import CalibrationError
from ustar.metrics.interval import MPIW, PICP
from ustar.metrics.nll import GaussianNLL
from ustar.metrics.regression import RMSE
from ustar.types import STATE_DIM


def coverage_key(coverage: float) -> str:
    """0.95 -> "95", 0.9 -> "90", 0.975 -> "97.5" (log keys ``picp95``, ``mpiw95``)."""
    pct = round(100.0 * coverage, 6)
    return str(int(pct)) if pct == int(pct) else f"{pct:g}"


def regression_metrics(
    prefix: str,
    probabilistic: bool,
    num_channels: int = STATE_DIM,
    channel_names: Sequence[str] | None = None,
    picp_coverages: Sequence[float] = (0.90, 0.95),
    mpiw_coverage: float = 0.95,
    calibration_levels: Sequence[float] | None = None,
    validate_args: bool = True,
) -> MetricCollection:
    """Build the metrics that share one ``update(preds=, std=, target=)``.

    Keys (after `prefix`, e.g. ``"val/"``): ``rmse`` (pooled over channels); with
    `channel_names` also ``rmse_<name>`` per channel (a dict-valued member: use
    ``collection.compute()``, not ``LightningModule.log_dict``, which needs scalars);
    with `probabilistic` also ``nll``, ``picp90``, ``picp95``, ``mpiw95`` and, when
    `calibration_levels` are given, ``calibration_error``. The default coverages are
    SPEC §4's; conf/eval holds the values the evaluation passes.

    Deterministic models call ``update(preds=mean, std=None, target=y)``: the collection
    hands each metric only the arguments its ``update`` declares, and a deterministic
    collection holds only RMSE members, so `std` is never read.

    Args:
        prefix: key prefix, e.g. ``"val/"`` or ``"test/"``.
        probabilistic: add the uncertainty metrics (models with a variance head).
        num_channels: size of the state axis (last axis).
        channel_names: names for per-channel RMSE keys; None for none.
        picp_coverages: nominal coverages of the PICP members.
        mpiw_coverage: nominal coverage of the MPIW member.
        calibration_levels: nominal levels of the calibration error; None leaves it out.
        validate_args: check std > 0 and finite in every uncertainty metric.

    Returns:
        A `MetricCollection` with compute groups off (each member keeps its own state).
    """
    metrics: dict[str, object] = {"rmse": RMSE(num_channels=num_channels)}
    if channel_names is not None:
        metrics["rmse_channels"] = RMSE(num_channels=num_channels, per_channel=True,
                                        channel_names=channel_names)
    if probabilistic:
        metrics["nll"] = GaussianNLL(validate_args=validate_args)
        for c in picp_coverages:
            metrics[f"picp{coverage_key(c)}"] = PICP(c, validate_args=validate_args)
        metrics[f"mpiw{coverage_key(mpiw_coverage)}"] = MPIW(
            mpiw_coverage, num_channels=num_channels, validate_args=validate_args)
        if calibration_levels is not None:
            metrics["calibration_error"] = CalibrationError(
                calibration_levels, validate_args=validate_args)
    return MetricCollection(metrics, prefix=prefix, compute_groups=False)  # type: ignore[arg-type]


def z_scored(mean: Tensor, std: Tensor | None, target: Tensor, state_mean: Tensor,
             state_std: Tensor) -> tuple[Tensor, Tensor | None, Tensor]:
    """Predictions and targets in state z-score units: the paper's "normalised" metrics.

    The one conversion behind every one-step metric, in training and in evaluation:
    ``(x - state_mean) / state_std`` with the training-set statistics, and the predicted
    std divided by ``state_std``. Pass the results to a `regression_metrics` collection's
    ``update(preds=, std=, target=)``.

    Shapes: mean, std, target (N, 12); state_mean, state_std (12,).
    """
    z_std = None if std is None else std / state_std
    return (mean - state_mean) / state_std, z_std, (target - state_mean) / state_std
