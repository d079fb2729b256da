"""The positives of a pair of converted sessions: what each session says of them (its metadata
record's ``positives`` and, by place, each frame's place ids on ``/positives``), and the check that
the two agree before any work (:func:`pair_positives`)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from relattr_viz.errors import ConfigError, McapFormatError, option_flag, printable
from relattr_viz.localization.positives import PlaceSets
from relattr_viz.mcapio.reader import FrameTable, PlaceIds
from relattr_viz.positive_kinds import LIST, POSITIVE_KINDS, RADIUS, metric_positions

__all__ = ["UNDEFINED", "pair_positives", "session_positives"]

#: a session whose positives cannot be defined (made-up positions without place ids)
UNDEFINED = ""


def session_positives(
    metadata: Mapping[str, Any], frames: FrameTable, ids: PlaceIds | None, path: Path
) -> tuple[str, PlaceSets | None]:
    """How a session defines its positives and, by place, its frames' place sets (row ``i``:
    frame ``i``). A file written before sessions said so: ``radius`` with real positions,
    :data:`UNDEFINED` with made-up ones."""
    kind = metadata.get("positives")
    if kind is None:
        made_up = metadata.get("positions") == "made-up"
        return (UNDEFINED if made_up else RADIUS), None
    if kind not in POSITIVE_KINDS:
        raise McapFormatError(
            f"metadata record: positives is {printable(str(kind))!r}, not one of {', '.join(POSITIVE_KINDS)}",
            path,
        )
    if metric_positions(str(kind)):
        return RADIUS, None
    if ids is None or not np.array_equal(ids.utime, frames.utime):
        raise McapFormatError(
            f"its positives are by {kind} but the /positives channel does not hold one message per frame",
            path,
        )
    sets = PlaceSets.from_lists(ids.ids, str(kind))
    places = metadata.get("places")
    if sets.ids.size and (not isinstance(places, list) or int(sets.ids.max()) >= len(places)):
        raise McapFormatError("/positives holds place ids beyond the metadata record's places", path)
    return str(kind), sets


def _what(kind: str) -> str:
    return {
        RADIUS: "by radius (real positions)",
        UNDEFINED: "undefined (made-up positions, no place ids)",
    }.get(kind, f"by {kind}")


def pair_positives(
    db: tuple[Path, str, Mapping[str, Any], PlaceSets | None],
    q: tuple[Path, str, Mapping[str, Any], PlaceSets | None],
) -> str:
    """The positives both sessions (path, kind, metadata, place sets) define; ConfigError naming
    both files when they disagree or cannot be defined."""
    (db_path, db_kind, db_md, db_sets), (q_path, q_kind, q_md, q_sets) = db, q
    both = f"{printable(str(db_path))} and {printable(str(q_path))}"
    if UNDEFINED in (db_kind, q_kind):
        which = db_path if db_kind == UNDEFINED else q_path
        raise ConfigError(
            f"the positives of {both} cannot be defined: {printable(str(which))} has made-up positions "
            "and no place ids (converted before sessions stored them); convert it again"
        )
    if db_kind != q_kind:
        raise ConfigError(
            f"the positives of {both} disagree: the database's are {_what(db_kind)}, the queries' "
            f"{_what(q_kind)}; convert both sessions from one dataset"
        )
    if db_kind == RADIUS:
        return RADIUS
    if db_md.get("places") != q_md.get("places"):
        raise ConfigError(
            f"the place ids of {both} come from different datasets (their places lists differ: "
            f"{len(db_md.get('places') or [])} vs {len(q_md.get('places') or [])} places); convert the "
            f"queries with {option_flag('grid_from')} the database"
        )
    if (
        db_kind == LIST
        and db_md.get("positives_side") == "references"
        and db_sets is not None
        and q_sets is not None
    ):
        _check_references(db_sets, q_sets, db_md, both)
    return db_kind


def _check_references(db_sets: PlaceSets, q_sets: PlaceSets, db_md: Mapping[str, Any], both: str) -> None:
    """Every reference a query's ground-truth list names is a frame of the database."""
    lacking = np.setdiff1d(np.unique(q_sets.ids), np.unique(db_sets.ids))
    if lacking.size:
        places = db_md.get("places") or []
        first = int(lacking[0])
        name = printable(str(places[first])) if first < len(places) else str(first)
        raise ConfigError(
            f"the ground-truth lists of {both} name {lacking.size} reference(s) the database lacks "
            f"(first: {name}); convert the whole ref/ folder as the database"
        )
