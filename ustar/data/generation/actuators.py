"""Command path between the controls the model sees and what JSBSim gets (SPEC §1.2, §1.5).

Two stages, both computed on the whole precomputed command sequence (commands do not
depend on the state, so nothing here needs the simulator):

1. `delay_line`: a d-sample FIFO, filled with the trim command, shifts every channel by
   exactly d steps (no JSBSim property delays controls).
2. `compensate`: the c172x elevator and aileron actuators have hysteresis (backlash)
   AFTER their lag / rate limit (c172x.xml <flight_control>, JSBSim FGActuator::Run:
   input -> lag -> rate limit -> hysteresis -> bias -> clip). Left alone, a doublet leaves
   the elevator stuck up to 0.05 rad off trim. The compensation chooses the written
   command so that each surface equals the *ideal* surface: the same chain with the
   hysteresis width set to 0, driven by the command. `SurfaceChain.simulate` is an exact
   model of the JSBSim chain (tests check it against JSBSim to rounding).

How the compensation works (per surface, in the radian domain after the aerosurface
scale, where the chain is linear except for the rate limit and the hysteresis):

- The ideal hysteresis input T (the lagged / rate-limited control, no backlash) moves in a
  direction s in {-1, 0, +1}. A hysteresis element whose input is T + s*half outputs T
  exactly as long as s holds (half = half the band width).
- Without a lag the written control is simply T + s*half. A rate limiter passes it where
  it can; where it cannot (an aileron doublet reversal: the band jump on top of a
  rate-limited target) `compensate` steps limiter and band of every chain of the channel
  and writes the command with the smallest worst surface error, until the state is back
  where the vectorised solution assumes.
- With a lag (Tustin, JSBSim's coefficients ca, cb) the written control is X + e with
  X the command's control and e an offset sequence; by linearity the lagged offset is
  lag(e) and it must equal s*half. Between reversals e = s*half. A reversal leaves the
  lag's internal state inconsistent with the new direction; two ways out:
  *exact* (lagged offset = s*half at once: no surface error, but the inverse lag has a
  marginal mode, so the written command alternates about the steady value while the
  inconsistency remains) and *deadbeat* (the offset that makes the lag state consistent
  in one step: the surface holds its previous value for that step, an error of |dT|).
  The deadbeat is taken on a step where it holds the surface (the right sign of the
  inconsistency) and |dT| <= settle_tol_rad or |dT| is no larger than two steps later
  (the next step of the right sign); at a smooth reversal that is the reversal step
  itself, after a doublet edge a few steps later, once the lag transient of the ideal
  surface has decayed. A hold beyond the full band would move the surface backwards, so
  larger inconsistencies are removed a band at a time.
- Chains sharing one command (the two ailerons) are combined weighted by their scale
  slopes: the effective aileron is exact, each aileron is off by half a band times the
  relative slope difference while it moves.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.signal import lfilter

DEG_GAIN = 0.01745  # the c172x aerosurface_scale gain (deg -> rad), as written in c172x.xml
#: a change of the ideal surface smaller than this [rad] is no motion (rounding noise)
MOTION_EPS = 1e-12


def delay_line(commands: np.ndarray, delay: int, fill: np.ndarray) -> np.ndarray:
    """Pass a (T, C) command sequence through a FIFO of `delay` samples.

    Args:
        commands: (T, C) commands in sample order.
        delay: number of samples d >= 0; output[k] = commands[k - d].
        fill: (C,) value the FIFO holds at the start (the trim command).

    Returns:
        (T, C) delayed commands.
    """
    commands = np.asarray(commands, dtype=float)
    out = np.empty_like(commands)
    d = min(int(delay), len(commands))
    out[:d] = np.asarray(fill, dtype=float)
    out[d:] = commands[:len(commands) - d]
    return out


def surface_rad(n: float, range_deg: Sequence[float]) -> float:
    """JSBSim aerosurface_scale (zero-centred): normalised [-1, 1] -> surface input [rad]."""
    n = min(max(n, -1.0), 1.0)
    return (n * range_deg[1] if n >= 0.0 else -n * range_deg[0]) * DEG_GAIN


def surface_norm(x: float, range_deg: Sequence[float]) -> float:
    """Inverse of `surface_rad`."""
    x = x / DEG_GAIN
    return x / range_deg[1] if x >= 0.0 else -x / range_deg[0]


@dataclass(frozen=True)
class SurfaceChain:
    """One c172x surface path: summer clip -> aerosurface_scale -> FGActuator.

    Args:
        range_deg: the aerosurface_scale <range> [min, max] in deg (zero-centred scale).
        sign: +1, or -1 where the scale reads the negated channel (right aileron).
        dt: the flight-control step [s] (the lag and rate limit use it).
        lag_per_s: actuator <lag> [1/s]; 0 = none.
        rate_limit_radps: actuator <rate_limit> [rad/s]; 0 = none.
        hysteresis_width_rad: actuator <hysteresis_width> [rad]; 0 = none.
        bias_rad: actuator <bias> [rad].
        clip_rad: actuator <clipto> (min, max) [rad], or None.
    """

    range_deg: tuple[float, float]
    sign: float
    dt: float
    lag_per_s: float = 0.0
    rate_limit_radps: float = 0.0
    hysteresis_width_rad: float = 0.0
    bias_rad: float = 0.0
    clip_rad: tuple[float, float] | None = None

    @classmethod
    def from_spec(cls, block: dict[str, Any], dt: float, sign: float = 1.0) -> SurfaceChain:
        """The chain described by one `actuators.<surface>` block of the dataset config."""
        clip = block.get("clip_rad")
        return cls(range_deg=(float(block["range_deg"][0]), float(block["range_deg"][1])),
                   sign=float(sign), dt=float(dt),
                   lag_per_s=float(block.get("lag_per_s") or 0.0),
                   rate_limit_radps=float(block.get("rate_limit_radps") or 0.0),
                   hysteresis_width_rad=float(block.get("hysteresis_width_rad") or 0.0),
                   bias_rad=float(block.get("bias_rad") or 0.0),
                   clip_rad=None if clip is None else (float(clip[0]), float(clip[1])))

    @property
    def lag_coefficients(self) -> tuple[float, float]:
        """JSBSim's Tustin lag: out = ca (in + in_prev) + cb out_prev."""
        c = self.dt * self.lag_per_s
        return c / (2.0 + c), (2.0 - c) / (2.0 + c)

    def control(self, n: np.ndarray) -> np.ndarray:
        """aerosurface_scale of the (clipped) channel: normalised command -> input [rad]."""
        v = self.sign * np.clip(np.asarray(n, dtype=float), -1.0, 1.0)
        return np.where(v >= 0.0, v * self.range_deg[1], -v * self.range_deg[0]) * DEG_GAIN

    def norm_of(self, x: np.ndarray) -> np.ndarray:
        """Normalised channel command whose control is `x` [rad] (inverse of `control`)."""
        d = np.asarray(x, dtype=float) / DEG_GAIN
        return self.sign * np.where(d >= 0.0, d / self.range_deg[1], -d / self.range_deg[0])

    def slope(self, x: np.ndarray) -> np.ndarray:
        """|d control / d n| [rad per unit command] at control `x`."""
        return np.where(np.asarray(x) >= 0.0, self.range_deg[1], -self.range_deg[0]) * DEG_GAIN

    def ideal(self, x: np.ndarray, x0: float) -> np.ndarray:
        """(T,) hysteresis input without backlash (lag / rate limit of control `x`).

        The chain starts in the trimmed steady state at control `x0`; element k is the
        value after the step that read x[k].
        """
        x = np.asarray(x, dtype=float)
        if self.lag_per_s:
            ca, cb = self.lag_coefficients
            return x0 + lfilter([ca, ca], [1.0, -cb], x - x0)
        if self.rate_limit_radps:
            return rate_limited(x, x0, self.rate_limit_radps * self.dt)
        return x.copy()

    def simulate(self, n: np.ndarray, x0: float, hysteresis: bool = True) -> np.ndarray:
        """Exact model of JSBSim's chain: (T,) surface positions [rad] for commands `n`.

        Args:
            n: (T,) normalised channel commands (the summer's output before its clip).
            x0: control [rad] in the trimmed steady state (every past state equals it:
                during the trim the actuator passes its input through).
            hysteresis: False gives the ideal surface (hysteresis width 0).
        """
        x = self.control(n).tolist()
        ca, cb = self.lag_coefficients
        step = self.rate_limit_radps * self.dt
        half = 0.5 * self.hysteresis_width_rad if hysteresis else 0.0
        lag_in = lag_out = rate_out = hyst_out = x0
        out = np.empty(len(x))
        for k, v in enumerate(x):
            if self.lag_per_s:
                lagged = ca * (v + lag_in) + lag_out * cb
                lag_in, lag_out, v = v, lagged, lagged
            if step:
                v = min(max(v, rate_out - step), rate_out + step)
                rate_out = v
            if half:
                if v > hyst_out:
                    v = max(hyst_out, v - half)
                elif v < hyst_out:
                    v = min(hyst_out, v + half)
                hyst_out = v
            v += self.bias_rad
            if self.clip_rad is not None:
                v = min(max(v, self.clip_rad[0]), self.clip_rad[1])
            out[k] = v
        return out

    def wanted_control(self, n: np.ndarray, x0: float,
                       settle_tol_rad: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Control [rad] to write so the surface follows the ideal surface of `n`.

        Returns:
            (T,) wanted control, (T,) ideal hysteresis input (the target), (T,) its
            direction of motion.
        """
        x = self.control(n)
        target = self.ideal(x, x0)
        s = motion_direction(target, x0)
        half = 0.5 * self.hysteresis_width_rad
        if not half:
            return x, target, s
        if not self.lag_per_s:
            # the hysteresis input that outputs the target (a rate limiter passes it where
            # it can; `compensate` steps the stretches where it cannot)
            return target + s * half, target, s
        return x + lag_offsets(s, np.diff(target, prepend=x0), half, *self.lag_coefficients,
                               settle_tol_rad), target, s


def rate_limited(x: np.ndarray, x0: float, step: float) -> np.ndarray:
    """JSBSim's rate limiter on (T,) input `x` from a steady state at `x0` (max `step`/sample).

    Only the stretches where the limit binds (from a jump larger than `step` until the
    output has caught up with the input) are stepped in Python.
    """
    out = x.copy()
    n, k, prev = len(x), 0, x0
    while k < n:
        bind = np.flatnonzero(np.abs(np.diff(x[k:], prepend=prev)) > step)
        if not len(bind):
            break
        k += int(bind[0])
        prev = float(x[k - 1]) if k else x0     # caught up before the jump
        while k < n:
            v = float(x[k])
            prev = min(max(v, prev - step), prev + step)
            out[k] = prev
            k += 1
            if prev == v:
                break
    return out


def motion_direction(target: np.ndarray, start: float) -> np.ndarray:
    """(T,) direction in {-1, 0, +1} of the last motion of `target` (0 before any motion)."""
    d = np.diff(target, prepend=start)
    sgn = np.where(d > MOTION_EPS, 1.0, np.where(d < -MOTION_EPS, -1.0, 0.0))
    idx = np.where(sgn != 0.0, np.arange(len(sgn)), -1)
    np.maximum.accumulate(idx, out=idx)          # index of the last real motion
    return np.where(idx >= 0, sgn[np.maximum(idx, 0)], 0.0)


def lag_offsets(s: np.ndarray, d_target: np.ndarray, half: float, ca: float, cb: float,
                settle_tol_rad: float) -> np.ndarray:
    """(T,) offsets e such that the lagged offset is s*half wherever possible (module doc).

    The lag's internal state is z = ca e + cb lag(e) (next lag output = ca e_next + z); the
    state consistent with direction s is (ca + cb) s half. Between reversals e = s*half
    keeps it consistent; only the steps from a reversal until the state is consistent
    again are stepped in Python.

    Args:
        s: (T,) direction of the ideal hysteresis input.
        d_target: (T,) its change at each step [rad].
        half: half the hysteresis width [rad].
        ca: the lag's Tustin coefficient of its input (ca in z above).
        cb: the lag's Tustin coefficient of its output (cb in z above).
        settle_tol_rad: largest |d_target| at which the one-step deadbeat is taken.
    """
    e = s * half
    n = len(s)
    k_cons = ca + cb
    sv, dv = s.tolist(), d_target.tolist()
    pos, z_pos = 0, 0.0          # first unprocessed step and the lag state before it
    for k0 in np.flatnonzero(np.diff(s, prepend=0.0)).tolist():
        if k0 < pos:
            continue
        k = k0
        # between reversals the state is consistent with the direction before k0
        z = z_pos if k0 == pos else k_cons * (sv[k - 1] if k else 0.0) * half
        while k < n:
            want = k_cons * sv[k] * half
            dev = z - want
            if abs(dev) <= 1e-15:
                break
            # the deadbeat holds the surface "behind" by g; take it where that costs least
            g = -sv[k] * dev / (1.0 + cb)
            here = abs(dv[k])
            later = abs(dv[k + 2]) if k + 2 < n else math.inf
            c = min(g, 2.0 * half) if g > 0.0 and (here <= settle_tol_rad or here <= later) \
                else 0.0
            lam = sv[k] * (half - c)                  # lagged offset this step
            e[k] = (lam - z) / ca
            z = want if c == g else ca * e[k] + cb * lam
            k += 1
        pos, z_pos = k, z
    return e


def compensate(n: np.ndarray, chains: Sequence[SurfaceChain], n0: float,
               settle_tol_rad: float) -> np.ndarray:
    """Written (T,) normalised command for (T,) command `n` driving one or more chains.

    Each chain's wanted control is mapped back to a command; chains sharing the channel
    (the ailerons) are combined weighted by each scale's slope, which makes the mean
    surface motion (the effective aileron, half the left-minus-right difference, the only
    aileron signal the c172x aerodynamics read) exact and splits the residual between the
    surfaces. Where a rate limiter cannot follow (a doublet reversal) the rest of the
    sequence is stepped exactly (`_step_rate_limited`).

    Args:
        n: (T,) normalised command reaching the FCS (after the delay line).
        chains: the surfaces this channel drives.
        n0: the trimmed command (the chains start in its steady state).
        settle_tol_rad: see `lag_offsets`.
    """
    n = np.asarray(n, dtype=float)
    num = np.zeros(len(n))
    den = np.zeros(len(n))
    x0s, targets, dirs = [], [], []
    for ch in chains:
        x0 = float(ch.control(np.array([n0]))[0])
        want, target, s = ch.wanted_control(n, x0, settle_tol_rad)
        w = ch.slope(want)
        num += w * ch.norm_of(want)
        den += w
        x0s.append(x0)
        targets.append(target)
        dirs.append(s)
    out = np.clip(num / den, -1.0, 1.0)
    if any(ch.rate_limit_radps and ch.hysteresis_width_rad for ch in chains):
        _step_rate_limited(out, chains, x0s, targets, dirs)
    return out


def _step_rate_limited(out: np.ndarray, chains: Sequence[SurfaceChain],
                       x0s: Sequence[float], targets: Sequence[np.ndarray],
                       dirs: Sequence[np.ndarray]) -> None:
    """Fix `out` (in place) where a rate limiter cannot follow the combined command.

    At a doublet reversal the band jump comes on top of a rate-limited target; the two
    mirrored ailerons (different scale slopes, so different jump sizes) then finish their
    ramps on different steps, and the slope-weighted command would leave one of them
    inside its band. From the first step where a limiter binds, rate limiter and
    hysteresis of every chain are stepped exactly; each step the candidates are every
    chain's own best command (its surface onto its target from the side it is on, or at
    full rate towards it) and the weighted combination, and the candidate with the
    smallest worst surface error is written. Once every chain is back in the state the
    vectorised solution assumes (limiter output on its input, surface in contact with the
    band edge), the vectorised commands resume.
    """
    par = [(ch.sign, ch.range_deg[0] * DEG_GAIN, ch.range_deg[1] * DEG_GAIN,
            0.5 * ch.hysteresis_width_rad, ch.rate_limit_radps * ch.dt or math.inf)
           for ch in chains]
    ctrl = [ch.control(out) for ch in chains]          # vectorised world: limiter inputs
    ctrl_l = [c.tolist() for c in ctrl]
    dirs_l = [d.tolist() for d in dirs]
    tgt = [t.tolist() for t in targets]
    n_steps, m = len(out), len(par)
    k = 0
    while k < n_steps:
        bind = [np.flatnonzero(np.abs(np.diff(c[k:], prepend=c[k - 1] if k else x0))
                               > p[4]) for c, x0, p in zip(ctrl, x0s, par)]
        starts = [int(b[0]) for b in bind if len(b)]
        if not starts:
            return
        k += min(starts)
        # exact state before k: the vectorised world (limiter output = its input,
        # surface in contact with the band edge on the side of motion)
        st = []
        for i in range(m):
            r = ctrl_l[i][k - 1] if k else x0s[i]
            st.append((r, r - dirs_l[i][k - 1] * par[i][3] if k else r))
        while k < n_steps:
            cands = [0.0]
            num = den = 0.0
            for (sign, lo, hi, half, step), (r, h), t_i in zip(par, st, tgt):
                t = t_i[k]
                x = t + half if t > h else (t - half if t < h else r)
                x = min(max(x, r - step), r + step)
                if x >= 0.0:
                    v, w = sign * x / hi, hi
                else:
                    v, w = -sign * x / lo, -lo
                num += w * v
                den += w
                cands.append(min(max(v, -1.0), 1.0))
            cands[0] = min(max(num / den, -1.0), 1.0)
            best_err = math.inf
            for v in cands:
                new = []
                err = 0.0
                for (sign, lo, hi, half, step), (r, h), t_i in zip(par, st, tgt):
                    c = sign * v
                    x = c * hi if c >= 0.0 else -c * lo
                    r = min(max(x, r - step), r + step)
                    h = max(h, r - half) if r > h else min(h, r + half)
                    new.append((r, h))
                    err = max(err, abs(h - t_i[k]))
                if err < best_err:
                    best, best_err, best_new = v, err, new
            out[k] = best
            st = best_new
            synced = all(abs(r - ctrl_l[i][k]) <= 1e-12
                         and abs(h - (r - dirs_l[i][k] * par[i][3])) <= 1e-12
                         for i, (r, h) in enumerate(st))
            k += 1
            if synced:
                break
