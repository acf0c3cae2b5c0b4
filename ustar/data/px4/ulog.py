"""Reading a ULog file: its message structure, the needed topics, one instance per topic.

pyulog parses the file; `scan_structure` walks the message headers itself, since pyulog
stops silently at a message cut off by the end of the file.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ustar.data.px4.errors import ConversionError

HEADER_SIZE = 16
MAGIC = b"ULog\x01\x12\x35"


def scan_structure(path: Path) -> dict[str, Any]:
    """Walk the message headers of a ULog file: is it cut inside a message?

    pyulog stops silently at a cut-off message, so this is the only place truncation shows.

    Raises:
        ConversionError: the file is empty, too short or not a ULog file.
    """
    size = path.stat().st_size
    if size < HEADER_SIZE:
        raise ConversionError(f"{path}: {size} bytes, shorter than the 16-byte ULog header "
                              "(truncated or not a ULog file)")
    block = 1 << 22  # read in 4 MiB blocks: memory stays flat for 170 MB logs
    unpack = struct.Struct("<H").unpack_from
    with open(path, "rb") as fh:
        if fh.read(len(MAGIC)) != MAGIC:
            raise ConversionError(f"{path}: no ULog magic bytes; not a PX4 .ulg file")
        pos, n = HEADER_SIZE, 0  # pos: absolute offset of the next message header
        while pos + 3 <= size:
            fh.seek(pos)
            buf = fh.read(block)
            off = 0
            while off + 3 <= len(buf):
                off += 3 + unpack(buf, off)[0]
                n += 1
            pos += off
    return {"messages": n, "truncated": pos != size,
            "truncated_bytes": int(abs(pos - size))}


def read_ulog(path: Path, topic_names: Sequence[str]) -> Any:
    """The ``pyulog.ULog`` of a file, holding only the named topics.

    Raises:
        ConversionError: pyulog cannot parse the file.
    """
    from pyulog import ULog  # imported here: only the converter needs it

    try:
        return ULog(str(path), message_name_filter_list=list(topic_names),
                    disable_str_exceptions=True)
    except Exception as err:  # pyulog raises many types on malformed input
        raise ConversionError(f"{path}: pyulog cannot read it ({type(err).__name__}: "
                              f"{err}); the file is corrupt or not a ULog log") from err


def pick_instances(ulog: Any, topics: Mapping[str, str], required: Sequence[str],
                   real_sources: Sequence[int], allow_beta_only: bool,
                   issues: list[str]) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """One pyulog dataset per topic key; the wind instance must have a real airspeed source.

    Args:
        ulog: the parsed log.
        topics: topic key (``local_position``, ..., ``wind``) -> PX4 topic name.
        required: topic keys that must be present.
        real_sources: ``airspeed_wind.source`` values of an airspeed-fused estimate.
        allow_beta_only: without such an instance, use the sideslip-only one (else raise).
        issues: the log's issue list; a choice worth reporting is appended to it.

    Returns:
        ``(datasets, instances)``: the chosen pyulog dataset per key, and per key the
        instances available, the one used and why (the manifest's ``instances``).

    Raises:
        ConversionError: a required topic is missing, or no wind instance is usable.
    """
    by_name: dict[str, dict[int, Any]] = {}
    for d in ulog.data_list:
        by_name.setdefault(d.name, {})[int(d.multi_id)] = d
    missing = [f"{topics[k]} ({k})" for k in required if topics[k] not in by_name]
    if missing:
        raise ConversionError(f"required topics missing: {', '.join(missing)}; the log must "
                              "hold them (check the PX4 logger profile) or drop them from "
                              "`required` in conf/px4.yaml")
    chosen, inst = {}, {}
    for key in topics:
        name = topics[key]
        if name not in by_name:
            continue
        ids = sorted(by_name[name])
        if key == "wind":
            src = {m: int(np.bincount(by_name[name][m].data["source"].astype(np.int64)).argmax())
                   for m in ids}
            real = [m for m in ids if src[m] in real_sources]
            if real:
                pick, why = real[0], f"first instance with a real airspeed source ({src[real[0]]})"
            elif allow_beta_only:
                pick, why = ids[0], "no airspeed-fused instance: sideslip-only estimate used"
                issues.append(f"{name}: {why}")
            else:
                raise ConversionError(
                    f"{name}: no instance with a real airspeed source (sources {src}, "
                    f"wanted one of {list(real_sources)}); set "
                    "wind.allow_beta_only=true to use the sideslip-only estimate")
            inst[key] = {"available": ids, "used": pick, "sources": src, "why": why}
        else:
            pick = ids[0]
            inst[key] = {"available": ids, "used": pick,
                         "why": "only instance" if len(ids) == 1 else "lowest instance"}
            if len(ids) > 1:
                issues.append(f"{name}: {len(ids)} instances {ids}; used {pick}")
        chosen[key] = by_name[name][pick]
    return chosen, inst
