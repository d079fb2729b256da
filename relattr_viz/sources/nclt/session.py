"""Finding an NCLT session's files in the official layout.

    <root>/images/<date>/lb3/Cam<k>/<utime>.tiff      (unpacked images)
    <root>/images/<date>_lb3.tar.gz                    (the download, read as a stream)
    <root>/ground_truth/groundtruth_<date>.csv

The top-level variants ``<root>/<date>/lb3``, ``<root>/<date>_lb3.tar.gz`` and
``<root>/groundtruth_<date>.csv`` are accepted too. An explicit path always wins.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from relattr_viz.errors import DatasetError

if TYPE_CHECKING:
    from relattr_viz.conversion.options import ConvertOptions
    from relattr_viz.sources.types import OpenedSession, SessionReference

__all__ = ["SessionSource", "locate_session", "nclt_sessions"]

_DATE = re.compile(r"^\d{4}-\d{2}-\d{2}$")
_SESSION_ENTRY = re.compile(r"^(\d{4}-\d{2}-\d{2})(?:_lb3\.tar\.gz)?$")
#: the most session dates an error message lists
_LISTED = 8


@dataclass(frozen=True)
class SessionSource:
    """The files of one session: images (a folder or a tarball) and the ground truth."""

    session: str
    groundtruth: Path
    images_dir: Path | None = None
    tarball: Path | None = None

    @property
    def images(self) -> Path:
        p = self.images_dir if self.images_dir is not None else self.tarball
        assert p is not None  # guaranteed by locate_session
        return p

    def open(self, options: ConvertOptions, reference: SessionReference | None = None) -> OpenedSession:
        """The session's frames posed by its ground truth (:func:`.source.open_nclt`)."""
        from relattr_viz.sources.nclt.source import open_nclt

        return open_nclt(self, options, reference)

    def inputs(self) -> list[tuple[str, Path]]:
        """The ground truth and the images (folder or tarball), for the output-path checks."""
        found: list[tuple[str, Path]] = [("ground-truth file", self.groundtruth)]
        if self.images_dir is not None:
            found.append(("images folder", self.images_dir))
        if self.tarball is not None:
            found.append(("tarball", self.tarball))
        return found


def nclt_sessions(root: Path) -> list[str]:
    """Dates of the sessions whose images are under an NCLT root: ``images/<date>/lb3``,
    ``images/<date>_lb3.tar.gz``, or the same at the top level."""
    root = Path(root)
    found: set[str] = set()
    for folder in (root / "images", root):
        if not folder.is_dir():
            continue
        for entry in folder.iterdir():
            m = _SESSION_ENTRY.match(entry.name)
            if not m:
                continue
            if (entry.name.endswith(".tar.gz") and entry.is_file()) or (entry / "lb3").is_dir():
                found.add(m.group(1))
    return sorted(found)


def _sessions_found(root: Path) -> str:
    """What the root holds, for an error about a session it does not hold."""
    try:
        dates = nclt_sessions(root)
    except OSError:
        return "its sessions cannot be listed"
    if not dates:
        return "it holds no NCLT session (images/<date>/lb3 or images/<date>_lb3.tar.gz)"
    shown = ", ".join(dates[:_LISTED]) + (f", ... ({len(dates)} in all)" if len(dates) > _LISTED else "")
    return f"it holds {shown}"


def _session_folder(images: Path, session: str) -> Path:
    """``images`` itself, or its ``<session>`` subfolder when it holds one folder per session date.

    A folder of sessions (``images/``, holding ``<date>/lb3``) must hold ``session``: taking another
    date would convert frames that no ground-truth row of ``session`` can place.
    """
    if (images / session).is_dir():
        return images / session
    try:
        dates = sorted(p.name for p in images.iterdir() if _DATE.match(p.name) and p.is_dir())
    except OSError as exc:
        raise DatasetError(f"cannot list the images folder: {exc.strerror or exc}", images) from exc
    if dates:
        shown = ", ".join(dates[:5]) + (", ..." if len(dates) > 5 else "")
        raise DatasetError(f"holds sessions {shown} but not {session}", images)
    return images


def locate_session(
    root: Path | None,
    session: str,
    *,
    images: Path | None = None,
    tarball: Path | None = None,
    groundtruth: Path | None = None,
) -> SessionSource:
    """Resolve the image source and ground truth of ``session``; DatasetError says where it looked."""
    if not _DATE.match(session):
        raise DatasetError(f"session must be a date like 2012-08-04, got {session!r}")
    if images is not None and tarball is not None:
        raise DatasetError("give either an images folder or a tarball, not both")
    if root is not None and not Path(root).is_dir():
        raise DatasetError("dataset root is not a folder", root)

    images_dir: Path | None = None
    tar: Path | None = None
    if images is not None:
        if not Path(images).is_dir():
            raise DatasetError("images folder not found", images)
        images_dir = _session_folder(Path(images), session)
    elif tarball is not None:
        if not Path(tarball).is_file():
            raise DatasetError("tarball not found", tarball)
        tar = Path(tarball)
    else:
        if root is None:
            raise DatasetError("give a dataset root, an images folder or a tarball")
        root = Path(root)
        dirs = [root / "images" / session / "lb3", root / session / "lb3"]
        tars = [root / "images" / f"{session}_lb3.tar.gz", root / f"{session}_lb3.tar.gz"]
        images_dir = next((d for d in dirs if d.is_dir()), None)
        if images_dir is None:
            tar = next((t for t in tars if t.is_file()), None)
        if images_dir is None and tar is None:
            looked = ", ".join(str(p) for p in (*dirs, *tars))
            raise DatasetError(
                f"no images for session {session}; {_sessions_found(root)} (looked for {looked})", root
            )

    if groundtruth is not None:
        gt = Path(groundtruth)
        if not gt.is_file():
            raise DatasetError("ground-truth file not found", gt)
    else:
        if root is None:
            raise DatasetError(
                "is needed when no dataset root is given (the ground-truth file)", option="groundtruth"
            )
        root = Path(root)
        gts = [
            root / "ground_truth" / f"groundtruth_{session}.csv",
            root / f"groundtruth_{session}.csv",
        ]
        found = next((g for g in gts if g.is_file()), None)
        if found is None:
            looked = ", ".join(str(p) for p in gts)
            raise DatasetError(f"no ground truth for session {session} (looked for {looked})", root)
        gt = found
    return SessionSource(session=session, groundtruth=gt, images_dir=images_dir, tarball=tar)
