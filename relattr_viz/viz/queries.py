"""The per-query scene: query image, its place on the map, its top-k matches, rank matrix and AP."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
import rerun as rr

from relattr_viz.errors import DatasetError
from relattr_viz.grid import PlaceGrid
from relattr_viz.localization import QueryDetail, TrialDetail
from relattr_viz.viz import paths
from relattr_viz.viz.session import SessionView
from relattr_viz.viz.static import class_ids

__all__ = [
    "Thumbnail",
    "jpeg_size",
    "log_ap_series",
    "log_query_batch",
    "log_query_styles",
    "make_thumbnail",
]

# numpy colours convert faster than tuples (this module runs once per query)
GREEN = np.array([40, 200, 70, 255], dtype=np.uint8)
RED = np.array([230, 50, 50, 255], dtype=np.uint8)
QUERY_COLOR = np.array([255, 230, 40, 255], dtype=np.uint8)
LABEL_WHITE = np.array([245, 245, 245, 255], dtype=np.uint8)
_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


@dataclass(frozen=True)
class Thumbnail:
    """A re-encoded small JPEG and its size in pixels."""

    jpeg: bytes
    width: int
    height: int


def jpeg_size(data: bytes) -> tuple[int, int] | None:
    """``(width, height)`` from a JPEG's frame header without decoding it; ``None`` if not found."""
    i = 2
    n = len(data)
    if n < 4 or data[0] != 0xFF or data[1] != 0xD8:
        return None
    while i + 9 < n:
        if data[i] != 0xFF:
            i += 1
            continue
        marker = data[i + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7 or marker == 0xFF:
            i += 1 if marker == 0xFF else 2
            continue
        seg = int.from_bytes(data[i + 2 : i + 4], "big")
        if marker in _SOF:
            h = int.from_bytes(data[i + 5 : i + 7], "big")
            w = int.from_bytes(data[i + 7 : i + 9], "big")
            return (w, h)
        i += 2 + seg
    return None


def make_thumbnail(data: bytes, width: int, what: str = "image") -> Thumbnail:
    """Decode a JPEG, shrink it to ``width`` pixels wide (keeping its aspect) and re-encode it.

    Decodes at half or quarter resolution when the image is wide enough, which is much faster.
    """
    size = jpeg_size(data)
    flag = cv2.IMREAD_COLOR
    if size is not None and size[0] >= 4 * width:
        flag = cv2.IMREAD_REDUCED_COLOR_4
    elif size is not None and size[0] >= 2 * width:
        flag = cv2.IMREAD_REDUCED_COLOR_2
    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), flag)
    if img is None:
        raise DatasetError(f"{what} is not a decodable JPEG ({len(data)} bytes)")
    h, w = img.shape[:2]
    if w != width:
        height = max(1, round(h * width / w))
        img = cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 85])
    if not ok:  # pragma: no cover - cv2 encodes any uint8 image
        raise DatasetError(f"{what}: re-encoding the thumbnail failed")
    return Thumbnail(bytes(buf.tobytes()), int(img.shape[1]), int(img.shape[0]))


def _frame_size(data: bytes) -> tuple[float, float]:
    size = jpeg_size(data)
    if size is None:  # an unusual JPEG: decode it to learn its size
        img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_REDUCED_GRAYSCALE_8)
        size = (8 * img.shape[1], 8 * img.shape[0]) if img is not None else (1, 1)
    return float(size[0]), float(size[1])


def _info_markdown(grid: PlaceGrid, database: SessionView, qd: QueryDetail, pos: int, running: float) -> str:
    lines = [
        f"**Query {pos}** (row {qd.query_index}) · class **{grid.label(qd.query_class)}** · "
        f"AP **{qd.average_precision:.3f}** · running mAP {running:.3f}",
        "",
        "| rank | db row | class | distance | |",
        "|---:|---:|---|---:|---|",
    ]
    for r, (row, dist, ok) in enumerate(
        zip(qd.top_indices, qd.top_distances, qd.top_correct, strict=True), 1
    ):
        c = grid.label(int(database.class_id[int(row)]))
        lines.append(f"| {r} | {int(row)} | {c} | {float(dist):.4g} | {'correct' if ok else 'wrong'} |")
    return "\n".join(lines)


def _frame_columns(
    wh: npt.NDArray[np.float64],
    labels: list[str],
    label_y: float,
    *,
    colors: npt.NDArray[np.uint8] | None = None,
    cls: npt.NDArray[np.uint16] | None = None,
) -> list[Any]:
    """A box around each image and a labelled point inside its top (the viewer does not draw a
    Boxes2D label over an image, and draws a point's label just below the point)."""
    boxes = rr.Boxes2D.columns(centers=wh / 2.0, half_sizes=wh / 2.0, colors=colors, class_ids=cls)
    anchors = np.stack([wh[:, 0] / 2.0, wh[:, 1] * label_y], axis=1)
    points = rr.Points2D.columns(positions=anchors, labels=labels)  # white text: static style
    return [*boxes, *points]


def log_query_styles(rec: rr.RecordingStream, k: int) -> None:
    """Radii, draw orders and label switches of the per-query entities, logged once (static)."""
    base = f"{paths.MAP}/query"
    rec.log(
        f"{base}/position",
        rr.Points2D.from_fields(radii=-8.0, labels=["query"], show_labels=True, draw_order=10.0),
        static=True,
    )
    rec.log(f"{base}/matches", rr.LineStrips2D.from_fields(radii=-1.5, draw_order=8.0), static=True)
    rec.log(
        f"{base}/match_points",
        rr.Points2D.from_fields(radii=-4.0, show_labels=True, draw_order=9.0),
        static=True,
    )
    rec.log(f"{paths.GEO}/query", rr.GeoPoints.from_fields(colors=QUERY_COLOR, radii=-8.0), static=True)
    rec.log(
        f"{paths.GEO}/matches",
        rr.GeoPoints.from_fields(radii=-4.0),
        rr.GeoLineStrings.from_fields(radii=-1.5),
        static=True,
    )
    for frame in [f"{paths.QUERY}/frame", *[f"{paths.match_path(r)}/frame" for r in range(1, k + 1)]]:
        rec.log(
            frame,
            rr.Boxes2D.from_fields(radii=-3.0),
            rr.Points2D.from_fields(radii=0.0, show_labels=True, colors=LABEL_WHITE),
            static=True,
        )


def log_query_batch(
    rec: rr.RecordingStream,
    grid: PlaceGrid,
    database: SessionView,
    queries: SessionView,
    batch: Sequence[QueryDetail],
    start: int,
    query_jpegs: dict[int, bytes],
    thumbs: dict[int, Thumbnail],
    running_map: npt.NDArray[np.float64],
    k: int,
) -> None:
    """Queries ``start .. start + len(batch) - 1`` of the trial, as columns (one call per entity).

    ``running_map[i]`` is the mean AP of queries ``0..start + i``. Query ``start + i`` is at
    ``query = start + i`` and ``utime`` = its capture time.
    """
    b = len(batch)
    if b == 0:
        return
    rows = np.array([q.query_index for q in batch], dtype=np.int64)
    seq = np.arange(start, start + b, dtype=np.int64)
    stamps = np.asarray(queries.utime)[rows].astype("datetime64[us]")

    def times(sel: npt.NDArray[np.int64] | slice = slice(None)) -> list[Any]:
        return [
            rr.TimeColumn(paths.QUERY_TIMELINE, sequence=seq[sel]),
            rr.TimeColumn(paths.UTIME_TIMELINE, timestamp=stamps[sel]),
        ]

    qcls = class_ids(grid, [q.query_class for q in batch])
    # the query image, a frame labelled with its class and AP, and its ranked list as text
    blobs = [query_jpegs[int(r)] for r in rows]
    rec.send_columns(
        f"{paths.QUERY}/image", times(), rr.EncodedImage.columns(blob=blobs, media_type=["image/jpeg"] * b)
    )
    wh = np.array([_frame_size(x) for x in blobs], dtype=np.float64)
    labels = [f"query · {grid.label(q.query_class)} · AP {q.average_precision:.3f}" for q in batch]
    rec.send_columns(f"{paths.QUERY}/frame", times(), _frame_columns(wh, labels, 0.08, cls=qcls))
    texts = [_info_markdown(grid, database, q, start + i, float(running_map[i])) for i, q in enumerate(batch)]
    rec.send_columns(
        f"{paths.QUERY}/info",
        times(),
        rr.TextDocument.columns(text=texts, media_type=[rr.MediaType.MARKDOWN] * b),
    )

    # the query and its matches on the map (metres) and on latitude / longitude
    lengths = np.array([len(q.top_indices) for q in batch], dtype=np.int64)
    top = np.concatenate([np.asarray(q.top_indices, dtype=np.int64) for q in batch])
    ok = np.concatenate([np.asarray(q.top_correct, dtype=bool) for q in batch])
    colors = np.where(ok[:, None], GREEN, RED).astype(np.uint8)
    owner = np.repeat(np.arange(b), lengths)
    qx, qy = np.asarray(queries.x_north)[rows], np.asarray(queries.y_east)[rows]
    mx, my = np.asarray(database.x_north)[top], np.asarray(database.y_east)[top]
    q_xy, m_xy = paths.map_xy(qx, qy), paths.map_xy(mx, my)
    base = f"{paths.MAP}/query"
    rec.send_columns(f"{base}/position", times(), rr.Points2D.columns(positions=q_xy, class_ids=qcls))
    strips = np.stack([q_xy[owner], m_xy], axis=1)
    rec.send_columns(
        f"{base}/matches", times(), rr.LineStrips2D.columns(strips=strips, colors=colors).partition(lengths)
    )
    ranks = [f"#{r}" for n in lengths for r in range(1, int(n) + 1)]
    rec.send_columns(
        f"{base}/match_points",
        times(),
        rr.Points2D.columns(positions=m_xy, colors=colors, labels=ranks).partition(lengths),
    )
    q_ll, m_ll = queries.lat_lon(rows), database.lat_lon(top)
    if np.all(np.isfinite(q_ll)) and np.all(np.isfinite(m_ll)):  # else: not on the Earth, no map
        rec.send_columns(f"{paths.GEO}/query", times(), rr.GeoPoints.columns(positions=q_ll))
        rec.send_columns(
            f"{paths.GEO}/matches",
            times(),
            [
                *rr.GeoPoints.columns(positions=m_ll, colors=colors).partition(lengths),
                *rr.GeoLineStrings.columns(
                    line_strings=np.stack([q_ll[owner], m_ll], axis=1), colors=colors
                ).partition(lengths),
            ],
        )

    # the r-th match of every query as a thumbnail in slot r, framed green (correct) or red
    for r in range(1, k + 1):
        has = lengths >= r
        sel = np.nonzero(has)[0]
        if sel.size:
            picked = [batch[int(i)] for i in sel]
            db_rows = [int(q.top_indices[r - 1]) for q in picked]
            ths = [thumbs[x] for x in db_rows]
            good = np.array([bool(q.top_correct[r - 1]) for q in picked])
            col = np.where(good[:, None], GREEN, RED).astype(np.uint8)
            twh = np.array([[t.width, t.height] for t in ths], dtype=np.float64)
            labels = [
                f"#{r} {grid.label(int(database.class_id[x]))} d={float(q.top_distances[r - 1]):.3g} "
                f"{'correct' if g else 'wrong'}"
                for q, x, g in zip(picked, db_rows, good, strict=True)
            ]
            slot = paths.match_path(r)
            rec.send_columns(
                f"{slot}/image",
                times(sel),
                rr.EncodedImage.columns(blob=[t.jpeg for t in ths], media_type=["image/jpeg"] * sel.size),
            )
            rec.send_columns(f"{slot}/frame", times(sel), _frame_columns(twh, labels, 0.12, colors=col))
        for j in np.nonzero(~has)[0]:  # fewer than k matches (a tiny trial): clear the slot
            rec.set_time(paths.QUERY_TIMELINE, sequence=int(seq[j]))
            rec.set_time(paths.UTIME_TIMELINE, timestamp=stamps[j])
            rec.log(paths.match_path(r), rr.Clear(recursive=True))

    # the rank matrix (a tensor with named dimensions: logged row by row)
    for i, q in enumerate(batch):
        m = np.asarray(q.rank_matrix)
        rec.set_time(paths.QUERY_TIMELINE, sequence=int(seq[i]))
        rec.set_time(paths.UTIME_TIMELINE, timestamp=stamps[i])
        rec.log(
            paths.RANK_MATRIX,
            rr.Tensor(
                m, dim_names=["attribute", "prototype"], value_range=(0.0, float(max(1, m.shape[-1] - 1)))
            ),
        )


def log_ap_series(rec: rr.RecordingStream, queries: SessionView, detail: TrialDetail) -> None:
    """Each query's AP and the running mAP so far, as two columns on the query and utime timelines."""
    n = len(detail.queries)
    if n == 0:
        return
    ap = np.array([q.average_precision for q in detail.queries], dtype=np.float64)
    running = detail.running_map()
    rows = np.array([q.query_index for q in detail.queries], dtype=np.int64)
    indexes = [
        rr.TimeColumn(paths.QUERY_TIMELINE, sequence=np.arange(n, dtype=np.int64)),
        rr.TimeColumn(
            paths.UTIME_TIMELINE, timestamp=np.asarray(queries.utime)[rows].astype("datetime64[us]")
        ),
    ]
    rec.send_columns(paths.RUNNING_AP, indexes=indexes, columns=rr.Scalars.columns(scalars=running))
    rec.send_columns(paths.QUERY_AP, indexes=indexes, columns=rr.Scalars.columns(scalars=ap))
