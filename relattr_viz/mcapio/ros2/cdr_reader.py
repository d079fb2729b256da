"""A bounded CDR (XCDR1) decoder for the ``ros2`` profile's messages, driven by the project's own
definitions (:mod:`.definitions`), never by the file's.

Every read is checked against the bytes left: a value past the end is an error, not a short read,
and an array (fixed or a sequence) is checked before anything is allocated for it: ``n`` elements
of a type need at least ``n`` times its smallest encoding, so a count from the bytes (or a size from
a definition) cannot make the decoder loop or allocate beyond the message's own length. The
layout is :mod:`.cdr`'s (the encoder): each primitive aligned to its size from the end of the
4-byte encapsulation header, a string its length with the NUL, a sequence its count and elements.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from types import SimpleNamespace
from typing import Any

from relattr_viz.mcapio.ros2.definitions import PRIMITIVE_SIZES, SEQUENCE, Definitions, FieldDef, short_name

__all__ = ["CdrError", "message_reader", "min_size"]

_HEADER = 4
#: primitive -> struct code (little-endian prefix added when read)
_CODES = {
    "bool": "B", "byte": "B", "char": "B", "int8": "b", "uint8": "B", "int16": "h", "uint16": "H",
    "int32": "i", "uint32": "I", "float32": "f", "int64": "q", "uint64": "Q", "float64": "d",
}  # fmt: skip


class CdrError(ValueError):
    """The bytes are not a message of the definition (too short, a count beyond them, bad text)."""


def min_size(defs: Definitions, ftype: str, array: int | None = None) -> int:
    """The fewest bytes a value of ``ftype`` (an array of ``array`` of them) takes, alignment aside;
    at least 1 for a type that has no fields (CDR writes one byte for it)."""
    if array == SEQUENCE:
        return 4
    one = PRIMITIVE_SIZES.get(ftype)
    if one is None:
        one = max(1, sum(min_size(defs, f.type, f.array) for f in defs[ftype]))
    return one * (1 if array is None else array)


class _Reader:
    __slots__ = ("data", "end", "fmt", "offset")

    def __init__(self, data: bytes) -> None:
        if len(data) < _HEADER:
            raise CdrError(f"{len(data)} bytes, fewer than the 4-byte CDR header")
        kind = data[1]
        if data[0] != 0 or kind not in (0, 1):
            raise CdrError(f"encapsulation {data[0]:#04x}{kind:02x} is not plain CDR (0x0000 or 0x0001)")
        self.data = data
        self.end = len(data)
        self.offset = _HEADER
        self.fmt = "<" if kind == 1 else ">"

    def left(self) -> int:
        return self.end - self.offset

    def _align(self, size: int) -> None:
        if size > 1:
            self.offset += -(self.offset - _HEADER) % size

    def _take(self, n: int, what: str) -> int:
        """The offset of the next ``n`` bytes, which must be there."""
        if n > self.left():
            raise CdrError(f"{what}: {n} bytes needed, {max(0, self.left())} left")
        at = self.offset
        self.offset += n
        return at

    def primitives(self, ptype: str, count: int | None, what: str) -> Any:
        if ptype == "string":
            return self.string(what) if count is None else [self.string(what) for _ in range(count)]
        code = _CODES.get(ptype)
        if code is None:
            raise CdrError(f"{what}: {ptype} is not read")
        size = PRIMITIVE_SIZES[ptype]
        self._align(size)
        n = 1 if count is None else count
        at = self._take(size * n, what)
        if count is not None and ptype in ("uint8", "byte"):
            return self.data[at : at + n]
        values = struct.unpack_from(f"{self.fmt}{n}{code}", self.data, at)
        if ptype == "bool":
            values = tuple(v != 0 for v in values)
        return values[0] if count is None else values

    def count(self, what: str) -> int:
        n: int = self.primitives("uint32", None, what)
        return n

    def string(self, what: str) -> str:
        n = self.count(what)
        at = self._take(n, what)
        raw = self.data[at : at + max(0, n - 1)]  # without the terminating NUL
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise CdrError(f"{what}: the text is not UTF-8 ({exc.reason})") from exc


def _value(r: _Reader, defs: Definitions, f: FieldDef, what: str) -> Any:
    count: int | None = None
    if f.array == SEQUENCE:
        count = r.count(what)
    elif f.array is not None:
        count = f.array
    if count is not None:
        need = count * min_size(defs, f.type)
        if need > r.left():
            raise CdrError(f"{what}: {count} elements need at least {need} bytes, {max(0, r.left())} left")
    if f.type in PRIMITIVE_SIZES:
        return r.primitives(f.type, count, what)
    if count is None:
        return _struct(r, defs, f.type, what + ".")
    return [_struct(r, defs, f.type, what + ".") for _ in range(count)]


def _struct(r: _Reader, defs: Definitions, ftype: str, prefix: str) -> SimpleNamespace:
    fields = defs[ftype]
    if not fields:
        r.primitives("uint8", None, prefix.rstrip("."))
    return SimpleNamespace(**{f.name: _value(r, defs, f, prefix + f.name) for f in fields})


def message_reader(defs: Definitions, msgtype: str) -> Callable[[bytes], SimpleNamespace]:
    """A function from a message's bytes to the message (fields as attributes: numbers, ``bytes``
    for ``uint8`` arrays, tuples for other primitive arrays, lists of messages); CdrError when the
    bytes are not one."""
    top = short_name(msgtype)

    def read(data: bytes) -> SimpleNamespace:
        return _struct(_Reader(bytes(data)), defs, top, "")

    return read
