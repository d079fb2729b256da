"""Tie-aware retrieval metrics: expected average precision, chance level, Recall@K.

All metrics take, for a block of ``Q`` queries, distances ``(Q, n)`` to ``n`` database items
(lower = better) and a boolean relevance matrix ``(Q, n)``. Equal distances form a *tie group*;
every metric is its **expected value when each tie group is put in uniformly random order**
(McSherry & Najork, "Computing information retrieval performance measures efficiently in the
presence of tied scores", ECIR 2008), computed exactly from per-group counts, never by sampling.

Average precision
    With ``R`` relevant items in total and, for tie group ``g`` (in increasing distance),
    ``r_g`` relevant of ``n_g`` items, ``N_g`` items and ``R_g`` relevant items strictly before it,
    a relevant item at position ``k`` of the group has expected precision
    ``(R_g + 1 + (k-1)(r_g-1)/(n_g-1)) / (N_g + k)`` and sits there with probability
    ``r_g / n_g``. Summing over ``k`` with harmonic numbers ``H``, ``dH = H(N_g+n_g) - H(N_g)``::

        AP = 1/R * sum_g r_g/n_g * [ (R_g + 1) dH + (r_g-1)/(n_g-1) * (n_g - (N_g + 1) dH) ]

    (the second term is 0 when ``n_g = 1``). A query with no relevant item has AP = NaN.

Chance level
    A uniformly random ranking is one tie group of all ``T`` items (``R`` relevant)::

        chance_AP(R, T) = ( H(T) + (R-1)(T - H(T)) / (T-1) ) / T        (= 1 when R = T)

Recall@K (place-recognition style)
    A query is a hit when at least one relevant item is among the first ``K``. Tie-aware: let
    ``g`` be the group that straddles position ``K`` (``N_g < K <= N_g + n_g``). If a relevant
    item lies strictly before ``g`` the hit probability is 1; otherwise ``s = K - N_g`` of ``g``'s
    items enter the top K, and the probability that at least one of them is relevant is
    ``1 - C(n_g - r_g, s) / C(n_g, s)``. ``K >= n`` gives 1 if any item is relevant.

Integer distances are grouped by counting per distance value; float distances by sorting and
grouping exactly equal values; the per-query sums run in compiled kernels (see ``_jit.py``).
Functions work on one block of queries; callers loop over blocks so that memory grows with the
database, never database x queries.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from relattr_viz._jit import kernel
from relattr_viz.errors import ConfigError

__all__ = [
    "average_precision",
    "chance_average_precision",
    "chance_recall_at_k",
    "metrics_for_block",
    "recall_at_k",
    "sort_order",
    "tie_groups",
]

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
B = npt.NDArray[np.bool_]


def _harmonic(n: int) -> F64:
    """``H[0..n]`` with ``H[0] = 0``."""
    h = np.zeros(n + 1, dtype=np.float64)
    if n:
        h[1:] = np.cumsum(1.0 / np.arange(1, n + 1, dtype=np.float64))
    return h


def _check(
    distances: npt.ArrayLike, relevant: npt.ArrayLike
) -> tuple[npt.NDArray[np.generic], npt.NDArray[np.bool_]]:
    d = np.asarray(distances)
    r = np.asarray(relevant, dtype=bool)
    if d.ndim == 1:
        d = d[None, :]
    if r.ndim == 1:
        r = r[None, :]
    if d.ndim != 2 or d.shape != r.shape:
        raise ConfigError(f"distances and relevance must both be (Q, n), got {d.shape} and {r.shape}")
    if np.issubdtype(d.dtype, np.floating) and np.isnan(d).any():
        raise ConfigError("distances contain NaN")
    return d, r


def tie_groups(distances: npt.ArrayLike, relevant: npt.ArrayLike) -> tuple[I64, I64]:
    """Per query and tie group (increasing distance): item counts and relevant counts, ``(Q, G)``.

    Groups are padded with zero counts at the end of a row (or in between, for integer
    distances) so that all rows share ``G`` columns; zero-count groups contribute nothing.
    Non-negative integer distances use ``bincount`` over ``0..max``; anything else is sorted
    per row and grouped by exact equality.
    """
    d, r = _check(distances, relevant)
    q, n = d.shape
    if n == 0:
        return np.zeros((q, 0), dtype=np.int64), np.zeros((q, 0), dtype=np.int64)
    if np.issubdtype(d.dtype, np.integer) and int(d.min()) >= 0 and int(d.max()) <= 4 * n + 1024:
        codes = d.astype(np.int64)
        width = int(codes.max()) + 1
        rr = r
    else:
        order = np.argsort(d, axis=1)
        ds = np.take_along_axis(d, order, axis=1)
        rr = np.take_along_axis(r, order, axis=1)
        step = ds[:, 1:] != ds[:, :-1]
        if step.all():
            # no ties anywhere in the block (the usual case for float distances): every item is
            # a group of its own, in sorted order
            return np.ones((q, n), dtype=np.int64), rr.astype(np.int64)
        new = np.ones((q, n), dtype=np.int64)
        new[:, 1:] = step
        codes = np.cumsum(new, axis=1) - 1  # dense group index in increasing distance
        width = n
    flat = (codes + (np.arange(q, dtype=np.int64) * width)[:, None]).ravel()
    counts: I64 = np.bincount(flat, minlength=q * width).reshape(q, width)
    rel: I64 = np.bincount(flat[rr.ravel()], minlength=q * width).reshape(q, width)
    return counts, rel


@kernel
def _walk_groups(cnt: I64, rc: I64, groups: int, harm: F64, ks: I64, ap: F64, rec: F64, qi: int) -> None:
    # AP and Recall@K of one query from its tie groups in increasing distance (zero groups skipped)
    total = 0
    total_r = 0
    for g in range(groups):
        total += cnt[g]
        total_r += rc[g]
    for kk in range(ks.shape[0]):
        rec[qi, kk] = 1.0 if (total <= ks[kk] and total_r > 0) else 0.0
    bn = 0
    br = 0
    acc = 0.0
    for g in range(groups):
        ng = cnt[g]
        if ng == 0:
            continue
        rg = rc[g]
        if rg > 0:
            dh = harm[bn + ng] - harm[bn]
            within = (rg - 1.0) / max(ng - 1.0, 1.0)  # 0 when n_g = 1 (then r_g = 1)
            acc += rg / ng * ((br + 1.0) * dh + within * (ng - (bn + 1.0) * dh))
        for kk in range(ks.shape[0]):
            k = ks[kk]
            if k < total and bn < k <= bn + ng:  # the group that straddles position k
                if br > 0:
                    rec[qi, kk] = 1.0
                else:
                    miss = 1.0
                    irr = ng - rg
                    for t in range(k - bn):
                        miss *= min(max((irr - t) / max(ng - t, 1), 0.0), 1.0)
                    rec[qi, kk] = 1.0 - miss
        bn += ng
        br += rg
    ap[qi] = acc / total_r if total_r > 0 else np.nan


@kernel
def _metrics_counted(
    dist: npt.NDArray[np.integer[Any]], rel: B, width: int, harm: F64, ks: I64, ap: F64, rec: F64
) -> None:
    # small non-negative integer distances: per-distance counts
    nq, n = dist.shape
    cnt = np.empty(width, np.int64)
    rc = np.empty(width, np.int64)
    for qi in range(nq):
        cnt[:] = 0
        rc[:] = 0
        for i in range(n):
            d = dist[qi, i]
            cnt[d] += 1
            if rel[qi, i]:
                rc[d] += 1
        _walk_groups(cnt, rc, width, harm, ks, ap, rec, qi)


@kernel
def _metrics_sorted(
    dist: npt.NDArray[np.generic], rel: B, order: npt.NDArray[np.intp], harm: F64, ks: I64, ap: F64, rec: F64
) -> None:
    # each row visited in sorted order (``order`` from argsort): groups of exactly equal values
    nq, n = dist.shape
    cnt = np.zeros(n, np.int64)
    rc = np.zeros(n, np.int64)
    for qi in range(nq):
        g = -1
        prev = dist[qi, order[qi, 0]]
        for i in range(n):
            j = order[qi, i]
            d = dist[qi, j]
            if i == 0 or d != prev:
                g += 1
                cnt[g] = 0
                rc[g] = 0
                prev = d
            cnt[g] += 1
            if rel[qi, j]:
                rc[g] += 1
        _walk_groups(cnt, rc, g + 1, harm, ks, ap, rec, qi)


def average_precision(distances: npt.ArrayLike, relevant: npt.ArrayLike) -> F64:
    """Expected AP under random tie-breaking for each query of a block -> ``(Q,)`` float64."""
    ap, _ = metrics_for_block(distances, relevant, ())
    return ap


def recall_at_k(distances: npt.ArrayLike, relevant: npt.ArrayLike, k: int) -> F64:
    """Expected hit (a relevant item in the top ``k``) under random tie-breaking -> ``(Q,)``."""
    _, rec = metrics_for_block(distances, relevant, (k,))
    return rec[k]


def sort_order(distances: npt.ArrayLike) -> npt.NDArray[np.intp] | None:
    """The per-row sort :func:`metrics_for_block` would make of ``distances`` (None: it counts
    instead), for a caller that scores the same distances against several relevance matrices."""
    d = np.asarray(distances)
    if d.ndim != 2 or d.size == 0 or _counted(d):
        return None
    return np.argsort(np.ascontiguousarray(d), axis=1)


def _counted(d: npt.NDArray[np.generic]) -> bool:
    n = d.shape[1]
    return bool(np.issubdtype(d.dtype, np.integer) and int(d.min()) >= 0 and int(d.max()) <= 4 * n + 1024)


def metrics_for_block(
    distances: npt.ArrayLike,
    relevant: npt.ArrayLike,
    ks: tuple[int, ...] = (1, 5),
    order: npt.NDArray[np.intp] | None = None,
) -> tuple[F64, dict[int, F64]]:
    """AP ``(Q,)`` and ``{k: recall@k (Q,)}`` from one grouping of a block of queries.

    Small non-negative integer distances are counted per distance value (no sort); other
    distances are sorted per row (numpy; or ``order``, from :func:`sort_order` of the same
    distances) and grouped by exact equality. The per-query sums run in compiled kernels on the
    calling thread, with the GIL released.
    """
    for k in ks:
        if k < 1:
            raise ConfigError(f"recall@k needs k >= 1, got {k}")
    d, r = _check(distances, relevant)
    q, n = d.shape
    ap = np.full(q, np.nan, dtype=np.float64)
    rec = np.zeros((q, len(ks)), dtype=np.float64)
    if q and n:
        harm = _harmonic(n)
        karr = np.asarray(ks, dtype=np.int64)
        rr = np.ascontiguousarray(r)
        if _counted(d):
            _metrics_counted(np.ascontiguousarray(d), rr, int(d.max()) + 1, harm, karr, ap, rec)
        else:
            dd = np.ascontiguousarray(d)
            if order is None:
                order = np.argsort(dd, axis=1)
            elif order.shape != dd.shape:
                raise ConfigError(f"order must be {dd.shape} like the distances, got {order.shape}")
            _metrics_sorted(dd, rr, order, harm, karr, ap, rec)
    return ap, {k: rec[:, i] for i, k in enumerate(ks)}


def chance_average_precision(num_relevant: npt.ArrayLike, num_total: npt.ArrayLike) -> F64:
    """Exact expected AP of a uniformly random ranking of ``T`` items with ``R`` relevant.

    ``(H(T) + (R-1)(T-H(T))/(T-1)) / T``; NaN where ``R = 0``. Vectorised over arrays.
    """
    r = np.asarray(num_relevant, dtype=np.int64)
    t = np.asarray(num_total, dtype=np.int64)
    if np.any(r < 0) or np.any(r > t):
        raise ConfigError("chance level needs 0 <= relevant <= total")
    tmax = int(t.max()) if t.size else 0
    h = _harmonic(tmax)[t]
    rf = r.astype(np.float64)
    tf = t.astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        within = np.where(t > 1, (rf - 1.0) / (tf - 1.0), 0.0)
        ap = (h + within * (tf - h)) / tf
    out: F64 = np.where(r > 0, ap, np.nan)
    return out


def chance_recall_at_k(num_relevant: npt.ArrayLike, num_total: npt.ArrayLike, k: int) -> F64:
    """Expected Recall@K of a random ranking: ``1 - C(T-R, K) / C(T, K)`` (1 if ``K >= T`` and R > 0)."""
    if k < 1:
        raise ConfigError(f"recall@k needs k >= 1, got {k}")
    r = np.asarray(num_relevant, dtype=np.int64)
    t = np.asarray(num_total, dtype=np.int64)
    miss = np.ones(np.broadcast(r, t).shape, dtype=np.float64)
    for i in range(k):
        factor = np.where(i < t, (t - r - i) / np.maximum(t - i, 1), 1.0)
        miss *= np.clip(factor, 0.0, 1.0)
    out: F64 = np.where(r > 0, 1.0 - miss, 0.0)
    return out
