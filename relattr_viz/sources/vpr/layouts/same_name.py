"""The ``same-name`` layout: the same file name is the same place across condition folders,
``<root>/<condition>/<name>.jpg`` (Nordland's seasons, GardensPoint's ``day_left``/``night_right``)."""

from __future__ import annotations

from pathlib import Path

from relattr_viz.errors import printable
from relattr_viz.sources.vpr.layouts.scan import scan, stem
from relattr_viz.sources.vpr.layouts.session import PlaceImage, PlaceLayoutSource

__all__ = ["same_name_session"]


def same_name_session(folder: Path, images: list[str]) -> PlaceLayoutSource | None:
    """``<root>/<condition>/<name>``: this folder's names recur in a sibling condition folder."""
    root = folder.parent
    _, siblings = scan(root)
    stems = {stem(n) for n in images}
    all_stems = set(stems)
    matched = False
    for s in siblings:
        if s == folder.name:
            continue
        theirs, _ = scan(root / s)
        other = {stem(n) for n in theirs}
        if other and len(stems & other) * 2 >= min(len(stems), len(other)):
            matched = True
            all_stems |= other
    if not matched:
        return None
    places = sorted(all_stems)
    index = {p: k for k, p in enumerate(places)}
    files = [PlaceImage(folder / n, index[stem(n)], n) for n in images]
    return PlaceLayoutSource(
        folder=folder,
        root=folder,
        session=printable(f"{root.resolve().name}/{folder.name}"),
        layout="same-name",
        files=tuple(files),
        places=tuple(places),
    )
