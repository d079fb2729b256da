"""The paper's localization protocol: a re-export of :mod:`relattr_viz.localization`, kept so that
``from relattr_viz.localization import ...`` goes on working."""

from __future__ import annotations

from relattr_viz.localization import (
    ALL_METHODS,
    RECALL_KS,
    ContextStrengths,
    DescriptorSet,
    LocalizationResults,
    MethodTrialMetrics,
    ProtocolConfig,
    QueryDetail,
    TrialDetail,
    TrialResult,
    TrialSample,
    explain_trial,
    run_protocol,
    sample_trials,
)

__all__ = [
    "ALL_METHODS",
    "RECALL_KS",
    "ContextStrengths",
    "DescriptorSet",
    "LocalizationResults",
    "MethodTrialMetrics",
    "ProtocolConfig",
    "QueryDetail",
    "TrialDetail",
    "TrialResult",
    "TrialSample",
    "explain_trial",
    "run_protocol",
    "sample_trials",
]
