from __future__ import annotations

import numpy as np
import pytest

from relattr_viz.errors import ConfigError
from relattr_viz.geo import NCLT_ORIGIN, local_to_latlon
from relattr_viz.grid import NO_CLASS, GridSpec, PlaceGrid, extent_bounds
from relattr_viz.sources.nclt.groundtruth import load_groundtruth
from tests.helpers.paths import shared_path


def test_paper_grid_cells_and_axis_order() -> None:
    g = PlaceGrid()
    assert g.num_classes == 100
    assert g.cell_size == pytest.approx((87.0, 45.0))
    # south-west corner is class 0, north-east corner class 99; x is north, y is east
    assert g.classify(-330.0, -740.0)[()] == 0
    assert g.classify(120.0, 130.0)[()] == 99
    # one cell east of the corner is class 1; one cell north is class 10
    assert g.classify(-330.0 + 1, -740.0 + 87.5)[()] == 1
    assert g.classify(-330.0 + 45.5, -740.0 + 1)[()] == 10
    assert g.classify(121.0, 0.0)[()] == NO_CLASS
    assert g.classify(np.nan, 0.0)[()] == NO_CLASS


def test_cell_bounds_round_trip() -> None:
    g = PlaceGrid(cols=5, rows=4)
    for cid in range(g.num_classes):
        e0, n0, e1, n1 = g.cell_bounds(cid)
        assert g.classify((n0 + n1) / 2, (e0 + e1) / 2)[()] == cid
    assert PlaceGrid.from_dict(g.to_dict()) == g
    with pytest.raises(ConfigError):
        PlaceGrid(cols=0)
    with pytest.raises(ConfigError):
        PlaceGrid(east_min=1.0, east_max=0.0)


@pytest.mark.parametrize("session", ["2012-08-04", "2012-04-29"])
def test_real_ground_truth_lies_inside_the_paper_grid(session: str) -> None:
    csv = shared_path("data", "nclt-sample", "derived", f"groundtruth_{session}_velodyne_synced.csv")
    gt = load_groundtruth(csv)
    g = PlaceGrid()
    classes = g.classify(gt.xyz[:, 0], gt.xyz[:, 1])
    assert np.all(classes != NO_CLASS)  # every pose inside in the paper's (y, x) order
    swapped = g.classify(gt.xyz[:, 1], gt.xyz[:, 0])
    assert np.mean(swapped != NO_CLASS) < 0.6  # the other order would lose many poses
    assert len(np.unique(classes)) >= 30


def test_origin_maps_to_nclt_latlon() -> None:
    lat, lon, alt = local_to_latlon(0.0, 0.0, 0.0)
    assert (float(lat), float(lon), float(alt)) == pytest.approx(NCLT_ORIGIN)
    lat2, _, _ = local_to_latlon(111.0, 0.0)
    assert float(lat2) - NCLT_ORIGIN[0] == pytest.approx(0.001, rel=0.01)  # ~111 m per 0.001 deg
    _, lon3, _ = local_to_latlon(0.0, 100.0)
    assert float(lon3) > NCLT_ORIGIN[1]  # east is increasing longitude


# -- grids -------------------------------------------------------------------------------------------


def test_grid_spec_resolves_over_bounds() -> None:
    assert GridSpec().resolve((-740.0, 130.0, -330.0, 120.0)) == PlaceGrid()
    assert GridSpec.parse("4x2").resolve((0, 8, 0, 2)) == PlaceGrid(0, 8, 0, 2, 4, 2)
    assert GridSpec.parse(None, "-10,10,0,5").resolve((0, 1, 0, 1)) == PlaceGrid(-10, 10, 0, 5, 10, 10)
    sized = GridSpec(cell_size=50.0).resolve((0.0, 120.0, 0.0, 100.0))
    assert (sized.cols, sized.rows, sized.east_max, sized.north_max) == (3, 2, 150.0, 100.0)
    assert extent_bounds([5.0, 5.0], [2.0, 4.0]) == (2.0, 4.0, 4.5, 5.5)  # a line gets 1 m of width
    # each error names the option whose value is wrong (the CLI spells it as its flag)
    for args, needle, option in [
        (("10",), "COLSxROWS", "grid_cells"),
        (("0x3",), "at least 1x1", "grid_cells"),
        ((None, "1,2,3"), "four numbers", "grid_bounds"),
        ((None, "5,1,0,1"), "E1 > E0", "grid_bounds"),
        (("3x3", None, 10.0), "not both", "grid_cell_size"),
        ((None, None, -1.0), "positive", "grid_cell_size"),
    ]:
        with pytest.raises(ConfigError, match=needle) as err:
            GridSpec.parse(*args)  # type: ignore[arg-type]
        assert err.value.option == option and "--" not in str(err.value)
