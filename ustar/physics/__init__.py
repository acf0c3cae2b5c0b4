"""The compact c172x physics prior f_phys (SPEC §3): pure torch, batched, differentiable."""

from ustar.physics.aero import AERO_COEFFICIENTS, SurfaceMap, aero_forces_moments
from ustar.physics.atmosphere import isa_density
from ustar.physics.integrate import PhysicsStep, rk4_step
from ustar.physics.kinematics import body_to_ned, euler_rates, kinematic_step, ned_velocity
from ustar.physics.rigid_body import COEFFICIENT_NAMES, THRUST_COEFFICIENTS, C172Prior

__all__ = [
    "AERO_COEFFICIENTS",
    "COEFFICIENT_NAMES",
    "THRUST_COEFFICIENTS",
    "C172Prior",
    "PhysicsStep",
    "SurfaceMap",
    "aero_forces_moments",
    "body_to_ned",
    "euler_rates",
    "isa_density",
    "kinematic_step",
    "ned_velocity",
    "rk4_step",
]
