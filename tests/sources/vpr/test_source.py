"""VPR image folders as sessions (relattr_viz/sources/vpr/source.py): poses, heading, GPS, times,
grids, skipped images and errors, converted and localized end to end."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.conversion.pipeline import convert_session
from relattr_viz.errors import ConfigError, DatasetError, McapFormatError
from relattr_viz.geo import UtmFrame, utm_to_latlon
from relattr_viz.grid import GridSpec, PlaceGrid
from relattr_viz.sources.nclt.source import SessionSource
from relattr_viz.sources.registry import open_source
from relattr_viz.sources.types import SKIP_UNREADABLE
from relattr_viz.sources.vpr import format_name, parse_timestamp
from tests.helpers.paths import shared_path
from tests.helpers.vpr import (
    E0,
    GIST,
    N0,
    OPTS,
    Place,
    convert,
    grid_places,
    info_and_frames,
    place_image,
    write_folder,
)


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
