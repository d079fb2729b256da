"""The frontier's figures: one point per method and size, and the results of a sweep.

A point gives the method's code bytes (``bytes``), what it holds besides them (``side_bytes``:
:mod:`~relattr_viz.localization.side_info`), the two spread over the database
(``bytes_per_image``), whether its code was fit on the evaluated database (a ``map`` fit: an upper
reference), and both protocols' headline figures with their spread.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from relattr_viz.positive_kinds import RADIUS

if TYPE_CHECKING:
    from relattr_viz.localization.frontier import FrontierConfig

__all__ = ["FrontierPoint", "FrontierResults"]


@dataclass(frozen=True)
class FrontierPoint:
    """One method at one size: its bytes and both protocols' headline figures."""

    series: str
    method: str
    prototypes: int  # the N it was scored at (codes and nn-feature do not use it)
    nbytes: int
    class_map: float
    class_map_std: float
    whole_r1: float | None = None
    whole_r1_std: float | None = None
    side_bytes: int = 0  # besides the code: its fit, or the prototypes and model heads
    bytes_per_image: float = 0.0  # nbytes + side_bytes / database frames
    fit_on_evaluated: bool = False  # a map fit: transductive, an upper reference

    def to_dict(self) -> dict[str, Any]:
        return {
            "series": self.series,
            "method": self.method,
            "prototypes": self.prototypes,
            "bytes": self.nbytes,
            "class_map_mean": self.class_map,
            "class_map_std": self.class_map_std,
            "whole_recall_at_1_mean": self.whole_r1,
            "whole_recall_at_1_std": self.whole_r1_std,
            "side_bytes": self.side_bytes,
            "bytes_per_image": self.bytes_per_image,
            "fit_on_evaluated_database": self.fit_on_evaluated,
        }


@dataclass(frozen=True)
class FrontierResults:
    config: FrontierConfig
    points: tuple[FrontierPoint, ...]
    chance_map: float
    chance_r1: float | None
    skipped: tuple[str, ...]
    codes: dict[str, dict[str, Any]]  # what each code was fit on, per method
    positives: str = RADIUS  # the whole-database protocol's (relattr_viz.positive_kinds)

    def series(self) -> Iterator[tuple[str, list[FrontierPoint]]]:
        """The points grouped by series, in the order they were first made, sorted by bytes
        (BRS, whose size does not change with N, by N)."""
        names: list[str] = []
        for p in self.points:
            if p.series not in names:
                names.append(p.series)
        for name in names:
            pts = [p for p in self.points if p.series == name]
            yield name, sorted(pts, key=lambda p: (p.nbytes, p.prototypes))

    def to_dict(self) -> dict[str, Any]:
        return {
            "config": self.config.to_dict(),
            "chance": {"class_map_mean": self.chance_map, "whole_recall_at_1_mean": self.chance_r1},
            "points": [p.to_dict() for p in self.points],
            "skipped": list(self.skipped),
            "codes": self.codes,
            "positives": self.positives,
        }
