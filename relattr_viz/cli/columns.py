"""The metric-space columns that the results tables share: the class protocol's metric-space table
(:mod:`.table`) shows them all, the whole-database table (:mod:`.wholedb_table`) all but R@1."""

from __future__ import annotations

__all__ = ["METRIC_COLUMNS"]

#: the metric-space summary keys of a method, with their column headers and formats
METRIC_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("metric_recall_at_1", "R@1", "{:.3f}"),
    ("metric_recall_at_5", "R@5", "{:.3f}"),
    ("metric_recall_at_10", "R@10", "{:.3f}"),
    ("metric_recall_at_20", "R@20", "{:.3f}"),
    ("error_median_m", "med m", "{:.1f}"),
    ("error_p90_m", "p90 m", "{:.1f}"),
    ("auc_pr", "AUC-PR", "{:.3f}"),
    ("recall_at_100_precision", "R@100%P", "{:.3f}"),
)
