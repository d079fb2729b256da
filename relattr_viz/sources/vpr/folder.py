"""Finding VPR image folders: the downloader's tree ``<dataset>/images/<split>/{database,queries}``.

A *VPR folder* is a folder of images named ``@...@.ext`` (:mod:`relattr_viz.sources.vpr.names`); it is
one session. A *dataset root* (``<dataset>``, ``<dataset>/images`` or ``<dataset>/images/<split>``)
holds several such folders; convert reads one at a time and says which ones there are.
Nothing here writes into a folder.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from relattr_viz.errors import DatasetError, printable
from relattr_viz.sources.vpr.names import VprName, is_vpr_name, parse_name

__all__ = [
    "VPR_ROLES",
    "check_not_dataset_root",
    "default_session_name",
    "detect_folder",
    "find_session_folders",
    "list_images",
    "looks_like_vpr_folder",
]

VPR_ROLES = ("database", "queries")


def _entries(folder: Path) -> list[os.DirEntry[str]]:
    try:
        with os.scandir(folder) as it:
            return list(it)
    except FileNotFoundError as exc:
        raise DatasetError("folder not found", folder) from exc
    except NotADirectoryError as exc:
        raise DatasetError("is not a folder", folder) from exc
    except OSError as exc:
        raise DatasetError(f"cannot list the folder: {exc.strerror or exc}", folder) from exc


def _is_file(entry: os.DirEntry[str]) -> bool:
    try:
        return entry.is_file()
    except OSError:
        return False


def looks_like_vpr_folder(folder: Path) -> bool:
    """Whether ``folder`` holds at least one file with a VPR image name."""
    try:
        with os.scandir(folder) as it:
            return any(is_vpr_name(e.name) and _is_file(e) for e in it)
    except OSError:
        return False


def find_session_folders(root: Path) -> list[Path]:
    """The ``database`` / ``queries`` folders under a dataset root, ``<root>/images`` or a split."""
    root = Path(root)
    found: list[Path] = []
    bases = [root]
    for sub in (root / "images", root):
        if sub.is_dir():
            with contextlib.suppress(OSError):
                bases += sorted(p for p in sub.iterdir() if p.is_dir())
    seen: set[Path] = set()
    for base in bases:
        for role in VPR_ROLES:
            p = base / role
            if p not in seen and p.is_dir():
                seen.add(p)
                found.append(p)
    return found


def check_not_dataset_root(folder: Path) -> None:
    """DatasetError listing the session folders when ``folder`` is a dataset root, not a session."""
    if looks_like_vpr_folder(folder):
        return
    subs = find_session_folders(folder)
    if subs:
        listed = ", ".join(printable(str(p)) for p in subs)
        raise DatasetError(
            f"is a VPR dataset root, not one session: convert one folder at a time, one of: {listed}",
            folder,
        )


def detect_folder(folder: Path) -> str:
    """``"vpr"`` or ``"nclt"`` for a folder given to convert; DatasetError for a VPR dataset root
    (listing its session folders) and for an empty folder."""
    check_not_dataset_root(folder)
    if looks_like_vpr_folder(folder):
        return "vpr"
    if not _entries(folder):
        raise DatasetError(
            "folder is empty: neither a VPR image folder (@UTM_east@UTM_north@...@.jpg names) "
            "nor an NCLT dataset root (images/, ground_truth/)",
            folder,
        )
    return "nclt"


def list_images(folder: Path) -> tuple[list[tuple[Path, VprName]], int]:
    """Every VPR-named image of ``folder`` with its parsed name (sorted by name), and the number
    of other entries (ignored). DatasetError names the first file whose name does not parse."""
    folder = Path(folder)
    if not folder.exists():
        raise DatasetError("VPR image folder not found", folder)
    entries = _entries(folder)
    if not entries:
        raise DatasetError("folder is empty: no images named @UTM_east@UTM_north@...@.jpg", folder)
    images: list[tuple[Path, VprName]] = []
    ignored = 0
    for e in sorted(entries, key=lambda x: x.name):
        if is_vpr_name(e.name) and _is_file(e):
            path = folder / e.name
            images.append((path, parse_name(e.name, path)))
        else:
            ignored += 1
    if not images:
        check_not_dataset_root(folder)
        raise DatasetError(
            f"no images named @UTM_east@UTM_north@...@.jpg here ({ignored} other entries)", folder
        )
    return images, ignored


def default_session_name(folder: Path) -> str:
    """A session name from the folder's path: ``<dataset>/<split>/<role>`` in the downloader's
    tree (``essex3in1/test/database``), else ``<parent>/<folder>``."""
    parts = Path(folder).resolve().parts
    if len(parts) >= 4 and parts[-3] == "images":
        name = f"{parts[-4]}/{parts[-2]}/{parts[-1]}"
    elif len(parts) >= 2:
        name = f"{parts[-2]}/{parts[-1]}" if parts[-2] not in ("/", "") else parts[-1]
    else:
        name = parts[-1] if parts else "vpr"
    return printable(name)
