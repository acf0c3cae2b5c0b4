"""Finite differences, maneuver score and segments, seed statistics (SPEC §4)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy import stats

from ustar.eval.maneuver import maneuver_score, segment_totals, segments
from ustar.eval.stats import (
    best_variant_per_seed,
    clear_minimum,
    paired_differences,
    seed_summary,
    spearman,
    summarize_table,
)
from ustar.metrics.derivatives import finite_difference, state_derivatives, unwrap
from ustar.types import PSI_INDEX, STATE_DIM

DT = 0.02


# --------------------------------------------------------------------------- derivatives
def test_quadratic_is_exact_inside_and_first_order_at_ends():
    t = np.arange(0, 1.0 + DT / 2, DT)
    x = 3.0 * t**2 - t + 2.0  # x' = 6t - 1, x'' = 6
    d = finite_difference(x, DT)
    # central differences are exact for a quadratic
    np.testing.assert_allclose(d[1:-1], 6 * t[1:-1] - 1, atol=1e-10)
    # one-sided ends: (x1 - x0)/dt = x'(t0) + x'' dt / 2, and symmetric at the far end
    assert d[0] == pytest.approx(6 * t[0] - 1 + 3 * DT, abs=1e-10)
    assert d[-1] == pytest.approx(6 * t[-1] - 1 - 3 * DT, abs=1e-10)


def test_sine_converges_at_second_order_inside_first_order_at_ends():
    def errors(dt):
        t = np.arange(0, 2.0 + dt / 2, dt)
        e = np.abs(finite_difference(np.sin(3 * t), dt) - 3 * np.cos(3 * t))
        return e[1:-1].max(), max(e[0], e[-1])

    (i1, e1), (i2, e2) = errors(0.02), errors(0.01)
    assert i1 / i2 == pytest.approx(4.0, rel=0.05)
    assert e1 / e2 == pytest.approx(2.0, rel=0.05)
    assert i1 < 2e-3 and e1 < 0.1


def test_torch_matches_numpy_along_any_axis():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(4, 30, 12))
    for axis in (0, 1, -2):
        ref = finite_difference(x, DT, axis=axis)
        got = finite_difference(torch.from_numpy(x), DT, axis=axis)
        assert isinstance(got, torch.Tensor)
        np.testing.assert_allclose(got.numpy(), ref, rtol=1e-12)


def test_torch_operator_is_differentiable_and_accepts_numpy_scalars():
    x = torch.randn(3, 9, 12, requires_grad=True)
    d = finite_difference(x, np.float32(DT), axis=1)  # a numpy scalar dt is fine
    d.square().sum().backward()
    assert x.grad is not None and torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0
    two = finite_difference(torch.tensor([[0.0], [1.0]]), DT)  # 2 samples: both one-sided
    torch.testing.assert_close(two, torch.full((2, 1), 1 / DT))


def test_psi_across_the_branch_cut():
    t = np.arange(0, 2.0 + DT / 2, DT)
    rate = 0.8  # rad/s yaw rate, heading sweeps through ±π
    true_psi = 2.6 + rate * t
    wrapped = np.angle(np.exp(1j * true_psi))  # in (-π, π]
    assert np.abs(np.diff(wrapped)).max() > 6  # there is a jump
    states = np.zeros((t.size, STATE_DIM))
    states[:, PSI_INDEX] = wrapped
    states[:, 0] = np.sin(t)
    for arr in (states, torch.from_numpy(states)):
        d = state_derivatives(arr, DT, axis=0)
        d = d.numpy() if isinstance(d, torch.Tensor) else d
        np.testing.assert_allclose(d[:, PSI_INDEX], rate, atol=1e-9)  # ends included
        np.testing.assert_allclose(d[:, 0], finite_difference(np.sin(t), DT))
    # batched (B, T, 12) with the time axis 1
    batch = np.stack([states, states])
    np.testing.assert_allclose(state_derivatives(batch, DT, axis=1)[:, :, PSI_INDEX], rate,
                               atol=1e-9)
    # torch unwrap equals numpy's
    np.testing.assert_allclose(unwrap(torch.from_numpy(wrapped)).numpy(), np.unwrap(wrapped))


def test_derivative_bad_input():
    with pytest.raises(ValueError, match="at least 2 samples"):
        finite_difference(np.zeros(1), DT)
    with pytest.raises(ValueError, match="positive finite sample time"):
        finite_difference(np.zeros(5), 0.0)
    with pytest.raises(ValueError, match="must not be the channel"):
        state_derivatives(np.zeros((5, 12)), DT, axis=1)


# --------------------------------------------------------------------------- maneuver score
def test_maneuver_score_values():
    t = np.arange(0, 1.0, DT)
    states = np.zeros((t.size, STATE_DIM))
    states[:, 0] = 30.0 + 2.0 * t  # du/dt = 2 m/s²
    states[:, 4] = 0.3  # q = 0.3 rad/s
    score = maneuver_score(states, DT, rate_scale_radps=0.5, accel_scale_mps2=4.0,
                           rate_weight=0.25)
    expected = np.tanh(0.25 * 0.3 / 0.5 + 0.75 * 2.0 / 4.0)
    np.testing.assert_allclose(score, expected, rtol=1e-9)
    assert np.all((score >= 0) & (score <= 1))
    calm = maneuver_score(np.zeros((10, 12)), DT, rate_scale_radps=0.5, accel_scale_mps2=4.0,
                          rate_weight=0.5)
    assert np.all(calm == 0)
    with pytest.raises(ValueError, match="rate_scale_radps must be positive"):
        maneuver_score(states, DT, rate_scale_radps=0, accel_scale_mps2=1, rate_weight=0.5)


# --------------------------------------------------------------------------- segments
def _score_with_runs(n, runs):
    score = np.zeros(n)
    for a, b in runs:
        score[a:b] = 1.0
    return score, np.arange(n) * DT


def test_segments_merge_gaps_and_drop_short_ones():
    # post-warm-start score is 1 on 40 % of samples -> the 75th percentile is 1
    warm = 50
    runs = [(60, 80),        # 20 samples, followed by a 0.10 s gap (4 missing samples)
            (84, 100),       # -> merged with the run before into (60, 100)
            (110, 120),      # 0.20 s gap: kept apart; 10 samples = 0.18 s < 0.20: dropped
            (130, 141),      # 11 samples = exactly 0.20 s: kept
            (146, 160),      # 0.12 s gap after (130,141): kept apart, 0.26 s: kept
            (20, 45)]        # inside the warm start: ignored
    score, t = _score_with_runs(250, runs)
    segs = segments(score, t, warm_start_samples=warm)
    assert segs == [(60, 100), (130, 141), (146, 160)]
    totals = segment_totals(segs, t)
    assert totals["segments"] == 3 and totals["samples"] == 40 + 11 + 14
    assert totals["seconds"] == pytest.approx((39 + 10 + 13) * DT)
    # a gap of 5 missing samples (0.12 s) is not merged
    score, t = _score_with_runs(250, [(60, 80), (85, 100), *[(150 + 2 * i, 151 + 2 * i)
                                                             for i in range(30)]])
    assert segments(score, t, warm)[:2] == [(60, 80), (85, 100)]


def test_segments_threshold_is_the_post_warm_start_quantile():
    rng = np.random.default_rng(4)
    score = rng.random(500)
    t = np.arange(500) * DT
    segs = segments(score, t, warm_start_samples=50, merge_gap_s=0.0, min_duration_s=0.0)
    thr = np.quantile(score[50:], 0.75)
    selected = np.zeros(500, bool)
    for a, b in segs:
        selected[a:b] = True
    np.testing.assert_array_equal(selected[50:], score[50:] >= thr)
    assert not selected[:50].any()


def test_segments_bad_input():
    with pytest.raises(ValueError, match="warm_start_samples=10"):
        segments(np.zeros(10), np.arange(10) * DT, warm_start_samples=10)
    with pytest.raises(ValueError, match="strictly increasing"):
        segments(np.zeros(10), np.zeros(10), warm_start_samples=0)


# --------------------------------------------------------------------------- statistics
def test_seed_summary_matches_scipy():
    x = [0.0055, 0.00561, 0.00549, 0.00552, 0.00547]
    s = seed_summary(x)
    low, high = stats.t.interval(0.95, df=4, loc=np.mean(x), scale=stats.sem(x))
    assert s.n == 5 and s.mean == pytest.approx(np.mean(x))
    assert s.sd == pytest.approx(np.std(x, ddof=1))
    assert (s.ci_low, s.ci_high) == pytest.approx((low, high), rel=1e-12)
    assert s.half_width == pytest.approx(stats.t.ppf(0.975, 4) * s.sd / math.sqrt(5))
    with pytest.raises(ValueError, match="at least 2 seeds"):
        seed_summary([1.0])
    with pytest.raises(ValueError, match="must be finite"):
        seed_summary([1.0, math.nan])


def test_paired_differences_match_scipy_paired_t():
    seeds = [42, 142, 242, 342, 442]
    rng = np.random.default_rng(1)
    e5 = rng.normal(0.0055, 1e-4, 5)
    e2 = e5 + rng.normal(3e-5, 2e-5, 5)
    table = {"E5": dict(zip(seeds, e5)), "E2": dict(zip(seeds, e2)),
             "E3": {42: 1.0, 142: 2.0, 242: 4.0}}  # missing seeds: paired on the common 3
    diffs = paired_differences(table, reference="E5")
    assert set(diffs) == {"E2", "E3"}
    d = e2 - e5
    ref = stats.ttest_rel(e2, e5).confidence_interval(0.95)
    assert (diffs["E2"].ci_low, diffs["E2"].ci_high) == pytest.approx((ref.low, ref.high),
                                                                        rel=1e-9)
    assert diffs["E2"].mean == pytest.approx(d.mean())
    assert diffs["E3"].n == 3
    assert diffs["E3"].mean == pytest.approx(np.mean([1.0, 2.0, 4.0] - e5[:3]))
    with pytest.raises(KeyError, match="reference variant 'E9'"):
        paired_differences(table, reference="E9")
    summary = summarize_table(table)
    assert summary["E2"].mean == pytest.approx(e2.mean())


def test_best_variant_per_seed():
    table = {"E2": {1: 0.3, 2: 0.1, 3: math.nan}, "E5": {1: 0.2, 2: 0.2, 3: 0.5},
             "E8": {1: 0.2, 2: 0.4}}
    assert best_variant_per_seed(table) == {1: "E5", 2: "E2", 3: "E5"}
    assert best_variant_per_seed(table, lower_is_better=False) == {1: "E2", 2: "E8", 3: "E5"}


def test_clear_minimum_needs_the_margin_over_the_runner_up():
    assert clear_minimum([1.0, 0.96, 2.0], 0.03) == 1  # 4 % below 1.0
    assert clear_minimum([1.0, 0.98, 2.0], 0.03) is None  # only 2 % below
    assert clear_minimum([1.0, 0.97, 2.0], 0.03) == 1  # exactly at the margin counts
    assert clear_minimum([0.5, 0.5], 0.0) is None  # a tie is no clear minimum
    assert clear_minimum([0.0, 0.0, 1.0], 0.03) is None
    assert clear_minimum([0.0, 0.5], 0.03) == 0
    assert clear_minimum([np.nan, 3.0, 1.0, np.inf], 0.03) == 2  # non-finite never compete
    assert clear_minimum([np.nan, 1.0], 0.03) is None  # nothing to compare against
    with pytest.raises(ValueError, match="margin"):
        clear_minimum([1.0, 2.0], 1.5)


def test_spearman():
    rng = np.random.default_rng(2)
    x = rng.normal(size=200)
    y = x**3 + rng.normal(scale=0.5, size=200)
    rho, p = spearman(x, y)
    ref = stats.spearmanr(x, y)
    assert (rho, p) == pytest.approx((ref.statistic, ref.pvalue))
    assert spearman(x, np.exp(x))[0] == pytest.approx(1.0)  # monotone -> 1
    assert math.isnan(spearman(x, np.ones(200))[0])
    x[0] = math.nan
    assert spearman(x, y)[0] == pytest.approx(stats.spearmanr(x[1:], y[1:]).statistic)
