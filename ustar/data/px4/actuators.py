"""Actuator mapping: PX4 servo and motor channels -> ustar's four controls (SPEC §5).

The surfaces come from the logged control-allocation parameters ``CA_SV_CS<i>_*`` (or a
config override); each axis command is the normalised torque command of its channels,
with PX4's FRD signs turned into ustar's (c172x) command signs.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ustar.data.px4.errors import ConversionError

AXES = ("aileron", "elevator", "rudder")  # rows of the surface matrix: roll, pitch, yaw
TORQUE_KEYS = ("trq_r", "trq_p", "trq_y")


def surface_matrix(surfaces: Sequence[Mapping[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    """Normalised effectiveness rows and trims of the servo channels.

    Row a (roll, pitch, yaw) holds ``TRQ_a_i / sum_i |TRQ_a_i|``, so the axis command
    ``E_n[a] @ (servo - trim)`` is +-1 when every channel on that axis is at full travel.
    An axis no channel acts on stays a zero row.

    Returns:
        ``(E_n, trim)`` with shapes (3, n) and (n,).
    """
    E = np.array([[float(s.get(k) or 0.0) for s in surfaces] for k in TORQUE_KEYS]).reshape(
        3, len(surfaces))
    norm = np.abs(E).sum(axis=1, keepdims=True)
    E_n = np.divide(E, norm, out=np.zeros_like(E), where=norm > 0)
    trim = np.array([float(s.get("trim") or 0.0) for s in surfaces])
    return E_n, trim


def surfaces_from_params(params: Mapping[str, Any], count_key: str,
                         prefix: str) -> list[dict[str, float]] | None:
    """The ``<prefix><i>_*`` surfaces of a log, or None if it has no `count_key` parameter."""
    if count_key not in params:
        return None
    out = []
    for i in range(int(params[count_key])):
        entry = {"type": float(params.get(f"{prefix}{i}_TYPE", 0))}
        entry.update({k: float(params.get(f"{prefix}{i}_{k.upper()}", 0.0))
                      for k in (*TORQUE_KEYS, "trim")})
        out.append(entry)
    return out


@dataclass
class ActuatorMapping:
    """How actuator channels become the four ustar controls."""

    E_n: np.ndarray  # (3, n) normalised roll/pitch/yaw effectiveness of the servo channels
    trim: np.ndarray  # (n,)
    signs: np.ndarray  # (3,) PX4 FRD torque -> ustar command sign per axis
    motors: list[int]
    source: str  # "log" or "override"
    surfaces: list[dict[str, float]]

    def servo_channels(self) -> list[int]:
        """Servo channels that act on some axis (only these must be finite)."""
        return [int(i) for i in np.flatnonzero(np.abs(self.E_n).sum(axis=0) > 0)]

    def surfaces_to_controls(self, servo: np.ndarray) -> np.ndarray:
        """Servo controls (T, n) -> (T, 3) aileron, elevator, rudder in ustar's signs."""
        return ((servo - self.trim) @ self.E_n.T) * self.signs

    def record(self) -> dict[str, Any]:
        """JSON summary for the manifest."""
        return {"source": self.source, "surfaces": self.surfaces, "motors": self.motors,
                "signs": dict(zip(AXES, self.signs.tolist()))}


def build_mapping(params: Mapping[str, Any], cfg: Mapping[str, Any], n_servo: int,
                  n_motor: int) -> ActuatorMapping:
    """The actuator mapping of one log: its ``CA_*`` parameters or the config override.

    Args:
        params: the log's initial parameters.
        cfg: the converter settings (a dict or the composed ``px4`` config); only its
            ``mapping`` section is read.
        n_servo: servo channels logged in ``actuator_servos``.
        n_motor: motor channels logged in ``actuator_motors``.

    Raises:
        ConversionError: the channels do not fit (no parameters and no override, an axis
            in ``mapping.required_axes`` no channel acts on, or channels the log lacks).
    """
    mp = cfg["mapping"]
    logged = surfaces_from_params(params, str(mp["param_count"]), str(mp["param_prefix"]))
    override = mp["surfaces"]
    if mp["use_override"] not in ("when_missing", "always"):
        raise ConversionError(f"mapping.use_override={mp['use_override']!r}; "
                              "use when_missing or always")
    if override is not None and (mp["use_override"] == "always" or logged is None):
        surfaces, source = [dict(s) for s in override], "override"
    elif logged is not None:
        surfaces, source = logged, "log"
    else:
        raise ConversionError(f"no {mp['param_count']} parameter in the log and no "
                              "mapping.surfaces override; set mapping.surfaces=[...] "
                              "(one {trq_r,trq_p,trq_y,trim} per servo channel)")
    if len(surfaces) > n_servo:
        raise ConversionError(f"the mapping has {len(surfaces)} surfaces but actuator_servos "
                              f"logs only {n_servo} channels")
    E_n, trim = surface_matrix(surfaces)
    dead = [a for a, row in zip(AXES, E_n) if a in mp["required_axes"] and not np.any(row)]
    if dead:
        raise ConversionError(f"no servo channel acts on {dead} (surfaces {surfaces}); "
                              "this airframe does not fit mapping.required_axes")
    rotor_count = str(mp["param_rotor_count"])
    if mp["motors"] is not None:
        motors = [int(m) for m in mp["motors"]]
    elif rotor_count in params:
        motors = list(range(int(params[rotor_count])))
    else:
        raise ConversionError(f"no {rotor_count} parameter in the log; set "
                              "mapping.motors=[indices of the propulsion motors]")
    if not motors or max(motors) >= n_motor:
        raise ConversionError(f"motor channels {motors} do not fit actuator_motors "
                              f"({n_motor} channels)")
    signs = np.array([float(mp["signs"][a]) for a in AXES])
    return ActuatorMapping(E_n=E_n, trim=trim, signs=signs, motors=motors, source=source,
                           surfaces=surfaces)
