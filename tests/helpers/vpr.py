"""VPR image folders made for the tests: places on a UTM grid, one small image each, named as the
VPR datasets downloader names them; and converting such a folder."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from relattr_viz.conversion.options import ConvertOptions, ConvertSummary
from relattr_viz.conversion.pipeline import convert_session
from relattr_viz.geo import utm_to_latlon
from relattr_viz.mcapio.reader import SessionReader
from relattr_viz.sources.vpr import format_name, open_vpr_folder
from relattr_viz.sources.vpr.names import FIELDS
from tests.helpers.paths import REPO

E0, N0 = 500_000.0, 5_700_000.0  # UTM 31U, as in ../shared/data/vpr-pairs-lowres
OPTS = ConvertOptions(workers=1)
GIST = REPO / "relattr_viz" / "models" / "gist.safetensors"


@dataclass(frozen=True)
class Place:
    east: float
    north: float
    zone: int | None = 31
    letter: str | None = "U"
    latlon: bool = True
    heading: float | None = None
    timestamp: str = ""
    note: str = ""


def place_image(k: int, h: int = 24, w: int = 32, *, gray: bool = False, noise: float = 0.0) -> np.ndarray:
    """A small image that differs between places: a coloured block whose position and hue code ``k``."""
    rng = np.random.default_rng(k)
    img = np.full((h, w, 3), 40, dtype=np.uint8)
    y, x = (k * 5) % max(1, h - 6), (k * 7) % max(1, w - 8)
    img[y : y + 6, x : x + 8] = rng.integers(80, 255, 3, dtype=np.uint8)
    img[h // 2 :, :] = (k * 37) % 200 + 30
    if noise:
        img = np.clip(img + np.random.default_rng(1000 + k).normal(0, noise, img.shape), 0, 255).astype(
            np.uint8
        )
    return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if gray else img


def write_folder(
    folder: Path, places: list[Place], *, ext: str = ".png", size: tuple[int, int] = (24, 32), **kw: Any
) -> list[Path]:
    """Write one image per place, named as the VPR datasets downloader names it."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for k, p in enumerate(places):
        lat = lon = None
        if p.latlon and p.zone is not None:
            lat_a, lon_a = utm_to_latlon(p.east, p.north, p.zone, (p.letter or "N") >= "N")
            lat, lon = float(lat_a), float(lon_a)
        name = format_name(
            p.east,
            p.north,
            p.zone,
            p.letter,
            lat,
            lon,
            pano_id=f"p{k:04d}",
            heading=p.heading,
            timestamp=p.timestamp,
            note=p.note or f"p{k:04d}",
            extension=ext,
        )
        ok, buf = cv2.imencode(ext, place_image(k, *size, **kw))
        assert ok
        path = folder / name
        path.write_bytes(buf.tobytes())
        paths.append(path)
    return paths


def grid_places(cols: int, rows: int, spacing: float = 100.0, **kw: Any) -> list[Place]:
    return [Place(E0 + spacing * c, N0 + spacing * r, **kw) for r in range(rows) for c in range(cols)]


def convert(folder: Path, out: Path, options: ConvertOptions = OPTS, **kw: Any) -> ConvertSummary:
    return convert_session(open_vpr_folder(folder), out, options, **kw)


def info_and_frames(path: Path):  # type: ignore[no-untyped-def]
    with SessionReader(path) as r:
        return r.info, r.frames(), r.gps(), [j for _, j in r.images()]


def name_with(**fields: str) -> str:
    """A valid name (UTM 31U at 500000, 5700000) with some fields replaced."""
    values = dict.fromkeys(FIELDS, "")
    values.update(UTM_east="500000", UTM_north="5700000", UTM_zone_number="31", UTM_zone_letter="U")
    values.update(extension=".jpg")
    values.update(fields)
    return "@" + "@".join(values.values())
