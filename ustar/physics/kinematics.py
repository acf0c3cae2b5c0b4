"""Rigid-body kinematics: Euler-angle rates, body-to-NED rotation, and the kinematic step.

Conventions (SPEC §1.1): body axes x forward, y right, z down; NED Earth axes; Euler angles
in the aerospace 3-2-1 order (psi about down, theta about the new y, phi about the new x).
``psi`` is kept unwrapped (continuous): nothing here ever wraps it.

Speed: these functions run several times per time step of every rollout and training batch,
at batch sizes where each torch op costs microseconds of dispatch, whatever its size. So the
attitude matrices are built with a handful of fused ops: the sines and cosines of all three
angles once, then every entry of R (body to NED), R^T and E (body rates to Euler-angle rates)
as a sum of two products of three factors gathered from one basis vector (`attitude_matrices`).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from ustar.types import ATTITUDE, DYNAMIC, DYNAMIC_DIM, POSITION_SLICE, RATES, STATE_DIM, VELOCITY

# Basis of `_basis`: cos(phi, theta, psi, 0), sin(phi, theta, psi, 0), 1/cos(theta).
_B = {name: i for i, name in enumerate(("cf", "ct", "cp", "one", "sf", "st", "sp", "zero", "ict"))}
_Term = tuple[str, str, str]
_0: _Term = ("zero", "one", "one")

#: Each matrix entry as ``first + sign * second`` of two three-factor products of the basis.
#: R (v_ned = R v_body), row-major:
_ROTATION: tuple[tuple[_Term, _Term, float], ...] = (
    (("ct", "cp", "one"), _0, 1.0),                     # ct cp
    (("sf", "st", "cp"), ("cf", "sp", "one"), -1.0),    # sf st cp - cf sp
    (("cf", "st", "cp"), ("sf", "sp", "one"), 1.0),     # cf st cp + sf sp
    (("ct", "sp", "one"), _0, 1.0),                     # ct sp
    (("sf", "st", "sp"), ("cf", "cp", "one"), 1.0),     # sf st sp + cf cp
    (("cf", "st", "sp"), ("sf", "cp", "one"), -1.0),    # cf st sp - sf cp
    (_0, ("st", "one", "one"), -1.0),                   # -st
    (("sf", "ct", "one"), _0, 1.0),                     # sf ct
    (("cf", "ct", "one"), _0, 1.0),                     # cf ct
)
#: E (euler_dot = E omega) = [[1, sf tan(theta), cf tan(theta)], [0, cf, -sf],
#: [0, sf/ct, cf/ct]]:
_EULER_RATES: tuple[tuple[_Term, _Term, float], ...] = (
    (("one", "one", "one"), _0, 1.0),
    (("sf", "st", "ict"), _0, 1.0),
    (("cf", "st", "ict"), _0, 1.0),
    (_0, _0, 1.0),
    (("cf", "one", "one"), _0, 1.0),
    (_0, ("sf", "one", "one"), -1.0),
    (_0, _0, 1.0),
    (("sf", "ict", "one"), _0, 1.0),
    (("cf", "ict", "one"), _0, 1.0),
)
_MATRICES = {
    "R": _ROTATION,
    "RT": tuple(_ROTATION[3 * j + i] for i in range(3) for j in range(3)),  # transpose
    "E": _EULER_RATES,
}
_GATHER_CACHE: dict[tuple, tuple[Tensor, Tensor]] = {}


def _gather_plan(which: tuple[str, ...], x: Tensor) -> tuple[Tensor, Tensor]:
    """Basis positions (factor 3, term 2, entry 9 n) and second-term signs for `which`.

    Cached per device and dtype, and apart for inference mode (whose tensors autograd
    refuses).
    """
    key = (which, x.device, x.dtype, torch.is_inference_mode_enabled())
    plan = _GATHER_CACHE.get(key)
    if plan is None:
        entries = [e for name in which for e in _MATRICES[name]]
        index = torch.tensor(
            [[[_B[entry[term][factor]] for entry in entries] for term in range(2)]
             for factor in range(3)],
            dtype=torch.long,
        ).reshape(-1)
        sign = torch.tensor([entry[2] for entry in entries], dtype=x.dtype)
        plan = (index.to(x.device), sign.to(x.device))
        _GATHER_CACHE[key] = plan
    return plan


def _basis(euler: Tensor, with_ict: bool) -> Tensor:
    """(cos, sin of (phi, theta, psi, 0)[, 1/cos theta]): shape (..., 8 or 9)."""
    angles = F.pad(euler, (0, 1))  # the padded 0 gives the basis its exact 1 and 0
    cos = torch.cos(angles)
    if not with_ict:
        return torch.cat((cos, torch.sin(angles)), dim=-1)
    return torch.cat((cos, torch.sin(angles), cos[..., 1:2].reciprocal()), dim=-1)


def attitude_matrices(euler: Tensor, which: tuple[str, ...],
                      plan: tuple[Tensor, Tensor] | None = None) -> Tensor:
    """Stacked attitude matrices at `euler`: any of ``"R"``, ``"RT"`` and ``"E"``.

    ``"R"`` body to NED, ``"RT"`` NED to body, ``"E"`` body rates to Euler-angle rates
    (singular at theta = ±90 deg).

    Args:
        euler: (phi, theta, psi) [rad].
        which: the matrices, in output order.
        plan: ``_gather_plan(which, euler)``, looked up here when None (a compiled caller
            passes it in: the cache lookup cannot be traced).

    Returns:
        The matrices stacked on axis -3.

    Shapes:
        euler: (..., 3)  ->  (..., len(which), 3, 3)
    """
    n = 9 * len(which)
    index, sign = _gather_plan(which, euler) if plan is None else plan
    factors = _basis(euler, "E" in which).index_select(-1, index)
    terms = factors[..., : 2 * n] * factors[..., 2 * n : 4 * n] * factors[..., 4 * n :]
    entries = torch.addcmul(terms[..., :n], terms[..., n:], sign)
    return entries.view(*euler.shape[:-1], len(which), 3, 3)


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
    euler = torch.stack(torch.broadcast_tensors(phi, theta, psi), dim=-1)
    return attitude_matrices(euler, ("R",))[..., 0, :, :]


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
    e = attitude_matrices(euler, ("E",))[..., 0, :, :]
    return (e @ rates.unsqueeze(-1)).squeeze(-1)


def ned_velocity(euler: Tensor, uvw: Tensor) -> Tensor:
    """NED velocity R(phi, theta, psi) @ (u, v, w).

    Shapes:
        euler: (..., 3), uvw: (..., 3)  ->  (..., 3)
    """
    rot = attitude_matrices(euler, ("R",))[..., 0, :, :]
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
    if state.shape[:-1] != next_dynamic.shape[:-1]:
        batch = torch.broadcast_shapes(state.shape[:-1], next_dynamic.shape[:-1])
        state = state.expand(*batch, STATE_DIM)
        next_dynamic = next_dynamic.expand(*batch, DYNAMIC_DIM)
    euler0, pos0 = state[..., ATTITUDE], state[..., POSITION_SLICE]
    # R(x_k) @ (u, v, w)_k and E(x_k) @ (p, q, r)_k in one product
    mats0 = attitude_matrices(euler0, ("R", "E"))  # (..., 2, 3, 3)
    vec0 = state[..., DYNAMIC].unflatten(-1, (2, 3)).unsqueeze(-1)  # (uvw, pqr)
    vel0, rate0 = (mats0 @ vec0).squeeze(-1).unbind(-2)
    predictor = torch.add(euler0, rate0, alpha=dt)
    if attitude_scheme == "euler":
        euler1 = predictor
    else:
        rate1 = euler_rates(predictor, next_dynamic[..., RATES])
        euler1 = torch.add(euler0, rate0 + rate1, alpha=0.5 * dt)
    vel1 = ned_velocity(euler1, next_dynamic[..., VELOCITY])
    pos1 = torch.add(pos0, vel0 + vel1, alpha=0.5 * dt)
    return torch.cat((next_dynamic, euler1, pos1), dim=-1)


def _check_last_dim(x: Tensor, size: int, name: str) -> None:
    """Raise a clear error unless the last axis of `x` has `size` channels."""
    if x.dim() == 0 or x.shape[-1] != size:
        raise ValueError(
            f"{name}: expected a last dimension of {size} channels, got shape "
            f"{tuple(x.shape)}; pass tensors shaped (..., {size}) in ustar.types order."
        )
