"""The frontier's types: what a sweep sweeps (:class:`FrontierConfig`), one point per method and
size, and the results of a sweep (:func:`~relattr_viz.localization.frontier.sweep_frontier`).

A point gives the method's code bytes (``bytes``), what it holds besides them (``side_bytes``:
:mod:`~relattr_viz.localization.side_info`), the two spread over the database
(``bytes_per_image``), whether its code was fit on the evaluated database (a ``map`` fit: an upper
reference), and both protocols' headline figures with their spread.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

from relattr_viz.errors import ConfigError
from relattr_viz.limits import MAX_PROTOTYPES
from relattr_viz.localization.config import ProtocolConfig, WholeDatabaseConfig
from relattr_viz.localization.methods import MAX_SIZED_BYTES
from relattr_viz.positive_kinds import RADIUS

__all__ = [
    "DEFAULT_CODE_BYTES",
    "DEFAULT_PROTOTYPE_RANGE",
    "FrontierConfig",
    "FrontierPoint",
    "FrontierResults",
]

#: the sizes of the code sweep (bytes): powers of two, and BRS's and RRS's sizes at M = 6, N = 8
DEFAULT_CODE_BYTES: tuple[int, ...] = (1, 2, 3, 4, 8, 16, 27, 32, 64)
#: the prototype counts of the BRS and RRS series (4-bit ranks hold N + 1 <= 16 values)
DEFAULT_PROTOTYPE_RANGE: tuple[int, ...] = tuple(range(2, MAX_PROTOTYPES + 1))


def _few(values: list[int]) -> str:
    """The first few of ``values`` for a message (a list of a library caller may be long)."""
    return ", ".join(map(str, values[:5])) + (f" (and {len(values) - 5} more)" if len(values) > 5 else "")


@dataclass(frozen=True)
class FrontierConfig:
    """What the frontier sweeps. ``protocol`` gives trials, classes, the run's N, seed and radius."""

    protocol: ProtocolConfig = field(default_factory=ProtocolConfig)
    whole: WholeDatabaseConfig | None = field(default_factory=WholeDatabaseConfig)  # None: class only
    prototype_range: tuple[int, ...] = DEFAULT_PROTOTYPE_RANGE
    code_bytes: tuple[int, ...] = DEFAULT_CODE_BYTES
    osr: bool = True  # the model file's OSR-fit codes too, where it has them

    def __post_init__(self) -> None:
        bad_n = [n for n in self.prototype_range if not 1 <= n <= MAX_PROTOTYPES]
        if not self.prototype_range or bad_n:
            got = _few(bad_n) if bad_n else "none"
            raise ConfigError(
                f"must be numbers of prototypes in 1..{MAX_PROTOTYPES}, got {got}",
                option="prototype_range",
            )
        bad_b = [b for b in self.code_bytes if not 1 <= b <= MAX_SIZED_BYTES]
        if bad_b:
            raise ConfigError(
                f"must be code sizes in 1..{MAX_SIZED_BYTES} bytes, got {_few(bad_b)}", option="code_bytes"
            )
        for name, values in (("prototype_range", self.prototype_range), ("code_bytes", self.code_bytes)):
            twice = sorted(v for v, n in Counter(values).items() if n > 1)
            if twice:
                raise ConfigError(f"lists a value twice: {_few(twice)}", option=name)

    def to_dict(self) -> dict[str, Any]:
        return {
            "protocol": self.protocol.to_dict(),
            "draws": None if self.whole is None else self.whole.draws,
            "prototype_range": list(self.prototype_range),
            "code_bytes": list(self.code_bytes),
            "osr": self.osr,
        }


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
