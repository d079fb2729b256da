"""Building the sample campus from a seed: the road lattice, one zone per grid cell, and its lots.

A Manhattan lattice of two-lane roads runs through the middle of every second column and row of the
paper's workspace grid, so that the land either side of a road within a cell lies in that cell.
The blocks between the roads are cut along the cell boundaries into lots, and every cell gets a
:class:`~relattr_viz.sample.world.Zone`, different from its west and south neighbours', that all
its lots share: towers (20-55 m) downtown, a campus quad (mid-rise rows along the lot with lawn
between, some with a diagonal building in the middle), a low-rise street of houses with yard
trees, woods, open fields, a parking lot. The buildings of one lot share a facade and window
colour. Each cell's streets are bare, sparsely tree-lined or an avenue of big trees, on one side or
both, deciduous or evergreen. So places differ from cell to cell. The roads are narrow campus
streets, so the lots fill much of the view. West of the lattice lies a forest, north of it a tree-lined field.
"""

from __future__ import annotations

import numpy as np

from relattr_viz.grid import PlaceGrid
from relattr_viz.sample.builder import WorldBuilder
from relattr_viz.sample.lots import fill_lot
from relattr_viz.sample.world import (
    GROUND_RES,
    MARGIN,
    ROAD_HALF_WIDTH,
    SETBACK,
    SIDEWALK,
    Block,
    Ground,
    Pole,
    World,
    Zone,
)

__all__ = ["build_world"]


def _assign_zones(rng: np.random.Generator, ncols: int, nrows: int) -> list[list[Zone]]:
    """Zones for an ``nrows x ncols`` lattice (row-major from the south-west), every kind present
    where there is room, edge neighbours always different: each cell takes one of the least-used
    kinds that differ from its west and south neighbours, at random."""
    kinds = list(Zone)
    used = dict.fromkeys(kinds, 0)
    out: list[list[Zone]] = []
    for r in range(nrows):
        row: list[Zone] = []
        for c in range(ncols):
            banned = {row[c - 1]} if c else set()
            if r:
                banned.add(out[r - 1][c])
            free = [k for k in kinds if k not in banned]
            least = min(used[k] for k in free)
            pick = [k for k in free if used[k] == least]
            z = pick[int(rng.integers(len(pick)))]
            used[z] += 1
            row.append(z)
        out.append(row)
    return out


def _lay_roads(b: WorldBuilder, road_east: list[float], road_north: list[float]) -> None:
    """Paint sidewalks, asphalt and dashed centre lines of the road lattice."""
    ee0, ee1 = road_east[0], road_east[-1]
    nn0, nn1 = road_north[0], road_north[-1]
    for layer, (lo, hi) in (
        (Ground.SIDEWALK, (-SIDEWALK[1], SIDEWALK[1])),
        (Ground.LAWN, (-SIDEWALK[0], SIDEWALK[0])),
        (Ground.ROAD, (-ROAD_HALF_WIDTH, ROAD_HALF_WIDTH)),
    ):
        for e in road_east:
            b.fill(e + lo, nn0 - SIDEWALK[1], e + hi, nn1 + SIDEWALK[1], layer)
        for n in road_north:
            b.fill(ee0 - SIDEWALK[1], n + lo, ee1 + SIDEWALK[1], n + hi, layer)
    for e in road_east:
        for n in np.arange(nn0 + ROAD_HALF_WIDTH, nn1 - ROAD_HALF_WIDTH, 6.0):
            b.fill(e - 0.12, float(n), e + 0.13, float(n) + 3.0, Ground.MARKING)
    for n in road_north:
        for e in np.arange(ee0 + ROAD_HALF_WIDTH, ee1 - ROAD_HALF_WIDTH, 6.0):
            b.fill(float(e), n - 0.12, float(e) + 3.0, n + 0.13, Ground.MARKING)
    # Re-pave the intersections so centre lines do not cross them.
    for e in road_east:
        for n in road_north:
            b.fill(
                e - ROAD_HALF_WIDTH,
                n - ROAD_HALF_WIDTH,
                e + ROAD_HALF_WIDTH,
                n + ROAD_HALF_WIDTH,
                Ground.ROAD,
            )


STREET_TREES = SIDEWALK[1] + 0.4
"""Distance of the street trees from the road's centre line."""
LOT_GAP = 1.0
"""Half the gap left between the lots of one block, so that their buildings never touch."""


def _cut_block(
    grid: PlaceGrid, zones: list[list[Zone]], bounds: tuple[float, float, float, float]
) -> list[Block]:
    """Cut one block interior along the grid's cell boundaries into lots; each lot takes the zone
    of its cell. Lot edges inside the block keep ``LOT_GAP`` from the boundary."""
    e0, n0, e1, n1 = bounds
    ce, cn = grid.cell_size
    ecuts = (
        [e0]
        + [grid.east_min + k * ce for k in range(1, grid.cols) if e0 < grid.east_min + k * ce < e1]
        + [e1]
    )
    ncuts = (
        [n0]
        + [grid.north_min + k * cn for k in range(1, grid.rows) if n0 < grid.north_min + k * cn < n1]
        + [n1]
    )
    lots = []
    for i in range(len(ecuts) - 1):
        for j in range(len(ncuts) - 1):
            a0 = ecuts[i] + (LOT_GAP if i else 0.0)
            a1 = ecuts[i + 1] - (LOT_GAP if i + 1 < len(ecuts) - 1 else 0.0)
            b0 = ncuts[j] + (LOT_GAP if j else 0.0)
            b1 = ncuts[j + 1] - (LOT_GAP if j + 1 < len(ncuts) - 1 else 0.0)
            if a1 - a0 < 2 or b1 - b0 < 2:
                continue
            col = int(np.clip((0.5 * (a0 + a1) - grid.east_min) // ce, 0, grid.cols - 1))
            row = int(np.clip((0.5 * (b0 + b1) - grid.north_min) // cn, 0, grid.rows - 1))
            lots.append(Block(bounds=(a0, b0, a1, b1), zone=zones[row][col]))
    return lots


def _street_trees(b: WorldBuilder, road_east: list[float], road_north: list[float]) -> None:
    """Trees along the streets, styled per grid cell so that places along one street differ: in a
    cell the streets are bare, lined by a sparse row or an avenue of big trees, on one side or both,
    deciduous or evergreen."""
    rng = b.rng
    grid = b.grid
    styles = []
    for _ in range(grid.num_classes):
        kind = int(rng.choice(3, p=[0.4, 0.25, 0.35]))
        sides = [(-1.0,), (1.0,), (-1.0, 1.0)][int(rng.integers(3))]
        scale = float(rng.uniform(0.8, 1.0) if kind == 1 else rng.uniform(0.95, 1.3))
        styles.append((kind, sides, scale, float(rng.choice([0.0, 0.5, 0.9]))))
    spots: list[tuple[float, float, float]] = []  # (north, east, side) of every candidate tree
    for e in road_east:
        spots += [(float(n), e, 1.0) for n in np.arange(road_north[0] + 12.0, road_north[-1] - 12.0, 9.0)]
    for n in road_north:
        spots += [(n, float(e), -1.0) for e in np.arange(road_east[0] + 12.0, road_east[-1] - 12.0, 9.0)]
    for k, (north, east, axis) in enumerate(spots):
        if min(abs(north - rn) for rn in road_north) < 12 and min(abs(east - re) for re in road_east) < 12:
            continue  # keep the intersections clear
        cell = int(grid.classify(north, east))
        if cell < 0:
            continue
        kind, sides, scale, conifer_p = styles[cell]
        if kind == 0 or (kind == 1 and k % 2):
            continue
        for side in sides:
            jitter = float(rng.uniform(-1.0, 1.0))
            if axis > 0:  # along a north-south road
                b.tree(north + jitter, east + side * STREET_TREES, scale=scale, conifer_p=conifer_p)
            else:
                b.tree(north + side * STREET_TREES, east + jitter, scale=scale, conifer_p=conifer_p)


def build_world(seed: int = 0, grid: PlaceGrid | None = None) -> World:
    """Build the sample campus for ``seed`` inside ``grid`` (default: the paper's workspace)."""
    grid = grid or PlaceGrid()
    b = WorldBuilder(seed, grid)
    road_east, road_north = _road_lines(grid)
    _outskirts(b, road_east, road_north)
    zones = _assign_zones(b.rng, grid.cols, grid.rows)
    blocks: list[Block] = []
    for r in range(len(road_north) - 1):
        for c in range(len(road_east) - 1):
            blocks += _cut_block(
                grid,
                zones,
                (
                    road_east[c] + SETBACK,
                    road_north[r] + SETBACK,
                    road_east[c + 1] - SETBACK,
                    road_north[r + 1] - SETBACK,
                ),
            )
    for lot in blocks:
        b.new_theme()
        fill_lot(b, lot.bounds, lot.zone)
    _lay_roads(b, road_east, road_north)
    _street_trees(b, road_east, road_north)
    return World(
        seed=seed,
        grid=grid,
        road_east=tuple(road_east),
        road_north=tuple(road_north),
        blocks=tuple(blocks),
        buildings=tuple(b.buildings),
        trees=tuple(b.trees),
        poles=_lamp_posts(road_east, road_north),
        ground=b.ground,
        ground_origin=b.origin,
        ground_res=GROUND_RES,
    )


def _road_lines(grid: PlaceGrid) -> tuple[list[float], list[float]]:
    """The east coordinates of the north-south roads and the north ones of the east-west roads:
    through the centres of every second column and row of cells, so that the land along a road
    within a cell belongs to that cell (every column and row on a grid of under 5)."""
    ce, cn = grid.cell_size
    road_east = [grid.east_min + (c + 0.5) * ce for c in range(0, grid.cols, 2 if grid.cols >= 5 else 1)]
    road_north = [grid.north_min + (r + 0.5) * cn for r in range(0, grid.rows, 2 if grid.rows >= 5 else 1)]
    if len(road_east) < 2 or len(road_north) < 2:
        road_east = list(np.linspace(grid.east_min + 0.2 * ce, grid.east_max - 0.2 * ce, 3))
        road_north = list(np.linspace(grid.north_min + 0.2 * cn, grid.north_max - 0.2 * cn, 3))
    return [float(v) for v in road_east], [float(v) for v in road_north]


def _outskirts(b: WorldBuilder, road_east: list[float], road_north: list[float]) -> None:
    """Outside the lattice: woods to the west and north, open fields elsewhere."""
    grid = b.grid
    b.fill(
        grid.east_min - MARGIN,
        grid.north_min - MARGIN,
        grid.east_max + MARGIN,
        grid.north_max + MARGIN,
        Ground.FIELD,
    )
    b.fill(
        grid.east_min - MARGIN,
        grid.north_min - MARGIN,
        road_east[0] - SETBACK,
        grid.north_max + MARGIN,
        Ground.FOREST,
    )
    b.scatter_trees(
        (grid.east_min - 60, grid.north_min - 60, road_east[0] - SETBACK - 2, grid.north_max + 60),
        160,
        conifer_p=0.5,
        min_gap=5.0,
    )
    b.scatter_trees(
        (road_east[0], road_north[-1] + SETBACK + 25, road_east[-1], grid.north_max + 70), 120, min_gap=6.0
    )


def _lamp_posts(road_east: list[float], road_north: list[float]) -> tuple[Pole, ...]:
    """Lamp posts on the sidewalk edge, every 30 m, clear of the intersections."""
    poles: list[Pole] = []
    for e in road_east:
        for n in np.arange(road_north[0] + 15, road_north[-1] - 15, 30.0):
            if min(abs(n - rn) for rn in road_north) > 10:
                poles.append(Pole(north=float(n), east=e + SIDEWALK[0] + 0.4, height=7.0))
    for n in road_north:
        for e in np.arange(road_east[0] + 15, road_east[-1] - 15, 30.0):
            if min(abs(e - re) for re in road_east) > 10:
                poles.append(Pole(north=n - SIDEWALK[0] - 0.4, east=float(e), height=7.0))
    return tuple(poles)
