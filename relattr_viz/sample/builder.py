"""The sample world's workbench: a ground map to paint, and buildings and trees to place, all drawn
from the world's one random stream (so the same seed builds the same world)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from relattr_viz.grid import PlaceGrid
from relattr_viz.sample.world import GROUND_RES, MARGIN, Building, Ground, Tree

__all__ = ["WorldBuilder"]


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


class WorldBuilder:
    """Accumulates the world's parts while :func:`~relattr_viz.sample.campus.build_world` runs: the
    ground map, buildings and trees, all drawn from one random stream."""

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
