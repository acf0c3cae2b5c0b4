"""Your own flights as a training set: any DataFrames as a dataset, and a split of a folder.

- `from_frames` writes DataFrames with the schema's columns (SPEC §1.1) as a dataset folder
  (a manifest and one checksummed Parquet file per episode), as `ustar.load_dataset` reads it.
- `split_episodes` assigns a folder's episodes to train/val/test: a seeded permutation of
  whole episodes (never windows of one episode in two roles), fixed by the episodes and
  the seed alone, so the same folder gives the same split every time.
- `SplitDataModule` (``data=px4``, ``data=own``) trains on that split. The split is written
  as a small dataset folder of its own (``ROOT/splits/<seed and fractions>/manifest.json``)
  whose entries point at the converted files with their checksums: every reader of a run's
  ``data.root`` (evaluation, calibration on val, the Python API) sees a plain dataset with
  train/val/test subsets, and the run records which episodes it trained on.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ustar.data.datamodule import FlightDataModule
from ustar.data.episodes import (
    COLUMNS,
    FORMAT,
    INPUT_TIMING_KEY,
    MANIFEST,
    REQUIRED_COLUMNS,
    DatasetError,
    Episode,
    atomic_write_json,
    check_input_timing,
    episode_file,
    input_timing_of,
    nonfinite_problem,
    read_manifest,
    write_episode,
)
from ustar.frames import continuous_headings

#: The subset `from_frames` writes when none is given (``conf/data/own.yaml`` trains on it).
DEFAULT_SUBSET = "flights"
#: The split's roles, in the order episodes are dealt to them, and the subsets it writes.
ROLES = ("train", "val", "test")
#: Where a split's folder goes below the split folder (``data.split_root=null``).
SPLITS_DIR = "splits"


# -- DataFrames -> dataset ----------------------------------------------------------------
def _episode_of(frame: Any, episode_id: int, subset: str, what: str) -> Episode:
    """One frame as an `Episode`, or a `DatasetError` naming what does not fit the schema."""
    columns = [str(c) for c in frame.columns]
    missing = [c for c in REQUIRED_COLUMNS if c not in columns]
    unknown = [c for c in columns if c not in COLUMNS]
    if missing or unknown:
        parts = ([f"missing columns {missing}"] if missing else []) + \
                ([f"columns {unknown} are not in the schema"] if unknown else [])
        raise DatasetError(f"{what}: {'; '.join(parts)}; name the columns as SPEC §1.1 does "
                           "(ustar.data.episodes.COLUMNS; docs/data.md)")
    try:
        data = {c: np.asarray(frame[c], dtype=np.float64) for c in columns}
    except (TypeError, ValueError) as err:
        raise DatasetError(f"{what}: a column is not numeric ({err})") from None
    continuous_headings(data)  # SPEC §1.1: psi is continuous
    t = data["t"]
    if t.shape[0] < 2 or not np.all(np.diff(t) > 0):
        raise DatasetError(f"{what}: column 't' must hold at least 2 strictly increasing "
                           "times [s]")
    from ustar.channels import CONTROL_NAMES, STATE_NAMES, WIND_NAMES

    episode = Episode(
        id=episode_id, subset=subset, t=data.pop("t"),
        states=np.stack([data.pop(n) for n in STATE_NAMES], axis=1),
        controls=np.stack([data.pop(n) for n in CONTROL_NAMES], axis=1),
        wind=np.stack([data.pop(n) for n in WIND_NAMES], axis=1),
        extra=data, params=_plain_params(frame, what))
    problem = nonfinite_problem(episode)
    if problem is not None:
        raise DatasetError(f"{what}: {problem}")
    return episode


def _plain_params(frame: Any, what: str) -> dict[str, Any]:
    """``frame.attrs['params']`` (as `ustar.load_dataset` sets it) as JSON values, or {}."""
    params = getattr(frame, "attrs", {}).get("params") or {}
    try:
        return dict(json.loads(json.dumps(params, allow_nan=False)))
    except (TypeError, ValueError) as err:
        raise DatasetError(f"{what}: attrs['params'] is not plain JSON data ({err})") from None


def from_frames(frames: Sequence[Any], root: str | os.PathLike[str],
                subsets: str | Sequence[str] | None = None) -> dict[str, Any]:
    """Write DataFrames as a dataset folder and return its manifest.

    Args:
        frames: pandas DataFrames, one episode each, with the schema's columns (SPEC §1.1):
            ``t`` and the 12 states, 4 controls and 3 wind components are required, the
            other `ustar.data.episodes.COLUMNS` are optional, any other name is refused.
            SI units, one uniform time step (the training config's ``data.dt``).
            ``frame.attrs['params']``, if set, is stored as the episode's params.
        root: the dataset folder to write: new or empty.
        subsets: one subset name for all frames, one per frame, or None: each frame's
            ``attrs['subset']`` (as `ustar.load_dataset` returns them), else
            `DEFAULT_SUBSET`.

    Raises:
        DatasetError: a frame that does not fit the schema or holds non-finite values
            (named by its index, column and time), or a `root` that is not new or empty.
            Nothing is written then.
    """
    root = Path(root)
    if root.exists() and (not root.is_dir() or any(root.iterdir())):
        raise DatasetError(f"root={root} exists and is not an empty folder; give a new one")
    frames = list(frames)
    if not frames:
        raise DatasetError("from_frames: no frames given")
    if isinstance(subsets, str) or subsets is None:
        names = [subsets or getattr(f, "attrs", {}).get("subset") or DEFAULT_SUBSET
                 for f in frames]
    else:
        names = [str(s) for s in subsets]
        if len(names) != len(frames):
            raise DatasetError(f"from_frames: {len(names)} subset names for {len(frames)} "
                               "frames; give one name, or one per frame")
    episodes = [_episode_of(f, i, names[i], f"frame {i}") for i, f in enumerate(frames)]
    work = root.with_name(f".{root.name}.frames-tmp")  # swapped in only when complete
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    try:
        entries = []
        for ep in episodes:
            rel = episode_file(ep.subset, ep.id)
            entries.append({"id": ep.id, "subset": ep.subset, "file": rel,
                            "sha256": write_episode(work / rel, ep), "params": ep.params})
        manifest = {"format": FORMAT, "kind": "frames",
                    "subsets": list(dict.fromkeys(names)), "episodes": entries,
                    "config": None,
                    "regenerate": "write the frames again with ustar.data.from_frames "
                                  "into a new folder"}
        atomic_write_json(work / MANIFEST, manifest)
        if root.exists():
            root.rmdir()  # empty (checked above)
        work.rename(root)
    finally:
        if work.exists():
            shutil.rmtree(work)
    return manifest


# -- a split of a folder ------------------------------------------------------------------
def check_split(split: dict[str, Any]) -> dict[str, float]:
    """The role fractions of a ``data.split`` config ({train, val, test, seed}), checked."""
    keys = {*ROLES, "seed"}
    if set(split) != keys:
        raise DatasetError(f"data.split={split}: give exactly the keys {sorted(keys)}")
    fractions = {r: split[r] for r in ROLES}
    seed = split["seed"]
    if (any(isinstance(f, bool) or not isinstance(f, int | float) or f < 0
            for f in fractions.values())
            or abs(sum(fractions.values()) - 1.0) > 1e-9 or not fractions["train"] > 0
            or isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise DatasetError(f"data.split={split}: train, val and test are fractions >= 0 "
                           "summing to 1 (train > 0), seed an integer >= 0")
    return {r: float(f) for r, f in fractions.items()}


def split_episodes(ids: Sequence[int], split: dict[str, Any]) -> dict[int, str]:
    """Each episode id's role: a permutation seeded by ``split['seed']``, dealt in order.

    Val and test get ``round(fraction * n)`` episodes each (at least one where the
    fraction is above 0), train the rest; the result depends on the ids and the split
    config only. Raises `DatasetError` when there are too few episodes for every role.
    """
    fractions = check_split(split)
    ordered = sorted(int(i) for i in ids)
    n = len(ordered)
    counts = {r: max(1, round(fractions[r] * n)) if fractions[r] > 0 else 0
              for r in ("val", "test")}
    counts["train"] = n - counts["val"] - counts["test"]
    if counts["train"] < 1:
        raise DatasetError(f"{n} episode(s) are too few for the split {fractions} (train "
                           "needs at least one, val and test one each where their fraction "
                           "is above 0); convert more flights, or lower min_segment_s")
    order = np.random.default_rng(int(split["seed"])).permutation(n)
    roles = [r for r in ROLES for _ in range(counts[r])]
    return {ordered[int(k)]: roles[pos] for pos, k in enumerate(order)}


def split_folder(source: str | os.PathLike[str], split: dict[str, Any],
                 split_root: str | os.PathLike[str] | None = None) -> Path:
    """Where the split of `source` is written.

    `split_root`, else ``SOURCE/splits/seed<S>-train<f>-val<f>-test<f>`` (absolute).
    """
    if split_root is not None:
        return Path(split_root).expanduser().resolve()
    check_split(split)
    name = f"seed{split['seed']}-" + "-".join(f"{r}{float(split[r]):g}" for r in ROLES)
    return Path(source).expanduser().resolve() / SPLITS_DIR / name


def split_manifest(source: str | os.PathLike[str], subsets: Sequence[str],
                   split: dict[str, Any], folder: str | os.PathLike[str]) -> dict[str, Any]:
    """The manifest of the split of `source`'s `subsets`, to be written in `folder`.

    The source's episode entries with their checksums, each under its role and with its file
    named relative to `folder`.
    """
    source, folder = Path(source).resolve(), Path(folder).resolve()
    manifest = read_manifest(source)
    if manifest.get("kind") == "split":
        raise DatasetError(f"data.root={source} is itself a split; name the folder it was "
                           "drawn from")
    if "kind" not in manifest:  # a generated folder: its rows' inputs must fly their own step
        check_input_timing(source, manifest)
    known = list(dict.fromkeys(e["subset"] for e in manifest["episodes"]))
    unknown = [s for s in subsets if s not in known]
    if unknown:
        raise DatasetError(f"data.root={source} has no subset {unknown}; it has {known} "
                           "(set data.subsets)")
    entries = [e for e in manifest["episodes"] if e["subset"] in subsets]
    unwritten = [e["file"] for e in entries if e.get("sha256") is None]
    if unwritten:
        raise DatasetError(f"data.root={source}: {len(unwritten)} episode(s) not written "
                           f"yet ({unwritten[:3]}); finish making the folder first")
    roles = split_episodes([e["id"] for e in entries], split)
    timing = input_timing_of(manifest)  # None for recorded flights: nothing to record
    episodes = [{"id": e["id"], "subset": roles[e["id"]],
                 "file": os.path.relpath(source / e["file"], folder), "sha256": e["sha256"],
                 "params": {**(e.get("params") or {}), "source_subset": e["subset"]}}
                for e in sorted(entries, key=lambda e: e["id"])]
    return {"format": FORMAT, "kind": "split", "subsets": list(ROLES),
            "source": {"root": os.path.relpath(source, folder), "subsets": list(subsets),
                       "kind": manifest.get("kind"),
                       **({} if timing is None else {INPUT_TIMING_KEY: timing})},
            "split": dict(split), "episodes": episodes, "config": None,
            "regenerate": f"repair the folder it splits ({source}), then train again"}


def check_source(source: str | os.PathLike[str], subsets: Sequence[str],
                 split: dict[str, Any] | None, make: str | None = None) -> None:
    """Refuse, before any work, a source that cannot give the split.

    A missing source folder (naming how it is made), subsets it lacks, or too few episodes for
    `split` (None: the folder's own train/val/test).
    """
    source = Path(source)
    if not (source / MANIFEST).is_file():
        how = f"; make it first: {make}" if make else ""
        raise DatasetError(f"data.root={source} holds no dataset (no {MANIFEST}){how}")
    if split is not None:
        split_manifest(source, subsets, split, source)


def write_split(source: str | os.PathLike[str], subsets: Sequence[str],
                split: dict[str, Any], folder: str | os.PathLike[str]) -> dict[str, Any]:
    """Write the split's manifest into `folder` (or find the same one there) and return it.

    Raises:
        DatasetError: `folder` holds another split (the source's episodes changed since,
            or another config): it is never overwritten, since runs name it.
    """
    folder = Path(folder)
    manifest = split_manifest(source, subsets, split, folder)
    path = folder / MANIFEST
    if path.is_file():
        try:
            old = json.loads(path.read_text())
        except (OSError, ValueError):
            old = None
        # a split written before splits recorded their source's input timing is the same one
        unrecorded = {**manifest, "source": {k: v for k, v in manifest["source"].items()
                                             if k != INPUT_TIMING_KEY}}
        if old in (manifest, unrecorded):
            return manifest
        raise DatasetError(f"{folder} holds another split of {source} (its episodes or the "
                           "split config changed since it was written); runs trained on it "
                           "name it, so it is kept: pass data.split_root=NEW_FOLDER, or "
                           "delete it to split again")
    if folder.exists() and any(folder.iterdir()):
        raise DatasetError(f"data.split_root={folder} is not empty and holds no split; "
                           "give a new or empty folder")
    atomic_write_json(path, manifest)
    return manifest


class SplitDataModule(FlightDataModule):
    """Windows of a deterministic train/val/test split of a dataset folder's episodes.

    Args:
        root: the split's folder, where its manifest is (or is to be) written; with
            `source` None, the folder to split (its split then goes to `split_folder`).
        source: the folder split (``python -m ustar.data.px4`` or `from_frames` output).
        subsets: the source's subsets whose episodes are split.
        split: ``{train, val, test, seed}``: fractions of the episodes and the permutation
            seed (`split_episodes`); None trains on the folder's own train/val/test subsets.
        split_root: where the split is written (None: `split_folder`'s default).
        dt: the model's time step [s]; every episode must be sampled at it.
        make: how the source folder is made (the hint when it is missing).
        **kwargs: `FlightDataModule`'s loader settings (history, batch_size, ...).
    """

    def __init__(self, root: str, subsets: Sequence[str], dt: float,
                 split: dict[str, Any] | None = None, source: str | None = None,
                 split_root: str | None = None, make: str | None = None,
                 **kwargs: Any) -> None:
        if split is not None and source is None:
            source, root = root, str(split_folder(root, split, split_root))
        super().__init__(root, generator=None, **kwargs)
        self.source = None if source is None else Path(source)
        self.source_subsets = list(subsets)
        self.split_config = None if split is None else dict(split)
        self.dt, self.make = float(dt), make

    def prepare_data(self) -> None:
        """Check that the source exists and write (or find) the split's manifest."""
        if self.source is None or self.split_config is None:  # the folder's own subsets
            check_source(self.root, self.source_subsets, None, self.make)
            return
        check_source(self.source, self.source_subsets, None, self.make)
        write_split(self.source, self.source_subsets, self.split_config, self.root)

    def setup(self, stage: str | None = None) -> None:
        """`FlightDataModule.setup`, after checking every episode's time step."""
        if self.dataset is None:
            self.prepare_data()
        super().setup(stage)
        assert self.dataset is not None
        for eps in self.dataset.by_subset.values():
            for ep in eps:
                steps = np.diff(ep.t)
                if not np.allclose(steps, self.dt, rtol=1e-6, atol=1e-9):
                    raise DatasetError(
                        f"{self.root}: episode {ep.id} is sampled every "
                        f"{float(np.median(steps)):g} s, but data.dt={self.dt:g}; resample "
                        "it onto one uniform clock of data.dt, or set data.dt to its step")
