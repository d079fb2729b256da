"""What a recording needs of one session: positions, classes, times and lazily read JPEGs."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from relattr_viz.errors import DatasetError
from relattr_viz.geo import NCLT_GEO, GeoReference
from relattr_viz.positive_kinds import RADIUS

if TYPE_CHECKING:
    from relattr_viz.runs.sessions import LoadedSession

__all__ = ["JpegReader", "SessionView", "session_view", "short_name"]

#: ``jpeg(rows) -> {row: jpeg bytes}`` for the requested rows of a session.
JpegReader = Callable[[Sequence[int]], dict[int, bytes]]


def short_name(name: str, width: int = 28) -> str:
    """``name`` cut to ``width`` characters in the middle (``@05432…@.jpg``), for captions."""
    if len(name) <= width:
        return name
    head = (width - 1) // 2
    return f"{name[:head]}…{name[len(name) - (width - 1 - head) :]}"


@dataclass(frozen=True)
class SessionView:
    """One session as the recording sees it; row ``i`` is row ``i`` of the protocol's DescriptorSet.

    ``utime`` in microseconds, ``x_north`` / ``y_east`` in metres of the session's local frame,
    ``class_id`` the place class (``-1`` outside the grid); ``jpeg`` reads images on demand.
    ``latlon`` (``(n, 2)``, NaN where unknown) is where the map view puts each row; when None it
    is computed from ``geo``, the local frame's place on the Earth. ``names`` (one per row, or
    None) says where each image came from (a VPR file name, ``Cam5/<utime>.tiff``).
    """

    name: str
    utime: npt.NDArray[np.int64]
    x_north: npt.NDArray[np.float64]
    y_east: npt.NDArray[np.float64]
    class_id: npt.NDArray[np.int32]
    jpeg: JpegReader
    geo: GeoReference = NCLT_GEO
    latlon: npt.NDArray[np.float64] | None = None
    names: tuple[str, ...] | None = None
    #: how the session defines its positives (:mod:`relattr_viz.positive_kinds`)
    positives: str = RADIUS

    def __post_init__(self) -> None:
        n = int(np.asarray(self.utime).shape[0]) if np.asarray(self.utime).ndim == 1 else -1
        if n < 0:
            raise DatasetError(
                f"session {self.name!r}: utime must be 1-D, got {np.asarray(self.utime).shape}"
            )
        for attr in ("x_north", "y_east", "class_id"):
            shape = np.asarray(getattr(self, attr)).shape
            if shape != (n,):
                raise DatasetError(f"session {self.name!r}: {attr} has shape {shape}, expected ({n},)")
        if self.latlon is not None and np.asarray(self.latlon).shape != (n, 2):
            shape = np.asarray(self.latlon).shape
            raise DatasetError(f"session {self.name!r}: latlon has shape {shape}, expected ({n}, 2)")
        if self.names is not None and len(self.names) != n:
            raise DatasetError(f"session {self.name!r}: {len(self.names)} names, expected {n}")

    def __len__(self) -> int:
        return int(np.asarray(self.utime).shape[0])

    def frame_name(self, row: int) -> str:
        """Where row ``row``'s image came from (its utime as text when the view has no names)."""
        return self.names[row] if self.names is not None else str(int(self.utime[row]))

    def lat_lon(self, rows: npt.ArrayLike | None = None) -> npt.NDArray[np.float64]:
        """``(k, 2)`` latitude and longitude of ``rows`` (all when None); NaN where unknown."""
        idx = np.arange(len(self)) if rows is None else np.asarray(rows, dtype=np.int64).reshape(-1)
        if self.latlon is not None:
            return np.asarray(self.latlon, dtype=np.float64)[idx]
        if not self.geo.georeferenced:
            return np.full((idx.size, 2), np.nan, dtype=np.float64)
        lat, lon, _ = self.geo.to_latlon(np.asarray(self.x_north)[idx], np.asarray(self.y_east)[idx])
        return np.stack([lat, lon], axis=1)

    def read_jpegs(self, rows: Sequence[int]) -> dict[int, bytes]:
        """The JPEGs of ``rows``; raises :class:`DatasetError` naming a row the reader did not return."""
        wanted = [int(r) for r in rows]
        if not wanted:
            return {}
        got = self.jpeg(wanted)
        missing = [r for r in wanted if r not in got]
        if missing:
            raise DatasetError(f"session {self.name!r}: no JPEG for row(s) {missing[:5]}")
        return got


def session_view(loaded: LoadedSession, role: str) -> SessionView:
    """The view of a session loaded by :func:`relattr_viz.runs.sessions.load_session`.

    ``role`` names it in the recording (``"database"`` / ``"queries"``); the JPEGs are read from
    its MCAP on demand, the positions on the map from its GPS channel.
    """
    ds = loaded.descriptors
    return SessionView(
        name=f"{loaded.session} ({role})",
        utime=np.asarray(ds.utime, dtype=np.int64),
        x_north=np.asarray(ds.x, dtype=np.float64),
        y_east=np.asarray(ds.y, dtype=np.float64),
        class_id=np.asarray(ds.classes, dtype=np.int32),
        jpeg=loaded.jpeg,
        geo=loaded.geo,
        latlon=loaded.latlon(),
        names=ds.names,
        positives=loaded.positives,
    )
