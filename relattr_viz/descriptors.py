"""Rank descriptors of relative-attribute strengths, their 4-bit packing, and fast distance scans.

Notation (see ``docs/method.md``): ``M`` attribute models, ``N`` prototypes. A *strength matrix* ``S``
of one image ``q`` has shape ``(M, N+1)``; column 0 is ``q`` itself (always 0, the paper's boundary
condition) and column ``i`` is the strength of prototype ``p_i`` with respect to ``q``.

Ranks
    Each row of ``S`` is sorted in descending order and every entry gets a rank in ``1..N+1``
    (1 = strongest). Ties get the same rank by **competition ranking** ("1224" ranking):
    ``rank = 1 + number of entries of the row strictly greater``. Exact float equality defines a
    tie; a NaN strength is rejected.

Packing
    A rank ``r`` is stored as the nibble ``r - 1`` (``0..N``), so ``N <= 15`` fits 4 bits. Element
    ``2k`` goes to the low nibble of byte ``k``, element ``2k+1`` to its high nibble; an odd tail
    leaves the last high nibble 0. BRS keeps the query column (``M`` ranks, ``ceil(M/2)`` bytes:
    3 for ``M = 6``); RRS keeps the whole matrix row-major (``M (N+1)`` ranks: 27 bytes for
    ``M = 6, N = 8``). Because packing only subtracts 1 from every rank, L1 distances on nibbles
    equal L1 distances on ranks.

Distances (lower = more alike)
    * BRS:  ``sum_j |R[j,0] - R'[j,0]|``
    * RRS:  ``sum_{i,j} |R[j,i] - R'[j,i]|`` (the paper's equation, on ranks)
    * RRS-strength: the same double sum on the real-valued strength matrices ``S`` (the other
      reading of the paper).

Scans
    * :func:`rank_l1_distances` - a block of queries against a block of database items via a
      thermometer code and one float32 matrix product (exact: operands are 0/1, sums <= 2**24).
    * :func:`scan_packed` - one query or a block of queries against a :class:`PackedDatabase`,
      with per-query lookup tables over the packed bytes (a 65536-entry table per pair of bytes,
      a 256-entry table for an odd last byte). Memory is ``O(n)`` per query, never ``n x Q``.
    * :func:`scan_block` - a block of queries against a large packed database, chunk by chunk,
      as exact bfloat16 matrix products on torch (signed thermometer codes); an optional per-chunk
      ``reduce`` callback keeps memory at ``O(Q chunk)``.

All distances are exact integers for ranks (no floating-point rounding reaches them).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from relattr_viz.errors import ConfigError

__all__ = [
    "MAX_PROTOTYPES",
    "RANK_BITS",
    "PackedDatabase",
    "brs_code",
    "brs_distance",
    "bytes_per_code",
    "nibble_l1_tables",
    "pack_ranks",
    "pointwise_strengths",
    "rank_l1_distances",
    "rank_matrix",
    "rrs_code",
    "rrs_distance",
    "rrs_strength_distance",
    "scan_block",
    "scan_packed",
    "strength_l1_distances",
    "thermometer",
    "thermometer_l1",
    "unpack_ranks",
]

RANK_BITS = 4
#: Ranks run 1..N+1 and are stored as 0..N in 4 bits, so at most 15 prototypes.
MAX_PROTOTYPES = (1 << RANK_BITS) - 1

_ROW_CHUNK = 1 << 15
_BF16_EXACT = 256  # integers up to 256 in magnitude are exact in bfloat16

U8 = npt.NDArray[np.uint8]
U16 = npt.NDArray[np.uint16]
I32 = npt.NDArray[np.int32]
F64 = npt.NDArray[np.float64]


def pointwise_strengths(query_scores: npt.ArrayLike, prototype_scores: npt.ArrayLike) -> F64:
    """Strengths of a per-image (pointwise) ranker: ``S[q, j, i] = s_j(p_i) - s_j(q)``, column 0 = 0.

    ``query_scores`` is ``(Q, M)``, ``prototype_scores`` is ``(N, M)``; returns ``(Q, M, N+1)``
    float64 (computed in float64 so that equal prototype scores give exactly equal strengths).
    """
    q = np.asarray(query_scores, dtype=np.float64)
    p = np.asarray(prototype_scores, dtype=np.float64)
    if q.ndim != 2 or p.ndim != 2 or q.shape[1] != p.shape[1]:
        raise ConfigError(
            f"pointwise strengths need query scores (Q, M) and prototype scores (N, M), "
            f"got {q.shape} and {p.shape}"
        )
    out = np.zeros((q.shape[0], q.shape[1], p.shape[0] + 1), dtype=np.float64)
    out[:, :, 1:] = p.T[None, :, :] - q[:, :, None]
    return out


def rank_matrix(strengths: npt.ArrayLike) -> U8:
    """Competition ranks (1 = strongest) of each row of ``strengths`` ``(B, M, N+1)`` -> uint8.

    ``rank = 1 + #{entries of the row strictly greater}``, so tied entries share the best rank
    among them. Vectorised, in chunks of rows so that the pairwise comparison stays small.
    """
    s = np.asarray(strengths)
    if s.ndim != 3 or s.shape[2] < 1:
        raise ConfigError(f"strengths must have shape (B, M, N+1), got {s.shape}")
    if s.shape[2] > MAX_PROTOTYPES + 1:
        raise ConfigError(
            f"{s.shape[2] - 1} prototypes do not fit {RANK_BITS}-bit ranks (at most {MAX_PROTOTYPES})"
        )
    if np.issubdtype(s.dtype, np.floating) and np.isnan(s).any():
        raise ConfigError("strengths contain NaN; ranks are undefined")
    b, m, k = s.shape
    flat = s.reshape(b * m, k)
    out = np.empty((b * m, k), dtype=np.uint8)
    for start in range(0, b * m, _ROW_CHUNK):
        blk = flat[start : start + _ROW_CHUNK]
        greater = (blk[:, None, :] > blk[:, :, None]).sum(axis=2)
        out[start : start + _ROW_CHUNK] = greater + 1
    return out.reshape(b, m, k)


def bytes_per_code(num_ranks: int) -> int:
    """Bytes that ``num_ranks`` 4-bit ranks take: ``ceil(num_ranks / 2)``."""
    return (num_ranks + 1) // 2


def pack_ranks(ranks: npt.ArrayLike) -> U8:
    """Pack ranks ``(..., L)`` with values ``1..16`` into nibbles ``(..., ceil(L/2))`` uint8."""
    r = np.asarray(ranks)
    if r.ndim < 1:
        raise ConfigError("ranks to pack need at least one axis")
    if r.size and (int(r.min()) < 1 or int(r.max()) > (1 << RANK_BITS)):
        raise ConfigError(f"ranks must lie in 1..{1 << RANK_BITS} to fit {RANK_BITS} bits")
    v = (r.astype(np.int16) - 1).astype(np.uint8)
    length = v.shape[-1]
    if length % 2:
        v = np.concatenate([v, np.zeros((*v.shape[:-1], 1), dtype=np.uint8)], axis=-1)
    out: U8 = (v[..., 0::2] | (v[..., 1::2] << 4)).astype(np.uint8)
    return out


def unpack_ranks(packed: npt.ArrayLike, length: int) -> U8:
    """Inverse of :func:`pack_ranks`: ``(..., ceil(length/2))`` uint8 -> ranks ``(..., length)``."""
    p = np.asarray(packed, dtype=np.uint8)
    if p.ndim < 1 or p.shape[-1] != bytes_per_code(length):
        raise ConfigError(f"{length} ranks need {bytes_per_code(length)} bytes, got shape {p.shape}")
    out = np.empty((*p.shape[:-1], 2 * p.shape[-1]), dtype=np.uint8)
    out[..., 0::2] = (p & 0x0F) + 1
    out[..., 1::2] = (p >> 4) + 1
    return out[..., :length]


def brs_code(ranks: npt.ArrayLike) -> U8:
    """BRS code: the query column ``R[:, :, 0]`` packed, ``(B, ceil(M/2))`` bytes."""
    r = np.asarray(ranks)
    if r.ndim != 3:
        raise ConfigError(f"rank matrices must have shape (B, M, N+1), got {r.shape}")
    return pack_ranks(r[:, :, 0])


def rrs_code(ranks: npt.ArrayLike) -> U8:
    """RRS code: the whole rank matrix row-major, packed, ``(B, ceil(M (N+1) / 2))`` bytes."""
    r = np.asarray(ranks)
    if r.ndim != 3:
        raise ConfigError(f"rank matrices must have shape (B, M, N+1), got {r.shape}")
    return pack_ranks(r.reshape(r.shape[0], -1))


def thermometer(ranks: npt.ArrayLike, levels: int) -> npt.NDArray[np.float32]:
    """``(B, L)`` ranks -> ``(B, L * levels)`` 0/1 float32 with ``[r > t]`` for ``t = 1..levels``.

    ``levels = N`` for ranks ``1..N+1``; ``|a - b|`` is the number of thresholds between them.
    """
    r = np.asarray(ranks, dtype=np.uint8)
    if r.ndim != 2:
        raise ConfigError(f"rank vectors must be (B, L), got {r.shape}")
    t = np.arange(1, levels + 1, dtype=np.uint8)
    code = r[:, :, None] > t[None, None, :]
    return code.reshape(r.shape[0], -1).astype(np.float32)


def thermometer_l1(query_codes: npt.ArrayLike, database_codes: npt.ArrayLike) -> I32:
    """Exact L1 distances ``(Q, n)`` int32 from 0/1 thermometer codes (see :func:`thermometer`).

    ``|a - b| = sum_t [a > t] + [b > t] - 2 [a > t][b > t]``: one float32 matrix product (numpy
    BLAS) whose partial sums are integers below 2**24, hence exact. (numpy, not torch: mixing the
    two thread pools in one loop oversubscribes the cores.)
    """
    tq = np.asarray(query_codes, dtype=np.float32)
    td = np.asarray(database_codes, dtype=np.float32)
    if tq.ndim != 2 or td.ndim != 2 or tq.shape[1] != td.shape[1]:
        raise ConfigError(f"thermometer codes must be (Q, K) and (n, K), got {tq.shape} and {td.shape}")
    dot = tq @ td.T
    dot *= -2.0
    dot += tq.sum(axis=1)[:, None]
    dot += td.sum(axis=1)[None, :]
    out: I32 = np.rint(dot).astype(np.int32)
    return out


def rank_l1_distances(query_ranks: npt.ArrayLike, database_ranks: npt.ArrayLike) -> I32:
    """Exact L1 distances ``(Q, n)`` int32 between rank vectors ``(Q, L)`` and ``(n, L)``.

    Thermometer-codes both sides and calls :func:`thermometer_l1` (one float32 matrix product).
    Memory is ``O((Q + n) L (max rank) + Q n)``: call it on blocks of queries.
    """
    q = np.asarray(query_ranks, dtype=np.uint8)
    d = np.asarray(database_ranks, dtype=np.uint8)
    if q.ndim != 2 or d.ndim != 2 or q.shape[1] != d.shape[1]:
        raise ConfigError(f"rank vectors must be (Q, L) and (n, L), got {q.shape} and {d.shape}")
    if q.shape[0] == 0 or d.shape[0] == 0:
        return np.zeros((q.shape[0], d.shape[0]), dtype=np.int32)
    levels = max(int(q.max()), int(d.max())) - 1
    if levels <= 0:
        return np.zeros((q.shape[0], d.shape[0]), dtype=np.int32)
    return thermometer_l1(thermometer(q, levels), thermometer(d, levels))


def strength_l1_distances(query_strengths: npt.ArrayLike, database_strengths: npt.ArrayLike) -> F64:
    """Float L1 distances ``(Q, n)`` between flattened strength matrices ``(Q, L)`` and ``(n, L)``.

    Computed in float64, accumulating one coordinate at a time (memory ``O(Q n)`` besides the
    inputs: call it on blocks of queries). The summation order is fixed (coordinate 0 first), so
    equal inputs give bit-identical distances.
    """
    q = np.asarray(query_strengths, dtype=np.float64)
    d = np.asarray(database_strengths, dtype=np.float64)
    if q.ndim != 2 or d.ndim != 2 or q.shape[1] != d.shape[1]:
        raise ConfigError(f"strength vectors must be (Q, L) and (n, L), got {q.shape} and {d.shape}")
    out = np.zeros((q.shape[0], d.shape[0]), dtype=np.float64)
    tmp = np.empty_like(out)
    qt = np.ascontiguousarray(q.T)
    dt = np.ascontiguousarray(d.T)
    for j in range(q.shape[1]):
        np.subtract(qt[j][:, None], dt[j][None, :], out=tmp)
        np.abs(tmp, out=tmp)
        out += tmp
    return out


def _check_pair(rq: npt.NDArray[np.generic], rd: npt.NDArray[np.generic]) -> None:
    if rq.ndim != 3 or rd.ndim != 3 or rq.shape[1:] != rd.shape[1:]:
        raise ConfigError(
            f"descriptor matrices must be (Q, M, N+1) and (n, M, N+1) alike, got {rq.shape} and {rd.shape}"
        )


def brs_distance(query_ranks: npt.ArrayLike, database_ranks: npt.ArrayLike) -> I32:
    """BRS ``sum_j |R[j,0] - R'[j,0]|`` for rank matrices ``(Q, M, N+1)`` x ``(n, M, N+1)`` -> ``(Q, n)``."""
    rq = np.asarray(query_ranks, dtype=np.uint8)
    rd = np.asarray(database_ranks, dtype=np.uint8)
    _check_pair(rq, rd)
    return rank_l1_distances(rq[:, :, 0], rd[:, :, 0])


def rrs_distance(query_ranks: npt.ArrayLike, database_ranks: npt.ArrayLike) -> I32:
    """RRS ``sum_{i,j} |R[j,i] - R'[j,i]|`` for rank matrices -> ``(Q, n)`` int32."""
    rq = np.asarray(query_ranks, dtype=np.uint8)
    rd = np.asarray(database_ranks, dtype=np.uint8)
    _check_pair(rq, rd)
    return rank_l1_distances(rq.reshape(rq.shape[0], -1), rd.reshape(rd.shape[0], -1))


def rrs_strength_distance(query_strengths: npt.ArrayLike, database_strengths: npt.ArrayLike) -> F64:
    """RRS on real-valued strengths: ``sum_{i,j} |S[j,i] - S'[j,i]|`` -> ``(Q, n)`` float64."""
    sq = np.asarray(query_strengths, dtype=np.float64)
    sd = np.asarray(database_strengths, dtype=np.float64)
    _check_pair(sq, sd)
    return strength_l1_distances(sq.reshape(sq.shape[0], -1), sd.reshape(sd.shape[0], -1))


# ---------------------------------------------------------------------------------------------
# Packed database and lookup-table scans
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PackedDatabase:
    """Packed codes of ``n`` items, stored byte-position major for contiguous scans.

    ``pairs`` is ``(nbytes // 2, n)`` uint16: byte ``2k`` of every item in the low half, byte
    ``2k+1`` in the high half; ``tail`` is ``(n,)`` uint8 (the odd last byte) or an empty array.
    Exactly ``nbytes`` bytes per item are held in memory.
    """

    pairs: U16
    tail: U8
    nbytes: int
    n: int

    @classmethod
    def from_codes(cls, codes: npt.ArrayLike) -> PackedDatabase:
        """Build from item-major packed codes ``(n, nbytes)`` uint8."""
        c = np.asarray(codes, dtype=np.uint8)
        if c.ndim != 2 or c.shape[1] < 1:
            raise ConfigError(f"packed codes must be (n, nbytes) with nbytes >= 1, got {c.shape}")
        n, nb = c.shape
        half = nb // 2
        pairs = np.empty((half, n), dtype=np.uint16)
        for k in range(half):
            pairs[k] = c[:, 2 * k].astype(np.uint16) | (c[:, 2 * k + 1].astype(np.uint16) << 8)
        tail = np.ascontiguousarray(c[:, nb - 1]) if nb % 2 else np.empty(0, dtype=np.uint8)
        return cls(pairs=pairs, tail=tail, nbytes=nb, n=n)

    def chunk_codes(self, start: int, stop: int) -> U8:
        """Item-major packed codes ``(stop - start, nbytes)`` of items ``start..stop-1``."""
        stop = min(stop, self.n)
        out = np.empty((max(stop - start, 0), self.nbytes), dtype=np.uint8)
        for k in range(self.nbytes // 2):
            v = self.pairs[k, start:stop]
            out[:, 2 * k] = v & 0xFF
            out[:, 2 * k + 1] = v >> 8
        if self.nbytes % 2:
            out[:, -1] = self.tail[start:stop]
        return out

    @property
    def memory_bytes(self) -> int:
        """Bytes held by the codes (``n * nbytes``)."""
        return int(self.pairs.nbytes + self.tail.nbytes)


_NIBBLE_ABS = np.abs(np.arange(16)[:, None] - np.arange(16)[None, :]).astype(np.uint8)
_LO = np.arange(256) & 0x0F
_HI = np.arange(256) >> 4


def nibble_l1_tables(query_codes: npt.ArrayLike) -> U8:
    """Per query and byte position, the 256-entry table ``v -> |lo(q)-lo(v)| + |hi(q)-hi(v)|``.

    ``(Q, nbytes)`` uint8 -> ``(Q, nbytes, 256)`` uint8 (entries <= 30).
    """
    q = np.asarray(query_codes, dtype=np.uint8)
    if q.ndim != 2:
        raise ConfigError(f"query codes must be (Q, nbytes), got {q.shape}")
    lo = (q & 0x0F).astype(np.intp)
    hi = (q >> 4).astype(np.intp)
    out: U8 = (_NIBBLE_ABS[lo][..., _LO] + _NIBBLE_ABS[hi][..., _HI]).astype(np.uint8)
    return out


def scan_packed(query_codes: npt.ArrayLike, database: PackedDatabase) -> U16:
    """L1 distances over 4-bit ranks between query codes ``(Q, nbytes)`` and a packed database.

    Returns ``(Q, n)`` uint16 (exact: at most ``2 * nbytes * 15``). For each query, each pair
    of byte positions gets a 65536-entry table (two 256-entry tables summed), so the scan is
    ``ceil(nbytes / 2)`` table gathers over contiguous uint16 rows. For a large database call
    it one query (or a few) at a time: the output is ``Q x n``.
    """
    q = np.asarray(query_codes, dtype=np.uint8)
    if q.ndim == 1:
        q = q[None, :]
    if q.ndim != 2 or q.shape[1] != database.nbytes:
        raise ConfigError(f"query codes must be (Q, {database.nbytes}), got {q.shape}")
    tables = nibble_l1_tables(q)
    out = np.empty((q.shape[0], database.n), dtype=np.uint16)
    tmp = np.empty(database.n, dtype=np.uint8)
    half = database.nbytes // 2
    for qi in range(q.shape[0]):
        acc = out[qi]
        acc[:] = 0
        for k in range(half):
            pair_table = (tables[qi, 2 * k][None, :] + tables[qi, 2 * k + 1][:, None]).reshape(-1)
            np.take(pair_table, database.pairs[k], out=tmp)
            acc += tmp
        if database.nbytes % 2:
            np.take(tables[qi, database.nbytes - 1], database.tail, out=tmp)
            acc += tmp
    return out


def _signed_thermometer(ranks: U8, levels: int) -> npt.NDArray[np.float32]:
    """``2 [r > t] - 1`` in ``{-1, +1}``: then ``L1 = (K - u . v) / 2`` with ``K`` thresholds."""
    code = thermometer(ranks, levels)
    code *= 2.0
    code -= 1.0
    return code


def scan_block(
    query_codes: npt.ArrayLike,
    database: PackedDatabase,
    length: int,
    levels: int,
    chunk: int = 1 << 15,
    reduce: Callable[[int, npt.NDArray[np.int16]], None] | None = None,
) -> npt.NDArray[np.int16] | None:
    """L1 rank distances of a *block* of queries against a packed database, via bfloat16 GEMMs.

    ``query_codes`` ``(Q, nbytes)`` hold ``length`` ranks each, with values ``1..levels+1``.
    The database is processed in chunks of ``chunk`` items: each chunk is unpacked and coded as
    signed thermometers ``u = 2 [r > t] - 1`` (``K = length * levels`` entries in ``{-1, +1}``),
    so that ``L1 = (K - u_q . u_d) / 2``; the products run in bfloat16 on torch (CPU, AMX where
    the processor has it). The threshold axis is split into pieces of at most 256, so every
    partial dot product is an integer of magnitude <= 256, exactly representable in bfloat16;
    pieces are summed in float32 (exact for integers), so the result is exact. Distances are
    int16 (at most ``length * levels``; ``length * levels`` must stay below 32768).

    With ``reduce=None`` returns the ``(Q, n)`` distances. Otherwise calls
    ``reduce(start, distances_of_chunk)`` per chunk and returns ``None``: memory then stays
    ``O(Q chunk)`` whatever the size of the database.
    """
    import torch

    q = np.asarray(query_codes, dtype=np.uint8)
    if q.ndim != 2 or q.shape[1] != database.nbytes or bytes_per_code(length) != database.nbytes:
        raise ConfigError(f"query codes must be (Q, {database.nbytes}) for {length} ranks, got {q.shape}")
    if levels < 1 or length * levels >= 1 << 15:
        raise ConfigError(f"levels must be >= 1 with length * levels < 32768, got {levels}")
    width = length * levels
    tq = torch.from_numpy(_signed_thermometer(unpack_ranks(q, length), levels)).to(torch.bfloat16)
    pieces = [(a, min(a + _BF16_EXACT, width)) for a in range(0, width, _BF16_EXACT)]
    full = None if reduce is not None else np.empty((q.shape[0], database.n), dtype=np.int16)
    for start in range(0, database.n, chunk):
        ranks = unpack_ranks(database.chunk_codes(start, start + chunk), length)
        td = torch.from_numpy(_signed_thermometer(ranks, levels)).to(torch.bfloat16)
        a, b = pieces[0]
        dot = (tq[:, a:b] @ td[:, a:b].T).float()
        for a, b in pieces[1:]:
            dot += tq[:, a:b] @ td[:, a:b].T
        dot.neg_().add_(float(width)).mul_(0.5)
        dist = dot.to(torch.int16).numpy()
        if full is not None:
            full[:, start : start + td.shape[0]] = dist
        elif reduce is not None:
            reduce(start, dist)
    return full
