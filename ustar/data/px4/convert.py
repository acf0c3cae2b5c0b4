"""PX4 ULog -> ustar episodes (SPEC §5).

For each log, in sorted file-name order: check its structure (truncation), read the needed
topics with pyulog, pick one instance per topic, clean each topic's clock, map the
actuators through the logged control-allocation parameters, resample everything onto one
50 Hz clock (continuous signals interpolated, actuators held), split at gaps, resets,
invalid estimates, NaN actuators and low ground speed, keep the segments that are long
enough, and record every decision in the manifest. Nothing here looks at a model.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from ustar.data.episodes import (
    FORMAT,
    MANIFEST,
    OBS_NAMES,
    Episode,
    atomic_write_json,
    episode_file,
    sha256_file,
    write_episode,
)
from ustar.frames import quaternion_to_dcm, quaternion_to_euler

HEADER_SIZE = 16
MAGIC = b"ULog\x01\x12\x35"
AXES = ("aileron", "elevator", "rudder")  # rows of the surface matrix: roll, pitch, yaw
TORQUE_KEYS = ("trq_r", "trq_p", "trq_y")


class ConversionError(RuntimeError):
    """A log cannot be converted; the message names the file, what is wrong and the fix."""


# -- actuator mapping ---------------------------------------------------------------------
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


def surfaces_from_params(params: Mapping[str, Any],
                         mp: DictConfig) -> list[dict[str, float]] | None:
    """The ``CA_SV_CS*`` surfaces of a log, or None if it has no ``CA_SV_CS_COUNT``."""
    count_key, prefix = str(mp.param_count), str(mp.param_prefix)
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
class Mapping4:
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


def build_mapping(params: Mapping[str, Any], cfg: DictConfig, n_servo: int,
                  n_motor: int) -> Mapping4:
    """The actuator mapping of one log: its ``CA_*`` parameters or the config override.

    Raises:
        ConversionError: the channels do not fit (no parameters and no override, an axis
            in ``mapping.required_axes`` no channel acts on, or channels the log lacks).
    """
    mp = cfg.mapping
    logged = surfaces_from_params(params, mp)
    override = OmegaConf.to_container(mp.surfaces) if mp.surfaces is not None else None
    if mp.use_override not in ("when_missing", "always"):
        raise ConversionError(f"mapping.use_override={mp.use_override!r}; "
                              "use when_missing or always")
    if override is not None and (mp.use_override == "always" or logged is None):
        surfaces, source = [dict(s) for s in override], "override"  # type: ignore[union-attr,arg-type]
    elif logged is not None:
        surfaces, source = logged, "log"
    else:
        raise ConversionError(f"no {mp.param_count} parameter in the log and no "
                              "mapping.surfaces override; set mapping.surfaces=[...] "
                              "(one {trq_r,trq_p,trq_y,trim} per servo channel)")
    if len(surfaces) > n_servo:
        raise ConversionError(f"the mapping has {len(surfaces)} surfaces but actuator_servos "
                              f"logs only {n_servo} channels")
    E_n, trim = surface_matrix(surfaces)
    dead = [a for a, row in zip(AXES, E_n) if a in mp.required_axes and not np.any(row)]
    if dead:
        raise ConversionError(f"no servo channel acts on {dead} (surfaces {surfaces}); "
                              "this airframe does not fit mapping.required_axes")
    if mp.motors is not None:
        motors = [int(m) for m in mp.motors]
    elif str(mp.param_rotor_count) in params:
        motors = list(range(int(params[str(mp.param_rotor_count)])))
    else:
        raise ConversionError(f"no {mp.param_rotor_count} parameter in the log; set "
                              "mapping.motors=[indices of the propulsion motors]")
    if not motors or max(motors) >= n_motor:
        raise ConversionError(f"motor channels {motors} do not fit actuator_motors "
                              f"({n_motor} channels)")
    signs = np.array([float(mp.signs[a]) for a in AXES])
    return Mapping4(E_n=E_n, trim=trim, signs=signs, motors=motors, source=source,
                    surfaces=surfaces)


# -- file structure -----------------------------------------------------------------------
def scan_structure(path: Path) -> dict[str, Any]:
    """Walk the message headers of a ULog file: is it cut inside a message?

    pyulog stops silently at a cut-off message, so this is the only place truncation shows.

    Raises:
        ConversionError: the file is empty, too short or not a ULog file.
    """
    size = path.stat().st_size
    if size < HEADER_SIZE:
        raise ConversionError(f"{path}: {size} bytes, shorter than the 16-byte ULog header "
                              "(truncated or not a ULog file)")
    block = 1 << 22  # read in 4 MiB blocks: memory stays flat for 170 MB logs
    unpack = struct.Struct("<H").unpack_from
    with open(path, "rb") as fh:
        if fh.read(len(MAGIC)) != MAGIC:
            raise ConversionError(f"{path}: no ULog magic bytes; not a PX4 .ulg file")
        pos, n = HEADER_SIZE, 0  # pos: absolute offset of the next message header
        while pos + 3 <= size:
            fh.seek(pos)
            buf = fh.read(block)
            off = 0
            while off + 3 <= len(buf):
                off += 3 + unpack(buf, off)[0]
                n += 1
            pos += off
    return {"messages": n, "truncated": pos != size,
            "truncated_bytes": int(max(0, pos - size)) if pos > size else int(size - pos)}


# -- topics -------------------------------------------------------------------------------
@dataclass
class Series:
    """One topic instance with a cleaned, strictly increasing clock."""

    t_us: np.ndarray  # (N,) int64
    data: dict[str, np.ndarray]
    counts: dict[str, int] = field(default_factory=dict)

    def column(self, name: str) -> np.ndarray:
        """A field, rows aligned with `t_us`."""
        return self.data[name]


def clean_series(data: Mapping[str, np.ndarray], prefer_sample: bool) -> Series:
    """Time base from ``timestamp_sample`` (where non-zero) or ``timestamp``; drop rows with
    no time, duplicates and rows that go back in time, counting each."""
    stamp = np.asarray(data["timestamp"]).astype(np.int64)
    t = stamp.copy()
    counts = {"rows": int(t.shape[0]), "zero_timestamp_sample": 0}
    if prefer_sample and "timestamp_sample" in data:
        sample = np.asarray(data["timestamp_sample"]).astype(np.int64)
        zero = sample == 0
        counts["zero_timestamp_sample"] = int(zero.sum())
        t = np.where(zero, stamp, sample)
    keep = t > 0
    counts["zero_timestamp"] = int((~keep).sum())
    prev_max = np.maximum.accumulate(np.where(keep, t, 0))
    prev_max = np.concatenate([[0], prev_max[:-1]])
    counts["duplicates"] = int((keep & (t == prev_max)).sum())
    counts["out_of_order"] = int((keep & (t < prev_max)).sum())
    keep &= t > prev_max
    return Series(t_us=t[keep], data={k: np.asarray(v)[keep] for k, v in data.items()},
                  counts=counts)


def array_field(series: Series, name: str) -> np.ndarray:
    """Array field ``name[0..n-1]`` of a topic as (N, n)."""
    cols: list[np.ndarray] = []
    while f"{name}[{len(cols)}]" in series.data:
        cols.append(series.data[f"{name}[{len(cols)}]"].astype(np.float64))
    return np.stack(cols, 1) if cols else np.zeros((series.t_us.shape[0], 0))


def reset_epochs(series: Series, counters: Sequence[str]) -> np.ndarray:
    """Per row: how many resets (changes of any listed counter) happened up to it."""
    change = np.zeros(series.t_us.shape[0], dtype=np.int64)
    for name in counters:
        if name in series.data:
            c = series.data[name].astype(np.int64)
            change[1:] += c[1:] != c[:-1]
    return np.cumsum(change > 0)


@dataclass
class Resampled:
    """Indices of grid points into one topic and whether the topic is fresh there."""

    j: np.ndarray  # (G,) previous sample (t[j] <= g)
    alpha: np.ndarray  # (G,) interpolation weight towards j+1
    fresh: np.ndarray  # (G,) bool

    def interp(self, values: np.ndarray) -> np.ndarray:
        """Linear interpolation of per-sample values (N,) or (N, C) at the grid."""
        j1 = np.minimum(self.j + 1, values.shape[0] - 1)
        a = self.alpha if values.ndim == 1 else self.alpha[:, None]
        return (1.0 - a) * values[self.j] + a * values[j1]

    def hold(self, values: np.ndarray) -> np.ndarray:
        """Zero-order hold: the latest sample at or before each grid point."""
        return values[self.j]


def resample(t_us: np.ndarray, grid: np.ndarray, tol_us: float, held: bool) -> Resampled:
    """Where each grid point falls in a topic's clock, and whether the gap is bridgeable.

    Interpolated topics need both neighbours within `tol_us` of each other (or an exact
    sample); held topics need the latest sample to be at most `tol_us` old.
    """
    n = t_us.shape[0]
    j = np.searchsorted(t_us, grid, side="right") - 1
    before = j < 0
    j = np.clip(j, 0, n - 1)
    j1 = np.minimum(j + 1, n - 1)
    exact = t_us[j] == grid
    span = (t_us[j1] - t_us[j]).astype(np.float64)
    alpha = np.divide((grid - t_us[j]).astype(np.float64), span, out=np.zeros(grid.shape),
                      where=span > 0)
    alpha = np.where(exact, 0.0, np.clip(alpha, 0.0, 1.0))
    if held:
        fresh = (grid - t_us[j]) <= tol_us
    else:
        fresh = exact | ((j1 > j) & (span <= tol_us) & (grid > t_us[j]) & (grid < t_us[j1]))
    return Resampled(j=j, alpha=alpha, fresh=fresh & ~before)


def runs(mask: np.ndarray, breaks: np.ndarray) -> list[tuple[int, int]]:
    """Maximal [start, stop) runs of True in `mask`, also cut before every True in `breaks`."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    out: list[tuple[int, int]] = []
    for a, b in zip(edges[::2], edges[1::2]):
        cuts = [int(a), *(int(k) for k in np.flatnonzero(breaks[a + 1 : b]) + a + 1), int(b)]
        out.extend(zip(cuts[:-1], cuts[1:]))
    return out


# -- one log ------------------------------------------------------------------------------
@dataclass
class Segment:
    """One kept segment of a log, before it gets its episode id."""

    t: np.ndarray
    states: np.ndarray
    controls: np.ndarray
    wind: np.ndarray
    params: dict[str, Any]


@dataclass
class LogResult:
    """A log's manifest record and its kept segments."""

    record: dict[str, Any]
    segments: list[Segment] = field(default_factory=list)


def _pick_instances(ulog: Any, cfg: DictConfig, record: dict[str, Any]) -> dict[str, Any]:
    """One pyulog dataset per topic key; the wind instance must have a real airspeed source."""
    by_name: dict[str, dict[int, Any]] = {}
    for d in ulog.data_list:
        by_name.setdefault(d.name, {})[int(d.multi_id)] = d
    topics = cfg.topics
    missing = [f"{topics[k]} ({k})" for k in cfg.required if topics[k] not in by_name]
    if missing:
        raise ConversionError(f"required topics missing: {', '.join(missing)}; the log must "
                              "hold them (check the PX4 logger profile) or drop them from "
                              "`required` in conf/px4.yaml")
    chosen, inst = {}, {}
    for key in cfg.topics:
        name = topics[key]
        if name not in by_name:
            continue
        ids = sorted(by_name[name])
        if key == "wind":
            src = {m: int(np.bincount(by_name[name][m].data["source"].astype(np.int64)).argmax())
                   for m in ids}
            real = [m for m in ids if src[m] in cfg.wind.real_sources]
            if real:
                pick, why = real[0], f"first instance with a real airspeed source ({src[real[0]]})"
            elif cfg.wind.allow_beta_only:
                pick, why = ids[0], "no airspeed-fused instance: sideslip-only estimate used"
                record["issues"].append(f"{name}: {why}")
            else:
                raise ConversionError(
                    f"{name}: no instance with a real airspeed source (sources {src}, "
                    f"wanted one of {list(cfg.wind.real_sources)}); set "
                    "wind.allow_beta_only=true to use the sideslip-only estimate")
            inst[key] = {"available": ids, "used": pick, "sources": src, "why": why}
        else:
            pick = ids[0]
            inst[key] = {"available": ids, "used": pick,
                         "why": "only instance" if len(ids) == 1 else "lowest instance"}
            if len(ids) > 1:
                record["issues"].append(f"{name}: {len(ids)} instances {ids}; used {pick}")
        chosen[key] = by_name[name][pick]
    record["instances"] = inst
    return chosen


def convert_log(path: Path, cfg: DictConfig, name: str) -> LogResult:
    """Convert one ULog file into segments, recording every decision.

    Never raises for bad input: a log that cannot be used comes back with
    ``record["status"] == "excluded"`` and the reason.
    """
    from pyulog import ULog  # imported here: only the converter needs it

    record: dict[str, Any] = {"file": name, "path": str(path), "status": "excluded",
                              "reason": None, "issues": [], "segments": []}
    result = LogResult(record=record)
    try:
        record["sha256"] = sha256_file(path)
        record["size_bytes"] = int(path.stat().st_size)
        structure = scan_structure(path)
        record["structure"] = structure
        if structure["truncated"]:
            record["issues"].append(f"{path}: last message cut off "
                                    f"({structure['truncated_bytes']} bytes missing): truncated")
            if cfg.exclude_truncated:
                raise ConversionError(f"{path}: truncated (exclude_truncated=true)")
        try:
            ulog = ULog(str(path), message_name_filter_list=[cfg.topics[k] for k in cfg.topics],
                        disable_str_exceptions=True)
        except Exception as err:  # pyulog raises many types on malformed input
            raise ConversionError(f"{path}: pyulog cannot read it ({type(err).__name__}: "
                                  f"{err}); the file is corrupt or not a ULog log") from err
        if ulog.file_corruption:
            record["issues"].append(f"{path}: pyulog detected corruption (bytes skipped)")
            if cfg.exclude_corrupt:
                raise ConversionError(f"{path}: corrupt (pyulog skipped bytes); set "
                                      "exclude_corrupt=false to use what it could read")
        _convert_topics(ulog, cfg, path, result)
        record["status"] = "used" if result.segments else "excluded"
        if not result.segments:
            record["reason"] = "no segment passed the selection (see segments)"
    except ConversionError as err:
        record["reason"] = str(err)
    except OSError as err:
        record["reason"] = f"{path}: cannot read ({err})"
    except (KeyError, ValueError, IndexError) as err:
        # e.g. a topic logged with an older PX4 message definition that lacks a field
        record["reason"] = (f"{path}: unexpected log content ({type(err).__name__}: {err}); "
                            "check the topic fields against conf/px4.yaml")
    return result


def _convert_topics(ulog: Any, cfg: DictConfig, path: Path, result: LogResult) -> None:
    record = result.record
    chosen = _pick_instances(ulog, cfg, record)
    series: dict[str, Series] = {}
    record["counts"] = {}
    for key, d in chosen.items():
        s = clean_series(d.data, bool(cfg.prefer_timestamp_sample))
        if s.t_us.shape[0] < 2:
            raise ConversionError(f"{path}: topic {d.name} has {s.t_us.shape[0]} usable rows")
        series[key] = s
        record["counts"][d.name] = s.counts
        for what in ("zero_timestamp_sample", "zero_timestamp", "duplicates", "out_of_order"):
            if s.counts[what]:
                verb = "fell back to timestamp" if what == "zero_timestamp_sample" else "dropped"
                record["issues"].append(f"{d.name}: {s.counts[what]} rows with {what} ({verb})")
    servo = array_field(series["servos"], "control")
    motor = array_field(series["motors"], "control")
    mapping = build_mapping(ulog.initial_parameters, cfg, servo.shape[1], motor.shape[1])
    record["mapping"] = mapping.record()
    changed = sorted({k for _, k, _ in ulog.changed_parameters
                      if k.startswith(str(cfg.mapping.param_prefix))})
    if changed:
        record["issues"].append(f"parameters changed in flight (initial values used): {changed}")

    # Common clock on the absolute 1/rate lattice, over the span every topic covers.
    step = round(1e6 / float(cfg.rate_hz))
    lo = max(int(s.t_us[0]) for s in series.values())
    hi = min(int(s.t_us[-1]) for s in series.values())
    if hi <= lo:
        raise ConversionError(f"{path}: the topics do not overlap in time")
    grid = np.arange(-(-lo // step) * step, hi + 1, step, dtype=np.int64)
    held = {"servos", "motors"}
    rs = {k: resample(s.t_us, grid, float(cfg.gap_tolerance_s[k]) * 1e6, k in held)
          for k, s in series.items()}
    invalid: dict[str, np.ndarray] = {f"stale_{k}": ~r.fresh for k, r in rs.items()}

    lp, att = series["local_position"], series["attitude"]
    flags = np.ones(lp.t_us.shape[0], dtype=bool)
    for f in cfg.validity_flags:
        if f in lp.data:
            flags &= lp.data[f].astype(bool)
    r_lp, r_att = rs["local_position"], rs["attitude"]
    j1 = np.minimum(r_lp.j + 1, lp.t_us.shape[0] - 1)
    invalid["estimate_invalid"] = ~(flags[r_lp.j] & np.where(r_lp.alpha > 0, flags[j1], True))
    breaks = np.zeros(grid.shape[0], dtype=bool)
    reset_mask = np.zeros(grid.shape[0], dtype=bool)
    for key, r in (("local_position", r_lp), ("attitude", r_att)):
        ep = reset_epochs(series[key], list(cfg.reset_counters.get(key, [])))
        e0, e1 = ep[r.j], ep[np.minimum(r.j + 1, ep.shape[0] - 1)]
        reset_mask |= (r.alpha > 0) & (e0 != e1)  # interpolating across a reset
        breaks[1:] |= e0[1:] != e0[:-1]
    invalid["reset"] = reset_mask

    servo_g = rs["servos"].hold(servo)
    motor_g = rs["motors"].hold(motor)[:, mapping.motors]
    used = servo_g[:, mapping.servo_channels()]
    invalid["actuator_nan"] = ~(np.isfinite(used).all(1) & np.isfinite(motor_g).all(1))

    v_ned = r_lp.interp(np.stack([lp.column(c).astype(np.float64) for c in ("vx", "vy", "vz")], 1))
    pos = r_lp.interp(np.stack([lp.column(c).astype(np.float64) for c in ("x", "y", "z")], 1))
    speed = np.hypot(v_ned[:, 0], v_ned[:, 1])
    invalid["low_ground_speed"] = ~(speed >= float(cfg.min_ground_speed_mps))
    finite = np.isfinite(v_ned).all(1) & np.isfinite(pos).all(1)

    q = array_field(att, "q")
    qa, qb = q[r_att.j], q[np.minimum(r_att.j + 1, q.shape[0] - 1)]
    qb = np.where((np.sum(qa * qb, 1) < 0)[:, None], -qb, qb)  # same hemisphere
    q_g = (1 - r_att.alpha[:, None]) * qa + r_att.alpha[:, None] * qb
    q_g /= np.linalg.norm(q_g, axis=1, keepdims=True).clip(1e-12)
    rates = rs["rates"].interp(array_field(series["rates"], "xyz"))
    wind_s = series["wind"]
    wind = rs["wind"].interp(np.stack([wind_s.column(cfg.wind.field_north).astype(np.float64),
                                       wind_s.column(cfg.wind.field_east).astype(np.float64)], 1))
    finite &= np.isfinite(q_g).all(1) & np.isfinite(rates).all(1) & np.isfinite(wind).all(1)
    invalid["non_finite_state"] = ~finite

    bad = np.zeros(grid.shape[0], dtype=bool)
    for m in invalid.values():
        bad |= m
    record["invalid_samples"] = {k: int(m.sum()) for k, m in invalid.items()}
    record["grid"] = {"start_us": int(grid[0]), "stop_us": int(grid[-1]),
                      "samples": int(grid.shape[0])}
    min_len = int(np.ceil(float(cfg.min_segment_s) * float(cfg.rate_hz))) + 1
    controls3 = mapping.surfaces_to_controls(np.nan_to_num(servo_g[:, : mapping.E_n.shape[1]]))
    throttle = motor_g.mean(1)
    euler = quaternion_to_euler(q_g)
    dcm = quaternion_to_dcm(q_g)
    v_body = np.einsum("tji,tj->ti", dcm, v_ned)  # R^T v: NED -> body
    for a, b in runs(~bad, breaks):
        seg: dict[str, Any] = {"start_us": int(grid[a]), "stop_us": int(grid[b - 1]),
                               "samples": b - a}
        if b - a < min_len:
            seg.update(kept=False, reason=f"{b - a} samples < minimum {min_len} "
                                          f"(min_segment_s={cfg.min_segment_s})")
            record["segments"].append(seg)
            continue
        sl = slice(a, b)
        eul = euler[sl].copy()
        # Unwrapped, starting in [0, 2 pi) like the simulator's heading (SPEC §1.2).
        eul[:, 2] = np.unwrap(eul[:, 2]) + 2 * np.pi * (eul[0, 2] < 0)
        if cfg.position == "integrated":
            dt = np.diff(grid[sl]).astype(np.float64)[:, None] * 1e-6
            p = np.concatenate([np.zeros((1, 3)),
                                np.cumsum(0.5 * (v_ned[sl][1:] + v_ned[sl][:-1]) * dt, 0)])
        elif cfg.position == "logged":
            p = pos[sl] - pos[a]
        else:
            raise ConversionError(f"position={cfg.position!r}; use logged or integrated")
        states = np.column_stack([v_body[sl], rates[sl], eul, p])
        controls = np.column_stack([controls3[sl, 1], controls3[sl, 0], controls3[sl, 2],
                                    throttle[sl]])  # elevator, aileron, rudder, throttle
        wind3 = np.column_stack([wind[sl], np.zeros(b - a)])
        params = {
            "source_file": record["file"], "source_sha256": record["sha256"],
            "segment_start_us": seg["start_us"], "segment_stop_us": seg["stop_us"],
            "instances": {k: v["used"] for k, v in record["instances"].items()},
            "wind_source": record["instances"]["wind"]["sources"][
                record["instances"]["wind"]["used"]],
            "mapping_source": mapping.source, "position": str(cfg.position),
        }
        seg.update(kept=True, reason=None)
        record["segments"].append(seg)
        result.segments.append(Segment(t=(grid[sl] - grid[a]) * 1e-6, states=states,
                                       controls=controls, wind=wind3, params=params))


# -- a dataset ----------------------------------------------------------------------------
def find_logs(inputs: str | Sequence[str]) -> list[tuple[str, Path]]:
    """``(name, path)`` of every log, sorted by name: the deterministic processing order.

    Args:
        inputs: a folder (searched recursively for ``*.ulg``), a file, or a list of either.

    Raises:
        ConversionError: an input does not exist or nothing was found.
    """
    items = [inputs] if isinstance(inputs, str | os.PathLike) else list(inputs)
    found: list[tuple[str, Path]] = []
    for item in items:
        p = Path(str(item))
        if p.is_dir():
            found.extend((str(f.relative_to(p)), f) for f in p.rglob("*.ulg"))
        elif p.is_file():
            found.append((p.name, p))
        else:
            raise ConversionError(f"input={item}: no such file or folder")
    if not found:
        raise ConversionError(f"input={inputs}: no .ulg files found")
    return sorted(found, key=lambda x: (x[0], str(x[1])))


def convert_dataset(cfg: DictConfig, command: str | None = None) -> dict[str, Any]:
    """Convert logs into a ustar dataset folder and return its manifest.

    Args:
        cfg: the composed ``px4`` config (``input``, ``root`` and the rest).
        command: the command line recorded as the manifest's ``regenerate`` hint.

    Raises:
        ConversionError: bad ``input``/``root``, or an existing dataset without
            ``overwrite=true``. Bad logs never raise: they are excluded with a reason.
    """
    root = Path(str(cfg.root))
    logs = find_logs(cfg.input if isinstance(cfg.input, str)
                     else list(OmegaConf.to_container(cfg.input)))  # type: ignore[arg-type]
    old = root / MANIFEST
    if old.exists():
        if not cfg.overwrite:
            raise ConversionError(f"root={root} already holds a dataset; choose another root "
                                  "or pass overwrite=true")
        import json

        for entry in json.loads(old.read_text()).get("episodes", []):
            (root / entry["file"]).unlink(missing_ok=True)
    subset = str(cfg.subset)
    sources: list[dict[str, Any]] = []
    episodes: list[dict[str, Any]] = []
    for name, path in logs:
        res = convert_log(path, cfg, name)
        for seg_meta, seg in zip([s for s in res.record["segments"] if s["kept"]], res.segments):
            eid = len(episodes)
            ep = Episode(id=eid, subset=subset, t=seg.t, states=seg.states,
                         controls=seg.controls, wind=seg.wind, params=seg.params)
            # Observations: the estimator's states as they are; available wherever kept.
            ep.extra = {o: seg.states[:, i] for i, o in enumerate(OBS_NAMES)}
            ep.extra["obs_available"] = np.ones(seg.t.shape[0])
            rel = episode_file(subset, eid)
            digest = write_episode(root / rel, ep)
            seg_meta["episode_id"] = eid
            episodes.append({"id": eid, "subset": subset, "file": rel, "sha256": digest,
                             "params": seg.params})
        sources.append(res.record)
    conf = OmegaConf.to_container(cfg, resolve=True)
    assert isinstance(conf, dict)
    conf.pop("fixture", None)
    manifest = {
        "format": FORMAT, "kind": "px4", "subsets": [subset], "sources": sources,
        "episodes": episodes, "config": conf,
        "regenerate": command or f"python -m ustar.data.px4 input={cfg.input} root={root} "
                                 "overwrite=true",
    }
    atomic_write_json(root / MANIFEST, manifest)
    return manifest
