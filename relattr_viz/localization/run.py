"""Running the protocol: every trial, every method, on worker threads; and one trial explained."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from relattr_viz.errors import ConfigError
from relattr_viz.limits import MAX_SAVED_MATCHES, MAX_TOP_K, resolve_workers
from relattr_viz.localization.codebook import CodeBook
from relattr_viz.localization.config import METRIC_KS, RECALL_KS, ProtocolConfig, check_trial_index
from relattr_viz.localization.inputs import ContextStrengths, DescriptorSet, check_inputs
from relattr_viz.localization.methods import Family, MethodSpec, check_ranked, method_spec
from relattr_viz.localization.metric_space import (
    PrCurve,
    TopMatches,
    pr_curve,
    squared_distances,
    top_matches,
)
from relattr_viz.localization.metrics import (
    chance_average_precision,
    chance_recall_at_k,
    metrics_for_block,
    sort_order,
)
from relattr_viz.localization.results import (
    LocalizationResults,
    MethodTrialMetrics,
    MetricTrialMetrics,
    QueryDetail,
    Rankings,
    TrialDetail,
    TrialResult,
    summarize,
)
from relattr_viz.localization.sampling import TrialSample, eligible_cells, sample_trials
from relattr_viz.localization.trial import FeatureCache, Trial
from relattr_viz.progress import Progress

if TYPE_CHECKING:
    from relattr_viz.codes import CodeFits

__all__ = ["explain_trial", "run_protocol", "trial_pr_curves"]


F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]


@dataclass
class _Accumulator:
    """One method's per-block results in a trial, joined at the end."""

    aps: list[F64] = field(default_factory=list)
    hits: dict[int, list[F64]] = field(default_factory=lambda: {k: [] for k in RECALL_KS})
    metric_hits: dict[int, list[F64]] = field(default_factory=lambda: {k: [] for k in METRIC_KS})
    tops: list[TopMatches] = field(default_factory=list)
    top_rows: list[I64] = field(default_factory=list)
    top_dist: list[F64] = field(default_factory=list)

    def add_block(self, trial: Trial, dist: npt.NDArray[Any], block: slice, keep: int) -> None:
        rel = trial.q_cls[block][:, None] == trial.db_cls[None, :]
        order = sort_order(dist)  # one sort of the block for both relevance matrices
        ap, rec = metrics_for_block(dist, rel, RECALL_KS, order)
        self.aps.append(ap)
        for k in RECALL_KS:
            self.hits[k].append(rec[k])
        positive = trial.positives(block)
        _, metric_rec = metrics_for_block(dist, positive, METRIC_KS, order)
        for k in METRIC_KS:
            self.metric_hits[k].append(metric_rec[k])
        self.tops.append(top_matches(dist, positive, trial.xy("q")[block], trial.xy("db")))
        if keep:
            order = np.argsort(dist, axis=1, kind="stable")[:, :keep]
            self.top_rows.append(trial.db_idx[order])
            self.top_dist.append(np.take_along_axis(dist, order, axis=1).astype(np.float64))

    def metric(self) -> MetricTrialMetrics:
        return MetricTrialMetrics.from_blocks(self.metric_hits, self.tops)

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


def _scan_method(trial: Trial, spec: MethodSpec | None, config: ProtocolConfig, keep: int) -> _Accumulator:
    """Every block of the trial's queries through one method (``None``: chance, all tied)."""
    n_q = trial.q_idx.size
    acc = _Accumulator()
    for start in range(0, n_q, config.query_block):
        block = slice(start, min(start + config.query_block, n_q))
        if spec is None:  # a random ranking: one tie group, so every figure is its chance level
            dist: npt.NDArray[Any] = np.zeros((block.stop - block.start, trial.db_idx.size), np.int64)
        else:
            dist = trial.distances(spec, block)
        acc.add_block(trial, dist, block, keep)
    return acc


def _chance_metrics(trial: Trial, config: ProtocolConfig, chance: float) -> MethodTrialMetrics:
    n_q, n_db = trial.q_idx.size, trial.db_idx.size
    num_rel = (trial.q_cls[:, None] == trial.db_cls[None, :]).sum(axis=1)
    r1 = chance_recall_at_k(num_rel, np.full(n_q, n_db), 1)
    r5 = chance_recall_at_k(num_rel, np.full(n_q, n_db), 5)
    return MethodTrialMetrics(
        chance, chance, float(r1.mean()), float(r5.mean()), _chance_metric(trial, config)
    )


def _chance_metric(trial: Trial, config: ProtocolConfig) -> MetricTrialMetrics:
    """The metric-space figures of a random ranking, in closed form: its top match is any database
    frame with equal probability, so its errors are all query-frame distances equally weighted."""
    n_q, n_db = trial.q_idx.size, trial.db_idx.size
    num_pos = np.zeros(n_q, dtype=np.int64)
    squared: list[F64] = []
    for start in range(0, n_q, config.query_block):
        block = slice(start, min(start + config.query_block, n_q))
        num_pos[block] = trial.positives(block).sum(axis=1)
        q = trial.xy("q")[block]
        d = trial.xy("db")
        squared.append(squared_distances(q[:, 0], q[:, 1], d[:, 0], d[:, 1]).ravel())
    keep = num_pos > 0
    total = np.full(n_q, n_db)
    recall = {
        k: float(chance_recall_at_k(num_pos, total, k)[keep].mean()) if keep.any() else float("nan")
        for k in METRIC_KS
    }
    every = np.concatenate(squared) if squared else np.zeros(0)
    median, p90 = _equal_weight_quantiles(every, (0.5, 0.9))
    # one tie group per query at the same "distance": a single threshold accepts every query
    top = TopMatches(
        distance=np.zeros(n_q),
        p_correct=num_pos / max(n_db, 1),
        has_positive=keep,
        errors=np.zeros(0),
        weights=np.zeros(0),
    )
    curve = pr_curve(top)
    return MetricTrialMetrics(recall, median, p90, curve.auc, curve.recall_at_full_precision)


def _equal_weight_quantiles(squared: F64, qs: tuple[float, ...]) -> tuple[float, ...]:
    """Inverse-CDF quantiles of the square roots of ``squared`` (a partial sort, not a full one)."""
    n = squared.size
    if n == 0:
        return tuple(float("nan") for _ in qs)
    at = [max(math.ceil(q * n) - 1, 0) for q in qs]
    part = np.partition(squared, at)
    return tuple(float(np.sqrt(part[i])) for i in at)


def _score_trial(
    trial: Trial, config: ProtocolConfig, keep: int
) -> tuple[dict[str, MethodTrialMetrics], dict[str, Rankings] | None]:
    n_db = trial.db_idx.size
    n_q = trial.q_idx.size
    num_rel = (trial.q_cls[:, None] == trial.db_cls[None, :]).sum(axis=1) if n_q else np.zeros(0, np.int64)
    chance_mean = float(np.mean(chance_average_precision(num_rel, np.full(n_q, n_db))))
    out: dict[str, MethodTrialMetrics] = {}
    rankings: dict[str, Rankings] = {}
    # without a context-aware ranker, brs == brs-pointwise etc.: identical distances, scored once
    done: dict[tuple[Any, ...], tuple[MethodTrialMetrics, Rankings | None]] = {}
    for method in config.methods:
        spec = method_spec(method)
        if not spec.ranked:
            out[method] = _chance_metrics(trial, config, chance_mean)
            continue
        key = (trial.resolved(spec.family), spec.kind, spec.code)
        if key not in done:
            acc = _scan_method(trial, spec, config, keep)
            done[key] = (acc.metrics(chance_mean), acc.rankings(trial) if keep else None)
        out[method], ranked = done[key]
        if ranked is not None:
            rankings[method] = ranked
    return out, (rankings if keep else None)


def _run_trial(
    database: DescriptorSet,
    queries: DescriptorSet,
    sample: TrialSample,
    config: ProtocolConfig,
    context_strengths: ContextStrengths | None,
    features: FeatureCache | None,
    keep_rankings: int = 0,
    codes: CodeBook | None = None,
) -> tuple[TrialResult, dict[str, int]]:
    trial = Trial(database, queries, sample, config, context_strengths, features, codes)
    metrics, rankings = _score_trial(trial, config, keep_rankings)
    result = TrialResult(
        sample=sample,
        n_database=int(trial.db_idx.size),
        n_queries=int(trial.q_idx.size),
        metrics=metrics,
        prototype_utimes=tuple(int(u) for u in np.asarray(database.utime)[trial.protos]),
        n_metric_queries=trial.metric_queries(),
        rankings=rankings,
    )
    return result, {m: trial.bytes_per_descriptor(m) for m in config.methods}


def _run_threaded(
    n_workers: int,
    samples: list[TrialSample],
    run_one: Callable[[TrialSample], tuple[TrialResult, dict[str, int]]],
    progress: Progress | None,
) -> list[tuple[TrialResult, dict[str, int]]]:
    with ThreadPoolExecutor(max_workers=n_workers, thread_name_prefix="relattr-trial") as pool:
        futures = [pool.submit(run_one, sample) for sample in samples]
        try:
            for done, future in enumerate(as_completed(futures), start=1):
                future.result()  # re-raises a trial's error here, at once
                if progress is not None:
                    progress(done, len(samples))
        except BaseException:
            for f in futures:
                f.cancel()
            raise
        return [future.result() for future in futures]


def _check_saved_matches(
    samples: Sequence[TrialSample], queries: DescriptorSet, config: ProtocolConfig, rankings: int
) -> None:
    """ConfigError, before any trial runs, when the rankings to keep exceed :data:`MAX_SAVED_MATCHES`."""
    if not rankings:
        return
    qc = np.asarray(queries.classes)
    per_trial = [int(np.isin(qc, s.cells).sum()) for s in samples]
    matches = sum(per_trial) * len(config.methods) * rankings
    if matches > MAX_SAVED_MATCHES:
        raise ConfigError(
            f"would keep {matches:,} matches ({len(samples)} trials x {len(config.methods)} methods x "
            f"their queries x {rankings}), about {matches * 40 / 1e6:,.0f} MB of JSON; at most "
            f"{MAX_SAVED_MATCHES:,} are kept: lower --trials or name fewer --methods",
            option="save_rankings",
        )


def run_protocol(
    database: DescriptorSet,
    queries: DescriptorSet,
    config: ProtocolConfig,
    context_strengths: ContextStrengths | None = None,
    progress: Progress | None = None,
    workers: int | None = None,
    rankings: int = 0,
    code_fits: CodeFits | None = None,
) -> LocalizationResults:
    """Run ``config.trials`` trials of every method in ``config.methods`` on the same samples.

    Trials are independent and are scored on ``workers`` threads (default: one per core; the
    heavy work releases the GIL). The samples are drawn up front from the seed and the results
    are kept in trial order, so they do not depend on ``workers``. ``context_strengths`` is then
    called from several threads at once. ``progress(done, total)`` is called, from the calling
    thread, after each trial. ``rankings > 0`` keeps, for every trial, method and query, the first
    ``rankings`` database frames (ties broken by database row) with their distances.
    ``code_fits`` are the model file's codes fit on OSR (for the ``*-osr`` methods); the
    ``*-map`` codes are fit here, once, on the database session (the results keep them as
    ``codebook``; pass it as ``code_fits`` to :func:`explain_trial` to reuse them).
    """
    wanted = resolve_workers(workers)
    if not 0 <= rankings <= MAX_TOP_K:
        raise ConfigError(f"must be in 0..{MAX_TOP_K}, got {rankings}", option="rankings")
    check_inputs(database, queries, config.methods)
    samples = sample_trials(database, queries, config)
    _check_saved_matches(samples, queries, config, rankings)
    features = FeatureCache.build(database, queries, config.methods)
    codes = CodeBook(database, queries, config.prototypes, config.seed, code_fits, config.methods)
    codes.check()

    def run_one(sample: TrialSample) -> tuple[TrialResult, dict[str, int]]:
        return _run_trial(database, queries, sample, config, context_strengths, features, rankings, codes)

    n_workers = min(wanted, len(samples))
    if n_workers == 1:
        scored = []
        for sample in samples:
            scored.append(run_one(sample))
            if progress is not None:
                progress(len(scored), len(samples))
    else:
        scored = _run_threaded(n_workers, samples, run_one, progress)
    trials = tuple(result for result, _ in scored)
    dc = np.asarray(database.classes)
    qc = np.asarray(queries.classes)
    return LocalizationResults(
        config=config,
        trials=trials,
        summary=summarize(config.methods, trials, scored[-1][1]),
        dropped_database=int((dc < 0).sum()),
        dropped_queries=int((qc < 0).sum()),
        eligible_cells=tuple(int(c) for c in eligible_cells(database, queries)),
        context_aware=context_strengths is not None,
        codes=codes.describe(),
        codebook=codes,
    )


def _codebook(
    fits: CodeFits | CodeBook | None, database: DescriptorSet, queries: DescriptorSet, config: ProtocolConfig
) -> CodeBook:
    """A run's code book (``LocalizationResults.codebook``, so that its fits are reused) or a new one."""
    if isinstance(fits, CodeBook):
        return fits
    return CodeBook(database, queries, config.prototypes, config.seed, fits, config.methods)


def trial_pr_curves(
    database: DescriptorSet,
    queries: DescriptorSet,
    config: ProtocolConfig,
    trial_index: int,
    context_strengths: ContextStrengths | None = None,
    code_fits: CodeFits | CodeBook | None = None,
) -> dict[str, PrCurve]:
    """The top-1 precision-recall curve of each ranked method of ``config`` in one trial (the
    curves whose areas are the trial's ``auc_pr``; see :mod:`relattr_viz.localization.metric_space`)."""
    check_trial_index(trial_index, config.trials)
    check_inputs(database, queries, config.methods)
    sample = sample_trials(database, queries, config, count=trial_index + 1)[trial_index]
    codes = _codebook(code_fits, database, queries, config)
    trial = Trial(database, queries, sample, config, context_strengths, codes=codes)
    curves: dict[str, PrCurve] = {}
    for method in config.methods:
        spec = method_spec(method)
        if spec.ranked:
            curves[method] = pr_curve(TopMatches.concatenate(_scan_method(trial, spec, config, 0).tops))
    return curves


def _rows_distances(trial: Trial, spec: MethodSpec, rows: I64) -> npt.NDArray[Any]:
    """``(len(rows), n_db)`` distances of the given query positions: one scan when they are
    consecutive (the usual case), else one per position."""
    if rows.size and np.all(np.diff(rows) == 1):
        return np.asarray(trial.distances(spec, slice(int(rows[0]), int(rows[-1]) + 1)))
    return np.concatenate([np.asarray(trial.distances(spec, slice(int(p), int(p) + 1))) for p in rows])


def _query_details(
    trial: Trial, spec: MethodSpec, positions: list[int], k: int, q_ranks: npt.NDArray[np.uint8]
) -> list[QueryDetail]:
    """The detail of each query position, scored a block of queries at a time."""
    n_q = trial.q_idx.size
    for pos in positions:
        if not 0 <= pos < n_q:
            raise ConfigError(f"query position {pos} is not in 0..{n_q - 1}")
    out: list[QueryDetail] = []
    step = trial.config.query_block
    for start in range(0, len(positions), step):
        chunk = np.asarray(positions[start : start + step], dtype=np.int64)
        dist = _rows_distances(trial, spec, chunk)
        rel = trial.q_cls[chunk][:, None] == trial.db_cls[None, :]
        ap, _ = metrics_for_block(dist, rel, ())
        order = np.argsort(dist, axis=1, kind="stable")[:, :k]
        for i, pos in enumerate(chunk):
            o = order[i]
            out.append(
                QueryDetail(
                    query_index=int(trial.q_idx[pos]),
                    query_class=int(trial.q_cls[pos]),
                    top_indices=trial.db_idx[o].astype(np.int64),
                    top_distances=dist[i, o].astype(np.float64),
                    top_correct=rel[i, o],
                    average_precision=float(ap[i]),
                    rank_matrix=q_ranks[pos].copy(),
                )
            )
    return out


def explain_trial(
    database: DescriptorSet,
    queries: DescriptorSet,
    config: ProtocolConfig,
    trial_index: int,
    method: str,
    k: int | None = None,
    context_strengths: ContextStrengths | None = None,
    query_subset: Sequence[int] | None = None,
    code_fits: CodeFits | CodeBook | None = None,
) -> TrialDetail:
    """Per-query detail of one trial for one method (for the visualisation stage).

    The shown top-``k`` (default ``config.top_k``) list breaks ties by database row (stable
    sort); the AP is the tie-aware one. The rank matrix is the method's own (relative or
    absolute); ``nn-feature`` shows the relative-attribute one. ``query_subset`` restricts the
    output to those positions among the trial's queries.
    """
    spec = check_ranked(method, "explain")
    check_trial_index(trial_index, config.trials)
    kk = config.top_k if k is None else k
    if kk < 1:
        raise ConfigError(f"k must be >= 1, got {kk}")
    check_inputs(database, queries, (method,))
    sample = sample_trials(database, queries, config, count=trial_index + 1)[trial_index]
    codes = _codebook(code_fits, database, queries, config)
    trial = Trial(database, queries, sample, config, context_strengths, codes=codes)
    rank_family = Family.RELATIVE if spec.family is Family.FEATURE else spec.family
    q_ranks = trial.ranks(rank_family, "q")
    positions = range(trial.q_idx.size) if query_subset is None else list(query_subset)
    return TrialDetail(
        trial_index=trial_index,
        method=method,
        cells=sample.cells,
        prototypes=sample.prototypes,
        queries=tuple(_query_details(trial, spec, list(positions), kk, q_ranks)),
    )
