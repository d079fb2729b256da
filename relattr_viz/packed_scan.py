"""The packed database of 4-bit rank codes and the compiled nibble scans over it (the codes and
their packing are :mod:`relattr_viz.descriptors`'; see its docstring for the layout).

* :class:`PackedDatabase` - the codes of ``n`` items, stored byte-position major;
* :func:`scan_packed` - one query or a block of queries against it, with a compiled kernel that
  sums nibble differences in uint8 vector lanes straight from the packed bytes. Memory is the
  ``Q x n`` output.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from relattr_viz._jit import inline_kernel, kernel
from relattr_viz.errors import ConfigError

__all__ = ["PackedDatabase", "nibble_l1_tables", "scan_dtype", "scan_packed"]

U8 = npt.NDArray[np.uint8]


@dataclass(frozen=True)
class PackedDatabase:
    """Packed codes of ``n`` items, stored byte-position major for contiguous scans.

    ``planes`` is ``(nbytes, n)`` uint8: row ``k`` holds byte ``k`` of every item's code, so a
    scan reads each row front to back. Exactly ``nbytes`` bytes per item are held in memory.
    """

    planes: U8
    nbytes: int
    n: int

    @classmethod
    def from_codes(cls, codes: npt.ArrayLike) -> PackedDatabase:
        """Build from item-major packed codes ``(n, nbytes)`` uint8."""
        c = np.asarray(codes, dtype=np.uint8)
        if c.ndim != 2 or c.shape[1] < 1:
            raise ConfigError(f"packed codes must be (n, nbytes) with nbytes >= 1, got {c.shape}")
        return cls(planes=np.ascontiguousarray(c.T), nbytes=int(c.shape[1]), n=int(c.shape[0]))

    def chunk_codes(self, start: int, stop: int) -> U8:
        """Item-major packed codes ``(stop - start, nbytes)`` of items ``start..stop-1``."""
        return np.ascontiguousarray(self.planes[:, start:stop].T)

    @property
    def memory_bytes(self) -> int:
        """Bytes held by the codes (``n * nbytes``)."""
        return int(self.planes.nbytes)


_NIBBLE_ABS = np.abs(np.arange(16)[:, None] - np.arange(16)[None, :]).astype(np.uint8)
_LO = np.arange(256) & 0x0F
_HI = np.arange(256) >> 4
_TILE = 8192  # items per tile: a tile's accumulators stay in L1
_U8_BYTES = 8  # up to 8 bytes a distance fits uint8 (8 bytes x 2 nibbles x 15 = 240)


def nibble_l1_tables(query_codes: npt.ArrayLike) -> U8:
    """Per query and byte position, the 256-entry table ``v -> |lo(q)-lo(v)| + |hi(q)-hi(v)|``.

    ``(Q, nbytes)`` uint8 -> ``(Q, nbytes, 256)`` uint8 (entries <= 30). A reference for what
    the compiled scan computes per byte.
    """
    q = np.asarray(query_codes, dtype=np.uint8)
    if q.ndim != 2:
        raise ConfigError(f"query codes must be (Q, nbytes), got {q.shape}")
    lo = (q & 0x0F).astype(np.intp)
    hi = (q >> 4).astype(np.intp)
    out: U8 = (_NIBBLE_ABS[lo][..., _LO] + _NIBBLE_ABS[hi][..., _HI]).astype(np.uint8)
    return out


@inline_kernel
def _byte_l1(v: np.uint8, lo: np.uint8, hi: np.uint8) -> np.uint8:
    # every value stays uint8, so that LLVM vectorises over 32 (AVX2) or 64 bytes at a time
    a = np.uint8(v & np.uint8(15))
    b = np.uint8(v >> np.uint8(4))
    da = np.uint8(a - lo) if a >= lo else np.uint8(lo - a)
    db = np.uint8(b - hi) if b >= hi else np.uint8(hi - b)
    return np.uint8(da + db)


@kernel
def _scan_u8(planes: U8, qlo: U8, qhi: U8, out: npt.NDArray[np.unsignedinteger[Any]]) -> None:
    # one query, at most 8 bytes: uint8 sums, tile by tile over the items
    nbytes, n = planes.shape
    for s in range(0, n, _TILE):
        m = min(_TILE, n - s)
        o = out[s : s + m]
        row = planes[0, s : s + m]
        lo = qlo[0]
        hi = qhi[0]
        for i in range(m):
            o[i] = _byte_l1(row[i], lo, hi)
        for k in range(1, nbytes):
            row = planes[k, s : s + m]
            lo = qlo[k]
            hi = qhi[k]
            for i in range(m):
                o[i] = np.uint8(o[i] + _byte_l1(row[i], lo, hi))


@kernel
def _scan_u16(planes: U8, qlo: U8, qhi: U8, out: npt.NDArray[np.unsignedinteger[Any]]) -> None:
    # one query, any number of bytes: uint8 sums over groups of 8 byte positions, added to uint16
    nbytes, n = planes.shape
    acc = np.empty(_TILE, np.uint8)
    for s in range(0, n, _TILE):
        m = min(_TILE, n - s)
        o = out[s : s + m]
        for k0 in range(0, nbytes, _U8_BYTES):
            row = planes[k0, s : s + m]
            lo = qlo[k0]
            hi = qhi[k0]
            for i in range(m):
                acc[i] = _byte_l1(row[i], lo, hi)
            for k in range(k0 + 1, min(nbytes, k0 + _U8_BYTES)):
                row = planes[k, s : s + m]
                lo = qlo[k]
                hi = qhi[k]
                for i in range(m):
                    acc[i] = np.uint8(acc[i] + _byte_l1(row[i], lo, hi))
            if k0 == 0:
                for i in range(m):
                    o[i] = np.uint16(acc[i])
            else:
                for i in range(m):
                    o[i] = np.uint16(o[i] + np.uint16(acc[i]))


@kernel
def _scan_many(planes: U8, qlo: U8, qhi: U8, out: npt.NDArray[np.unsignedinteger[Any]], small: bool) -> None:
    for q in range(qlo.shape[0]):
        if small:
            _scan_u8(planes, qlo[q], qhi[q], out[q])
        else:
            _scan_u16(planes, qlo[q], qhi[q], out[q])


def scan_dtype(nbytes: int) -> type[np.unsignedinteger[Any]]:
    """The distance type of :func:`scan_packed`: uint8 up to 8 bytes (sums <= 240), else uint16."""
    return np.uint8 if nbytes <= _U8_BYTES else np.uint16


def scan_packed(query_codes: npt.ArrayLike, database: PackedDatabase) -> npt.NDArray[np.unsignedinteger[Any]]:
    """L1 distances over 4-bit ranks between query codes ``(Q, nbytes)`` and a packed database.

    Returns ``(Q, n)`` distances of type :func:`scan_dtype` (exact: at most ``30 nbytes``). A
    compiled kernel reads each byte plane of the database once per tile of items and sums the
    two nibble differences of every byte in uint8 vector lanes, so one query costs about a pass
    over the packed bytes (see ``benchmarks/bench_localize.py``). It runs on the calling thread
    with the GIL released, so threads can scan in parallel. Memory is the ``Q x n`` output only:
    for a large database call it one query (or a few) at a time.
    """
    q = np.asarray(query_codes, dtype=np.uint8)
    if q.ndim == 1:
        q = q[None, :]
    if q.ndim != 2 or q.shape[1] != database.nbytes:
        raise ConfigError(f"query codes must be (Q, {database.nbytes}), got {q.shape}")
    qlo = np.ascontiguousarray(q & 0x0F)
    qhi = np.ascontiguousarray(q >> 4)
    out = np.empty((q.shape[0], database.n), dtype=scan_dtype(database.nbytes))
    if database.n == 0 or q.shape[0] == 0:
        return out
    small = out.dtype == np.uint8
    if q.shape[0] == 1:
        (_scan_u8 if small else _scan_u16)(database.planes, qlo[0], qhi[0], out[0])
    else:
        _scan_many(database.planes, qlo, qhi, out, small)
    return out
