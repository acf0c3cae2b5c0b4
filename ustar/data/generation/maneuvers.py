"""Excitation: the small sinusoid on every channel plus one profile per episode (SPEC §1.2).

Everything is a function of time and of parameters drawn once per episode (`sample_*`),
so the whole command sequence is known before the simulation starts.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ustar.channels import CONTROL_NAMES

PROFILE_KINDS = ("doublet", "step", "chirp")


def sample_excitation(spec: dict[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """Frequency [Hz] and phase [rad] of the small sinusoid, per channel."""
    lo, hi = spec["excitation"]["freq_hz"]
    return {c: {"freq_hz": float(rng.uniform(lo, hi)),
                "phase_rad": float(rng.uniform(0, 2 * np.pi))} for c in CONTROL_NAMES}


def sample_profile(spec: dict[str, Any], name: str, rng: np.random.Generator) -> dict[str, Any]:
    """Event times and signs (doublet, step) or per-axis phases (chirp) of one profile."""
    prof = spec["profiles"][name]
    timing = spec["profile_timing"]
    out: dict[str, Any] = {"name": name, "kind": prof["kind"]}
    if prof["kind"] in ("doublet", "step"):
        times, signs = [], []
        t = float(timing["start_s"])
        while t < spec["episode_s"]:
            times.append(t)
            signs.append(float(rng.choice([-1.0, 1.0])))
            t += float(rng.uniform(*timing["period_s"]))
        out.update(event_times_s=times, event_signs=signs)
    else:
        out["phase_rad"] = {c: float(rng.uniform(0, 2 * np.pi)) for c in prof["amplitude"]}
    return out


def sinusoid(spec: dict[str, Any], exc: dict[str, Any], t: np.ndarray) -> np.ndarray:
    """(T, 4) small sinusoidal excitation."""
    amp = spec["excitation"]["amplitude"]
    return np.stack([amp[c] * np.sin(2 * np.pi * exc[c]["freq_hz"] * t + exc[c]["phase_rad"])
                     for c in CONTROL_NAMES], axis=1)


def profile_offsets(spec: dict[str, Any], drawn: dict[str, Any], t: np.ndarray) -> np.ndarray:
    """(T, 4) offsets of the episode's profile.

    doublet: +sign*A for `doublet_half_s`, then -sign*A as long, at every event.
    step: the offset toggles at every event, between sign*A (odd events) and 0.
    chirp: A sin(2 pi (f0 t' + (f1 - f0) t'^2 / (2 S)) + phase), t' = (t - start) mod S.
    """
    prof = spec["profiles"][drawn["name"]]
    timing = spec["profile_timing"]
    out = np.zeros((t.shape[0], len(CONTROL_NAMES)))
    eps = 1e-9  # sample times are multiples of dt up to rounding
    for channel, amp in prof["amplitude"].items():
        col = CONTROL_NAMES.index(channel)
        if prof["kind"] == "doublet":
            half = timing["doublet_half_s"]
            for t0, sign in zip(drawn["event_times_s"], drawn["event_signs"]):
                out[(t >= t0 - eps) & (t < t0 + half - eps), col] += sign * amp
                out[(t >= t0 + half - eps) & (t < t0 + 2 * half - eps), col] -= sign * amp
        elif prof["kind"] == "step":
            times = drawn["event_times_s"]
            for i, (t0, sign) in enumerate(zip(times, drawn["event_signs"])):
                if i % 2 == 0:
                    t1 = times[i + 1] if i + 1 < len(times) else np.inf
                    out[(t >= t0 - eps) & (t < t1 - eps), col] = sign * amp
        else:
            f0, f1, sweep = prof["f0_hz"], prof["f1_hz"], prof["sweep_s"]
            start = timing["start_s"]
            tp = np.mod(t - start, sweep)
            phase = 2 * np.pi * (f0 * tp + (f1 - f0) * tp**2 / (2 * sweep))
            wave = amp * np.sin(phase + drawn["phase_rad"][channel])
            out[:, col] = np.where(t >= start - eps, wave, 0.0)
    return out
