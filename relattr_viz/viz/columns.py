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

__all__ = [
    "GREEN",
    "LABEL_WHITE",
    "RED",
    "BatchTimes",
    "Thumbnail",
    "frame_columns",
    "frame_size",
    "jpeg_size",
    "log_frame_style",
    "make_thumbnail",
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


def frame_columns(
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
    rec.send_columns(f"{entity}/frame", times, frame_columns(twh, labels, 0.12, colors=colors))
