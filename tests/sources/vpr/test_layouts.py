"""The common layouts without positions (relattr_viz/sources/vpr/layouts/): each read as sessions
with one made-up cell per place, each refused with a message that says what to convert instead."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.conversion.pipeline import convert_session
from relattr_viz.errors import ConfigError, DatasetError
from relattr_viz.grid import GridSpec
from relattr_viz.mcapio.reader import SessionReader
from relattr_viz.sources.registry import open_source
from relattr_viz.sources.vpr.layouts import GROUND_TRUTH_NAME, LAYOUTS, SKIP_NO_MATCH, PlaceLayoutSource
from tests.helpers.paths import shared_path
from tests.helpers.vpr import place_image

OPTS = ConvertOptions(workers=1)


def _img(path: Path, k: int) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    ok, buf = cv2.imencode(path.suffix, place_image(k))
    assert ok
    path.write_bytes(buf.tobytes())


def _read(path: Path) -> tuple[dict[str, object], list[str], np.ndarray, np.ndarray]:
    with SessionReader(path) as r:
        f = r.frames()
        return r.info.metadata, list(f.names), f.class_id, f.xyz


def test_place_subfolders_with_conditions(tmp_path: Path) -> None:
    root = tmp_path / "cams"
    for p in range(5):
        for c, cond in enumerate(("day", "night")):
            for i in range(2):
                _img(root / f"cam{p}" / cond / f"2015{c}{i}.jpg", p * 10 + c)
    with pytest.raises(DatasetError, match=r"5 places .*\(day, night\).*--condition day"):
        open_source(root)
    with pytest.raises(
        DatasetError, match=r"'day' folder of one place \(cam2\).*convert .*cams --condition day"
    ):
        open_source(root / "cam2" / "day")
    with pytest.raises(DatasetError, match="no place has a 'dusk' folder"):
        open_source(root, condition="dusk")
    day = open_source(root, condition="day")
    assert isinstance(day, PlaceLayoutSource) and day.session == "cams/day"
    s = convert_session(day, tmp_path / "day.mcap", OPTS)
    assert s.frames_written == 10 and s.occupied_cells == 5 and not s.warnings
    assert "3 x 2 cells of 10 x 10 m" in s.grid and "made-up" in s.grid.replace(" ", "-")
    assert any("positions: made up" in n for n in s.notes)
    md, names, cls, _ = _read(tmp_path / "day.mcap")
    assert md["positions"] == "made-up" and md["places"] == [f"cam{p}" for p in range(5)]
    assert names[:2] == ["cam0/day/201500.jpg", "cam0/day/201501.jpg"]
    assert list(cls) == [0, 0, 1, 1, 2, 2, 3, 3, 4, 4]  # one cell per place
    # night on day's grid: the same place gets the same cell
    night = convert_session(
        open_source(root, condition="night"),
        tmp_path / "n.mcap",
        ConvertOptions(workers=1, grid_from=tmp_path / "day.mcap"),
    )
    assert night.frames_written == 10
    assert list(_read(tmp_path / "n.mcap")[2]) == list(cls)
    # a grid that merges places is said out loud
    merged = convert_session(day, tmp_path / "m.mcap", ConvertOptions(workers=1, grid=GridSpec(1, 1)))
    assert merged.occupied_cells == 1
    assert any("5 labelled places share 1 cells" in w for w in merged.warnings)


def test_place_subfolders_without_conditions(tmp_path: Path) -> None:
    for p in range(3):
        _img(tmp_path / "db" / f"p{p}" / "a.png", p)
    src = open_source(tmp_path / "db")
    assert isinstance(src, PlaceLayoutSource) and len(src.files) == 3
    with pytest.raises(DatasetError, match="--condition does not apply"):
        open_source(tmp_path / "db", condition="day")


def test_same_file_name_across_condition_folders(tmp_path: Path) -> None:
    root = tmp_path / "gardens"
    for k in range(4):
        _img(root / "day_left" / f"Image{k:03d}.jpg", k)
        _img(root / "night_right" / f"Image{k:03d}.jpg", k + 50)
    _img(root / "night_right" / "Image004.jpg", 4)  # a place only one condition has
    src = open_source(root / "day_left")
    assert isinstance(src, PlaceLayoutSource) and src.layout == "same-name"
    assert src.places == tuple(f"Image{k:03d}" for k in range(5))
    convert_session(src, tmp_path / "d.mcap", OPTS)
    convert_session(
        open_source(root / "night_right"),
        tmp_path / "n.mcap",
        ConvertOptions(workers=1, grid_from=tmp_path / "d.mcap"),
    )
    _, dnames, dcls, dxyz = _read(tmp_path / "d.mcap")
    _, _, ncls, nxyz = _read(tmp_path / "n.mcap")
    assert dnames == [f"Image{k:03d}.jpg" for k in range(4)]
    np.testing.assert_array_equal(ncls[:4], dcls)
    np.testing.assert_array_equal(nxyz[:4], dxyz)  # same place, same made-up position
    assert len(set(ncls.tolist())) == 5


def test_unrelated_folders_are_refused_with_the_layouts(tmp_path: Path) -> None:
    base = tmp_path / "x" / "y"
    _img(base / "a" / "x.jpg", 0)
    _img(base / "b" / "y.jpg", 1)  # a sibling, but no file name in common
    with pytest.raises(DatasetError, match="is not a dataset that convert reads; recognised layouts") as err:
        open_source(base / "a")
    assert "VPR-Bench" in str(err.value) and "same file name" in str(err.value)
    with pytest.raises(DatasetError, match="give the dataset to convert; recognised layouts"):
        open_source(None)
    with pytest.raises(DatasetError, match="not found"):
        open_source(tmp_path / "missing")
    with pytest.raises(ConfigError, match="condition"):
        open_source(base / "a", "vpr", condition="day")
    assert "place = subfolder" in LAYOUTS


def _bench(root: Path, gt: object) -> None:
    for k in range(4):
        _img(root / "ref" / f"{k:04d}.jpg", k)
    for k in range(3):
        _img(root / "query" / f"{k:04d}.jpg", k + 20)
    np.save(root / GROUND_TRUTH_NAME, gt, allow_pickle=True)


def test_vpr_bench_folders(tmp_path: Path) -> None:
    root = tmp_path / "bench"
    _bench(root, np.array([[0, 2], [0, 1], [2, 3]], dtype=np.int64))  # query 1 has no match
    with pytest.raises(DatasetError, match=r"VPR-Bench dataset root.*ref.*query"):
        open_source(root)
    ref = convert_session(open_source(root / "ref"), tmp_path / "ref.mcap", OPTS)
    assert ref.frames_written == 4 and ref.occupied_cells == 4
    q = convert_session(
        open_source(root / "query"),
        tmp_path / "q.mcap",
        ConvertOptions(workers=1, grid_from=tmp_path / "ref.mcap"),
    )
    assert q.frames_written == 2 and q.skipped[SKIP_NO_MATCH] == 1
    _, _, rcls, _ = _read(tmp_path / "ref.mcap")
    _, qnames, qcls, _ = _read(tmp_path / "q.mcap")
    assert qnames == ["0000.jpg", "0002.jpg"]
    assert list(qcls) == [rcls[1], rcls[3]]  # a query's place: its lowest matching reference
    # one reference index per query is the other accepted form
    (root / GROUND_TRUTH_NAME).unlink()
    np.save(root / GROUND_TRUTH_NAME, np.array([3, 0, 1]))
    assert [f.place for f in open_source(root / "query").files] == [3, 0, 1]


@pytest.mark.parametrize(
    ("gt", "needle"),
    [
        (
            np.array([[0, np.array([1, 2])], [1, np.array([0])], [2, np.array([3])]], dtype=object),
            "pickled object array",
        ),
        (np.array([0.5, 1.0, 2.0]), "expected integer"),
        (np.array([0, 1]), "2 reference indices but query/ has 3"),
        (np.array([[0, 9]]), r"row 0 \(0, 9\) is out of range"),
        (np.zeros((2, 3), dtype=np.int64), "has shape"),
    ],
)
def test_vpr_bench_ground_truth_is_refused_when_it_is_not_plain_integers(
    tmp_path: Path, gt: np.ndarray, needle: str
) -> None:
    root = tmp_path / "bench"
    _bench(root, gt)
    before = (root / GROUND_TRUTH_NAME).read_bytes()
    with pytest.raises(DatasetError, match=needle) as err:
        open_source(root / "query")
    assert GROUND_TRUTH_NAME in str(err.value)
    assert (root / GROUND_TRUTH_NAME).read_bytes() == before  # never modified


def test_the_real_webcams_day_and_night(tmp_path: Path) -> None:
    root = shared_path("data", "webcams-daynight")
    with pytest.raises(DatasetError, match=r"--condition day") as err:
        open_source(root / "00000850" / "day")
    assert "session is required" not in str(err.value)
    day = open_source(root, condition="day")
    night = open_source(root, condition="night")
    assert isinstance(day, PlaceLayoutSource) and isinstance(night, PlaceLayoutSource)
    assert len(day.places) == 17 and day.places == night.places
    assert len(day.files) == len(night.files) == 68
    assert day.files[0].name == "00000850/day/20151101_152512.jpg"
