"""Reference frames, rotations and units: the one home of every frame convention (SPEC §1.1, §2).

Conventions: NED Earth axes; body axes x forward, y right, z down; Euler angles in the
aerospace 3-2-1 order (psi about down, theta about the new y, phi about the new x);
quaternions [w, x, y, z] rotate body (FRD) vectors into NED.

Heading frame (SPEC §2): dynamics are invariant to where the aircraft is and which way it
points in still air, so a network sees position and heading only relative to the current
sample k, and horizontal vectors (position offsets, wind, position increments, loss errors)
rotated by -psi_k about the down axis: "north" becomes "ahead" and "east" becomes "right".
The wind keeps its full information (its direction relative to the aircraft); the absolute
heading never reaches a network. The stateful encoder's increment frame (`increment_frame`)
keeps that invariance with each sample taken against its predecessor instead of the current
sample, so that encoded samples never have to be re-expressed.

Every function takes numpy arrays or torch tensors alike and returns the same type, and this
module imports neither torch nor anything of ustar's above the channel schema, so data tools
(generation, PX4 conversion) load it without torch. The fused attitude matrices of the
physics prior (`ustar.physics.kinematics`) are a speed-tuned torch form of the same R;
tests hold the two to each other.
"""

from __future__ import annotations

import sys
from types import ModuleType
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from ustar.channels import EAST_INDEX, HEADING_RELATIVE, NORTH_INDEX, PSI_INDEX

FT = 0.3048                 # m per ft
KT = 1852.0 / 3600.0        # m/s per kt
WGS84_A = 6378137.0         # m, semi-major axis (JSBSim's ellipsoid is WGS84)
WGS84_F = 1.0 / 298.257223563

if TYPE_CHECKING:
    import torch

#: numpy arrays or torch tensors: every heading-frame function returns the type it is given
Array = TypeVar("Array", np.ndarray, "torch.Tensor")


def _xp(x: Any) -> ModuleType:
    """The array library of `x`: torch for tensors (only if torch is loaded), else numpy."""
    torch = sys.modules.get("torch")
    if torch is not None and isinstance(x, torch.Tensor):
        return torch
    return np


# -- the heading frame --------------------------------------------------------------------
def rotate_ne(north: Array, east: Array, psi: Array, inverse: bool = False) -> tuple[Array, Array]:
    """Rotate horizontal NED components into the heading frame (ahead, right) of `psi`.

    ``inverse=True`` maps heading-frame components back to (north, east).
    """
    xp = _xp(psi)
    c, s = xp.cos(psi), xp.sin(psi)
    if inverse:
        return c * north - s * east, s * north + c * east
    return c * north + s * east, -s * north + c * east


def with_ne(x: Array, north: Array, east: Array, at: int) -> Array:
    """`x` with channels at, at+1 replaced (out of place: autograd-safe)."""
    xp = _xp(x)
    return xp.concatenate([x[..., :at], north[..., None], east[..., None],
                           x[..., at + 2:]], -1)


def _rotate_position(x: Array, psi: Array, inverse: bool = False) -> Array:
    """`x` (..., 12) with its (pos_n, pos_e) channels rotated by `rotate_ne`."""
    ne = rotate_ne(x[..., NORTH_INDEX], x[..., EAST_INDEX], psi, inverse)
    return with_ne(x, *ne, at=NORTH_INDEX)


def heading_frame(states: Array, wind: Array, reference: Array | None = None
                  ) -> tuple[Array, Array]:
    """States and wind of a history in the heading frame of its last sample or of `reference`.

    The last sample is the current one; `reference`, a state (..., 12), fixes the frame for
    every sample (the stateful encoder's rollout start sample).

    Shapes: states (..., H, 12), wind (..., H, 3) -> the same shapes.
    """
    xp = _xp(states)
    ref = states[..., -1:, :] if reference is None else reference[..., None, :]
    offset = xp.zeros_like(ref)
    offset[..., HEADING_RELATIVE] = ref[..., HEADING_RELATIVE]
    psi = ref[..., PSI_INDEX]
    rel = _rotate_position(states - offset, psi)
    return rel, with_ne(wind, *rotate_ne(wind[..., 0], wind[..., 1], psi), at=0)


def increment_frame(states: Array, wind: Array, previous: Array | None = None
                    ) -> tuple[Array, Array]:
    """States and wind of a history with each sample expressed against its predecessor.

    Heading and position (`HEADING_RELATIVE`) become the increments from the previous sample
    (`heading_frame_increment`: the horizontal step in the predecessor's heading frame); the
    wind is rotated into each sample's own heading frame; every other state stays as it is.
    Each sample depends only on itself and its predecessor, so a stateful encoder can append
    samples one at a time and never re-express what it has encoded, while every input stays
    in the range of a one-step increment however far a rollout runs (docs/training.md).

    `previous` (..., 12) is the sample before the history's first; without it the first
    sample, which has no predecessor in the window, takes its successor's increment (a
    history of at least 2 samples then).

    Shapes: states (..., H, 12), wind (..., H, 3) -> the same shapes.
    """
    xp = _xp(states)
    if previous is not None:
        before = xp.concatenate([previous[..., None, :], states[..., :-1, :]], -2)
        inc = heading_frame_increment(before, states)
    else:
        inc = heading_frame_increment(states[..., :-1, :], states[..., 1:, :])
        inc = xp.concatenate([inc[..., :1, :], inc], -2)
    rel = xp.concatenate([states[..., :HEADING_RELATIVE.start], inc[..., HEADING_RELATIVE],
                          states[..., HEADING_RELATIVE.stop:]], -1)
    psi = states[..., PSI_INDEX]
    return rel, with_ne(wind, *rotate_ne(wind[..., 0], wind[..., 1], psi), at=0)


def heading_frame_increment(current: Array, nxt: Array) -> Array:
    """x_{k+1} - x_k with the position increment in the heading frame of x_k.

    Shapes: current, nxt (..., 12) -> (..., 12).
    """
    return _rotate_position(nxt - current, current[..., PSI_INDEX])


def apply_increment(current: Array, delta: Array) -> Array:
    """Inverse of `heading_frame_increment`: x_k + the increment rotated back to NED."""
    return current + _rotate_position(delta, current[..., PSI_INDEX], inverse=True)


def heading_error(pred: Array, target: Array, current: Array) -> Array:
    """`pred - target` with the horizontal position error in the heading frame of `current`.

    Shapes: pred, target (B, ..., 12); current (B, 12).
    """
    err = pred - target
    psi = current[:, PSI_INDEX].reshape(-1, *([1] * (err.ndim - 2)))
    return _rotate_position(err, psi)


def ned_marginal_std(std: Array, psi: Array) -> Array:
    """Per-channel std with the horizontal position std turned from heading frame to NED.

    For independent ahead/right errors (sd a, r) the north and east marginals have
    var_n = c^2 a^2 + s^2 r^2 and var_e = s^2 a^2 + c^2 r^2 (exact marginals).
    Shapes: std (..., 12), psi (...,) -> (..., 12).
    """
    xp = _xp(std)
    c2, s2 = xp.cos(psi) ** 2, xp.sin(psi) ** 2
    a2, r2 = std[..., NORTH_INDEX] ** 2, std[..., EAST_INDEX] ** 2
    return with_ne(std, xp.sqrt(c2 * a2 + s2 * r2), xp.sqrt(s2 * a2 + c2 * r2), at=NORTH_INDEX)


# -- attitude -----------------------------------------------------------------------------
def unwrap_heading(psi: np.ndarray) -> np.ndarray:
    """A heading series with its 2 pi jumps removed, as every frame here expects it.

    A heading from atan2 or a quaternion (in (-pi, pi]) jumps by 2 pi where it crosses
    south; `heading_frame` subtracts headings, so a jump inside a history would read as a
    half turn. `numpy.unwrap` over the finite samples (non-finite ones stay, the steps across
    them joined); a series already unwrapped comes back unchanged.
    """
    out = np.array(psi, dtype=np.float64)
    finite = np.isfinite(out)
    out[finite] = np.unwrap(out[finite])
    return out


def heading_near(angle: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """`angle` moved by whole turns onto `reference`'s branch (within pi of it), sample-wise.

    An observed heading unwrapped on its own can sit a turn away from the true one (noise
    across +-pi at its first sample, a gap in a turn); this puts it beside the true heading.
    Non-finite samples stay.
    """
    angle, reference = np.asarray(angle, np.float64), np.asarray(reference, np.float64)
    return reference + np.angle(np.exp(1j * (angle - reference)))


def continuous_headings(columns: dict[str, np.ndarray]) -> None:
    """Unwrap a column mapping's ``psi`` and put its ``obs_psi`` beside it, in place.

    Where a user's data enters (`ustar.data.own.from_frames`, the Python API): a heading in
    (-pi, pi] becomes continuous, and its observation is kept within pi of it.
    """
    if "psi" in columns:
        columns["psi"] = unwrap_heading(columns["psi"])
        if "obs_psi" in columns:
            columns["obs_psi"] = heading_near(columns["obs_psi"], columns["psi"])


def dcm_ned_to_body(phi: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation from NED to body axes (3-2-1 Euler angles); its transpose is R."""
    cf, sf, ct, st, cp, sp = (np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta),
                              np.cos(psi), np.sin(psi))
    return np.stack([
        np.stack([ct * cp, ct * sp, -st], -1),
        np.stack([sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct], -1),
        np.stack([cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct], -1),
    ], -2)


def euler_to_quaternion(euler: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (T, 3) [phi, theta, psi] -> unit quaternions (T, 4) [w, x, y, z]."""
    h = 0.5 * np.asarray(euler, dtype=np.float64)
    cr, sr = np.cos(h[:, 0]), np.sin(h[:, 0])
    cp, sp = np.cos(h[:, 1]), np.sin(h[:, 1])
    cy, sy = np.cos(h[:, 2]), np.sin(h[:, 2])
    return np.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy], 1)


def quaternion_to_dcm(q: np.ndarray) -> np.ndarray:
    """Quaternions (T, 4) [w, x, y, z], body FRD -> NED, to rotation matrices (T, 3, 3)."""
    w, x, y, z = (q[:, i] for i in range(4))
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], 1)  # fmt: skip


def quaternion_to_euler(q: np.ndarray) -> np.ndarray:
    """Quaternions (T, 4) [w, x, y, z] -> ZYX Euler angles (T, 3), psi wrapped to (-pi, pi]."""
    w, x, y, z = (q[:, i] for i in range(4))
    phi = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    theta = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    psi = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([phi, theta, psi], 1)


# -- position -----------------------------------------------------------------------------
def geodetic_to_ned(lat: np.ndarray, lon: np.ndarray, h: np.ndarray) -> np.ndarray:
    """(T, 3) local NED position [m] relative to the first sample, along the WGS84 surface.

    North and east are arc lengths (meridian and prime-vertical radii at the mid-point of
    each sample interval, plus altitude), down is minus the altitude change: the frame in
    which integrating the NED velocity gives the position (no tangent-plane curvature drop,
    which would be about 0.3 m after 2 km).
    """
    e2 = WGS84_F * (2.0 - WGS84_F)
    lat_m, h_m = 0.5 * (lat[1:] + lat[:-1]), 0.5 * (h[1:] + h[:-1])
    w = np.sqrt(1.0 - e2 * np.sin(lat_m) ** 2)
    r_meridian = WGS84_A * (1.0 - e2) / w**3
    r_normal = WGS84_A / w
    steps = np.stack([(r_meridian + h_m) * np.diff(lat),
                      (r_normal + h_m) * np.cos(lat_m) * np.diff(lon),
                      -np.diff(h)], axis=1)
    return np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])
