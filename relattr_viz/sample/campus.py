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
import numpy.typing as npt

from relattr_viz.grid import PlaceGrid
from relattr_viz.sample.world import (
    GROUND_RES,
    MARGIN,
    ROAD_HALF_WIDTH,
    SETBACK,
    SIDEWALK,
    Block,
    Building,
    Ground,
    Pole,
    Tree,
    World,
    Zone,
)

__all__ = ["build_world"]


_FACADES: tuple[tuple[int, int, int], ...] = (
    (150, 150, 150),
    (120, 125, 130),
    (70, 80, 150),
    (80, 95, 165),
    (175, 185, 195),
    (140, 155, 170),
    (110, 100, 95),
    (190, 180, 160),
    (160, 145, 120),
    (55, 65, 120),
    (190, 196, 204),
    (60, 62, 66),
)
_WINDOWS: tuple[tuple[int, int, int], ...] = ((90, 70, 50), (60, 50, 45), (120, 100, 80), (40, 40, 40))


def _jitter(rng: np.random.Generator, colour: tuple[int, int, int]) -> tuple[int, int, int]:
    """``colour`` a little lighter or darker, so a lot's buildings are alike but not identical."""
    k = float(rng.uniform(0.9, 1.1))
    return (min(255, round(colour[0] * k)), min(255, round(colour[1] * k)), min(255, round(colour[2] * k)))


class _Builder:
    """Accumulates the world's parts; used only inside :func:`build_world`."""

    def __init__(self, seed: int, grid: PlaceGrid) -> None:
        self.rng = np.random.default_rng([seed, 1])
        self.grid = grid
        self.origin = (grid.north_min - MARGIN, grid.east_min - MARGIN)
        rows = round((grid.north_max - grid.north_min + 2 * MARGIN) / GROUND_RES)
        cols = round((grid.east_max - grid.east_min + 2 * MARGIN) / GROUND_RES)
        self.ground = np.full((rows, cols), Ground.FIELD.value, dtype=np.uint8)
        self.buildings: list[Building] = []
        self.trees: list[Tree] = []
        self.theme: tuple[int, int] = (0, 0)
        """(facade index, window index) of the lot being filled: its buildings share them."""

    def new_theme(self) -> None:
        """Pick the facade and window colours of the next lot."""
        self.theme = (int(self.rng.integers(len(_FACADES))), int(self.rng.integers(len(_WINDOWS))))

    def _idx(self, north: float, east: float) -> tuple[int, int]:
        i = int(np.clip(round((north - self.origin[0]) / GROUND_RES), 0, self.ground.shape[0]))
        j = int(np.clip(round((east - self.origin[1]) / GROUND_RES), 0, self.ground.shape[1]))
        return i, j

    def fill(self, east0: float, north0: float, east1: float, north1: float, value: Ground) -> None:
        """Paint an axis-aligned rectangle of the ground map."""
        i0, j0 = self._idx(north0, east0)
        i1, j1 = self._idx(north1, east1)
        self.ground[i0:i1, j0:j1] = value.value

    def building(
        self,
        north: float,
        east: float,
        length: float,
        width: float,
        angle: float,
        height: float,
        dense_windows: bool,
    ) -> None:
        rng = self.rng
        self.buildings.append(
            Building(
                north=north,
                east=east,
                length=length,
                width=width,
                angle=angle,
                height=height,
                colour=_jitter(rng, _FACADES[self.theme[0]]),
                window_colour=_WINDOWS[self.theme[1]],
                floor_height=float(rng.uniform(3.2, 4.0)),
                window_spacing=float(rng.uniform(1.8, 2.6) if dense_windows else rng.uniform(3.0, 4.5)),
            )
        )

    def tree(self, north: float, east: float, scale: float = 1.0, conifer_p: float = 0.25) -> None:
        rng = self.rng
        conifer = bool(rng.random() < conifer_p)
        height = float(rng.uniform(7.0, 16.0) * scale)
        radius = (
            float(rng.uniform(0.18, 0.3) * height) if not conifer else float(rng.uniform(0.14, 0.22) * height)
        )
        base = (
            float(rng.uniform(0.25, 0.4) * height) if not conifer else float(rng.uniform(0.05, 0.15) * height)
        )
        self.trees.append(
            Tree(
                north=north,
                east=east,
                radius=radius,
                height=height,
                crown_base=base,
                conifer=conifer,
                tint=float(rng.uniform(-1, 1)),
            )
        )

    def scatter_trees(
        self,
        bounds: tuple[float, float, float, float],
        count: int,
        scale: float = 1.0,
        conifer_p: float = 0.25,
        min_gap: float = 3.0,
    ) -> None:
        """Place up to ``count`` trees uniformly in ``bounds`` keeping ``min_gap`` between them."""
        e0, n0, e1, n1 = bounds
        if e1 - e0 < 1 or n1 - n0 < 1:
            return
        pts = np.stack([self.rng.uniform(n0, n1, 4 * count), self.rng.uniform(e0, e1, 4 * count)], axis=1)
        kept: list[npt.NDArray[np.float64]] = []
        for p in pts:
            if len(kept) >= count:
                break
            if kept and np.min(np.hypot(*(np.asarray(kept) - p).T)) < min_gap:
                continue
            kept.append(p)
        for p in kept:
            self.tree(float(p[0]), float(p[1]), scale=scale, conifer_p=conifer_p)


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


def _fill_block(b: _Builder, bounds: tuple[float, float, float, float], zone: Zone) -> None:  # noqa: C901, PLR0912, PLR0915 - a data table of lot kinds
    """Put buildings, trees and ground of ``zone`` into one lot (any size from a strip to a block)."""
    rng = b.rng
    e0, n0, e1, n1 = bounds
    w, h = e1 - e0, n1 - n0
    if w < 4 or h < 4:
        return
    if zone is Zone.DOWNTOWN:
        b.fill(e0, n0, e1, n1, Ground.PLAZA)
        nx, ny = max(1, round(w / 35)), max(1, round(h / 32))
        lw, lh = w / nx, h / ny
        for i in range(nx):
            for j in range(ny):
                ce, cn = e0 + (i + 0.5) * lw, n0 + (j + 0.5) * lh
                ln, le = lh * rng.uniform(0.7, 0.88), lw * rng.uniform(0.7, 0.88)
                b.building(cn, ce, ln, le, 0.0, float(rng.uniform(20.0, 55.0)), dense_windows=True)
    elif zone is Zone.CAMPUS:
        b.fill(e0, n0, e1, n1, Ground.LAWN)
        height = float(rng.uniform(9.0, 20.0))
        # Rows of mid-rise buildings along the long sides (one row in a narrow lot), lawn between.
        along_east = w >= h
        long_, short = (w, h) if along_east else (h, w)
        rows = (0.5,) if short < 34 else (0.2, 0.8)
        depth = float(short * (0.6 if len(rows) == 1 else 0.28))
        nb = max(1, round(long_ / 32))
        for rpos in rows:
            for k in range(nb):
                if nb > 1 and rng.random() < 0.25:
                    continue  # a gap onto the lawn
                a = (k + 0.5) * long_ / nb + float(rng.uniform(-2, 2))
                span = long_ / nb * float(rng.uniform(0.6, 0.8))
                ht = height * float(rng.uniform(0.8, 1.2))
                dense = bool(rng.random() < 0.5)
                if along_east:
                    b.building(n0 + rpos * h, e0 + a, depth, span, 0.0, ht, dense_windows=dense)
                else:
                    b.building(n0 + a, e0 + rpos * w, span, depth, 0.0, ht, dense_windows=dense)
        if len(rows) == 2 and rng.random() < 0.5:
            b.building(
                n0 + h / 2,
                e0 + w * rng.uniform(0.35, 0.65),
                short * 0.25,
                short * 0.2,
                float(np.deg2rad(rng.uniform(25, 50))),
                float(rng.uniform(9.0, 16.0)),
                dense_windows=False,
            )
            b.scatter_trees(
                (e0 + 2, n0 + h * 0.4, e1 - 2, n1 - h * 0.4), int(rng.integers(3, 7)), conifer_p=0.1
            )
    elif zone is Zone.LOWRISE:
        b.fill(e0, n0, e1, n1, Ground.LAWN)
        along_east = w >= h
        long_, short = (w, h) if along_east else (h, w)
        rows = (0.5 * short,) if short < 30 else (8.0, short - 8.0)
        ne = max(1, int(long_ // 22))
        for rpos in rows:
            for i in range(ne):
                a = (i + 0.5) * long_ / ne + float(rng.uniform(-2, 2))
                size = (float(rng.uniform(8, 12)), float(rng.uniform(9, 14)))
                ht = float(rng.uniform(4.0, 8.0))
                if along_east:
                    b.building(n0 + rpos, e0 + a, size[0], size[1], 0.0, ht, dense_windows=False)
                else:
                    b.building(n0 + a, e0 + rpos, size[1], size[0], 0.0, ht, dense_windows=False)
                if rng.random() < 0.7:
                    t = a + long_ / ne * 0.4
                    off = float(rng.uniform(-2, 2)) + rpos
                    if along_east:
                        b.tree(n0 + off, e0 + t, scale=0.9)
                    else:
                        b.tree(n0 + t, e0 + off, scale=0.9)
        if short >= 44:
            b.scatter_trees((e0 + 3, n0 + 22, e1 - 3, n1 - 22), int(rng.integers(3, 8)))
    elif zone is Zone.WOODS:
        b.fill(e0, n0, e1, n1, Ground.FOREST)
        b.scatter_trees(
            (e0 + 1, n0 + 1, e1 - 1, n1 - 1),
            max(1, int(w * h / 45)),
            scale=1.15,
            conifer_p=float(rng.uniform(0.1, 0.7)),
            min_gap=3.5,
        )
    elif zone is Zone.FIELD:
        b.fill(e0, n0, e1, n1, Ground.FIELD)
        if rng.random() < 0.5:
            b.scatter_trees((e0 + 2, n0 + 2, e1 - 2, n1 - 2), int(rng.integers(1, 4)), min_gap=12.0)
    else:  # parking
        b.fill(e0, n0, e1, n1, Ground.PARKING)
        for k in range(int(h // 16)):
            sn = n0 + 8 + 16 * k
            for se in np.arange(e0 + 4, e1 - 4, 2.8):
                b.fill(float(se), sn - 2.5, float(se) + 0.25, sn + 2.5, Ground.STRIPE)
        if h >= 30 and w >= 24:
            b.building(
                n1 - 10,
                e0 + w * rng.uniform(0.3, 0.7),
                14,
                w * 0.45,
                0.0,
                float(rng.uniform(4.0, 7.0)),
                dense_windows=False,
            )


def _lay_roads(b: _Builder, road_east: list[float], road_north: list[float]) -> None:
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


def _street_trees(b: _Builder, road_east: list[float], road_north: list[float]) -> None:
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
    b = _Builder(seed, grid)
    rng = b.rng
    ce, cn = grid.cell_size
    # Roads through the centres of every second column and row of cells, so that the land along
    # a road within a cell belongs to that cell (every column and row on a grid of under 5).
    road_east = [grid.east_min + (c + 0.5) * ce for c in range(0, grid.cols, 2 if grid.cols >= 5 else 1)]
    road_north = [grid.north_min + (r + 0.5) * cn for r in range(0, grid.rows, 2 if grid.rows >= 5 else 1)]
    if len(road_east) < 2 or len(road_north) < 2:
        road_east = list(np.linspace(grid.east_min + 0.2 * ce, grid.east_max - 0.2 * ce, 3))
        road_north = list(np.linspace(grid.north_min + 0.2 * cn, grid.north_max - 0.2 * cn, 3))
    road_east = [float(v) for v in road_east]
    road_north = [float(v) for v in road_north]
    n_e, n_n = len(road_east), len(road_north)

    # Outside the lattice: woods to the west and north, open fields elsewhere.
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

    zones = _assign_zones(rng, grid.cols, grid.rows)
    blocks: list[Block] = []
    for r in range(n_n - 1):
        for c in range(n_e - 1):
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
        _fill_block(b, lot.bounds, lot.zone)
    _lay_roads(b, road_east, road_north)
    _street_trees(b, road_east, road_north)
    # Lamp posts on the sidewalk edge, every 30 m, clear of the intersections.
    poles: list[Pole] = []
    for e in road_east:
        for n in np.arange(road_north[0] + 15, road_north[-1] - 15, 30.0):
            if min(abs(n - rn) for rn in road_north) > 10:
                poles.append(Pole(north=float(n), east=e + SIDEWALK[0] + 0.4, height=7.0))
    for n in road_north:
        for e in np.arange(road_east[0] + 15, road_east[-1] - 15, 30.0):
            if min(abs(e - re) for re in road_east) > 10:
                poles.append(Pole(north=n - SIDEWALK[0] - 0.4, east=float(e), height=7.0))
    return World(
        seed=seed,
        grid=grid,
        road_east=tuple(road_east),
        road_north=tuple(road_north),
        blocks=tuple(blocks),
        buildings=tuple(b.buildings),
        trees=tuple(b.trees),
        poles=tuple(poles),
        ground=b.ground,
        ground_origin=b.origin,
        ground_res=GROUND_RES,
    )
