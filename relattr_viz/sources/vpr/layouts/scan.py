"""What a folder of a layout holds: its image files and its subfolders, each sorted by name."""

from __future__ import annotations

import os
from pathlib import Path, PurePath

from relattr_viz.sources.vpr.names import IMAGE_EXTENSIONS

__all__ = ["is_image", "scan", "stem"]


def is_image(name: str) -> bool:
    """Whether ``name`` is an image file the layouts read (a known extension, not hidden)."""
    return PurePath(name).suffix.lower() in IMAGE_EXTENSIONS and not name.startswith(".")


def scan(folder: Path) -> tuple[list[str], list[str]]:
    """(sorted image file names, sorted subfolder names) of ``folder``; empty when unreadable."""
    images: list[str] = []
    dirs: list[str] = []
    try:
        with os.scandir(folder) as it:
            for e in it:
                try:
                    if e.is_dir():
                        if not e.name.startswith("."):
                            dirs.append(e.name)
                    elif e.is_file() and is_image(e.name):
                        images.append(e.name)
                except OSError:
                    continue
    except OSError:
        return [], []
    return sorted(images), sorted(dirs)


def stem(name: str) -> str:
    """A file name without its extension: the place an image names in the same-name layouts."""
    return PurePath(name).stem
