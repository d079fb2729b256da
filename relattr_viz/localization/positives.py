"""Place positives of the whole-database protocol, for sessions whose positives are ``place`` or
``list`` (:mod:`relattr_viz.positive_kinds`; ``radius`` positives are :mod:`.wholedb_geometry`'s).

Both are one computation: each frame holds a set of place ids
(:class:`PlaceSets`; a database frame its own place, a query its place or every correct reference
of its list), and a database frame is a positive of a query when their sets share an id."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from relattr_viz.errors import ConfigError
from relattr_viz.positive_kinds import LIST, PLACE, RADIUS

__all__ = ["PlaceIndex", "PlaceSets", "kept_by_place", "place_index", "positives_of"]

I64 = npt.NDArray[np.int64]


@dataclass(frozen=True)
class PlaceSets:
    """Each row's set of place ids, in compressed rows: row ``i`` holds
    ``ids[offsets[i]:offsets[i + 1]]`` (sorted, distinct, each >= 0); ``kind``: what the ids are
    (``place``: each frame's place; ``list``: a query's ground-truth list)."""

    offsets: I64
    ids: I64
    kind: str = PLACE

    def __post_init__(self) -> None:
        off, ids = np.asarray(self.offsets), np.asarray(self.ids)
        if off.ndim != 1 or off.size < 1 or off[0] != 0 or off[-1] != ids.size or np.any(np.diff(off) < 0):
            raise ConfigError("place sets: offsets must rise from 0 to the number of ids")
        if ids.size and ids.min() < 0:
            raise ConfigError("place sets: place ids must be >= 0")
        if self.kind not in (PLACE, LIST):
            raise ConfigError(f"place sets: kind must be {PLACE} or {LIST}, got {self.kind!r}")

    @classmethod
    def from_lists(cls, lists: Sequence[Sequence[int]], kind: str = PLACE) -> PlaceSets:
        """From one sequence of place ids per row (duplicates dropped, sorted)."""
        rows = [np.unique(np.asarray(r, dtype=np.int64)) for r in lists]
        counts = np.array([r.size for r in rows], dtype=np.int64)
        offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        ids = np.concatenate(rows).astype(np.int64) if rows else np.zeros(0, np.int64)
        return cls(offsets, ids, kind)

    def __len__(self) -> int:
        return int(self.offsets.size - 1)

    @property
    def counts(self) -> I64:
        """How many ids each row holds."""
        out: I64 = np.diff(self.offsets).astype(np.int64)
        return out

    def row(self, i: int) -> I64:
        """The ids of row ``i``."""
        out: I64 = self.ids[self.offsets[i] : self.offsets[i + 1]]
        return out

    def take(self, rows: npt.ArrayLike) -> PlaceSets:
        """The sets of ``rows``, in that order."""
        r = np.asarray(rows, dtype=np.int64).reshape(-1)
        counts = self.counts[r]
        offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        starts = np.repeat(self.offsets[r], counts)
        within = np.arange(int(offsets[-1]), dtype=np.int64) - np.repeat(offsets[:-1], counts)
        return PlaceSets(offsets, self.ids[starts + within].astype(np.int64), self.kind)


class PlaceIndex:
    """The database side of place positives: for each place id, the database columns that hold it
    (columns count ``rows``, the database frames ranked)."""

    def __init__(self, database: PlaceSets, rows: npt.ArrayLike) -> None:
        sub = database.take(rows)
        self.n = len(sub)
        cols = np.repeat(np.arange(self.n, dtype=np.int64), sub.counts)
        order = np.argsort(sub.ids, kind="stable")
        self.ids: I64 = sub.ids[order]
        self.cols: I64 = cols[order]

    def held(self) -> set[int]:
        """Every place id that some database frame holds."""
        return {int(v) for v in np.unique(self.ids)}

    def positives(self, queries: PlaceSets) -> npt.NDArray[np.bool_]:
        """``(len(queries), n)``: whether database column ``j`` shares a place id with query ``i``."""
        out = np.zeros((len(queries), self.n), dtype=bool)
        qi = np.repeat(np.arange(len(queries), dtype=np.int64), queries.counts)
        lo = np.searchsorted(self.ids, queries.ids, side="left")
        n = np.searchsorted(self.ids, queries.ids, side="right") - lo
        total = int(n.sum())
        if total:
            ends = np.cumsum(n)
            within = np.arange(total, dtype=np.int64) - np.repeat(ends - n, n)
            out[np.repeat(qi, n), self.cols[np.repeat(lo, n) + within]] = True
        return out


def positives_of(database: PlaceSets | None, queries: PlaceSets | None) -> str:
    """The positives two sets define: by their place ids when both have them, else by radius."""
    if database is None or queries is None:
        return RADIUS
    if database.kind != queries.kind:
        raise ConfigError(f"the database's place ids are a {database.kind}, the queries' a {queries.kind}")
    return database.kind


def place_index(
    database: PlaceSets | None, queries: PlaceSets | None, db_rows: npt.ArrayLike, q_rows: npt.ArrayLike
) -> tuple[PlaceIndex, PlaceSets]:
    """The database's :class:`PlaceIndex` over ``db_rows`` and the place sets of ``q_rows``;
    ConfigError when either set lacks its place ids (a session that defines no place positives)."""
    if database is None or queries is None:
        which = "database" if database is None else "query"
        raise ConfigError(
            f"place or list positives need the place ids of both sessions; the {which} set has none"
        )
    return PlaceIndex(database, db_rows), queries.take(q_rows)


def kept_by_place(index: PlaceIndex, queries: PlaceSets, step: int) -> npt.NDArray[np.bool_]:
    """Which queries have a positive among the database columns of ``index``, a block at a time."""
    out = np.zeros(len(queries), dtype=bool)
    for s in range(0, len(queries), step):
        rows = np.arange(s, min(s + step, len(queries)), dtype=np.int64)
        out[rows] = index.positives(queries.take(rows)).any(axis=1)
    return out
