"""VPR image folders as sessions: names, poses, GPS, times, grids, errors, and convert + localize."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from relattr_viz.conversion.options import ConvertOptions, ConvertSummary
from relattr_viz.conversion.pipeline import convert_session
from relattr_viz.errors import ConfigError, DatasetError, McapFormatError
from relattr_viz.geo import NCLT_GEO, UtmFrame, geo_from_dict, latlon_to_utm, utm_to_latlon, utm_zone_of
from relattr_viz.grid import GridSpec, PlaceGrid, extent_bounds
from relattr_viz.mcapio.reader import SessionReader
from relattr_viz.sources.nclt.source import SessionSource
from relattr_viz.sources.registry import open_source
from relattr_viz.sources.types import SKIP_UNREADABLE
from relattr_viz.sources.vpr import VprSource, format_name, open_vpr_folder, parse_name, parse_timestamp
from relattr_viz.sources.vpr.names import FIELDS

from .conftest import shared_path

E0, N0 = 500_000.0, 5_700_000.0  # UTM 31U, as in ../shared/data/vpr-pairs-lowres
OPTS = ConvertOptions(workers=1)
GIST = Path(__file__).resolve().parents[1] / "relattr_viz" / "models" / "gist.safetensors"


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


# -- names ------------------------------------------------------------------------------------------


def test_parse_a_full_name_and_the_downloaders_example() -> None:
    n = parse_name("@0543256.96@4178906.46@10@S@037.75590@-122.49310@_PwDyJM8IcQ@@@@@@@@.jpg")
    assert (n.east, n.north, n.zone, n.letter) == (543256.96, 4178906.46, 10, "S")
    assert (n.latitude, n.longitude, n.pano_id, n.extension) == (37.7559, -122.4931, "_PwDyJM8IcQ", ".jpg")
    assert n.heading is None and n.utime is None and n.northern is True
    full = parse_name(
        "@0500010.00@5700020.00@31@U@051.45127@0003.00014@pano@03@090@-05@1.5@2.0@20190612_130501@n1@.PNG"
    )
    assert (full.tile_num, full.heading, full.pitch, full.roll, full.height) == ("03", 90.0, -5.0, 1.5, 2.0)
    assert full.note == "n1" and full.timestamp == "20190612_130501" and full.extension == ".PNG"
    assert full.utime == parse_timestamp("20190612_130501") == 1_560_344_701_000_000


def test_parse_a_sparse_name_and_negative_coordinates() -> None:
    n = parse_name("@500000@5700000@@@@@@@@@@@@@.jpg")
    assert (n.east, n.north) == (500000.0, 5700000.0)
    assert n.zone is None and n.letter is None and n.latitude is None and not n.has_latlon
    assert n.northern is None and n.heading is None and n.pano_id == ""
    s = parse_name("@0373316.98@6169053.25@21@H@-034.60370@-058.38160@@@@@@@@@.jpg")
    assert (s.latitude, s.longitude, s.letter, s.northern) == (-34.6037, -58.3816, "H", False)
    assert s.zone == utm_zone_of(-34.6037, -58.3816) == 21


@pytest.mark.parametrize(
    ("text", "iso"),
    [
        ("2019", "2019-01-01T00:00:00"),
        ("201906", "2019-06-01T00:00:00"),
        ("20190612", "2019-06-12T00:00:00"),
        ("20190612_13", "2019-06-12T13:00:00"),
        ("20190612_1305", "2019-06-12T13:05:00"),
        ("20190612_130501", "2019-06-12T13:05:01"),
    ],
)
def test_partial_timestamps_start_their_period(text: str, iso: str) -> None:
    expected = int(np.datetime64(iso, "us").astype(np.int64))
    assert parse_timestamp(text) == expected


@pytest.mark.parametrize(
    "text",
    ["19", "2019_", "20191301", "20190230", "2019061", "201906_12", "20190612_1", "20190612_250000", "2019x"],
)
def test_bad_timestamps_say_why(text: str) -> None:
    with pytest.raises(ValueError, match=r"timestamp|YYYYMMDD|date"):
        parse_timestamp(text)
    with pytest.raises(DatasetError, match="timestamp"):
        parse_name(name_with(timestamp=text))


def name_with(**fields: str) -> str:
    """A valid name (UTM 31U at 500000, 5700000) with some fields replaced."""
    values = dict.fromkeys(FIELDS, "")
    values.update(UTM_east="500000", UTM_north="5700000", UTM_zone_number="31", UTM_zone_letter="U")
    values.update(extension=".jpg")
    values.update(fields)
    return "@" + "@".join(values.values())


@pytest.mark.parametrize(
    ("name", "needles"),
    [
        (name_with()[: -len("@.jpg")] + ".jpg", ("14 '@'-separated fields", "expected 15")),
        (name_with() + "@.jpg", ("16 '@'-separated fields",)),
        (name_with(extension=".txt"), ("extension '.txt'",)),
        (name_with(UTM_east=""), ("UTM_east is empty",)),
        (name_with(UTM_north=""), ("UTM_north is empty",)),
        (name_with(UTM_east="5o0000"), ("UTM_east '5o0000' is not a number",)),
        (name_with(UTM_north="nan"), ("UTM_north 'nan' is not a finite number",)),
        (name_with(UTM_zone_number="61"), ("UTM_zone_number '61'",)),
        (name_with(UTM_zone_number="3a"), ("UTM_zone_number '3a'",)),
        (name_with(UTM_zone_letter="I"), ("UTM_zone_letter 'I'",)),
        (name_with(UTM_zone_letter="UU"), ("UTM_zone_letter 'UU'",)),
        (name_with(latitude="91", longitude="3"), ("latitude '91' is outside",)),
        (name_with(latitude="51", longitude="-181"), ("longitude '-181' is outside",)),
        (name_with(latitude="51"), ("longitude is empty",)),
        (name_with(heading="east"), ("heading 'east' is not a number",)),
        (name_with(pitch="x"), ("pitch 'x'",)),
        (name_with(height="1e999"), ("height '1e999' is not a finite number",)),
        (name_with(timestamp="2019_"), ("timestamp '2019_'",)),
    ],
)
def test_bad_names_name_the_file_and_the_field(name: str, needles: tuple[str, ...], tmp_path: Path) -> None:
    with pytest.raises(DatasetError) as err:
        parse_name(name, tmp_path / name)
    msg = str(err.value)
    assert msg.startswith(str(tmp_path / name)) and "not a valid VPR image name" in msg
    for n in needles:
        assert n in msg, msg
    assert "\n" not in msg


def test_format_name_pads_as_the_downloader_does() -> None:
    name = format_name(543256.96, 4178906.46, 10, "S", 37.7559, -122.4931, pano_id="_PwDyJM8IcQ")
    assert name == "@0543256.96@4178906.46@10@S@037.75590@-122.49310@_PwDyJM8IcQ@@@@@@@@.jpg"
    assert format_name(1.0, 2.0, latitude=-83.70468, longitude=-8.5, heading=7, timestamp="2019") == (
        "@0000001.00@0000002.00@@@-83.70468@-008.50000@@@007@@@@2019@@.jpg"
    )


# -- UTM ------------------------------------------------------------------------------------------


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


# -- convert ------------------------------------------------------------------------------------------


def test_poses_heading_gps_and_default_grid(tmp_path: Path) -> None:
    places = [
        Place(E0 + 10, N0 + 20, heading=90),
        Place(E0 + 250, N0 + 20, latlon=False),
        Place(E0 + 130, N0 + 420, heading=180),
        Place(E0 + 40.5, N0 + 310.25, latlon=False, heading=0),
    ]
    folder = tmp_path / "city" / "images" / "test" / "database"
    write_folder(folder, places)
    out = tmp_path / "db.mcap"
    summary = convert(folder, out)
    assert summary.frames_written == 4 and summary.frames_seen == 4
    info, frames, gps, jpegs = info_and_frames(out)
    assert info.session == "city/test/database" and info.format == "vpr" and info.camera is None
    # the origin is the centre of the extent, rounded to whole metres
    geo = info.geo
    assert isinstance(geo, UtmFrame) and (geo.zone, geo.northern) == (31, True)
    assert (geo.origin_east, geo.origin_north) == (E0 + 130, N0 + 220)
    md = info.metadata
    assert md["geo"] == geo.to_dict()
    assert (md["time_source"], md["orientation"], md["gps_source"]) == (
        "synthetic",
        "heading+identity",
        "name+utm",
    )
    assert "camera" not in md["options"] and md["options"]["scale"] == 1.0  # VPR default: no resize
    # synthetic times keep the name order; positions x north, y east, z 0 from the origin
    names = sorted(p.name for p in folder.iterdir())
    got = [next(i for i, p in enumerate(places) if nm.startswith(f"@{p.east:010.2f}@")) for nm in names]
    assert sorted(got) == [0, 1, 2, 3]
    expected_xyz = np.array(
        [[places[i].north - geo.origin_north, places[i].east - geo.origin_east, 0] for i in got]
    )
    np.testing.assert_allclose(frames.xyz, expected_xyz, atol=1e-9)
    assert list(frames.utime) == [1_000_000, 2_000_000, 3_000_000, 4_000_000]
    # heading 90 -> yaw pi/2 about z down; no heading -> identity
    for row, i in enumerate(got):
        yaw = np.radians(places[i].heading or 0.0)
        np.testing.assert_allclose(
            frames.quat_xyzw[row], [0, 0, np.sin(yaw / 2), np.cos(yaw / 2)], atol=1e-12
        )
    # GPS: the name's lat/lon where given (5 decimals), else computed from UTM
    for row, i in enumerate(got):
        p = places[i]
        lat, lon = utm_to_latlon(p.east, p.north, 31)
        if p.latlon:
            assert (gps.latitude[row], gps.longitude[row]) == (round(float(lat), 5), round(float(lon), 5))
        else:
            assert abs(gps.latitude[row] - lat) < 1e-12 and abs(gps.longitude[row] - lon) < 1e-12
    # the default grid: 10 x 10 over the extent, in local metres
    assert info.grid == PlaceGrid(-120.0, 120.0, -200.0, 200.0, 10, 10)
    np.testing.assert_array_equal(frames.class_id, info.grid.classify(frames.xyz[:, 0], frames.xyz[:, 1]))
    assert summary.outside_grid == 0
    # upright, not rotated: 24 x 32 stays 24 rows x 32 columns
    img = cv2.imdecode(np.frombuffer(jpegs[0], np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (24, 32, 3)


def test_grid_options_and_grid_from_share_grid_and_origin(tmp_path: Path, make_session) -> None:  # type: ignore[no-untyped-def]
    write_folder(tmp_path / "db", grid_places(4, 3))
    write_folder(tmp_path / "q", [Place(E0 + 50, N0 + 50), Place(E0 + 260, N0 + 150), Place(E0 + 900, N0)])
    db = tmp_path / "db.mcap"
    convert(tmp_path / "db", db, ConvertOptions(workers=1, grid=GridSpec.parse("4x3")))
    q = tmp_path / "q.mcap"
    summary = convert(tmp_path / "q", q, ConvertOptions(workers=1, grid_from=db))
    db_info, _, _, _ = info_and_frames(db)
    q_info, q_frames, _, _ = info_and_frames(q)
    assert db_info.grid == PlaceGrid(-150.0, 150.0, -100.0, 100.0, 4, 3)
    assert q_info.grid == db_info.grid and q_info.geo == db_info.geo
    assert q_info.metadata["grid_from"] == str(db) and q_info.metadata["utm_zone_source"] == "reference"
    np.testing.assert_allclose(q_frames.xyz[:, :2], [[-50, -100], [50, 110], [-100, 750]])
    assert list(q_frames.class_id) == [0, 11, -1] and summary.outside_grid == 1
    assert any(f"from {db}" in n for n in summary.notes)
    # without --grid-from the queries get a frame of their own, which localize refuses
    alone = tmp_path / "alone.mcap"
    convert(tmp_path / "q", alone, ConvertOptions(workers=1, grid=db_info.grid))
    assert info_and_frames(alone)[0].geo != db_info.geo
    # a cell size; and --grid-from with a --grid-* option is refused
    sized = tmp_path / "sized.mcap"
    convert(tmp_path / "db", sized, ConvertOptions(workers=1, grid=GridSpec(cell_size=120.0)))
    assert info_and_frames(sized)[0].grid == PlaceGrid(-150.0, 210.0, -100.0, 140.0, 3, 2)
    with pytest.raises(ConfigError, match="not both"):
        convert(tmp_path / "q", tmp_path / "x.mcap", ConvertOptions(grid_from=db, grid=GridSpec()))
    # another zone than the reference's: an error naming both
    write_folder(tmp_path / "q32", [Place(E0, N0, zone=32)])
    with pytest.raises(DatasetError, match=r"zone 32N but .*db\.mcap .* zone 31N") as err:
        convert(tmp_path / "q32", tmp_path / "x.mcap", ConvertOptions(workers=1, grid_from=db))
    assert "@32@" in str(err.value)
    # an NCLT session's frame cannot be shared with a VPR folder, nor the other way round
    sess = make_session(n_frames=3, extra=False)
    nclt = tmp_path / "nclt.mcap"
    convert_session(SessionSource(sess.date, sess.gt_path, images_dir=sess.images_dir), nclt, OPTS)
    with pytest.raises(McapFormatError, match="is an NCLT session"):
        convert(tmp_path / "q", tmp_path / "x.mcap", ConvertOptions(workers=1, grid_from=nclt))
    with pytest.raises(McapFormatError, match="is a VPR session"):
        convert_session(
            SessionSource(sess.date, sess.gt_path, images_dir=sess.images_dir),
            tmp_path / "y.mcap",
            ConvertOptions(workers=1, grid_from=db),
        )
    assert not (tmp_path / "x.mcap").exists() and not (tmp_path / "y.mcap").exists()


def test_mixed_zones_name_two_files(tmp_path: Path) -> None:
    paths = write_folder(tmp_path / "f", [Place(E0, N0), Place(E0 + 5, N0), Place(E0, N0, zone=32)])
    with pytest.raises(DatasetError, match="different UTM zones") as err:
        convert(tmp_path / "f", tmp_path / "x.mcap")
    msg = str(err.value)
    assert paths[2].name in msg and (paths[0].name in msg or paths[1].name in msg)
    write_folder(tmp_path / "h", [Place(E0, N0, letter="U"), Place(E0, N0 + 5, letter="M", latlon=False)])
    with pytest.raises(DatasetError, match="different UTM hemispheres"):
        convert(tmp_path / "h", tmp_path / "x.mcap")


def test_times_from_names_or_synthetic(tmp_path: Path) -> None:
    # unique timestamps: the names' times, in time order (not name order)
    stamps = ["20190612_130502", "20190612_130501", "20190612_13", "20200101"]
    write_folder(tmp_path / "t", [Place(E0 + i, N0, timestamp=t) for i, t in enumerate(stamps)])
    convert(tmp_path / "t", tmp_path / "t.mcap")
    info, frames, _, _ = info_and_frames(tmp_path / "t.mcap")
    assert info.metadata["time_source"] == "name"
    assert list(frames.utime) == sorted(parse_timestamp(t) or 0 for t in stamps)
    np.testing.assert_allclose(frames.xyz[:, 1] + info.geo.origin_east - E0, [2, 1, 0, 3])  # type: ignore[union-attr]
    # two equal timestamps (2019 is 20190101): synthetic, strictly increasing, by time then name
    write_folder(
        tmp_path / "d", [Place(E0 + i, N0, timestamp=t) for i, t in enumerate(["2019", "20190101", "2018"])]
    )
    summary = convert(tmp_path / "d", tmp_path / "d.mcap")
    info, frames, _, _ = info_and_frames(tmp_path / "d.mcap")
    assert info.metadata["time_source"] == "synthetic" and np.all(np.diff(frames.utime) > 0)
    np.testing.assert_allclose(frames.xyz[:, 1] + info.geo.origin_east - E0, [2, 0, 1])  # type: ignore[union-attr]
    assert any("share a timestamp" in n for n in summary.notes)
    # some without: synthetic as well
    write_folder(tmp_path / "m", [Place(E0, N0, timestamp="2019"), Place(E0 + 1, N0)])
    convert(tmp_path / "m", tmp_path / "m.mcap")
    assert info_and_frames(tmp_path / "m.mcap")[0].metadata["time_source"] == "synthetic"


def test_auto_detection_dataset_roots_and_empty_folders(tmp_path: Path, make_session) -> None:  # type: ignore[no-untyped-def]
    root = tmp_path / "ds"
    write_folder(root / "images" / "test" / "database", [Place(E0, N0)])
    write_folder(root / "images" / "test" / "queries", [Place(E0, N0)])
    src = open_source(root / "images" / "test" / "database")
    assert isinstance(src, VprSource) and src.session == "ds/test/database"
    assert open_source(root / "images" / "test" / "queries", "vpr", session="mine").session == "mine"
    for given in (root, root / "images", root / "images" / "test"):
        for fmt in ("auto", "vpr"):
            with pytest.raises(DatasetError, match="dataset root") as err:
                open_source(given, fmt)
            msg = str(err.value)
            assert str(root / "images" / "test" / "database") in msg and "queries" in msg
    # an NCLT root stays NCLT, and still needs its date
    sess = make_session(n_frames=2, extra=False)
    assert isinstance(open_source(sess.root, session=sess.date), SessionSource)
    with pytest.raises(ConfigError, match="session is required") as no_date:
        open_source(sess.root)
    assert no_date.value.option == "session"
    with pytest.raises(ConfigError, match="session is required"):
        open_source(root / "images" / "test" / "database", "nclt")
    with pytest.raises(DatasetError, match="no images named"):
        open_source(sess.root, "vpr")
    with pytest.raises(ConfigError, match="tarball applies to NCLT") as nclt_only:
        open_source(root / "images" / "test" / "database", "vpr", tarball=tmp_path / "x.tar.gz")
    assert nclt_only.value.option == "tarball"
    with pytest.raises(ConfigError, match="format must be one of") as bad_format:
        open_source(root, "tiff")
    assert bad_format.value.option == "format"
    empty = tmp_path / "empty"
    empty.mkdir()
    for fmt in ("auto", "vpr"):
        with pytest.raises(DatasetError, match="empty"):
            open_source(empty, fmt)
    other = tmp_path / "other"
    other.mkdir()
    (other / "readme.txt").write_text("hi")
    with pytest.raises(DatasetError, match=r"no images named .* \(1 other entries\)"):
        open_source(other, "vpr")
    with pytest.raises(DatasetError, match="not found"):
        open_source(tmp_path / "missing", "vpr")


def test_unreadable_images_are_counted_and_all_unreadable_is_an_error(tmp_path: Path) -> None:
    paths = write_folder(tmp_path / "f", grid_places(3, 1))
    paths[1].write_bytes(b"\x89PNG broken")
    (tmp_path / "f" / "notes.txt").write_text("not an image name")
    summary = convert(tmp_path / "f", tmp_path / "a.mcap")
    assert summary.frames_written == 2 and summary.skipped[SKIP_UNREADABLE] == 1
    assert paths[1].name in summary.unreadable_examples[0]
    assert any("ignored 1 entries" in n for n in summary.notes)
    for p in paths:
        p.write_bytes(b"")
    with pytest.raises(DatasetError, match="none of the 3 frames") as err:
        convert(tmp_path / "f", tmp_path / "b.mcap")
    assert paths[0].name in str(err.value) and not (tmp_path / "b.mcap").exists()


def test_tiny_gray_and_colour_images_at_any_scale(tmp_path: Path) -> None:
    write_folder(tmp_path / "g", grid_places(2, 1), size=(56, 99), gray=True, ext=".jpg")
    write_folder(tmp_path / "g", grid_places(2, 1, spacing=7.0), size=(99, 56), ext=".png")
    for scale, shapes in ((1.0, {(56, 99), (99, 56)}), (0.5, {(28, 50), (50, 28)}), (0.01, {(1, 1)})):
        out = tmp_path / f"s{scale}.mcap"
        summary = convert(tmp_path / "g", out, ConvertOptions(workers=1, scale=scale, grayscale=scale == 0.5))
        assert summary.frames_written == 4
        jpegs = info_and_frames(out)[3]
        got = {cv2.imdecode(np.frombuffer(j, np.uint8), cv2.IMREAD_UNCHANGED).shape[:2] for j in jpegs}
        assert got == shapes


def test_the_reader_never_writes_into_the_folder(tmp_path: Path) -> None:
    folder = tmp_path / "f"
    write_folder(folder, grid_places(2, 2))

    def snapshot() -> list[tuple[str, int, int]]:
        return sorted((p.name, p.stat().st_size, p.stat().st_mtime_ns) for p in folder.iterdir())

    before = snapshot()
    convert(folder, tmp_path / "out.mcap")
    assert snapshot() == before


def test_a_folder_whose_path_is_not_utf8(tmp_path: Path) -> None:
    folder = Path(os.fsdecode(os.fsencode(tmp_path) + b"/caf\xe9"))
    try:
        write_folder(folder, grid_places(2, 1))
    except (OSError, UnicodeError):
        pytest.skip("this file system refuses non-UTF-8 names")
    out = tmp_path / "o.mcap"
    summary = convert(folder, out)
    assert summary.frames_written == 2
    info = info_and_frames(out)[0]
    assert info.session.endswith("caf\\xe9") and "\\xe9" in info.metadata["source_images"]


def test_the_real_essex3in1_folders(tmp_path: Path) -> None:
    root = shared_path("data", "vpr-pairs-lowres", "essex3in1", "images", "test")
    db, q = tmp_path / "db.mcap", tmp_path / "q.mcap"
    s1 = convert_session(open_source(root / "database"), db, OPTS)
    s2 = convert_session(open_source(root / "queries"), q, ConvertOptions(workers=1, grid_from=db))
    assert s1.frames_written == s2.frames_written == 207
    di, df, dg, _ = info_and_frames(db)
    qi, qf, _, _ = info_and_frames(q)
    assert di.session == "essex3in1/test/database" and qi.grid == di.grid and qi.geo == di.geo
    assert di.geo == UtmFrame(501200.0, 5700400.0, 31, True)
    # places are 100 m apart on a 25-column layout; database and query share each place's position
    np.testing.assert_array_equal(df.xyz, qf.xyz)
    assert di.grid == PlaceGrid(-1200.0, 1200.0, -400.0, 400.0, 10, 10)
    assert abs(dg.latitude[0] - 51.45118) < 1e-9 and abs(dg.longitude[0] - 3.0) < 1e-9
    assert di.metadata["gps_name_vs_utm_max_m"] < 1.0


def test_two_generated_vpr_sessions_convert_and_localize(tmp_path: Path) -> None:
    from relattr_viz.conversion.describer import load_describer
    from relattr_viz.localization import ProtocolConfig
    from relattr_viz.runs.localize import localize

    places = grid_places(4, 4)
    write_folder(tmp_path / "ds" / "images" / "test" / "database", places, size=(40, 48))
    write_folder(tmp_path / "ds" / "images" / "test" / "queries", places, size=(40, 48), noise=6.0)
    describer = load_describer(GIST)
    db, q = tmp_path / "db.mcap", tmp_path / "q.mcap"
    base = tmp_path / "ds" / "images" / "test"
    convert_session(
        open_source(base / "database"), db, ConvertOptions(workers=1, grid=GridSpec(4, 4)), model=describer
    )
    convert_session(
        open_source(base / "queries"), q, ConvertOptions(workers=1, grid_from=db), model=describer
    )
    run = localize(db, q, ProtocolConfig(trials=4, classes=4, prototypes=2, seed=0), model=GIST, workers=1)
    assert run.database.session == "ds/test/database" and run.queries.session == "ds/test/queries"
    assert len(run.results.eligible_cells) == 16
    s = run.results.summary
    assert set(s) >= {"brs", "rrs", "nn-feature", "chance"}
    assert s["nn-feature"]["map_mean"] > s["chance"]["map_mean"]  # the query is its place's image + noise
    # queries over another extent, converted on their own with the same grid, get a local frame
    # of their own (another origin): localize refuses them
    write_folder(tmp_path / "other", places[:12], size=(40, 48))
    alone = tmp_path / "alone.mcap"
    convert_session(
        open_source(tmp_path / "other"),
        alone,
        ConvertOptions(workers=1, grid=info_and_frames(db)[0].grid),
        model=describer,
    )
    with pytest.raises(McapFormatError, match=r"different local frames.*--grid-from"):
        localize(db, alone, ProtocolConfig(trials=1, classes=4, prototypes=2), model=GIST, workers=1)


def test_zone_from_latlon_and_folders_without_any_geo(tmp_path: Path) -> None:
    # no zone in the names, but latitude/longitude: the zone is the one the position lies in
    folder = tmp_path / "ll"
    folder.mkdir()
    for k, (e, n) in enumerate([(E0, N0), (E0 + 100, N0 + 50)]):
        lat, lon = utm_to_latlon(e, n, 31)
        name = format_name(e, n, latitude=float(lat), longitude=float(lon), note=str(k), extension=".png")
        (folder / name).write_bytes(cv2.imencode(".png", place_image(k))[1].tobytes())
    convert(folder, tmp_path / "ll.mcap")
    info = info_and_frames(tmp_path / "ll.mcap")[0]
    assert isinstance(info.geo, UtmFrame) and (info.geo.zone, info.geo.northern) == (31, True)
    assert info.metadata["utm_zone_source"] == "latlon"
    # only UTM east/north: metric positions and classes, but no place on the Earth and no GPS fix
    bare = tmp_path / "bare"
    bare.mkdir()
    for k, (e, n) in enumerate([(E0, N0), (E0 + 100, N0 + 50)]):
        (bare / format_name(e, n, note=str(k))).write_bytes(cv2.imencode(".jpg", place_image(k))[1].tobytes())
    summary = convert(bare, tmp_path / "bare.mcap")
    info, frames, gps, _ = info_and_frames(tmp_path / "bare.mcap")
    assert info.geo == UtmFrame(500050.0, 5700025.0, None, True) and not info.geo.georeferenced
    assert info.metadata["gps_source"] == "none" and gps.utime.size == 0
    np.testing.assert_allclose(frames.xyz[:, :2], [[-25, -50], [25, 50]])
    assert any("map view stays empty" in n for n in summary.notes)
    # a query folder can still share that frame
    convert(bare, tmp_path / "bare-q.mcap", ConvertOptions(workers=1, grid_from=tmp_path / "bare.mcap"))
    assert info_and_frames(tmp_path / "bare-q.mcap")[0].geo == info.geo


def test_nclt_keeps_its_defaults_and_takes_the_grid_options(tmp_path: Path, make_session) -> None:  # type: ignore[no-untyped-def]
    sess = make_session(n_frames=3, extra=False)
    src = open_source(sess.root, session=sess.date)
    convert_session(src, tmp_path / "a.mcap", ConvertOptions(workers=1))
    info = info_and_frames(tmp_path / "a.mcap")[0]
    assert info.grid == PlaceGrid() and info.geo == NCLT_GEO and info.format == "nclt" and info.camera == 5
    assert info.metadata["options"]["scale"] == 0.5 and "geo" not in info.metadata
    assert "format" not in info.metadata and "grid_from" not in info.metadata
    convert_session(src, tmp_path / "b.mcap", ConvertOptions(workers=1, grid=GridSpec.parse("5x3")))
    assert info_and_frames(tmp_path / "b.mcap")[0].grid == PlaceGrid(cols=5, rows=3)
    convert_session(src, tmp_path / "c.mcap", ConvertOptions(workers=1, grid_from=tmp_path / "b.mcap"))
    c = info_and_frames(tmp_path / "c.mcap")[0]
    assert c.grid == PlaceGrid(cols=5, rows=3) and c.metadata["grid_from"] == str(tmp_path / "b.mcap")
