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
    * :func:`rank_l1_distances` - rank vectors against rank vectors (packs both, then scans).
    * :func:`~relattr_viz.packed_scan.scan_packed` (in :mod:`relattr_viz.packed_scan`, re-exported
      here) - one query or a block of queries against a :class:`PackedDatabase`
      (the codes stored byte-position major), with a compiled kernel that sums nibble differences
      in uint8 vector lanes straight from the packed bytes. Memory is the ``Q x n`` output.

All distances are exact integers for ranks (no floating-point rounding reaches them).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from relattr_viz._jit import kernel
from relattr_viz.errors import ConfigError
from relattr_viz.limits import MAX_PROTOTYPES, RANK_BITS  # re-exported: ranks are stored in RANK_BITS
from relattr_viz.packed_scan import PackedDatabase, scan_packed

__all__ = [
    "brs_code",
    "brs_distance",
    "bytes_per_code",
    "pack_ranks",
    "pointwise_strengths",
    "rank_l1_distances",
    "rank_matrix",
    "rrs_code",
    "rrs_distance",
    "rrs_strength_distance",
    "strength_l1_distances",
    "unpack_ranks",
]


U8 = npt.NDArray[np.uint8]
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


@kernel
def _competition_ranks(rows: npt.NDArray[Any], out: U8) -> None:
    for r in range(rows.shape[0]):
        for i in range(rows.shape[1]):
            greater = 0
            for j in range(rows.shape[1]):
                greater += rows[r, j] > rows[r, i]
            out[r, i] = greater + 1


def rank_matrix(strengths: npt.ArrayLike) -> U8:
    """Competition ranks (1 = strongest) of each row of ``strengths`` ``(B, M, N+1)`` -> uint8.

    ``rank = 1 + #{entries of the row strictly greater}``, so tied entries share the best rank
    among them (a compiled kernel; rows are at most 16 long).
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
    out = np.empty((b * m, k), dtype=np.uint8)
    if out.size:
        _competition_ranks(np.ascontiguousarray(s.reshape(b * m, k)), out)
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


def rank_l1_distances(query_ranks: npt.ArrayLike, database_ranks: npt.ArrayLike) -> I32:
    """Exact L1 distances ``(Q, n)`` int32 between rank vectors ``(Q, L)`` and ``(n, L)`` (ranks 1..16).

    Packs both sides into 4-bit codes and scans them with :func:`scan_packed`, so these are
    exactly the distances that the compact descriptors give. Memory is ``O(Q n)``: call it on
    blocks of queries.
    """
    q = np.asarray(query_ranks, dtype=np.uint8)
    d = np.asarray(database_ranks, dtype=np.uint8)
    if q.ndim != 2 or d.ndim != 2 or q.shape[1] != d.shape[1]:
        raise ConfigError(f"rank vectors must be (Q, L) and (n, L), got {q.shape} and {d.shape}")
    if q.shape[0] == 0 or d.shape[0] == 0 or q.shape[1] == 0:
        return np.zeros((q.shape[0], d.shape[0]), dtype=np.int32)
    out: I32 = scan_packed(pack_ranks(q), PackedDatabase.from_codes(pack_ranks(d))).astype(np.int32)
    return out


@kernel
def _strength_l1(qv: F64, dt: F64, out: F64) -> None:
    # coordinates in order 0, 1, ... (a fixed summation order); vectorised over the items
    nq, length = qv.shape
    n = dt.shape[1]
    for qi in range(nq):
        row = out[qi]
        for i in range(n):
            row[i] = 0.0
        for j in range(length):
            a = qv[qi, j]
            col = dt[j]
            for i in range(n):
                row[i] += abs(a - col[i])


def strength_l1_distances(query_strengths: npt.ArrayLike, database_strengths: npt.ArrayLike) -> F64:
    """Float L1 distances ``(Q, n)`` between flattened strength matrices ``(Q, L)`` and ``(n, L)``.

    Computed in float64 by a compiled kernel, accumulating one coordinate at a time in a fixed
    order (coordinate 0 first), so equal inputs give bit-identical distances. Memory is the
    ``Q x n`` output besides the inputs: call it on blocks of queries.
    """
    q = np.ascontiguousarray(query_strengths, dtype=np.float64)
    d = np.asarray(database_strengths, dtype=np.float64)
    if q.ndim != 2 or d.ndim != 2 or q.shape[1] != d.shape[1]:
        raise ConfigError(f"strength vectors must be (Q, L) and (n, L), got {q.shape} and {d.shape}")
    out = np.empty((q.shape[0], d.shape[0]), dtype=np.float64)
    if out.size:
        _strength_l1(q, np.ascontiguousarray(d.T), out)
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
