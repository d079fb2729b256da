"""Local metres to WGS84 latitude/longitude: NCLT's tangent plane and UTM.

A session's local frame is x north, y east, z down, in metres. How it sits on the Earth is its
*geo reference*:

- :class:`TangentPlane` (NCLT): origin at 42.293227 N, -83.709657 E, 270 m. Over a campus a few
  km across an equirectangular (local tangent plane) approximation is accurate to centimetres,
  which is far below the ground truth's own error.
- :class:`UtmFrame` (VPR image folders): x = UTM northing - origin northing, y = UTM easting -
  origin easting, in one UTM zone. Latitude/longitude come from the inverse transverse Mercator
  projection (Krüger's series to n^4, as in Karney 2011: far below a millimetre within a zone).

An MCAP stores its reference in the ``geo`` entry of its metadata record; a file without one is an
NCLT session (:data:`NCLT_GEO`), so NCLT files need no new entry.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from relattr_viz.errors import ConfigError

__all__ = [
    "NCLT_GEO",
    "NCLT_ORIGIN",
    "GeoReference",
    "TangentPlane",
    "UtmFrame",
    "geo_from_dict",
    "latlon_to_utm",
    "local_to_latlon",
    "utm_to_latlon",
    "utm_zone_of",
]

NCLT_ORIGIN = (42.293227, -83.709657, 270.0)
_EARTH_A = 6378137.0  # WGS84 semi-major axis
_EARTH_F = 1 / 298.257223563  # WGS84 flattening
_EARTH_E2 = 6.69437999014e-3

_F64 = npt.NDArray[np.float64]


def local_to_latlon(
    x_north: npt.ArrayLike,
    y_east: npt.ArrayLike,
    z_down: npt.ArrayLike | None = None,
    origin: tuple[float, float, float] = NCLT_ORIGIN,
) -> tuple[_F64, _F64, _F64]:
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


# -- UTM (transverse Mercator, Krüger series) ------------------------------------------------------

_K0 = 0.9996
_FALSE_EAST = 500_000.0
_FALSE_NORTH_SOUTH = 10_000_000.0
_N = _EARTH_F / (2 - _EARTH_F)
_A_RECT = _EARTH_A / (1 + _N) * (1 + _N**2 / 4 + _N**4 / 64)  # rectifying radius
_ALPHA = (
    _N / 2 - 2 * _N**2 / 3 + 5 * _N**3 / 16 + 41 * _N**4 / 180,
    13 * _N**2 / 48 - 3 * _N**3 / 5 + 557 * _N**4 / 1440,
    61 * _N**3 / 240 - 103 * _N**4 / 140,
    49561 * _N**4 / 161280,
)
_BETA = (
    _N / 2 - 2 * _N**2 / 3 + 37 * _N**3 / 96 - _N**4 / 360,
    _N**2 / 48 + _N**3 / 15 - 437 * _N**4 / 1440,
    17 * _N**3 / 480 - 37 * _N**4 / 840,
    4397 * _N**4 / 161280,
)
_DELTA = (
    2 * _N - 2 * _N**2 / 3 - 2 * _N**3 + 116 * _N**4 / 45,
    7 * _N**2 / 3 - 8 * _N**3 / 5 - 227 * _N**4 / 45,
    56 * _N**3 / 15 - 136 * _N**4 / 35,
    4279 * _N**4 / 630,
)


def _check_zone(zone: int) -> None:
    if not 1 <= int(zone) <= 60:
        raise ConfigError(f"UTM zone must be 1..60, got {zone}")


def _central_meridian(zone: int) -> float:
    return float(np.radians(6.0 * zone - 183.0))


def utm_to_latlon(
    east: npt.ArrayLike, north: npt.ArrayLike, zone: int, northern: bool = True
) -> tuple[_F64, _F64]:
    """WGS84 latitude and longitude (degrees) of UTM coordinates (metres) in ``zone``."""
    _check_zone(zone)
    e = np.asarray(east, dtype=np.float64)
    n = np.asarray(north, dtype=np.float64)
    xi = (n - (0.0 if northern else _FALSE_NORTH_SOUTH)) / (_K0 * _A_RECT)
    eta = (e - _FALSE_EAST) / (_K0 * _A_RECT)
    xi_p, eta_p = xi.copy(), eta.copy()
    for j, b in enumerate(_BETA, start=1):
        xi_p -= b * np.sin(2 * j * xi) * np.cosh(2 * j * eta)
        eta_p -= b * np.cos(2 * j * xi) * np.sinh(2 * j * eta)
    chi = np.arcsin(np.sin(xi_p) / np.cosh(eta_p))
    phi = chi.copy()
    for j, d in enumerate(_DELTA, start=1):
        phi += d * np.sin(2 * j * chi)
    lam = _central_meridian(zone) + np.arctan2(np.sinh(eta_p), np.cos(xi_p))
    lon = (np.degrees(lam) + 180.0) % 360.0 - 180.0
    return np.degrees(phi), lon


def latlon_to_utm(
    lat: npt.ArrayLike, lon: npt.ArrayLike, zone: int | None = None
) -> tuple[_F64, _F64, int, bool]:
    """UTM easting, northing (metres), zone and hemisphere (northern?) of WGS84 positions.

    ``zone`` defaults to the zone of the first position (:func:`utm_zone_of`); every position is
    projected into that one zone, and the hemisphere is the first position's.
    """
    la = np.atleast_1d(np.asarray(lat, dtype=np.float64))
    lo = np.atleast_1d(np.asarray(lon, dtype=np.float64))
    if zone is None:
        zone = utm_zone_of(float(la.flat[0]), float(lo.flat[0]))
    _check_zone(zone)
    northern = bool(la.flat[0] >= 0)
    phi = np.radians(np.asarray(lat, dtype=np.float64))
    dlam = np.radians(np.asarray(lon, dtype=np.float64)) - _central_meridian(zone)
    dlam = (dlam + np.pi) % (2 * np.pi) - np.pi
    c = 2 * np.sqrt(_N) / (1 + _N)
    t = np.sinh(np.arctanh(np.sin(phi)) - c * np.arctanh(c * np.sin(phi)))
    xi_p = np.arctan2(t, np.cos(dlam))
    eta_p = np.arctanh(np.sin(dlam) / np.sqrt(1 + t * t))
    xi, eta = xi_p.copy(), eta_p.copy()
    for j, a in enumerate(_ALPHA, start=1):
        xi += a * np.sin(2 * j * xi_p) * np.cosh(2 * j * eta_p)
        eta += a * np.cos(2 * j * xi_p) * np.sinh(2 * j * eta_p)
    east = _FALSE_EAST + _K0 * _A_RECT * eta
    north = _K0 * _A_RECT * xi + (0.0 if northern else _FALSE_NORTH_SOUTH)
    return east, north, int(zone), northern


def utm_zone_of(lat: float, lon: float) -> int:
    """The standard UTM zone number of a position (the Norway and Svalbard exceptions aside)."""
    lon = (float(lon) + 180.0) % 360.0 - 180.0
    return min(int((lon + 180.0) // 6.0) + 1, 60)


# -- geo references ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class TangentPlane:
    """A local tangent plane at an origin (NCLT's convention)."""

    latitude: float
    longitude: float
    altitude: float = 0.0

    @property
    def georeferenced(self) -> bool:
        return True

    def to_latlon(
        self, x_north: npt.ArrayLike, y_east: npt.ArrayLike, z_down: npt.ArrayLike | None = None
    ) -> tuple[_F64, _F64, _F64]:
        """Latitude, longitude (degrees) and altitude (m) of local positions."""
        return local_to_latlon(x_north, y_east, z_down, (self.latitude, self.longitude, self.altitude))

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": "tangent",
            "latitude": self.latitude,
            "longitude": self.longitude,
            "altitude": self.altitude,
        }

    def describe(self) -> str:
        return f"tangent plane at {self.latitude:.6f}, {self.longitude:.6f}"


@dataclass(frozen=True)
class UtmFrame:
    """A local frame whose origin is a UTM position: x = northing - origin, y = easting - origin.

    ``zone`` is None when the images named no zone and no latitude/longitude: positions are then
    still metric and comparable between sessions that share the origin, but not on the Earth.
    """

    origin_east: float
    origin_north: float
    zone: int | None = None
    northern: bool = True
    altitude: float = 0.0

    def __post_init__(self) -> None:
        if self.zone is not None:
            _check_zone(self.zone)

    @property
    def georeferenced(self) -> bool:
        return self.zone is not None

    @property
    def zone_label(self) -> str:
        """``31N`` / ``19S`` (zone number and hemisphere), or ``unknown``."""
        if self.zone is None:
            return "unknown"
        return f"{self.zone}{'N' if self.northern else 'S'}"

    def to_local(self, east: npt.ArrayLike, north: npt.ArrayLike) -> tuple[_F64, _F64]:
        """(x north, y east) in metres of UTM easting/northing."""
        e = np.asarray(east, dtype=np.float64)
        n = np.asarray(north, dtype=np.float64)
        return n - self.origin_north, e - self.origin_east

    def to_latlon(
        self, x_north: npt.ArrayLike, y_east: npt.ArrayLike, z_down: npt.ArrayLike | None = None
    ) -> tuple[_F64, _F64, _F64]:
        """Latitude, longitude (degrees) and altitude (m) of local positions."""
        if self.zone is None:
            raise ConfigError("this session's UTM zone is unknown, so it has no latitude/longitude")
        x = np.asarray(x_north, dtype=np.float64)
        y = np.asarray(y_east, dtype=np.float64)
        lat, lon = utm_to_latlon(self.origin_east + y, self.origin_north + x, self.zone, self.northern)
        z = np.zeros_like(x) if z_down is None else np.asarray(z_down, dtype=np.float64)
        return lat, lon, self.altitude - z

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": "utm",
            "zone": self.zone,
            "hemisphere": "north" if self.northern else "south",
            "origin_east": self.origin_east,
            "origin_north": self.origin_north,
            "altitude": self.altitude,
        }

    def describe(self) -> str:
        return f"UTM zone {self.zone_label}, origin {self.origin_east:.2f} E {self.origin_north:.2f} N"


GeoReference = TangentPlane | UtmFrame

NCLT_GEO = TangentPlane(*NCLT_ORIGIN)


def geo_from_dict(d: dict[str, Any] | None) -> GeoReference:
    """The reference stored in a metadata record's ``geo`` entry; None (absent) is NCLT's."""
    if d is None:
        return NCLT_GEO
    try:
        kind = d["kind"]
        if kind == "tangent":
            return TangentPlane(float(d["latitude"]), float(d["longitude"]), float(d.get("altitude", 0.0)))
        if kind == "utm":
            zone = d.get("zone")
            hemisphere = d.get("hemisphere", "north")
            if hemisphere not in ("north", "south"):
                raise ValueError(f"hemisphere must be north or south, got {hemisphere!r}")
            return UtmFrame(
                origin_east=float(d["origin_east"]),
                origin_north=float(d["origin_north"]),
                zone=None if zone is None else int(zone),
                northern=hemisphere == "north",
                altitude=float(d.get("altitude", 0.0)),
            )
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"geo reference is incomplete or malformed: {exc}") from exc
    raise ConfigError(f"geo reference of unknown kind {kind!r}")
