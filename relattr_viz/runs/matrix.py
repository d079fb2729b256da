"""The long-term matrix of ``localize-many``: its sessions, its pairs and its JSON file.

:func:`collect_mcaps` finds the converted sessions named, :func:`read_entries` reads each one's
name, start time and grid (:class:`SessionEntry`), and :func:`resolve_pairs` picks the ordered
pairs (database session, query session) to localize: every pair on one place-class grid, or the
pairs named. Each pair's single-pair result (or why it failed) is a :class:`Cell`; a
:class:`MatrixRun` holds them all, and :func:`write_matrix` writes its JSON
(``schemas/localize-matrix.schema.json``): per method a matrix of mAP ± std and chance, rows the
database sessions and columns the query sessions, with the time gap between the two sessions of
every cell. A single pair is written in the single-pair shape of ``localize -o``.
"""

from __future__ import annotations

import datetime as _dt
import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from relattr_viz.atomic import atomic_write
from relattr_viz.errors import ConfigError, McapFormatError, option_flag, printable
from relattr_viz.localization import ProtocolConfig
from relattr_viz.mcapio.ros2.bag import is_bag_folder

__all__ = [
    "MADE_UP_BEFORE_US",
    "MATRIX_KIND",
    "MATRIX_SCHEMA_VERSION",
    "REASON_CHARS",
    "Cell",
    "MatrixRun",
    "SessionEntry",
    "collect_mcaps",
    "read_entries",
    "resolve_pairs",
    "short_reason",
    "write_matrix",
]


MATRIX_KIND = "relattr-viz localize matrix"


#: the layout of matrix.json (schemas/localize-matrix.schema.json); raised on any change
MATRIX_SCHEMA_VERSION = 1


_DAY_US = 86_400 * 1_000_000


#: a session that starts before this (1971-01-01) has made-up times: a VPR folder's frames are
#: numbered from 1970-01-01T00:00:01, one second apart, when their names carry no timestamp
MADE_UP_BEFORE_US = 365 * _DAY_US


#: the figures of each pair that the matrix JSON lays out as one grid per method
_GRID_KEYS = ("map_mean", "map_std", "chance_mean")


#: the longest failure reason shown (the whole one stays in matrix.json's ``detail``)
REASON_CHARS = 160


def short_reason(error: str) -> str:
    """One line of at most ``REASON_CHARS`` characters: the first line of ``error``, with every
    ``{...}`` dump (a grid's or a frame's fields) written as ``{…}`` and a ``({…} vs {…})``
    comparison dropped; a longer one keeps its start (the file) and its end (the verdict and the
    fix), with ``…`` between."""
    line = next((ln.strip() for ln in error.splitlines() if ln.strip()), "")
    while True:
        shorter = re.sub(r"\{(?:[^{}]|\{…\})*\}", "{…}", line)
        if shorter == line:
            break
        line = shorter
    line = re.sub(r"\s*\(\{…\} vs \{…\}\)", "", line)
    if len(line) <= REASON_CHARS:
        return line
    tail = REASON_CHARS // 3
    return line[: REASON_CHARS - tail - 1] + "…" + line[-tail:]


@dataclass(frozen=True)
class SessionEntry:
    """One converted session of the matrix; ``error`` when its file cannot be read."""

    path: Path
    session: str
    start_utime: int | None = None  # its first frame
    error: str | None = None
    grid: dict[str, Any] | None = None  # its place-class grid, as in its metadata

    @property
    def made_up_time(self) -> bool:
        """Whether the session's times are made up (see ``MADE_UP_BEFORE_US``)."""
        return self.start_utime is not None and self.start_utime < MADE_UP_BEFORE_US

    @property
    def start_utc(self) -> str | None:
        if self.start_utime is None:
            return None
        t = _dt.datetime.fromtimestamp(self.start_utime / 1e6, _dt.timezone.utc)
        return t.isoformat(timespec="seconds")

    def to_dict(self) -> dict[str, Any]:
        """The session in the matrix JSON: name, file, start, whether its times are real, grid."""
        return {
            "session": self.session,
            "path": str(self.path),
            "start_utc": self.start_utc,
            "times": "unknown" if self.start_utime is None else "made-up" if self.made_up_time else "real",
            "grid": self.grid,
            **({"error": short_reason(self.error)} if self.error else {}),
        }


@dataclass(frozen=True)
class Cell:
    """One (database, queries) pair: the single-pair results of ``localize``, or why it failed."""

    database: int  # index into MatrixRun.sessions
    queries: int
    result: dict[str, Any] | None = None  # LocalizeRun.to_dict()
    error: str | None = None


@dataclass(frozen=True)
class MatrixRun:
    sessions: tuple[SessionEntry, ...]
    cells: tuple[Cell, ...]
    config: ProtocolConfig
    seconds: float

    @property
    def failed(self) -> list[Cell]:
        return [c for c in self.cells if c.error is not None]

    def gap_days(self, cell: Cell) -> float | None:
        """Start of the query session minus start of the database session, in days; None when
        either start is unknown or made up (:attr:`SessionEntry.made_up_time`)."""
        db, q = self.sessions[cell.database], self.sessions[cell.queries]
        a, b = db.start_utime, q.start_utime
        if a is None or b is None or db.made_up_time or q.made_up_time:
            return None
        return (b - a) / _DAY_US

    def to_dict(self) -> dict[str, Any]:
        """The matrix JSON (see the module docstring); a single pair: ``localize``'s own shape."""
        if len(self.cells) == 1 and self.cells[0].result is not None:
            return self.cells[0].result
        from relattr_viz import __version__

        names = [s.session for s in self.sessions]
        first = next((c.result for c in self.cells if c.result), None)
        inputs = (first or {}).get("inputs", {})
        return {
            "schema_version": MATRIX_SCHEMA_VERSION,
            "kind": MATRIX_KIND,
            "config": self.config.to_dict(),
            "sessions": [s.to_dict() for s in self.sessions],
            "model": inputs.get("model"),
            "grid": inputs.get("grid"),
            "methods": list(self.config.methods),
            "matrix": {"rows": "database", "columns": "queries", "sessions": names, "methods": self._grids()},
            "cells": [self._cell_dict(c) for c in self.cells],
            "failed": [
                {
                    "database": names[c.database],
                    "queries": names[c.queries],
                    "error": short_reason(c.error or ""),
                }
                for c in self.failed
            ],
            "seconds": round(self.seconds, 3),
            "tool_version": __version__,
        }

    def _grids(self) -> dict[str, dict[str, list[list[float | None]]]]:
        """Per method, the ``map_mean``, ``map_std`` and ``chance_mean`` of every cell as an
        ``n x n`` grid (rows database, columns queries; None where a pair was not run or failed)."""
        n = len(self.sessions)
        grids: dict[str, dict[str, list[list[float | None]]]] = {
            m: {k: [[None] * n for _ in range(n)] for k in _GRID_KEYS} for m in self.config.methods
        }
        for c in self.cells:
            if c.result is None:
                continue
            for m, s in c.result["summary"].items():
                for k in _GRID_KEYS:
                    grids[m][k][c.database][c.queries] = s[k]
        return grids

    def _cell_dict(self, c: Cell) -> dict[str, Any]:
        """One pair in the JSON: its sessions, their time gap, and its summary or why it failed."""
        gap = self.gap_days(c)
        entry: dict[str, Any] = {
            "database": self.sessions[c.database].session,
            "queries": self.sessions[c.queries].session,
            "gap_days": None if gap is None else round(gap, 6),
        }
        if c.result is None:
            entry["error"] = short_reason(c.error or "")
            entry["detail"] = c.error
        else:
            entry["dropped"] = c.result.get("dropped")
            entry["summary"] = c.result["summary"]
        return entry


def collect_mcaps(inputs: Sequence[Path]) -> list[Path]:
    """The MCAP files named, and those directly inside the folders named (sorted), once each."""
    found: list[Path] = []
    for p in inputs:
        p = Path(p)
        if is_bag_folder(p):  # one session in the ros2 profile
            found.append(p)
        elif p.is_dir():  # MCAP files and rosbag2 folders
            found.extend(
                sorted(
                    f
                    for f in p.iterdir()
                    if not f.name.startswith(".")
                    and ((f.suffix == ".mcap" and f.is_file()) or is_bag_folder(f))
                )
            )
        elif p.is_file():
            found.append(p)
        else:
            raise ConfigError(f"{printable(str(p))} is neither an MCAP file nor a folder")
    unique = list(dict.fromkeys(found))
    if len(unique) < 2:
        raise ConfigError(f"give at least two converted sessions (MCAP files), found {len(unique)}")
    return unique


def read_entries(paths: Sequence[Path]) -> list[SessionEntry]:
    """Session name and start time of each file, from its metadata and statistics (cheap)."""
    from mcap.reader import make_reader

    from relattr_viz.mcapio.reader import SessionReader, session_file

    entries = []
    for p in paths:
        try:
            with SessionReader(p) as reader:
                name = reader.info.session or p.stem
                grid = reader.info.grid.to_dict()
            with session_file(p).open("rb") as fh:
                summary = make_reader(fh).get_summary()
            stats = summary.statistics if summary is not None else None
            start = None if stats is None or not stats.message_count else stats.message_start_time // 1000
            entries.append(SessionEntry(path=p, session=name, start_utime=start, grid=grid))
        except McapFormatError as exc:
            entries.append(SessionEntry(path=p, session=p.stem, error=printable(str(exc))))
    order = sorted(range(len(entries)), key=lambda i: (entries[i].start_utime or 0, entries[i].session))
    ordered = [entries[i] for i in order]
    names = [e.session for e in ordered]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ConfigError(f"session {twice[0]!r} is given more than once (files of the same session)")
    return ordered


def resolve_pairs(entries: Sequence[SessionEntry], named: Sequence[str]) -> list[tuple[int, int]]:
    """Every ordered pair of different sessions on one place-class grid (sessions of different
    grids, e.g. two VPR datasets, cannot be compared; an unreadable session is paired, so that its
    failure is reported), or the pairs named ``DB:QUERIES`` (each side a session name, a file's
    path or its stem)."""
    n = len(entries)
    if not named:

        def comparable(a: SessionEntry, b: SessionEntry) -> bool:
            return a.grid is None or b.grid is None or a.grid == b.grid

        pairs = [(i, j) for i in range(n) for j in range(n) if i != j and comparable(entries[i], entries[j])]
        if n > 1 and not pairs:
            raise ConfigError(
                "no two of the sessions share a place-class grid, so no pair can be localized; "
                f"convert the queries with {option_flag('grid_from')} their database's MCAP"
            )
        return pairs

    def find(key: str) -> int:
        hits = [
            i
            for i, e in enumerate(entries)
            if key in (e.session, str(e.path), e.path.name, e.path.stem) or Path(key) == e.path
        ]
        if len(hits) != 1:
            known = ", ".join(e.session for e in entries)
            what = "is not one of the sessions" if not hits else "names more than one session"
            raise ConfigError(f"side {key!r} {what} ({known})", option="pair")
        return hits[0]

    pairs = []
    for spec in named:
        parts = spec.split(":")
        if len(parts) != 2 or not all(parts):
            raise ConfigError(f"must be DATABASE:QUERIES, got {spec!r}", option="pair")
        pairs.append((find(parts[0]), find(parts[1])))
    return list(dict.fromkeys(pairs))


def write_matrix(
    run: MatrixRun, path: Path, force: bool = True, command: Sequence[str] | None = None
) -> Path:
    """The matrix JSON (or, for one pair, the single-pair JSON), written atomically; ``command``
    is the command line it records."""
    doc = dict(run.to_dict())
    doc["command"] = None if command is None else list(command)
    data = json.dumps(doc, indent=2, sort_keys=False, allow_nan=False).encode()
    with atomic_write(Path(path), force=force) as fh:
        fh.write(data + b"\n")
    return Path(path)
