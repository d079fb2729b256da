"""Which layout a folder is (:func:`detect_layout`), and the recognised layouts in one line
(:data:`LAYOUTS`, for the errors that refuse a folder)."""

from __future__ import annotations

from pathlib import Path

from relattr_viz.errors import option_flag
from relattr_viz.sources.vpr.layouts.place_folders import place_folders_session, refuse_part_of_place_folders
from relattr_viz.sources.vpr.layouts.same_name import same_name_session
from relattr_viz.sources.vpr.layouts.scan import scan
from relattr_viz.sources.vpr.layouts.session import PlaceLayoutSource
from relattr_viz.sources.vpr.layouts.vpr_bench import (
    GROUND_TRUTH_NAME,
    is_vpr_bench_session,
    vpr_bench_session,
)
from relattr_viz.sources.vpr.names import is_vpr_name

__all__ = ["LAYOUTS", "detect_layout"]

LAYOUTS = (
    "recognised layouts: an NCLT dataset root (images/, ground_truth/; with "
    f"{option_flag('session')} DATE); a VPR image folder (names @UTM_east@UTM_north@...@.jpg); "
    f"place = subfolder (<root>/<place>/[<condition>/]*.jpg, with {option_flag('condition')}); same "
    "file name = same place across condition folders (<root>/<condition>/<name>.jpg, e.g. Nordland, "
    f"GardensPoint); VPR-Bench (<root>/ref/, <root>/query/, <root>/{GROUND_TRUTH_NAME})"
)


def detect_layout(folder: Path, condition: str = "") -> PlaceLayoutSource | None:
    """The layout session at ``folder`` (see :mod:`relattr_viz.sources.vpr.layouts`), None when
    none is recognised.

    DatasetError when ``folder`` is part of a layout but not a session of it (one place's folder,
    a VPR-Bench root), naming what to convert instead.
    """
    folder = Path(folder)
    images, dirs = scan(folder)
    if (folder / GROUND_TRUTH_NAME).is_file() or (
        folder.name in ("ref", "query") and is_vpr_bench_session(folder)
    ):
        return vpr_bench_session(folder)
    if dirs and not images:
        found = place_folders_session(folder, dirs, condition)
        if found is not None:
            return found
    if images and not any(is_vpr_name(n) for n in images):
        refuse_part_of_place_folders(folder)
        return same_name_session(folder, images)
    return None
