"""How a converted session defines the positives of the whole-database protocol (its metadata
record's ``positives``), a word every layer shares:

- ``radius``: real positions (NCLT, ``@UTM@`` folders): the database frames within the positive
  radius of the query;
- ``place``: place identity (place = subfolder, same file name = same place): the database frames
  of the query's place;
- ``list``: a ground-truth list (VPR-Bench's ``.npy``): every database frame the query's list names.

Under ``place`` and ``list`` the positions are made up, so the radius and errors in metres mean
nothing (:func:`metric_positions`); each frame's place ids are stored on ``/positives``.
"""

from __future__ import annotations

from relattr_viz.errors import ConfigError

__all__ = [
    "LIST",
    "PLACE",
    "POSITIVE_KINDS",
    "RADIUS",
    "check_positives_kind",
    "describe_positives",
    "metric_positions",
]

RADIUS = "radius"
PLACE = "place"
LIST = "list"
#: the ways a converted session defines its positives
POSITIVE_KINDS = (RADIUS, PLACE, LIST)


def check_positives_kind(kind: str) -> None:
    """ConfigError unless ``kind`` is one of :data:`POSITIVE_KINDS`."""
    if kind not in POSITIVE_KINDS:
        raise ConfigError(f"positives must be one of {', '.join(POSITIVE_KINDS)}, got {kind!r}")


def metric_positions(kind: str) -> bool:
    """Whether positions are real under ``kind`` (errors in metres and the radius mean something)."""
    return kind == RADIUS


def describe_positives(kind: str, radius: float) -> str:
    """What a positive is, in a few words (tables, notes, recordings)."""
    if kind == PLACE:
        return "positives: the same place"
    if kind == LIST:
        return "positives: the ground-truth lists"
    return f"positives: within {radius:g} m"
