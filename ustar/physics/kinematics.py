"""Rigid-body kinematics: Euler-angle rates, body-to-NED rotation, and the kinematic step.

Conventions (SPEC §1.1): body axes x forward, y right, z down; NED Earth axes; Euler angles
in the aerospace 3-2-1 order (psi about down, theta about the new y, phi about the new x).
``psi`` is kept unwrapped (continuous): nothing here ever wraps it.
"""

from __future__ import annotations

import torch
from torch import Tensor

from ustar.types import DYNAMIC_DIM, STATE_DIM


def body_to_ned(phi: Tensor, theta: Tensor, psi: Tensor) -> Tensor:
    """Rotation matrices that map body-axis vectors into NED.

    Args:
        phi: roll angle [rad], any shape ``S``.
        theta: pitch angle [rad], shape ``S``.
        psi: heading [rad], shape ``S``.

    Returns:
        ``R`` with ``v_ned = R @ v_body``.

    Shapes:
        phi, theta, psi: (...,)  ->  (..., 3, 3)
    """
    cf, sf = torch.cos(phi), torch.sin(phi)
    ct, st = torch.cos(theta), torch.sin(theta)
    cp, sp = torch.cos(psi), torch.sin(psi)
    rows = (
        (ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp),
        (ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp),
        (-st, sf * ct, cf * ct),
    )
    return torch.stack([torch.stack(r, dim=-1) for r in rows], dim=-2)


def euler_rates(euler: Tensor, rates: Tensor) -> Tensor:
    """Euler-angle time derivatives from body rates (singular at theta = ±90 deg).

    Args:
        euler: (phi, theta, psi) [rad].
        rates: body rates (p, q, r) [rad/s].

    Returns:
        (phi_dot, theta_dot, psi_dot) [rad/s].

    Shapes:
        euler: (..., 3), rates: (..., 3)  ->  (..., 3)
    """
    phi, theta = euler[..., 0], euler[..., 1]
    p, q, r = rates.unbind(-1)
    cf, sf = torch.cos(phi), torch.sin(phi)
    ct, tt = torch.cos(theta), torch.tan(theta)
    q_sf_r_cf = q * sf + r * cf
    return torch.stack((p + q_sf_r_cf * tt, q * cf - r * sf, q_sf_r_cf / ct), dim=-1)


def ned_velocity(euler: Tensor, uvw: Tensor) -> Tensor:
    """NED velocity R(phi, theta, psi) @ (u, v, w).

    Shapes:
        euler: (..., 3), uvw: (..., 3)  ->  (..., 3)
    """
    rot = body_to_ned(euler[..., 0], euler[..., 1], euler[..., 2])  # (..., 3, 3)
    return (rot @ uvw.unsqueeze(-1)).squeeze(-1)


ATTITUDE_SCHEMES = ("heun", "euler")


def kinematic_step(
    state: Tensor, next_dynamic: Tensor, dt: float, *, attitude_scheme: str = "heun"
) -> Tensor:
    """Complete the next state from the current state and the predicted next dynamic states.

    Euler angles advance by Heun's trapezoid of the Euler-angle rates at k (from x_k) and at
    k+1 (from the Euler predictor and the new rates); the NED position then advances by the
    trapezoid of the NED velocity ``R(att) @ uvw`` at k and k+1, which is exactly how the
    data reconstruct position (SPEC §1.1). ``psi`` is not wrapped.

    ``attitude_scheme="euler"`` instead advances the angles with the rates at k only. That
    is what JSBSim itself does (its attitude step uses the body rates of the previous
    step): on JSBSim data it reproduces the recorded angles to about 1e-6 rad per step,
    against about 2e-4 rad for Heun right after a step input (docs/physics.md).

    Args:
        state: x_k, (u v w p q r phi theta psi pos_n pos_e pos_d) in SI units.
        next_dynamic: predicted (u v w p q r) at k+1.
        dt: sample interval [s].
        attitude_scheme: ``"heun"`` (trapezoid, default) or ``"euler"`` (rates at k).

    Returns:
        x_{k+1} whose dynamic part is ``next_dynamic``.

    Shapes:
        state: (..., 12), next_dynamic: (..., 6)  ->  (..., 12)
    """
    _check_last_dim(state, STATE_DIM, "state")
    _check_last_dim(next_dynamic, DYNAMIC_DIM, "next_dynamic")
    if attitude_scheme not in ATTITUDE_SCHEMES:
        raise ValueError(
            f"kinematic_step.attitude_scheme: got {attitude_scheme!r}; use one of "
            f"{ATTITUDE_SCHEMES}."
        )
    state, next_dynamic = torch.broadcast_tensors(state, _pad_like(next_dynamic, state))
    next_dynamic = next_dynamic[..., :DYNAMIC_DIM]
    euler0, pos0 = state[..., 6:9], state[..., 9:12]
    rate0 = euler_rates(euler0, state[..., 3:6])
    predictor = euler0 + dt * rate0
    if attitude_scheme == "euler":
        euler1 = predictor
    else:
        euler1 = euler0 + 0.5 * dt * (rate0 + euler_rates(predictor, next_dynamic[..., 3:6]))
    vel0 = ned_velocity(euler0, state[..., 0:3])
    vel1 = ned_velocity(euler1, next_dynamic[..., 0:3])
    pos1 = pos0 + 0.5 * dt * (vel0 + vel1)
    return torch.cat((next_dynamic, euler1, pos1), dim=-1)


def _pad_like(dynamic: Tensor, state: Tensor) -> Tensor:
    """Pad (..., 6) to (..., 12) with zeros so it broadcasts against the state's batch shape."""
    pad = dynamic.new_zeros((*dynamic.shape[:-1], STATE_DIM - DYNAMIC_DIM))
    return torch.cat((dynamic, pad), dim=-1)


def _check_last_dim(x: Tensor, size: int, name: str) -> None:
    """Raise a clear error unless the last axis of `x` has `size` channels."""
    if x.dim() == 0 or x.shape[-1] != size:
        raise ValueError(
            f"{name}: expected a last dimension of {size} channels, got shape "
            f"{tuple(x.shape)}; pass tensors shaped (..., {size}) in ustar.types order."
        )
