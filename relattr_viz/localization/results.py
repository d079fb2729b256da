"""What a protocol run produces: per-trial metrics, the per-method summary, explained trials."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from relattr_viz.localization.config import METRIC_KS, PR_RECALL_LEVELS, RECALL_CURVE_KS, ProtocolConfig
from relattr_viz.localization.metric_space import PrCurve, TopMatches, pr_curve, weighted_quantile
from relattr_viz.localization.sampling import TrialSample

__all__ = [
    "METRIC_KEYS",
    "LocalizationResults",
    "MethodTrialMetrics",
    "MetricTrialMetrics",
    "QueryDetail",
    "Rankings",
    "TrialDetail",
    "TrialResult",
    "interpolated_precision",
    "nan_mean_rows",
    "summarize",
]


#: the metric-space figures of a method in a trial and in the summary (NaN: not defined, e.g. no
#: query of the trial has a database frame within the radius)
METRIC_KEYS: tuple[str, ...] = (
    *(f"metric_recall_at_{k}" for k in METRIC_KS),
    "error_median_m",
    "error_p90_m",
    "auc_pr",
    "recall_at_100_precision",
)


def interpolated_precision(curve: PrCurve) -> tuple[float, ...]:
    """The PR curve at ``PR_RECALL_LEVELS``: at each level the largest precision reached at a
    recall at or above it (the interpolation of VOC and TREC), 0 above the largest recall; NaN
    when the curve is empty (no query with a positive)."""
    if curve.recall.size == 0:
        return tuple(float("nan") for _ in PR_RECALL_LEVELS)
    # the best precision at or after each point, from the end; (recall 0, precision 1) as point 0
    rec = np.r_[0.0, curve.recall]
    best = np.maximum.accumulate(np.r_[1.0, curve.precision][::-1])[::-1]
    at = np.searchsorted(rec, np.asarray(PR_RECALL_LEVELS) - 1e-12, side="left")
    return tuple(float(best[i]) if i < rec.size else 0.0 for i in at)


@dataclass(frozen=True)
class MetricTrialMetrics:
    """One method's metric-space figures in one trial (see :mod:`relattr_viz.localization.metric_space`)."""

    recall_at: dict[int, float]
    error_median_m: float
    error_p90_m: float
    auc_pr: float
    recall_at_100_precision: float
    #: Recall@N for N in ``RECALL_CURVE_KS`` where the blocks were scored at every N, else empty
    recall_curve: tuple[float, ...] = ()
    #: interpolated precision (the most precision at a recall >= the level) at ``PR_RECALL_LEVELS``
    pr_precision: tuple[float, ...] = ()

    @classmethod
    def from_blocks(
        cls, hits: dict[int, list[npt.NDArray[np.float64]]], tops: list[TopMatches]
    ) -> MetricTrialMetrics:
        """The figures of a set of queries scored block by block: ``hits[k]`` each block's
        per-query expected Recall@k, ``tops`` each block's top matches. Queries without a positive
        are left out of the recalls (NaN when none has one)."""
        top = TopMatches.concatenate(tops)
        keep = top.has_positive

        def recall(k: int) -> float:
            return float(np.concatenate(hits[k])[keep].mean()) if keep.any() else float("nan")

        curve = pr_curve(top)
        full = all(k in hits for k in RECALL_CURVE_KS)
        return cls(
            recall_at={k: recall(k) for k in METRIC_KS},
            error_median_m=weighted_quantile(top.errors, top.weights, 0.5),
            error_p90_m=weighted_quantile(top.errors, top.weights, 0.9),
            auc_pr=curve.auc,
            recall_at_100_precision=curve.recall_at_full_precision,
            recall_curve=tuple(recall(k) for k in RECALL_CURVE_KS) if full else (),
            pr_precision=interpolated_precision(curve) if full else (),
        )

    def to_dict(self) -> dict[str, float]:
        out = {f"metric_recall_at_{k}": self.recall_at[k] for k in METRIC_KS}
        out.update(
            error_median_m=self.error_median_m,
            error_p90_m=self.error_p90_m,
            auc_pr=self.auc_pr,
            recall_at_100_precision=self.recall_at_100_precision,
        )
        return out


@dataclass(frozen=True)
class MethodTrialMetrics:
    """One method's figures in one trial: the class protocol's, then the metric-space ones."""

    map: float
    chance: float
    recall_at_1: float
    recall_at_5: float
    metric: MetricTrialMetrics | None = None

    def to_dict(self) -> dict[str, float]:
        out = {
            "map": self.map,
            "chance": self.chance,
            "recall_at_1": self.recall_at_1,
            "recall_at_5": self.recall_at_5,
        }
        if self.metric is not None:
            out.update(self.metric.to_dict())
        return out


@dataclass(frozen=True)
class Rankings:
    """One method's top-k database frames for every query of a trial (ties broken by database row)."""

    query_utime: npt.NDArray[np.int64]
    top_utime: npt.NDArray[np.int64]
    top_distance: npt.NDArray[np.float64]
    #: the same frames by their source names (a VPR file name, ``Cam5/<utime>.tiff``)
    query_name: tuple[str, ...] = ()
    top_name: tuple[tuple[str, ...], ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {
            "query_utime": self.query_utime.tolist(),
            "query_name": list(self.query_name),
            "top_utime": self.top_utime.tolist(),
            "top_name": [list(r) for r in self.top_name],
            "top_distance": self.top_distance.tolist(),
        }


@dataclass(frozen=True)
class TrialResult:
    """One trial: its sample (cells, prototypes), its sizes and each method's metrics."""

    sample: TrialSample
    n_database: int
    n_queries: int
    metrics: dict[str, MethodTrialMetrics]
    #: the database utime of each prototype (``sample.prototypes`` are its rows)
    prototype_utimes: tuple[int, ...] = ()
    #: queries with a database frame within the positive radius (the metric recalls' denominator)
    n_metric_queries: int = 0
    rankings: dict[str, Rankings] | None = None

    @property
    def index(self) -> int:
        return self.sample.index

    @property
    def cells(self) -> tuple[int, ...]:
        return self.sample.cells

    @property
    def prototypes(self) -> tuple[int, ...]:
        return self.sample.prototypes

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "index": self.index,
            "cells": list(self.cells),
            "prototype_utimes": list(self.prototype_utimes),
            "prototype_rows": list(self.prototypes),
            "n_database": self.n_database,
            "n_queries": self.n_queries,
            "n_metric_queries": self.n_metric_queries,
            "methods": {m: v.to_dict() for m, v in self.metrics.items()},
        }
        if self.rankings is not None:
            out["rankings"] = {m: r.to_dict() for m, r in self.rankings.items()}
        return out


def nan_mean_rows(rows: list[tuple[float, ...]]) -> npt.NDArray[np.float64]:
    """The column means of ``rows``, NaN left out (NaN where a column has no value)."""
    a = np.array(rows, dtype=np.float64)
    ok = ~np.isnan(a)
    n = ok.sum(axis=0)
    out: npt.NDArray[np.float64] = np.where(
        n > 0, np.where(ok, a, 0.0).sum(axis=0) / np.maximum(n, 1), np.nan
    )
    return out


def _nanmean(values: list[float]) -> float:
    arr = np.asarray(values, dtype=np.float64)
    arr = arr[~np.isnan(arr)]
    return float(arr.mean()) if arr.size else float("nan")


def summarize(
    methods: tuple[str, ...], trials: tuple[TrialResult, ...], bytes_per: dict[str, int]
) -> dict[str, dict[str, float]]:
    """Per method: mean and sample std (``ddof = 1``; 0 for one trial) of mAP, the means of chance
    and the recalls, and the means over trials of the metric-space figures (trials where one is
    not defined are left out of its mean; NaN when it is defined in none)."""
    summary: dict[str, dict[str, float]] = {}
    for m in methods:
        maps = np.array([t.metrics[m].map for t in trials])
        summary[m] = {
            "map_mean": float(maps.mean()),
            "map_std": float(maps.std(ddof=1)) if maps.size > 1 else 0.0,
            "chance_mean": float(np.mean([t.metrics[m].chance for t in trials])),
            "recall_at_1": float(np.mean([t.metrics[m].recall_at_1 for t in trials])),
            "recall_at_5": float(np.mean([t.metrics[m].recall_at_5 for t in trials])),
            "bytes_per_descriptor": float(bytes_per[m]),
        }
        per_trial = [t.metrics[m].metric for t in trials]
        if all(x is not None for x in per_trial):
            dicts = [x.to_dict() for x in per_trial if x is not None]
            summary[m].update({key: _nanmean([d[key] for d in dicts]) for key in METRIC_KEYS})
    return summary


@dataclass(frozen=True)
class LocalizationResults:
    """Every trial and the per-method summary of one protocol run."""

    config: ProtocolConfig
    trials: tuple[TrialResult, ...]
    summary: dict[str, dict[str, float]]
    dropped_database: int
    dropped_queries: int
    eligible_cells: tuple[int, ...]
    context_aware: bool
    #: per equal-bytes method: its code's scheme, bytes (from the codes), bits, dims and fit
    codes: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: the run's fitted and encoded codes (a ``CodeBook``), for explaining its trials; not written
    codebook: Any = field(default=None, repr=False, compare=False)
    #: default methods that could not run here, and why (the model file lacks their OSR fits)
    left_out: dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the protocol, display and execution options, every trial, ``summary``."""
        return {
            "protocol": {**self.config.to_dict(), "context_aware": self.context_aware},
            "display": self.config.display_dict(),
            "execution": self.config.execution_dict(),
            "dropped": {"database": self.dropped_database, "queries": self.dropped_queries},
            "eligible_cells": list(self.eligible_cells),
            "trials": [t.to_dict() for t in self.trials],
            "summary": {m: dict(v) for m, v in self.summary.items()},
            "codes": {m: dict(v) for m, v in self.codes.items()},
            "left_out": dict(self.left_out),
        }


@dataclass(frozen=True)
class QueryDetail:
    """One query of an explained trial; indices are rows of the input descriptor sets."""

    query_index: int
    query_class: int
    top_indices: npt.NDArray[np.int64]
    top_distances: npt.NDArray[np.float64]
    top_correct: npt.NDArray[np.bool_]
    average_precision: float
    rank_matrix: npt.NDArray[np.uint8]


@dataclass(frozen=True)
class TrialDetail:
    """What the visualisation shows of one trial and one method."""

    trial_index: int
    method: str
    cells: tuple[int, ...]
    prototypes: tuple[int, ...]
    queries: tuple[QueryDetail, ...] = field(default_factory=tuple)

    def running_map(self) -> npt.NDArray[np.float64]:
        """The mean AP of queries ``0..i``, for each ``i`` (the one place it is computed)."""
        ap = np.array([q.average_precision for q in self.queries], dtype=np.float64)
        out: npt.NDArray[np.float64] = np.cumsum(ap) / np.arange(1, ap.size + 1)
        return out
