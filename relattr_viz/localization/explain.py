"""One trial explained: each ranked method's top-1 precision-recall curve, and one method's
per-query detail (its first matches, their distances and relevance, the query's AP and rank
matrix) for the visualisation stage. Trials are drawn as :func:`~relattr_viz.localization.run.run_protocol`
draws them, so trial ``i`` here is trial ``i`` of the run."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from relattr_viz.errors import ConfigError
from relattr_viz.localization.codebook import CodeBook
from relattr_viz.localization.config import ProtocolConfig, check_trial_index
from relattr_viz.localization.inputs import ContextStrengths, DescriptorSet, check_inputs
from relattr_viz.localization.methods import Family, MethodSpec, check_ranked, method_spec
from relattr_viz.localization.metric_space import PrCurve, TopMatches, pr_curve
from relattr_viz.localization.metrics import metrics_for_block
from relattr_viz.localization.results import QueryDetail, TrialDetail
from relattr_viz.localization.sampling import sample_trials
from relattr_viz.localization.scan import scan_method
from relattr_viz.localization.trial import Trial

if TYPE_CHECKING:
    from relattr_viz.codes import CodeFits

__all__ = ["explain_trial", "trial_pr_curves"]

I64 = npt.NDArray[np.int64]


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
            curves[method] = pr_curve(TopMatches.concatenate(scan_method(trial, spec, config, 0).tops))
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
