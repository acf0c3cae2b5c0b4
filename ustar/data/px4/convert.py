"""PX4 ULog -> ustar episodes (SPEC §5): the order of the steps, and the manifest.

For each log, in sorted file-name order: check its structure (truncation), read the needed
topics and pick one instance per topic (`ulog`), clean each topic's clock (`resample`),
map the actuators through the logged control-allocation parameters (`actuators`),
resample everything onto one 50 Hz clock (`resample`: continuous signals interpolated,
actuators held), split at gaps, resets, invalid estimates, NaN actuators and low ground
speed and keep the segments that are long enough (`segments`), and record every decision
in the manifest. Nothing here looks at a model.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ustar.data.episodes import (
    FORMAT,
    MANIFEST,
    OBS_NAMES,
    Episode,
    atomic_write_json,
    episode_file,
    sha256_file,
    write_episode,
)
from ustar.data.px4.actuators import build_mapping
from ustar.data.px4.errors import ConversionError
from ustar.data.px4.resample import (
    HELD_TOPICS,
    Series,
    clean_series,
    common_grid,
    on_grid,
    resample,
)
from ustar.data.px4.segments import Segment, cut_segment, invalid_ticks, runs, ustar_channels
from ustar.data.px4.ulog import pick_instances, read_ulog, scan_structure

__all__ = ["ConversionError", "LogResult", "convert_dataset", "convert_log", "find_logs"]


@dataclass
class LogResult:
    """A log's manifest record and its kept segments."""

    record: dict[str, Any]
    segments: list[Segment] = field(default_factory=list)


# -- one log ------------------------------------------------------------------------------
def convert_log(path: Path, cfg: Mapping[str, Any], name: str) -> LogResult:
    """Convert one ULog file into segments, recording every decision.

    `cfg` holds the converter settings (conf/px4.yaml as a dict; a DictConfig works too).

    Never raises for bad input: a log that cannot be used comes back with
    ``record["status"] == "excluded"`` and the reason.
    """
    record: dict[str, Any] = {"file": name, "path": str(path), "status": "excluded",
                              "reason": None, "issues": [], "segments": []}
    result = LogResult(record=record)
    try:
        record["sha256"] = sha256_file(path)
        record["size_bytes"] = int(path.stat().st_size)
        structure = scan_structure(path)
        record["structure"] = structure
        if structure["truncated"]:
            record["issues"].append(f"{path}: last message cut off "
                                    f"({structure['truncated_bytes']} bytes missing): truncated")
            if cfg["exclude_truncated"]:
                raise ConversionError(f"{path}: truncated (exclude_truncated=true)")
        ulog = read_ulog(path, [cfg["topics"][k] for k in cfg["topics"]])
        if ulog.file_corruption:
            record["issues"].append(f"{path}: pyulog detected corruption (bytes skipped)")
            if cfg["exclude_corrupt"]:
                raise ConversionError(f"{path}: corrupt (pyulog skipped bytes); set "
                                      "exclude_corrupt=false to use what it could read")
        _convert_topics(ulog, cfg, path, result)
        record["status"] = "used" if result.segments else "excluded"
        if not result.segments:
            record["reason"] = "no segment passed the selection (see segments)"
    except ConversionError as err:
        record["reason"] = str(err)
    except OSError as err:
        record["reason"] = f"{path}: cannot read ({err})"
    except (KeyError, ValueError, IndexError) as err:
        # e.g. a topic logged with an older PX4 message definition that lacks a field
        record["reason"] = (f"{path}: unexpected log content ({type(err).__name__}: {err}); "
                            "check the topic fields against conf/px4.yaml")
    return result


def _convert_topics(ulog: Any, cfg: Mapping[str, Any], path: Path, result: LogResult) -> None:
    record = result.record
    chosen, record["instances"] = pick_instances(
        ulog, cfg["topics"], cfg["required"], cfg["wind"]["real_sources"],
        bool(cfg["wind"]["allow_beta_only"]),
        record["issues"])
    series: dict[str, Series] = {}
    record["counts"] = {}
    for key, d in chosen.items():
        s = clean_series(d.data, bool(cfg["prefer_timestamp_sample"]))
        if s.t_us.shape[0] < 2:
            raise ConversionError(f"{path}: topic {d.name} has {s.t_us.shape[0]} usable rows")
        series[key] = s
        record["counts"][d.name] = s.counts
        for what in ("zero_timestamp_sample", "zero_timestamp", "duplicates", "out_of_order"):
            if s.counts[what]:
                verb = "fell back to timestamp" if what == "zero_timestamp_sample" else "dropped"
                record["issues"].append(f"{d.name}: {s.counts[what]} rows with {what} ({verb})")
    servo = series["servos"].array("control")
    motor = series["motors"].array("control")
    mapping = build_mapping(ulog.initial_parameters, cfg, servo.shape[1], motor.shape[1])
    record["mapping"] = mapping.record()
    changed = sorted({k for _, k, _ in ulog.changed_parameters
                      if k.startswith(str(cfg["mapping"]["param_prefix"]))})
    if changed:
        record["issues"].append(f"parameters changed in flight (initial values used): {changed}")

    grid = common_grid([s.t_us for s in series.values()], float(cfg["rate_hz"]))
    if grid is None:
        raise ConversionError(f"{path}: the topics do not overlap in time")
    at = {k: resample(s.t_us, grid, float(cfg["gap_tolerance_s"][k]) * 1e6, k in HELD_TOPICS)
          for k, s in series.items()}
    sig = on_grid(series, at, grid, servo, motor, mapping.motors,
                  (str(cfg["wind"]["field_north"]), str(cfg["wind"]["field_east"])))
    invalid, breaks = invalid_ticks(series, at, sig, mapping.servo_channels(),
                                    list(cfg["validity_flags"]), cfg["reset_counters"],
                                    float(cfg["min_ground_speed_mps"]))
    bad = np.logical_or.reduce([np.zeros(grid.shape[0], dtype=bool), *invalid.values()])
    record["invalid_samples"] = {k: int(m.sum()) for k, m in invalid.items()}
    record["grid"] = {"start_us": int(grid[0]), "stop_us": int(grid[-1]),
                      "samples": int(grid.shape[0])}
    min_len = int(np.ceil(float(cfg["min_segment_s"]) * float(cfg["rate_hz"]))) + 1
    channels = ustar_channels(sig, mapping)
    for a, b in runs(~bad, breaks):
        seg: dict[str, Any] = {"start_us": int(grid[a]), "stop_us": int(grid[b - 1]),
                               "samples": b - a}
        if b - a < min_len:
            seg.update(kept=False, reason=f"{b - a} samples < minimum {min_len} "
                                          f"(min_segment_s={cfg['min_segment_s']})")
            record["segments"].append(seg)
            continue
        params = {
            "source_file": record["file"], "source_sha256": record["sha256"],
            "segment_start_us": seg["start_us"], "segment_stop_us": seg["stop_us"],
            "instances": {k: v["used"] for k, v in record["instances"].items()},
            "wind_source": record["instances"]["wind"]["sources"][
                record["instances"]["wind"]["used"]],
            "mapping_source": mapping.source, "position": str(cfg["position"]),
        }
        segment = cut_segment(channels, a, b, str(cfg["position"]), params)
        seg.update(kept=True, reason=None)
        record["segments"].append(seg)
        result.segments.append(segment)


# -- a dataset ----------------------------------------------------------------------------
def find_logs(inputs: str | Sequence[str]) -> list[tuple[str, Path]]:
    """``(name, path)`` of every log, sorted by name: the deterministic processing order.

    Args:
        inputs: a folder (searched recursively for ``*.ulg``), a file, or a list of either.

    Raises:
        ConversionError: an input does not exist or nothing was found.
    """
    items = [inputs] if isinstance(inputs, str | os.PathLike) else list(inputs)
    found: list[tuple[str, Path]] = []
    for item in items:
        p = Path(str(item))
        if p.is_dir():
            found.extend((str(f.relative_to(p)), f) for f in p.rglob("*.ulg"))
        elif p.is_file():
            found.append((p.name, p))
        else:
            raise ConversionError(f"input={item}: no such file or folder")
    if not found:
        raise ConversionError(f"input={inputs}: no .ulg files found")
    return sorted(found, key=lambda x: (x[0], str(x[1])))


def _check_root(root: Path, overwrite: bool) -> None:
    """Refuse a `root` we could damage.

    A file, a non-empty folder that is not a PX4 conversion of ours, or one of ours (without
    `overwrite`) or holding files of others.
    """
    if root.exists() and not root.is_dir():
        raise ConversionError(f"root={root} is a file; give a new or empty folder")
    if not root.is_dir() or not any(root.iterdir()):
        return
    manifest = root / MANIFEST
    try:
        old = json.loads(manifest.read_text()) if manifest.is_file() else None
    except (OSError, ValueError):
        old = None
    if not isinstance(old, dict) or old.get("kind") != "px4":
        raise ConversionError(f"root={root} is not empty and holds no PX4 conversion (no "
                              f"{MANIFEST} of kind px4); choose a new or empty folder")
    if not overwrite:
        raise ConversionError(f"root={root} already holds a dataset; choose another root "
                              "or pass overwrite=true")
    ours = {manifest} | {root / str(e.get("file")) for e in old.get("episodes", [])}
    others = sorted(str(f.relative_to(root)) for f in root.rglob("*")
                    if f.is_file() and f not in ours)
    if others:
        raise ConversionError(f"root={root} holds files the conversion did not write "
                              f"({others[:3]}{' ...' if len(others) > 3 else ''}); move "
                              "them out first (overwrite=true replaces the whole folder)")


def _swap_in(new: Path, root: Path) -> None:
    """Replace `root` (absent, empty or an old conversion) by the finished folder `new`."""
    old = root.with_name(f".{root.name}.px4-old")
    if old.exists():
        shutil.rmtree(old)
    if root.exists():
        root.rename(old)
    new.rename(root)
    if old.exists():
        shutil.rmtree(old)


def convert_dataset(inputs: str | Sequence[str], root: str | os.PathLike[str],
                    settings: Mapping[str, Any], overwrite: bool = False,
                    command: str | None = None) -> dict[str, Any]:
    """Convert logs into a ustar dataset folder and return its manifest.

    The conversion is written into a temporary folder beside `root` and swapped in only
    when it succeeded with at least one episode, so a failed or empty conversion leaves
    `root` as it was (the manifest returned then says why each log was excluded).

    Args:
        inputs: a folder (searched recursively for ``*.ulg``), a file, or a list of either.
        root: the dataset folder to write: new, empty, or an earlier conversion.
        settings: the converter settings, conf/px4.yaml's keys other than ``input``,
            ``root`` and ``overwrite`` (plain values; ``subset`` first, as there).
        overwrite: replace an earlier conversion in `root`.
        command: the command line recorded as the manifest's ``regenerate`` hint.

    Raises:
        ConversionError: bad `inputs`/`root`, or a `root` that is not an earlier
            conversion (or is one, without `overwrite`). Bad logs never raise: they are
            excluded with a reason.
    """
    root = Path(root)
    logs = find_logs(inputs)
    _check_root(root, overwrite)
    subset = str(settings["subset"])
    work = root.with_name(f".{root.name}.px4-tmp")
    if work.exists():  # left by an interrupted conversion
        shutil.rmtree(work)
    work.mkdir(parents=True)
    try:
        manifest = _convert_into(work, logs, root, inputs, settings, subset, overwrite, command)
        if manifest["episodes"]:
            _swap_in(work, root)
    finally:
        if work.exists():
            shutil.rmtree(work)
    return manifest


def _convert_into(work: Path, logs: list[tuple[str, Path]], root: Path,
                  inputs: str | Sequence[str], settings: Mapping[str, Any], subset: str,
                  overwrite: bool, command: str | None) -> dict[str, Any]:
    """Convert every log into the folder `work`; the manifest names `root`."""
    sources: list[dict[str, Any]] = []
    episodes: list[dict[str, Any]] = []
    for name, path in logs:
        res = convert_log(path, settings, name)
        for seg_meta, seg in zip([s for s in res.record["segments"] if s["kept"]], res.segments):
            eid = len(episodes)
            ep = Episode(id=eid, subset=subset, t=seg.t, states=seg.states,
                         controls=seg.controls, wind=seg.wind, params=seg.params)
            # Observations: the estimator's states as they are; available wherever kept.
            ep.extra = {o: seg.states[:, i] for i, o in enumerate(OBS_NAMES)}
            ep.extra["obs_available"] = np.ones(seg.t.shape[0])
            rel = episode_file(subset, eid)
            digest = write_episode(work / rel, ep)
            seg_meta["episode_id"] = eid
            episodes.append({"id": eid, "subset": subset, "file": rel, "sha256": digest,
                             "params": seg.params})
        sources.append(res.record)
    # the settings as conf/px4.yaml lays them out (input, root, subset, overwrite, ...)
    conf = json.loads(json.dumps({"input": inputs, "root": str(root), "subset": subset,
                                  "overwrite": overwrite, **settings}))
    manifest = {
        "format": FORMAT, "kind": "px4", "subsets": [subset], "sources": sources,
        "episodes": episodes, "config": conf,
        "regenerate": command or f"python -m ustar.data.px4 input={inputs} root={root} "
                                 "overwrite=true",
    }
    atomic_write_json(work / MANIFEST, manifest)
    return manifest
