"""Place classes: a regular grid over the workspace (the paper's, or one made to fit the data).

The paper's workspace is [-740, 130] x [-330, 120] metres. The first interval is NCLT **y (east)**,
the second NCLT **x (north)**: read that way every pose of the real 2012-04-29 and 2012-08-04
sessions falls inside. Cells are numbered row-major from the south-west corner:
``class_id = row * cols + col`` with ``col`` along east (y) and ``row`` along north (x).
A pose outside the grid has no class (``NO_CLASS``).

:class:`GridSpec` is a grid asked for by options (cells, bounds, or a cell size) and made into a
:class:`PlaceGrid` once the bounds to default to are known (NCLT: the paper's workspace; a VPR
folder: the extent of its images).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from relattr_viz.errors import ConfigError
from relattr_viz.limits import MAX_ABS_POSITION_M, MAX_GRID_CELLS, MAX_GRID_SIDE, ascii_number, brief

__all__ = ["NO_CLASS", "PAPER_BOUNDS", "GridSpec", "PlaceGrid", "extent_bounds"]

NO_CLASS = -1
#: the paper's workspace: (east_min, east_max, north_min, north_max) in NCLT metres
PAPER_BOUNDS = (-740.0, 130.0, -330.0, 120.0)
#: an extent thinner than this (all images on one line or one spot) is widened to it, centred
MIN_EXTENT = 1.0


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


Bounds = tuple[float, float, float, float]


def extent_bounds(x_north: npt.ArrayLike, y_east: npt.ArrayLike) -> Bounds:
    """(east_min, east_max, north_min, north_max) of positions, each side at least ``MIN_EXTENT``."""
    x = np.asarray(x_north, dtype=np.float64)
    y = np.asarray(y_east, dtype=np.float64)
    ok = np.isfinite(x) & np.isfinite(y)
    if not np.any(ok):
        raise ConfigError("no finite position to make a grid over")
    out: list[float] = []
    for v in (y[ok], x[ok]):
        lo, hi = float(v.min()), float(v.max())
        if hi - lo < MIN_EXTENT:
            mid = (lo + hi) / 2
            lo, hi = mid - MIN_EXTENT / 2, mid + MIN_EXTENT / 2
        out += [lo, hi]
    return (out[0], out[1], out[2], out[3])


@dataclass(frozen=True)
class GridSpec:
    """A grid as options ask for it: ``cols x rows`` cells (default 10 x 10) or square cells of
    ``cell_size`` metres, over ``bounds`` (default: the source's bounds)."""

    cols: int | None = None
    rows: int | None = None
    bounds: Bounds | None = None
    cell_size: float | None = None

    def __post_init__(self) -> None:
        if (self.cols is None) != (self.rows is None):
            raise ConfigError(
                "needs both the columns and the rows of the grid (COLSxROWS)", option="grid_cells"
            )
        if self.cols is not None and self.cell_size is not None:
            raise ConfigError(
                "cannot be combined with a number of cells (COLSxROWS): give one or the other, not both",
                option="grid_cell_size",
            )
        if self.cols is not None and self.rows is not None and (self.cols < 1 or self.rows < 1):
            raise ConfigError(f"needs at least 1x1, got {self.cols}x{self.rows}", option="grid_cells")
        if self.cell_size is not None and not (math.isfinite(self.cell_size) and self.cell_size > 0):
            raise ConfigError(
                f"must be a positive number of metres, got {self.cell_size}", option="grid_cell_size"
            )
        if self.bounds is not None:
            e0, e1, n0, n1 = self.bounds
            if not all(math.isfinite(v) for v in self.bounds) or not (e1 > e0 and n1 > n0):
                raise ConfigError(
                    f"E0,E1,N0,N1 needs E1 > E0 and N1 > N0 (finite), got {e0},{e1},{n0},{n1}",
                    option="grid_bounds",
                )

    @classmethod
    def parse(
        cls, cells: str | None = None, bounds: str | None = None, cell_size: float | None = None
    ) -> GridSpec:
        """From the option texts ``COLSxROWS`` and ``E0,E1,N0,N1``; ConfigError says what is wrong."""
        cols = rows = None
        if cells is not None:
            # ASCII digits only, each read bounded (a number of thousands of digits is not converted)
            numbers = [ascii_number(p) for p in cells.lower().replace(" ", "").split("x")]
            if len(numbers) != 2 or numbers[0] is None or numbers[1] is None:
                raise ConfigError(f"must be COLSxROWS, e.g. 10x10, got {brief(cells)}", option="grid_cells")
            cols, rows = numbers[0], numbers[1]
            if max(cols, rows) > MAX_GRID_SIDE:
                raise ConfigError(
                    f"must be COLSxROWS of at most {MAX_GRID_SIDE} a side, got {brief(cells)}",
                    option="grid_cells",
                )
        box: Bounds | None = None
        if bounds is not None:
            try:  # ASCII only: float() would also read full-width digits
                values = [float(v) for v in bounds.split(",")] if bounds.isascii() else []
            except ValueError:
                values = []
            if len(values) != 4:
                raise ConfigError(
                    f"must be four numbers E0,E1,N0,N1 (metres), got {brief(bounds)}", option="grid_bounds"
                )
            box = (values[0], values[1], values[2], values[3])
        return cls(cols=cols, rows=rows, bounds=box, cell_size=cell_size)

    def resolve(self, default_bounds: Bounds) -> PlaceGrid:
        """The grid over ``self.bounds``, or ``default_bounds`` when none were given.

        With ``cell_size``, the grid starts at the bounds' south-west corner and holds as many
        whole cells as cover the bounds (so its east and north edges may lie beyond them).
        """
        e0, e1, n0, n1 = self.bounds if self.bounds is not None else default_bounds
        if self.cell_size is not None:
            size = self.cell_size
            cols = max(1, math.ceil((e1 - e0) / size - 1e-9))
            rows = max(1, math.ceil((n1 - n0) / size - 1e-9))
            return PlaceGrid(e0, e0 + cols * size, n0, n0 + rows * size, cols, rows)
        return PlaceGrid(e0, e1, n0, n1, self.cols or 10, self.rows or 10)
