"""Static charts drawn in 2-D views (so they stay visible on any timeline): the per-trial mAP of
every method, and the precision-recall curve of every method when the run has one.

Chart coordinates: x in [0, 100] across the chart, y = -100 * value (screen y points down); a
legend to the right of the chart (best method on top) so that no label covers a line.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
import rerun as rr

from relattr_viz.errors import ConfigError
from relattr_viz.localization import LocalizationResults
from relattr_viz.viz import paths
from relattr_viz.viz.compare import PrCurves
from relattr_viz.viz.static import method_colors

__all__ = ["CHART_BOUNDS", "log_chart_axes", "log_pr_curves", "log_trial_maps"]

#: ``(x_range, y_range)`` of a chart, its axis labels and its legend
CHART_BOUNDS = ((-16.0, 190.0), (-114.0, 11.0))
_HALF_TICK = np.array([2.0, 0.0], dtype=np.float32)


def log_chart_axes(
    rec: rr.RecordingStream, entity: str, ticks: Sequence[Sequence[float]], labels: Sequence[str]
) -> None:
    """A chart's frame (x 0..100, y 0..-100), its three grid lines, and ``labels`` at ``ticks``
    (the one way every chart of a recording draws its axes)."""
    frame = np.array([[0, 0], [100, 0], [100, -100], [0, -100], [0, 0]], dtype=np.float32)
    rec.log(
        f"{entity}/axes",
        rr.LineStrips2D(
            [frame, *[np.array([[0, -y], [100, -y]], dtype=np.float32) for y in (25, 50, 75)]],
            colors=[(150, 150, 150, 255)] + [(70, 70, 70, 255)] * 3,
            radii=-0.5,
        ),
        rr.Points2D(
            np.array(ticks, dtype=np.float32),
            radii=0.0,
            colors=(200, 200, 200, 255),
            show_labels=True,
            labels=list(labels),
        ),
        static=True,
    )


def _log_axes(rec: rr.RecordingStream, entity: str, y_name: str, x_labels: tuple[str, str, str]) -> None:
    """``0 .. 1`` up the left side under ``y_name``, and ``x_labels`` (left end, name, right end)
    along the bottom: no two labels share a place."""
    ticks = [[-6, 0], [-6, -25], [-6, -50], [-6, -75], [-6, -100], [12, -106], [0, 4], [50, 4], [100, 4]]
    log_chart_axes(rec, entity, ticks, ["0", "0.25", "0.5", "0.75", "1", y_name, *x_labels])


def _log_legend(
    rec: rr.RecordingStream,
    entity: str,
    entries: Sequence[tuple[str, str]],
    colors: dict[str, tuple[int, int, int]],
) -> None:
    """``entries`` (method, label) top to bottom at the chart's right, each in its method's colour."""
    step = 100.0 / max(len(entries) - 1, 1)
    for j, (m, text) in enumerate(entries):
        rec.log(
            f"{entity}/legend/{m}",
            rr.Points2D(
                [[140.0, -100.0 + j * step]], colors=colors[m], radii=-4.0, labels=[text], show_labels=True
            ),
            static=True,
        )


def _line(
    rec: rr.RecordingStream, entity: str, pts: npt.NDArray[np.float32], color: tuple[int, int, int]
) -> None:
    strip = pts if pts.shape[0] > 1 else np.vstack([pts - _HALF_TICK, pts + _HALF_TICK])
    rec.log(
        entity,
        rr.LineStrips2D([strip], colors=color, radii=-1.0),
        rr.Points2D(pts, colors=color, radii=-2.0),
        static=True,
    )


def log_trial_maps(rec: rr.RecordingStream, results: LocalizationResults) -> None:
    """Per-trial mAP of every method: a series on the ``trial`` timeline and a static chart.

    Rerun's plots follow the active timeline, so the static chart (x = trial, y = mAP, in a 2-D
    view) keeps the comparison visible while the user scrubs the ``query`` timeline.
    """
    from relattr_viz.localization import twins

    shown = twins.unfolded(results.config.methods, results.context_aware)  # one line per distinct method
    methods = [m for m in shown if all(m in t.metrics for t in results.trials)]
    colors = method_colors(methods)
    idx = np.array([t.index for t in results.trials], dtype=np.int64)
    n = idx.size
    cx = (np.arange(n, dtype=np.float64) * (100.0 / (n - 1))) if n > 1 else np.array([50.0])
    means: dict[str, float] = {}
    for m in methods:
        values = np.array([t.metrics[m].map for t in results.trials], dtype=np.float64)
        means[m] = float(values.mean()) if n else 0.0
        entity = f"{paths.TRIAL_MAP}/{m}"
        rec.log(entity, rr.SeriesLines(colors=colors[m], names=m, widths=2.0), static=True)
        rec.send_columns(
            entity,
            indexes=[rr.TimeColumn(paths.TRIAL_TIMELINE, sequence=idx)],
            columns=rr.Scalars.columns(scalars=values),
        )
        _line(
            rec,
            f"{paths.TRIAL_CHART}/{m}",
            np.stack([cx, -100.0 * values], axis=1).astype(np.float32),
            colors[m],
        )
    order = sorted(methods, key=lambda m: -means[m])
    _log_legend(rec, paths.TRIAL_CHART, [(m, f"{m} {means[m]:.3f}") for m in order], colors)
    _log_axes(rec, paths.TRIAL_CHART, "mAP", ("0", "trial", str(int(idx[-1]) if n else 0)))


def _check_curve(method: str, recall: npt.ArrayLike, precision: npt.ArrayLike) -> npt.NDArray[np.float32]:
    r = np.asarray(recall, dtype=np.float64)
    p = np.asarray(precision, dtype=np.float64)
    if r.ndim != 1 or r.shape != p.shape or r.size == 0:
        raise ConfigError(
            f"the curve of {method!r} needs recall and precision of one equal length, got "
            f"{r.shape} and {p.shape}",
            option="pr_curves",
        )
    if (
        not (np.all(np.isfinite(r)) and np.all(np.isfinite(p)))
        or r.min() < 0
        or r.max() > 1
        or p.min() < 0
        or p.max() > 1
    ):
        raise ConfigError(f"the curve of {method!r} has values outside 0..1", option="pr_curves")
    return np.stack([100.0 * r, -100.0 * p], axis=1).astype(np.float32)


def log_pr_curves(
    rec: rr.RecordingStream, curves: PrCurves, methods_order: Sequence[str] | None = None
) -> None:
    """One precision-over-recall line per method (``curves[method] = (recall, precision)``) in
    the ``PR curve`` chart, coloured like the method's other series.

    ``methods_order`` (default: the curves' order) fixes the colours, as in the run's config.
    Raises :class:`ConfigError` (option ``pr_curves``) for arrays of unequal length or outside 0..1.
    """
    points = {m: _check_curve(m, r, p) for m, (r, p) in curves.items()}
    order = [m for m in (methods_order or ()) if m in points] + [
        m for m in points if m not in (methods_order or ())
    ]
    colors = method_colors(order)
    for m in order:
        _line(rec, f"{paths.PR_CURVE}/{m}", points[m], colors[m])
    _log_legend(rec, paths.PR_CURVE, [(m, m) for m in order], colors)
    _log_axes(rec, paths.PR_CURVE, "precision", ("0", "recall", "1"))
