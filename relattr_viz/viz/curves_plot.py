"""The whole-database protocol's two figures of the field, from a run's curves: Recall@N against
N (1..100, log axis) and the top-1 precision-recall curve (interpolated precision at recall
0..1), one line per method, chance dashed. Drawn from the results file's ``whole_database.curves``
(:meth:`~relattr_viz.localization.wholedb.WholeDatabaseResults.curves`), so the figure and the
numbers are one; written as PNG and SVG like the frontier's figure
(:func:`~relattr_viz.viz.frontier_plot.save_figure`)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from relattr_viz.viz.frontier_plot import SERIES_COLOURS, pyplot, save_figure

__all__ = ["write_curves_figure"]


def _ys(values: list[float | None], key: str) -> list[float]:
    """The values to draw: None (NaN in the file) as a gap; a PR curve stops at its largest
    recall (the file's 0 precision above it is the convention, not a point of the curve)."""
    ys = [float("nan") if v is None else float(v) for v in values]
    if key == "precision":
        last = max((i for i, v in enumerate(ys) if v > 0), default=-1)
        ys = ys[: last + 1] + [float("nan")] * (len(ys) - last - 1)
    return ys


def _lines(
    ax: Any, xs: list[float], methods: Mapping[str, Mapping[str, list[float | None]]], key: str
) -> None:
    for i, (name, c) in enumerate(m for m in methods.items() if m[0] != "chance"):
        ax.plot(
            xs, _ys(c[key], key), color=SERIES_COLOURS[i % len(SERIES_COLOURS)], linewidth=1.2, label=name
        )
    if "chance" in methods:
        ys = _ys(methods["chance"][key], key)
        ax.plot(xs, ys, color="#777777", linestyle="--", linewidth=1.0, label="chance")


def write_curves_figure(stem: Path, curves: Mapping[str, Any], title: str, force: bool = False) -> list[Path]:
    """Draw ``curves`` (the results file's ``whole_database.curves``) and write ``stem`` +
    ``.png`` and ``.svg``; returns the files written."""
    plt = pyplot()
    methods: Mapping[str, Mapping[str, list[float | None]]] = curves["methods"]
    fig, (rec, pr) = plt.subplots(1, 2, figsize=(12.0, 4.4))
    _lines(rec, [float(n) for n in curves["recall_n"]], methods, "recall_at_n")
    rec.set_xscale("log", base=10)
    rec.set_xlabel("N (log scale)")
    rec.set_ylabel("Recall@N (whole database)")
    rec.set_title("Recall@N", fontsize=9)
    _lines(pr, [float(r) for r in curves["recall_levels"]], methods, "precision")
    pr.set_xlabel("recall (top-1 matches accepted by distance)")
    pr.set_ylabel("precision (interpolated)")
    pr.set_title("precision-recall", fontsize=9)
    for ax in (rec, pr):
        ax.grid(True, which="both", linewidth=0.3, alpha=0.6)
        ax.set_ylim(0.0, 1.02)
    handles, labels = rec.get_legend_handles_labels()
    fig.legend(handles, labels, loc="center right", fontsize=7, frameon=False)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0.0, 0.0, 1.0 - 2.0 / 12.0, 0.95))
    return save_figure(plt, fig, stem, force)
