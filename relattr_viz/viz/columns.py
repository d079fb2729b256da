"""Helpers of the per-query logging: the batch's time columns, thumbnails and labelled frames.

Shared by :mod:`relattr_viz.viz.queries` (the shown method's scene), :mod:`relattr_viz.viz.compare`
(every method side by side) and :mod:`relattr_viz.viz.rankmatrix`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
import rerun as rr

from relattr_viz.errors import DatasetError
from relattr_viz.viz import paths
from relattr_viz.viz.session import SessionView

__all__ = [
    "GREEN",
    "LABEL_WHITE",
    "LINE_QUERY",
    "LINE_THUMB",
    "RED",
    "BatchTimes",
    "Thumbnail",
    "caption_boxes",
    "frame_columns",
    "frame_size",
    "jpeg_size",
    "log_frame_style",
    "make_thumbnail",
    "metres",
    "metres_apart",
    "send_thumbnails",
]

# numpy colours convert faster than tuples (this runs once per query)
GREEN = np.array([40, 200, 70, 255], dtype=np.uint8)
RED = np.array([230, 50, 50, 255], dtype=np.uint8)
LABEL_WHITE = np.array([245, 245, 245, 255], dtype=np.uint8)
_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


@dataclass(frozen=True)
class BatchTimes:
    """The ``query`` and ``utime`` values of a batch of queries (``seq[i]``, ``stamps[i]``)."""

    seq: npt.NDArray[np.int64]
    stamps: npt.NDArray[np.datetime64]

    def __call__(self, sel: npt.NDArray[np.int64] | slice = slice(None)) -> list[Any]:
        """Time columns of the selected queries, for ``send_columns``."""
        return [
            rr.TimeColumn(paths.QUERY_TIMELINE, sequence=self.seq[sel]),
            rr.TimeColumn(paths.UTIME_TIMELINE, timestamp=self.stamps[sel]),
        ]

    def set(self, rec: rr.RecordingStream, i: int) -> None:
        """Set ``rec``'s time to query ``i`` of the batch (for a single ``rec.log``)."""
        rec.set_time(paths.QUERY_TIMELINE, sequence=int(self.seq[i]))
        rec.set_time(paths.UTIME_TIMELINE, timestamp=self.stamps[i])


def metres_apart(
    database: SessionView, queries: SessionView, db_rows: npt.ArrayLike, q_rows: npt.ArrayLike
) -> npt.NDArray[np.float64]:
    """Metres between each database row and its query row (both sessions share a local frame)."""
    d = np.asarray(db_rows, dtype=np.int64)
    q = np.asarray(q_rows, dtype=np.int64)
    dx = np.asarray(database.x_north, dtype=np.float64)[d] - np.asarray(queries.x_north, dtype=np.float64)[q]
    dy = np.asarray(database.y_east, dtype=np.float64)[d] - np.asarray(queries.y_east, dtype=np.float64)[q]
    out: npt.NDArray[np.float64] = np.hypot(dx, dy)
    return out


def metres(value: float) -> str:
    """``12 m`` / ``1.2 km`` / ``0.4 m``: a distance in metres, short."""
    if value != value:
        return "? m"
    if value >= 9999.5:
        return f"{value / 1000:.0f} km"
    return f"{value:.0f} m" if value >= 9.95 else f"{value:.1f} m"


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


def frame_size(data: bytes) -> tuple[float, float]:
    """A JPEG's ``(width, height)``, decoding it (at 1/8) only when its header is unusual."""
    size = jpeg_size(data)
    if size is None:
        img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_REDUCED_GRAYSCALE_8)
        size = (8 * img.shape[1], 8 * img.shape[0]) if img is not None else (1, 1)
    return float(size[0]), float(size[1])


#: height of one caption line under an image, as a fraction of the image's height: a match's
#: thumbnail (views about 130 pixels high) and the query (about 330)
LINE_THUMB = 0.17
LINE_QUERY = 0.07


def caption_boxes(
    wh: npt.NDArray[np.float64], lines: int, line: float = LINE_THUMB, beside: bool = True
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """``(box_wh, anchors)``: each image's frame grown to hold its caption, and where the caption
    (drawn below a point) starts. With ``beside`` a portrait image gets it beside (the match
    views are wider than high), any other under; either way off the image."""
    w, h = wh[:, 0], wh[:, 1]
    portrait = (h > 1.05 * w) & beside
    side = 1.15 * h  # the column beside a portrait image
    under = h * (1.0 + line * lines + 0.04)
    box = np.stack([np.where(portrait, w + side, w), np.where(portrait, h, under)], axis=1)
    anchors = np.stack(
        [np.where(portrait, w + side / 2.0, w / 2.0), np.where(portrait, h * 0.3, h * 1.02)], axis=1
    )
    return box, anchors


def frame_columns(
    wh: npt.NDArray[np.float64],
    labels: list[str],
    line: float = LINE_THUMB,
    *,
    colors: npt.NDArray[np.uint8] | None = None,
    cls: npt.NDArray[np.uint16] | None = None,
    beside: bool = True,
) -> list[Any]:
    """A box around each image and its caption, and the caption as the label of a point off the
    image (see :func:`caption_boxes`; the viewer does not draw a Boxes2D label over an image, and
    draws a point's label just below the point)."""
    lines = max((lb.count("\n") + 1 for lb in labels), default=1)
    box, anchors = caption_boxes(wh, lines, line, beside)
    boxes = rr.Boxes2D.columns(centers=box / 2.0, half_sizes=box / 2.0, colors=colors, class_ids=cls)
    points = rr.Points2D.columns(positions=anchors, labels=labels)  # white text: static style
    return [*boxes, *points]


def log_frame_style(rec: rr.RecordingStream, frames: Sequence[str]) -> None:
    """The static style of labelled frames: a thick box, and white label text on an invisible point."""
    for frame in frames:
        rec.log(
            frame,
            rr.Boxes2D.from_fields(radii=-3.0),
            rr.Points2D.from_fields(radii=0.0, show_labels=True, colors=LABEL_WHITE),
            static=True,
        )


def send_thumbnails(
    rec: rr.RecordingStream,
    entity: str,
    times: list[Any],
    ths: Sequence[Thumbnail],
    labels: list[str],
    colors: npt.NDArray[np.uint8],
) -> None:
    """``entity/image`` (the thumbnails) and ``entity/frame`` (their labelled, coloured boxes)."""
    rec.send_columns(
        f"{entity}/image",
        times,
        rr.EncodedImage.columns(blob=[t.jpeg for t in ths], media_type=["image/jpeg"] * len(ths)),
    )
    twh = np.array([[t.width, t.height] for t in ths], dtype=np.float64).reshape(-1, 2)
    rec.send_columns(f"{entity}/frame", times, frame_columns(twh, labels, colors=colors))
