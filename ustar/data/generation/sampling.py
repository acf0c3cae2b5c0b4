"""Per-episode random parameters, from one stream per (dataset seed, episode) (SPEC §1).

Each component draws from its own child of the episode's SeedSequence, so changing, say,
the number of profile events never shifts the wind or the noise of the same episode.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ustar.data.generation import maneuvers

#: child streams of an episode's SeedSequence, in spawn order
STREAMS = ("trim", "perturbation", "profile", "excitation", "wind_params", "scales",
           "wind", "noise")


def episode_index(spec: dict[str, Any], episode_id: int) -> tuple[str, int]:
    """(subset name, index inside the subset) of a global episode id."""
    for name, sub in spec["subsets"].items():
        if sub["first_id"] <= episode_id < sub["first_id"] + sub["count"]:
            return name, episode_id - sub["first_id"]
    ranges = {n: [s["first_id"], s["first_id"] + s["count"] - 1]
              for n, s in spec["subsets"].items()}
    raise ValueError(f"episode id {episode_id} is in no subset; subsets hold ids {ranges}")


def stream_id(spec: dict[str, Any], episode_id: int) -> int:
    """Id whose random stream the episode uses (its own, or its `stream_from` twin's)."""
    name, index = episode_index(spec, episode_id)
    src = spec["subsets"][name].get("stream_from")
    return spec["subsets"][src]["first_id"] + index if src else episode_id


def streams(spec: dict[str, Any], episode_id: int) -> dict[str, np.random.Generator]:
    """The episode's named random generators."""
    seq = np.random.SeedSequence(int(spec["seed"]), spawn_key=(stream_id(spec, episode_id),))
    return {n: np.random.default_rng(s) for n, s in zip(STREAMS, seq.spawn(len(STREAMS)))}


def _uniform(rng: np.random.Generator, bounds: Any) -> float:
    lo, hi = bounds
    return float(rng.uniform(lo, hi)) if hi > lo else float(lo)


def sample_params(spec: dict[str, Any], episode_id: int,
                  rngs: dict[str, np.random.Generator]) -> dict[str, Any]:
    """All sampled parameters of one episode (JSON-serialisable)."""
    name, _ = episode_index(spec, episode_id)
    sub = spec["subsets"][name]
    trim = spec["trim"]
    r = rngs["trim"]
    params: dict[str, Any] = {
        "episode_id": episode_id, "subset": name, "stream_id": stream_id(spec, episode_id),
        "airspeed_kt": _uniform(r, trim["airspeed_kt"]),
        "heading_deg": _uniform(r, trim["heading_deg"]) % 360.0,
    }
    r = rngs["perturbation"]
    pert = {}
    for key, p in spec["perturbation"].items():
        value = float(r.normal(0.0, p["sd"]))
        pert[key] = float(np.clip(value, -p["clip"], p["clip"])) if p.get("clip") else value
    params["perturbation"] = pert
    r = rngs["profile"]
    choices = list(sub.get("profiles") or spec["profiles"])
    params["profile"] = maneuvers.sample_profile(spec, choices[int(r.integers(len(choices)))], r)
    params["excitation"] = maneuvers.sample_excitation(spec, rngs["excitation"])
    r = rngs["wind_params"]
    mean_ne, mean_d = sub["wind_mean_ne_mps"], sub["wind_mean_d_mps"]
    sd_ne, sd_d = sub["wind_sd_ne_mps"], sub["wind_sd_d_mps"]
    params["wind_mean_mps"] = [_uniform(r, mean_ne), _uniform(r, mean_ne), _uniform(r, mean_d)]
    params["wind_sd_mps"] = [_uniform(r, sd_ne), _uniform(r, sd_ne), _uniform(r, sd_d)]
    params["wind_tau_s"] = _uniform(r, sub["wind_tau_s"])
    r = rngs["scales"]
    params["mass_inertia_scale"] = _uniform(r, sub["mass_inertia_scale"])
    params["aero_scale"] = _uniform(r, sub["aero_scale"])
    params["density_scale"] = _uniform(r, sub["density_scale"])
    lo, hi = sub["delay_steps"]
    params["delay_steps"] = int(r.integers(int(lo), int(hi) + 1))
    params["noise_multiplier"] = float(sub["noise_multiplier"])
    return params
