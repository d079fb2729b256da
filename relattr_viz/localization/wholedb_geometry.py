"""Positions in the whole-database protocol: which database frames are a query's positives,
which queries have one, and the closed form of ``chance``, whose errors are the exact quantiles
of every (query, database frame) pair distance, found without holding the pairs.

Each pass runs a block of queries at a time (:func:`query_blocks`) through a compiled kernel, so
memory stays a few ``block x n_database`` arrays.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from relattr_viz._jit import kernel
from relattr_viz.localization.config import METRIC_KS, RECALL_CURVE_KS
from relattr_viz.localization.inputs import DescriptorSet
from relattr_viz.localization.metric_space import TopMatches, pr_curve
from relattr_viz.localization.metrics import chance_recall_at_k
from relattr_viz.localization.results import MetricTrialMetrics, interpolated_precision

__all__ = [
    "QUANTILE_BINS",
    "PairQuantiles",
    "chance_metrics",
    "geometry",
    "kept_queries",
    "query_blocks",
    "xy",
]

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
#: bins of the first pass of chance's exact pair-distance quantiles
QUANTILE_BINS = 1 << 14


def xy(ds: DescriptorSet, rows: I64) -> F64:
    """``(len(rows), 2)`` positions of ``rows`` of ``ds``."""
    return np.stack([np.asarray(ds.x, np.float64)[rows], np.asarray(ds.y, np.float64)[rows]], axis=1)


def query_blocks(n: int, step: int) -> list[slice]:
    """``n`` queries in consecutive blocks of ``step`` (the last one shorter)."""
    return [slice(s, min(s + step, n)) for s in range(0, n, step)]


@kernel
def geometry(
    qxy: F64, dxy: F64, r2: float, scale: float, nbins: int, positive: npt.NDArray[np.bool_], counts: I64
) -> None:
    # one pass over the block's pairs: positives (squared metres <= r2) and, when ``counts`` is
    # not empty, the histogram of squared distances in bins of 1 / scale (the last bin open)
    hist = counts.shape[0] > 0
    for i in range(qxy.shape[0]):
        qx = qxy[i, 0]
        qy = qxy[i, 1]
        for j in range(dxy.shape[0]):
            ex = qx - dxy[j, 0]
            ey = qy - dxy[j, 1]
            sq = ex * ex + ey * ey
            positive[i, j] = sq <= r2
            if hist:
                b = min(int(sq * scale), nbins - 1)
                counts[b] += 1


@kernel
def _collect_bin(qxy: F64, dxy: F64, scale: float, nbins: int, wanted: int, out: F64, start: int) -> int:
    # the squared distances of the block's pairs that fall in bin ``wanted``, from out[start]
    k = start
    for i in range(qxy.shape[0]):
        qx = qxy[i, 0]
        qy = qxy[i, 1]
        for j in range(dxy.shape[0]):
            ex = qx - dxy[j, 0]
            ey = qy - dxy[j, 1]
            sq = ex * ex + ey * ey
            if min(int(sq * scale), nbins - 1) == wanted:
                out[k] = sq
                k += 1
    return k


def _positives(qxy: F64, dxy: F64, r2: float) -> npt.NDArray[np.bool_]:
    out = np.empty((qxy.shape[0], dxy.shape[0]), dtype=bool)
    geometry(qxy, dxy, r2, 1.0, 1, out, np.zeros(0, np.int64))
    return out


def kept_queries(qxy: F64, dxy: F64, radius: float, step: int) -> npt.NDArray[np.bool_]:
    """Which queries have a database frame within ``radius``, a block of queries at a time."""
    out = np.zeros(qxy.shape[0], dtype=bool)
    for b in query_blocks(qxy.shape[0], step):
        out[b] = _positives(np.ascontiguousarray(qxy[b]), dxy, radius**2).any(axis=1)
    return out


class PairQuantiles:
    """Exact inverse-CDF quantiles of the distances of every (query, database frame) pair,
    without holding them: a histogram of the squared distances first (made with the positives),
    then only the values of the bins that hold the wanted ranks (chance's top match is any frame,
    equally weighted)."""

    def __init__(self, qxy: F64, dxy: F64) -> None:
        both = np.concatenate([qxy, dxy]) if qxy.size or dxy.size else np.zeros((1, 2))
        span = both.max(axis=0) - both.min(axis=0)
        self.scale = QUANTILE_BINS / max(float((span**2).sum()) * (1.0 + 1e-9), 1e-300)
        self.qxy, self.dxy = qxy, dxy

    def quantiles(self, counts: I64, qs: tuple[float, ...], blocks: list[slice]) -> tuple[float, ...]:
        total = int(counts.sum())
        if total == 0:
            return tuple(float("nan") for _ in qs)
        ranks = [max(math.ceil(q * total) - 1, 0) for q in qs]
        cum = np.cumsum(counts)
        bins = [int(np.searchsorted(cum, r, side="right")) for r in ranks]
        found: dict[int, F64] = {}
        for b in sorted(set(bins)):
            vals = np.empty(int(counts[b]), dtype=np.float64)
            k = 0
            for blk in blocks:
                q = np.ascontiguousarray(self.qxy[blk])
                k = _collect_bin(q, self.dxy, self.scale, QUANTILE_BINS, b, vals, k)
            found[b] = vals[:k]
        out = []
        for r, b in zip(ranks, bins, strict=True):
            at = r - (int(cum[b - 1]) if b else 0)
            out.append(float(np.sqrt(np.partition(found[b], at)[at])))
        return tuple(out)


def chance_metrics(
    num_pos: I64, n_db: int, pairs: PairQuantiles, counts: I64, blocks: list[slice]
) -> MetricTrialMetrics:
    """A uniformly random ranking in closed form: recalls from the positive counts, errors over
    every pair, and one PR step accepting every query at once."""
    total = np.full(num_pos.size, n_db)
    recall = {
        k: float(chance_recall_at_k(num_pos, total, k).mean()) if num_pos.size else float("nan")
        for k in RECALL_CURVE_KS
    }
    median, p90 = pairs.quantiles(counts, (0.5, 0.9), blocks)
    top = TopMatches(
        distance=np.zeros(num_pos.size),
        p_correct=num_pos / max(n_db, 1),
        has_positive=np.ones(num_pos.size, dtype=bool),
        errors=np.zeros(0),
        weights=np.zeros(0),
    )
    curve = pr_curve(top)
    return MetricTrialMetrics(
        {k: recall[k] for k in METRIC_KS},
        median,
        p90,
        curve.auc,
        curve.recall_at_full_precision,
        recall_curve=tuple(recall[k] for k in RECALL_CURVE_KS),
        pr_precision=interpolated_precision(curve),
    )
