"""Finding an NCLT session's files in the official layout.

    <root>/images/<date>/lb3/Cam<k>/<utime>.tiff      (unpacked images)
    <root>/images/<date>_lb3.tar.gz                    (the download, read as a stream)
    <root>/ground_truth/groundtruth_<date>.csv

The top-level variants ``<root>/<date>/lb3``, ``<root>/<date>_lb3.tar.gz`` and
``<root>/groundtruth_<date>.csv`` are accepted too. An explicit path always wins.
"""

from __future__ import annotations

import re
from pathlib import Path

from relattr_viz.errors import DatasetError
from relattr_viz.sources.nclt.source import SessionSource

__all__ = ["locate_session", "nclt_sessions"]

_DATE = re.compile(r"^\d{4}-\d{2}-\d{2}$")
_SESSION_ENTRY = re.compile(r"^(\d{4}-\d{2}-\d{2})(?:_lb3\.tar\.gz)?$")
#: the most session dates an error message lists
_LISTED = 8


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
    images_dir, tar = _locate_images(root, session, images, tarball)
    gt = _locate_groundtruth(root, session, groundtruth)
    return SessionSource(session=session, groundtruth=gt, images_dir=images_dir, tarball=tar)


def _locate_images(
    root: Path | None, session: str, images: Path | None, tarball: Path | None
) -> tuple[Path | None, Path | None]:
    """``(images folder, tarball)`` of ``session``, one of them None: the given folder (or its
    ``<session>`` subfolder) or tarball, else the first of the layout's places under ``root``."""
    if images is not None:
        if not Path(images).is_dir():
            raise DatasetError("images folder not found", images)
        return _session_folder(Path(images), session), None
    if tarball is not None:
        if not Path(tarball).is_file():
            raise DatasetError("tarball not found", tarball)
        return None, Path(tarball)
    if root is None:
        raise DatasetError("give a dataset root, an images folder or a tarball")
    root = Path(root)
    dirs = [root / "images" / session / "lb3", root / session / "lb3"]
    tars = [root / "images" / f"{session}_lb3.tar.gz", root / f"{session}_lb3.tar.gz"]
    images_dir = next((d for d in dirs if d.is_dir()), None)
    if images_dir is not None:
        return images_dir, None
    tar = next((t for t in tars if t.is_file()), None)
    if tar is None:
        looked = ", ".join(str(p) for p in (*dirs, *tars))
        raise DatasetError(
            f"no images for session {session}; {_sessions_found(root)} (looked for {looked})", root
        )
    return None, tar


def _locate_groundtruth(root: Path | None, session: str, groundtruth: Path | None) -> Path:
    """The ground-truth file of ``session``: the given one, else the layout's under ``root``."""
    if groundtruth is not None:
        gt = Path(groundtruth)
        if not gt.is_file():
            raise DatasetError("ground-truth file not found", gt)
        return gt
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
    return found
