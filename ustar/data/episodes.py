"""Episode schema and dataset I/O (SPEC §1.1, §1.6).

A dataset is a folder holding ``manifest.json`` and one Parquet file per episode under its
subset (``test/episode_0048.parquet``). Every file is written to a temporary name and
renamed, so an interrupted writer never leaves a half file. The loader checks the
manifest, and on request every file's SHA-256, and names each problem with the command
that repairs it.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ustar.channels import CONTROL_NAMES, JSB_POSITION_NAMES, STATE_NAMES, WIND_NAMES

MANIFEST = "manifest.json"
FORMAT = "ustar-dataset/1"

APPLIED_NAMES = tuple(f"{c}_applied" for c in CONTROL_NAMES)
OBS_NAMES = tuple(f"obs_{s}" for s in STATE_NAMES)
#: Every column of an episode file, in file order (SPEC §1.1).
COLUMNS: tuple[str, ...] = (
    "t",
    *STATE_NAMES,
    *JSB_POSITION_NAMES,
    *CONTROL_NAMES,
    *APPLIED_NAMES,
    *WIND_NAMES,
    *OBS_NAMES,
    "obs_available",
)
#: Columns an episode must have for the models (the rest are diagnostics).
REQUIRED_COLUMNS: tuple[str, ...] = ("t", *STATE_NAMES, *CONTROL_NAMES, *WIND_NAMES)


class DatasetError(RuntimeError):
    """A dataset folder is missing, incomplete, corrupt or made with another config."""


@dataclass
class Episode:
    """One episode as arrays with named channels, in SI units.

    Shapes:
        t: (T,);  states: (T, 12);  controls: (T, 4);  wind: (T, 3)
        extra: every other stored column by name, each (T,)
    """

    id: int
    subset: str
    t: np.ndarray
    states: np.ndarray
    controls: np.ndarray
    wind: np.ndarray
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict)

    @property
    def length(self) -> int:
        """Number of samples T."""
        return int(self.t.shape[0])

    def column(self, name: str) -> np.ndarray:
        """Any stored column by name (state, control, wind or extra)."""
        for names, arr in (
            (STATE_NAMES, self.states),
            (CONTROL_NAMES, self.controls),
            (WIND_NAMES, self.wind),
        ):
            if name in names:
                return arr[:, names.index(name)]
        if name == "t":
            return self.t
        if name in self.extra:
            return self.extra[name]
        raise KeyError(f"episode {self.id} has no column {name!r}")

    def to_table(self) -> pa.Table:
        """The episode as a Parquet table in `COLUMNS` order (extras in their own order)."""
        data: dict[str, np.ndarray] = {"t": self.t}
        data.update({n: self.states[:, i] for i, n in enumerate(STATE_NAMES)})
        data.update({n: self.controls[:, i] for i, n in enumerate(CONTROL_NAMES)})
        data.update({n: self.wind[:, i] for i, n in enumerate(WIND_NAMES)})
        data.update(self.extra)
        order = [c for c in COLUMNS if c in data] + [c for c in data if c not in COLUMNS]
        return pa.table({c: np.ascontiguousarray(data[c], dtype=np.float64) for c in order})

    @staticmethod
    def from_table(table: pa.Table, episode_id: int, subset: str,
                   params: dict[str, Any] | None = None, source: str = "") -> Episode:
        """Build an episode from a table; `source` names the file in error messages."""
        missing = [c for c in REQUIRED_COLUMNS if c not in table.column_names]
        if missing:
            raise DatasetError(f"{source or 'episode'}: missing columns {missing}")
        cols = {c: table.column(c).to_numpy().astype(np.float64, copy=False)
                for c in table.column_names}
        return Episode(
            id=episode_id,
            subset=subset,
            t=cols.pop("t"),
            states=np.stack([cols.pop(n) for n in STATE_NAMES], axis=1),
            controls=np.stack([cols.pop(n) for n in CONTROL_NAMES], axis=1),
            wind=np.stack([cols.pop(n) for n in WIND_NAMES], axis=1),
            extra=cols,
            params=dict(params or {}),
        )


def episode_file(subset: str, episode_id: int) -> str:
    """Relative path of an episode file inside a dataset folder."""
    return f"{subset}/episode_{episode_id:04d}.parquet"


def sha256_file(path: str | os.PathLike[str]) -> str:
    """SHA-256 hex digest of a file, streamed."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def _atomic_replace(path: Path, write: Any) -> None:
    """Call `write(tmp_path)` and rename the result onto `path` (same folder, atomic)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write a text file atomically."""
    _atomic_replace(Path(path), lambda tmp: tmp.write_text(text))


def atomic_write_json(path: str | os.PathLike[str], obj: Any) -> None:
    """Write JSON atomically (sorted keys, indented, so equal content gives equal bytes)."""
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True, allow_nan=False) + "\n")


def write_episode(path: str | os.PathLike[str], episode: Episode) -> str:
    """Write an episode to Parquet atomically and return the file's SHA-256.

    The bytes depend only on the data: no timestamps, fixed compression, no statistics
    that vary between pyarrow builds.
    """
    table = episode.to_table()

    def write(tmp: Path) -> None:
        pq.write_table(table, tmp, compression="zstd", compression_level=3,
                       write_statistics=False, use_dictionary=False)

    target = Path(path)
    _atomic_replace(target, write)
    return sha256_file(target)


def read_episode(path: str | os.PathLike[str], episode_id: int, subset: str,
                 params: dict[str, Any] | None = None) -> Episode:
    """Read one episode file; a truncated or unreadable file raises `DatasetError`."""
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as err:
        raise DatasetError(f"{path}: cannot read episode file ({err})") from err
    return Episode.from_table(table, episode_id, subset, params, source=str(path))


def read_manifest(root: str | os.PathLike[str]) -> dict[str, Any]:
    """Read and sanity-check ``manifest.json`` of a dataset folder."""
    path = Path(root) / MANIFEST
    if not path.is_file():
        raise DatasetError(f"{root}: no {MANIFEST}; this is not a ustar dataset folder "
                           f"(generate one with `python -m ustar.data.generate root={root}`)")
    try:
        manifest: dict[str, Any] = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise DatasetError(f"{path}: not valid JSON ({err})") from err
    if manifest.get("format") != FORMAT:
        raise DatasetError(f"{path}: format {manifest.get('format')!r}, expected {FORMAT!r}")
    if not isinstance(manifest.get("episodes"), list):
        raise DatasetError(f"{path}: no 'episodes' list")
    return manifest


def regenerate_hint(root: str | os.PathLike[str], manifest: dict[str, Any]) -> str:
    """The command that repairs a dataset folder, as the manifest records it."""
    hint = manifest.get("regenerate")
    return str(hint) if hint else f"regenerate the dataset in {root}"


def check_dataset(root: str | os.PathLike[str], subsets: Sequence[str] | None = None,
                  checksums: bool = True) -> list[str]:
    """Every problem of a dataset folder against its manifest (empty list: all good)."""
    root = Path(root)
    manifest = read_manifest(root)
    problems = []
    for entry in manifest["episodes"]:
        if subsets is not None and entry["subset"] not in subsets:
            continue
        path = root / entry["file"]
        if entry.get("sha256") is None:
            problems.append(f"{entry['file']}: not generated yet")
        elif not path.is_file():
            problems.append(f"{entry['file']}: missing")
        elif checksums and sha256_file(path) != entry["sha256"]:
            problems.append(f"{entry['file']}: SHA-256 differs from the manifest "
                            "(modified or truncated)")
    return problems


@dataclass
class Dataset:
    """A loaded dataset folder: its manifest and episodes grouped by subset."""

    root: Path
    manifest: dict[str, Any]
    by_subset: dict[str, list[Episode]]

    @property
    def subsets(self) -> list[str]:
        """Subset names in manifest order."""
        return list(self.by_subset)

    def episodes(self, subset: str) -> list[Episode]:
        """The episodes of one subset, in id order."""
        if subset not in self.by_subset:
            raise DatasetError(f"{self.root}: no subset {subset!r}; it has {self.subsets}")
        return self.by_subset[subset]


def load_dataset(root: str | os.PathLike[str], subsets: Iterable[str] | None = None,
                 verify: bool = True) -> Dataset:
    """Load a dataset folder, checking it against its manifest first.

    Args:
        root: the dataset folder.
        subsets: subsets to load (default: all in the manifest).
        verify: also compare every file's SHA-256 with the manifest.

    Raises:
        DatasetError: naming every missing, truncated or modified file and how to regenerate.
    """
    root = Path(root)
    manifest = read_manifest(root)
    wanted = None if subsets is None else list(subsets)
    known = list(dict.fromkeys(e["subset"] for e in manifest["episodes"]))
    if wanted is not None:
        unknown = [s for s in wanted if s not in known]
        if unknown:
            raise DatasetError(f"{root}: unknown subsets {unknown}; it has {known}")
    problems = check_dataset(root, wanted, checksums=verify)
    if problems:
        listing = "\n  ".join(problems)
        raise DatasetError(f"dataset {root} has {len(problems)} problem(s):\n  {listing}\n"
                           f"To repair: {regenerate_hint(root, manifest)} "
                           "(only missing or damaged episodes are regenerated; "
                           "delete damaged files first)")
    by_subset: dict[str, list[Episode]] = {s: [] for s in known if wanted is None or s in wanted}
    for entry in sorted(manifest["episodes"], key=lambda e: e["id"]):
        if entry["subset"] in by_subset:
            by_subset[entry["subset"]].append(read_episode(
                root / entry["file"], entry["id"], entry["subset"], entry.get("params")))
    return Dataset(root=root, manifest=manifest, by_subset=by_subset)
