"""What a conversion is asked to do (:class:`ConvertOptions`, of which the reader gets its
:class:`~relattr_viz.sources.types.ReadOptions`) and what it reports (:class:`ConvertSummary`,
whose ``skipped`` counts frames by the reasons of :mod:`relattr_viz.sources.types`)."""

from __future__ import annotations

import datetime as _dt
import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from relattr_viz.errors import ConfigError
from relattr_viz.grid import GridSpec, PlaceGrid
from relattr_viz.limits import MAX_MIN_DISTANCE_M, resolve_workers
from relattr_viz.mcapio.encoding import FOXGLOVE, check_profile
from relattr_viz.sources.types import ReadOptions, check_camera, check_max_gap_s

__all__ = ["ConvertOptions", "ConvertSummary"]


@dataclass(frozen=True)
class ConvertOptions:
    """How a session is converted. ``camera``, ``undistort_map`` and ``max_gap_s`` are the
    reader's (:meth:`read_options`; they apply to NCLT) and keep their names here: the metadata
    record stores every field under its name.

    ``scale`` None is the source's default (NCLT 0.5, VPR 1). ``grid`` None is the source's
    default grid (NCLT: the paper's; VPR: 10 x 10 over the folder's extent), a :class:`GridSpec`
    is resolved over the source's bounds where it gives none. ``grid_from`` is a converted
    session whose grid and local frame this one shares (a query session and its database).
    """

    camera: int = ReadOptions.camera
    scale: float | None = None
    grayscale: bool = False
    jpeg_quality: int = 90
    undistort_map: Path | None = ReadOptions.undistort_map
    min_distance: float = 0.0
    every: int = 1
    max_gap_s: float = ReadOptions.max_gap_s
    grid: PlaceGrid | GridSpec | None = None
    workers: int | None = None
    batch_size: int = 32
    grid_from: Path | None = None
    created_utc: str | None = None  # the record's creation time; None: see creation_time()
    profile: str = FOXGLOVE  # "foxglove": one MCAP file; "ros2": a rosbag2 folder (mcapio.output)

    def read_options(self) -> ReadOptions:
        """The part of these options that the reader reads by."""
        return ReadOptions(camera=self.camera, undistort_map=self.undistort_map, max_gap_s=self.max_gap_s)

    def validate(self) -> None:
        """ConfigError (naming the field) for the first value that cannot be used; the reader's
        fields by the reader's own rules (:mod:`relattr_viz.sources.types`)."""
        check_camera(self.camera)
        if self.scale is not None and not 0.01 <= self.scale <= 4.0:
            raise ConfigError(f"must be in [0.01, 4], got {self.scale}", option="scale")
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"must be in [1, 100], got {self.jpeg_quality}", option="jpeg_quality")
        if not (math.isfinite(self.min_distance) and 0 <= self.min_distance <= MAX_MIN_DISTANCE_M):
            raise ConfigError(
                f"must be in [0, {MAX_MIN_DISTANCE_M:g}] metres, got {self.min_distance}",
                option="min_distance",
            )
        if self.every < 1:
            raise ConfigError(f"must be >= 1, got {self.every}", option="every")
        check_max_gap_s(self.max_gap_s)
        resolve_workers(self.workers)
        check_profile(self.profile)
        if self.grid_from is not None and self.grid is not None:
            raise ConfigError(
                "cannot be combined with a grid of its own (the grid comes from that session): "
                "give one or the other, not both",
                option="grid_from",
            )
        if self.created_utc is not None:
            try:
                _dt.datetime.fromisoformat(self.created_utc)
            except ValueError:
                raise ConfigError(
                    f"must be an ISO 8601 time, got {self.created_utc!r}", option="created_utc"
                ) from None


@dataclass
class ConvertSummary:
    output: Path
    frames_seen: int = 0
    frames_written: int = 0
    outside_grid: int = 0
    skipped: Counter[str] = field(default_factory=Counter)
    unreadable_examples: list[str] = field(default_factory=list)
    duplicate_examples: list[str] = field(default_factory=list)
    groundtruth_rows: int = 0
    groundtruth_fixes: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0
    notes: list[str] = field(default_factory=list)  # what the reader chose (e.g. VPR times, origin)
    grid: str = ""  # the grid used, in words (its cells, their size, its bounds, where it came from)
    #: frames written per place class (NO_CLASS: outside the grid)
    cell_counts: Counter[int] = field(default_factory=Counter)
    #: labelled places (made-up positions) per place class, when the source labels its places
    places_per_cell: dict[int, set[tuple[float, float]]] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    @property
    def occupied_cells(self) -> int:
        """How many place classes hold a written frame."""
        return sum(1 for c, n in self.cell_counts.items() if n and c >= 0)
