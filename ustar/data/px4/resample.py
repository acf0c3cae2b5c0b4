"""Clocks: each topic's timestamps cleaned, then every topic on one common clock (SPEC §5).

A topic's time base is PX4's ``timestamp_sample`` where logged and non-zero, else
``timestamp``; rows with no time, duplicates and rows that go back in time are dropped and
counted. The common clock is the absolute ``1/rate`` lattice over the span every topic
covers; continuous signals are interpolated, actuators held, and each tick records
whether each topic was fresh there (its gap within the topic's tolerance).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Series:
    """One topic instance with a cleaned, strictly increasing clock."""

    t_us: np.ndarray  # (N,) int64
    data: dict[str, np.ndarray]
    counts: dict[str, int] = field(default_factory=dict)

    def fields(self, names: Sequence[str]) -> np.ndarray:
        """Scalar fields side by side as (N, len(names)) float64."""
        return np.stack([self.data[n].astype(np.float64) for n in names], 1)

    def array(self, name: str) -> np.ndarray:
        """Array field ``name[0..n-1]`` as (N, n) float64 (n = 0 if not logged)."""
        cols: list[np.ndarray] = []
        while f"{name}[{len(cols)}]" in self.data:
            cols.append(self.data[f"{name}[{len(cols)}]"].astype(np.float64))
        return np.stack(cols, 1) if cols else np.zeros((self.t_us.shape[0], 0))


def clean_series(data: Mapping[str, np.ndarray], prefer_sample: bool) -> Series:
    """Time base from ``timestamp_sample`` (where non-zero) or ``timestamp``.

    Drops rows with no time, duplicates and rows that go back in time, counting each.
    """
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


def common_grid(clocks: Sequence[np.ndarray], rate_hz: float) -> np.ndarray | None:
    """Ticks (int64 us) on the absolute ``1/rate_hz`` lattice within the span every clock covers.

    None if the clocks do not overlap.
    """
    step = round(1e6 / rate_hz)
    lo = max(int(t[0]) for t in clocks)
    hi = min(int(t[-1]) for t in clocks)
    if hi <= lo:
        return None
    return np.arange(-(-lo // step) * step, hi + 1, step, dtype=np.int64)


@dataclass
class Resampled:
    """Indices of grid points into one topic and whether the topic is fresh there."""

    j: np.ndarray  # (G,) previous sample (t[j] <= g)
    alpha: np.ndarray  # (G,) interpolation weight towards j+1
    fresh: np.ndarray  # (G,) bool

    def next(self, n: int) -> np.ndarray:
        """The following sample of each tick's previous one (the last for the last), of `n`."""
        return np.minimum(self.j + 1, n - 1)

    def interp(self, values: np.ndarray) -> np.ndarray:
        """Linear interpolation of per-sample values (N,) or (N, C) at the grid."""
        j1 = self.next(values.shape[0])
        a = self.alpha if values.ndim == 1 else self.alpha[:, None]
        return (1.0 - a) * values[self.j] + a * values[j1]

    def interp_quaternion(self, q: np.ndarray) -> np.ndarray:
        """Unit quaternions (N, 4) at the grid.

        The neighbours are put in one hemisphere, interpolated linearly and normalised.
        """
        qa, qb = q[self.j], q[self.next(q.shape[0])]
        qb = np.where((np.sum(qa * qb, 1) < 0)[:, None], -qb, qb)  # same hemisphere
        q_g = (1 - self.alpha[:, None]) * qa + self.alpha[:, None] * qb
        q_g /= np.linalg.norm(q_g, axis=1, keepdims=True).clip(1e-12)
        return q_g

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


#: Topic keys whose values are held between samples (actuators hold their last command).
HELD_TOPICS = frozenset({"servos", "motors"})


@dataclass
class OnGrid:
    """A log's signals on the common clock, still in PX4's frames and channels."""

    t_us: np.ndarray  # (G,) int64 ticks
    v_ned: np.ndarray  # (G, 3) vehicle_local_position vx, vy, vz
    pos: np.ndarray  # (G, 3) vehicle_local_position x, y, z
    q: np.ndarray  # (G, 4) vehicle_attitude q (FRD body -> NED), unit
    rates: np.ndarray  # (G, 3) vehicle_angular_velocity xyz
    wind: np.ndarray  # (G, 2) horizontal wind north, east
    servo: np.ndarray  # (G, n) held actuator_servos controls, every logged channel
    motor: np.ndarray  # (G, m) held actuator_motors controls of the propulsion motors


def on_grid(series: Mapping[str, Series], at: Mapping[str, Resampled], grid: np.ndarray,
            servo: np.ndarray, motor: np.ndarray, motors: Sequence[int],
            wind_fields: tuple[str, str]) -> OnGrid:
    """Interpolate the continuous topics and hold the actuators at the ticks.

    Args:
        series: the cleaned topics by key.
        at: each topic's `resample` onto `grid`.
        grid: the ticks.
        servo: the actuator array field (N, n) of the servo topic.
        motor: the actuator array field (N, n) of the motor topic.
        motors: indices of the propulsion motors in `motor`.
        wind_fields: the north and east wind fields of the wind topic.
    """
    lp, r_lp = series["local_position"], at["local_position"]
    return OnGrid(
        t_us=grid,
        v_ned=r_lp.interp(lp.fields(("vx", "vy", "vz"))),
        pos=r_lp.interp(lp.fields(("x", "y", "z"))),
        q=at["attitude"].interp_quaternion(series["attitude"].array("q")),
        rates=at["rates"].interp(series["rates"].array("xyz")),
        wind=at["wind"].interp(series["wind"].fields(wind_fields)),
        servo=at["servos"].hold(servo),
        motor=at["motors"].hold(motor)[:, list(motors)],
    )
