"""Metrics against independent numpy/scipy references; batching and merging are exact."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy import stats

from ustar.metrics import (
    MPIW,
    PICP,
    RMSE,
    CalibrationError,
    GaussianNLL,
    calibration_error,
    coverage_curve,
    gaussian_nll,
    gaussian_z,
    mpiw,
    nominal_levels,
    picp,
    regression_metrics,
    rmse,
)

LEVELS = nominal_levels(0.05, 0.95, 0.05)


def _data(n: int = 3000, c: int = 12, seed: int = 0, scale: float = 1.0):
    """Targets drawn from the predicted Gaussian N(mean, (scale·std)²)."""
    g = torch.Generator().manual_seed(seed)
    mean = torch.randn(n, c, generator=g, dtype=torch.float64) * 3.0
    std = torch.rand(n, c, generator=g, dtype=torch.float64) * 2.0 + 0.1
    target = mean + scale * std * torch.randn(n, c, generator=g, dtype=torch.float64)
    return mean.float(), std.float(), target.float()


def _np(*ts):
    return [t.double().numpy() for t in ts]


# --------------------------------------------------------------------------- references
def test_levels_and_z_match_scipy():
    assert len(LEVELS) == 19
    assert LEVELS[0] == 0.05 and LEVELS[-1] == 0.95 and LEVELS[2] == 0.15
    for c in (0.05, 0.5, 0.9, 0.95, 0.99):
        assert gaussian_z(c) == pytest.approx(stats.norm.ppf(0.5 + c / 2), rel=1e-12)
    for bad in (0.0, 1.0, -0.1, 95):
        with pytest.raises(ValueError, match="coverage must lie strictly between 0 and 1"):
            gaussian_z(bad)


def test_rmse_against_numpy():
    m, _, y = _data()
    mn, yn = _np(m, y)
    assert rmse(m, y).item() == pytest.approx(np.sqrt(np.mean((mn - yn) ** 2)), rel=1e-12)
    np.testing.assert_allclose(rmse(m, y, per_channel=True).numpy(),
                               np.sqrt(np.mean((mn - yn) ** 2, axis=0)), rtol=1e-12)
    # any leading axes are pooled: (B, K, C) gives the same as its (B*K, C) view
    m3, y3 = m.reshape(100, 30, 12), y.reshape(100, 30, 12)
    assert rmse(m3, y3).item() == pytest.approx(rmse(m, y).item(), rel=1e-12)


def test_nll_against_scipy_including_constant():
    m, s, y = _data()
    mn, sn, yn = _np(m, s, y)
    ref = -np.mean(stats.norm.logpdf(yn, loc=mn, scale=sn))
    assert gaussian_nll(m, s, y).item() == pytest.approx(ref, rel=1e-10)
    # a standard normal error gives 0.5·log(2π) + 0.5 in expectation
    z = torch.zeros(200_000, 1)
    e = torch.randn(200_000, 1, generator=torch.Generator().manual_seed(1))
    assert gaussian_nll(z, torch.ones_like(z), e).item() == pytest.approx(
        0.5 * np.log(2 * np.pi) + 0.5, abs=0.01)


def test_picp_mpiw_against_numpy():
    m, s, y = _data()
    mn, sn, yn = _np(m, s, y)
    for c in (0.9, 0.95):
        z = stats.norm.ppf(0.5 + c / 2)
        assert picp(m, s, y, c).item() == pytest.approx(np.mean(np.abs(yn - mn) <= z * sn),
                                                        rel=1e-12)
    z95 = stats.norm.ppf(0.975)
    assert mpiw(s, 0.95).item() == pytest.approx(np.mean(2 * z95 * sn), rel=1e-7)
    np.testing.assert_allclose(mpiw(s, 0.95, per_channel=True).numpy(),
                               np.mean(2 * z95 * sn, axis=0), rtol=1e-7)


def test_calibration_against_numpy():
    m, s, y = _data(scale=1.7)
    mn, sn, yn = _np(m, s, y)
    # independent route: a target is inside the c-interval iff its two-sided p-level <= c
    level = 2 * stats.norm.cdf(np.abs(yn - mn) / sn) - 1
    observed = np.array([np.mean(level <= c) for c in LEVELS])
    nominal, obs = coverage_curve(m, s, y, LEVELS)
    np.testing.assert_allclose(nominal.numpy(), LEVELS)
    np.testing.assert_allclose(obs.numpy(), observed, atol=1.0 / yn.size)  # ties at an edge
    assert calibration_error(m, s, y, LEVELS).item() == pytest.approx(
        np.mean(np.abs(observed - np.array(LEVELS))), abs=1.0 / yn.size)


def test_calibrated_data_gives_nominal_coverage_and_near_zero_error():
    m, s, y = _data(n=20_000, seed=3)
    n = y.numel()
    tol = 4 * np.sqrt(0.95 * 0.05 / n)  # four binomial standard errors
    assert picp(m, s, y, 0.95).item() == pytest.approx(0.95, abs=tol)
    assert picp(m, s, y, 0.90).item() == pytest.approx(0.90, abs=4 * np.sqrt(0.09 / n))
    assert calibration_error(m, s, y, LEVELS).item() < 0.005


def test_over_wide_intervals_give_picp_one_and_positive_error():
    m, s, y = _data(scale=0.05)  # intervals 20x wider than the errors
    assert picp(m, s, y, 0.95).item() == 1.0
    err = calibration_error(m, s, y, LEVELS).item()
    # errors ~ N(0, (0.05 σ)²): level c observes 2Φ(z_c / 0.05) - 1 (≈ 1 except at the
    # lowest levels), so the error is close to mean(1 - c) = 0.5 and positive
    c = np.array(LEVELS)
    expected = np.mean(2 * stats.norm.cdf(stats.norm.ppf(0.5 + c / 2) / 0.05) - 1 - c)
    assert err == pytest.approx(expected, abs=0.005)
    assert err > 0.45
    over = calibration_error(*_data(scale=0.7), LEVELS).item()
    assert 0.02 < over < err


# --------------------------------------------------------------------------- Metric classes
def _classes():
    return {
        "rmse": (lambda: RMSE(), lambda m, s, y: dict(preds=m, target=y)),
        "rmse_pc": (lambda: RMSE(per_channel=True), lambda m, s, y: dict(preds=m, target=y)),
        "nll": (lambda: GaussianNLL(), lambda m, s, y: dict(preds=m, std=s, target=y)),
        "picp": (lambda: PICP(0.9), lambda m, s, y: dict(preds=m, std=s, target=y)),
        "mpiw": (lambda: MPIW(0.95, per_channel=True), lambda m, s, y: dict(std=s)),
        "cal": (lambda: CalibrationError(LEVELS), lambda m, s, y: dict(preds=m, std=s, target=y)),
    }


@pytest.mark.parametrize("name", sorted(_classes()))
def test_chunked_and_merged_equal_one_pass(name):
    make, args = _classes()[name]
    m, s, y = _data(n=1001, scale=1.3)
    one = make()
    one.update(**args(m, s, y))
    ref = one.compute()
    chunked = make()
    for lo, hi in ((0, 1), (1, 257), (257, 600), (600, 1001)):  # uneven batches
        chunked.update(**args(m[lo:hi], s[lo:hi], y[lo:hi]))
    torch.testing.assert_close(chunked.compute(), ref, rtol=1e-12, atol=0)
    a, b = make(), make()
    a.update(**args(m[:400], s[:400], y[:400]))
    b.update(**args(m[400:], s[400:], y[400:]))
    a.merge_state(b)
    torch.testing.assert_close(a.compute(), ref, rtol=1e-12, atol=0)
    assert not one.full_state_update


def test_states_are_float64_sums_and_long_counters():
    for metric in (RMSE(), GaussianNLL(), PICP(), MPIW(), CalibrationError(LEVELS)):
        for name, reduce_fx in metric._reductions.items():
            state = getattr(metric, name)
            assert state.dtype in (torch.float64, torch.long), (metric, name)
            assert reduce_fx is not None and reduce_fx.__name__ == "dim_zero_sum"


def test_calibration_metric_curve_matches_functional():
    m, s, y = _data(scale=1.2)
    metric = CalibrationError(LEVELS)
    metric.update(m[:500], s[:500], y[:500])
    metric.update(m[500:], s[500:], y[500:])
    nominal, obs = metric.coverage_curve()
    np.testing.assert_allclose(nominal.numpy(), LEVELS)
    torch.testing.assert_close(obs, coverage_curve(m, s, y, LEVELS)[1])
    torch.testing.assert_close(metric.compute(), calibration_error(m, s, y, LEVELS))


def test_collection_keys_and_values():
    m, s, y = _data()
    names = [f"x{i}" for i in range(12)]
    col = regression_metrics("test/", probabilistic=True, channel_names=names,
                             calibration_levels=LEVELS)
    col.update(preds=m[:700], std=s[:700], target=y[:700])
    col.update(preds=m[700:], std=s[700:], target=y[700:])
    out = col.compute()
    expected = {"rmse", "nll", "picp90", "picp95", "mpiw95", "calibration_error",
                *(f"rmse_{n}" for n in names)}
    assert set(out) == {f"test/{k}" for k in expected}
    assert out["test/rmse"].item() == pytest.approx(rmse(m, y).item(), rel=1e-12)
    assert out["test/rmse_x3"].item() == pytest.approx(rmse(m, y, True)[3].item(), rel=1e-12)
    assert out["test/nll"].item() == pytest.approx(gaussian_nll(m, s, y).item(), rel=1e-12)
    assert out["test/picp95"].item() == pytest.approx(picp(m, s, y).item(), rel=1e-12)
    assert out["test/mpiw95"].item() == pytest.approx(mpiw(s).item(), rel=1e-12)
    det = regression_metrics("val/", probabilistic=False)
    det.update(preds=m, std=None, target=y)  # deterministic models pass std=None
    assert set(det.compute()) == {"val/rmse"}
    # without channel_names every member is a scalar, as LightningModule.log_dict needs
    assert all(v.dim() == 0 for v in regression_metrics("v/", True).forward(
        preds=m, std=s, target=y).values())


def test_bad_inputs_raise_clear_errors():
    m, s, y = _data(n=10)
    with pytest.raises(ValueError, match=r"same shape.*preds=\(10, 12\).*target=\(10, 11\)"):
        rmse(m, y[:, :11])
    with pytest.raises(ValueError, match="std must be positive and finite"):
        picp(m, s.neg(), y)
    with pytest.raises(ValueError, match="expects 12 channels"):
        RMSE().update(m[:, :6], y[:, :6])
    with pytest.raises(ValueError, match="one name per channel"):
        RMSE(per_channel=True, channel_names=["u"])


@pytest.mark.parametrize("name", sorted(_classes()))
def test_process_sync_equals_one_pass(name):
    """A simulated two-process all-gather + sum reduction gives the one-pass value."""
    make, args = _classes()[name]
    m, s, y = _data(n=500, scale=0.8)
    one = make()
    one.update(**args(m, s, y))
    a, b = make(), make()
    a.update(**args(m[:123], s[:123], y[:123]))
    b.update(**args(m[123:], s[123:], y[123:]))
    state_names = list(a._reductions)  # the order _sync_dist gathers them in
    other = iter([getattr(b, k).clone() for k in state_names])

    def gather(tensor, group=None):  # what rank 0 receives: its own state and rank 1's
        return [tensor, next(other)]

    a._sync_dist(dist_sync_fn=gather)  # the gather + dist_reduce_fx step of Metric.sync
    torch.testing.assert_close(a.compute(), one.compute(), rtol=1e-12, atol=0)
