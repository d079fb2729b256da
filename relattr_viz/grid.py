"""The paper's place classes: a regular grid over the robot workspace.

The paper's workspace is [-740, 130] x [-330, 120] metres. The first interval is NCLT **y (east)**,
the second NCLT **x (north)**: read that way every pose of the real 2012-04-29 and 2012-08-04
sessions falls inside. Cells are numbered row-major from the south-west corner:
``class_id = row * cols + col`` with ``col`` along east (y) and ``row`` along north (x).
A pose outside the grid has no class (``NO_CLASS``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from relattr_viz.errors import ConfigError
from relattr_viz.limits import MAX_ABS_POSITION_M, MAX_GRID_CELLS, MAX_GRID_SIDE

__all__ = ["NO_CLASS", "PlaceGrid"]

NO_CLASS = -1


@dataclass(frozen=True)
class PlaceGrid:
    """A ``cols x rows`` grid over ``[east_min, east_max] x [north_min, north_max]`` (metres)."""

    east_min: float = -740.0
    east_max: float = 130.0
    north_min: float = -330.0
    north_max: float = 120.0
    cols: int = 10
    rows: int = 10

    def __post_init__(self) -> None:
        bounds = (self.east_min, self.east_max, self.north_min, self.north_max)
        if not all(math.isfinite(v) and abs(v) <= MAX_ABS_POSITION_M for v in bounds):
            raise ConfigError(
                f"grid bounds must be finite metres within ±{MAX_ABS_POSITION_M:g}, got {bounds}"
            )
        if not (self.east_max > self.east_min and self.north_max > self.north_min):
            raise ConfigError(
                f"grid bounds are empty: east [{self.east_min}, {self.east_max}], "
                f"north [{self.north_min}, {self.north_max}]"
            )
        if self.cols < 1 or self.rows < 1:
            raise ConfigError(f"grid needs at least 1 x 1 cells, got {self.cols} x {self.rows}")
        if self.cols > MAX_GRID_SIDE or self.rows > MAX_GRID_SIDE or self.cols * self.rows > MAX_GRID_CELLS:
            raise ConfigError(
                f"grid of {self.cols} x {self.rows} cells is too large (at most {MAX_GRID_SIDE} a side "
                f"and {MAX_GRID_CELLS} in all)"
            )

    @property
    def num_classes(self) -> int:
        return self.cols * self.rows

    @property
    def cell_size(self) -> tuple[float, float]:
        """(east extent, north extent) of one cell in metres."""
        return (
            (self.east_max - self.east_min) / self.cols,
            (self.north_max - self.north_min) / self.rows,
        )

    def classify(self, x_north: npt.ArrayLike, y_east: npt.ArrayLike) -> npt.NDArray[np.int32]:
        """Class id of each NCLT position (x north, y east); ``NO_CLASS`` outside the grid.

        The upper bounds are inclusive so that the workspace is closed, as the paper states it.
        """
        x = np.asarray(x_north, dtype=np.float64)
        y = np.asarray(y_east, dtype=np.float64)
        de, dn = self.cell_size
        finite = np.isfinite(x) & np.isfinite(y)
        # Clip before the integer cast so that NaN and huge values never reach it.
        fcol = np.clip(np.floor((np.where(finite, y, 0.0) - self.east_min) / de), -1, self.cols)
        frow = np.clip(np.floor((np.where(finite, x, 0.0) - self.north_min) / dn), -1, self.rows)
        col = np.where(y == self.east_max, self.cols - 1, fcol).astype(np.int64)
        row = np.where(x == self.north_max, self.rows - 1, frow).astype(np.int64)
        inside = finite & (col >= 0) & (col < self.cols) & (row >= 0) & (row < self.rows)
        out = np.where(inside, row * self.cols + col, NO_CLASS)
        return out.astype(np.int32)

    def cell_bounds(self, class_id: int) -> tuple[float, float, float, float]:
        """(east_min, north_min, east_max, north_max) of one cell."""
        if not 0 <= class_id < self.num_classes:
            raise ConfigError(f"class {class_id} is not in a {self.cols} x {self.rows} grid")
        row, col = divmod(class_id, self.cols)
        de, dn = self.cell_size
        e0 = self.east_min + col * de
        n0 = self.north_min + row * dn
        return (e0, n0, e0 + de, n0 + dn)

    def label(self, class_id: int) -> str:
        """A short human label, ``r<row>c<col>``."""
        if class_id == NO_CLASS:
            return "none"
        row, col = divmod(class_id, self.cols)
        return f"r{row}c{col}"

    def to_dict(self) -> dict[str, float | int]:
        return {
            "east_min": self.east_min,
            "east_max": self.east_max,
            "north_min": self.north_min,
            "north_max": self.north_max,
            "cols": self.cols,
            "rows": self.rows,
        }

    @classmethod
    def from_dict(cls, d: dict[str, float | int]) -> PlaceGrid:
        try:
            return cls(
                east_min=float(d["east_min"]),
                east_max=float(d["east_max"]),
                north_min=float(d["north_min"]),
                north_max=float(d["north_max"]),
                cols=int(d["cols"]),
                rows=int(d["rows"]),
            )
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise ConfigError(f"grid description is incomplete or malformed: {exc}") from exc
