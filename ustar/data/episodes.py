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
import re
import uuid
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ustar.channels import CONTROL_NAMES, JSB_POSITION_NAMES, STATE_NAMES, WIND_NAMES
from ustar.errors import UserError

MANIFEST = "manifest.json"
FORMAT = "ustar-dataset/1"
#: A generated dataset's manifest key and value saying that row k's controls and wind fly the
#: step k -> k+1 (`ustar.data.generation.sim._fly`). Folders generated before 2026-12-22 lack
#: it: their rows' inputs flew the step after (JSBSim integrates before it reads them).
INPUT_TIMING_KEY, INPUT_TIMING = "input_timing", "row k flies k -> k+1"
#: What a generated folder without `INPUT_TIMING_KEY` holds (generated before 2026-12-22).
LATE_INPUT_TIMING = "row k flies k+1 -> k+2"
#: The subsets a model is fitted on and selected with (train) and calibrated on (val).
FIT_SUBSETS = ("train", "val")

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
#: Keys of every ``episodes`` entry of a manifest (``sha256`` and ``params`` are null until
#: the episode is written).
ENTRY_KEYS: tuple[str, ...] = ("id", "subset", "file", "sha256", "params")
#: How a temporary file of `_atomic_replace` is named: ``.<target>.<pid>.<random>.tmp``
#: (older versions wrote ``.<target>.<random>.tmp``, without the writer's process id).
TMP_NAME = re.compile(r"\.(?P<target>.+?)\.(?:(?P<pid>\d+)\.)?[0-9a-z_]+\.tmp")


class DatasetError(UserError):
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


def nonfinite_problem(episode: Episode) -> str | None:
    """What is not finite in an episode (its first such sample: column and time), or None.

    ``t`` and the state, control and wind columns must be finite everywhere, and so must
    ``obs_available``; an ``obs_*`` column may hold NaN or inf only where ``obs_available``
    is 0, a documented gap (SPEC §1.1, §1.4). Other diagnostics are not checked. One
    vectorised pass over the episode.
    """
    names = ["t", *STATE_NAMES, *CONTROL_NAMES, *WIND_NAMES]
    parts = [episode.t[:, None], episode.states, episode.controls, episode.wind]
    available = episode.extra.get("obs_available")
    if available is not None:
        names.append("obs_available")
        parts.append(available[:, None])
    values = np.concatenate(parts, axis=1)
    bad = ~np.isfinite(values)
    obs = [n for n in OBS_NAMES if n in episode.extra]
    if obs:
        observed = np.stack([episode.extra[n] for n in obs], axis=1)
        # a gap is where obs_available is 0 (a NaN availability is reported itself)
        gap = np.zeros(episode.length, bool) if available is None else available == 0
        names.extend(obs)
        values = np.concatenate([values, observed], axis=1)
        bad = np.concatenate([bad, ~np.isfinite(observed) & ~gap[:, None]], axis=1)
    if not bad.any():
        return None
    row = int(np.argmax(bad.any(axis=1)))
    col = int(np.argmax(bad[row]))
    name, t = names[col], episode.t[row]
    rule = ("obs_* columns may be non-finite only where obs_available is 0"
            if name in obs else "t, state, control and wind columns must be finite")
    return (f"column {name!r} is {values[row, col]} at t={t:.6g} s (row {row}; "
            f"{int(bad.sum())} non-finite value(s) in the file); {rule}")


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
    # a unique name created with open(..., "x"), not mkstemp: the file gets the umask's usual
    # mode (mkstemp's is 0600); the writer's pid in the name tells orphans from live writes
    tmp = path.parent / f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp"
    try:
        with open(tmp, "xb"):
            pass
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _running(pid: int) -> bool:
    """Whether a process `pid` runs on this machine (it may belong to another user)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_orphan_tmp(folder: str | os.PathLike[str], target_glob: str = "*") -> list[Path]:
    """Delete the temporary files that interrupted atomic writes left in `folder`.

    A temporary file is an orphan when the process named in it no longer runs (or, written
    by an older version, it names none); a live writer's file is kept.

    Args:
        folder: the folder holding the targets.
        target_glob: whose leftovers (``episode_*.parquet``, ``manifest.json``).

    Returns:
        the files removed.
    """
    removed = []
    for tmp in Path(folder).glob(f".{target_glob}.*.tmp"):
        m = TMP_NAME.fullmatch(tmp.name)
        if m is None or not tmp.is_file():
            continue
        if m["pid"] is not None and _running(int(m["pid"])):
            continue
        tmp.unlink(missing_ok=True)
        removed.append(tmp)
    return removed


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
    """Read one episode file.

    Raises:
        DatasetError: a truncated or unreadable file, a missing column, or a non-finite
            value where none may be (`nonfinite_problem`: the column and the time).
    """
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as err:
        raise DatasetError(f"{path}: cannot read episode file ({err})") from err
    episode = Episode.from_table(table, episode_id, subset, params, source=str(path))
    problem = nonfinite_problem(episode)
    if problem is not None:
        raise DatasetError(f"{path}: {problem}")
    return episode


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
    for i, entry in enumerate(manifest["episodes"]):
        is_dict = isinstance(entry, dict)
        missing = [k for k in ENTRY_KEYS if k not in entry] if is_dict else list(ENTRY_KEYS)
        if missing:
            who = f"episode {entry['id']}" if is_dict and "id" in entry else f"episodes[{i}]"
            raise DatasetError(
                f"{path}: {who} has no {', '.join(repr(k) for k in missing)} key; restore it "
                "(sha256 and params may be null: the episode is then generated again) or "
                f"regenerate the folder: {regenerate_hint(root, manifest)}")
    return manifest


def hydra_string(value: str) -> str:
    """`value` as a Hydra override value: bare if it is a plain word or path, else quoted."""
    if re.fullmatch(r"[A-Za-z_/][\w\-./]*", value) and value not in ("null", "true", "false"):
        return value
    return "'" + value.replace("'", "\\'") + "'"


def root_argument(root: str | os.PathLike[str]) -> str:
    """The ``root=DIR`` argument of a command that writes the dataset folder `root`."""
    return f"root={hydra_string(str(Path(root).resolve()))}"


#: The ``root=`` argument of a recorded command (bare, or in Hydra's single quotes).
ROOT_ARGUMENT = re.compile(r"(?<!\S)root=('(?:[^'\\]|\\.)*'|\S+)")


def regenerate_hint(root: str | os.PathLike[str], manifest: dict[str, Any]) -> str:
    """The command that repairs the dataset folder `root`, as its manifest records it.

    The command names `root` itself (the manifest of a moved or copied folder names where it
    was made).
    """
    hint = manifest.get("regenerate")
    if not hint:
        return f"regenerate the dataset in {root}"
    return ROOT_ARGUMENT.sub(lambda _: root_argument(root), str(hint), count=1)


#: Differing keys a refusal names at most (the rest are counted), so that it stays one line.
MAX_LISTED_DIFFERENCES = 8


def config_diff(old: Any, new: Any, prefix: str = "") -> list[str]:
    """``key: old -> new`` for every dotted key where two nested dicts differ."""
    if isinstance(old, dict) and isinstance(new, dict):
        keys = list(dict.fromkeys([*old, *new]))
        return [d for k in keys
                for d in config_diff(old.get(k, "<absent>"), new.get(k, "<absent>"),
                                     f"{prefix}{k}.")]
    return [] if old == new else [f"{prefix[:-1]}: {old!r} -> {new!r}"]


def input_timing_of(manifest: dict[str, Any]) -> str | None:
    """Which step a generated folder's row inputs fly; None for recorded flights.

    Own flights and PX4 logs (manifests with a ``kind``) hold the inputs as they were
    logged, so there is nothing to compare; a split (``ustar.data.own``) has its source's.
    """
    if manifest.get("kind") == "split":  # a split of a folder: that folder's (if recorded)
        return (manifest.get("source") or {}).get(INPUT_TIMING_KEY)
    if "kind" in manifest:
        return None
    return str(manifest.get(INPUT_TIMING_KEY, LATE_INPUT_TIMING))


def fit_fingerprint(manifest: dict[str, Any]) -> str:
    """SHA-256 over the train and val episodes' ids and checksums in a manifest.

    Equal exactly when a folder holds the episodes a model was fitted and calibrated on,
    wherever their files lie (a split names them relative to its own folder).
    """
    rows = sorted((str(e["subset"]), int(e["id"]), str(e["sha256"]))
                  for e in manifest["episodes"] if e["subset"] in FIT_SUBSETS)
    return hashlib.sha256(json.dumps(rows).encode()).hexdigest()


def check_input_timing(root: str | os.PathLike[str], manifest: dict[str, Any]) -> None:
    """Refuse a generated folder whose rows' controls and wind fly the step after their own.

    Generated before 2026-12-22 (no `INPUT_TIMING_KEY`): training on it would teach the
    models, and score the prior, one sample out of step. Regenerating takes seconds.
    """
    if manifest.get(INPUT_TIMING_KEY) == INPUT_TIMING:
        return
    raise DatasetError(
        f"{root} was generated before 2026-12-22, when each row's controls and wind flew "
        "the step after its own (one sample late: JSBSim integrates before it reads them); "
        f"delete the folder and regenerate it ({regenerate_hint(root, manifest)}), or "
        "give another data.root")


def check_same_config(root: str | os.PathLike[str], manifest: dict[str, Any],
                      config: dict[str, Any]) -> None:
    """Raise `DatasetError` naming the differing keys unless `root` was made with `config`.

    `config` is a generator config; what `root` was made with is read from its manifest.
    """
    check_input_timing(root, manifest)
    diffs = config_diff(manifest.get("config") or {}, config)
    if not diffs:
        return
    listed = "; ".join(diffs[:MAX_LISTED_DIFFERENCES])
    if len(diffs) > MAX_LISTED_DIFFERENCES:
        listed += f"; and {len(diffs) - MAX_LISTED_DIFFERENCES} more"
    raise DatasetError(
        f"{root} was generated with a different dataset config (folder -> requested: "
        f"{listed}); use another root, delete the folder, regenerate it with its own config "
        f"({regenerate_hint(root, manifest)}), or train on it as it is with "
        "data.generator=from_manifest")


#: ``data.generator=from_manifest``: use a dataset folder with the config it records. The
#: override gives this string; ``conf/generator/from_manifest.yaml`` gives {FROM_MANIFEST: true}.
FROM_MANIFEST = "from_manifest"


def is_from_manifest(generator: Any) -> bool:
    """Whether a generator config is the ``from_manifest`` option (either form)."""
    return generator == FROM_MANIFEST or (isinstance(generator, dict)
                                          and generator.get(FROM_MANIFEST) is True)


def resolve_generator(root: str | os.PathLike[str],
                      generator: dict[str, Any] | str | None) -> dict[str, Any] | None:
    """The generator config to use the dataset folder `root` with.

    Args:
        root: the dataset folder (it need not exist yet).
        generator: a generator config (``conf/generator/c172x.yaml``), the ``from_manifest``
            option (`is_from_manifest`), or None (nothing compared: the folder as it is).

    Returns:
        `generator`, once the folder's manifest (if there is one) is found to record the
        same; for ``from_manifest``, the config that the folder's manifest records.

    Raises:
        DatasetError: the folder records another config (naming the differing keys), or
            ``from_manifest`` comes with other keys or without a dataset folder.
    """
    manifest = read_manifest(root) if (Path(root) / MANIFEST).is_file() else None
    if is_from_manifest(generator):
        extra = sorted(k for k in generator if k != FROM_MANIFEST) \
            if isinstance(generator, dict) else []
        if extra:
            raise DatasetError("data.generator=from_manifest takes the folder's own config; "
                               f"drop the other data.generator keys {extra}")
        if manifest is None:
            raise DatasetError(f"data.generator=from_manifest: {root} holds no {MANIFEST}; "
                               "point data.root at an existing dataset folder")
        check_input_timing(root, manifest)
        return manifest.get("config")
    if isinstance(generator, str):
        raise DatasetError(f"data.generator={generator}: not a generator config; choose "
                           "data.generator=from_manifest or a file of conf/generator/")
    if generator is not None and manifest is not None:
        check_same_config(root, manifest, generator)
    return generator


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
            try:
                episode = read_episode(root / entry["file"], entry["id"], entry["subset"],
                                       entry.get("params"))
            except DatasetError as err:
                raise DatasetError(f"{err}. To repair: delete the file, then "
                                   f"{regenerate_hint(root, manifest)}") from None
            by_subset[entry["subset"]].append(episode)
    return Dataset(root=root, manifest=manifest, by_subset=by_subset)
