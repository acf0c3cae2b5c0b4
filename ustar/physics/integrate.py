"""Time integration of the prior: RK4 over one sample, and E1's next-state map."""

from __future__ import annotations

from collections.abc import Callable

from torch import Tensor, nn

from ustar.physics.kinematics import kinematic_step
from ustar.physics.rigid_body import C172Prior
from ustar.types import DYNAMIC_DIM

Dynamics = Callable[[Tensor, Tensor, Tensor], Tensor]


def rk4_step(f: Dynamics, state: Tensor, control: Tensor, wind: Tensor, dt: float) -> Tensor:
    """One classical Runge-Kutta step of ``x_dot = f(x, control, wind)``.

    Controls and wind are held constant over the step (zero-order hold, as the data
    record them: the command written at sample k acts until k+1).

    Args:
        f: time derivative, ``f(state, control, wind) -> (..., S)``.
        state: x_k.
        control: c_k.
        wind: wind_k.
        dt: step [s].

    Returns:
        x_{k+1}.

    Shapes:
        state: (..., S), control: (..., C), wind: (..., W)  ->  (..., S)
    """
    k1 = f(state, control, wind)
    k2 = f(state + 0.5 * dt * k1, control, wind)
    k3 = f(state + 0.5 * dt * k2, control, wind)
    k4 = f(state + dt * k3, control, wind)
    return state + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


class PhysicsStep(nn.Module):
    """E1's next-state map: d' by RK4 of f_phys, then the kinematic states by `kinematic_step`.

    The dynamic states come from RK4 over the full 12-state f_phys (gravity needs the
    attitude inside the step); the attitude and position of x_{k+1} are then rebuilt from
    (x_k, d') by the same trapezoids the data use, so E1 and the learned models share one
    kinematic path.

    Args:
        prior: the physics prior.
        dt: step [s] (the data: 0.02).
        attitude_scheme: passed to `kinematic_step` (``"heun"`` or ``"euler"``).
    """

    def __init__(self, prior: C172Prior, dt: float, *, attitude_scheme: str = "heun") -> None:
        super().__init__()
        if not dt > 0.0:
            raise ValueError(f"PhysicsStep.dt: must be positive seconds, got {dt}.")
        self.prior = prior
        self.dt = float(dt)
        self.attitude_scheme = attitude_scheme

    def forward(self, state: Tensor, control: Tensor, wind: Tensor) -> Tensor:
        """x_{k+1} from x_k, c_k, wind_k.

        Shapes:
            state: (..., 12), control: (..., 4), wind: (..., 3)  ->  (..., 12)
        """
        next_full = rk4_step(self.prior, state, control, wind, self.dt)  # (..., 12)
        return kinematic_step(state.expand_as(next_full), next_full[..., :DYNAMIC_DIM], self.dt,
                              attitude_scheme=self.attitude_scheme)
