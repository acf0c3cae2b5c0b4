"""A tiny dataset folder without JSBSim, for the tests where the simulator is not the point.

Each episode is the PX4 fixtures' synthetic flight (`ustar.data.px4.fixtures.synthetic_episode`:
coordinated turns, a pitch oscillation and an elevator doublet, with body rates, NED velocity
and position that follow from the attitude by the kinematics of SPEC §1.1), its manoeuvre
drawn from the episode id so that no two episodes are alike. The folder is written with the
project's own writers (`write_episode`, a manifest with every file's SHA-256), so
`load_dataset`, `check_dataset`, `verify_dataset` and `FlightDataModule` take it as they take
a generated one, and the same arguments give the same bytes.

The flight is kinematically consistent but follows no aircraft's dynamics, so a test whose
assertion needs a realistic aircraft (the physics prior's accuracy, say) stays on JSBSim data.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ustar.channels import CONTROL_NAMES, JSB_POSITION_NAMES, POSITION_SLICE, STATE_NAMES
from ustar.data.episodes import (
    FORMAT,
    INPUT_TIMING,
    INPUT_TIMING_KEY,
    MANIFEST,
    Episode,
    atomic_write_json,
    episode_file,
    write_episode,
)
from ustar.data.px4.fixtures import synthetic_episode

#: Episodes per subset, in id order: every subset the training and evaluation code asks for.
TINY_COUNTS: dict[str, int] = {"train": 3, "val": 1, "test": 2, "ood_wind": 1,
                               "ood_param": 1, "ood_noise": 1, "ood_delay": 1}
TINY_EPISODE_S = 4.0
DT_S = 0.02
#: Drift of the simulator-position columns (``jsb_pos_*``) from the kinematic position at the
#: end of an episode; JSBSim's own position and the kinematic one differ by millimetres too.
JSB_DRIFT_M = (2e-3, -1.5e-3, 1e-3)
DELAY_STEPS = 3          # ood_delay: the applied controls lag the commands by this many samples
NOISE_SD = 0.01          # ood_noise: observation noise, in units of each state's own spread
OOD_WIND_MPS = 12.0      # ood_wind: mean wind speed, about three times the others'


def _manoeuvre(subset: str, episode_id: int, seed: int) -> dict[str, float]:
    """The synthetic flight's settings for one episode, drawn from (seed, id)."""
    rng = np.random.default_rng([seed, episode_id])
    wind_mps = OOD_WIND_MPS if subset == "ood_wind" else rng.uniform(1.0, 4.0)
    wind_dir = rng.uniform(0.0, 2.0 * np.pi)
    settings = {
        # ood_param: a slower aircraft than any other subset flies
        "airspeed_mps": rng.uniform(36.0, 40.0) if subset == "ood_param"
        else rng.uniform(46.0, 56.0),
        "bank_rad": rng.uniform(0.15, 0.45),
        "bank_period_s": rng.uniform(5.0, 9.0),
        "pitch_rad": rng.uniform(0.0, 0.06),
        "pitch_amp_rad": rng.uniform(0.01, 0.04),
        "pitch_period_s": rng.uniform(2.5, 5.0),
        "doublet_every_s": rng.uniform(2.5, 4.0),
        "doublet_amp": rng.uniform(0.05, 0.15),
        "throttle": rng.uniform(0.5, 0.8),
        "throttle_amp": rng.uniform(0.02, 0.1),
        "wind_n_mps": wind_mps * np.cos(wind_dir),
        "wind_e_mps": wind_mps * np.sin(wind_dir),
        "wind_amp_mps": rng.uniform(0.3, 1.0),
        "wind_period_s": rng.uniform(3.0, 8.0),
    }
    return {k: float(v) for k, v in settings.items()}


def tiny_episode(subset: str, episode_id: int, episode_s: float = TINY_EPISODE_S,
                 seed: int = 0) -> Episode:
    """One synthetic episode with every column a generated one has.

    Args:
        subset: the subset it belongs to; ``ood_*`` subsets shift one property each
            (wind, airspeed, observation noise, control delay).
        episode_id: its id; it picks the manoeuvre.
        episode_s: duration (``episode_s / DT_S + 1`` samples).
        seed: with the id, seeds every random draw.
    """
    settings = _manoeuvre(subset, episode_id, seed)
    ep = synthetic_episode(settings, episode_s, rate_hz=1.0 / DT_S, episode_id=episode_id)
    ep.subset = subset
    n = ep.length
    ramp = (ep.t / ep.t[-1])[:, None]
    jsb = ep.states[:, POSITION_SLICE] + ramp * np.asarray(JSB_DRIFT_M)
    delay = DELAY_STEPS if subset == "ood_delay" else 0
    applied = np.concatenate([np.repeat(ep.controls[:1], delay, 0), ep.controls[: n - delay]])
    obs = ep.states.copy()
    if subset == "ood_noise":
        rng = np.random.default_rng([seed, episode_id, 1])
        obs += NOISE_SD * ep.states.std(0) * rng.standard_normal(obs.shape)
    ep.extra = {
        **{c: jsb[:, i] for i, c in enumerate(JSB_POSITION_NAMES)},
        **{f"{c}_applied": applied[:, i] for i, c in enumerate(CONTROL_NAMES)},
        **{f"obs_{s}": obs[:, i] for i, s in enumerate(STATE_NAMES)},
        "obs_available": np.ones(n),
    }
    ep.params = {"kind": "synthetic", "subset": subset, "delay_steps": delay,
                 "noise_sd": NOISE_SD if subset == "ood_noise" else 0.0,
                 **settings}
    return ep


def write_tiny_dataset(root: str | Path, counts: Mapping[str, int] = TINY_COUNTS,
                       episode_s: float = TINY_EPISODE_S, seed: int = 0) -> Path:
    """Write a synthetic dataset folder (episodes and manifest) and return it.

    Args:
        root: the folder (created).
        counts: episodes per subset; ids run on across subsets in this order.
        episode_s: every episode's duration.
        seed: seeds the manoeuvres.
    """
    root = Path(root)
    entries: list[dict[str, Any]] = []
    subsets: dict[str, dict[str, int]] = {}
    first = 0
    for subset, count in counts.items():
        subsets[subset] = {"first_id": first, "count": count}
        for episode_id in range(first, first + count):
            ep = tiny_episode(subset, episode_id, episode_s, seed)
            name = episode_file(subset, episode_id)
            entries.append({"id": episode_id, "subset": subset, "file": name,
                            "sha256": write_episode(root / name, ep), "params": ep.params})
        first += count
    config = {"kind": "synthetic", "seed": seed, "dt": DT_S, "episode_s": episode_s,
              "subsets": subsets}
    atomic_write_json(root / MANIFEST, {
        "format": FORMAT, "generator": "tests/synthetic.py (no JSBSim)", "seed": seed,
        INPUT_TIMING_KEY: INPUT_TIMING,
        "config": config, "subsets": subsets, "episodes": entries,
        "regenerate": f"tests.synthetic.write_tiny_dataset({str(root)!r})"})
    return root
