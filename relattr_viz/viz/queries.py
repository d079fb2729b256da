"""The per-query scene of the shown method: query image, its place on the map, its top-k matches
and its ranked list. Every other method's view of the query is in :mod:`relattr_viz.viz.compare`,
the rank matrix in :mod:`relattr_viz.viz.rankmatrix`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import rerun as rr

from relattr_viz.grid import PlaceGrid
from relattr_viz.localization import QueryDetail, TrialDetail
from relattr_viz.viz import paths
from relattr_viz.viz.columns import (
    GREEN,
    LINE_QUERY,
    RED,
    BatchTimes,
    Thumbnail,
    frame_columns,
    frame_size,
    log_frame_style,
    metres,
    metres_apart,
    send_thumbnails,
)
from relattr_viz.viz.session import SessionView, short_name
from relattr_viz.viz.static import class_ids
from relattr_viz.viz.text import info_markdown

__all__ = ["QueryBatch", "log_ap_series", "log_query_batch", "log_query_styles"]

QUERY_COLOR = np.array([255, 230, 40, 255], dtype=np.uint8)


@dataclass(frozen=True)
class QueryBatch:
    """Queries ``start .. start + len(details) - 1`` of the trial, logged together as columns.

    ``running_map[i]`` is the mean AP of queries ``0..start + i``; query ``start + i`` is at
    ``query = start + i`` and ``utime`` = its capture time.
    """

    details: Sequence[QueryDetail]
    start: int
    times: BatchTimes
    running_map: npt.NDArray[np.float64]

    @classmethod
    def of(
        cls,
        details: Sequence[QueryDetail],
        start: int,
        queries: SessionView,
        running: npt.NDArray[np.float64],
    ) -> QueryBatch:
        rows = np.array([q.query_index for q in details], dtype=np.int64)
        seq = np.arange(start, start + len(details), dtype=np.int64)
        stamps = np.asarray(queries.utime)[rows].astype("datetime64[us]")
        return cls(details, start, BatchTimes(seq, stamps), running)

    @property
    def rows(self) -> npt.NDArray[np.int64]:
        return np.array([q.query_index for q in self.details], dtype=np.int64)

    @property
    def span(self) -> slice:
        """The batch's positions among the trial's queries."""
        return slice(self.start, self.start + len(self.details))


def log_query_styles(rec: rr.RecordingStream, k: int, methods: Sequence[str] = ()) -> None:
    """Radii, draw orders and label switches of the per-query entities, logged once (static).

    The query's and the matches' points on the map carry no labels: the ranks are on the
    thumbnails, and a label beside a prototype's ``P<i>`` would collide with it.
    """
    base = f"{paths.MAP}/query"
    rec.log(
        f"{base}/position",
        rr.Points2D.from_fields(radii=-8.0, show_labels=False, draw_order=10.0),
        static=True,
    )
    rec.log(f"{base}/matches", rr.LineStrips2D.from_fields(radii=-1.5, draw_order=8.0), static=True)
    rec.log(
        f"{base}/match_points",
        rr.Points2D.from_fields(radii=-4.0, show_labels=False, draw_order=9.0),
        static=True,
    )
    rec.log(f"{paths.GEO}/query", rr.GeoPoints.from_fields(colors=QUERY_COLOR, radii=-8.0), static=True)
    rec.log(
        f"{paths.GEO}/matches",
        rr.GeoPoints.from_fields(radii=-4.0),
        rr.GeoLineStrings.from_fields(radii=-1.5),
        static=True,
    )
    frames = [f"{paths.QUERY}/frame", f"{paths.FIRST_CORRECT}/frame"]
    frames += [f"{paths.match_path(r)}/frame" for r in range(1, k + 1)]
    frames += [f"{paths.method_path(m)}/frame" for m in methods]
    log_frame_style(rec, frames)


def _log_query_scene(
    rec: rr.RecordingStream,
    grid: PlaceGrid,
    sessions: tuple[SessionView, SessionView],
    qb: QueryBatch,
    query_jpegs: Mapping[int, bytes],
    method: str,
    whys: Sequence[str],
) -> None:
    """The query image captioned under it with its name, class and AP, and as text: why its top
    match won (``whys[i]``, when given) and its ranked list, in metres too."""
    database, queries = sessions
    b = len(qb.details)
    blobs = [query_jpegs[int(r)] for r in qb.rows]
    rec.send_columns(
        f"{paths.QUERY}/image", qb.times(), rr.EncodedImage.columns(blob=blobs, media_type=["image/jpeg"] * b)
    )
    wh = np.array([frame_size(x) for x in blobs], dtype=np.float64)
    labels = [
        f"query · {short_name(queries.frame_name(q.query_index))}\n"
        f"{grid.label(q.query_class)} · AP {q.average_precision:.3f}"
        for q in qb.details
    ]
    qcls = class_ids(grid, [q.query_class for q in qb.details])
    rec.send_columns(
        f"{paths.QUERY}/frame", qb.times(), frame_columns(wh, labels, LINE_QUERY, cls=qcls, beside=False)
    )
    texts = [
        info_markdown(
            grid,
            database,
            q,
            qb.start + i,
            float(qb.running_map[i]),
            method,
            why=whys[i] if i < len(whys) else "",
            away=metres_apart(
                database, queries, q.top_indices, np.full(len(q.top_indices), q.query_index)
            ).tolist(),
        )
        for i, q in enumerate(qb.details)
    ]
    rec.send_columns(
        f"{paths.QUERY}/info",
        qb.times(),
        rr.TextDocument.columns(text=texts, media_type=[rr.MediaType.MARKDOWN] * b),
    )


def _log_on_maps(
    rec: rr.RecordingStream, grid: PlaceGrid, database: SessionView, queries: SessionView, qb: QueryBatch
) -> None:
    """The query and its matches on the map (metres) and on latitude / longitude."""
    batch, times, rows = qb.details, qb.times, qb.rows
    lengths = np.array([len(q.top_indices) for q in batch], dtype=np.int64)
    top = np.concatenate([np.asarray(q.top_indices, dtype=np.int64) for q in batch])
    ok = np.concatenate([np.asarray(q.top_correct, dtype=bool) for q in batch])
    colors = np.where(ok[:, None], GREEN, RED).astype(np.uint8)
    owner = np.repeat(np.arange(len(batch)), lengths)
    qx, qy = np.asarray(queries.x_north)[rows], np.asarray(queries.y_east)[rows]
    q_xy = paths.map_xy(qx, qy)
    m_xy = paths.map_xy(np.asarray(database.x_north)[top], np.asarray(database.y_east)[top])
    base = f"{paths.MAP}/query"
    qcls = class_ids(grid, [q.query_class for q in batch])
    rec.send_columns(f"{base}/position", times(), rr.Points2D.columns(positions=q_xy, class_ids=qcls))
    strips = np.stack([q_xy[owner], m_xy], axis=1)
    rec.send_columns(
        f"{base}/matches", times(), rr.LineStrips2D.columns(strips=strips, colors=colors).partition(lengths)
    )
    rec.send_columns(
        f"{base}/match_points",
        times(),
        rr.Points2D.columns(positions=m_xy, colors=colors).partition(lengths),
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


def _log_match_slots(
    rec: rr.RecordingStream,
    grid: PlaceGrid,
    sessions: tuple[SessionView, SessionView],
    qb: QueryBatch,
    thumbs: Mapping[int, Thumbnail],
    k: int,
) -> None:
    """The r-th match of every query as a thumbnail in slot r, framed green (correct) or red,
    captioned with its class, descriptor distance and metres from the query."""
    database, queries = sessions
    batch = qb.details
    lengths = np.array([len(q.top_indices) for q in batch], dtype=np.int64)
    for r in range(1, k + 1):
        has = lengths >= r
        sel = np.nonzero(has)[0]
        if sel.size:
            picked = [batch[int(i)] for i in sel]
            db_rows = [int(q.top_indices[r - 1]) for q in picked]
            good = np.array([bool(q.top_correct[r - 1]) for q in picked])
            away = metres_apart(database, queries, db_rows, [q.query_index for q in picked])
            labels = [
                f"#{r} {grid.label(int(database.class_id[x]))} {'correct' if g else 'wrong'}\n"
                f"{short_name(database.frame_name(x))}\n"
                f"descr. dist. {float(q.top_distances[r - 1]):.3g}\n{metres(float(m))} away"
                for q, x, g, m in zip(picked, db_rows, good, away, strict=True)
            ]
            colors = np.where(good[:, None], GREEN, RED).astype(np.uint8)
            ths = [thumbs[x] for x in db_rows]
            send_thumbnails(rec, paths.match_path(r), qb.times(sel), ths, labels, colors)
        for j in np.nonzero(~has)[0]:  # fewer than k matches (a tiny trial): clear the slot
            qb.times.set(rec, int(j))
            rec.log(paths.match_path(r), rr.Clear(recursive=True))


def log_query_batch(
    rec: rr.RecordingStream,
    grid: PlaceGrid,
    sessions: tuple[SessionView, SessionView],
    qb: QueryBatch,
    query_jpegs: Mapping[int, bytes],
    thumbs: Mapping[int, Thumbnail],
    k: int,
    method: str,
    whys: Sequence[str] = (),
) -> None:
    """The shown method's scene for a batch of queries (``sessions`` = database, queries;
    ``whys[i]``: the markdown that explains query ``i``'s top match, see :mod:`relattr_viz.viz.why`)."""
    if not qb.details:
        return
    database, queries = sessions
    _log_query_scene(rec, grid, sessions, qb, query_jpegs, method, whys)
    _log_on_maps(rec, grid, database, queries, qb)
    _log_match_slots(rec, grid, sessions, qb, thumbs, k)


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
