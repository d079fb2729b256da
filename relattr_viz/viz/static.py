"""Data logged once per recording (static): class colours, grid, trajectories, summary, trial mAPs."""

from __future__ import annotations

import colorsys
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
import rerun as rr

from relattr_viz.grid import PlaceGrid
from relattr_viz.localization import LocalizationResults, TrialDetail
from relattr_viz.viz import paths
from relattr_viz.viz.session import SessionView

__all__ = [
    "class_ids",
    "class_palette",
    "log_annotations",
    "log_geo_trajectories",
    "log_grid",
    "log_plot_styles",
    "log_prototypes",
    "log_summary",
    "log_trajectories",
    "log_trial_cells",
    "log_trial_maps",
    "method_colors",
    "summary_markdown",
]

OUTSIDE_GREY = (110, 110, 110, 255)
GRID_GREY = (95, 95, 95, 255)
QUERY_TRAJ_GREY = (200, 200, 200, 110)
_HALF_TICK = np.array([2.0, 0.0], dtype=np.float32)
# tab10, then a few more; methods cycle through it.
_METHOD_COLORS: tuple[tuple[int, int, int], ...] = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
)


def class_palette(num_classes: int) -> npt.NDArray[np.uint8]:
    """``(num_classes + 1, 4)`` RGBA: one bright colour per class (golden-ratio hues, so that
    neighbouring cells differ), and grey for "outside the grid" at index ``num_classes``."""
    out = np.empty((num_classes + 1, 4), dtype=np.uint8)
    for c in range(num_classes):
        hue = (c * 0.618033988749895) % 1.0
        sat = 0.55 + 0.35 * ((c * 7) % 3) / 2.0
        r, g, b = colorsys.hsv_to_rgb(hue, sat, 0.95)
        out[c] = (int(r * 255), int(g * 255), int(b * 255), 255)
    out[num_classes] = OUTSIDE_GREY
    return out


def class_ids(grid: PlaceGrid, cls: npt.ArrayLike) -> npt.NDArray[np.uint16]:
    """Rerun class ids: the place class, or ``grid.num_classes`` for "outside the grid" (``-1``)."""
    c = np.asarray(cls, dtype=np.int64)
    return np.where(c < 0, grid.num_classes, c).astype(np.uint16)


def method_colors(methods: Sequence[str]) -> dict[str, tuple[int, int, int]]:
    """One colour per method, in the order of the run's configuration."""
    return {m: _METHOD_COLORS[i % len(_METHOD_COLORS)] for i, m in enumerate(methods)}


def log_annotations(rec: rr.RecordingStream, grid: PlaceGrid) -> None:
    """Class labels and colours, static at the root so every entity's ``class_ids`` use them."""
    pal = class_palette(grid.num_classes)
    descs = [
        rr.ClassDescription(
            info=rr.AnnotationInfo(id=c, label=grid.label(c), color=tuple(int(v) for v in pal[c]))
        )
        for c in range(grid.num_classes)
    ]
    descs.append(
        rr.ClassDescription(
            info=rr.AnnotationInfo(id=grid.num_classes, label="outside grid", color=OUTSIDE_GREY)
        )
    )
    rec.log("/", rr.AnnotationContext(descs), static=True)


def _cell_boxes(
    grid: PlaceGrid, cells: Sequence[int]
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
    """Screen-space ``(mins, sizes)`` of cells (north up: a cell's top edge is ``-north_max``)."""
    b = np.array([grid.cell_bounds(int(c)) for c in cells], dtype=np.float64).reshape(-1, 4)
    mins = np.stack([b[:, 0], -b[:, 3]], axis=1)
    sizes = np.stack([b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]], axis=1)
    return mins.astype(np.float32), sizes.astype(np.float32)


def log_grid(rec: rr.RecordingStream, grid: PlaceGrid) -> None:
    """Every place class as a thin grey box labelled ``r<row>c<col>``."""
    cells = list(range(grid.num_classes))
    mins, sizes = _cell_boxes(grid, cells)
    rec.log(
        f"{paths.MAP}/grid",
        rr.Boxes2D(
            mins=mins,
            sizes=sizes,
            class_ids=cells,
            labels=[grid.label(c) for c in cells],
            colors=[GRID_GREY] * len(cells),
            radii=-0.75,
            show_labels=False,
            draw_order=0.0,
        ),
        static=True,
    )
    # the viewer draws a box's label below the box, where it reads as the next cell's label, and a
    # point's label just below the point: the labels are points a fifth of a cell below the top edge
    anchors = mins + sizes * np.array([0.5, 0.2], dtype=np.float32)
    rec.log(
        f"{paths.MAP}/grid/labels",
        rr.Points2D(
            anchors,
            radii=0.0,
            colors=[(150, 150, 150, 255)] * len(cells),
            labels=[grid.label(c) for c in cells],
            show_labels=True,
            draw_order=0.5,
        ),
        static=True,
    )


def log_trial_cells(rec: rr.RecordingStream, grid: PlaceGrid, cells: Sequence[int]) -> None:
    """The classes sampled in the shown trial: thick outlines in their class colour."""
    mins, sizes = _cell_boxes(grid, cells)
    rec.log(
        f"{paths.MAP}/trial_cells",
        rr.Boxes2D(
            mins=mins,
            sizes=sizes,
            class_ids=[int(c) for c in cells],
            labels=[grid.label(int(c)) for c in cells],
            radii=-3.0,
            show_labels=False,
            draw_order=1.0,
        ),
        static=True,
    )


def log_trajectories(
    rec: rr.RecordingStream, grid: PlaceGrid, database: SessionView, queries: SessionView
) -> None:
    """Database positions coloured by class; the query session's positions in translucent grey."""
    rec.log(
        f"{paths.MAP}/database",
        rr.Points2D(
            paths.map_xy(database.x_north, database.y_east),
            class_ids=class_ids(grid, database.class_id),
            radii=-1.5,
            draw_order=2.0,
        ),
        static=True,
    )
    rec.log(
        f"{paths.MAP}/queries",
        rr.Points2D(
            paths.map_xy(queries.x_north, queries.y_east), colors=QUERY_TRAJ_GREY, radii=-1.0, draw_order=2.5
        ),
        static=True,
    )


def log_prototypes(
    rec: rr.RecordingStream, grid: PlaceGrid, database: SessionView, prototypes: Sequence[int]
) -> None:
    """The trial's prototype images: large white-ringed points labelled ``P<i>``."""
    idx = np.asarray(prototypes, dtype=np.int64)
    xy = paths.map_xy(np.asarray(database.x_north)[idx], np.asarray(database.y_east)[idx])
    rec.log(
        f"{paths.MAP}/prototypes",
        rr.Points2D(
            xy,
            colors=(255, 255, 255, 255),
            radii=-6.0,
            labels=[f"P{i}" for i in range(idx.size)],
            show_labels=True,
            draw_order=3.0,
        ),
        static=True,
    )


def log_geo_trajectories(
    rec: rr.RecordingStream, grid: PlaceGrid, database: SessionView, queries: SessionView
) -> None:
    """Both trajectories on latitude / longitude for the map view (rows without a position are
    left out; a session without any logs nothing there)."""
    ll = database.lat_lon()
    known = np.all(np.isfinite(ll), axis=1)
    if np.any(known):
        rec.log(
            f"{paths.GEO}/database",
            rr.GeoPoints(
                lat_lon=ll[known], class_ids=class_ids(grid, np.asarray(database.class_id)[known]), radii=-2.0
            ),
            static=True,
        )
    ll = queries.lat_lon()
    known = np.all(np.isfinite(ll), axis=1)
    if np.any(known):
        rec.log(
            f"{paths.GEO}/queries",
            rr.GeoPoints(lat_lon=ll[known], colors=QUERY_TRAJ_GREY, radii=-1.5),
            static=True,
        )


def summary_markdown(
    results: LocalizationResults,
    detail: TrialDetail,
    database: SessionView,
    queries: SessionView,
    grid: PlaceGrid,
) -> str:
    """The run's configuration and per-method results, and how to read the recording."""
    cfg = results.config
    trial = results.trials[detail.trial_index]
    lines = [
        f"**Shown:** `{detail.method}`, trial {detail.trial_index} of {len(results.trials)} "
        f"({trial.n_database} database images, {trial.n_queries} queries, {len(detail.queries)} shown)",
        "",
        "| method | bytes/descr. | mAP (mean ± std) | chance | R@1 | R@5 |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for m in cfg.methods:
        s = results.summary.get(m)
        if s is None:
            continue
        name = f"**{m}** ◀" if m == detail.method else m
        lines.append(
            f"| {name} | {s['bytes_per_descriptor']:.0f} | {s['map_mean']:.3f} ± {s['map_std']:.3f} | "
            f"{s['chance_mean']:.3f} | {s['recall_at_1']:.3f} | {s['recall_at_5']:.3f} |"
        )
    lines += [
        "",
        f"Means over {len(results.trials)} trials · **database** {database.name} ({len(database)} images) · "
        f"**queries** {queries.name} ({len(queries)} images)",
        "",
        "| trials | classes | prototypes | seed | top-k | grid | context-aware |",
        "|---|---|---|---|---|---|---|",
        f"| {cfg.trials} | {cfg.classes} | {cfg.prototypes} | {cfg.seed} | {cfg.top_k} | "
        f"{grid.cols} x {grid.rows} | {'yes' if results.context_aware else 'no'} |",
        "",
        f"Trial cells: {', '.join(grid.label(c) for c in detail.cells)} · dropped outside the grid: "
        f"{results.dropped_database} database, {results.dropped_queries} query images · "
        f"{len(results.eligible_cells)} eligible cells",
        "",
        "**Reading it.** Map in metres of the sessions' local frame, north up, east right: thin grey "
        "boxes are the place classes, thick coloured boxes this trial's classes, white dots the "
        "prototypes (P0..). "
        "Lines from the query (large dot) to its matches: green = same class (correct), red = wrong. "
        "Play or scrub the `query` timeline to step through the queries; the `trial` timeline holds "
        "the per-trial mAP series of every method, also drawn as the static *mAP per trial* chart.",
    ]
    return "\n".join(lines)


def log_summary(rec: rr.RecordingStream, markdown: str) -> None:
    """The markdown summary as a static text document."""
    rec.log(paths.SUMMARY, rr.TextDocument(markdown, media_type=rr.MediaType.MARKDOWN), static=True)


def log_trial_maps(rec: rr.RecordingStream, results: LocalizationResults) -> None:
    """Per-trial mAP of every method: a series on the ``trial`` timeline and a static chart.

    Rerun's plots follow the active timeline, so the static chart (x = trial, y = mAP, in a 2-D
    view) keeps the comparison visible while the user scrubs the ``query`` timeline.
    """
    methods = [m for m in results.config.methods if all(m in t.metrics for t in results.trials)]
    colors = method_colors(methods)
    idx = np.array([t.index for t in results.trials], dtype=np.int64)
    n = idx.size
    # chart coordinates: x in [0, 100] over the trials, y = -100 * mAP (screen y is down)
    cx = (np.arange(n, dtype=np.float64) * (100.0 / (n - 1))) if n > 1 else np.array([50.0])
    for m in methods:
        values = np.array([t.metrics[m].map for t in results.trials], dtype=np.float64)
        entity = f"{paths.TRIAL_MAP}/{m}"
        rec.log(entity, rr.SeriesLines(colors=colors[m], names=m, widths=2.0), static=True)
        rec.send_columns(
            entity,
            indexes=[rr.TimeColumn(paths.TRIAL_TIMELINE, sequence=idx)],
            columns=rr.Scalars.columns(scalars=values),
        )
        pts = np.stack([cx, -100.0 * values], axis=1).astype(np.float32)
        rec.log(
            f"{paths.TRIAL_CHART}/{m}",
            rr.LineStrips2D(
                [pts] if n > 1 else [np.vstack([pts - _HALF_TICK, pts + _HALF_TICK])],
                colors=colors[m],
                radii=-1.0,
            ),
            rr.Points2D(pts, colors=colors[m], radii=-2.0),
            static=True,
        )
    # a legend to the right of the chart, best method on top, so that no label covers a line
    order = sorted(methods, key=lambda m: -float(np.mean([t.metrics[m].map for t in results.trials])))
    step = 100.0 / max(len(order) - 1, 1)
    for j, m in enumerate(order):
        mean = float(np.mean([t.metrics[m].map for t in results.trials]))
        rec.log(
            f"{paths.TRIAL_CHART}/legend/{m}",
            rr.Points2D(
                [[140.0, -100.0 + j * step]],
                colors=colors[m],
                radii=-4.0,
                labels=[f"{m} {mean:.3f}"],
                show_labels=True,
            ),
            static=True,
        )
    frame = np.array([[0, 0], [100, 0], [100, -100], [0, -100], [0, 0]], dtype=np.float32)
    ticks = np.array([[0, 0], [0, -25], [0, -50], [0, -75], [0, -100], [100, 0]], dtype=np.float32)
    rec.log(
        f"{paths.TRIAL_CHART}/axes",
        rr.LineStrips2D(
            [frame, *[np.array([[0, -y], [100, -y]], dtype=np.float32) for y in (25, 50, 75)]],
            colors=[(150, 150, 150, 255)] + [(70, 70, 70, 255)] * 3,
            radii=-0.5,
        ),
        rr.Points2D(
            ticks,
            radii=0.0,
            colors=(200, 200, 200, 255),
            show_labels=True,
            labels=["mAP 0", "0.25", "0.5", "0.75", "1", f"trial {int(idx[-1]) if n else 0}"],
        ),
        static=True,
    )


def log_plot_styles(rec: rr.RecordingStream) -> None:
    """Names and colours of the per-query AP series (static, so they hold on every timeline)."""
    rec.log(
        paths.RUNNING_AP, rr.SeriesLines(colors=(255, 210, 40), names="running mAP", widths=3.0), static=True
    )
    rec.log(
        paths.QUERY_AP,
        rr.SeriesPoints(colors=(90, 160, 255), names="AP of the query", marker_sizes=3.0),
        static=True,
    )
