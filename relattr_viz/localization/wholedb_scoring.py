"""Scoring the whole database a block of queries at a time (the engine of
:func:`~relattr_viz.localization.wholedb.run_whole_database`).

The distinct distances of a run are its scoring units: a method on one prototype draw's trial, or
once for a method that uses no prototypes; methods with identical distances (BRS and its pointwise
form without a context-aware ranker) share one. A :class:`BlockScorer` scores one block of
queries, every unit, on a worker thread (:func:`map_blocks`); :func:`gather_metrics` joins the
blocks into each method's figures, and :func:`chance_from_blocks` gives ``chance``'s in closed form.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from relattr_viz.localization.codebook import CodeBook
from relattr_viz.localization.config import RECALL_CURVE_KS, ProtocolConfig
from relattr_viz.localization.inputs import ContextStrengths, DescriptorSet
from relattr_viz.localization.methods import MethodSpec, method_spec
from relattr_viz.localization.metric_space import TopMatches, top_matches
from relattr_viz.localization.positives import PlaceIndex, PlaceSets
from relattr_viz.localization.results import MetricTrialMetrics
from relattr_viz.localization.trial import FeatureCache, Trial
from relattr_viz.localization.wholedb_geometry import QUANTILE_BINS, PairQuantiles, chance_metrics, geometry
from relattr_viz.localization.wholedb_recall import metric_recalls
from relattr_viz.progress import Progress

__all__ = [
    "BlockResult",
    "BlockScorer",
    "Key",
    "ScoringUnit",
    "chance_from_blocks",
    "gather_metrics",
    "map_blocks",
    "scoring_units",
]

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
#: a distinct set of distances: ("once", method) or ("draw", draw, family, kind)
Key = tuple[Any, ...]


@dataclass(frozen=True)
class ScoringUnit:
    """One distinct set of distances to score: a method on one draw's trial (or once)."""

    key: Key
    trial: Trial
    spec: MethodSpec


@dataclass
class BlockResult:
    """One block of queries scored: each unit's expected recalls and top matches, the block's
    positive counts and (for chance) its histogram of pair distances."""

    hits: dict[Key, dict[int, F64]]
    tops: dict[Key, TopMatches]
    num_pos: I64
    bins: I64 | None


def scoring_units(
    database: DescriptorSet,
    queries: DescriptorSet,
    config: ProtocolConfig,
    rows: tuple[I64, I64],
    protos: list[I64],
    context: ContextStrengths | None,
    codes: CodeBook,
) -> tuple[list[ScoringUnit], dict[tuple[str, int | None], Key], list[Trial], Trial]:
    """The distinct distances to score and, per (method, draw) (draw None: once), their key."""
    db_rows, q_rows = rows
    features = FeatureCache.build(database, queries, config.methods)
    once = Trial.from_rows(database, queries, db_rows, q_rows, (), config, context, features, codes)
    trials = [
        Trial.from_rows(database, queries, db_rows, q_rows, p, config, context, features, codes)
        for p in protos
    ]
    units: dict[Key, ScoringUnit] = {}
    which: dict[tuple[str, int | None], Key] = {}
    for m in config.methods:
        spec = method_spec(m)
        if not spec.ranked:
            continue
        if not spec.uses_prototypes:
            key: Key = ("once", m)
            units.setdefault(key, ScoringUnit(key, once, spec))
            which[(m, None)] = key
            continue
        for d, trial in enumerate(trials):
            # without a context-aware ranker brs == brs-pointwise etc.: identical distances, scored once
            key = ("draw", d, trial.resolved(spec.family), spec.kind)
            units.setdefault(key, ScoringUnit(key, trial, spec))
            which[(m, d)] = key
    return list(units.values()), which, trials, once


@dataclass
class BlockScorer:
    """Scores a block of queries: their positives and (for chance) the histogram of their pair
    distances in one pass, then every unit's distances. Blocks are scored on worker threads.
    ``places`` (the database's place index and the scored queries' place sets): positives by place
    id, not by radius; no pair distances are then kept (positions are made up)."""

    units: list[ScoringUnit]
    qxy: F64
    dxy: F64
    r2: float
    with_chance: bool
    places: tuple[PlaceIndex, PlaceSets] | None = None

    def __post_init__(self) -> None:
        self.pairs = PairQuantiles(self.qxy, self.dxy)

    def score(self, b: slice) -> BlockResult:
        if self.places is not None:
            index, sets = self.places
            positive = index.positives(sets.take(np.arange(b.start, b.stop)))
            bins = None
        else:
            positive = np.empty((b.stop - b.start, self.dxy.shape[0]), dtype=bool)
            hist = np.zeros(QUANTILE_BINS if self.with_chance else 0, dtype=np.int64)
            qxy = np.ascontiguousarray(self.qxy[b])
            geometry(qxy, self.dxy, self.r2, self.pairs.scale, QUANTILE_BINS, positive, hist)
            bins = hist if self.with_chance else None
        res = BlockResult({}, {}, positive.sum(axis=1), bins)
        for u in self.units:
            dist = u.trial.distances(u.spec, b)
            res.hits[u.key] = metric_recalls(dist, positive, RECALL_CURVE_KS)
            res.tops[u.key] = top_matches(dist, positive, self.qxy[b], self.dxy)
        return res


def gather_metrics(
    scored: list[BlockResult], which: dict[tuple[str, int | None], Key], n_draws: int
) -> tuple[dict[str, MetricTrialMetrics], list[dict[str, MetricTrialMetrics]]]:
    """Every method's figures from the scored blocks: those scored once, and per draw (a set of
    distances that several methods share is joined once)."""

    def metrics_of(key: Key) -> MetricTrialMetrics:
        hits = {k: [r.hits[key][k] for r in scored] for k in RECALL_CURVE_KS}
        return MetricTrialMetrics.from_blocks(hits, [r.tops[key] for r in scored])

    cache: dict[Key, MetricTrialMetrics] = {}
    fixed: dict[str, MetricTrialMetrics] = {}
    per_draw: list[dict[str, MetricTrialMetrics]] = [{} for _ in range(n_draws)]
    for (m, d), key in which.items():
        if key not in cache:
            cache[key] = metrics_of(key)
        if d is None:
            fixed[m] = cache[key]
        else:
            per_draw[d][m] = cache[key]
    return fixed, per_draw


def chance_from_blocks(
    scored: list[BlockResult], n_db: int, pairs: PairQuantiles, blocks: list[slice]
) -> MetricTrialMetrics:
    """Chance's figures from the blocks' positive counts and pair-distance histograms."""
    num_pos = np.concatenate([r.num_pos for r in scored]) if scored else np.zeros(0, np.int64)
    hists = [r.bins for r in scored if r.bins is not None]
    counts = np.sum(hists, axis=0) if hists else np.zeros(1, np.int64)  # none: no pair distances
    return chance_metrics(num_pos, n_db, pairs, np.asarray(counts), blocks)


def map_blocks(
    score: Callable[[slice], BlockResult], blocks: list[slice], n_workers: int, progress: Progress | None
) -> list[BlockResult]:
    """``score`` of every block, in block order, on ``n_workers`` threads."""
    if n_workers <= 1:
        out = []
        for i, b in enumerate(blocks, start=1):
            out.append(score(b))
            if progress is not None:
                progress(i, len(blocks))
        return out
    with ThreadPoolExecutor(max_workers=n_workers, thread_name_prefix="relattr-wholedb") as pool:
        futures = [pool.submit(score, b) for b in blocks]
        try:
            for i, f in enumerate(futures, start=1):
                f.result()
                if progress is not None:
                    progress(i, len(blocks))
        except BaseException:
            for f in futures:
                f.cancel()
            raise
        return [f.result() for f in futures]
