"""Observation noise and availability (SPEC §1.4)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ustar.channels import STATE_GROUPS, STATE_NAMES


def state_sd(spec: dict[str, Any]) -> np.ndarray:
    """(12,) base noise sd per state: `noise.sd` is keyed by the names of STATE_GROUPS."""
    sd = np.zeros(len(STATE_NAMES))
    for group, idx in STATE_GROUPS.items():
        sd[list(idx)] = spec["noise"]["sd"][group]
    return sd


def observe(states: np.ndarray, spec: dict[str, Any], multiplier: float,
            rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Noisy observations and the availability flag.

    The standard-normal draws do not depend on the multiplier, so two episodes with the
    same stream differ in `obs - state` exactly by the ratio of their multipliers.

    Returns:
        obs: (T, 12) state + N(0, (m sd)^2); available: (T,) in {0, 1}.
    """
    z = rng.standard_normal(states.shape)
    obs = states + z * (multiplier * state_sd(spec))
    available = (rng.random(states.shape[0]) < spec["noise"]["availability"]).astype(float)
    return obs, available
