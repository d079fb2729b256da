"""Why a query matched what it matched: the database's rank matrices of one trial, and each
attribute's share of a BRS or RRS distance (``docs/method.md``, "Two dissimilarities").

BRS sums ``|R[j,1] - R'[j,1]|`` over the attributes ``j`` (the query's own rank column only), RRS
``|R[j,i] - R'[j,i]|`` over every attribute and column: :func:`attribute_shares` is the per-``j``
term of that sum, so the shares add up to the distance itself.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from relattr_viz.errors import ConfigError
from relattr_viz.localization.config import ProtocolConfig, check_trial_index
from relattr_viz.localization.inputs import ContextStrengths, DescriptorSet
from relattr_viz.localization.methods import Family, Kind, check_ranked
from relattr_viz.localization.sampling import sample_trials
from relattr_viz.localization.trial import DB, Trial

__all__ = ["attribute_shares", "database_rank_matrices", "share_kind"]


def database_rank_matrices(
    database: DescriptorSet,
    queries: DescriptorSet,
    config: ProtocolConfig,
    trial_index: int,
    method: str,
    context_strengths: ContextStrengths | None = None,
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.uint8]]:
    """``(rows, ranks)``: the trial's database rows and their ``(n, M, N + 1)`` rank matrices
    against the trial's prototypes, of the family ``method`` ranks (as its queries' in
    :func:`~relattr_viz.localization.explain_trial`)."""
    spec = check_ranked(method, "explain")
    check_trial_index(trial_index, config.trials)
    sample = sample_trials(database, queries, config, count=trial_index + 1)[trial_index]
    trial = Trial(database, queries, sample, config, context_strengths)
    family = Family.RELATIVE if spec.family is Family.FEATURE else spec.family
    return trial.db_idx.astype(np.int64), trial.ranks(family, DB)


def share_kind(method: str) -> Kind:
    """The rank distance whose shares explain ``method``: BRS for the BRS methods, else RRS
    (``rrs-strength`` and ``nn-feature`` rank other values; RRS is their nearest rank reading)."""
    return Kind.BRS if check_ranked(method, "explain").kind is Kind.BRS else Kind.RRS


def attribute_shares(query: npt.ArrayLike, match: npt.ArrayLike, kind: Kind) -> npt.NDArray[np.int64]:
    """Per attribute, its term of the BRS (``kind`` BRS) or RRS distance between two rank
    matrices ``(M, N + 1)``: the shares sum to the distance."""
    q = np.asarray(query, dtype=np.int64)
    m = np.asarray(match, dtype=np.int64)
    if q.shape != m.shape or q.ndim != 2 or q.shape[1] < 1:
        raise ConfigError(f"rank matrices of shapes {q.shape} and {m.shape} cannot be compared")
    if kind is Kind.BRS:
        return np.asarray(np.abs(q[:, 0] - m[:, 0]), dtype=np.int64)
    if kind is Kind.RRS:
        return np.asarray(np.abs(q - m).sum(axis=1), dtype=np.int64)
    raise ConfigError(f"attribute shares are defined for BRS and RRS, not {kind.value}")
