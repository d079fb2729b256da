"""Which reader reads a path: :func:`open_source` picks the NCLT reader, the VPR folder reader or
one of the layouts of :mod:`relattr_viz.sources.vpr.layouts` (``fmt="auto"``) or the one named.
The readers are imported when a path is opened, one way: no reader imports the registry."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from relattr_viz.errors import ConfigError, DatasetError
from relattr_viz.sources.types import FrameSource

__all__ = ["FORMATS", "Format", "open_source"]


Format = Literal["auto", "nclt", "vpr"]


FORMATS: tuple[str, ...] = ("auto", "nclt", "vpr")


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
    :mod:`relattr_viz.sources.vpr.layouts`) or given by its parts.

    ``fmt="auto"`` recognises a VPR folder by its ``@...@.ext`` image names; a VPR dataset root
    (holding ``images/<split>/database`` and ``queries``) is an error that lists those folders.
    NCLT needs ``session`` (a date); for VPR it is optional (default: from the folder's path).
    A folder that is none of these is an error that lists the recognised layouts.
    """
    from relattr_viz.sources.nclt.session import locate_session
    from relattr_viz.sources.vpr.folder import detect_folder, looks_like_vpr_folder
    from relattr_viz.sources.vpr.layouts import LAYOUTS, detect_layout
    from relattr_viz.sources.vpr.source import open_vpr_folder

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
