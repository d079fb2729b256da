"""Recall@K of whole rows of distances without sorting them: only the frames at or below a row's
``max(K)``-th smallest distance can enter its first ``max(K)``, so a compiled pass finds that
threshold (a bounded heap) and a second one keeps only those frames before they are scored."""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from relattr_viz._jit import kernel
from relattr_viz.localization.config import METRIC_KS
from relattr_viz.localization.metrics import metrics_for_block, sort_order

__all__ = ["metric_recalls"]

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]


@kernel
def _kth_smallest(d: npt.NDArray[Any], k: int, thr: F64, counts: I64) -> None:
    # per row: the k-th smallest value (a max-heap of the k smallest so far) and how many values
    # are at or below it
    heap = np.empty(k, np.float64)
    for i in range(d.shape[0]):
        size = 0
        for j in range(d.shape[1]):
            v = np.float64(d[i, j])
            if size < k:  # sift up
                c = size
                heap[c] = v
                size += 1
                while c > 0:
                    parent = (c - 1) // 2
                    if heap[parent] >= heap[c]:
                        break
                    heap[parent], heap[c] = heap[c], heap[parent]
                    c = parent
            elif v < heap[0]:  # replace the largest, sift down
                heap[0] = v
                c = 0
                while True:
                    left = 2 * c + 1
                    if left >= k:
                        break
                    big = left
                    if left + 1 < k and heap[left + 1] > heap[left]:
                        big = left + 1
                    if heap[c] >= heap[big]:
                        break
                    heap[c], heap[big] = heap[big], heap[c]
                    c = big
        t = heap[0]
        thr[i] = t
        n = 0
        for j in range(d.shape[1]):
            if np.float64(d[i, j]) <= t:
                n += 1
        counts[i] = n


@kernel
def _first_frames(
    d: npt.NDArray[Any],
    positive: npt.NDArray[np.bool_],
    thr: F64,
    short: F64,
    short_pos: npt.NDArray[np.bool_],
) -> None:
    # each row's values at or below its threshold, in column order (the rest of ``short`` is +inf)
    for i in range(d.shape[0]):
        t = thr[i]
        k = 0
        for j in range(d.shape[1]):
            v = np.float64(d[i, j])
            if v <= t:
                short[i, k] = v
                short_pos[i, k] = positive[i, j]
                k += 1


def metric_recalls(
    distances: npt.NDArray[Any], positive: npt.NDArray[np.bool_], ks: tuple[int, ...] = METRIC_KS
) -> dict[int, F64]:
    """Each query's expected Recall@K (K in ``ks``) under random tie-breaking, as
    :func:`~relattr_viz.localization.metrics.metrics_for_block` gives it, without sorting whole rows.

    Only the frames at or below a row's ``max(K)``-th smallest distance can enter its first
    ``max(K)`` (its tie group at that place whole), so float distances are cut to those (padded
    with +inf, never positive) before they are scored; integer distances are counted as they are.
    """
    d = np.asarray(distances)
    kmax = max(ks)
    if np.issubdtype(d.dtype, np.integer) or d.ndim != 2 or d.shape[1] <= 2 * kmax:
        _, rec = metrics_for_block(d, positive, ks, sort_order(d))
        return rec
    d = np.ascontiguousarray(d)
    thr = np.empty(d.shape[0], dtype=np.float64)
    counts = np.empty(d.shape[0], dtype=np.int64)
    _kth_smallest(d, kmax, thr, counts)
    width = int(counts.max()) if counts.size else 0
    short = np.full((d.shape[0], width), np.inf, dtype=np.float64)
    short_pos = np.zeros((d.shape[0], width), dtype=bool)
    _first_frames(d, np.ascontiguousarray(positive, dtype=bool), thr, short, short_pos)
    _, rec = metrics_for_block(short, short_pos, ks)
    return rec
