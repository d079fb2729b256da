"""The recording's view of the whole-database (VPR) protocol.

::

    /whole_database/recall          per-method R@1/5/10/20 bars (mean over draws; a whisker
                                    of +- std on R@1), a legend and axes                  static
    /whole_database/map/database    every database frame ranked, grey                     static
    /whole_database/map/radius      a circle of the positive radius around the query      per query
                                    (none where positives are by place: made-up positions)
    /whole_database/map/query       the current query                                     per query
    /whole_database/map/matches     lines to its first k matches in the whole database
                                    (green: a positive, red: not)                         per query
    /whole_database/map/match_points the matches' positions, labelled by rank             per query
    /whole_database/info            markdown: the whole-database table and the query's
                                    matches                                               per query

The matches are those of the shown method on the first draw of prototypes (the draws of
:func:`~relattr_viz.localization.wholedb.run_whole_database`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
import rerun as rr

from relattr_viz.errors import ConfigError
from relattr_viz.localization.config import METRIC_KS
from relattr_viz.localization.wholedb import WholeDatabaseMatches, WholeDatabaseResults
from relattr_viz.positive_kinds import describe_positives
from relattr_viz.viz import paths
from relattr_viz.viz.charts import log_chart_axes
from relattr_viz.viz.columns import GREEN, RED, BatchTimes
from relattr_viz.viz.session import SessionView
from relattr_viz.viz.static import method_colors

if TYPE_CHECKING:
    import rerun.blueprint as rrb

__all__ = [
    "INFO",
    "MAP",
    "RECALL",
    "RECALL_BOUNDS",
    "WholeDatabaseView",
    "log_whole_database_queries",
    "log_whole_database_static",
]

ROOT = "whole_database"
RECALL = f"{ROOT}/recall"
MAP = f"{ROOT}/map"
INFO = f"{ROOT}/info"
#: ``(x_range, y_range)`` of the bar chart, its legend and axis labels
RECALL_BOUNDS = ((-16.0, 215.0), (-114.0, 12.0))
_GREY = np.array([120, 120, 120, 255], dtype=np.uint8)
_QUERY = np.array([255, 230, 40, 255], dtype=np.uint8)


@dataclass(frozen=True)
class WholeDatabaseView:
    """What the recording shows of the whole-database protocol: its results, and the shown
    method's first matches (draw ``draw``) of the shown trial's queries, in their order."""

    results: WholeDatabaseResults
    method: str
    draw: int
    matches: WholeDatabaseMatches

    def __post_init__(self) -> None:
        if self.method not in self.results.config.methods:
            raise ConfigError(f"method {self.method!r} is not in the whole-database results")


def _log_bar_axes(rec: rr.RecordingStream) -> None:
    slot = 100.0 / len(METRIC_KS)
    ticks: list[list[float]] = [[-6, 0], [-6, -25], [-6, -50], [-6, -75], [-6, -100], [10, -106]]
    labels = ["0", "0.25", "0.5", "0.75", "1", "recall"]
    for i, k in enumerate(METRIC_KS):
        ticks.append([slot * (i + 0.5), 5])
        labels.append(f"R@{k}")
    log_chart_axes(rec, RECALL, ticks, labels)


def _log_recall_bars(rec: rr.RecordingStream, results: WholeDatabaseResults) -> None:
    """For each K a group of bars, one per method (the run's order and colours)."""
    summary = results.summary
    methods = list(results.config.methods)
    colors = method_colors(methods)
    slot = 100.0 / len(METRIC_KS)
    width = 0.8 * slot / max(len(methods), 1)
    for j, m in enumerate(methods):
        mean, std = summary[m]["mean"], summary[m]["std"]
        values = np.array([mean[f"metric_recall_at_{k}"] for k in METRIC_KS], dtype=np.float64)
        values = np.nan_to_num(values, nan=0.0)
        left = np.array([slot * i + 0.1 * slot + j * width for i in range(len(METRIC_KS))])
        centre = left + 0.45 * width
        # a bar is a line as wide as the bar (radius in scene units), from 0 up to the value
        bars = [
            np.array([[c, 0.0], [c, -100.0 * v]], dtype=np.float32)
            for c, v in zip(centre, values, strict=True)
        ]
        rec.log(
            f"{RECALL}/bars/{m}",
            rr.LineStrips2D(bars, colors=colors[m], radii=0.4 * width, draw_order=5.0),
            static=True,
        )
        s1 = float(np.nan_to_num(std["metric_recall_at_1"]))
        if s1 > 0:  # the spread over draws of prototypes, on R@1
            cx = centre[0]
            lo, hi = max(values[0] - s1, 0.0), min(values[0] + s1, 1.0)
            rec.log(
                f"{RECALL}/spread/{m}",
                rr.LineStrips2D([[[cx, -100.0 * lo], [cx, -100.0 * hi]]], colors=(235, 235, 235), radii=-1.0),
                static=True,
            )
    order = sorted(methods, key=lambda m: -np.nan_to_num(summary[m]["mean"]["metric_recall_at_1"]))
    step = 100.0 / max(len(order) - 1, 1)
    for j, m in enumerate(order):
        r1 = summary[m]["mean"]["metric_recall_at_1"]
        rec.log(
            f"{RECALL}/legend/{m}",
            rr.Points2D(
                [[160.0, -100.0 + j * step]],
                colors=colors[m],
                radii=-4.0,
                labels=[f"{m} R@1 {r1:.3f}"],
                show_labels=True,
            ),
            static=True,
        )
    _log_bar_axes(rec)


def summary_markdown(results: WholeDatabaseResults) -> str:
    """The whole-database table as markdown (R@K ± std over draws, errors, AUC-PR)."""
    cfg = results.config
    lines = [
        f"**Whole database (VPR protocol)**: each of {results.n_kept} queries ranks all "
        f"{results.n_database} database frames; {_positives_line(results)}. "
        f"{results.n_left_out} queries without one are left out. Prototype methods: mean ± std over "
        f"{results.draws} draws of N = {cfg.prototypes} (seed {cfg.seed}).",
        "",
        "| method | R@1 | R@5 | R@10 | R@20 | med m | AUC-PR |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for m, s in results.summary.items():
        mean, std = s["mean"], s["std"]
        r1 = f"{mean['metric_recall_at_1']:.3f} ± {std['metric_recall_at_1']:.3f}"
        rest = [f"{mean[f'metric_recall_at_{k}']:.3f}" for k in METRIC_KS[1:]]
        med = f"{mean['error_median_m']:.1f}" if results.metric else "n/a"
        lines.append(f"| {m} | {r1} | {' | '.join(rest)} | {med} | {mean['auc_pr']:.3f} |")
    if not results.metric:
        lines += ["", "med m: n/a, the positions are made up; the positives are the dataset's own."]
    return "\n".join(lines)


def _positives_line(results: WholeDatabaseResults) -> str:
    """What a positive is, as the table's text says it."""
    return describe_positives(results.positives, results.config.positive_radius)


def log_whole_database_static(
    rec: rr.RecordingStream, view: WholeDatabaseView, database: SessionView
) -> None:
    """The bars, the ranked database frames on the map."""
    _log_recall_bars(rec, view.results)
    xy = paths.map_xy(database.x_north, database.y_east)
    ok = np.isfinite(xy).all(axis=1)
    rec.log(f"{MAP}/database", rr.Points2D(xy[ok], colors=_GREY, radii=-1.5, draw_order=1.0), static=True)
    rec.log(f"{MAP}/query", rr.Points2D.from_fields(radii=-7.0, colors=_QUERY, draw_order=10.0), static=True)
    rec.log(f"{MAP}/matches", rr.LineStrips2D.from_fields(radii=-1.0, draw_order=8.0), static=True)
    rec.log(
        f"{MAP}/radius", rr.LineStrips2D.from_fields(radii=-1.0, colors=_QUERY, draw_order=7.0), static=True
    )
    rec.log(
        f"{MAP}/match_points",
        rr.Points2D.from_fields(radii=-4.0, show_labels=True, draw_order=9.0),
        static=True,
    )


def _circle(center: npt.NDArray[np.float32], radius: float) -> npt.NDArray[np.float32]:
    t = np.linspace(0.0, 2.0 * np.pi, 49)
    return np.asarray(center[None, :] + radius * np.stack([np.cos(t), np.sin(t)], axis=1), dtype=np.float32)


def _query_markdown(
    view: WholeDatabaseView, i: int, database: SessionView, metres: npt.NDArray[np.float64]
) -> str:
    mt = view.matches
    lines = [
        f"**{view.method}**, draw {view.draw}: the query's first {mt.top_rows.shape[1]} matches in the "
        "whole database",
        "",
        "| rank | database row | descriptor distance | metres away | within radius |",
        "|---:|---:|---:|---:|:---:|",
    ]
    for r in range(mt.top_rows.shape[1]):
        ok = "yes" if mt.top_positive[i, r] else "no"
        lines.append(
            f"| {r + 1} | {int(mt.top_rows[i, r])} | {mt.top_distances[i, r]:.3g} | {metres[r]:.1f} | {ok} |"
        )
    return "\n".join(lines) + "\n\n" + summary_markdown(view.results)


def log_whole_database_queries(
    rec: rr.RecordingStream,
    view: WholeDatabaseView,
    database: SessionView,
    queries: SessionView,
    times: BatchTimes,
) -> None:
    """Per query (in the trial's order, ``times``): its position, radius and whole-database matches."""
    mt = view.matches
    n, k = mt.top_rows.shape
    if n == 0:
        return
    if n != times.seq.size:
        raise ConfigError(f"{n} queries' whole-database matches for {times.seq.size} queries shown")
    q_xy = paths.map_xy(np.asarray(queries.x_north)[mt.query_rows], np.asarray(queries.y_east)[mt.query_rows])
    top = mt.top_rows.reshape(-1)
    m_xy = paths.map_xy(np.asarray(database.x_north)[top], np.asarray(database.y_east)[top])
    colors = np.where(mt.top_positive.reshape(-1)[:, None], GREEN, RED).astype(np.uint8)
    lengths = np.full(n, k, dtype=np.int64)
    owner = np.repeat(np.arange(n), k)
    rec.send_columns(f"{MAP}/query", times(), rr.Points2D.columns(positions=q_xy))
    if view.results.metric:  # a radius in made-up metres would mean nothing
        radius = view.results.config.positive_radius
        rings = np.stack([_circle(c, radius) for c in q_xy])
        rec.send_columns(f"{MAP}/radius", times(), rr.LineStrips2D.columns(strips=rings))
    strips = np.stack([q_xy[owner], m_xy], axis=1)
    rec.send_columns(
        f"{MAP}/matches", times(), rr.LineStrips2D.columns(strips=strips, colors=colors).partition(lengths)
    )
    labels = [f"#{r + 1}" for _ in range(n) for r in range(k)]
    rec.send_columns(
        f"{MAP}/match_points",
        times(),
        rr.Points2D.columns(positions=m_xy, colors=colors, labels=labels).partition(lengths),
    )
    metres = np.hypot(*(q_xy[owner] - m_xy).T.astype(np.float64)).reshape(n, k)
    texts = [_query_markdown(view, i, database, metres[i]) for i in range(n)]
    rec.send_columns(
        INFO, times(), rr.TextDocument.columns(text=texts, media_type=[rr.MediaType.MARKDOWN] * n)
    )


def bounds_of(database: SessionView, margin: float = 0.05) -> tuple[tuple[float, float], tuple[float, float]]:
    """The map view's ``(x_range, y_range)``: every ranked database frame, with a margin."""
    xy = paths.map_xy(database.x_north, database.y_east)
    xy = xy[np.isfinite(xy).all(axis=1)]
    if xy.size == 0:
        return (-1.0, 1.0), (-1.0, 1.0)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    pad = np.maximum((hi - lo) * margin, 10.0)
    return (float(lo[0] - pad[0]), float(hi[0] + pad[0])), (float(lo[1] - pad[1]), float(hi[1] + pad[1]))


def views(bounds: tuple[tuple[float, float], tuple[float, float]] | None) -> Sequence[rrb.View]:
    """The blueprint's views of this module: the map with the matches, then the bars (each a tab)."""
    import rerun.blueprint as rrb

    map_bounds = None if bounds is None else rrb.VisualBounds2D(x_range=bounds[0], y_range=bounds[1])
    return (
        rrb.Spatial2DView(
            origin=MAP,
            name="Whole database: top matches (metres)",
            visual_bounds=map_bounds,
            background=(24, 24, 28),
        ),
        rrb.Spatial2DView(
            origin=RECALL,
            name="Whole database: R@K",
            visual_bounds=rrb.VisualBounds2D(x_range=RECALL_BOUNDS[0], y_range=RECALL_BOUNDS[1]),
        ),
        rrb.TextDocumentView(origin=INFO, name="Whole database: table"),
    )
