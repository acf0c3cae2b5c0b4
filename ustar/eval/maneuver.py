"""Maneuver score and high-maneuver segment extraction (SPEC §4, docs/evaluation.md).

The score of sample k is

    m_k = w · |ω_k| / ω_ref + (1 - w) · |a_k| / a_ref,      score_k = tanh(m_k) ∈ [0, 1)

with ω = (p, q, r) the body rates, a = d(u, v, w)/dt the body-axis acceleration (the
`finite_difference` operator of the derivative metric), ω_ref and a_ref normalisation
constants and w the rate weight (all in conf/eval). tanh maps to [0, 1] without clipping,
so the score stays strictly monotone in m and the per-episode quantile that selects
segments is unaffected by saturation; only the relative weight of rates and
accelerations (w, ω_ref / a_ref) changes which samples qualify.

Segments follow the paper: samples after the warm start at or above the episode's
`quantile` of the post-warm-start score qualify; runs of qualifying samples whose gap is at
most `merge_gap_s` are merged (the gap samples join the segment); merged segments shorter
than `min_duration_s` are dropped. Gap = t[first of next] - t[last of previous]; duration
= t[last] - t[first], which reproduces the paper's totals (157 segments, 3915 samples,
75.16 s = (3915 - 157) · 0.02 s).
"""

from __future__ import annotations

import math

import numpy as np

from ustar.channels import STATE_NAMES
from ustar.metrics.derivatives import finite_difference

__all__ = ["maneuver_score", "segment_totals", "segments"]

_RATES = [STATE_NAMES.index(n) for n in ("p", "q", "r")]
_VEL = [STATE_NAMES.index(n) for n in ("u", "v", "w")]
#: Numeric slack for comparing float times against gap/duration thresholds (seconds).
_TIME_ATOL = 1e-9


def maneuver_score(states: np.ndarray, dt: float, *, rate_scale_radps: float,
                   accel_scale_mps2: float, rate_weight: float) -> np.ndarray:
    """Per-sample maneuver score in [0, 1) from body rates and body accelerations.

    Args:
        states: (T, 12) states in physical units, STATE_NAMES order.
        dt: sample time in seconds.
        rate_scale_radps: ω_ref, the body-rate magnitude that counts as 1.
        accel_scale_mps2: a_ref, the body-acceleration magnitude that counts as 1.
        rate_weight: w in [0, 1], the weight of the rate term.

    Returns:
        (T,) score ``tanh(w |ω|/ω_ref + (1-w) |a|/a_ref)``.
    """
    x = np.asarray(states, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] < 6:
        raise ValueError(f"maneuver_score needs states of shape (T, 12), got {x.shape}")
    for key, value in (("rate_scale_radps", rate_scale_radps),
                       ("accel_scale_mps2", accel_scale_mps2)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"maneuver {key} must be positive (conf/eval), got {value!r}")
    if not 0.0 <= rate_weight <= 1.0:
        raise ValueError(f"maneuver rate_weight must lie in [0, 1] (conf/eval), got {rate_weight}")
    rate = np.linalg.norm(x[:, _RATES], axis=1)
    accel = np.linalg.norm(finite_difference(x[:, _VEL], dt, axis=0), axis=1)
    m = rate_weight * rate / rate_scale_radps + (1.0 - rate_weight) * accel / accel_scale_mps2
    return np.tanh(m)


def segments(score: np.ndarray, t: np.ndarray, warm_start_samples: int,
             quantile: float = 0.75, merge_gap_s: float = 0.10,
             min_duration_s: float = 0.20) -> list[tuple[int, int]]:
    """High-maneuver segments of one episode as half-open sample ranges ``[start, stop)``.

    Args:
        score: (T,) maneuver score.
        t: (T,) sample times in seconds, increasing.
        warm_start_samples: samples before this index (the rollout warm start) never qualify
            and do not enter the quantile.
        quantile: per-episode quantile of the post-warm-start score; samples at or above it
            qualify (numpy's linear interpolation).
        merge_gap_s: runs whose gap ``t[next start] - t[previous last]`` is at most this are
            merged, the samples between joining the segment.
        min_duration_s: merged segments with ``t[last] - t[first]`` below this are dropped.

    Returns:
        (start, stop) pairs, sorted, non-overlapping; empty when nothing qualifies.
    """
    s = np.asarray(score, dtype=np.float64)
    tt = np.asarray(t, dtype=np.float64)
    if s.ndim != 1 or s.shape != tt.shape:
        raise ValueError(
            f"segments needs 1-D score and t of equal length, got {s.shape} and {tt.shape}"
        )
    if not 0 <= warm_start_samples < len(s):
        raise ValueError(
            f"warm_start_samples={warm_start_samples} leaves no samples of an episode of "
            f"{len(s)}; it must lie in [0, {len(s) - 1}]"
        )
    if not 0.0 <= quantile <= 1.0:
        raise ValueError(f"segment quantile must lie in [0, 1], got {quantile}")
    if merge_gap_s < 0 or min_duration_s < 0:
        raise ValueError(f"merge_gap_s and min_duration_s must be >= 0, got "
                         f"{merge_gap_s}, {min_duration_s}")
    if np.any(np.diff(tt) <= 0):
        raise ValueError("segments needs strictly increasing sample times t")
    if not np.all(np.isfinite(s)):
        raise ValueError("segments: the maneuver score has non-finite values")
    post = s[warm_start_samples:]
    threshold = np.quantile(post, quantile)
    mask = np.zeros(len(s), dtype=bool)
    mask[warm_start_samples:] = post >= threshold
    # runs of consecutive qualifying samples: edges of the 0/1 mask
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    runs = list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist()))
    merged: list[list[int]] = []
    for start, stop in runs:
        if merged and tt[start] - tt[merged[-1][1] - 1] <= merge_gap_s + _TIME_ATOL:
            merged[-1][1] = stop
        else:
            merged.append([start, stop])
    return [(a, b) for a, b in merged if tt[b - 1] - tt[a] >= min_duration_s - _TIME_ATOL]


def segment_totals(segs: list[tuple[int, int]], t: np.ndarray) -> dict[str, float]:
    """Count, samples and seconds (``Σ t[last] - t[first]``) of a list of segments."""
    tt = np.asarray(t, dtype=np.float64)
    return {
        "segments": float(len(segs)),
        "samples": float(sum(b - a for a, b in segs)),
        "seconds": float(sum(tt[b - 1] - tt[a] for a, b in segs)),
    }
