"""What a recording shows of a run, worked out from the run: each method's picks and why the
top match won (:class:`~relattr_viz.viz.compare.Explanation`), the PR curves and the
whole-database matches.

The record stage (:mod:`relattr_viz.stages.record`) calls the ``run_`` forms on a
:class:`~relattr_viz.runs.localize.LocalizeRun`; :func:`explain` and :func:`pr_curves` take the
descriptor sets themselves (the recording benchmark's entry points).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from relattr_viz.errors import ConfigError
from relattr_viz.localization import (
    ContextStrengths,
    DescriptorSet,
    ProtocolConfig,
    TrialDetail,
    check_trial_index,
    explain_trial,
    sample_trials,
    trial_pr_curves,
    twins,
)
from relattr_viz.localization.methods import Family, Kind, method_spec
from relattr_viz.localization.wholedb import whole_database_matches
from relattr_viz.localization.why import database_rank_matrices, share_kind
from relattr_viz.runs.localize import LocalizeRun
from relattr_viz.viz.compare import Explanation, MatchRanks, MethodPick, PrCurves
from relattr_viz.viz.wholedb import WholeDatabaseView

__all__ = ["explain", "explain_run", "pr_curves", "run_pr_curves", "whole_database_view"]


def _top_k(detail: TrialDetail, k: int) -> TrialDetail:
    """``detail`` with each query's list cut to its first ``k`` matches."""
    cut = tuple(
        replace(
            q, top_indices=q.top_indices[:k], top_distances=q.top_distances[:k], top_correct=q.top_correct[:k]
        )
        for q in detail.queries
    )
    return replace(detail, queries=cut)


def explain_run(
    run: LocalizeRun, trial: int, method: str, pr_curves: PrCurves | None = None
) -> tuple[TrialDetail, Explanation]:
    """The shown method's detail (top-k lists) and what the recording shows beside it.

    Every ranked method of ``run`` is explained over the trial's whole database; only its top
    match and first correct match are kept. The rank matrix's rows are named by the model: its
    attribute names, or its scene categories for the absolute-attribute methods.
    """
    absolute = method_spec(method).family is Family.ABSOLUTE
    names = run.model.scene_categories if absolute else run.model.attribute_names
    return explain(
        run.database.descriptors,
        run.queries.descriptors,
        run.results.config,
        trial,
        method,
        row_names=tuple(str(n) for n in names),
        context=run.model.context_strengths if run.model.has_context else None,
        pr_curves=pr_curves,
        codes=run.results.codebook if run.results.codebook is not None else run.model.code_fits,
    )


def explain(
    database: DescriptorSet,
    queries: DescriptorSet,
    config: ProtocolConfig,
    trial: int,
    method: str,
    *,
    row_names: tuple[str, ...] = (),
    context: ContextStrengths | None = None,
    pr_curves: PrCurves | None = None,
    codes: Any = None,
) -> tuple[TrialDetail, Explanation]:
    """:func:`explain_run` on the descriptor sets themselves (the benchmark's entry point)."""
    check_trial_index(trial, config.trials)
    # one pick per distinct method: a folded -pointwise twin is left out, unless it is the one
    # shown (then its twin is: the same method under the name asked for)
    fold = twins.folded(config.methods, context is not None)
    if method in fold:
        fold = {**{p: t for p, t in fold.items() if p != method}, fold[method]: method}
    n_db = int(
        np.isin(
            database.classes, sample_trials(database, queries, config, count=trial + 1)[trial].cells
        ).sum()
    )
    shown: TrialDetail | None = None
    picks = []
    for m in config.methods:
        spec = method_spec(m)
        # the equal-bytes codes join the comparison only when shown: 13 more tiles would crowd it
        if not spec.ranked or m in fold or (spec.kind is Kind.CODE and m != method):
            continue
        detail = explain_trial(
            database, queries, config, trial, m, k=n_db, context_strengths=context, code_fits=codes
        )
        picks.append(MethodPick.from_detail(detail))
        if m == method:
            shown = _top_k(detail, config.top_k)
    if shown is None:  # not a method of the run: explain_trial says why
        shown = explain_trial(
            database, queries, config, trial, method, context_strengths=context, code_fits=codes
        )
    rows, ranks = database_rank_matrices(database, queries, config, trial, method, context)
    match_ranks = MatchRanks(rows, ranks, share_kind(method))
    labels = {m: twins.label(m, config.methods, context is not None) for m in config.methods}
    return shown, Explanation(tuple(picks), row_names, pr_curves, match_ranks, labels)


def run_pr_curves(run: LocalizeRun, trial: int) -> PrCurves:
    """Each ranked method's top-1 precision-recall curve in trial ``trial`` of ``run``."""
    context = run.model.context_strengths if run.model.has_context else None
    codes = run.results.codebook if run.results.codebook is not None else run.model.code_fits
    return pr_curves(
        run.database.descriptors, run.queries.descriptors, run.results.config, trial, context, codes
    )


def pr_curves(
    database: DescriptorSet,
    queries: DescriptorSet,
    config: ProtocolConfig,
    trial: int,
    context: ContextStrengths | None = None,
    codes: Any = None,
) -> PrCurves:
    """:func:`run_pr_curves` on the descriptor sets themselves: each curve from (recall 0,
    precision 1) as its AUC-PR is measured; none where no query of the trial has a positive, nor
    for a folded ``-pointwise`` twin (:mod:`relattr_viz.localization.twins`)."""
    check_trial_index(trial, config.trials)
    curves = trial_pr_curves(database, queries, config, trial, context, codes)
    fold = twins.folded(config.methods, context is not None)  # a twin's curve is its twin's
    return {
        m: (np.r_[0.0, c.recall], np.r_[1.0, c.precision])
        for m, c in curves.items()
        if c.recall.size and m not in fold
    }


def whole_database_view(run: LocalizeRun, detail: TrialDetail) -> WholeDatabaseView:
    """The shown method's first whole-database matches (first draw) of the shown trial's queries."""
    if run.whole_database is None:
        raise ConfigError("this run was made without the whole-database protocol")
    rows = [q.query_index for q in detail.queries]
    matches = whole_database_matches(
        run.database.descriptors,
        run.queries.descriptors,
        run.results.config,
        detail.method,
        rows,
        run.results.config.top_k,
        draw=0,
        context_strengths=run.model.context_strengths if run.model.has_context else None,
    )
    return WholeDatabaseView(run.whole_database, detail.method, 0, matches)
