"""Seed statistics of SPEC §4 and the episode-level bootstrap over test episodes.

The seed statistics are means, SD, Student t intervals and paired differences.

A "table" here is ``{variant: {seed: value}}`` for one metric. Intervals are two-sided
Student t intervals with n - 1 degrees of freedom: ``mean ± t_{1-α/2, n-1} · SD / √n``,
SD with denominator n - 1. Paired differences are ``variant - reference`` on the seeds
both have (the paper's "E2 minus E5").

The episode bootstrap (`episode_bootstrap`, `paired_bootstrap`) resamples test episodes
with replacement, holding the training seeds fixed: its interval covers the test-set
sampling variance of a metric (which episodes were drawn), not the training-seed variance
of the t intervals. A metric is recomputed from per-episode values on each resample:
RMS-type metrics as the root of the mean of the squared per-episode values, others as
their mean (`episode_statistic`); a variant with several seeds contributes the mean of its
seeds' statistics. The same resampled episode indices serve every variant, so differences
are paired on the same episodes. Intervals are percentile intervals.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats

__all__ = [
    "BootstrapSummary",
    "SeedSummary",
    "best_variant_per_seed",
    "bootstrap_indices",
    "clear_minimum",
    "episode_bootstrap",
    "episode_statistic",
    "paired_bootstrap",
    "paired_differences",
    "seed_summary",
    "spearman",
    "summarize_table",
]

Table = Mapping[str, Mapping[int, float]]


@dataclass(frozen=True)
class SeedSummary:
    """Mean, SD (n-1), and the two-sided Student t interval of values over seeds."""

    n: int
    mean: float
    sd: float
    ci_low: float
    ci_high: float
    confidence: float

    @property
    def half_width(self) -> float:
        """Half the interval width, ``t · SD / √n``."""
        return 0.5 * (self.ci_high - self.ci_low)

    def as_dict(self) -> dict[str, float]:
        """Plain dict (for CSV/JSON rows)."""
        return {k: float(v) for k, v in asdict(self).items()}


def seed_summary(values: Sequence[float], confidence: float = 0.95) -> SeedSummary:
    """Summarise one metric over seeds.

    Args:
        values: one finite value per seed (at least 2).
        confidence: interval level in (0, 1) (SPEC §4: 0.95).

    Returns:
        `SeedSummary` with the t interval on n - 1 degrees of freedom.

    Raises:
        ValueError: for fewer than 2 values, non-finite values or a bad confidence.
    """
    x = np.asarray(values, dtype=np.float64).ravel()
    if x.size < 2:
        raise ValueError(f"a t interval needs at least 2 seeds, got {x.size} value(s): {list(x)}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"seed values must be finite (a diverged run?), got {list(x)}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    n = int(x.size)
    mean = float(x.mean())
    sd = float(x.std(ddof=1))
    half = float(stats.t.ppf(0.5 + confidence / 2, df=n - 1)) * sd / math.sqrt(n)
    return SeedSummary(n=n, mean=mean, sd=sd, ci_low=mean - half, ci_high=mean + half,
                       confidence=float(confidence))


def summarize_table(table: Table, confidence: float = 0.95) -> dict[str, SeedSummary]:
    """`seed_summary` of every variant of ``{variant: {seed: value}}``."""
    return {v: seed_summary(list(per_seed.values()), confidence) for v, per_seed in table.items()}


def paired_differences(table: Table, reference: str,
                       confidence: float = 0.95) -> dict[str, SeedSummary]:
    """Paired differences ``variant - reference`` over the seeds both have.

    Args:
        table: ``{variant: {seed: value}}``.
        reference: the variant subtracted (SPEC §4: E5); it is left out of the result.
        confidence: interval level.

    Returns:
        ``{variant: SeedSummary of the per-seed differences}`` (a paired t interval).

    Raises:
        KeyError: if `reference` is not in the table.
        ValueError: if a variant shares fewer than 2 seeds with the reference.
    """
    if reference not in table:
        raise KeyError(f"reference variant {reference!r} not in the table (have {sorted(table)})")
    ref = table[reference]
    out = {}
    for variant, per_seed in table.items():
        if variant == reference:
            continue
        seeds = sorted(set(per_seed) & set(ref))
        if len(seeds) < 2:
            raise ValueError(
                f"variant {variant!r} shares {len(seeds)} seed(s) with {reference!r} "
                f"(seeds {sorted(per_seed)} vs {sorted(ref)}); a paired interval needs 2"
            )
        out[variant] = seed_summary([per_seed[s] - ref[s] for s in seeds], confidence)
    return out


def best_variant_per_seed(table: Table, lower_is_better: bool = True) -> dict[int, str]:
    """The best variant at each seed (ties go to the first variant in sorted order).

    Non-finite values (a diverged run) never win; a seed where every value is non-finite
    is left out.
    """
    seeds = sorted({s for per_seed in table.values() for s in per_seed})
    sign = 1.0 if lower_is_better else -1.0
    best: dict[int, str] = {}
    for seed in seeds:
        candidates = [(sign * float(table[v][seed]), v) for v in sorted(table)
                      if seed in table[v] and math.isfinite(float(table[v][seed]))]
        if candidates:
            best[seed] = min(candidates, key=lambda c: c[0])[1]
    return best


def clear_minimum(values: Sequence[float] | np.ndarray, margin: float) -> int | None:
    """Index of the smallest finite value if it lies at least `margin` below the second, else None.

    `margin` is a fraction (Fig. 12's stars: "minima at least 3 % below the second-lowest
    value"). Fewer than two finite values have no clear minimum.
    """
    if not 0.0 <= margin < 1.0:
        raise ValueError(f"margin must be a fraction in [0, 1), got {margin}")
    a = np.asarray(values, dtype=float)
    finite = np.flatnonzero(np.isfinite(a))
    if finite.size < 2:
        return None
    order = finite[np.argsort(a[finite], kind="stable")]
    lowest, second = a[order[0]], a[order[1]]
    # strictly lowest, so a tie is never starred (also with margin 0 or non-positive values)
    clear = lowest < second and lowest <= (1.0 - margin) * second
    return int(order[0]) if clear else None


def spearman(x: Sequence[float] | np.ndarray,
             y: Sequence[float] | np.ndarray) -> tuple[float, float]:
    """Spearman rank correlation and its two-sided p-value (`scipy.stats.spearmanr`).

    Pairs with a non-finite member are dropped. A constant input has no defined
    correlation: (nan, nan) is returned instead of scipy's warning.

    Raises:
        ValueError: if x and y differ in length or fewer than 3 finite pairs remain.
    """
    a = np.asarray(x, dtype=np.float64).ravel()
    b = np.asarray(y, dtype=np.float64).ravel()
    if a.shape != b.shape:
        raise ValueError(f"spearman needs equal lengths, got {a.size} and {b.size}")
    keep = np.isfinite(a) & np.isfinite(b)
    a, b = a[keep], b[keep]
    if a.size < 3:
        raise ValueError(f"spearman needs at least 3 finite pairs, got {a.size}")
    if np.all(a == a[0]) or np.all(b == b[0]):
        return math.nan, math.nan
    res = stats.spearmanr(a, b)
    return float(res.statistic), float(res.pvalue)


# --------------------------------------------------------------------- episode bootstrap
@dataclass(frozen=True)
class BootstrapSummary:
    """A statistic over test episodes, its percentile bootstrap interval, and what it rests on.

    It rests on `episodes` resampled (those with a value in every run) `resamples` times.
    """

    episodes: int
    estimate: float
    ci_low: float
    ci_high: float
    confidence: float
    resamples: int


def episode_statistic(metric: str) -> str:
    """How per-episode values of `metric` pool into the subset's value: "rms" or "mean".

    "rms" for root-mean-square errors (``..rmse..``, ``.._rms_..``, ``rollout_err@..``: the
    root of the mean of squares), else "mean" (coverage, per-episode maxima).
    """
    name = metric.rsplit("/", 1)[-1]
    return "rms" if ("rmse" in name or "_rms_" in name or "err@" in name) else "mean"


def bootstrap_indices(n: int, resamples: int, seed: int) -> np.ndarray:
    """(resamples, n) episode indices drawn with replacement (seeded: same seed, same draws)."""
    if n < 1 or resamples < 1:
        raise ValueError(f"a bootstrap needs >= 1 episode and resample, got {n}, {resamples}")
    return np.random.default_rng(int(seed)).integers(0, n, size=(int(resamples), n))


def _pooled(values: np.ndarray, idx: np.ndarray | None, kind: str) -> np.ndarray:
    """The statistic of (seeds, episodes) values on resamples `idx`, averaged over seeds.

    `idx` is (B, n) (None: the sample itself); the result is (B,) or ().
    """
    x = values if idx is None else values[:, idx]  # (S, n) or (S, B, n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a resample of NaN episodes only
        per_seed = np.sqrt(np.nanmean(x**2, axis=-1)) if kind == "rms" \
            else np.nanmean(x, axis=-1)
    return per_seed.mean(axis=0)


def _interval(estimate: float, draws: np.ndarray, n: int, confidence: float,
              resamples: int) -> BootstrapSummary:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    alpha = 1.0 - confidence
    finite = draws[np.isfinite(draws)]
    lo, hi = (np.quantile(finite, [alpha / 2, 1 - alpha / 2]) if finite.size
              else (math.nan, math.nan))
    return BootstrapSummary(n, float(estimate), float(lo), float(hi), float(confidence),
                            int(resamples))


def _as_seeds(values: Sequence[Sequence[float]] | np.ndarray) -> np.ndarray:
    x = np.asarray(values, dtype=np.float64)
    return x[None] if x.ndim == 1 else x


def episode_bootstrap(values: Sequence[Sequence[float]] | np.ndarray, kind: str,
                      confidence: float = 0.95, resamples: int = 2000,
                      seed: int = 0) -> BootstrapSummary:
    """Percentile bootstrap interval over episodes of one variant's metric.

    Args:
        values: per-episode values (n,) of one run, or (seeds, n) of several runs on the
            same episodes in the same order; NaN (a diverged episode) is left out.
        kind: "rms" or "mean" (`episode_statistic`).
        confidence: interval level in (0, 1).
        resamples: bootstrap resamples.
        seed: seed of the resampled indices (`bootstrap_indices`).
    """
    x = _as_seeds(values)
    idx = bootstrap_indices(x.shape[1], resamples, seed)
    return _interval(float(_pooled(x, None, kind)), _pooled(x, idx, kind), x.shape[1],
                     confidence, resamples)


def paired_bootstrap(values: Sequence[Sequence[float]] | np.ndarray,
                     reference: Sequence[Sequence[float]] | np.ndarray, kind: str,
                     confidence: float = 0.95, resamples: int = 2000,
                     seed: int = 0) -> BootstrapSummary:
    """Paired bootstrap of ``statistic(values) - statistic(reference)`` on the same resamples.

    The same resampled episodes for both (both (n,) or (seeds, n), episodes in the same order).
    Only the episodes with a value in every seed of both are drawn (the summary's `episodes`):
    an episode one side lost to a divergence (NaN) would otherwise count on the other side
    only, and the difference would no longer be on the same episodes.
    """
    a, b = _as_seeds(values), _as_seeds(reference)
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"a paired bootstrap needs the same episodes, got {a.shape[1]} and "
                         f"{b.shape[1]}")
    both = np.isfinite(a).all(axis=0) & np.isfinite(b).all(axis=0)
    if not both.any():
        return BootstrapSummary(0, math.nan, math.nan, math.nan, float(confidence),
                                int(resamples))
    a, b = a[:, both], b[:, both]
    idx = bootstrap_indices(a.shape[1], resamples, seed)
    est = float(_pooled(a, None, kind) - _pooled(b, None, kind))
    return _interval(est, _pooled(a, idx, kind) - _pooled(b, idx, kind), a.shape[1],
                     confidence, resamples)
