"""What every dataset reader is asked and gives: the options it reads by (:class:`ReadOptions`),
one :class:`PosedFrame` per stored image (its :class:`RawFrame` and pose, or the reason it has
none) in an :class:`OpenedSession`, the :class:`FrameSource` protocol readers implement, and the
skip reasons a summary counts."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import numpy.typing as npt

from relattr_viz.errors import ConfigError, McapFormatError
from relattr_viz.geo import GeoReference
from relattr_viz.grid import PlaceGrid
from relattr_viz.limits import MAX_FRAME_BYTES, MAX_GAP_S
from relattr_viz.positive_kinds import RADIUS

if TYPE_CHECKING:
    from relattr_viz.mcapio.encoding import CameraIntrinsics

__all__ = [
    "SKIP_DUPLICATE",
    "SKIP_GAP",
    "SKIP_OUTSIDE",
    "SKIP_SUBSAMPLED",
    "SKIP_TOO_LARGE",
    "SKIP_UNREADABLE",
    "UNUSED_BY_IMAGE_FOLDERS",
    "FrameSource",
    "OpenedSession",
    "PosedFrame",
    "RawFrame",
    "ReadOptions",
    "SessionReference",
    "check_camera",
    "check_max_gap_s",
    "check_reference_format",
    "read_reference",
]


def check_camera(camera: int) -> None:
    """The Ladybug3 camera is one of its six, 0..5 (ConfigError naming ``camera``)."""
    if camera not in range(6):
        raise ConfigError(f"must be 0..5, got {camera}", option="camera")


def check_max_gap_s(max_gap_s: float) -> None:
    """The ground-truth gap tolerance is finite, positive and at most ``MAX_GAP_S`` seconds."""
    if not (math.isfinite(max_gap_s) and 0 < max_gap_s <= MAX_GAP_S):
        raise ConfigError(f"must be in (0, {MAX_GAP_S:g}] seconds, got {max_gap_s}", option="max_gap_s")


@dataclass(frozen=True)
class ReadOptions:
    """How a reader reads a session; all three apply to NCLT only. ``camera``: which Ladybug3
    camera's frames; ``undistort_map``: the NCLT ``U2D_Cam<k>`` map to undistort them with (None:
    left distorted); ``max_gap_s``: the longest ground-truth gap a frame is posed across."""

    camera: int = 5
    undistort_map: Path | None = None
    max_gap_s: float = 1.0

    def validate(self) -> None:
        """ConfigError (naming the field) for a value no reader can use."""
        check_camera(self.camera)
        check_max_gap_s(self.max_gap_s)


#: the reader options that an image folder (VPR names or a place layout) has no use for
UNUSED_BY_IMAGE_FOLDERS: frozenset[str] = frozenset({"camera", "undistort_map", "max_gap_s"})


@dataclass(frozen=True)
class PosedFrame:
    """One stored image and its pose (x north, y east, z down; quaternion x, y, z, w), or ``skip``:
    why it has none (a reason that the summary counts)."""

    raw: RawFrame
    xyz: npt.NDArray[np.float64] | None = None
    quat_xyzw: npt.NDArray[np.float64] | None = None
    latlon: tuple[float, float] | None = None  # a GPS fix of its own; None: from the geo reference
    skip: str | None = None
    #: the place ids that define its positives (indices into the metadata's ``places``), where the
    #: session's ``positives`` are by place: its own place, or every correct reference of a query
    places: tuple[int, ...] = ()


@dataclass
class OpenedSession:
    """A source ready to be read: its frames (a single pass) and what convert stores beside them."""

    frames: Iterator[PosedFrame]
    total: int | None  # number of frames, when known before reading them
    geo: GeoReference
    default_bounds: tuple[float, float, float, float]  # east_min, east_max, north_min, north_max
    camera: int | None = None  # the Ladybug3 camera, None for other images
    rotate_clockwise: bool = False  # NCLT frames are stored on their side
    default_scale: float = 1.0
    metadata: dict[str, Any] = field(default_factory=dict)  # the source's entries of the record
    unused_options: frozenset[str] = frozenset()  # options (field names) that do not apply to it
    notes: list[str] = field(default_factory=list)  # lines for the closing summary
    groundtruth_rows: int = 0
    #: the pinhole model of the written images (``/camera/camera_info``), where the source knows it
    intrinsics: CameraIntrinsics | None = None
    groundtruth_fixes: dict[str, int] = field(default_factory=dict)
    #: why no frame was written, in the source's terms, from the frames seen and the skip counts
    #: (called only then, after every frame was read); None: convert's own wording
    why_empty: Callable[[int, Mapping[str, int]], str] | None = None
    #: the grid to use when none is asked for (None: the default spec over ``default_bounds``)
    default_grid: PlaceGrid | None = None
    #: whether each position is a labelled place (made-up positions): convert then warns when
    #: the grid puts several places in one cell
    place_labels: bool = False
    #: how the whole-database positives are defined (:mod:`relattr_viz.positive_kinds`): by radius
    #: (real positions), or by each frame's ``places`` ("place", "list")
    positives: str = RADIUS


class FrameSource(Protocol):
    """A session that convert can read (see the module docstring)."""

    @property
    def session(self) -> str: ...

    @property
    def images(self) -> Path:
        """Where the images are (for messages)."""
        ...

    def open(self, options: ReadOptions, reference: SessionReference | None = None) -> OpenedSession:
        """Frames and metadata; ``reference`` (``--grid-from``) is the session whose local frame
        this one must share. Fails early (DatasetError) on bad input."""
        ...

    def inputs(self) -> list[tuple[str, Path]]:
        """Every file or folder this source reads, as ``(what, path)`` for messages: convert
        refuses an output that is, or lies inside, one of them (see ``check_distinct``)."""
        ...


@dataclass(frozen=True)
class SessionReference:
    """The grid and local frame of a converted session, for another session to share."""

    path: Path
    session: str
    grid: PlaceGrid
    geo: GeoReference
    format: str
    metadata: Mapping[str, Any] = field(default_factory=dict)


def read_reference(path: Path) -> SessionReference:
    """The grid and local frame stored in a converted session's MCAP (``convert --grid-from``)."""
    from relattr_viz.mcapio.reader import SessionReader

    with SessionReader(Path(path)) as reader:
        info = reader.info
        return SessionReference(
            path=Path(path),
            session=info.session,
            grid=info.grid,
            geo=info.geo,
            format=info.format,
            metadata=info.metadata,
        )


def check_reference_format(reference: SessionReference, fmt: str, what: str) -> None:
    """Refuse to share the local frame of a session of another format."""
    if reference.format != fmt:

        def named(f: str) -> str:
            return f"an {f.upper()}" if f == "nclt" else f"a {f.upper()}"

        raise McapFormatError(
            f"is {named(reference.format)} session, so its grid and local frame cannot be shared with "
            f"{what}; give {named(fmt)} session",
            reference.path,
            option="grid_from",
        )


SKIP_TOO_LARGE = f"file larger than a frame can be ({MAX_FRAME_BYTES // (1024 * 1024)} MB), not read"


@dataclass(frozen=True)
class RawFrame:
    """One stored image: its time, where it came from, and either a path or the bytes.

    ``problem`` (a skip reason) marks a frame that is not read at all: it has neither. ``name`` is
    the frame's name as a user finds it again (an NCLT frame's ``Cam<k>/<utime>.tiff``, a VPR
    image's file name relative to its folder); stored in the MCAP with the frame.
    """

    utime: int
    source: str
    path: Path | None = None
    data: bytes | None = None
    problem: str | None = None
    name: str = ""


SKIP_OUTSIDE = "no pose: outside the ground-truth time span"


SKIP_GAP = "no pose: ground-truth gap longer than the tolerance"


SKIP_UNREADABLE = "unreadable or undecodable image"


SKIP_SUBSAMPLED = "dropped by subsampling"


SKIP_DUPLICATE = "duplicate utime (an earlier file has the same time; the first is kept)"
