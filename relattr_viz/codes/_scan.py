"""Table scans over byte codes: Hamming distances of sign codes and asymmetric PQ distances.

Both are one operation: ``dist[q, i] = sum_k T[q, k, code[i, k]]`` over the byte positions ``k``
of item ``i``'s code, where ``T[q, k]`` is a 256-entry table made from query ``q``:

* Hamming (sign bits packed 8 to a byte): ``T[q, k, v] = popcount(qcode[k] XOR v)``, integers;
* PQ asymmetric distance (Jégou et al., TPAMI 2011, "ADC"): ``T[q, k, c] = ||z_k - C_k[c]||^2``
  for the query's float sub-vector ``z_k`` and centroid ``c`` of sub-quantizer ``k``.

The database codes are held byte-position major (a :class:`~relattr_viz.packed_scan.PackedDatabase`),
so each table is applied to one contiguous row. Sums run over ``k = 0, 1, ...`` in that order
(bit-identical results for equal inputs). The compiled kernel releases the GIL.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from relattr_viz._jit import kernel
from relattr_viz.errors import ConfigError
from relattr_viz.packed_scan import PackedDatabase

__all__ = ["POPCOUNT", "hamming_distances", "hamming_tables", "scan_tables"]

U8 = npt.NDArray[np.uint8]
#: popcount of every byte value
POPCOUNT: U8 = np.unpackbits(np.arange(256, dtype=np.uint8)[:, None], axis=1).sum(axis=1).astype(np.uint8)
_BYTES = np.arange(256, dtype=np.uint8)


@kernel
def _scan(planes: U8, tables: npt.NDArray[Any], out: npt.NDArray[Any]) -> None:
    nbytes, n = planes.shape
    for q in range(tables.shape[0]):
        o = out[q]
        t = tables[q, 0]
        row = planes[0]
        for i in range(n):
            o[i] = t[row[i]]
        for k in range(1, nbytes):
            t = tables[q, k]
            row = planes[k]
            for i in range(n):
                o[i] += t[row[i]]


def scan_tables(tables: npt.ArrayLike, database: PackedDatabase) -> npt.NDArray[Any]:
    """``(Q, n)`` sums ``sum_k tables[q, k, code[i, k]]``; ``tables`` is ``(Q, nbytes, 256)``,
    uint16 (exact integer sums) or float32 (summed in float32, ``k`` in order)."""
    t = np.ascontiguousarray(tables)
    if t.ndim != 3 or t.shape[1] != database.nbytes or t.shape[2] != 256:
        raise ConfigError(f"tables must be (Q, {database.nbytes}, 256), got {t.shape}")
    if t.dtype not in (np.uint16, np.float32):
        raise ConfigError(f"tables must be uint16 or float32, got {t.dtype}")
    out = np.empty((t.shape[0], database.n), dtype=t.dtype)
    if out.size:
        _scan(database.planes, t, out)
    return out


def hamming_tables(query_codes: npt.ArrayLike) -> npt.NDArray[np.uint16]:
    """``(Q, nbytes)`` packed sign codes -> ``(Q, nbytes, 256)`` tables ``popcount(q_k XOR v)``."""
    q = np.asarray(query_codes, dtype=np.uint8)
    if q.ndim != 2:
        raise ConfigError(f"query codes must be (Q, nbytes), got {q.shape}")
    out: npt.NDArray[np.uint16] = POPCOUNT[q[:, :, None] ^ _BYTES[None, None, :]].astype(np.uint16)
    return out


def hamming_distances(query_codes: npt.ArrayLike, database: PackedDatabase) -> npt.NDArray[np.uint16]:
    """Hamming distances ``(Q, n)`` uint16 between packed sign codes and a packed database."""
    out: npt.NDArray[np.uint16] = scan_tables(hamming_tables(query_codes), database)
    return out
