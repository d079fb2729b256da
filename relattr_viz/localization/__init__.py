"""The paper's localization protocol on arrays: sampled trials, every method, tie-aware metrics.

One trial (``docs/method.md``, "Evaluation protocol"): sample ``classes`` cells among those that
hold at least one database and one query image; draw ``prototypes`` prototype images from the
sampled cells' database images; the database is every database image in those cells, the queries
every query image in them; relevant = same cell. Each method ranks the database for each query;
the trial's score is the mean tie-aware AP over its queries (see :mod:`relattr_viz.localization.metrics`).

Modules, in the order data flows: :mod:`.methods` (the method table), :mod:`.config`,
:mod:`.inputs` (descriptor sets), :mod:`.sampling`, :mod:`.trial` (one trial's distances),
:mod:`.results`, :mod:`.run` (running), :mod:`.explain` (one trial explained).

Prototypes when ``prototypes != classes``: prototype slot ``i`` belongs to sampled cell
``i mod classes`` (round-robin), and each cell's prototypes are drawn from its database images
without replacement. With fewer prototypes than classes the last cells get none; a cell that
lacks enough distinct database images raises :class:`ConfigError`.

Randomness: one ``numpy.random.Generator(seed)`` draws, trial after trial, the cells
(``choice`` without replacement) and then, cell by cell in sampled order, its prototypes. Every
method is scored on the same trials.

Methods
=========================  ==================================================================  =========
name                       what ranks the database                                              bytes
=========================  ==================================================================  =========
``brs``                    BRS on relative-attribute ranks; strengths from the context-aware   ceil(M/2)
                           ranker when ``context_strengths`` is given, else pointwise scores
``rrs``                    RRS (the paper's equation, on ranks), same strengths as ``brs``     ceil(M(N+1)/2)
``rrs-strength``           RRS double sum on the real-valued strengths, same strengths          4 M N
``brs-pointwise``          BRS with ``S = s(p_i) - s(q)`` from the per-image ``scores``         ceil(M/2)
``rrs-pointwise``          RRS on ranks, pointwise strengths (equals 2 x BRS without ties)      ceil(M(N+1)/2)
``rrs-strength-pointwise`` RRS on pointwise real strengths (= N x L1 of the raw scores)         4 M N
``abs-brs``                BRS machinery on absolute attributes: ``a_k(p_i) - a_k(q)``          ceil(K/2)
``abs-rrs``                RRS machinery on absolute attributes                                 ceil(K(N+1)/2)
``pca-sign-brs-map``       signs of the first 8b principal components of the feature, Hamming  ceil(M/2)
``itq-brs-map``            the same components ITQ-rotated, then signs, Hamming                 ceil(M/2)
``pq-brs-map``             PQ, b sub-quantizers of 8 bits on them, asymmetric L2                ceil(M/2)
``*-rrs-map``              the same three codes at RRS's size                                   ceil(M(N+1)/2)
``*-brs-osr``, ``*-rrs-osr`` the same six codes fit on the OSR training images (model file)    as above
``nn-feature``             nearest neighbour, L2 on the full feature vector (not compressive)   2 D
``nn-feature-int8``        nearest neighbour on the feature at 8 bits a dimension (faiss SQ8)   D
``chance``                 a uniformly random ranking (exact expected values)                   0
=========================  ==================================================================  =========

The equal-bytes codes (:mod:`relattr_viz.codes`, ``<scheme>-<size>-<fit>``) take exactly BRS's or
RRS's bytes (``b``), derived from the run's M and N; ``map`` codes are fit without labels on the
database session's features once per run (seeded by ``seed``), ``osr`` codes come from the model
file (``code_fits``; fit for N = 8 unless ``relattr-viz fit-codes --bytes`` added other sizes).
The default method list (:data:`DEFAULT_METHODS`) is the yardstick: ``brs`` and ``rrs``, each
beside the PQ code of its size fit on OSR (disjoint from the evaluated database) and fit on the
map (the transductive upper reference), then ``nn-feature`` and ``chance``; without the model
file's OSR fits of those sizes the ``-osr`` ones are left out, and said so.
:data:`PAPER_METHODS` (``--methods paper``) is the old default: the paper's methods and the
references without the codes. Ask for all codes with the groups ``codes`` or ``all``.

Context-aware strengths are made relative to the query by subtracting column 0 (the paper's
boundary condition ``q = 0``); a provider that already returns 0 there is unchanged.

The database includes the prototype images themselves (the paper's "every database image in the
cells"); such an item ties with the query column of its own prototype, so even for pointwise
strengths ``rrs-pointwise`` can differ from ``brs-pointwise`` by a hair (RRS = 2 x BRS holds
exactly only without ties).

Real-valued strengths are counted as float32 without the always-zero query column (``M N``
values). Recall@1 and Recall@5 are always reported; ``top_k`` is the default length of the
ranked list that :func:`explain_trial` shows. ``map_std`` is the sample standard deviation
(``ddof = 1``) across trials, 0 for a single trial.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from relattr_viz.localization.config import RECALL_KS, ProtocolConfig, check_trial_index
    from relattr_viz.localization.explain import explain_trial, trial_pr_curves
    from relattr_viz.localization.inputs import ContextStrengths, DescriptorSet
    from relattr_viz.localization.methods import (
        ALL_METHODS,
        CODE_METHODS,
        DEFAULT_METHODS,
        METHODS,
        PAPER_METHODS,
        Family,
        Kind,
        MethodSpec,
        method_spec,
    )
    from relattr_viz.localization.results import (
        LocalizationResults,
        MethodTrialMetrics,
        QueryDetail,
        TrialDetail,
        TrialResult,
    )
    from relattr_viz.localization.run import run_protocol
    from relattr_viz.localization.sampling import TrialSample, sample_trials

#: where each name lives; a name is imported on first use (PEP 562), so that the light modules
#: (``methods``, ``config``) load without the scoring kernels (numba), e.g. for the CLI's defaults
_EXPORTS: dict[str, str] = {
    "ALL_METHODS": "methods",
    "CODE_METHODS": "methods",
    "DEFAULT_METHODS": "methods",
    "ContextStrengths": "inputs",
    "DescriptorSet": "inputs",
    "Family": "methods",
    "Kind": "methods",
    "LocalizationResults": "results",
    "METHODS": "methods",
    "PAPER_METHODS": "methods",
    "MethodSpec": "methods",
    "MethodTrialMetrics": "results",
    "ProtocolConfig": "config",
    "QueryDetail": "results",
    "RECALL_KS": "config",
    "TrialDetail": "results",
    "TrialResult": "results",
    "TrialSample": "sampling",
    "check_trial_index": "config",
    "explain_trial": "explain",
    "method_spec": "methods",
    "run_protocol": "run",
    "sample_trials": "sampling",
    "trial_pr_curves": "explain",
}


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


__all__ = [
    "ALL_METHODS",
    "CODE_METHODS",
    "DEFAULT_METHODS",
    "METHODS",
    "PAPER_METHODS",
    "RECALL_KS",
    "ContextStrengths",
    "DescriptorSet",
    "Family",
    "Kind",
    "LocalizationResults",
    "MethodSpec",
    "MethodTrialMetrics",
    "ProtocolConfig",
    "QueryDetail",
    "TrialDetail",
    "TrialResult",
    "TrialSample",
    "check_trial_index",
    "explain_trial",
    "method_spec",
    "run_protocol",
    "sample_trials",
    "trial_pr_curves",
]
