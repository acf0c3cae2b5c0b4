"""Validation of a dataset definition before any simulation (SPEC §1, issue #2).

Every error is a ValueError of the form ``<key>=<value>: <problem>; allowed: <range>``.
"""

from __future__ import annotations

import math
from numbers import Real
from typing import Any, NoReturn

from ustar.channels import CONTROL_NAMES, STATE_GROUPS
from ustar.data.generation.maneuvers import PROFILE_KINDS
from ustar.data.generation.sampling import subset_ids

SUBSET_RANGES = {  # key -> (lower bound of lo, upper bound of hi, strictly positive)
    "wind_mean_ne_mps": (-math.inf, math.inf, False),
    "wind_mean_d_mps": (-math.inf, math.inf, False),
    "wind_sd_ne_mps": (0.0, math.inf, False),
    "wind_sd_d_mps": (0.0, math.inf, False),
    "wind_tau_s": (0.0, math.inf, True),
    "aero_scale": (0.0, math.inf, True),
    "density_scale": (0.0, math.inf, True),
}
PERTURBATION_KEYS = ("u_mps", "v_mps", "w_mps", "p_radps", "q_radps", "r_radps", "phi_rad",
                     "theta_rad", "psi_rad", "pos_d_m")


def _fail(key: str, value: Any, problem: str, allowed: str) -> NoReturn:
    raise ValueError(f"{key}={value!r}: {problem}; allowed: {allowed}")


def _number(key: str, value: Any, lo: float = -math.inf, hi: float = math.inf,
            strict_lo: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value):
        _fail(key, value, "not a finite number", f"a number in [{lo}, {hi}]")
    if value < lo or value > hi or (strict_lo and value <= lo):
        _fail(key, value, "out of range", f"{'(' if strict_lo else '['}{lo}, {hi}]")
    return float(value)


def _range(key: str, value: Any, lo: float = -math.inf, hi: float = math.inf,
           strict_lo: bool = False) -> tuple[float, float]:
    """A [lo, hi] pair inside [lo, hi] of the allowed domain, not inverted."""
    domain = f"[a, b] with {lo} {'<' if strict_lo else '<='} a <= b <= {hi}"
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        _fail(key, value, "not a [lo, hi] pair", domain)
    a = _number(f"{key}[0]", value[0], lo, hi, strict_lo)
    b = _number(f"{key}[1]", value[1], lo, hi, strict_lo)
    if a > b:
        _fail(key, list(value), "inverted range (lo > hi)", domain)
    return a, b


def _int(key: str, value: Any, lo: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value != int(value):
        _fail(key, value, "not an integer", f"an integer >= {lo}")
    if value < lo:
        _fail(key, value, "out of range", f"an integer >= {lo}")
    return int(value)


def validate_spec(spec: dict[str, Any], inertia_floor: float | None = None) -> None:
    """Check every configured constant and range of a dataset definition.

    Args:
        spec: the resolved dataset definition (plain dict).
        inertia_floor: smallest reachable mass/inertia factor (None: measured in JSBSim).

    Raises:
        ValueError: naming the key, the value and the allowed range.
    """
    for key in ("seed", "dt", "episode_s", "history", "trim", "perturbation", "excitation",
                "profile_timing", "profiles", "actuators", "noise", "envelope", "subsets"):
        if key not in spec:
            _fail(key, None, "missing", "see conf/generator/c172x.yaml")
    _int("seed", spec["seed"])
    dt = _number("dt", spec["dt"], 0.0, 1.0, strict_lo=True)
    episode_s = _number("episode_s", spec["episode_s"], 0.0, strict_lo=True)
    steps = episode_s / dt
    if abs(steps - round(steps)) > 1e-6:
        _fail("episode_s", episode_s, f"not a whole number of dt={dt} steps",
              "a multiple of dt")
    history = _int("history", spec["history"], 1)
    if round(steps) + 1 < history + 1:
        _fail("episode_s", episode_s,
              f"{round(steps) + 1} samples are shorter than history={history} + 1 target",
              f"episode_s >= {history * dt:g} s")
    trim = spec["trim"]
    _number("trim.altitude_m", trim["altitude_m"], 0.0, 10000.0)
    _range("trim.airspeed_kt", trim["airspeed_kt"], 0.0, strict_lo=True)
    _range("trim.heading_deg", trim["heading_deg"], 0.0, 360.0)
    _number("trim.lat_deg", trim["lat_deg"], -89.0, 89.0)
    _number("trim.lon_deg", trim["lon_deg"], -180.0, 180.0)
    for key in PERTURBATION_KEYS:
        if key not in spec["perturbation"]:
            _fail(f"perturbation.{key}", None, "missing", "{sd: >=0, clip: >0 or null}")
    for key, p in spec["perturbation"].items():
        if key not in PERTURBATION_KEYS:
            _fail(f"perturbation.{key}", p, "unknown state", str(list(PERTURBATION_KEYS)))
        _number(f"perturbation.{key}.sd", p["sd"], 0.0)
        if p.get("clip") is not None:
            _number(f"perturbation.{key}.clip", p["clip"], 0.0, strict_lo=True)
    exc = spec["excitation"]
    for c in CONTROL_NAMES:
        _number(f"excitation.amplitude.{c}", exc["amplitude"].get(c), 0.0, 1.0)
    _range("excitation.freq_hz", exc["freq_hz"], 0.0, 0.5 / dt, strict_lo=True)
    timing = spec["profile_timing"]
    _number("profile_timing.start_s", timing["start_s"], 0.0)
    _range("profile_timing.period_s", timing["period_s"], 0.0, strict_lo=True)
    _number("profile_timing.doublet_half_s", timing["doublet_half_s"], 0.0, strict_lo=True)
    if not spec["profiles"]:
        _fail("profiles", spec["profiles"], "no profile defined", "a mapping name -> profile")
    for name, prof in spec["profiles"].items():
        key = f"profiles.{name}"
        if prof.get("kind") not in PROFILE_KINDS:
            _fail(f"{key}.kind", prof.get("kind"), "unknown profile kind",
                  str(list(PROFILE_KINDS)))
        if not prof.get("amplitude"):
            _fail(f"{key}.amplitude", prof.get("amplitude"), "empty", "{channel: amplitude}")
        for channel, amp in prof["amplitude"].items():
            if channel not in CONTROL_NAMES:
                _fail(f"{key}.amplitude.{channel}", amp, "unknown channel",
                      str(list(CONTROL_NAMES)))
            _number(f"{key}.amplitude.{channel}", amp, 0.0, 1.0)
        if prof["kind"] == "chirp":
            f0 = _number(f"{key}.f0_hz", prof.get("f0_hz"), 0.0, 0.5 / dt, strict_lo=True)
            _number(f"{key}.f1_hz", prof.get("f1_hz"), f0, 0.5 / dt)
            _number(f"{key}.sweep_s", prof.get("sweep_s"), 0.0, strict_lo=True)
    _validate_actuators(spec["actuators"])
    sd = spec["noise"]["sd"]
    for group in STATE_GROUPS:
        _number(f"noise.sd.{group}", sd.get(group), 0.0)
    _number("noise.availability", spec["noise"]["availability"], 0.0, 1.0)
    env = spec["envelope"]
    _range("envelope.alpha_deg", env["alpha_deg"], -90.0, 90.0)
    _range("envelope.airspeed_kt", env["airspeed_kt"], 0.0)
    _range("envelope.altitude_m", env["altitude_m"])
    _number("envelope.max_abs_phi_deg", env["max_abs_phi_deg"], 0.0, 180.0, strict_lo=True)
    _validate_subsets(spec, inertia_floor)


def _validate_actuators(act: dict[str, Any]) -> None:
    """The c172x surface chains (actuators.<surface>, see conf/generator/c172x.yaml)."""
    if not isinstance(act.get("compensate_backlash"), bool):
        _fail("actuators.compensate_backlash", act.get("compensate_backlash"), "not a bool",
              "true or false")
    _number("actuators.settle_tol_rad", act.get("settle_tol_rad"), 0.0)
    for surface in ("elevator", "aileron", "rudder"):
        key = f"actuators.{surface}"
        block = act.get(surface)
        if not isinstance(block, dict):
            _fail(key, block, "missing", "a mapping with range_deg, lag_per_s, "
                  "rate_limit_radps, hysteresis_width_rad, bias_rad, clip_rad")
        lo, hi = _range(f"{key}.range_deg", block.get("range_deg"))
        if not lo < 0.0 < hi:
            _fail(f"{key}.range_deg", [lo, hi], "must straddle 0", "[min<0, max>0]")
        lag = _number(f"{key}.lag_per_s", block.get("lag_per_s"), 0.0)
        rate = _number(f"{key}.rate_limit_radps", block.get("rate_limit_radps"), 0.0)
        width = _number(f"{key}.hysteresis_width_rad", block.get("hysteresis_width_rad"), 0.0)
        _number(f"{key}.bias_rad", block.get("bias_rad"))
        if block.get("clip_rad") is not None:
            _range(f"{key}.clip_rad", block["clip_rad"])
        if lag and rate and width:
            _fail(f"{key}.rate_limit_radps", rate, "a lag and a rate limit before one "
                  "hysteresis are not supported by the compensation",
                  "0 when lag_per_s > 0 (or hysteresis_width_rad 0)")


def _validate_subsets(spec: dict[str, Any], inertia_floor: float | None) -> None:
    subsets = spec["subsets"]
    if not subsets:
        _fail("subsets", subsets, "no subset defined", "a mapping name -> subset")
    if inertia_floor is None:
        from ustar.data.generation.massprops import inertia_floor as floor_of
        from ustar.data.generation.sim import mass_reference

        inertia_floor = floor_of(mass_reference(spec))
    for name, sub in subsets.items():  # every first_id first: the id blocks depend on all
        _int(f"subsets.{name}.first_id", sub.get("first_id"))
        _int(f"subsets.{name}.count", sub.get("count"))
    taken: dict[int, str] = {}
    for name, sub in subsets.items():
        key = f"subsets.{name}"
        first, count = sub["first_id"], sub["count"]
        for i in subset_ids(spec, name):  # beyond its block a subset's ids overflow
            if i in taken:
                _fail(f"{key}.first_id", first, f"ids {first}..{first + count - 1} overlap "
                      f"subset {taken[i]!r} at id {i}", "distinct first_id values (a "
                      "subset's ids beyond the next first_id overflow to (first_id+1)*1000+)")
            taken[i] = name
        for rk, (lo, hi, strict) in SUBSET_RANGES.items():
            _range(f"{key}.{rk}", sub.get(rk), lo, hi, strict)
        _range(f"{key}.mass_inertia_scale", sub.get("mass_inertia_scale"),
               round(inertia_floor, 4), math.inf)
        delay = sub.get("delay_steps")
        if not isinstance(delay, (list, tuple)) or len(delay) != 2:
            _fail(f"{key}.delay_steps", delay, "not a [lo, hi] pair",
                  "[a, b], integers 0 <= a <= b")
        a = _int(f"{key}.delay_steps[0]", delay[0])
        b = _int(f"{key}.delay_steps[1]", delay[1])
        if a > b:
            _fail(f"{key}.delay_steps", list(delay), "inverted range (lo > hi)",
                  "[a, b], integers 0 <= a <= b")
        _number(f"{key}.noise_multiplier", sub.get("noise_multiplier"), 0.0)
        for prof in sub.get("profiles") or []:
            if prof not in spec["profiles"]:
                _fail(f"{key}.profiles", prof, "unknown profile", str(list(spec["profiles"])))
        src = sub.get("stream_from")
        if src is not None:
            if src not in subsets or src == name or subsets[src].get("stream_from"):
                _fail(f"{key}.stream_from", src, "not another subset drawing its own stream",
                      str([n for n, s in subsets.items()
                           if n != name and not s.get("stream_from")]))
            if count > subsets[src]["count"]:
                _fail(f"{key}.count", count, f"more episodes than stream_from={src!r} has",
                      f"<= subsets.{src}.count = {subsets[src]['count']}")
