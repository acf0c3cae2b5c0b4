"""Seed statistics of SPEC §4: means, SD, Student t intervals, paired differences.

A "table" here is ``{variant: {seed: value}}`` for one metric. Intervals are two-sided
Student t intervals with n - 1 degrees of freedom: ``mean ± t_{1-α/2, n-1} · SD / √n``,
SD with denominator n - 1. Paired differences are ``variant - reference`` on the seeds
both have (the paper's "E2 minus E5").
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats

__all__ = [
    "SeedSummary",
    "best_variant_per_seed",
    "clear_minimum",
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
    """Index of the smallest finite value if it lies at least `margin` (a fraction) below
    the second smallest, else None (Fig. 12's stars: "minima at least 3 % below the
    second-lowest value"). Fewer than two finite values have no clear minimum.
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
