"""The ``place-folders`` layout: place = subfolder, ``<root>/<place>/*.jpg``, or with condition
folders ``<root>/<place>/<condition>/*.jpg`` (one condition of every place is one session)."""

from __future__ import annotations

from pathlib import Path

from relattr_viz.errors import DatasetError, option_flag, printable
from relattr_viz.sources.vpr.layouts.scan import scan
from relattr_viz.sources.vpr.layouts.session import PlaceImage, PlaceLayoutSource

__all__ = ["place_folders_session", "refuse_part_of_place_folders"]


def place_folders_session(root: Path, dirs: list[str], condition: str) -> PlaceLayoutSource | None:
    """``<root>/<place>/[<condition>/]*.jpg`` with at least two places; None when it is not that."""
    direct, by_condition = _place_images(root, dirs)
    if by_condition and not direct:
        return _one_condition(root, by_condition, condition)
    if direct and len(direct) >= 2 and not by_condition:
        return _without_conditions(root, direct, condition)
    return None


def _place_images(
    root: Path, dirs: list[str]
) -> tuple[dict[str, list[str]], dict[str, dict[str, list[str]]]]:
    """The images of each subfolder (place) of ``root``: those directly in it, and those in each
    of its condition folders (condition -> place -> image names)."""
    direct: dict[str, list[str]] = {}
    by_condition: dict[str, dict[str, list[str]]] = {}
    for place in dirs:
        imgs, subs = scan(root / place)
        if imgs:
            direct[place] = imgs
        for sub in subs:
            sub_imgs, _ = scan(root / place / sub)
            if sub_imgs:
                by_condition.setdefault(sub, {})[place] = sub_imgs
    return direct, by_condition


def _one_condition(
    root: Path, by_condition: dict[str, dict[str, list[str]]], condition: str
) -> PlaceLayoutSource | None:
    """The session of ``condition`` (the only one where none is given) of places with condition
    folders; None with fewer than two places."""
    places = sorted({p for per in by_condition.values() for p in per})
    if len(places) < 2:
        return None
    conditions = sorted(by_condition)
    if not condition:
        if len(conditions) > 1:
            raise DatasetError(
                f"holds {len(places)} places (subfolders), each with condition folders "
                f"({', '.join(printable(c) for c in conditions[:8])}): one condition is one session; "
                f"give {option_flag('condition')} {printable(conditions[0])}",
                root,
            )
        condition = conditions[0]
    if condition not in by_condition:
        raise DatasetError(
            f"no place has a {printable(condition)!r} folder; the conditions are "
            f"{', '.join(printable(c) for c in conditions[:8])}",
            root,
        )
    chosen = by_condition[condition]
    files = [
        PlaceImage(root / p / condition / n, places.index(p), f"{p}/{condition}/{n}")
        for p in places
        for n in chosen.get(p, [])
    ]
    lacking = len(places) - len(chosen)
    notes = (f"{lacking} places have no {condition}/ folder",) if lacking else ()
    return PlaceLayoutSource(
        folder=root,
        root=root,
        session=printable(f"{root.resolve().name}/{condition}"),
        layout="place-folders",
        files=tuple(files),
        places=tuple(places),
        notes=notes,
    )


def _without_conditions(root: Path, direct: dict[str, list[str]], condition: str) -> PlaceLayoutSource:
    """The one session of places whose images lie directly in their folders."""
    if condition:
        raise DatasetError(
            "holds one folder of images per place, without condition folders: "
            f"{option_flag('condition')} does not apply",
            root,
        )
    places = sorted(direct)
    files = [PlaceImage(root / p / n, k, f"{p}/{n}") for k, p in enumerate(places) for n in direct[p]]
    return PlaceLayoutSource(
        folder=root,
        root=root,
        session=printable(root.resolve().name),
        layout="place-folders",
        files=tuple(files),
        places=tuple(places),
    )


def refuse_part_of_place_folders(folder: Path) -> None:
    """DatasetError when ``folder`` is one place's condition folder of a place = subfolder dataset."""
    place = folder.parent
    root = place.parent
    if root == place:
        return
    _, conditions = scan(place)
    here = {c for c in conditions if scan(place / c)[0]}

    def alike(p: str) -> bool:  # another place with this condition (and others of this place's)
        if p == place.name or not (root / p / folder.name).is_dir():
            return False
        return len(here) < 2 or len(here & set(scan(root / p)[1])) >= 2

    others = [p for p in scan(root)[1] if alike(p)]
    if len(others) >= 2:
        raise DatasetError(
            f"is the {printable(folder.name)!r} folder of one place ({printable(place.name)}) of a "
            f"place = subfolder dataset ({len(others) + 1} places); convert that condition of every "
            f"place at once: relattr-viz convert {printable(str(root))} {option_flag('condition')} "
            f"{printable(folder.name)}",
            folder,
        )
