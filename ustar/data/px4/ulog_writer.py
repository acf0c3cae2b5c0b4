"""A minimal PX4 ULog (file format version 1) writer, for test fixtures and benchmarks.

pyulog only reads logs (or re-serialises one it has read), so the project writes its own
fixtures. The layout follows the published ULog specification:

* a 16-byte file header: the magic ``ULog`` + ``0x01 0x12 0x35``, the version byte and the
  uint64 start time in microseconds;
* the definitions section: the flag-bits message ``B`` first, then formats ``F``,
  information ``I`` and initial parameters ``P``;
* the data section: subscriptions ``A`` (topic + instance -> message id), data ``D``,
  logged strings ``L``, sync ``S``, dropouts ``O`` and changed parameters ``P``.

Every message starts with ``uint16 msg_size, uint8 msg_type``; all numbers are
little-endian and fields are packed without alignment. Data rows are written in bulk from
numpy structured arrays, so a 30-minute log is written in about a second.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

MAGIC = b"ULog\x01\x12\x35"
FILE_VERSION = 1
SYNC_MAGIC = b"\x2f\x73\x13\x20\x25\x0c\xbb\x12"
#: Largest payload one message can carry (uint16 size field).
MAX_PAYLOAD = 0xFFFF

#: ULog basic type -> numpy little-endian dtype.
BASIC_TYPES: dict[str, str] = {
    "int8_t": "<i1", "uint8_t": "<u1", "int16_t": "<i2", "uint16_t": "<u2",
    "int32_t": "<i4", "uint32_t": "<u4", "int64_t": "<i8", "uint64_t": "<u8",
    "float": "<f4", "double": "<f8", "bool": "<u1", "char": "S1",
}  # fmt: skip


class ULogWriteError(ValueError):
    """A message cannot be encoded (unknown type, oversized payload, unknown topic)."""


def field_dtype(fields: Sequence[tuple[str, str]]) -> np.dtype:
    """Packed numpy dtype of a message body, one entry per field (arrays as sub-arrays).

    Args:
        fields: ``(type, name)`` pairs as in a format message, e.g. ``("float[4]", "q")``.
    """
    entries: list[Any] = []
    for type_str, name in fields:
        base, _, rest = type_str.partition("[")
        if base not in BASIC_TYPES:
            raise ULogWriteError(f"field {name!r}: unknown ULog type {base!r}; "
                                 f"use one of {sorted(BASIC_TYPES)}")
        if rest:
            entries.append((name, BASIC_TYPES[base], (int(rest.rstrip("]")),)))
        else:
            entries.append((name, BASIC_TYPES[base]))
    return np.dtype(entries)  # numpy packs structured dtypes (no alignment) by default


class ULogWriter:
    """Write a ULog v1 file message by message.

    Call the definition methods (`add_format`, `add_info`, `add_parameter`) first, then
    `subscribe` and `write_data`; the definitions section ends at the first data-section
    message. Use as a context manager or call `close`.

    Args:
        path: output file (written in place; fixtures need no atomicity).
        start_timestamp_us: the header's start time (microseconds since boot).
    """

    def __init__(self, path: str | os.PathLike[str], start_timestamp_us: int = 0) -> None:
        self.path = Path(path)
        self._fh: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 (closed in close())
        self._fh.write(MAGIC + bytes([FILE_VERSION]) + struct.pack("<Q", start_timestamp_us))
        self._write(ord("B"), bytes(8) + bytes(8) + struct.pack("<3Q", 0, 0, 0))
        self._formats: dict[str, np.dtype] = {}
        self._subscriptions: dict[tuple[str, int], int] = {}
        self._in_data = False

    # -- low level ----------------------------------------------------------------------
    def _write(self, msg_type: int, payload: bytes) -> None:
        if len(payload) > MAX_PAYLOAD:
            raise ULogWriteError(f"{chr(msg_type)} message of {len(payload)} bytes exceeds "
                                 f"the ULog limit of {MAX_PAYLOAD}")
        self._fh.write(struct.pack("<HB", len(payload), msg_type) + payload)

    def _definition(self, what: str) -> None:
        if self._in_data:
            raise ULogWriteError(f"{what} must come before the first subscription or data")

    @staticmethod
    def _typed_key(type_str: str, key: str) -> bytes:
        typed = f"{type_str} {key}".encode()
        if len(typed) > 255:
            raise ULogWriteError(f"key {key!r} is longer than 255 bytes")
        return bytes([len(typed)]) + typed

    # -- definitions section -------------------------------------------------------------
    def add_format(self, name: str, fields: Sequence[tuple[str, str]]) -> None:
        """Define a message format; the first field must be ``uint64_t timestamp``."""
        self._definition("format")
        if not fields or tuple(fields[0]) != ("uint64_t", "timestamp"):
            raise ULogWriteError(f"format {name!r}: the first field must be "
                                 "('uint64_t', 'timestamp')")
        # PX4's logger leaves trailing padding out of data messages, and readers (pyulog)
        # reject rows longer than the format without it.
        body = list(fields)
        while body and body[-1][1].startswith("_padding"):
            body.pop()
        self._formats[name] = field_dtype(body)
        text = name + ":" + "".join(f"{t} {n};" for t, n in fields)
        self._write(ord("F"), text.encode())

    def add_info(self, key: str, value: str | int | float) -> None:
        """Add an information message: strings as ``char[N]``, ints int32, floats float."""
        self._definition("info")
        self._write(ord("I"), self._encode_value(key, value))

    def add_parameter(self, name: str, value: int | float) -> None:
        """Add an initial parameter: Python ints as ``int32_t``, floats as ``float``."""
        self._definition("parameter")
        self._write(ord("P"), self._encode_value(name, value))

    def _encode_value(self, key: str, value: str | int | float) -> bytes:
        if isinstance(value, str):
            raw = value.encode()
            return self._typed_key(f"char[{len(raw)}]", key) + raw
        if isinstance(value, bool | int | np.integer):
            return self._typed_key("int32_t", key) + struct.pack("<i", int(value))
        return self._typed_key("float", key) + struct.pack("<f", float(value))

    # -- data section -------------------------------------------------------------------
    def subscribe(self, name: str, multi_id: int = 0) -> int:
        """Add a logged topic instance and return its message id."""
        if name not in self._formats:
            raise ULogWriteError(f"topic {name!r} has no format; call add_format first")
        key = (name, multi_id)
        if key in self._subscriptions:
            raise ULogWriteError(f"topic {name!r} instance {multi_id} is already subscribed")
        msg_id = len(self._subscriptions)
        self._in_data = True
        self._write(ord("A"), struct.pack("<BH", multi_id, msg_id) + name.encode())
        self._subscriptions[key] = msg_id
        return msg_id

    def dtype(self, name: str) -> np.dtype:
        """The packed dtype of a topic's rows, trailing padding excluded.

        Fill one with ``np.zeros(n, writer.dtype(name))``.
        """
        return self._formats[name]

    def write_data(self, name: str, rows: np.ndarray, multi_id: int = 0) -> None:
        """Write data messages, one per row of a structured array of the topic's dtype."""
        msg_id = self._subscriptions.get((name, multi_id))
        if msg_id is None:
            raise ULogWriteError(f"topic {name!r} instance {multi_id} is not subscribed")
        body = np.ascontiguousarray(rows, dtype=self._formats[name])
        size = 2 + body.dtype.itemsize
        frame = np.dtype([("size", "<u2"), ("type", "u1"), ("msg_id", "<u2"),
                          ("body", body.dtype)])
        out = np.empty(body.shape[0], dtype=frame)
        out["size"], out["type"], out["msg_id"], out["body"] = size, ord("D"), msg_id, body
        self._fh.write(out.tobytes())

    def write_logging(self, level: int, timestamp_us: int, text: str) -> None:
        """Write a logged string (levels as syslog: 0 emergency .. 7 debug)."""
        self._in_data = True
        self._write(ord("L"), bytes([ord("0") + level]) + struct.pack("<Q", timestamp_us)
                    + text.encode())

    def write_sync(self) -> None:
        """Write a sync message (lets readers resynchronise after corruption)."""
        self._in_data = True
        self._write(ord("S"), SYNC_MAGIC)

    def write_dropout(self, duration_ms: int) -> None:
        """Record that the logger dropped `duration_ms` of data."""
        self._in_data = True
        self._write(ord("O"), struct.pack("<H", duration_ms))

    def write_parameter_change(self, name: str, value: int | float) -> None:
        """A parameter changed in flight (a ``P`` message in the data section)."""
        self._in_data = True
        self._write(ord("P"), self._encode_value(name, value))

    def close(self) -> None:
        """Flush and close the file."""
        if not self._fh.closed:
            self._fh.close()

    def __enter__(self) -> ULogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
