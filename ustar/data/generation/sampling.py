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


#: ids of the episodes beyond a subset's block start at (first_id + 1) x this
OVERFLOW_STRIDE = 1000


def subset_block(spec: dict[str, Any], name: str) -> int | None:
    """How many ids follow a subset's ``first_id`` before the next subset's ``first_id``.

    None for the last subset: the room of its contiguous block of ids.
    """
    first = spec["subsets"][name]["first_id"]
    above = [s["first_id"] for s in spec["subsets"].values() if s["first_id"] > first]
    return min(above) - first if above else None


def episode_id_at(spec: dict[str, Any], name: str, index: int) -> int:
    """The global id of episode `index` of subset `name`.

    Inside the subset's block (`subset_block`) it is ``first_id + index``, as always;
    an episode beyond the block (a raised ``count``, e.g. a 50-episode test set) gets
    ``(first_id + 1) * OVERFLOW_STRIDE + index``. Ids, and with them the random streams
    (one per id), never depend on any subset's count: raising a count adds episodes and
    changes none of the others.
    """
    first = spec["subsets"][name]["first_id"]
    block = subset_block(spec, name)
    return first + index if block is None or index < block \
        else (first + 1) * OVERFLOW_STRIDE + index


def subset_ids(spec: dict[str, Any], name: str) -> list[int]:
    """The ids of a subset's ``count`` episodes, in index order (`episode_id_at`)."""
    return [episode_id_at(spec, name, i) for i in range(spec["subsets"][name]["count"])]


def episode_index(spec: dict[str, Any], episode_id: int) -> tuple[str, int]:
    """(subset name, index inside the subset) of a global episode id."""
    for name in spec["subsets"]:
        ids = subset_ids(spec, name)
        if episode_id in ids:
            return name, ids.index(episode_id)
    ranges = {n: [s["first_id"], s["first_id"] + s["count"] - 1]
              for n, s in spec["subsets"].items()}
    raise ValueError(f"episode id {episode_id} is in no subset; subsets hold ids {ranges}")


def stream_id(spec: dict[str, Any], episode_id: int) -> int:
    """Id whose random stream the episode uses (its own, or its `stream_from` twin's)."""
    name, index = episode_index(spec, episode_id)
    src = spec["subsets"][name].get("stream_from")
    return episode_id_at(spec, src, index) if src else episode_id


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
