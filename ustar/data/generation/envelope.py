"""Flight-envelope check of a generated episode: a violation is an error, never a bad file."""

from __future__ import annotations

from typing import Any

import numpy as np

from ustar.channels import ATTITUDE, DOWN_INDEX, STATE_NAMES, VELOCITY
from ustar.frames import KT, dcm_ned_to_body


class EnvelopeError(RuntimeError):
    """An episode left the configured flight envelope."""


def air_data(states: np.ndarray, wind: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angle of attack [rad] and true airspeed [m/s] from the states and the NED wind."""
    rot = dcm_ned_to_body(*states[:, ATTITUDE].T)                      # (T, 3, 3)
    air = states[:, VELOCITY] - np.einsum("tij,tj->ti", rot, wind)     # body, air-relative
    return np.arctan2(air[:, 2], air[:, 0]), np.linalg.norm(air, axis=1)


def check(spec: dict[str, Any], params: dict[str, Any], states: np.ndarray,
          wind: np.ndarray) -> None:
    """Raise `EnvelopeError` naming the episode, quantity, value, time and limit."""
    env = spec["envelope"]
    name = f"episode {params['episode_id']} ({params['subset']}, profile " \
           f"{params['profile']['name']})"
    if not np.isfinite(states).all():
        k = int(np.argmin(np.isfinite(states).all(axis=1)))
        raise EnvelopeError(f"{name}: non-finite state at t={k * spec['dt']:.2f} s")
    alpha, vt = air_data(states, wind)
    altitude = spec["trim"]["altitude_m"] - states[:, DOWN_INDEX]
    checks = [("alpha_deg", np.degrees(alpha), env["alpha_deg"]),
              ("airspeed_kt", vt / KT, env["airspeed_kt"]),
              ("altitude_m", altitude, env["altitude_m"]),
              ("max_abs_phi_deg", np.abs(np.degrees(states[:, STATE_NAMES.index("phi")])),
               [0.0, env["max_abs_phi_deg"]])]
    for label, values, (lo, hi) in checks:
        bad = (values < lo) | (values > hi)
        if bad.any():
            k = int(np.argmax(bad))
            raise EnvelopeError(f"{name}: {label}={values[k]:.3f} at t={k * spec['dt']:.2f} s "
                                f"is outside the envelope [{lo}, {hi}] (envelope.{label}); "
                                "the episode was not written")
