"""Metric-space evaluation of one trial: positives within a radius, top-match error, top-1 PR.

The paper's protocol counts a match as correct when it lies in the query's grid cell. VPR work
counts it correct when it lies within a radius of the query (25 m by convention). This module
gives the second view on the same trials and the same distances:

Recall@K (metric)
    A query is a hit when a database frame within ``radius`` metres is among its first K; tie-aware
    as the class Recall@K (:mod:`relattr_viz.localization.metrics`). Queries with no database frame within
    the radius in the trial's database cannot be hit by any method; they are left out of the mean
    and counted (``metric_queries`` is the number kept).

Localization error
    The distance in metres between a query and its top match. When several database frames tie at
    the smallest descriptor distance, the top match is any one of them with equal probability, so
    each query contributes its tied frames with weight ``1 / ties``. The median and 90th percentile
    are the exact quantiles (inverse CDF: the smallest error ``e`` with ``P(error <= e) >= q``) of
    that distribution over all queries: "the error of a random query's top match".

Top-1 precision-recall (VPR-Bench)
    Each query keeps its top match, with its descriptor distance as the (inverse) confidence. A
    threshold accepts every query whose top distance is at most it; the accepted queries whose top
    match is within the radius are true positives. With ``N`` queries that have a positive::

        precision(t) = TP(t) / accepted(t)        recall(t) = TP(t) / N

    Thresholds run over the distinct top distances (queries with equal top distances enter
    together, so ``accepted(t)`` is fixed); a query's top match is correct with probability
    ``p_q`` = the share of its tied top frames within the radius, independently of the other
    queries. The curve holds the expected precision and recall at each threshold, both exact since
    ``accepted(t)`` is fixed. AUC-PR is the trapezoid area under the curve that starts at
    ``(recall 0, precision 1)`` (as ``sklearn.metrics.auc`` over ``precision_recall_curve``), and
    its expectation is exact: with ``T_i`` the true positives up to step ``i`` and ``D_i`` those of
    step ``i`` (independent Bernoulli sums), ``E[D_i T_i] = E[D_i] E[T_(i-1)] + E[D_i]^2 +
    sum p (1 - p)``. Recall at 100 % precision is the largest recall whose precision is 1 (0 if
    none); its expectation is ``sum_i (A_i - A_(i+1)) c_i / N`` with ``A_i`` the probability that
    every query accepted at step ``i`` is correct (the product of their ``p_q``) and ``c_i`` their
    number. Every figure here is thus the exact expected value under random tie-breaking.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from relattr_viz._jit import kernel
from relattr_viz.errors import ConfigError

__all__ = [
    "PrCurve",
    "TopMatches",
    "planar_distances",
    "pr_curve",
    "squared_distances",
    "top_matches",
    "weighted_quantile",
]

F64 = npt.NDArray[np.float64]


def squared_distances(qx: F64, qy: F64, dx: F64, dy: F64) -> F64:
    """``(Q, n)`` squared distances in square metres between query and database positions."""
    out: F64 = np.subtract.outer(np.asarray(qx, dtype=np.float64), np.asarray(dx, dtype=np.float64))
    np.square(out, out=out)
    ey = np.subtract.outer(np.asarray(qy, dtype=np.float64), np.asarray(dy, dtype=np.float64))
    np.square(ey, out=ey)
    out += ey
    return out


def planar_distances(qx: F64, qy: F64, dx: F64, dy: F64) -> F64:
    """``(Q, n)`` distances in metres between query and database positions in one local frame."""
    out: F64 = np.sqrt(squared_distances(qx, qy, dx, dy))
    return out


@dataclass(frozen=True)
class TopMatches:
    """Each query's top match under random tie-breaking, for the top-1 metrics.

    ``distance[q]`` is the query's smallest descriptor distance and ``p_correct[q]`` the chance that
    its top match is within the radius; ``errors``/``weights`` hold, for every query, the metric
    error of each frame tied at the top with weight ``1 / ties`` (so the weights of a query sum to 1).
    """

    distance: F64
    p_correct: F64
    has_positive: npt.NDArray[np.bool_]
    errors: F64
    weights: F64

    @classmethod
    def concatenate(cls, parts: list[TopMatches]) -> TopMatches:
        if not parts:
            empty = np.zeros(0, dtype=np.float64)
            return cls(empty, empty, np.zeros(0, dtype=bool), empty, empty)
        return cls(
            distance=np.concatenate([p.distance for p in parts]),
            p_correct=np.concatenate([p.p_correct for p in parts]),
            has_positive=np.concatenate([p.has_positive for p in parts]),
            errors=np.concatenate([p.errors for p in parts]),
            weights=np.concatenate([p.weights for p in parts]),
        )


@kernel
def _top_counts(
    d: npt.NDArray[np.generic],
    positive: npt.NDArray[np.bool_],
    dmin: F64,
    ties: npt.NDArray[np.int64],
    hits: F64,
) -> None:
    # per query: the smallest distance, how many frames share it, how many of those are positives
    for i in range(d.shape[0]):
        m = d[i, 0]
        for j in range(1, d.shape[1]):
            if d[i, j] < m:
                m = d[i, j]
        c = 0
        h = 0
        for j in range(d.shape[1]):
            if d[i, j] == m:
                c += 1
                if positive[i, j]:
                    h += 1
        dmin[i] = m
        ties[i] = c
        hits[i] = h


@kernel
def _tied_cells(
    d: npt.NDArray[np.generic], dmin: F64, rows: npt.NDArray[np.int64], cols: npt.NDArray[np.int64]
) -> None:
    # (row, column) of every frame tied at its query's smallest distance, in row-major order
    k = 0
    for i in range(d.shape[0]):
        m = dmin[i]
        for j in range(d.shape[1]):
            if d[i, j] == m:
                rows[k] = i
                cols[k] = j
                k += 1


def top_matches(
    distances: npt.ArrayLike, positive: npt.NDArray[np.bool_], query_xy: F64, database_xy: F64
) -> TopMatches:
    """The top-1 statistics of a block: descriptor ``distances`` and positives ``(Q, n)``, and the
    positions ``(Q, 2)`` and ``(n, 2)`` (metres) whose distances are the errors."""
    d = np.asarray(distances)
    qxy, dxy = np.asarray(query_xy, dtype=np.float64), np.asarray(database_xy, dtype=np.float64)
    if (
        d.ndim != 2
        or d.shape != positive.shape
        or qxy.shape != (d.shape[0], 2)
        or dxy.shape != (d.shape[1], 2)
    ):
        raise ConfigError(
            f"distances and positives must be (Q, n) with positions (Q, 2) and (n, 2), got {d.shape}, "
            f"{positive.shape}, {qxy.shape} and {dxy.shape}"
        )
    if d.shape[1] == 0:
        raise ConfigError("a trial's database is empty: no top match to measure")
    # two compiled passes over the block (its minima and ties, then the tied cells), not numpy's five
    d = np.ascontiguousarray(d)
    pos = np.ascontiguousarray(positive, dtype=bool)
    nq = d.shape[0]
    dmin = np.empty(nq, dtype=np.float64)
    ties = np.empty(nq, dtype=np.int64)
    hits = np.empty(nq, dtype=np.float64)
    _top_counts(d, pos, dmin, ties, hits)
    rows = np.empty(int(ties.sum()), dtype=np.int64)
    cols = np.empty_like(rows)
    _tied_cells(d, dmin, rows, cols)
    return TopMatches(
        distance=dmin,
        p_correct=hits / ties,
        has_positive=np.asarray(pos.any(axis=1), dtype=bool),
        errors=np.hypot(*(qxy[rows] - dxy[cols]).T),
        weights=1.0 / ties[rows].astype(np.float64),
    )


def weighted_quantile(values: F64, weights: F64, q: float) -> float:
    """The inverse-CDF quantile: the smallest value whose cumulative weight share is ``>= q``."""
    if not 0.0 <= q <= 1.0:
        raise ConfigError(f"a quantile must be in [0, 1], got {q}")
    if values.size == 0:
        return float("nan")
    order = np.argsort(values, kind="stable")
    v = values[order]
    cum = np.cumsum(weights[order])
    total = cum[-1]
    # a relative tolerance: the weights are 1/ties, whose sums are not exact in floating point
    at = int(np.searchsorted(cum, q * total * (1.0 - 1e-12), side="left"))
    return float(v[min(at, v.size - 1)])


@dataclass(frozen=True)
class PrCurve:
    """The expected top-1 precision-recall curve, one point per distinct top distance."""

    threshold: F64
    precision: F64
    recall: F64
    auc: float
    recall_at_full_precision: float


def _step_sums(top: TopMatches) -> tuple[F64, F64, F64, F64, F64]:
    """Per distinct top distance (increasing): threshold, queries, E[TP], sum p(1-p), prod p."""
    order = np.argsort(top.distance, kind="stable")
    d = top.distance[order]
    p = top.p_correct[order]
    starts = np.flatnonzero(np.r_[True, d[1:] != d[:-1]])
    count = np.diff(np.r_[starts, d.size]).astype(np.float64)
    mean = np.add.reduceat(p, starts)
    var = np.add.reduceat(p * (1.0 - p), starts)
    with np.errstate(divide="ignore"):
        log_all = np.add.reduceat(np.log(p), starts)  # log of the chance that a step is all correct
    return d[starts], count, mean, var, np.exp(log_all)


def pr_curve(top: TopMatches) -> PrCurve:
    """The exact expected top-1 PR curve, AUC-PR and recall at 100 % precision (module doc)."""
    n_pos = int(top.has_positive.sum())
    if top.distance.size == 0 or n_pos == 0:
        empty = np.zeros(0, dtype=np.float64)
        return PrCurve(empty, empty, empty, float("nan"), float("nan"))
    thr, count, d_mean, d_var, all_ok = _step_sums(top)
    accepted = np.cumsum(count)
    tp = np.cumsum(d_mean)
    tp_before = tp - d_mean
    precision = tp / accepted
    recall = tp / n_pos
    # E[D_i T_i] / c_i and E[D_i T_(i-1)] / c_(i-1), with (recall 0, precision 1) as point 0
    now = (d_mean * tp_before + d_mean**2 + d_var) / accepted
    before = np.empty_like(now)
    before[0] = d_mean[0]
    before[1:] = d_mean[1:] * tp_before[1:] / accepted[:-1]
    auc = float((now + before).sum() / (2.0 * n_pos))
    every = np.cumprod(all_ok)  # A_i: every query accepted up to step i is correct
    every_next = np.r_[every[1:], 0.0]
    r100 = float(((every - every_next) * accepted).sum() / n_pos)
    return PrCurve(thr, precision, recall, auc, r100)
