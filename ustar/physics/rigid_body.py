"""The compact c172x physics prior f_phys: 6-DoF rigid-body equations (SPEC §3).

Flat, non-rotating Earth; constant mass; body axes at the centre of gravity. Forces: the
linear aerodynamic model of `ustar.physics.aero` (computed from the velocity relative to the
air), a steady-state propeller thrust along the body x axis, and gravity. Moments: the
aerodynamic moments transferred from the AERORP to the CG, the thrust moment from the
propeller's offset from the CG, and the propeller's torque reaction in roll. The CG of the
nominal c172x loading is off the centre line (an 80 lb point mass sits 12 ft out on the
right wing), which is why both offsets have a y component.

Position never enters the dynamics (unless the density is asked to follow ``pos_d``), and
heading enters only through the wind.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from ustar.physics.aero import AERO_COEFFICIENTS, SurfaceMap, aero_forces_moments
from ustar.physics.atmosphere import isa_density
from ustar.physics.kinematics import _check_last_dim, body_to_ned, euler_rates
from ustar.types import CONTROL_DIM, STATE_DIM, WIND_DIM

#: Steady-state propeller model constants (see `C172Prior.thrust`).
THRUST_COEFFICIENTS: tuple[str, ...] = (
    "thrust_0_N",
    "thrust_throttle_N",
    "thrust_throttle2_N",
    "thrust_airspeed_Ns_per_m",
    "prop_roll_moment_0_Nm",
    "prop_roll_moment_per_thrust_m",
)
#: Every coefficient that ``trainable=True`` turns into a parameter, in storage order.
COEFFICIENT_NAMES: tuple[str, ...] = AERO_COEFFICIENTS + THRUST_COEFFICIENTS


class C172Prior(nn.Module):
    """f_phys: time derivative of all 12 states (SI units, STATE_NAMES order).

    Every constant is a constructor argument; ``conf/model/physics/c172x_linear.yaml`` holds
    the nominal c172x values and says where each was read. The aerodynamic and propeller
    coefficients (`COEFFICIENT_NAMES`) are one vector, a buffer or, with ``trainable=True``,
    an ``nn.Parameter``; mass, inertia and geometry are always buffers.

    Args:
        mass_kg: aircraft mass.
        inertia_kgm2: 3x3 inertia tensor about the CG in body axes, as used in
            ``J @ omega`` (symmetric, positive definite).
        wing_area_m2: reference area S.
        wing_span_m: reference span b.
        chord_m: mean aerodynamic chord cbar.
        aero_rp_offset_m: AERORP minus CG, body axes (x fwd, y right, z down).
        thrust_offset_m: propeller hub minus CG, body axes.
        gravity_mps2: gravitational acceleration in the equations of motion.
        surface_gain_rad_per_deg: see `SurfaceMap`.
        elevator_range_deg: see `SurfaceMap`.
        elevator_bias_rad: see `SurfaceMap`.
        elevator_limit_rad: see `SurfaceMap`.
        aileron_range_deg: see `SurfaceMap`.
        aileron_limits_rad: see `SurfaceMap`.
        rudder_range_deg: see `SurfaceMap`.
        density_altitude_m: altitude at which the ISA density is taken.
        density_follows_pos_d: if true, the density altitude is ``density_altitude_m -
            pos_d`` (pos_d is relative to the episode start); if false it is constant.
        isa_sea_level_density_kgm3: ISA rho0.
        isa_sea_level_temperature_K: ISA T0.
        isa_lapse_rate_K_per_m: ISA troposphere lapse rate.
        isa_gas_constant_J_per_kgK: specific gas constant of dry air.
        isa_gravity_mps2: the ISA's standard gravity g0.
        thrust_reference_density_kgm3: density at which the thrust constants hold; thrust
            and propeller torque scale with ``density / reference``.
        min_airspeed_mps: numerical floor on the airspeed in the aerodynamic terms.
        trainable: make the coefficients an ``nn.Parameter``.
        **coefficients: every name in `COEFFICIENT_NAMES` as a float.

    Raises:
        ValueError: a coefficient is missing or unknown, or mass/inertia are not physical.
    """

    mass_kg: Tensor
    inertia: Tensor
    inertia_inv: Tensor
    aero_rp_offset: Tensor
    thrust_offset: Tensor
    coefficients: Tensor

    def __init__(
        self,
        *,
        mass_kg: float,
        inertia_kgm2: Sequence[Sequence[float]],
        wing_area_m2: float,
        wing_span_m: float,
        chord_m: float,
        aero_rp_offset_m: Sequence[float],
        thrust_offset_m: Sequence[float],
        gravity_mps2: float,
        surface_gain_rad_per_deg: float,
        elevator_range_deg: Sequence[float],
        elevator_bias_rad: float,
        elevator_limit_rad: float,
        aileron_range_deg: Sequence[float],
        aileron_limits_rad: Sequence[float],
        rudder_range_deg: Sequence[float],
        density_altitude_m: float,
        density_follows_pos_d: bool,
        isa_sea_level_density_kgm3: float,
        isa_sea_level_temperature_K: float,
        isa_lapse_rate_K_per_m: float,
        isa_gas_constant_J_per_kgK: float,
        isa_gravity_mps2: float,
        thrust_reference_density_kgm3: float,
        min_airspeed_mps: float,
        trainable: bool = False,
        **coefficients: float,
    ) -> None:
        super().__init__()
        missing = [n for n in COEFFICIENT_NAMES if n not in coefficients]
        unknown = sorted(set(coefficients) - set(COEFFICIENT_NAMES))
        if missing or unknown:
            raise ValueError(
                f"physics coefficients: missing {missing}, unknown {unknown}; the prior "
                f"needs exactly {list(COEFFICIENT_NAMES)} (see "
                "conf/model/physics/c172x_linear.yaml)."
            )
        if not mass_kg > 0.0:
            raise ValueError(f"physics.mass_kg: must be positive, got {mass_kg}.")
        inertia = torch.tensor(inertia_kgm2, dtype=torch.float64)
        if inertia.shape != (3, 3) or not torch.allclose(inertia, inertia.T):
            raise ValueError(
                f"physics.inertia_kgm2: expected a symmetric 3x3 matrix, got {inertia_kgm2}."
            )
        if not bool((torch.linalg.eigvalsh(inertia) > 0).all()):
            raise ValueError(
                f"physics.inertia_kgm2: not positive definite: {inertia_kgm2}; "
                "off-diagonal entries are the tensor's entries (J[0][2] multiplies r in J @ w)."
            )
        for name, vec in (("aero_rp_offset_m", aero_rp_offset_m),
                          ("thrust_offset_m", thrust_offset_m)):
            if len(vec) != 3:
                raise ValueError(f"physics.{name}: expected [x, y, z] metres, got {vec}.")

        self.surfaces = SurfaceMap(
            gain_rad_per_deg=float(surface_gain_rad_per_deg),
            elevator_range_deg=_pair(elevator_range_deg, "elevator_range_deg"),
            elevator_bias_rad=float(elevator_bias_rad),
            elevator_limit_rad=float(elevator_limit_rad),
            aileron_range_deg=_pair(aileron_range_deg, "aileron_range_deg"),
            aileron_limits_rad=_pair(aileron_limits_rad, "aileron_limits_rad"),
            rudder_range_deg=_pair(rudder_range_deg, "rudder_range_deg"),
        )
        self.geometry = {
            "wing_area_m2": float(wing_area_m2),
            "wing_span_m": float(wing_span_m),
            "chord_m": float(chord_m),
            "min_airspeed_mps": float(min_airspeed_mps),
        }
        self.gravity_mps2 = float(gravity_mps2)
        self.density_altitude_m = float(density_altitude_m)
        self.density_follows_pos_d = bool(density_follows_pos_d)
        self.isa = {
            "sea_level_density_kgm3": float(isa_sea_level_density_kgm3),
            "sea_level_temperature_K": float(isa_sea_level_temperature_K),
            "lapse_rate_K_per_m": float(isa_lapse_rate_K_per_m),
            "gas_constant_J_per_kgK": float(isa_gas_constant_J_per_kgK),
            "gravity_mps2": float(isa_gravity_mps2),
        }
        self.thrust_reference_density_kgm3 = float(thrust_reference_density_kgm3)
        dtype = torch.get_default_dtype()
        self.register_buffer("mass_kg", torch.tensor(float(mass_kg), dtype=dtype))
        self.register_buffer("inertia", inertia.to(dtype))
        self.register_buffer("inertia_inv", torch.linalg.inv(inertia).to(dtype))
        self.register_buffer("aero_rp_offset", torch.tensor(list(aero_rp_offset_m), dtype=dtype))
        self.register_buffer("thrust_offset", torch.tensor(list(thrust_offset_m), dtype=dtype))
        #: ISA density at `density_altitude_m` [kg/m^3] (a float, exact in any dtype).
        self.nominal_density = float(isa_density(self.density_altitude_m, **self.isa))
        values = torch.tensor([float(coefficients[n]) for n in COEFFICIENT_NAMES], dtype=dtype)
        self.trainable = bool(trainable)
        if self.trainable:
            self.coefficients = nn.Parameter(values)
        else:
            self.register_buffer("coefficients", values)

    # ------------------------------------------------------------------ pieces
    def coefficient_dict(self) -> dict[str, Tensor]:
        """Every coefficient by name (views into the one vector, so gradients flow)."""
        return dict(zip(COEFFICIENT_NAMES, self.coefficients.unbind(0)))

    def density(self, state: Tensor) -> Tensor:
        """Air density [kg/m^3] for each state; shape (...,)."""
        if self.density_follows_pos_d:
            return isa_density(self.density_altitude_m - state[..., 11], **self.isa).to(state)
        return state.new_full(state.shape[:-1], self.nominal_density)

    def thrust(self, throttle: Tensor, airspeed: Tensor, density: Tensor) -> Tensor:
        """Steady propeller thrust ``(rho/rho_ref)(T0 + T1 t + T2 t^2 + Tv V)`` [N].

        A fit to JSBSim's IO-320 + 75-inch propeller at steady state (the engine and
        propeller rpm dynamics are not modelled).

        Shapes:
            throttle, airspeed, density: (...,)  ->  (...,)
        """
        c = self.coefficient_dict()
        t = throttle.clamp(0.0, 1.0)
        static = (
            c["thrust_0_N"]
            + c["thrust_throttle_N"] * t
            + c["thrust_throttle2_N"] * t * t
            + c["thrust_airspeed_Ns_per_m"] * airspeed
        )
        return static * density / self.thrust_reference_density_kgm3

    def forces_moments(self, state: Tensor, control: Tensor, wind: Tensor) -> dict[str, Tensor]:
        """Body-axis forces [N] and moments about the CG [N m] by source.

        Returns:
            ``aero_force``, ``aero_moment``, ``thrust_force``, ``thrust_moment`` (each
            (..., 3)), ``air_velocity`` (..., 3), ``density`` (...,).
        """
        euler = state[..., 6:9]
        rot = body_to_ned(euler[..., 0], euler[..., 1], euler[..., 2])  # (..., 3, 3)
        wind_body = (rot.transpose(-1, -2) @ wind.unsqueeze(-1)).squeeze(-1)
        air_velocity = state[..., 0:3] - wind_body  # relative airflow
        density = self.density(state)
        c = self.coefficient_dict()
        surfaces = self.surfaces(control)
        force_a, moment_rp = aero_forces_moments(
            c, air_velocity, state[..., 3:6], surfaces, density,
            **self.geometry,
        )
        offset_a = self.aero_rp_offset.expand_as(force_a)
        moment_a = moment_rp + torch.linalg.cross(offset_a, force_a, dim=-1)
        airspeed = torch.linalg.vector_norm(air_velocity, dim=-1)
        thrust = self.thrust(control[..., 3], airspeed, density)
        zeros = torch.zeros_like(thrust)
        force_t = torch.stack((thrust, zeros, zeros), dim=-1)
        torque = (c["prop_roll_moment_0_Nm"] * density / self.thrust_reference_density_kgm3
                  + c["prop_roll_moment_per_thrust_m"] * thrust)
        moment_t = torch.linalg.cross(self.thrust_offset.expand_as(force_t), force_t, dim=-1)
        moment_t = moment_t + torch.stack((torque, zeros, zeros), dim=-1)
        return {
            "aero_force": force_a,
            "aero_moment": moment_a,
            "thrust_force": force_t,
            "thrust_moment": moment_t,
            "air_velocity": air_velocity,
            "density": density,
        }

    # ------------------------------------------------------------------ f_phys
    def forward(self, state: Tensor, control: Tensor, wind: Tensor) -> Tensor:
        """Time derivative of the 12 states.

        Args:
            state: (u v w p q r phi theta psi pos_n pos_e pos_d), SI units.
            control: (elevator, aileron, rudder) normalised commands in [-1, 1] with the
                trim included, throttle in [0, 1].
            wind: NED wind (the direction the air moves to) [m/s].

        Returns:
            d state / dt: (u_dot v_dot w_dot p_dot q_dot r_dot phi_dot theta_dot psi_dot
            vn ve vd).

        Shapes:
            state: (..., 12), control: (..., 4), wind: (..., 3)  ->  (..., 12) (batch
            shapes broadcast).
        """
        _check_last_dim(state, STATE_DIM, "state")
        _check_last_dim(control, CONTROL_DIM, "control")
        _check_last_dim(wind, WIND_DIM, "wind")
        batch = torch.broadcast_shapes(state.shape[:-1], control.shape[:-1], wind.shape[:-1])
        state = state.expand(*batch, STATE_DIM)
        control = control.expand(*batch, CONTROL_DIM)
        wind = wind.expand(*batch, WIND_DIM)

        fm = self.forces_moments(state, control, wind)
        uvw, omega, euler = state[..., 0:3], state[..., 3:6], state[..., 6:9]
        phi, theta = euler[..., 0], euler[..., 1]
        g = self.gravity_mps2
        gravity_body = torch.stack(
            (-g * torch.sin(theta), g * torch.sin(phi) * torch.cos(theta),
             g * torch.cos(phi) * torch.cos(theta)), dim=-1,
        )
        force = fm["aero_force"] + fm["thrust_force"]
        # Translational: m (v_dot + omega x v) = F + m g (Earth-relative body velocity).
        uvw_dot = force / self.mass_kg + gravity_body - torch.linalg.cross(omega, uvw, dim=-1)
        # Rotational (Euler's equations): J omega_dot = M - omega x J omega.
        moment = fm["aero_moment"] + fm["thrust_moment"]
        j_omega = (self.inertia @ omega.unsqueeze(-1)).squeeze(-1)
        rhs = moment - torch.linalg.cross(omega, j_omega, dim=-1)
        omega_dot = (self.inertia_inv @ rhs.unsqueeze(-1)).squeeze(-1)
        euler_dot = euler_rates(euler, omega)
        rot = body_to_ned(phi, theta, euler[..., 2])
        pos_dot = (rot @ uvw.unsqueeze(-1)).squeeze(-1)
        return torch.cat((uvw_dot, omega_dot, euler_dot, pos_dot), dim=-1)


def _pair(values: Sequence[float], name: str) -> tuple[float, float]:
    """Two floats from a config list, or a clear error naming the key."""
    if len(values) != 2:
        raise ValueError(f"physics.{name}: expected [min, max], got {list(values)}.")
    return float(values[0]), float(values[1])
