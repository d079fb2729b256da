"""The recording's blueprint (relattr_viz/viz/blueprint.py): built from the data, and a map view that
fits the grid."""

from __future__ import annotations

from relattr_viz.grid import PlaceGrid
from relattr_viz.viz.blueprint import build_blueprint
from tests.helpers.recording import Run


def test_blueprint_is_built_from_the_data(run: Run) -> None:
    import rerun.blueprint as rrb

    bp = build_blueprint(run.grid, 7, ("brs", "rrs"))
    assert isinstance(bp, rrb.Blueprint)


def test_the_geo_view_zooms_out_to_fit_a_larger_grid() -> None:
    from relattr_viz.viz.blueprint import map_zoom

    assert map_zoom(PlaceGrid(), 42.29) == 15.0 == map_zoom(PlaceGrid(), None)  # NCLT's campus as before
    wide = map_zoom(PlaceGrid(-1200, 1200, -400, 400), 51.45)  # a VPR set 2.4 km across
    assert 13.0 <= wide < 15.0 and map_zoom(PlaceGrid(-5e4, 5e4, -5e4, 5e4), 37.7) < wide
