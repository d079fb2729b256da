"""What a protocol run produces: per-trial metrics, the per-method summary, explained trials."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from relattr_viz.localization.config import ProtocolConfig
from relattr_viz.localization.sampling import TrialSample

__all__ = [
    "LocalizationResults",
    "MethodTrialMetrics",
    "QueryDetail",
    "TrialDetail",
    "TrialResult",
    "summarize",
]


@dataclass(frozen=True)
class MethodTrialMetrics:
    map: float
    chance: float
    recall_at_1: float
    recall_at_5: float

    def to_dict(self) -> dict[str, float]:
        return {
            "map": self.map,
            "chance": self.chance,
            "recall_at_1": self.recall_at_1,
            "recall_at_5": self.recall_at_5,
        }


@dataclass(frozen=True)
class TrialResult:
    """One trial: its sample (cells, prototypes), its sizes and each method's metrics."""

    sample: TrialSample
    n_database: int
    n_queries: int
    metrics: dict[str, MethodTrialMetrics]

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
        return {
            "index": self.index,
            "cells": list(self.cells),
            "prototypes": list(self.prototypes),
            "n_database": self.n_database,
            "n_queries": self.n_queries,
            "methods": {m: v.to_dict() for m, v in self.metrics.items()},
        }


def summarize(
    methods: tuple[str, ...], trials: tuple[TrialResult, ...], bytes_per: dict[str, int]
) -> dict[str, dict[str, float]]:
    """Per method: mean and sample std (``ddof = 1``; 0 for one trial) of mAP, chance and recalls."""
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

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: configuration, every trial, and ``summary`` per method."""
        return {
            "config": self.config.to_dict(),
            "context_aware": self.context_aware,
            "dropped": {"database": self.dropped_database, "queries": self.dropped_queries},
            "eligible_cells": list(self.eligible_cells),
            "trials": [t.to_dict() for t in self.trials],
            "summary": {m: dict(v) for m, v in self.summary.items()},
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
