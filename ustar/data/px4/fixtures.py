"""PX4 ULog fixtures built from an `Episode`, at PX4's logging rates (SPEC §5 tests).

An episode (50 Hz, ustar channels) becomes the topics a PX4 fixed-wing log holds:
``vehicle_local_position`` (NED position and velocity, 10 Hz), ``vehicle_attitude``
(quaternion FRD->NED, 20 Hz), ``vehicle_angular_velocity`` (50 Hz), ``actuator_servos``
and ``actuator_motors`` (10 Hz) and two ``airspeed_wind`` instances (1 Hz): a
sideslip-only one with a bias, which the converter must not pick, and one fused with an
airspeed sensor. The surface commands go through the inverse of the converter's mapping
with the ``CA_SV_CS*`` parameters written into the log, so a round trip tests the mapping.

`episode_topics` returns the rows, so a test can damage them (gaps, resets, NaN, zero
``timestamp_sample``) before `write_fixture` writes the file.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ustar.channels import CONTROL_NAMES, RATES, STATE_NAMES, VELOCITY, WIND_NAMES
from ustar.data.episodes import Episode
from ustar.data.px4.actuators import TORQUE_KEYS, surface_matrix
from ustar.data.px4.ulog_writer import ULogWriter, field_dtype
from ustar.frames import euler_to_quaternion, quaternion_to_dcm

GRAVITY_MPS2 = 9.80665

U64, F32, U8 = "uint64_t", "float", "uint8_t"
#: Field layouts of the PX4 topics the fixtures log (a subset of each PX4 msg/ definition,
#: in PX4's order; readers address fields by name).
PX4_FORMATS: dict[str, list[tuple[str, str]]] = {
    "vehicle_local_position": [
        (U64, "timestamp"), (U64, "timestamp_sample"), ("bool", "xy_valid"),
        ("bool", "z_valid"), ("bool", "v_xy_valid"), ("bool", "v_z_valid"), (F32, "x"),
        (F32, "y"), (F32, "z"), (U8, "xy_reset_counter"), (U8, "z_reset_counter"),
        (F32, "vx"), (F32, "vy"), (F32, "vz"), (U8, "vxy_reset_counter"),
        (U8, "vz_reset_counter"), (F32, "heading"), (U8, "heading_reset_counter"),
        ("uint8_t[3]", "_padding0"),
    ],
    "vehicle_attitude": [
        (U64, "timestamp"), (U64, "timestamp_sample"), ("float[4]", "q"),
        ("float[4]", "delta_q_reset"), (U8, "quat_reset_counter"), ("uint8_t[7]", "_padding0"),
    ],
    "vehicle_angular_velocity": [
        (U64, "timestamp"), (U64, "timestamp_sample"), ("float[3]", "xyz"),
        ("float[3]", "xyz_derivative"),
    ],
    "actuator_servos": [(U64, "timestamp"), (U64, "timestamp_sample"), ("float[8]", "control")],
    "actuator_motors": [
        (U64, "timestamp"), (U64, "timestamp_sample"), ("uint16_t", "reversible_flags"),
        ("float[12]", "control"), ("uint8_t[2]", "_padding0"),
    ],
    "airspeed_wind": [
        (U64, "timestamp"), (U64, "timestamp_sample"), (F32, "windspeed_north"),
        (F32, "windspeed_east"), (F32, "variance_north"), (F32, "variance_east"),
        (F32, "tas_innov"), (F32, "tas_innov_var"), (F32, "tas_scale_raw"),
        (F32, "tas_scale_raw_var"), (F32, "tas_scale_validated"), (F32, "beta_innov"),
        (F32, "beta_innov_var"), (U8, "source"), ("uint8_t[7]", "_padding0"),
    ],
}  # fmt: skip


def topic_dtype(topic: str) -> np.dtype:
    """Packed row dtype of a fixture topic (trailing padding excluded, as logged)."""
    fields = list(PX4_FORMATS[topic])
    while fields[-1][1].startswith("_padding"):
        fields.pop()
    return field_dtype(fields)


@dataclass
class FixtureLog:
    """The content of a fixture log: topic rows per instance, parameters and infos."""

    topics: dict[str, dict[int, np.ndarray]]
    params: dict[str, int | float] = field(default_factory=dict)
    info: dict[str, str | int | float] = field(default_factory=dict)
    formats: dict[str, list[tuple[str, str]]] = field(default_factory=lambda: dict(PX4_FORMATS))


def surface_params(surfaces: Sequence[Mapping[str, float]], prefix: str = "CA_SV_CS",
                   count_param: str = "CA_SV_CS_COUNT") -> dict[str, int | float]:
    """``CA_SV_CS*`` parameters for a list of surfaces ``{type, trq_r, trq_p, trq_y, trim}``."""
    params: dict[str, int | float] = {count_param: len(surfaces)}
    for i, s in enumerate(surfaces):
        params[f"{prefix}{i}_TYPE"] = int(s.get("type", 0))
        for key in (*TORQUE_KEYS, "trim"):
            params[f"{prefix}{i}_{key.upper()}"] = float(s.get(key, 0.0))
    return params


def _sample(t_src: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Channel-wise linear interpolation of (T, C) values at times t."""
    return np.stack([np.interp(t, t_src, values[:, c]) for c in range(values.shape[1])], 1)


def _times_us(start_us: int, duration_s: float,
              rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Sample times (s from episode start) and their log timestamps (us since boot)."""
    n = int(np.floor(duration_s * rate_hz + 1e-9)) + 1
    t = np.arange(n) / rate_hz
    return t, start_us + np.round(t * 1e6).astype(np.uint64)


def episode_topics(episode: Episode, fixture: Mapping[str, Any], mapping: Mapping[str, Any],
                   surfaces: Sequence[Mapping[str, float]] | None = None) -> FixtureLog:
    """The PX4 topics of a fixture log of `episode`, at the given logging rates.

    Args:
        episode: any episode in ustar channels (50 Hz); position offsets are irrelevant.
        fixture: the fixture settings (``tests/px4_fixture.yaml``): ``rates_hz`` per topic
            key, ``start_us``, ``surfaces``, ``rotor_count``, ``beta_only_bias_mps``.
        mapping: the converter's ``mapping`` settings (``signs`` and the ``param_*``
            names), whose mapping the servo channels invert.
        surfaces: the airframe's surfaces (default ``fixture["surfaces"]``).

    Returns:
        The rows per topic and instance plus the ``CA_SV_CS*`` / ``CA_ROTOR_COUNT`` params.
    """
    surfaces = list(surfaces if surfaces is not None else fixture["surfaces"])
    rates = fixture["rates_hz"]
    start_us = int(fixture["start_us"])
    t_ep = episode.t - episode.t[0]
    duration = float(t_ep[-1])
    s = {n: episode.states[:, i] for i, n in enumerate(STATE_NAMES)}
    topics: dict[str, dict[int, np.ndarray]] = {}

    def rows(topic: str, rate_key: str) -> tuple[np.ndarray, np.ndarray]:
        t, stamp = _times_us(start_us, duration, float(rates[rate_key]))
        out = np.zeros(t.shape[0], topic_dtype(topic))
        out["timestamp"] = stamp
        out["timestamp_sample"] = stamp
        return t, out

    # Local position: NED velocity = R(body->NED) body velocity.
    euler = np.stack([s["phi"], s["theta"], s["psi"]], 1)
    dcm = quaternion_to_dcm(euler_to_quaternion(euler))  # (T, 3, 3) body -> NED
    v_ned = np.einsum("tij,tj->ti", dcm, episode.states[:, VELOCITY])
    pos = np.stack([s["pos_n"], s["pos_e"], s["pos_d"]], 1)
    t, lp = rows("vehicle_local_position", "local_position")
    for name, col in zip(("x", "y", "z"), _sample(t_ep, pos, t).T):
        lp[name] = col
    for name, col in zip(("vx", "vy", "vz"), _sample(t_ep, v_ned, t).T):
        lp[name] = col
    for flag in ("xy_valid", "z_valid", "v_xy_valid", "v_z_valid"):
        lp[flag] = 1
    psi_lp = np.interp(t, t_ep, s["psi"])
    lp["heading"] = np.angle(np.exp(1j * psi_lp))
    topics["vehicle_local_position"] = {0: lp}

    # Attitude at 20 Hz: Euler angles interpolated between episode samples (psi unwrapped).
    t, att = rows("vehicle_attitude", "attitude")
    att["q"] = euler_to_quaternion(_sample(t_ep, euler, t))
    topics["vehicle_attitude"] = {0: att}

    t, rat = rows("vehicle_angular_velocity", "rates")
    rat["xyz"] = _sample(t_ep, episode.states[:, RATES], t)
    topics["vehicle_angular_velocity"] = {0: rat}

    # Servos: u = pinv(E_n) (torque commands) + trim, the inverse of the converter's mapping.
    c = {n: episode.controls[:, i] for i, n in enumerate(CONTROL_NAMES)}
    E_n, trim = surface_matrix(surfaces)  # (3, n) roll/pitch/yaw rows normalised, (n,)
    signs = {a: float(mapping["signs"][a]) for a in ("aileron", "elevator", "rudder")}
    torque = np.stack([c["aileron"] / signs["aileron"], c["elevator"] / signs["elevator"],
                       c["rudder"] / signs["rudder"]], 1)  # (T, 3) in PX4 FRD
    servo = torque @ np.linalg.pinv(E_n).T + trim  # (T, n)
    t, sv = rows("actuator_servos", "servos")
    sv["control"][:, : servo.shape[1]] = _sample(t_ep, servo, t)
    sv["control"][:, servo.shape[1]:] = np.nan  # unused channels: NaN, as PX4 logs them
    topics["actuator_servos"] = {0: sv}

    t, mo = rows("actuator_motors", "motors")
    n_motor = int(fixture["rotor_count"])
    mo["control"][:] = np.nan
    mo["control"][:, :n_motor] = np.interp(t, t_ep, c["throttle"])[:, None]
    topics["actuator_motors"] = {0: mo}

    # Wind: instance 0 sideslip-only with a bias (not to be used), instance 1 airspeed-fused.
    w = {n: episode.wind[:, i] for i, n in enumerate(WIND_NAMES)}
    t, real = rows("airspeed_wind", "wind")
    real["windspeed_north"] = np.interp(t, t_ep, w["wind_n"])
    real["windspeed_east"] = np.interp(t, t_ep, w["wind_e"])
    real["source"] = 1
    beta = real.copy()
    beta["windspeed_north"] += float(fixture["beta_only_bias_mps"])
    beta["windspeed_east"] -= float(fixture["beta_only_bias_mps"])
    beta["source"] = 0
    topics["airspeed_wind"] = {0: beta, 1: real}

    params = surface_params(surfaces, str(mapping["param_prefix"]), str(mapping["param_count"]))
    params[str(mapping["param_rotor_count"])] = n_motor
    return FixtureLog(topics=topics, params=params,
                      info={"sys_name": "PX4", "ver_hw": "USTAR_FIXTURE"})


def write_fixture(path: str | os.PathLike[str], log: FixtureLog,
                  chunk_s: float = 1.0, start_us: int = 0) -> None:
    """Write a fixture log, rows interleaved in time chunks of `chunk_s` as a logger does.

    Args:
        path: the ``.ulg`` file to write.
        log: topics, parameters and infos (`episode_topics`, possibly modified).
        chunk_s: rows of all topics are written in time order per chunk of this length.
        start_us: the header's start time.
    """
    with ULogWriter(path, start_us) as w:
        for name in log.topics:
            w.add_format(name, log.formats[name])
        for key, value in log.info.items():
            w.add_info(key, value)
        for key, value in log.params.items():
            w.add_parameter(key, value)
        for name, instances in log.topics.items():
            for multi_id in sorted(instances):
                w.subscribe(name, multi_id)
        stamps = [r["timestamp"] for inst in log.topics.values() for r in inst.values()
                  if len(r)]
        if not stamps:
            return
        lo = int(min(int(s.min()) for s in stamps))
        step = max(1, int(chunk_s * 1e6))
        # Chunk of each row by the running maximum of its stamps: monotonic, so rows keep
        # their order in the file even where a test made the stamps non-monotonic.
        chunk_of = {(name, m): (np.maximum.accumulate(r["timestamp"].astype(np.int64)) - lo)
                    // step for name, inst in log.topics.items() for m, r in inst.items()}
        n_chunks = int(max(int(c[-1]) for c in chunk_of.values() if len(c))) + 1
        bounds = {key: np.searchsorted(c, np.arange(n_chunks + 1)) for key, c in chunk_of.items()}
        for k in range(n_chunks):
            for name, instances in log.topics.items():
                for multi_id in sorted(instances):
                    a, b = bounds[(name, multi_id)][k : k + 2]
                    if b > a:
                        w.write_data(name, instances[multi_id][a:b], multi_id)
            w.write_sync()


def synthetic_episode(settings: Mapping[str, float], duration_s: float, rate_hz: float = 50.0,
                      episode_id: int = 0) -> Episode:
    """A smooth, kinematically consistent episode without JSBSim (fast tests, benchmark).

    Coordinated turns (yaw rate g tan(phi) / V), a pitch oscillation and elevator doublets;
    p, q, r follow from the Euler-angle rates, the NED velocity from the body velocity and
    attitude, and the position is its trapezoidal integral (as SPEC §1.1).

    Args:
        settings: the flight (``synthetic`` in ``tests/px4_fixture.yaml``): airspeed, bank,
            pitch, doublet, throttle and wind amplitudes and periods.
        duration_s: episode length.
        rate_hz: sample rate.
        episode_id: id of the returned episode.
    """
    sy = {k: float(v) for k, v in settings.items()}
    dt = 1.0 / float(rate_hz)
    t = np.arange(round(duration_s / dt) + 1) * dt
    two_pi = 2.0 * np.pi
    wb, wp = two_pi / sy["bank_period_s"], two_pi / sy["pitch_period_s"]
    V = sy["airspeed_mps"]
    phi = sy["bank_rad"] * np.sin(wb * t)
    theta = sy["pitch_rad"] + sy["pitch_amp_rad"] * np.sin(wp * t)
    dphi = sy["bank_rad"] * wb * np.cos(wb * t)
    dtheta = sy["pitch_amp_rad"] * wp * np.cos(wp * t)
    dpsi = GRAVITY_MPS2 * np.tan(phi) / V
    psi = np.concatenate([[0.0], np.cumsum(0.5 * (dpsi[1:] + dpsi[:-1]) * dt)])
    # Euler-angle rates -> body rates (ZYX kinematics).
    p = dphi - dpsi * np.sin(theta)
    q = dtheta * np.cos(phi) + dpsi * np.sin(phi) * np.cos(theta)
    r = -dtheta * np.sin(phi) + dpsi * np.cos(phi) * np.cos(theta)
    u = V * (1.0 + 0.02 * np.sin(0.3 * t))
    v = 0.3 * np.sin(0.7 * t)
    w = V * 0.05 * (1.0 + 0.2 * np.cos(wp * t))
    body = np.stack([u, v, w], 1)
    dcm = quaternion_to_dcm(euler_to_quaternion(np.stack([phi, theta, psi], 1)))
    v_ned = np.einsum("tij,tj->ti", dcm, body)
    pos = np.concatenate([np.zeros((1, 3)),
                          np.cumsum(0.5 * (v_ned[1:] + v_ned[:-1]) * dt, axis=0)])
    states = np.column_stack([u, v, w, p, q, r, phi, theta, psi, pos])
    phase = np.mod(t, sy["doublet_every_s"])
    doublet = sy["doublet_amp"] * (np.where(phase < 1.0, 1.0, 0.0) - np.where(
        (phase >= 1.0) & (phase < 2.0), 1.0, 0.0))
    controls = np.column_stack([
        -0.05 + doublet,                                        # elevator (nose-up trim)
        0.3 * phi / max(sy["bank_rad"], 1e-9) * 0.5,            # aileron follows the bank
        0.05 * np.sin(0.9 * t),                                 # rudder
        sy["throttle"] + sy["throttle_amp"] * np.sin(0.2 * t),  # throttle
    ])
    ww = two_pi / sy["wind_period_s"]
    wind = np.column_stack([sy["wind_n_mps"] + sy["wind_amp_mps"] * np.sin(ww * t),
                            sy["wind_e_mps"] + sy["wind_amp_mps"] * np.cos(ww * t),
                            np.zeros_like(t)])
    params: dict[str, Any] = {"kind": "synthetic", "duration_s": float(duration_s)}
    return Episode(id=episode_id, subset="synthetic", t=t, states=states,
                   controls=controls, wind=wind, params=params)
