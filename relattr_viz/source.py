"""What convert reads: a dataset session as posed frames, whichever reader made them.

Two readers implement :class:`FrameSource`: an NCLT session (:class:`relattr_viz.nclt.SessionSource`,
poses interpolated in the ground truth) and a VPR image folder (:class:`relattr_viz.vpr.VprSource`,
poses from the image names). :func:`open_source` picks one from a path (``fmt="auto"``) or as told.
Convert (:mod:`relattr_viz.convert`) only sees the :class:`OpenedSession` a source opens into: one
:class:`PosedFrame` per stored image, in time order, each with a pose or the reason it has none.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Protocol

import numpy as np
import numpy.typing as npt

from relattr_viz.errors import ConfigError, DatasetError, McapFormatError
from relattr_viz.geo import GeoReference
from relattr_viz.grid import PlaceGrid
from relattr_viz.nclt.images import RawFrame

if TYPE_CHECKING:
    from relattr_viz.convert import ConvertOptions
    from relattr_viz.mcapio.encoding import CameraIntrinsics

__all__ = [
    "FORMATS",
    "FrameSource",
    "OpenedSession",
    "PosedFrame",
    "SessionReference",
    "open_source",
    "read_reference",
]

Format = Literal["auto", "nclt", "vpr"]
FORMATS: tuple[str, ...] = ("auto", "nclt", "vpr")


@dataclass(frozen=True)
class PosedFrame:
    """One stored image and its pose (x north, y east, z down; quaternion x, y, z, w), or ``skip``:
    why it has none (a reason that the summary counts)."""

    raw: RawFrame
    xyz: npt.NDArray[np.float64] | None = None
    quat_xyzw: npt.NDArray[np.float64] | None = None
    latlon: tuple[float, float] | None = None  # a GPS fix of its own; None: from the geo reference
    skip: str | None = None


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
    unused_options: frozenset[str] = frozenset()  # convert options that do not apply to it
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


class FrameSource(Protocol):
    """A session that convert can read (see the module docstring)."""

    @property
    def session(self) -> str: ...

    @property
    def images(self) -> Path:
        """Where the images are (for messages)."""
        ...

    def open(self, options: ConvertOptions, reference: SessionReference | None = None) -> OpenedSession:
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


def open_source(
    root: Path | None,
    fmt: str = "auto",
    *,
    session: str = "",
    images: Path | None = None,
    tarball: Path | None = None,
    groundtruth: Path | None = None,
    condition: str = "",
) -> FrameSource:
    """The session at ``root`` (an NCLT dataset root, a VPR image folder, or one of the layouts of
    :mod:`relattr_viz.vpr.layouts`) or given by its parts.

    ``fmt="auto"`` recognises a VPR folder by its ``@...@.ext`` image names; a VPR dataset root
    (holding ``images/<split>/database`` and ``queries``) is an error that lists those folders.
    NCLT needs ``session`` (a date); for VPR it is optional (default: from the folder's path).
    A folder that is none of these is an error that lists the recognised layouts.
    """
    from relattr_viz.nclt.session import locate_session
    from relattr_viz.vpr.folder import detect_folder, looks_like_vpr_folder
    from relattr_viz.vpr.layouts import LAYOUTS, detect_layout
    from relattr_viz.vpr.source import open_vpr_folder

    if fmt not in FORMATS:
        raise ConfigError(f"must be one of {', '.join(FORMATS)}, got {fmt!r}", option="format")
    nclt_parts = [
        name
        for name, v in (("images", images), ("tarball", tarball), ("groundtruth", groundtruth))
        if v is not None
    ]
    if fmt == "auto":
        fmt = "nclt"
        if root is None and not nclt_parts and not session:
            raise DatasetError(f"give the dataset to convert; {LAYOUTS}")
        if root is not None and not Path(root).exists() and not nclt_parts and not session:
            raise DatasetError("not found", root)
        if root is not None and Path(root).is_dir():
            # with NCLT parts given, ROOT may be any folder; a VPR folder is still a mistake
            vpr = looks_like_vpr_folder(Path(root)) if nclt_parts else detect_folder(Path(root)) == "vpr"
            fmt = "vpr" if vpr else "nclt"
            if fmt == "nclt" and not nclt_parts and not session and not _looks_like_nclt(Path(root)):
                layout = detect_layout(Path(root), condition)
                if layout is not None:
                    return layout
                raise DatasetError(f"is not a dataset that convert reads; {LAYOUTS}", root)
    if condition:
        raise ConfigError("applies to a place = subfolder dataset only", option="condition")
    if fmt == "vpr":
        if nclt_parts:
            raise ConfigError("applies to NCLT sessions only, not to a VPR folder", option=nclt_parts[0])
        if root is None:
            raise DatasetError("give the VPR image folder (e.g. <dataset>/images/test/database)")
        return open_vpr_folder(Path(root), session=session or None)
    if not session:
        raise ConfigError("is required for an NCLT session: its date, e.g. 2012-08-04", option="session")
    return locate_session(root, session, images=images, tarball=tarball, groundtruth=groundtruth)


def _looks_like_nclt(root: Path) -> bool:
    """Whether ``root`` has an NCLT dataset's folders or lb3 tarballs (then it needs a date)."""
    if (root / "images").is_dir() or (root / "ground_truth").is_dir():
        return True
    try:
        return any(p.name.endswith("_lb3.tar.gz") for p in root.iterdir())
    except OSError:
        return False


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
