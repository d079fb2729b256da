"""One method over one trial: its distances, a block of queries at a time, scored into the
trial's figures (tie-aware AP and Recall@K of the class protocol, the metric-space recalls and
top matches) and, where asked, each query's first matches."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from relattr_viz.localization.config import METRIC_KS, RECALL_KS, ProtocolConfig
from relattr_viz.localization.methods import MethodSpec
from relattr_viz.localization.metric_space import TopMatches, top_matches
from relattr_viz.localization.metrics import metrics_for_block, sort_order
from relattr_viz.localization.results import MethodTrialMetrics, MetricTrialMetrics, Rankings
from relattr_viz.localization.trial import Trial

__all__ = ["Accumulator", "scan_method"]

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]


@dataclass
class Accumulator:
    """One method's per-block results in a trial, joined at the end."""

    aps: list[F64] = field(default_factory=list)
    hits: dict[int, list[F64]] = field(default_factory=lambda: {k: [] for k in RECALL_KS})
    metric_hits: dict[int, list[F64]] = field(default_factory=lambda: {k: [] for k in METRIC_KS})
    tops: list[TopMatches] = field(default_factory=list)
    top_rows: list[I64] = field(default_factory=list)
    top_dist: list[F64] = field(default_factory=list)
    metres: bool = True  # whether positions are real (else the errors in metres are undefined)

    def add_block(self, trial: Trial, dist: npt.NDArray[Any], block: slice, keep: int) -> None:
        rel = trial.q_cls[block][:, None] == trial.db_cls[None, :]
        order = sort_order(dist)  # one sort of the block for both relevance matrices
        ap, rec = metrics_for_block(dist, rel, RECALL_KS, order)
        self.aps.append(ap)
        for k in RECALL_KS:
            self.hits[k].append(rec[k])
        positive = trial.positives(block)
        self.metres = trial.metric_positions
        _, metric_rec = metrics_for_block(dist, positive, METRIC_KS, order)
        for k in METRIC_KS:
            self.metric_hits[k].append(metric_rec[k])
        self.tops.append(top_matches(dist, positive, trial.xy("q")[block], trial.xy("db")))
        if keep:
            order = np.argsort(dist, axis=1, kind="stable")[:, :keep]
            self.top_rows.append(trial.db_idx[order])
            self.top_dist.append(np.take_along_axis(dist, order, axis=1).astype(np.float64))

    def metric(self) -> MetricTrialMetrics:
        out = MetricTrialMetrics.from_blocks(self.metric_hits, self.tops)
        return out if self.metres else replace(out, error_median_m=float("nan"), error_p90_m=float("nan"))

    def metrics(self, chance: float) -> MethodTrialMetrics:
        return MethodTrialMetrics(
            map=float(np.concatenate(self.aps).mean()),
            chance=chance,
            recall_at_1=float(np.concatenate(self.hits[1]).mean()),
            recall_at_5=float(np.concatenate(self.hits[5]).mean()),
            metric=self.metric(),
        )

    def rankings(self, trial: Trial) -> Rankings:
        rows = np.concatenate(self.top_rows) if self.top_rows else np.zeros((0, 0), dtype=np.int64)
        return Rankings(
            query_utime=np.asarray(trial.queries.utime)[trial.q_idx].astype(np.int64),
            top_utime=np.asarray(trial.database.utime)[rows].astype(np.int64),
            top_distance=np.concatenate(self.top_dist) if self.top_dist else np.zeros((0, 0)),
            query_name=tuple(trial.queries.name(int(r)) for r in trial.q_idx),
            top_name=tuple(tuple(trial.database.name(int(r)) for r in row) for row in rows),
        )


def scan_method(trial: Trial, spec: MethodSpec | None, config: ProtocolConfig, keep: int) -> Accumulator:
    """Every block of the trial's queries through one method (``None``: chance, all tied)."""
    n_q = trial.q_idx.size
    acc = Accumulator()
    for start in range(0, n_q, config.query_block):
        block = slice(start, min(start + config.query_block, n_q))
        if spec is None:  # a random ranking: one tie group, so every figure is its chance level
            dist: npt.NDArray[Any] = np.zeros((block.stop - block.start, trial.db_idx.size), np.int64)
        else:
            dist = trial.distances(spec, block)
        acc.add_block(trial, dist, block, keep)
    return acc
