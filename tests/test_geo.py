"""UTM conversions and the geo references stored in MCAP metadata (relattr_viz/geo.py)."""

from __future__ import annotations

import numpy as np
import pytest

from relattr_viz.errors import ConfigError
from relattr_viz.geo import NCLT_GEO, UtmFrame, geo_from_dict, latlon_to_utm, utm_to_latlon
from tests.helpers.vpr import E0, N0


def test_inverse_utm_at_known_points() -> None:
    lat, lon = utm_to_latlon(500_000.0, 0.0, 31)
    assert abs(lat) < 1e-12 and abs(lon - 3.0) < 1e-12  # the equator on zone 31's central meridian
    lat, lon = utm_to_latlon(E0, N0, 31)  # the shared data's place p0000: 051.45118, 0003.00000
    assert abs(lat - 51.45118) < 5e-6 and abs(lon - 3.0) < 1e-12
    # Buenos Aires in 21H (southern hemisphere, false northing)
    e, n, zone, northern = latlon_to_utm(-34.6037, -58.3816)
    assert (zone, northern) == (21, False) and 6.1e6 < n < 6.2e6
    lat, lon = utm_to_latlon(e, n, 21, northern=False)
    assert abs(lat + 34.6037) < 1e-9 and abs(lon + 58.3816) < 1e-9


def test_utm_round_trip_is_far_below_a_millimetre() -> None:
    rng = np.random.default_rng(0)
    lat = rng.uniform(-79, 83, 500)
    zone = rng.integers(1, 61, 500)
    lon = (zone * 6 - 183) + rng.uniform(-3, 3, 500)
    for la, lo, z in zip(lat, lon, zone, strict=True):
        e, n, _, north = latlon_to_utm(la, lo, int(z))
        back_lat, back_lon = utm_to_latlon(e, n, int(z), north)
        assert abs(back_lat - la) < 1e-9 and abs(back_lon - lo) < 1e-9  # 1e-9 deg is 0.1 mm


def test_geo_references_round_trip_through_metadata() -> None:
    utm = UtmFrame(501200.0, 5700400.0, 31, True)
    assert geo_from_dict(utm.to_dict()) == utm
    assert geo_from_dict(None) == NCLT_GEO and geo_from_dict(NCLT_GEO.to_dict()) == NCLT_GEO
    assert not UtmFrame(0.0, 0.0).georeferenced
    with pytest.raises(ConfigError):
        geo_from_dict({"kind": "mercator"})
