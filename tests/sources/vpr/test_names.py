"""VPR image names (relattr_viz/sources/vpr/names.py): parsing, timestamps, errors that name the
file and the field, and formatting as the downloader does."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from relattr_viz.errors import DatasetError
from relattr_viz.geo import utm_zone_of
from relattr_viz.sources.vpr import format_name, parse_name, parse_timestamp
from tests.helpers.vpr import name_with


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
