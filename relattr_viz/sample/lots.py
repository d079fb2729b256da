"""What each kind of lot holds: buildings, trees and ground of one :class:`Zone`, one function per
kind (:func:`fill_lot` picks it). Every draw comes from the builder's random stream, in order."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from relattr_viz.sample.builder import WorldBuilder
from relattr_viz.sample.world import Ground, Zone

__all__ = ["fill_lot"]

#: a lot's (east0, north0, east1, north1)
Bounds = tuple[float, float, float, float]


def fill_lot(b: WorldBuilder, bounds: Bounds, zone: Zone) -> None:
    """Put buildings, trees and ground of ``zone`` into one lot (any size from a strip to a block)."""
    e0, n0, e1, n1 = bounds
    if e1 - e0 < 4 or n1 - n0 < 4:
        return
    _LOTS.get(zone, _parking)(b, bounds)


def _downtown(b: WorldBuilder, bounds: Bounds) -> None:
    """Towers (20-55 m) on a plaza, in a regular grid of sites."""
    rng = b.rng
    e0, n0, e1, n1 = bounds
    w, h = e1 - e0, n1 - n0
    b.fill(e0, n0, e1, n1, Ground.PLAZA)
    nx, ny = max(1, round(w / 35)), max(1, round(h / 32))
    lw, lh = w / nx, h / ny
    for i in range(nx):
        for j in range(ny):
            ce, cn = e0 + (i + 0.5) * lw, n0 + (j + 0.5) * lh
            ln, le = lh * rng.uniform(0.7, 0.88), lw * rng.uniform(0.7, 0.88)
            b.building(cn, ce, ln, le, 0.0, float(rng.uniform(20.0, 55.0)), dense_windows=True)


def _campus(b: WorldBuilder, bounds: Bounds) -> None:
    """Rows of mid-rise buildings along the long sides (one row in a narrow lot), lawn between,
    and now and then a diagonal building among trees in the middle."""
    rng = b.rng
    e0, n0, e1, n1 = bounds
    w, h = e1 - e0, n1 - n0
    b.fill(e0, n0, e1, n1, Ground.LAWN)
    height = float(rng.uniform(9.0, 20.0))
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
        b.scatter_trees((e0 + 2, n0 + h * 0.4, e1 - 2, n1 - h * 0.4), int(rng.integers(3, 7)), conifer_p=0.1)


def _lowrise(b: WorldBuilder, bounds: Bounds) -> None:
    """A street of houses (one row in a narrow lot, two back to back otherwise) with yard trees."""
    rng = b.rng
    e0, n0, e1, n1 = bounds
    w, h = e1 - e0, n1 - n0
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


def _woods(b: WorldBuilder, bounds: Bounds) -> None:
    """Dense trees on forest floor, more or less evergreen."""
    e0, n0, e1, n1 = bounds
    w, h = e1 - e0, n1 - n0
    b.fill(e0, n0, e1, n1, Ground.FOREST)
    b.scatter_trees(
        (e0 + 1, n0 + 1, e1 - 1, n1 - 1),
        max(1, int(w * h / 45)),
        scale=1.15,
        conifer_p=float(b.rng.uniform(0.1, 0.7)),
        min_gap=3.5,
    )


def _field(b: WorldBuilder, bounds: Bounds) -> None:
    """An open field, now and then with a few lone trees."""
    rng = b.rng
    e0, n0, e1, n1 = bounds
    b.fill(e0, n0, e1, n1, Ground.FIELD)
    if rng.random() < 0.5:
        b.scatter_trees((e0 + 2, n0 + 2, e1 - 2, n1 - 2), int(rng.integers(1, 4)), min_gap=12.0)


def _parking(b: WorldBuilder, bounds: Bounds) -> None:
    """Striped parking rows, with a low building at the north end of a big lot."""
    rng = b.rng
    e0, n0, e1, n1 = bounds
    w, h = e1 - e0, n1 - n0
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


_LOTS: dict[Zone, Callable[[WorldBuilder, Bounds], None]] = {
    Zone.DOWNTOWN: _downtown,
    Zone.CAMPUS: _campus,
    Zone.LOWRISE: _lowrise,
    Zone.WOODS: _woods,
    Zone.FIELD: _field,
    Zone.PARKING: _parking,
}
