"""Generate the JSBSim c172x dataset (SPEC §1): the Hydra app and its Python API.

    python -m ustar.data.generate root=DIR seed=S workers=N episode_s=4 subsets.test.count=2

The dataset definition is ``conf/generator/c172x.yaml`` (top level of ``conf/generate.yaml``).
A folder holds ``manifest.json`` and ``<subset>/episode_<id>.parquet``; rerunning fills in
what is missing, removes what interrupted writes left, and refuses a folder made with a
different definition. The functions take the definition as a plain dict (`to_spec` converts
a composed config); the DataModule calls `generate_dataset(generator, root)`.
"""

from __future__ import annotations

import copy
import functools
import json
import multiprocessing as mp
import os
import re
import time
from collections.abc import Sequence
from importlib import metadata, resources
from pathlib import Path
from typing import Any

import numpy as np
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import DictConfig, OmegaConf

from ustar.channels import CONTROL_NAMES, STATE_NAMES, WIND_NAMES
from ustar.data.episodes import (
    FORMAT,
    INPUT_TIMING,
    INPUT_TIMING_KEY,
    MANIFEST,
    Dataset,
    Episode,
    atomic_write_json,
    check_same_config,
    episode_file,
    hydra_string,
    load_dataset,
    read_manifest,
    remove_orphan_tmp,
    root_argument,
    sha256_file,
    write_episode,
)
from ustar.data.generation import sim
from ustar.data.generation.sampling import subset_ids
from ustar.data.generation.validate import validate_spec


def _conf_dir() -> Path:
    """The configs: a source checkout's ``conf/``, else the installed package's ``ustar.conf``.

    The checkout's ``conf/`` lies beside the ``ustar/`` imported (so a git worktree uses its
    own); ``pip install .`` ships conf/ as package data (pyproject.toml).
    """
    checkout = Path(__file__).resolve().parents[2] / "conf"
    if (checkout / "__init__.py").is_file():
        return checkout
    return Path(str(resources.files("ustar.conf")))


CONF_DIR: Path = _conf_dir()
APP_KEYS = ("root", "workers", "progress", "hydra")  # generate.yaml keys that are not data
#: seconds between manifest rewrites during a run (rewriting its ~250 kB after every
#: episode cost about as much as flying one; an interrupted run loses at most this much)
MANIFEST_EVERY_S = 1.0


# --------------------------------------------------------------------------- config
def compose_dataset_config(overrides: Sequence[str] = ()) -> dict[str, Any]:
    """The dataset definition (conf/generator/c172x.yaml) with Hydra overrides applied.

    As the plain resolved dict that the functions here take.

    Works inside a running Hydra app too: the global Hydra state is set aside and restored.

    Args:
        overrides: e.g. ``["episode_s=4", "subsets.train.count=2"]``.
    """
    gh = GlobalHydra.instance()
    saved = gh.hydra if gh.is_initialized() else None
    gh.clear()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose("generate", overrides=list(overrides))
    finally:
        # the context manager may swap the singleton itself: restore on the current one
        now = GlobalHydra.instance()
        now.clear()
        if saved is not None:
            now.initialize(saved)
    with_flags = OmegaConf.to_container(cfg, resolve=False)
    for key in APP_KEYS:
        with_flags.pop(key, None)
    return to_spec(OmegaConf.create(with_flags))


def to_spec(cfg: DictConfig | dict[str, Any]) -> dict[str, Any]:
    """Plain resolved dict of a dataset definition (app keys like `root` dropped).

    What a Hydra app passes to the functions here.
    """
    if isinstance(cfg, DictConfig):
        spec = OmegaConf.to_container(cfg, resolve=True)
    else:
        spec = copy.deepcopy(dict(cfg))
    for key in APP_KEYS:
        spec.pop(key, None)
    return spec


def _plain(spec: dict[str, Any]) -> dict[str, Any]:
    """`spec` itself once it is a plain dict (a DictConfig goes through `to_spec` first)."""
    if not isinstance(spec, dict):
        raise TypeError(f"a dataset definition is a plain dict, not {type(spec).__name__}; "
                        "convert a composed config with ustar.data.generate.to_spec")
    return spec


def validate_dataset_config(spec: dict[str, Any]) -> None:
    """Check every configured constant and range; ValueError names key, value and range."""
    validate_spec(_plain(spec))


def _hydra_value(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(_hydra_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ",".join(f"{k}:{_hydra_value(x)}" for k, x in v.items()) + "}"
    return hydra_string(str(v))


@functools.lru_cache(maxsize=4)
def _default_spec_json(stamp: tuple[float, ...]) -> str:
    """The default definition as JSON, cached per modification time of the config files.

    A Hydra compose takes about 0.3 s, and every generate_dataset call needs it.
    """
    return json.dumps(to_spec(compose_dataset_config()))


def _default_spec() -> dict[str, Any]:
    files = [CONF_DIR / "generate.yaml", *sorted((CONF_DIR / "generator").glob("*.yaml"))]
    return json.loads(_default_spec_json(tuple(f.stat().st_mtime_ns for f in files)))


def overrides_from_default(spec: dict[str, Any]) -> list[str]:
    """Hydra overrides that turn the default definition into `spec`."""
    default = _default_spec()
    out: list[str] = []

    def walk(a: Any, b: Any, key: str) -> None:
        if isinstance(a, dict) and isinstance(b, dict):
            for k in a:
                if k not in b:
                    out.append(f"~{key}{k}")
            for k in b:
                if k not in a:
                    out.append(f"+{key}{k}={_hydra_value(b[k])}")
                else:
                    walk(a[k], b[k], f"{key}{k}.")
        elif a != b:
            out.append(f"{key[:-1]}={_hydra_value(b)}")

    walk(default, spec, "")
    return out


def regenerate_command(spec: dict[str, Any], root: str | os.PathLike[str]) -> str:
    """The exact command line that (re)generates this dataset in `root`."""
    parts = ["python", "-m", "ustar.data.generate", root_argument(root)]
    return " ".join(parts + [f"'{o}'" if re.search(r"[\[\]{}~ ,'*]", o) else o
                             for o in overrides_from_default(spec)])


# --------------------------------------------------------------------------- episodes
def _episode(spec: dict[str, Any], episode_id: int) -> Episode:
    cols, params = sim.simulate_episode(spec, episode_id)
    main = {"t", *STATE_NAMES, *CONTROL_NAMES, *WIND_NAMES}
    return Episode(
        id=episode_id, subset=params["subset"], t=cols["t"],
        states=np.stack([cols[n] for n in STATE_NAMES], axis=1),
        controls=np.stack([cols[n] for n in CONTROL_NAMES], axis=1),
        wind=np.stack([cols[n] for n in WIND_NAMES], axis=1),
        extra={k: v for k, v in cols.items() if k not in main},
        params=params)


def generate_episode(spec: dict[str, Any], episode_id: int) -> Episode:
    """One episode alone, identical to the same episode of a full run."""
    validate_spec(_plain(spec))
    return _episode(spec, episode_id)


def _work(job: tuple[dict[str, Any], int, str]) -> tuple[int, str, dict[str, Any]]:
    """Worker: simulate one episode and write its file; returns (id, sha256, params)."""
    spec, episode_id, path = job
    ep = _episode(spec, episode_id)
    return episode_id, write_episode(path, ep), ep.params


def _versions() -> dict[str, str]:
    import jsbsim

    try:
        ours = metadata.version("ustar")
    except metadata.PackageNotFoundError:
        ours = "unknown"
    return {"generator": f"ustar.data.generate {ours}", "jsbsim": str(jsbsim.__version__)}


def _fresh_manifest(spec: dict[str, Any], root: Path) -> dict[str, Any]:
    episodes = []
    for name in spec["subsets"]:
        for i in subset_ids(spec, name):
            episodes.append({"id": i, "subset": name, "file": episode_file(name, i),
                             "sha256": None, "params": None})
    return {"format": FORMAT, **_versions(), INPUT_TIMING_KEY: INPUT_TIMING,
            "seed": spec["seed"], "config": spec,
            "subsets": {n: {"first_id": s["first_id"], "count": s["count"]}
                        for n, s in spec["subsets"].items()},
            "episodes": sorted(episodes, key=lambda e: e["id"]),
            "regenerate": regenerate_command(spec, root)}


def _workers(workers: int | None) -> int:
    if workers is None:
        if hasattr(os, "sched_getaffinity"):
            return len(os.sched_getaffinity(0))
        return os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers={workers!r}: not a positive integer; allowed: null or >= 1")
    return workers


def generate_dataset(spec: dict[str, Any], root: str | os.PathLike[str],
                     workers: int | None = 1, progress: bool = True) -> Path:
    """Generate the missing episodes of a dataset folder.

    Temporary files that an interrupted run left behind are removed first.

    Args:
        spec: the dataset definition (the contents of conf/generator/c172x.yaml), a plain
            dict (`to_spec` converts a composed config).
        root: dataset folder (created if missing).
        workers: processes (None: all cores); the bytes do not depend on it.
        progress: show a progress bar.

    Returns:
        root.

    Raises:
        ValueError: invalid definition (before any simulation).
        DatasetError: the folder was made with a different definition, or its manifest
            is damaged.
        sim.GenerationError: an episode failed (the others stay written and recorded).
    """
    validate_spec(_plain(spec))
    root = Path(root)
    n_workers = _workers(workers)
    if (root / MANIFEST).exists():
        manifest = read_manifest(root)
        check_same_config(root, manifest, spec)
        manifest["regenerate"] = regenerate_command(spec, root)
    else:
        manifest = _fresh_manifest(spec, root)
    root.mkdir(parents=True, exist_ok=True)
    remove_orphan_tmp(root, MANIFEST)
    for name in spec["subsets"]:
        remove_orphan_tmp(root / name, "episode_*.parquet")
    atomic_write_json(root / MANIFEST, manifest)

    todo = []
    for entry in manifest["episodes"]:
        path = root / entry["file"]
        if entry["sha256"] and path.is_file() and sha256_file(path) == entry["sha256"]:
            continue
        entry["sha256"] = entry["params"] = None
        todo.append((spec, entry["id"], str(path)))
    by_id = {e["id"]: e for e in manifest["episodes"]}
    if not todo:
        return root

    from tqdm import tqdm

    bar = tqdm(total=len(todo), desc=f"generating {root.name}", unit="ep", disable=not progress)
    pool = mp.get_context("fork").Pool(min(n_workers, len(todo))) if n_workers > 1 else None
    results = pool.imap_unordered(_work, todo) if pool else map(_work, todo)
    last_write = time.monotonic()
    try:
        for episode_id, digest, params in results:
            by_id[episode_id].update(sha256=digest, params=params)
            # progress for resume: an episode written but not yet recorded is simply
            # generated again, so the (large) manifest is rewritten at most every
            # MANIFEST_EVERY_S and once at the end, not after every episode
            if time.monotonic() - last_write >= MANIFEST_EVERY_S:
                atomic_write_json(root / MANIFEST, manifest)
                last_write = time.monotonic()
            bar.update(1)
    finally:
        bar.close()
        if pool:
            pool.terminate()
            pool.join()
        atomic_write_json(root / MANIFEST, manifest)
    return root


def ensure_dataset(spec: dict[str, Any], root: str | os.PathLike[str],
                   workers: int | None = None, progress: bool = True,
                   subsets: Sequence[str] | None = None) -> Dataset:
    """Generate what is missing, then load the dataset verified (checksums included)."""
    generate_dataset(spec, root, workers=workers, progress=progress)
    return load_dataset(root, subsets, verify=True)


def summary(root: str | os.PathLike[str]) -> list[str]:
    """One line per subset: episodes, ids, transitions, airspeed and profile counts."""
    manifest = read_manifest(root)
    lines = []
    for name, sub in sorted(manifest["subsets"].items(), key=lambda kv: kv[1]["first_id"]):
        eps = [e for e in manifest["episodes"] if e["subset"] == name and e["params"]]
        count = sub["count"]
        if not eps:
            lines.append(f"{name:<10} 0/{count} episodes")
            continue
        kt = [e["params"]["airspeed_kt"] for e in eps]
        prof: dict[str, int] = {}
        for e in eps:
            prof[e["params"]["profile"]["name"]] = prof.get(e["params"]["profile"]["name"], 0) + 1
        steps = round(manifest["config"]["episode_s"] / manifest["config"]["dt"])
        delays = sorted({e["params"]["delay_steps"] for e in eps})
        ids = sorted(e["id"] for e in manifest["episodes"] if e["subset"] == name)
        runs = [[ids[0], ids[0]]]
        for i in ids[1:]:  # contiguous runs: a raised count overflows its block
            if i == runs[-1][1] + 1:
                runs[-1][1] = i
            else:
                runs.append([i, i])
        spans = ", ".join(f"{a}-{b}" for a, b in runs)
        lines.append(f"{name:<10} {len(eps)}/{count} episodes (ids {spans}), "
                     f"{len(eps) * steps} transitions, airspeed {min(kt):.1f}-{max(kt):.1f} kt, "
                     f"delay {delays[0]}-{delays[-1]} steps, profiles {prof}")
    return lines


if __name__ == "__main__":  # python -m ustar.data.generate: the app is ustar.cli.generate
    from ustar.cli.generate import main

    main()
