"""A session of a layout without positions (:class:`PlaceLayoutSource`, which every layout of
:mod:`relattr_viz.sources.vpr.layouts` gives): one made-up cell per place, synthetic times, no GPS."""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from relattr_viz.errors import ConfigError, DatasetError, printable
from relattr_viz.geo import UtmFrame
from relattr_viz.grid import PlaceGrid
from relattr_viz.limits import MAX_FRAME_BYTES
from relattr_viz.positive_kinds import LIST, PLACE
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

__all__ = ["CELL_M", "STEP_US", "PlaceImage", "PlaceLayoutSource", "made_up_grid"]

#: side of a made-up cell (metres): one place per cell
CELL_M = 10.0
#: the synthetic time step between a session's frames (microseconds)
STEP_US = 1_000_000


#: what a session's positives are, for its summary
_POSITIVES = {PLACE: "the same place", LIST: "every reference of the ground-truth list"}


@dataclass(frozen=True)
class PlaceImage:
    """One image of a session and the index of its place among the dataset's places;
    ``references``: every place that is correct for it (a VPR-Bench query's ground-truth list),
    empty when that is its own place only."""

    path: Path
    place: int
    name: str  # relative to the session folder (or root), as stored in the MCAP
    references: tuple[int, ...] = ()

    @property
    def positive_places(self) -> tuple[int, ...]:
        """The places (dataset indices) that define its positives."""
        return self.references or (self.place,)


def made_up_grid(places: int) -> PlaceGrid:
    """The grid of ``places`` made-up cells: as square as it can be, :data:`CELL_M` a side."""
    cols = max(1, math.ceil(math.sqrt(places)))
    rows = max(1, math.ceil(places / cols))
    return PlaceGrid(0.0, cols * CELL_M, 0.0, rows * CELL_M, cols, rows)


def _made_up_position(place: int, grid: PlaceGrid) -> tuple[float, float]:
    """(x north, y east) of the centre of cell ``place``."""
    row, col = divmod(place, grid.cols)
    return ((row + 0.5) * CELL_M, (col + 0.5) * CELL_M)


@dataclass(frozen=True)
class _Placing:
    """Where a session's places go: each place's cell index, all the places in cell order, the
    grid, and whose places they are (for the notes)."""

    index: dict[str, int]
    places: tuple[str, ...]
    grid: PlaceGrid
    origin: str


@dataclass(frozen=True)
class PlaceLayoutSource:
    """A session of one of the layouts (see :mod:`relattr_viz.sources.vpr.layouts`)."""

    folder: Path  # the session's images (for messages)
    root: Path  # the dataset root that the layout was recognised in
    session: str
    layout: str
    files: tuple[PlaceImage, ...]
    places: tuple[str, ...]
    notes: tuple[str, ...] = ()
    skipped: tuple[tuple[Path, str], ...] = ()  # images that are seen but not kept, with the reason
    positives: str = PLACE  # LIST: a ground-truth list gives each query its correct places
    side: str = ""  # of a ground-truth list's dataset: "references" or "queries"

    @property
    def images(self) -> Path:
        return self.folder

    def inputs(self) -> list[tuple[str, Path]]:
        return [("image folder", self.root)]

    def open(self, options: ReadOptions, reference: SessionReference | None = None) -> OpenedSession:
        """Made-up positions (one cell per place), synthetic times, no GPS."""
        if options.undistort_map is not None:
            raise ConfigError("applies to NCLT sessions only, not to an image folder", option="undistort_map")
        placing = self._placing(reference)
        own = [placing.index[self.places[f.place]] for f in self.files]
        seen = len(set(own))
        notes = [
            f"layout: {self.layout} ({seen} places here, {len(placing.places)} in all)",
            f"positions: made up, the layout has none: each place its own {CELL_M:g} m cell and a "
            f"position at its centre, in the order of {placing.origin}",
            "time: synthetic, one second apart",
            f"positives (whole database): {_POSITIVES[self.positives]}, each frame's place ids on /positives",
            *self.notes,
        ]
        metadata: dict[str, Any] = {
            "format": "vpr",
            "layout": self.layout,
            "positions": "made-up",
            "places": list(placing.places),
            "source_images": printable(str(self.folder)),
            "time_source": "synthetic",
            "orientation": "identity",
            "gps_source": "none",
            "local_origin_from": "this session" if reference is None else printable(str(reference.path)),
        }
        if self.side:
            metadata["positives_side"] = self.side
        grid = placing.grid
        return OpenedSession(
            frames=self._frames(own, grid, placing),
            total=len(self.files) + len(self.skipped),
            geo=UtmFrame(0.0, 0.0, None, True),
            default_bounds=(grid.east_min, grid.east_max, grid.north_min, grid.north_max),
            default_grid=grid,
            metadata=metadata,
            unused_options=UNUSED_BY_IMAGE_FOLDERS,
            notes=notes,
            place_labels=True,
            positives=self.positives,
        )

    def _placing(self, reference: SessionReference | None) -> _Placing:
        """This dataset's places on its own made-up grid, or (``reference``) the reference's places
        and grid, which must hold every place of this session."""
        if reference is None:
            index = {name: k for k, name in enumerate(self.places)}
            return _Placing(index, self.places, made_up_grid(len(self.places)), "this dataset's places")
        check_reference_format(reference, "vpr", "an image folder")
        theirs = reference.metadata.get("places")
        if reference.metadata.get("positions") != "made-up" or not isinstance(theirs, list):
            raise DatasetError(
                f"{printable(str(reference.path))} has real positions, so its grid cannot place the "
                f"images of a {self.layout} layout; convert both sessions from one layout",
                self.folder,
            )
        theirs_index = {str(n): k for k, n in enumerate(theirs)}
        mine = {self.places[k] for f in self.files for k in f.positive_places}
        missing = [p for p in mine if p not in theirs_index]
        if missing:
            raise DatasetError(
                f"{len(missing)} place(s) are not among the {len(theirs)} places of "
                f"{printable(str(reference.path))} (first: {printable(sorted(missing)[0])})",
                self.folder,
            )
        places = tuple(str(n) for n in theirs)
        return _Placing(
            theirs_index, places, reference.grid, f"the places of {printable(str(reference.path))}"
        )

    def _frames(self, own: Sequence[int], grid: PlaceGrid, placing: _Placing) -> Iterator[PosedFrame]:
        """Each kept image at its place's made-up position with the place ids of its positives
        (indices into ``placing.places``), then each skipped one with its reason."""
        quat = np.array([0.0, 0.0, 0.0, 1.0], dtype=np.float64)
        k = 0
        for f, place in zip(self.files, own, strict=True):
            k += 1
            x, y = _made_up_position(place, grid)
            raw = RawFrame(utime=k * STEP_US, source=printable(str(f.path)), path=f.path, name=f.name)
            if _too_large(f.path):
                raw = RawFrame(utime=k * STEP_US, source=raw.source, problem=SKIP_TOO_LARGE, name=f.name)
            ids = tuple(sorted(placing.index[self.places[p]] for p in f.positive_places))
            yield PosedFrame(raw=raw, xyz=np.array([x, y, 0.0], dtype=np.float64), quat_xyzw=quat, places=ids)
        for path, why in self.skipped:
            k += 1
            raw = RawFrame(utime=k * STEP_US, source=printable(str(path)), path=path, name=path.name)
            yield PosedFrame(raw=raw, skip=why)


def _too_large(path: Path) -> bool:
    """Whether the file at ``path`` is larger than a frame can be (unreadable: not known, False)."""
    try:
        return path.stat().st_size > MAX_FRAME_BYTES
    except OSError:
        return False
