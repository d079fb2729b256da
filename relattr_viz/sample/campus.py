"""Building the sample campus from a seed: the road lattice, one zone per block, and its contents.

A Manhattan lattice of two-lane roads cuts the paper's workspace into blocks; each block gets a
:class:`~relattr_viz.sample.world.Zone` so that neighbouring blocks differ: a downtown block of
towers (20-55 m), a campus quad (mid-rise on lawns, some buildings turned diagonal), a low-rise
street of houses with yard trees, woods, open fields, a parking lot. West of the lattice lies a
forest, north of it a tree-lined field.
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
)
_WINDOWS: tuple[tuple[int, int, int], ...] = ((90, 70, 50), (60, 50, 45), (120, 100, 80), (40, 40, 40))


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
                colour=_FACADES[int(rng.integers(len(_FACADES)))],
                window_colour=_WINDOWS[int(rng.integers(len(_WINDOWS)))],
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
    """Zones for an ``nrows x ncols`` block lattice, every kind present, neighbours different."""
    kinds = list(Zone)
    n = ncols * nrows
    pool = [kinds[i % len(kinds)] for i in range(n)]
    best: list[Zone] = []
    best_bad = n * 4
    for _ in range(200):
        order = [pool[i] for i in rng.permutation(n)]
        bad = 0
        for r in range(nrows):
            for c in range(ncols):
                z = order[r * ncols + c]
                bad += int(c + 1 < ncols and order[r * ncols + c + 1] == z)
                bad += int(r + 1 < nrows and order[(r + 1) * ncols + c] == z)
        if bad < best_bad:
            best, best_bad = order, bad
        if bad == 0:
            break
    return [best[r * ncols : (r + 1) * ncols] for r in range(nrows)]


def _fill_block(b: _Builder, bounds: tuple[float, float, float, float], zone: Zone) -> None:
    """Put buildings, trees and ground of ``zone`` into one block interior."""
    rng = b.rng
    e0, n0, e1, n1 = bounds
    w, h = e1 - e0, n1 - n0
    if zone is Zone.DOWNTOWN:
        b.fill(e0, n0, e1, n1, Ground.PLAZA)
        nx, ny = max(2, int(w // 38)), max(2, int(h // 32))
        lw, lh = w / nx, h / ny
        for i in range(nx):
            for j in range(ny):
                ce, cn = e0 + (i + 0.5) * lw, n0 + (j + 0.5) * lh
                ln, le = lh * rng.uniform(0.7, 0.88), lw * rng.uniform(0.7, 0.88)
                b.building(cn, ce, ln, le, 0.0, float(rng.uniform(20.0, 55.0)), dense_windows=True)
    elif zone is Zone.CAMPUS:
        b.fill(e0, n0, e1, n1, Ground.LAWN)
        nb = int(rng.integers(2, 4))
        for k in range(nb):
            ce = e0 + (k + 0.5) * w / nb + rng.uniform(-5, 5)
            cn = n0 + h * rng.uniform(0.35, 0.65)
            angle = float(rng.choice([0.0, 0.0, np.deg2rad(rng.uniform(25, 50))]))
            b.building(
                cn,
                ce,
                h * rng.uniform(0.35, 0.6),
                w / nb * rng.uniform(0.45, 0.65),
                angle,
                float(rng.uniform(9.0, 20.0)),
                dense_windows=bool(rng.random() < 0.5),
            )
        b.fill(e0 + w * 0.48, n0, e0 + w * 0.52, n1, Ground.SIDEWALK)
        b.scatter_trees((e0 + 2, n0 + 2, e1 - 2, n0 + h * 0.18), int(rng.integers(4, 9)), conifer_p=0.1)
        b.scatter_trees((e0 + 2, n1 - h * 0.18, e1 - 2, n1 - 2), int(rng.integers(4, 9)), conifer_p=0.1)
    elif zone is Zone.LOWRISE:
        b.fill(e0, n0, e1, n1, Ground.LAWN)
        for side in (0, 1):
            ne = int(w // 22)
            for i in range(ne):
                ce = e0 + (i + 0.5) * w / ne + rng.uniform(-2, 2)
                cn = n0 + 12 if side == 0 else n1 - 12
                b.building(
                    cn,
                    ce,
                    rng.uniform(8, 12),
                    rng.uniform(9, 14),
                    0.0,
                    float(rng.uniform(4.0, 8.0)),
                    dense_windows=False,
                )
                if rng.random() < 0.7:
                    b.tree(cn + (9 if side == 0 else -9) + rng.uniform(-1, 1), ce + w / ne * 0.4, scale=0.9)
        b.scatter_trees((e0 + 3, n0 + 24, e1 - 3, n1 - 24), int(rng.integers(3, 8)))
    elif zone is Zone.WOODS:
        b.fill(e0, n0, e1, n1, Ground.FOREST)
        b.scatter_trees(
            (e0 + 1, n0 + 1, e1 - 1, n1 - 1), int(w * h / 45), scale=1.15, conifer_p=0.35, min_gap=3.5
        )
    elif zone is Zone.FIELD:
        b.fill(e0, n0, e1, n1, Ground.FIELD)
        if rng.random() < 0.6:
            b.scatter_trees((e0 + 5, n1 - 8, e1 - 5, n1 - 2), int(rng.integers(3, 7)), min_gap=6.0)
    else:  # parking
        b.fill(e0, n0, e1, n1, Ground.PARKING)
        for k in range(int(h // 16)):
            sn = n0 + 8 + 16 * k
            for se in np.arange(e0 + 4, e1 - 4, 2.8):
                b.fill(float(se), sn - 2.5, float(se) + 0.25, sn + 2.5, Ground.STRIPE)
        b.building(
            n1 - 10,
            e0 + w * rng.uniform(0.3, 0.7),
            14,
            w * 0.45,
            0.0,
            float(rng.uniform(4.0, 7.0)),
            dense_windows=False,
        )
        b.scatter_trees((e0 + 1, n0 + 1, e0 + 4, n1 - 20), int(rng.integers(2, 5)), min_gap=8.0)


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


def build_world(seed: int = 0, grid: PlaceGrid | None = None) -> World:
    """Build the sample campus for ``seed`` inside ``grid`` (default: the paper's workspace)."""
    grid = grid or PlaceGrid()
    b = _Builder(seed, grid)
    rng = b.rng
    de = grid.east_max - grid.east_min
    dn = grid.north_max - grid.north_min
    n_e = max(3, round(de / 130.0) + 1)
    n_n = max(3, round(dn / 95.0) + 1)
    road_east = [float(v) for v in np.linspace(grid.east_min + 40, grid.east_max - 40, n_e)]
    road_north = [float(v) for v in np.linspace(grid.north_min + 30, grid.north_max - 30, n_n)]
    road_east = [v + float(rng.uniform(-8, 8)) for v in road_east]
    road_north = [v + float(rng.uniform(-6, 6)) for v in road_north]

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

    zones = _assign_zones(rng, n_e - 1, n_n - 1)
    blocks: list[Block] = []
    for r in range(n_n - 1):
        for c in range(n_e - 1):
            bounds = (
                road_east[c] + SETBACK,
                road_north[r] + SETBACK,
                road_east[c + 1] - SETBACK,
                road_north[r + 1] - SETBACK,
            )
            blocks.append(Block(bounds=bounds, zone=zones[r][c]))
            _fill_block(b, bounds, zones[r][c])
    _lay_roads(b, road_east, road_north)
    # Street trees along some road sides.
    for e in road_east:
        for n in np.arange(road_north[0] + 12, road_north[-1] - 12, 14.0):
            if rng.random() < 0.3 and min(abs(n - rn) for rn in road_north) > 12:
                b.tree(float(n), e + float(rng.choice([-1.0, 1.0])) * 8.0, scale=0.85, conifer_p=0.0)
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
