"""Metrics of the ustar evaluation protocol (SPEC §4): functional core plus thin `Metric`s."""

from ustar.metrics.calibration import CalibrationError
from ustar.metrics.collection import regression_metrics, z_scored
from ustar.metrics.functional import (
    calibration_error,
    coverage_curve,
    gaussian_nll,
    gaussian_z,
    mpiw,
    nominal_levels,
    picp,
    rmse,
)
from ustar.metrics.interval import MPIW, PICP
from ustar.metrics.nll import GaussianNLL
from ustar.metrics.regression import RMSE

__all__ = [
    "MPIW",
    "PICP",
    "RMSE",
    "CalibrationError",
    "GaussianNLL",
    "calibration_error",
    "coverage_curve",
    "gaussian_nll",
    "gaussian_z",
    "mpiw",
    "nominal_levels",
    "picp",
    "regression_metrics",
    "rmse",
    "z_scored",
]
