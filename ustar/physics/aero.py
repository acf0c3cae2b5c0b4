"""Linear aerodynamic model of the c172x near cruise, and the c172x command-to-surface map.

The c172x (``aircraft/c172x/c172x.xml`` of JSBSim) builds lift, drag and side force in wind
axes and the three moments in body axes, each a sum of ``qbar * S * coefficient`` terms
(``* b`` or ``* cbar`` for moments), the moments about the aerodynamic reference point
(AERORP). This module keeps that structure and replaces every table by its linearisation
near cruise (1000 m, 90-110 kt, alpha 0.4-1.7 deg, flaps up, no stall hysteresis); the
numbers, and which table each came from, live in ``conf/model/physics/c172x_linear.yaml``.
Left out: alpha-dot terms (CLadot, Cmadot: alpha-dot is not a state), flaps, ground effect,
stall hysteresis.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import torch
from torch import Tensor

#: Aerodynamic coefficients (per rad; rate terms per unit of p b/2V, q c/2V, r b/2V;
#: ``*_abs`` multiply the magnitude of the angle, as the c172x ``mag-*`` properties do).
AERO_COEFFICIENTS: tuple[str, ...] = (
    "CL_0", "CL_alpha", "CL_q", "CL_de",
    "CD_0", "CD_alpha", "CD_de_abs", "CD_beta_abs",
    "CY_beta", "CY_p", "CY_r", "CY_da", "CY_dr",
    "Cl_beta", "Cl_p", "Cl_r", "Cl_da", "Cl_dr",
    "Cm_0", "Cm_alpha", "Cm_q", "Cm_de",
    "Cn_beta", "Cn_p", "Cn_r", "Cn_da", "Cn_dr",
)  # fmt: skip


@dataclass(frozen=True)
class SurfaceMap:
    """c172x flight-control path from normalised commands to surface angles.

    Mirrors the ``<flight_control name="c172">`` channels: the trim summers clip to
    [-1, 1]; each ``aerosurface_scale`` is zero-centred (negative commands scale by the
    range minimum, positive by the maximum) times the file's gain; the elevator actuator
    adds its bias and clips; each aileron clips to its actuator limits and the effective
    aileron is half the left-minus-right difference. Actuator lag, rate limits and backlash
    are dynamics the state-less prior cannot carry (the generator compensates the backlash).

    Attributes:
        gain_rad_per_deg: the ``<gain>`` of every aerosurface_scale.
        elevator_range_deg: (min, max) of ``fcs/elevator-control``.
        elevator_bias_rad: ``<bias>`` of ``fcs/elevator-actuator``.
        elevator_limit_rad: symmetric ``<clipto>`` of the elevator actuator.
        aileron_range_deg: (min, max) of each aileron control.
        aileron_limits_rad: (min, max) ``<clipto>`` of each aileron actuator.
        rudder_range_deg: (min, max) of ``fcs/rudder-control``.
    """

    gain_rad_per_deg: float
    elevator_range_deg: tuple[float, float]
    elevator_bias_rad: float
    elevator_limit_rad: float
    aileron_range_deg: tuple[float, float]
    aileron_limits_rad: tuple[float, float]
    rudder_range_deg: tuple[float, float]

    def __post_init__(self) -> None:
        """Check that every range brackets zero (a zero-centred scale needs min < 0 < max)."""
        for name in ("elevator_range_deg", "aileron_range_deg", "rudder_range_deg"):
            lo, hi = getattr(self, name)
            if not lo < 0.0 < hi:
                raise ValueError(
                    f"physics.{name}: expected [min < 0, max > 0] degrees, got [{lo}, {hi}]; "
                    "copy the <range> of the matching aerosurface_scale in c172x.xml."
                )
        lo, hi = self.aileron_limits_rad
        if not lo < 0.0 < hi or self.elevator_limit_rad <= 0.0:
            raise ValueError(
                "physics.aileron_limits_rad / elevator_limit_rad: expected limits around zero, "
                f"got {self.aileron_limits_rad} / {self.elevator_limit_rad}."
            )

    def _scale(self, command: Tensor, range_deg: tuple[float, float]) -> Tensor:
        lo, hi = range_deg
        deg = torch.where(command >= 0, command * hi, -command * lo)
        return deg * self.gain_rad_per_deg

    def __call__(self, control: Tensor) -> Tensor:
        """Surface angles (elevator, effective aileron, rudder) [rad] from commands.

        Args:
            control: (elevator, aileron, rudder, throttle); surfaces normalised, trim
                included (the data's command columns).

        Shapes:
            control: (..., 4)  ->  (..., 3)
        """
        cmd = control[..., :3].clamp(-1.0, 1.0)  # the trim summers' <clipto>
        elev = self._scale(cmd[..., 0], self.elevator_range_deg) + self.elevator_bias_rad
        elev = elev.clamp(-self.elevator_limit_rad, self.elevator_limit_rad)
        lo, hi = self.aileron_limits_rad
        left = self._scale(cmd[..., 1], self.aileron_range_deg).clamp(lo, hi)
        right = self._scale(-cmd[..., 1], self.aileron_range_deg).clamp(lo, hi)
        rudder = self._scale(cmd[..., 2], self.rudder_range_deg)
        return torch.stack((elev, 0.5 * (left - right), rudder), dim=-1)


def aero_forces_moments(
    coeff: Mapping[str, Tensor],
    air_velocity: Tensor,
    rates: Tensor,
    surfaces: Tensor,
    density: Tensor,
    *,
    wing_area_m2: float,
    wing_span_m: float,
    chord_m: float,
    min_airspeed_mps: float,
) -> tuple[Tensor, Tensor]:
    """Body-axis aerodynamic force and moment about the aerodynamic reference point.

    Args:
        coeff: every name of `AERO_COEFFICIENTS` -> scalar tensor.
        air_velocity: body-axis velocity relative to the air (u, v, w) [m/s].
        rates: body rates (p, q, r) [rad/s].
        surfaces: (elevator, effective aileron, rudder) [rad].
        density: air density [kg/m^3], broadcastable to the batch.
        wing_area_m2: S.
        wing_span_m: b.
        chord_m: mean aerodynamic chord cbar.
        min_airspeed_mps: floor on the airspeed in the rate normalisations (numerical guard).

    Returns:
        (force [N], moment [N m]) in body axes; the moment is about the AERORP.

    Shapes:
        air_velocity, rates, surfaces: (..., 3)  ->  (..., 3), (..., 3)
    """
    u, v, w = air_velocity.unbind(-1)
    p, q, r = rates.unbind(-1)
    de, da, dr = surfaces.unbind(-1)
    airspeed = torch.linalg.vector_norm(air_velocity, dim=-1).clamp_min(min_airspeed_mps)
    alpha = torch.atan2(w, u)
    beta = torch.atan2(v, torch.sqrt(u * u + w * w + 1e-12))  # = asin(v / V), smooth at 0
    qbar_s = 0.5 * density * airspeed * airspeed * wing_area_m2  # (...,)
    p_hat = p * wing_span_m / (2.0 * airspeed)
    q_hat = q * chord_m / (2.0 * airspeed)
    r_hat = r * wing_span_m / (2.0 * airspeed)
    c = coeff

    lift = c["CL_0"] + c["CL_alpha"] * alpha + c["CL_q"] * q_hat + c["CL_de"] * de
    drag = (
        c["CD_0"]
        + c["CD_alpha"] * alpha
        + c["CD_de_abs"] * de.abs()
        + c["CD_beta_abs"] * beta.abs()
    )
    side = (
        c["CY_beta"] * beta
        + c["CY_p"] * p_hat
        + c["CY_r"] * r_hat
        + c["CY_da"] * da
        + c["CY_dr"] * dr
    )
    roll = (
        c["Cl_beta"] * beta
        + c["Cl_p"] * p_hat
        + c["Cl_r"] * r_hat
        + c["Cl_da"] * da
        + c["Cl_dr"] * dr
    )
    pitch = c["Cm_0"] + c["Cm_alpha"] * alpha + c["Cm_q"] * q_hat + c["Cm_de"] * de
    yaw = (
        c["Cn_beta"] * beta
        + c["Cn_p"] * p_hat
        + c["Cn_r"] * r_hat
        + c["Cn_da"] * da
        + c["Cn_dr"] * dr
    )

    # Wind axes (-D, Y, -L) to body axes: JSBSim's Tw2b(alpha, beta).
    ca, sa, cb, sb = torch.cos(alpha), torch.sin(alpha), torch.cos(beta), torch.sin(beta)
    fx = -drag * ca * cb - side * ca * sb + lift * sa
    fy = -drag * sb + side * cb
    fz = -drag * sa * cb - side * sa * sb - lift * ca
    force = torch.stack((fx, fy, fz), dim=-1) * qbar_s.unsqueeze(-1)
    moment = torch.stack(
        (roll * wing_span_m, pitch * chord_m, yaw * wing_span_m), dim=-1
    ) * qbar_s.unsqueeze(-1)
    return force, moment
