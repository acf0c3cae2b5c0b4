"""Segmentation: which ticks are usable, the runs between, and a run as ustar channels.

A tick is unusable when a topic is stale there, the estimate is flagged invalid, the
interpolation crosses a reset, a mapped actuator is NaN (disarmed), the ground speed is
below the flight threshold or a state is not finite; every reset also starts a new run.
Each reason is counted separately for the manifest. Nothing here looks at a model.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ustar.data.px4.actuators import ActuatorMapping
from ustar.data.px4.errors import ConversionError
from ustar.data.px4.resample import OnGrid, Resampled, Series
from ustar.frames import quaternion_to_dcm, quaternion_to_euler


def reset_epochs(series: Series, counters: Sequence[str]) -> np.ndarray:
    """Per row: how many resets (changes of any listed counter) happened up to it."""
    change = np.zeros(series.t_us.shape[0], dtype=np.int64)
    for name in counters:
        if name in series.data:
            c = series.data[name].astype(np.int64)
            change[1:] += c[1:] != c[:-1]
    return np.cumsum(change > 0)


def invalid_ticks(series: Mapping[str, Series], at: Mapping[str, Resampled], sig: OnGrid,
                  servo_channels: Sequence[int], validity_flags: Sequence[str],
                  reset_counters: Mapping[str, Sequence[str]],
                  min_ground_speed_mps: float) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Why each tick is unusable, and where a reset starts a new run.

    Args:
        series: the cleaned topics by key.
        at: their resampling onto the ticks.
        sig: the signals at the ticks.
        servo_channels: the servo channels the mapping uses (only these must be finite).
        validity_flags: ``vehicle_local_position`` flags that must be true.
        reset_counters: per topic key, the counters whose change is a reset.
        min_ground_speed_mps: slower ticks are not flight.

    Returns:
        ``(invalid, breaks)``: a (G,) bool mask per reason (``stale_<topic>``,
        ``estimate_invalid``, ``reset``, ``actuator_nan``, ``low_ground_speed``,
        ``non_finite_state``), and (G,) True where a new run must start.
    """
    n_ticks = sig.t_us.shape[0]
    invalid: dict[str, np.ndarray] = {f"stale_{k}": ~r.fresh for k, r in at.items()}
    lp, r_lp = series["local_position"], at["local_position"]
    flags = np.ones(lp.t_us.shape[0], dtype=bool)
    for f in validity_flags:
        if f in lp.data:
            flags &= lp.data[f].astype(bool)
    j1 = r_lp.next(lp.t_us.shape[0])
    invalid["estimate_invalid"] = ~(flags[r_lp.j] & np.where(r_lp.alpha > 0, flags[j1], True))
    breaks = np.zeros(n_ticks, dtype=bool)
    reset_mask = np.zeros(n_ticks, dtype=bool)
    for key in ("local_position", "attitude"):
        r = at[key]
        ep = reset_epochs(series[key], list(reset_counters.get(key, [])))
        e0, e1 = ep[r.j], ep[r.next(ep.shape[0])]
        reset_mask |= (r.alpha > 0) & (e0 != e1)  # interpolating across a reset
        breaks[1:] |= e0[1:] != e0[:-1]
    invalid["reset"] = reset_mask
    used = sig.servo[:, list(servo_channels)]
    invalid["actuator_nan"] = ~(np.isfinite(used).all(1) & np.isfinite(sig.motor).all(1))
    speed = np.hypot(sig.v_ned[:, 0], sig.v_ned[:, 1])
    invalid["low_ground_speed"] = ~(speed >= min_ground_speed_mps)
    finite = (np.isfinite(sig.v_ned).all(1) & np.isfinite(sig.pos).all(1)
              & np.isfinite(sig.q).all(1) & np.isfinite(sig.rates).all(1)
              & np.isfinite(sig.wind).all(1))
    invalid["non_finite_state"] = ~finite
    return invalid, breaks


def runs(mask: np.ndarray, breaks: np.ndarray) -> list[tuple[int, int]]:
    """Maximal [start, stop) runs of True in `mask`, also cut before every True in `breaks`."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    out: list[tuple[int, int]] = []
    for a, b in zip(edges[::2], edges[1::2]):
        cuts = [int(a), *(int(k) for k in np.flatnonzero(breaks[a + 1 : b]) + a + 1), int(b)]
        out.extend(zip(cuts[:-1], cuts[1:]))
    return out


@dataclass
class Segment:
    """One kept segment of a log, before it gets its episode id."""

    t: np.ndarray
    states: np.ndarray
    controls: np.ndarray
    wind: np.ndarray
    params: dict[str, Any]


@dataclass
class Channels:
    """The signals at every tick in ustar's frames and control order."""

    sig: OnGrid
    v_body: np.ndarray  # (G, 3) u, v, w
    euler: np.ndarray  # (G, 3) phi, theta, psi in (-pi, pi]
    controls: np.ndarray  # (G, 4) elevator, aileron, rudder, throttle


def ustar_channels(sig: OnGrid, mapping: ActuatorMapping) -> Channels:
    """Body velocity, ZYX Euler angles and the mapped controls at every tick.

    The body velocity is the NED velocity rotated into the body.
    """
    controls3 = mapping.surfaces_to_controls(np.nan_to_num(sig.servo[:, : mapping.E_n.shape[1]]))
    throttle = sig.motor.mean(1)
    dcm = quaternion_to_dcm(sig.q)
    v_body = np.einsum("tji,tj->ti", dcm, sig.v_ned)  # R^T v: NED -> body
    controls = np.column_stack([controls3[:, 1], controls3[:, 0], controls3[:, 2], throttle])
    return Channels(sig=sig, v_body=v_body, euler=quaternion_to_euler(sig.q), controls=controls)


def cut_segment(ch: Channels, a: int, b: int, position: str,
                params: dict[str, Any]) -> Segment:
    """Ticks [a, b) as a segment: time and position from its start, heading unwrapped.

    Args:
        ch: the channels at every tick.
        a: the run's first tick.
        b: the tick after the run's last.
        position: ``logged`` (the estimator's position) or ``integrated`` (trapezoid of the
            NED velocity, as the simulated episodes).
        params: the segment's ``Episode.params``.

    Raises:
        ConversionError: an unknown `position`.
    """
    sig, sl = ch.sig, slice(a, b)
    eul = ch.euler[sl].copy()
    # Unwrapped, starting in [0, 2 pi) like the simulator's heading (SPEC §1.2).
    eul[:, 2] = np.unwrap(eul[:, 2]) + 2 * np.pi * (eul[0, 2] < 0)
    if position == "integrated":
        dt = np.diff(sig.t_us[sl]).astype(np.float64)[:, None] * 1e-6
        p = np.concatenate([np.zeros((1, 3)),
                            np.cumsum(0.5 * (sig.v_ned[sl][1:] + sig.v_ned[sl][:-1]) * dt, 0)])
    elif position == "logged":
        p = sig.pos[sl] - sig.pos[a]
    else:
        raise ConversionError(f"position={position!r}; use logged or integrated")
    states = np.column_stack([ch.v_body[sl], sig.rates[sl], eul, p])
    wind3 = np.column_stack([sig.wind[sl], np.zeros(b - a)])
    return Segment(t=(sig.t_us[sl] - sig.t_us[a]) * 1e-6, states=states,
                   controls=ch.controls[sl], wind=wind3, params=params)
