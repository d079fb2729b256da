"""Data logged once per recording (static): class colours, the grid, the trial's cells, trajectories.

Only the trial's classes are coloured and named on the map (in a legend below the grid); every other
cell, and the database images in it, are grey and unlabelled, so that no labels collide."""

from __future__ import annotations

import colorsys
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
import rerun as rr

from relattr_viz.grid import PlaceGrid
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
    "log_trajectories",
    "log_trial_cells",
    "log_trial_legend",
    "method_colors",
    "trial_colors",
]

OUTSIDE_GREY = (110, 110, 110, 255)
GRID_GREY = (95, 95, 95, 255)
OTHER_CELL_GREY = (120, 120, 120, 255)
QUERY_TRAJ_GREY = (200, 200, 200, 110)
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


def trial_colors(grid: PlaceGrid, cls: npt.ArrayLike, cells: Sequence[int]) -> npt.NDArray[np.uint8]:
    """``(n, 4)`` RGBA per image: its class colour in the trial's ``cells``, grey elsewhere."""
    c = np.asarray(cls, dtype=np.int64)
    pal = class_palette(grid.num_classes)
    out = np.empty((c.size, 4), dtype=np.uint8)
    out[:] = OTHER_CELL_GREY
    shown = np.isin(c, np.asarray(cells, dtype=np.int64))
    out[shown] = pal[c[shown]]
    return out


def log_grid(rec: rr.RecordingStream, grid: PlaceGrid) -> None:
    """Every place class as a thin grey box, unlabelled (hovering one names it)."""
    cells = list(range(grid.num_classes))
    mins, sizes = _cell_boxes(grid, cells)
    rec.log(
        f"{paths.MAP}/grid",
        rr.Boxes2D(
            mins=mins,
            sizes=sizes,
            class_ids=cells,
            colors=[GRID_GREY] * len(cells),
            radii=-0.75,
            show_labels=False,
            draw_order=0.0,
        ),
        static=True,
    )


def log_trial_cells(rec: rr.RecordingStream, grid: PlaceGrid, cells: Sequence[int]) -> None:
    """The classes sampled in the shown trial: thick outlines in their class colour (named in
    the legend of :func:`log_trial_legend`)."""
    mins, sizes = _cell_boxes(grid, cells)
    rec.log(
        f"{paths.MAP}/trial_cells",
        rr.Boxes2D(
            mins=mins,
            sizes=sizes,
            class_ids=[int(c) for c in cells],
            radii=-3.0,
            show_labels=False,
            draw_order=1.0,
        ),
        static=True,
    )


#: entries per row of the map's legend of the trial's classes
LEGEND_PER_ROW = 4
#: a legend row's height in cells (a dot, and its label below it, clear of the next row's dot)
LEGEND_ROW = 1.6


def legend_rows(num_cells: int) -> int:
    """Rows of the legend below the grid (a cell high each)."""
    return max(1, -(-num_cells // LEGEND_PER_ROW))


def log_trial_legend(
    rec: rr.RecordingStream,
    grid: PlaceGrid,
    database: SessionView,
    cells: Sequence[int],
    prototypes: Sequence[int],
) -> None:
    """The trial's classes named below the grid, each beside a dot of its colour with the
    prototypes in it (``r4c3 · P5``): off the cells, so no label covers a point or another label."""
    proto_cls = np.asarray(database.class_id)[np.asarray(prototypes, dtype=np.int64)]
    labels = []
    for c in cells:
        inside = [f"P{i}" for i, pc in enumerate(proto_cls) if int(pc) == int(c)]
        labels.append(" · ".join([grid.label(int(c)), *inside]))
    dn = grid.cell_size[1]
    width = grid.east_max - grid.east_min
    j = np.arange(len(cells))
    x = grid.east_min + (j % LEGEND_PER_ROW + 0.2) * width / LEGEND_PER_ROW
    y = -grid.north_min + (0.35 + LEGEND_ROW * (j // LEGEND_PER_ROW)) * dn
    rec.log(
        f"{paths.MAP}/trial_cells/labels",
        rr.Points2D(
            np.stack([x, y], axis=1).astype(np.float32),
            radii=-6.0,
            colors=class_palette(grid.num_classes)[np.asarray(cells, dtype=np.int64)],
            labels=labels,
            show_labels=True,
            draw_order=4.0,
        ),
        static=True,
    )


def log_trajectories(
    rec: rr.RecordingStream, database: SessionView, queries: SessionView, colors: npt.NDArray[np.uint8]
) -> None:
    """Database positions in ``colors`` (see :func:`trial_colors`); the query session's in grey."""
    rec.log(
        f"{paths.MAP}/database",
        rr.Points2D(
            paths.map_xy(database.x_north, database.y_east), colors=colors, radii=-1.5, draw_order=2.0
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
    rec: rr.RecordingStream, database: SessionView, queries: SessionView, colors: npt.NDArray[np.uint8]
) -> None:
    """Both trajectories on latitude / longitude for the map view (rows without a position are
    left out; a session without any logs nothing there)."""
    ll = database.lat_lon()
    known = np.all(np.isfinite(ll), axis=1)
    if np.any(known):
        rec.log(
            f"{paths.GEO}/database",
            rr.GeoPoints(lat_lon=ll[known], colors=colors[known], radii=-2.0),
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
