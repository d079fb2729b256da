"""A VPR image folder as a session: poses, GPS fixes and times from the image names.

- Position: UTM east/north -> the local frame (x north, y east, z down = 0, metres) relative to a
  local origin: the centre of the folder's extent rounded to whole metres, or the origin of the
  session given as ``reference`` (``convert --grid-from DB.mcap``), so that a query session and
  its database share one frame. One UTM zone per folder (and per reference).
- Orientation: yaw = the compass heading where the name gives one (a compass heading is a yaw about
  z down from north towards east), the identity otherwise.
- GPS fix: the name's latitude/longitude where given, else the inverse UTM projection.
- Time: the timestamps of the names when every image has one and no two are equal; otherwise
  synthetic times one second apart from 1970-01-01T00:00:01 UTC (frames are keyed by time, so
  times must be unique). Order: by time, then by file name.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from relattr_viz.errors import ConfigError, DatasetError, McapFormatError, printable, shown
from relattr_viz.geo import UtmFrame, latlon_to_utm, utm_zone_of
from relattr_viz.grid import extent_bounds
from relattr_viz.limits import MAX_ABS_POSITION_M, MAX_FRAME_BYTES
from relattr_viz.sources.types import (
    SKIP_TOO_LARGE,
    UNUSED_BY_IMAGE_FOLDERS,
    OpenedSession,
    PosedFrame,
    RawFrame,
    ReadOptions,
    SessionReference,
    check_reference_format,
)
from relattr_viz.sources.vpr.folder import default_session_name, list_images
from relattr_viz.sources.vpr.names import VprName, is_vpr_name

__all__ = ["SYNTHETIC_STEP_US", "VprSource", "open_vpr_folder"]

SYNTHETIC_STEP_US = 1_000_000
#: GPS fixes from the names further than this from their UTM coordinates are reported
GPS_DISAGREEMENT_NOTE_M = 10.0


@dataclass(frozen=True)
class _Zone:
    zone: int | None
    northern: bool
    source: str  # "name", "latlon" (inferred from the names' latitude/longitude) or "none"
    hemisphere_assumed: bool


def _hemisphere(n: VprName) -> bool | None:
    if n.northern is not None:
        return n.northern
    if n.latitude is not None:
        return n.latitude >= 0
    return None


def _folder_zone(folder: Path, images: list[tuple[Path, VprName]]) -> _Zone:
    """The folder's one UTM zone; DatasetError naming two files in different zones."""
    first_zone: tuple[Path, int] | None = None
    first_hemi: tuple[Path, bool] | None = None
    for path, n in images:
        if n.zone is not None:
            if first_zone is None:
                first_zone = (path, n.zone)
            elif n.zone != first_zone[1]:
                raise DatasetError(
                    f"images in different UTM zones: {printable(first_zone[0].name)} (zone {first_zone[1]}) "
                    f"and {printable(path.name)} (zone {n.zone}); convert one zone at a time",
                    folder,
                )
        hemi = _hemisphere(n)
        if hemi is not None:
            if first_hemi is None:
                first_hemi = (path, hemi)
            elif hemi != first_hemi[1]:

                def side(h: bool) -> str:
                    return "northern" if h else "southern"

                raise DatasetError(
                    f"images in different UTM hemispheres: {printable(first_hemi[0].name)} "
                    f"({side(first_hemi[1])}) and {printable(path.name)} ({side(hemi)}); "
                    "convert one zone at a time",
                    folder,
                )
    northern = first_hemi[1] if first_hemi is not None else True
    if first_zone is not None:
        return _Zone(first_zone[1], northern, "name", first_hemi is None)
    with_ll = next((n for _, n in images if n.has_latlon), None)
    if with_ll is not None:
        assert with_ll.latitude is not None and with_ll.longitude is not None
        zone = utm_zone_of(with_ll.latitude, with_ll.longitude)
        return _Zone(zone, with_ll.latitude >= 0, "latlon", False)
    return _Zone(None, northern, "none", True)


def _times(images: list[tuple[Path, VprName]]) -> tuple[list[int], list[int], str, str]:
    """(order of the images, their utimes in that order, time source, why)."""
    names = [p.name for p, _ in images]
    stamps = [n.utime for _, n in images]
    missing = sum(t is None for t in stamps)
    unique = len({t for t in stamps if t is not None}) == len(stamps) - missing
    order = sorted(
        range(len(images)),
        key=lambda i: (stamps[i] is None, stamps[i] if stamps[i] is not None else 0, names[i]),
    )
    if missing == 0 and unique:
        return order, [t for t in (stamps[i] for i in order) if t is not None], "name", "from the names"
    why = (
        f"{missing} of {len(images)} names have no timestamp"
        if missing
        else "two or more names share a timestamp"
    )
    utimes = [(k + 1) * SYNTHETIC_STEP_US for k in range(len(order))]
    return order, utimes, "synthetic", f"synthetic, one second apart ({why})"


@dataclass(frozen=True)
class VprSource:
    """A VPR image folder, its names parsed (see :func:`open_vpr_folder`)."""

    folder: Path
    session: str
    files: tuple[tuple[Path, VprName], ...]
    ignored: int = 0
    #: entries with a VPR name that are no readable file (a folder, a dangling link), of ``ignored``
    not_files: tuple[str, ...] = ()

    @property
    def images(self) -> Path:
        return self.folder

    def inputs(self) -> list[tuple[str, Path]]:
        """The image folder (an output may neither be one of its images nor lie inside it)."""
        return [("VPR image folder", self.folder)]

    def open(self, options: ReadOptions, reference: SessionReference | None = None) -> OpenedSession:
        """Poses, fixes and times of every image (see the module docstring)."""
        if options.undistort_map is not None:
            raise ConfigError("applies to NCLT sessions only, not to a VPR folder", option="undistort_map")
        images = list(self.files)
        zone = _folder_zone(self.folder, images)
        east = np.array([n.east for _, n in images], dtype=np.float64)
        north = np.array([n.north for _, n in images], dtype=np.float64)
        if reference is not None:
            geo = self._shared_frame(reference, zone, images)
            origin_note = f"from {printable(str(reference.path))}"
        else:
            mid_e = round((float(east.min()) + float(east.max())) / 2)
            mid_n = round((float(north.min()) + float(north.max())) / 2)
            geo = UtmFrame(float(mid_e), float(mid_n), zone.zone, zone.northern)
            origin_note = "centre of this folder's extent"
        x, y = geo.to_local(east, north)
        self._check_extent(x, y, images, reference)
        order, utimes, time_source, time_note = _times(images)
        with_heading = sum(n.heading is not None for _, n in images)
        disagreement = self._gps_disagreement(images, geo)
        notes = [
            f"local frame: {geo.describe()} ({origin_note})",
            f"time: {time_note}",
            *self._notes(len(images), with_heading, disagreement, geo),
        ]
        metadata: dict[str, Any] = {
            "format": "vpr",
            "source_images": printable(str(self.folder)),
            "time_source": time_source,
            **_sources(images, with_heading, geo),
            "utm_zone_source": zone.source if reference is None else "reference",
            "local_origin_from": "this session" if reference is None else printable(str(reference.path)),
        }
        if disagreement is not None:
            metadata["gps_name_vs_utm_max_m"] = round(disagreement, 3)
        return OpenedSession(
            frames=_posed_frames(images, order, utimes, x, y),
            total=len(images),
            geo=geo,
            default_bounds=extent_bounds(x, y),
            camera=None,
            rotate_clockwise=False,
            default_scale=1.0,
            metadata=metadata,
            unused_options=UNUSED_BY_IMAGE_FOLDERS,
            notes=notes,
        )

    def _notes(self, count: int, with_heading: int, disagreement: float | None, geo: UtmFrame) -> list[str]:
        """The summary's lines on orientation, GPS and ignored entries."""
        notes = [
            "orientation: identity (no heading in the names)"
            if not with_heading
            else f"orientation: compass heading of {with_heading} of {count} images"
            + ("" if with_heading == count else ", identity for the others"),
        ]
        if disagreement is not None and disagreement > GPS_DISAGREEMENT_NOTE_M:
            notes.append(
                f"GPS: the names' latitude/longitude lie up to {disagreement:.0f} m from their UTM "
                "coordinates; the fixes keep the names' values, poses and classes use UTM"
            )
        if not geo.georeferenced:
            notes.append("GPS: no UTM zone and no latitude/longitude in the names: the map view stays empty")
        others = self.ignored - len(self.not_files)
        if self.not_files:
            notes.append(
                f"ignored {len(self.not_files)} entries with a VPR image name that are no readable file "
                f"(a folder or a dangling link), e.g. {shown(self.not_files[0])}"
            )
        if others > 0:
            notes.append(f"ignored {others} entries that are not VPR image names")
        return notes

    def _shared_frame(
        self, reference: SessionReference, zone: _Zone, images: list[tuple[Path, VprName]]
    ) -> UtmFrame:
        check_reference_format(reference, "vpr", "a VPR folder")
        geo = reference.geo
        if not isinstance(geo, UtmFrame):
            raise McapFormatError("holds no UTM local frame to share", reference.path)
        if zone.zone is not None and geo.zone is not None:
            mismatch = zone.zone != geo.zone or (
                not zone.hemisphere_assumed and zone.northern != geo.northern
            )
            if mismatch:
                example = next((p for p, n in images if n.zone is not None), images[0][0])
                here = f"{zone.zone}{'N' if zone.northern else 'S'}"
                raise DatasetError(
                    f"is in UTM zone {here} but {printable(str(reference.path))} (the session whose grid "
                    f"it shares) is in zone {geo.zone_label}: a session can share the grid of one in the "
                    "same zone only",
                    example,
                )
        return geo

    def _check_extent(
        self,
        x: npt.NDArray[np.float64],
        y: npt.NDArray[np.float64],
        images: list[tuple[Path, VprName]],
        reference: SessionReference | None,
    ) -> None:
        """Refuse images farther from the local origin than a session may reach (a wrong
        coordinate, names from several datasets, or a reference session elsewhere), naming the
        image farthest from the others (or from the reference's origin)."""
        if float(np.max(np.maximum(np.abs(x), np.abs(y)))) <= MAX_ABS_POSITION_M:
            return
        if reference is None:
            dist = np.hypot(x - np.median(x), y - np.median(y))
            what = "the median position of this folder's images"
        else:
            dist = np.hypot(x, y)
            what = f"the local origin of {printable(str(reference.path))} (the session whose grid it shares)"
        k = int(np.argmax(dist))
        raise DatasetError(
            f"lies {dist[k] / 1000:.0f} km from {what}; a session's images must lie within "
            f"{MAX_ABS_POSITION_M / 1000:.0f} km of its local origin: is a coordinate wrong, or are "
            "these images from several places?",
            images[k][0],
        )

    @staticmethod
    def _gps_disagreement(images: list[tuple[Path, VprName]], geo: UtmFrame) -> float | None:
        """Largest distance (m) between a name's latitude/longitude and its UTM coordinates."""
        if geo.zone is None:
            return None
        rows = [n for _, n in images if n.has_latlon]
        if not rows:
            return None
        lat = np.array([n.latitude for n in rows], dtype=np.float64)
        lon = np.array([n.longitude for n in rows], dtype=np.float64)
        e, nn, _, _ = latlon_to_utm(lat, lon, geo.zone)
        de = e - np.array([n.east for n in rows])
        dn = nn - np.array([n.north for n in rows])
        return float(np.max(np.hypot(de, dn)))


def _too_large(path: Path) -> bool:
    try:
        return path.stat().st_size > MAX_FRAME_BYTES
    except OSError:
        return False  # the worker reads it and counts the error


def open_vpr_folder(folder: Path, session: str | None = None) -> VprSource:
    """Read and check the names of a VPR image folder (nothing is decoded yet).

    DatasetError (naming the file) for a name that does not parse, an empty folder, a folder
    without VPR names, or a dataset root (listing its session folders).
    """
    folder = Path(folder)
    images, ignored = list_images(folder)
    name = session if session else default_session_name(folder)
    listed = {p.name for p, _ in images}
    not_files = tuple(
        printable(e.name) for e in sorted(folder.iterdir()) if is_vpr_name(e.name) and e.name not in listed
    )
    return VprSource(folder=folder, session=name, files=tuple(images), ignored=ignored, not_files=not_files)


def _sources(images: list[tuple[Path, VprName]], with_heading: int, geo: UtmFrame) -> dict[str, str]:
    """Where the poses' orientation and the GPS fixes come from (the metadata's entries)."""
    with_ll = sum(n.has_latlon for _, n in images)
    orientation = (
        "heading" if with_heading == len(images) else "identity" if not with_heading else "heading+identity"
    )
    fallback = "utm" if geo.georeferenced else "none"
    gps = "name" if with_ll == len(images) else fallback if not with_ll else f"name+{fallback}"
    return {"orientation": orientation, "gps_source": gps}


def _posed_frames(
    images: list[tuple[Path, VprName]],
    order: Sequence[int],
    utimes: Sequence[int],
    x: npt.NDArray[np.float64],
    y: npt.NDArray[np.float64],
) -> Iterator[PosedFrame]:
    """The images in time order (``order``, with their ``utimes``), posed at their local ``x, y``."""
    for k, i in enumerate(order):
        path, n = images[i]
        yaw = np.radians(n.heading) if n.heading is not None else 0.0
        quat = np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)], dtype=np.float64)
        ll = None
        if n.latitude is not None and n.longitude is not None:
            ll = (n.latitude, n.longitude)
        name = printable(path.name)
        raw = RawFrame(utime=utimes[k], source=printable(str(path)), path=path, name=name)
        if _too_large(path):  # never read: a huge file is no image (as for NCLT frames)
            raw = RawFrame(utime=utimes[k], source=raw.source, problem=SKIP_TOO_LARGE, name=name)
        yield PosedFrame(
            raw=raw,
            xyz=np.array([x[i], y[i], 0.0], dtype=np.float64),
            quat_xyzw=quat,
            latlon=ll,
        )
