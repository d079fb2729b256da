"""Running the protocol: every trial, every method, on worker threads (one trial explained is
:mod:`.explain`, one method's scan of a trial :mod:`.scan`)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from relattr_viz.errors import ConfigError, option_flag
from relattr_viz.limits import MAX_SAVED_MATCHES, MAX_TOP_K, resolve_workers
from relattr_viz.localization.codebook import CodeBook, default_methods
from relattr_viz.localization.config import METRIC_KS, ProtocolConfig
from relattr_viz.localization.inputs import ContextStrengths, DescriptorSet, check_inputs
from relattr_viz.localization.methods import method_spec
from relattr_viz.localization.metric_space import TopMatches, pr_curve, squared_distances
from relattr_viz.localization.metrics import chance_average_precision, chance_recall_at_k
from relattr_viz.localization.results import (
    LocalizationResults,
    MethodTrialMetrics,
    MetricTrialMetrics,
    Rankings,
    TrialResult,
    summarize,
)
from relattr_viz.localization.sampling import TrialSample, eligible_cells, sample_trials
from relattr_viz.localization.scan import scan_method
from relattr_viz.localization.trial import FeatureCache, Trial
from relattr_viz.progress import Progress

if TYPE_CHECKING:
    from relattr_viz.codes import CodeFits

__all__ = ["run_protocol"]

F64 = npt.NDArray[np.float64]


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
    every = np.concatenate(squared) if squared and trial.metric_positions else np.zeros(0)
    median, p90 = _equal_weight_quantiles(every, (0.5, 0.9))  # NaN without real positions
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
        key = (trial.resolved(spec.family), spec.kind, spec.code, spec.source)
        if key not in done:
            acc = scan_method(trial, spec, config, keep)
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


def _run_all(
    n_workers: int,
    samples: list[TrialSample],
    run_one: Callable[[TrialSample], tuple[TrialResult, dict[str, int]]],
    progress: Progress | None,
) -> list[tuple[TrialResult, dict[str, int]]]:
    if n_workers > 1:
        return _run_threaded(n_workers, samples, run_one, progress)
    scored = []
    for sample in samples:
        scored.append(run_one(sample))
        if progress is not None:
            progress(len(scored), len(samples))
    return scored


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
            f"{MAX_SAVED_MATCHES:,} are kept: lower {option_flag('trials')} or name fewer "
            f"{option_flag('methods')}",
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
    codebook: CodeBook | None = None,
    session_fits: CodeFits | None = None,
) -> LocalizationResults:
    """Run ``config.trials`` trials of every method in ``config.methods`` on the same samples.

    Trials are independent and are scored on ``workers`` threads (default: one per core; the
    heavy work releases the GIL). The samples are drawn up front from the seed and the results
    are kept in trial order, so they do not depend on ``workers``. ``context_strengths`` is then
    called from several threads at once. ``progress(done, total)`` is called, from the calling
    thread, after each trial. ``rankings > 0`` keeps, for every trial, method and query, the first
    ``rankings`` database frames (ties broken by database row) with their distances.
    ``code_fits`` are the model file's codes fit on OSR (for the ``*-osr`` methods; the default
    methods leave out those it lacks, ``left_out`` in the results); the
    ``*-map`` codes are fit here, once, on the database session (the results keep them as
    ``codebook``; pass it as ``code_fits`` to :func:`explain_trial` to reuse them). ``codebook``
    is one made already for these sessions, N and seed (its codes fit beforehand, e.g. to meter them).
    ``session_fits`` are codes fit on another session (for the ``*-session`` methods).
    """
    wanted = resolve_workers(workers)
    if not 0 <= rankings <= MAX_TOP_K:
        raise ConfigError(f"must be in 0..{MAX_TOP_K}, got {rankings}", option="rankings")
    config, left_out = default_methods(config, code_fits, int(np.asarray(database.scores).shape[1]))
    check_inputs(database, queries, config.methods)
    samples = sample_trials(database, queries, config)
    _check_saved_matches(samples, queries, config, rankings)
    features = FeatureCache.build(database, queries, config.methods)
    codes = codebook or CodeBook(
        database, queries, config.prototypes, config.seed, code_fits, config.methods, session=session_fits
    )
    codes.check()

    def run_one(sample: TrialSample) -> tuple[TrialResult, dict[str, int]]:
        return _run_trial(database, queries, sample, config, context_strengths, features, rankings, codes)

    scored = _run_all(min(wanted, len(samples)), samples, run_one, progress)
    trials = tuple(result for result, _ in scored)
    return LocalizationResults(
        config=config,
        trials=trials,
        summary=summarize(config.methods, trials, scored[-1][1]),
        dropped_database=int((np.asarray(database.classes) < 0).sum()),
        dropped_queries=int((np.asarray(queries.classes) < 0).sum()),
        eligible_cells=tuple(int(c) for c in eligible_cells(database, queries)),
        context_aware=context_strengths is not None,
        codes=codes.describe(),
        codebook=codes,
        left_out=left_out,
    )
