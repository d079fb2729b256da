"""A small CDR (XCDR1, little-endian) serializer: what ROS 2's default middleware puts on the wire
and rosbag2 stores, for the fixed set of messages the ``ros2`` profile writes.

Each primitive is aligned to its own size, counted from the end of the 4-byte encapsulation
header; a string is its length with the terminating NUL, its UTF-8 bytes and the NUL; a sequence
(``T[]``) is its element count and the elements; a fixed array (``T[n]``) the elements only. The
messages are decoded in the project by :mod:`.cdr_reader` (with the project's own definitions, once
a file's are found the same), and in the tests also by ``mcap_ros2`` and ``rosbags``, so this
encoder is checked by independent decoders.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

__all__ = ["CdrWriter"]

_HEADER = b"\x00\x01\x00\x00"  # CDR_LE, no options


class CdrWriter:
    """Appends fields in order; :meth:`data` is the serialized message."""

    def __init__(self) -> None:
        self._buf = bytearray(_HEADER)

    def data(self) -> bytes:
        return bytes(self._buf)

    def _align(self, size: int) -> None:
        pad = -(len(self._buf) - len(_HEADER)) % size
        if pad:
            self._buf += b"\x00" * pad

    def _pack(self, fmt: str, size: int, value: float) -> CdrWriter:
        self._align(size)
        self._buf += struct.pack(fmt, value)
        return self

    def int8(self, v: int) -> CdrWriter:
        return self._pack("<b", 1, v)

    def uint8(self, v: int) -> CdrWriter:
        return self._pack("<B", 1, v)

    def uint16(self, v: int) -> CdrWriter:
        return self._pack("<H", 2, v)

    def int32(self, v: int) -> CdrWriter:
        return self._pack("<i", 4, v)

    def uint32(self, v: int) -> CdrWriter:
        return self._pack("<I", 4, v)

    def float64(self, v: float) -> CdrWriter:
        return self._pack("<d", 8, v)

    def string(self, v: str) -> CdrWriter:
        raw = v.encode("utf-8") + b"\x00"
        self.uint32(len(raw))
        self._buf += raw
        return self

    def uint8_sequence(self, v: bytes) -> CdrWriter:
        self.uint32(len(v))
        self._buf += v
        return self

    def float32_sequence(self, values: Sequence[float]) -> CdrWriter:
        self.uint32(len(values))
        if values:
            self._align(4)
            self._buf += struct.pack(f"<{len(values)}f", *values)
        return self

    def float64_sequence(self, values: Sequence[float]) -> CdrWriter:
        self.uint32(len(values))
        return self.float64_array(values)

    def float64_array(self, values: Sequence[float]) -> CdrWriter:
        if values:
            self._align(8)
            self._buf += struct.pack(f"<{len(values)}d", *values)
        return self

    def sequence_length(self, n: int) -> CdrWriter:
        return self.uint32(n)
