"""Episode-level bootstrap (issue 15 §2).

Intervals against a plain numpy reference and scipy's percentile bootstrap, pairing, seeding
and NaN episodes.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from ustar.eval.stats import (
    bootstrap_indices,
    episode_bootstrap,
    episode_statistic,
    paired_bootstrap,
)


def numpy_reference(values: np.ndarray, kind: str, resamples: int, seed: int,
                    confidence: float = 0.95) -> tuple[float, float]:
    """The textbook loop: draw n episodes with replacement, recompute, take quantiles."""
    rng = np.random.default_rng(seed)
    n = values.shape[-1]
    draws = []
    for _ in range(resamples):
        i = rng.integers(0, n, size=n)
        x = np.atleast_2d(values)[:, i]
        per_seed = np.sqrt((x**2).mean(axis=1)) if kind == "rms" else x.mean(axis=1)
        draws.append(per_seed.mean())
    a = 1 - confidence
    lo, hi = np.quantile(draws, [a / 2, 1 - a / 2])
    return float(lo), float(hi)


@pytest.mark.parametrize("kind", ["rms", "mean"])
def test_interval_matches_the_numpy_loop(kind: str) -> None:
    x = np.random.default_rng(0).gamma(2.0, 1.0, size=(3, 25))  # 3 seeds x 25 episodes
    b = episode_bootstrap(x, kind, confidence=0.95, resamples=400, seed=7)
    lo, hi = numpy_reference(x, kind, 400, 7)
    assert (b.ci_low, b.ci_high) == (pytest.approx(lo, rel=1e-12), pytest.approx(hi, rel=1e-12))
    point = np.sqrt((x**2).mean(axis=1)).mean() if kind == "rms" else x.mean()
    assert b.estimate == pytest.approx(point) and b.episodes == 25 and b.resamples == 400


def test_mean_interval_agrees_with_scipy_percentile_bootstrap() -> None:
    x = np.random.default_rng(1).normal(3.0, 1.0, size=40)
    b = episode_bootstrap(x, "mean", resamples=20000, seed=2)
    ref = stats.bootstrap((x,), np.mean, n_resamples=20000, method="percentile",
                          random_state=np.random.default_rng(5)).confidence_interval
    half = ref.high - ref.low
    assert abs(b.ci_low - ref.low) < 0.05 * half and abs(b.ci_high - ref.high) < 0.05 * half


def test_paired_bootstrap_uses_the_same_episodes() -> None:
    rng = np.random.default_rng(2)
    base = rng.uniform(1, 3, size=30)  # episode difficulty shared by both variants
    a, b = base + 0.1, base
    d = paired_bootstrap(a, b, "mean", resamples=500, seed=3)
    # a constant shift on the same episodes: no episode variance left in the difference
    assert d.estimate == pytest.approx(0.1)
    assert d.ci_low == pytest.approx(0.1) and d.ci_high == pytest.approx(0.1)
    unpaired = episode_bootstrap(a, "mean", resamples=500, seed=3)
    assert unpaired.ci_high - unpaired.ci_low > 0.1  # the level itself varies a lot
    with pytest.raises(ValueError, match="same episodes"):
        paired_bootstrap(a, b[:-1], "mean")


def test_paired_bootstrap_drops_an_episode_either_side_lost() -> None:
    # the variant diverged on the one hard episode: without pairing it would look better
    reference = np.array([5.0] + [1.0] * 9)
    variant = np.array([math.nan] + [1.0] * 9)
    for kind in ("rms", "mean"):
        d = paired_bootstrap(variant, reference, kind, resamples=300, seed=1)
        assert (d.episodes, d.estimate, d.ci_low, d.ci_high) == (9, 0.0, 0.0, 0.0)
    # across seeds too: an episode lost by one seed of the reference leaves both sides
    seeds = np.array([[1.0, 2.0, 3.0], [1.0, math.nan, 3.0]])
    d = paired_bootstrap(np.array([[2.0, 9.0, 4.0]] * 2), seeds, "mean", resamples=300)
    assert d.episodes == 2 and d.estimate == pytest.approx(1.0)
    nothing = paired_bootstrap(variant, np.full(10, math.nan), "mean")
    assert nothing.episodes == 0 and math.isnan(nothing.estimate)


def test_seeded_and_nan_episodes_left_out() -> None:
    assert np.array_equal(bootstrap_indices(10, 5, 4), bootstrap_indices(10, 5, 4))
    x = np.array([1.0, 2.0, math.nan, 4.0])
    b = episode_bootstrap(x, "mean", resamples=200, seed=0)
    assert b.estimate == pytest.approx(7 / 3)
    assert 1.0 <= b.ci_low <= b.ci_high <= 4.0


@pytest.mark.parametrize(("key", "kind"), [
    ("test/one_step_rmse", "rms"), ("test/rollout_err@5s", "rms"),
    ("test/ms_rollout_rmse@20s", "rms"), ("test/rollout_pos_euclid_rms_m", "rms"),
    ("test/rollout_pos_rmse_m", "rms"), ("test/rollout_pos_euclid_max_m", "mean"),
    ("test/picp95", "mean")])
def test_pooling_rule_per_key(key: str, kind: str) -> None:
    assert episode_statistic(key) == kind
