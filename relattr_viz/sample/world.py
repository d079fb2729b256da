"""The sample campus's data model: roads, blocks, buildings, trees and a ground map.

Everything lives in NCLT's local frame (x north, y east, metres) inside the paper's workspace grid
(:class:`relattr_viz.grid.PlaceGrid`). A Manhattan lattice of two-lane roads, one through the middle
of every second column and row of grid cells, cuts the workspace into blocks, and the grid's cell
boundaries cut the blocks into lots (:class:`Block`). Every grid cell has one :class:`Zone` (towers
downtown, a campus quad, a low-rise street, woods, open fields, a parking lot), different from its
neighbours', and all lots in a cell share it, so that places differ from cell to cell. The world is
a pure function of its seed (see :func:`relattr_viz.sample.campus.build_world`).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
import numpy.typing as npt

from relattr_viz.grid import PlaceGrid

__all__ = [
    "GROUND_RES",
    "MARGIN",
    "ROAD_HALF_WIDTH",
    "SETBACK",
    "SIDEWALK",
    "Block",
    "Building",
    "Ground",
    "Pole",
    "Tree",
    "World",
    "Zone",
]

ROAD_HALF_WIDTH = 3.0
"""Half the asphalt width of a road (two 3 m lanes, a campus street)."""
SIDEWALK = (3.8, 5.6)
"""Distance band from a road's centre line that is sidewalk."""
SETBACK = 6.5
"""Distance from a road's centre line to where a block's interior starts."""
MARGIN = 90.0
"""How far the world extends beyond the workspace, so views near its edge see something."""
GROUND_RES = 0.25
"""Metres per ground-map texel."""


class Zone(str, Enum):
    """The character of one grid cell's lots."""

    DOWNTOWN = "downtown"
    CAMPUS = "campus"
    LOWRISE = "lowrise"
    WOODS = "woods"
    FIELD = "field"
    PARKING = "parking"


class Ground(int, Enum):
    """Ground-map classes (the values stored in :attr:`World.ground`)."""

    LAWN = 0
    FIELD = 1
    ROAD = 2
    MARKING = 3
    SIDEWALK = 4
    PARKING = 5
    STRIPE = 6
    FOREST = 7
    PLAZA = 8


@dataclass(frozen=True)
class Building:
    """A box building. ``angle`` is the heading of its ``length`` axis, from north towards east."""

    north: float
    east: float
    length: float
    width: float
    angle: float
    height: float
    colour: tuple[int, int, int]
    """Facade colour, BGR."""
    window_colour: tuple[int, int, int]
    floor_height: float
    window_spacing: float

    def corners(self) -> npt.NDArray[np.float64]:
        """The 4 footprint corners as ``(north, east)`` rows, counter-clockwise seen from above."""
        u = np.array([np.cos(self.angle), np.sin(self.angle)])
        v = np.array([-np.sin(self.angle), np.cos(self.angle)])
        c = np.array([self.north, self.east])
        hl, hw = self.length / 2.0, self.width / 2.0
        return np.stack([c - hl * u - hw * v, c + hl * u - hw * v, c + hl * u + hw * v, c - hl * u + hw * v])


@dataclass(frozen=True)
class Tree:
    """A tree: a round crown (deciduous) or a cone (conifer) on a trunk."""

    north: float
    east: float
    radius: float
    height: float
    crown_base: float
    conifer: bool
    tint: float
    """Colour variation in [-1, 1]."""


@dataclass(frozen=True)
class Pole:
    """A lamp post: a thin grey pole."""

    north: float
    east: float
    height: float


@dataclass(frozen=True)
class Block:
    """One lot: the part of a block (the land between roads) inside one grid cell, as
    ``(east_min, north_min, east_max, north_max)``, with that cell's zone."""

    bounds: tuple[float, float, float, float]
    zone: Zone


@dataclass(frozen=True, eq=False)
class World:
    """The whole campus.

    ``ground[i, j]`` is the :class:`Ground` class of the texel whose south-west corner lies at
    ``north = ground_origin[0] + i * ground_res``, ``east = ground_origin[1] + j * ground_res``.
    """

    seed: int
    grid: PlaceGrid
    road_east: tuple[float, ...]
    """East coordinates of the north-south roads."""
    road_north: tuple[float, ...]
    """North coordinates of the east-west roads."""
    blocks: tuple[Block, ...]
    """The lots (see :class:`Block`)."""
    buildings: tuple[Building, ...]
    trees: tuple[Tree, ...]
    poles: tuple[Pole, ...]
    ground: npt.NDArray[np.uint8]
    ground_origin: tuple[float, float]
    ground_res: float

    def to_dict(self) -> dict[str, object]:
        """A JSON-ready description (no ground map) for drawing the campus."""
        return {
            "seed": self.seed,
            "grid": self.grid.to_dict(),
            "road_east": list(self.road_east),
            "road_north": list(self.road_north),
            "road_half_width": ROAD_HALF_WIDTH,
            "blocks": [{"bounds": list(b.bounds), "zone": b.zone.value} for b in self.blocks],
            "buildings": [
                {
                    "north": round(b.north, 3),
                    "east": round(b.east, 3),
                    "length": round(b.length, 3),
                    "width": round(b.width, 3),
                    "angle": round(b.angle, 6),
                    "height": round(b.height, 3),
                    "corners_north_east": np.round(b.corners(), 3).tolist(),
                }
                for b in self.buildings
            ],
            "poles": [{"north": round(p.north, 3), "east": round(p.east, 3)} for p in self.poles],
            "trees": [
                {
                    "north": round(t.north, 3),
                    "east": round(t.east, 3),
                    "radius": round(t.radius, 3),
                    "height": round(t.height, 3),
                    "conifer": t.conifer,
                }
                for t in self.trees
            ],
        }
