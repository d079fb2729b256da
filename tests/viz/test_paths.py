"""Entity paths and map coordinates (relattr_viz/viz/paths.py)."""

from __future__ import annotations

from relattr_viz.viz.paths import map_xy


def test_map_puts_north_up_and_east_right() -> None:
    xy = map_xy([0.0, 10.0], [0.0, 5.0])
    assert xy[1, 0] > xy[0, 0]  # east is to the right
    assert xy[1, 1] < xy[0, 1]  # north is up: screen y points down
