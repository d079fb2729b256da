"""open_source (relattr_viz/sources/registry.py): which reader a path gets, dataset roots, empty
folders, and the options each reader takes."""

from __future__ import annotations

from pathlib import Path

import pytest

from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.conversion.pipeline import convert_session
from relattr_viz.errors import ConfigError, DatasetError
from relattr_viz.geo import NCLT_GEO
from relattr_viz.grid import GridSpec, PlaceGrid
from relattr_viz.sources.nclt.source import SessionSource
from relattr_viz.sources.registry import open_source
from relattr_viz.sources.vpr import VprSource
from tests.helpers.vpr import E0, N0, Place, info_and_frames, write_folder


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
