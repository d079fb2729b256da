"""NCLT local metres to WGS84 latitude/longitude.

NCLT's local frame has x north, y east, z down, with its origin at 42.293227 N, -83.709657 E,
270 m. Over a campus a few km across an equirectangular (local tangent plane) approximation is
accurate to centimetres, which is far below the ground truth's own error.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["NCLT_ORIGIN", "local_to_latlon"]

NCLT_ORIGIN = (42.293227, -83.709657, 270.0)
_EARTH_A = 6378137.0  # WGS84 semi-major axis
_EARTH_E2 = 6.69437999014e-3


def local_to_latlon(
    x_north: npt.ArrayLike,
    y_east: npt.ArrayLike,
    z_down: npt.ArrayLike | None = None,
    origin: tuple[float, float, float] = NCLT_ORIGIN,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Latitude, longitude (degrees) and altitude (m) of local NCLT positions."""
    lat0, lon0, alt0 = origin
    phi = np.radians(lat0)
    s = np.sin(phi)
    # Radii of curvature in the meridian and the prime vertical.
    r_n = _EARTH_A * (1 - _EARTH_E2) / (1 - _EARTH_E2 * s * s) ** 1.5
    r_e = _EARTH_A / np.sqrt(1 - _EARTH_E2 * s * s)
    x = np.asarray(x_north, dtype=np.float64)
    y = np.asarray(y_east, dtype=np.float64)
    lat = lat0 + np.degrees(x / r_n)
    lon = lon0 + np.degrees(y / (r_e * np.cos(phi)))
    z = np.zeros_like(x) if z_down is None else np.asarray(z_down, dtype=np.float64)
    alt = alt0 - z
    return lat, lon, alt
