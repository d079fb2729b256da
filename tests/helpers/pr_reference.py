"""Reference PR curves computed the plain way: one fixed tie-breaking, and the expectation over
every tie-breaking by enumeration (for the metric-space and whole-database tests)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]


def deterministic_pr(dist: F64, correct: npt.NDArray[np.bool_], n_pos: int) -> tuple[F64, F64, float, float]:
    """The top-1 PR curve of one fixed tie-breaking, written the plain way."""
    precision, recall = [], []
    for t in np.unique(dist):
        accepted = dist <= t
        tp = int((accepted & correct).sum())
        precision.append(tp / int(accepted.sum()))
        recall.append(tp / n_pos)
    r = np.array([0.0, *recall])
    p = np.array([1.0, *precision])
    auc = float(np.sum((r[1:] - r[:-1]) * (p[1:] + p[:-1]) / 2.0))
    full = [rc for rc, pc in zip(recall, precision, strict=True) if pc == 1.0]
    return np.array(precision), np.array(recall), auc, max(full, default=0.0)


def brute_force(d: npt.NDArray[np.int64], pos: npt.NDArray[np.bool_]) -> tuple[F64, F64, float, float]:
    """Expected curve, AUC and R@100%P over every choice of each query's top match among its ties."""
    n_pos = int(pos.any(axis=1).sum())
    tied = [np.flatnonzero(row == row.min()) for row in d]
    top_d = d.min(axis=1).astype(np.float64)
    acc_p = acc_r = 0.0
    acc_auc = acc_full = 0.0
    for choice in itertools.product(*tied):
        weight = math.prod(1.0 / len(t) for t in tied)
        correct = np.array([pos[q, j] for q, j in enumerate(choice)])
        p, r, auc, full = deterministic_pr(top_d, correct, n_pos)
        acc_p = acc_p + weight * p
        acc_r = acc_r + weight * r
        acc_auc += weight * auc
        acc_full += weight * full
    return np.asarray(acc_p), np.asarray(acc_r), acc_auc, acc_full
