"""The query's rank matrix as a labelled 2-D chart: attribute names on the rows, ``q P0 ..`` on the
columns, one coloured cell per rank (an image, one pixel per cell) with the rank written in it,
and a colour legend below.

Row ``j`` is attribute ``j`` (the model's attribute names, or its scene categories for the
absolute-attribute methods); column 0 is the query itself, column ``i`` prototype ``P(i-1)``.
Ranks are competition ranks, 1 = the strongest in that attribute.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
import rerun as rr

from relattr_viz.localization import QueryDetail
from relattr_viz.viz import paths
from relattr_viz.viz.columns import BatchTimes

__all__ = [
    "chart_bounds",
    "log_rank_matrices",
    "log_rank_matrix_layout",
    "matrix_image",
    "rank_colors",
    "row_labels",
]

#: the x (in cells) where the row names are centred, left of the matrix
_NAME_X = -1.7
# viridis at 0, 0.25, 0.5, 0.75, 1
_VIRIDIS = np.array(
    [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], dtype=np.float64
)


def rank_colors(num_ranks: int) -> npt.NDArray[np.uint8]:
    """``(num_ranks + 1, 4)`` RGBA, entry ``r`` the colour of rank ``r`` (1 = strongest = yellow)."""
    t = np.linspace(1.0, 0.0, max(num_ranks, 1)) if num_ranks > 1 else np.array([1.0])
    x = np.linspace(0.0, 1.0, _VIRIDIS.shape[0])
    rgb = np.stack([np.interp(t, x, _VIRIDIS[:, c]) for c in range(3)], axis=1)
    out = np.zeros((num_ranks + 1, 4), dtype=np.uint8)
    out[1:, :3] = np.round(rgb[:num_ranks]).astype(np.uint8)
    out[1:, 3] = 255
    out[0] = (60, 60, 60, 255)  # rank 0 does not occur: grey
    return out


def row_labels(names: Sequence[str], m: int) -> list[str]:
    """The ``m`` row names: the given ones when there are ``m`` of them, else ``attribute j``."""
    return list(names) if len(names) == m else [f"attribute {j}" for j in range(m)]


def chart_bounds(m: int, cols: int) -> tuple[tuple[float, float], tuple[float, float]]:
    """``(x_range, y_range)`` that frame the chart, its names and its legend."""
    return (_NAME_X - 2.6, cols + 0.3), (-1.2, m + 2.2)


def _cell_grid(m: int, cols: int) -> npt.NDArray[np.float32]:
    """Cell centres, row-major (row j, column i at ``(i + 0.5, j + 0.5)``)."""
    jj, ii = np.meshgrid(np.arange(m), np.arange(cols), indexing="ij")
    return np.stack([ii.ravel() + 0.5, jj.ravel() + 0.5], axis=1).astype(np.float32)


def matrix_image(ranks: npt.ArrayLike) -> npt.NDArray[np.uint8]:
    """``(m + 2, cols, 4)`` RGBA, one pixel per cell: the ranks' colours, a transparent row, and
    the legend (ranks ``1 .. cols``) in the last row."""
    r = np.asarray(ranks, dtype=np.int64)
    m, cols = r.shape
    pal = rank_colors(cols)
    img = np.zeros((m + 2, cols, 4), dtype=np.uint8)
    img[:m] = pal[np.clip(r, 0, cols)]
    img[m + 1] = pal[1:]
    return img


def log_rank_matrix_layout(rec: rr.RecordingStream, m: int, cols: int, names: Sequence[str]) -> None:
    """The static part: cell outlines, row and column names, the legend's labels."""
    centers = _cell_grid(m, cols)
    legend = np.array([[i + 0.5, m + 1.5] for i in range(cols)], dtype=np.float32)
    rec.log(
        f"{paths.RANK_MATRIX}/image",
        rr.Image.from_fields(magnification_filter="Nearest", draw_order=0.0),
        static=True,
    )
    rec.log(
        f"{paths.RANK_MATRIX}/cells",
        rr.Boxes2D(
            centers=np.vstack([centers, legend]),
            half_sizes=np.full((centers.shape[0] + cols, 2), 0.5, dtype=np.float32),
            colors=(20, 20, 24, 255),
            radii=-1.0,
            draw_order=1.0,
        ),
        static=True,
    )
    rec.log(
        f"{paths.RANK_MATRIX}/values",
        rr.Points2D.from_fields(
            positions=centers - np.array([0.0, 0.22], dtype=np.float32),
            radii=0.0,
            show_labels=True,
            colors=(250, 250, 250, 255),
            draw_order=2.0,
        ),
        static=True,
    )
    heads = ["q", *[f"P{i}" for i in range(cols - 1)]]
    label_xy = np.vstack(
        [
            np.array([[_NAME_X, j + 0.28] for j in range(m)], dtype=np.float32),
            np.array([[i + 0.5, -0.75] for i in range(cols)], dtype=np.float32),
            legend - np.array([0.0, 0.22], dtype=np.float32),
            np.array([[_NAME_X, m + 1.28]], dtype=np.float32),
        ]
    )
    labels = [*row_labels(names, m), *heads, *[str(r) for r in range(1, cols + 1)], "1 = strongest"]
    rec.log(
        f"{paths.RANK_MATRIX}/rows",
        rr.Points2D(
            label_xy, radii=0.0, labels=labels, show_labels=True, colors=(225, 225, 225, 255), draw_order=2.0
        ),
        static=True,
    )


def log_rank_matrices(rec: rr.RecordingStream, batch: Sequence[QueryDetail], times: BatchTimes) -> None:
    """Each query's ranks: the matrix as an image (one pixel per cell) and the numbers in it."""
    if not batch:
        return
    for i, q in enumerate(batch):
        times.set(rec, i)
        rec.log(f"{paths.RANK_MATRIX}/image", rr.Image(matrix_image(q.rank_matrix)))
    mats = [np.asarray(q.rank_matrix, dtype=np.int64).ravel() for q in batch]
    lengths = np.array([x.size for x in mats], dtype=np.int64)
    ranks = np.concatenate(mats)
    rec.send_columns(
        f"{paths.RANK_MATRIX}/values",
        times(),
        rr.Points2D.columns(labels=[str(int(r)) for r in ranks]).partition(lengths),
    )
