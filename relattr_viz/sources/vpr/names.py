"""The VPR datasets downloader's image names: ``@east@north@zone@letter@lat@lon@...@.ext``.

Fields, split on ``@`` (the name begins with ``@`` and its last field is the extension with its
dot)::

    @UTM_east@UTM_north@UTM_zone_number@UTM_zone_letter@latitude@longitude@pano_id@tile_num
    @heading@pitch@roll@height@timestamp@note@.ext

Only the UTM coordinates are required; every other field may be empty. Numbers are parsed as
floats, so the downloader's zero padding (``0543256.96``, ``-083.70468``) is not required. The
timestamp is ``YYYYMMDD_hhmmss`` with each part optional from the right (``2019``, ``201906``,
``20190612_13``), read as UTC and taken at the start of the period it names.

Values are checked where they enter: coordinates must be finite (east and north within ±1e8 m,
latitude and longitude within their ranges) and a timestamp must lie between 1970 and 2262, the
times a frame can be stored at (nanoseconds since 1970 in 64 bits).
"""

from __future__ import annotations

import datetime as _dt
import math
import re
from dataclasses import dataclass
from pathlib import Path

from relattr_viz.errors import DatasetError
from relattr_viz.limits import MAX_ABS_MAP_M, MAX_UTIME_US

__all__ = [
    "FIELDS",
    "IMAGE_EXTENSIONS",
    "VprName",
    "format_name",
    "is_vpr_name",
    "parse_name",
    "parse_timestamp",
]

FIELDS = (
    "UTM_east",
    "UTM_north",
    "UTM_zone_number",
    "UTM_zone_letter",
    "latitude",
    "longitude",
    "pano_id",
    "tile_num",
    "heading",
    "pitch",
    "roll",
    "height",
    "timestamp",
    "note",
    "extension",
)
IMAGE_EXTENSIONS = frozenset({".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm"})
#: latitude bands C..X without I and O; N and above are the northern hemisphere
_BANDS = "CDEFGHJKLMNPQRSTUVWX"
_TIMESTAMP = re.compile(r"^(\d{4})(\d{2})?(\d{2})?(?:_(\d{2})(\d{2})?(\d{2})?)?$", re.ASCII)
#: a number as the downloader writes one: ASCII digits, a sign, a point, an exponent; no spaces,
#: underscores or other scripts' digits (which Python's float() would take); inf and nan pass here
#: to be refused as not finite
_NUMBER = re.compile(
    r"^[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?$|^[+-]?(?:inf|infinity|nan)$", re.ASCII | re.IGNORECASE
)
_EPOCH = _dt.datetime(1970, 1, 1, tzinfo=_dt.timezone.utc)


@dataclass(frozen=True)
class VprName:
    """The parsed fields of one image name (None where the field is empty)."""

    east: float
    north: float
    zone: int | None = None
    letter: str | None = None
    latitude: float | None = None
    longitude: float | None = None
    pano_id: str = ""
    tile_num: str = ""
    heading: float | None = None
    pitch: float | None = None
    roll: float | None = None
    height: float | None = None
    timestamp: str = ""
    utime: int | None = None  # microseconds since the epoch (UTC) of ``timestamp``
    note: str = ""
    extension: str = ""

    @property
    def northern(self) -> bool | None:
        """Hemisphere from the zone letter (band N..X north, C..M south); None without a letter."""
        if self.letter is None:
            return None
        return self.letter >= "N"

    @property
    def has_latlon(self) -> bool:
        return self.latitude is not None and self.longitude is not None


def is_vpr_name(name: str) -> bool:
    """Whether ``name`` is meant as a VPR image name: it begins with ``@`` and ends ``@.<ext>``."""
    return name.startswith("@") and "@." in name and name.rfind("@.") == name.rfind("@")


def parse_timestamp(text: str) -> int | None:
    """Microseconds since the epoch (UTC) of ``YYYYMMDD_hhmmss`` (parts optional from the right);
    None when empty. Raises ValueError saying what is wrong."""
    if text == "":
        return None
    m = _TIMESTAMP.match(text)
    if m is None:
        raise ValueError(
            f"{text!r} is not YYYYMMDD_hhmmss (each part optional from the right, e.g. 2019, 20190612_13)"
        )
    year, month, day, hour, minute, second = m.groups()
    if hour is not None and day is None:
        raise ValueError(f"{text!r} gives an hour without a full date (YYYYMMDD_hh...)")
    try:
        t = _dt.datetime(
            int(year),
            int(month or 1),
            int(day or 1),
            int(hour or 0),
            int(minute or 0),
            int(second or 0),
            tzinfo=_dt.timezone.utc,
        )
    except ValueError as exc:
        raise ValueError(f"{text!r} is not a real date and time ({exc})") from exc
    delta = t - _EPOCH
    utime = (delta.days * 86_400 + delta.seconds) * 1_000_000
    if not 0 <= utime <= MAX_UTIME_US:  # frames are stored at nanoseconds since 1970, in 64 bits
        last = _EPOCH + _dt.timedelta(microseconds=MAX_UTIME_US)
        raise ValueError(f"{text!r} is outside the times a frame can be stored at (1970 to {last:%Y-%m-%d})")
    return utime


def _float(fields: list[str], i: int, *, lo: float | None = None, hi: float | None = None) -> float | None:
    text = fields[i]
    if text == "":
        return None
    if _NUMBER.match(text) is None:
        raise ValueError(f"{FIELDS[i]} {text!r} is not a number (ASCII digits, e.g. 543256.96)")
    v = float(text)
    if not math.isfinite(v):
        raise ValueError(f"{FIELDS[i]} {text!r} is not a finite number")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise ValueError(f"{FIELDS[i]} {text!r} is outside [{lo:g}, {hi:g}]")
    return v


def _parse(name: str) -> VprName:
    if not name.startswith("@"):
        raise ValueError("a VPR image name begins with '@'")
    parts = name.split("@")[1:]
    if len(parts) != len(FIELDS):
        raise ValueError(
            f"has {len(parts)} '@'-separated fields, expected {len(FIELDS)} "
            "(@UTM_east@UTM_north@zone@letter@lat@lon@pano_id@tile_num@heading@pitch@roll@height"
            "@timestamp@note@.ext)"
        )
    ext = parts[14]
    if ext.lower() not in IMAGE_EXTENSIONS:
        raise ValueError(
            f"extension {ext!r} is not an image extension ({', '.join(sorted(IMAGE_EXTENSIONS))})"
        )
    east = _float(parts, 0, lo=-MAX_ABS_MAP_M, hi=MAX_ABS_MAP_M)
    north = _float(parts, 1, lo=-MAX_ABS_MAP_M, hi=MAX_ABS_MAP_M)
    for i, v in ((0, east), (1, north)):
        if v is None:
            raise ValueError(f"{FIELDS[i]} is empty (the UTM coordinates are required)")
    assert east is not None and north is not None
    zone: int | None = None
    if parts[2] != "":
        if not (parts[2].isascii() and parts[2].isdigit()) or not 1 <= int(parts[2]) <= 60:
            raise ValueError(f"UTM_zone_number {parts[2]!r} is not a zone 1..60")
        zone = int(parts[2])
    letter: str | None = None
    if parts[3] != "":
        if len(parts[3]) != 1 or parts[3].upper() not in _BANDS:
            raise ValueError(f"UTM_zone_letter {parts[3]!r} is not a latitude band C..X (without I, O)")
        letter = parts[3].upper()
    lat = _float(parts, 4, lo=-90.0, hi=90.0)
    lon = _float(parts, 5, lo=-180.0, hi=180.0)
    if (lat is None) != (lon is None):
        missing = FIELDS[4] if lat is None else FIELDS[5]
        raise ValueError(f"{missing} is empty but the other coordinate is given (give both or neither)")
    try:
        utime = parse_timestamp(parts[12])
    except ValueError as exc:
        raise ValueError(f"timestamp {exc}") from None
    return VprName(
        east=east,
        north=north,
        zone=zone,
        letter=letter,
        latitude=lat,
        longitude=lon,
        pano_id=parts[6],
        tile_num=parts[7],
        heading=_float(parts, 8),
        pitch=_float(parts, 9),
        roll=_float(parts, 10),
        height=_float(parts, 11),
        timestamp=parts[12],
        utime=utime,
        note=parts[13],
        extension=ext,
    )


def parse_name(name: str, path: Path | None = None) -> VprName:
    """Parse one image name; :class:`DatasetError` naming the file and the field that is wrong."""
    try:
        return _parse(name)
    except ValueError as exc:
        raise DatasetError(f"not a valid VPR image name: {exc}", path if path is not None else name) from None


def _coord(v: float, ints: int, decimals: int) -> str:
    """The downloader's ``format_coord``: ``ints`` integer digits (a minus sign counts as one)."""
    return f"{v:0{ints + decimals + 1}.{decimals}f}"


def format_name(
    east: float,
    north: float,
    zone: int | None = None,
    letter: str | None = None,
    latitude: float | None = None,
    longitude: float | None = None,
    *,
    pano_id: str = "",
    tile_num: str = "",
    heading: float | None = None,
    pitch: float | None = None,
    timestamp: str = "",
    note: str = "",
    extension: str = ".jpg",
) -> str:
    """An image name as the VPR datasets downloader writes it (padding included)."""
    fields = [
        _coord(east, 7, 2),
        _coord(north, 7, 2),
        "" if zone is None else f"{zone:02d}",
        letter or "",
        "" if latitude is None else _coord(latitude, 3, 5),
        "" if longitude is None else _coord(longitude, 4, 5),
        pano_id,
        tile_num,
        "" if heading is None else f"{round(heading):03d}",
        "" if pitch is None else f"{round(pitch):03d}",
        "",
        "",
        timestamp,
        note,
        extension,
    ]
    return "@" + "@".join(fields)
