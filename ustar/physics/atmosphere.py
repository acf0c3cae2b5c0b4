"""Air density for the physics prior: the ISA troposphere (below 11 km)."""

from __future__ import annotations

import torch
from torch import Tensor


def isa_density(
    altitude_m: Tensor | float,
    *,
    sea_level_density_kgm3: float,
    sea_level_temperature_K: float,
    lapse_rate_K_per_m: float,
    gas_constant_J_per_kgK: float,
    gravity_mps2: float,
) -> Tensor:
    """ISA troposphere density ``rho0 (1 - L h / T0)^(g0 / (R L) - 1)``.

    Args:
        altitude_m: geopotential altitude above mean sea level [m].
        sea_level_density_kgm3: rho0.
        sea_level_temperature_K: T0.
        lapse_rate_K_per_m: L (positive: temperature falls with height).
        gas_constant_J_per_kgK: specific gas constant of dry air R.
        gravity_mps2: standard gravity g0 used by the ISA.

    Returns:
        Density [kg/m^3], same shape as `altitude_m`.
    """
    if isinstance(altitude_m, Tensor):
        h = altitude_m
    else:
        h = torch.tensor(float(altitude_m), dtype=torch.float64)
    theta = 1.0 - lapse_rate_K_per_m * h / sea_level_temperature_K
    exponent = gravity_mps2 / (gas_constant_J_per_kgK * lapse_rate_K_per_m) - 1.0
    return sea_level_density_kgm3 * theta.clamp_min(1e-3) ** exponent
