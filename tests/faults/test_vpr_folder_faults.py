"""VPR image folders held to the NCLT rules (relattr_viz/sources/vpr/): paths that are not UTF-8,
outputs that are inputs, no usable image, oversized images, names out of range."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest
from typer.testing import Result

from relattr_viz.mcapio.reader import SessionReader
from tests.helpers.cli import cli, sole_error_line
from tests.helpers.faults import frames_of, no_output, non_utf8, snapshot

pytestmark = pytest.mark.faults

# == VPR image folders (the reader merged from main): the same rules as for NCLT ==================


def vpr_folder(folder: Path, n: int = 3, **kw: Any) -> list[Path]:
    """``n`` small images in a row 100 m apart, named as the VPR datasets downloader names them."""
    from tests.helpers.vpr import grid_places, write_folder

    return write_folder(folder, grid_places(n, 1, **kw))


def vpr_cli(folder: Path, out: Path, *extra: object) -> Result:
    return cli("convert", folder, "-o", out, "--workers", 1, "--no-descriptors", *extra)


def test_vpr_non_utf8_folder_converts(tmp_path: Path) -> None:
    folder = tmp_path / "ds" / non_utf8("database")
    vpr_folder(folder)
    before = snapshot(folder)
    out = tmp_path / non_utf8("out") / "db.mcap"
    out.parent.mkdir()
    r = vpr_cli(folder, out)
    assert r.exit_code == 0, r.output
    assert os.fsencode(out) in r.stdout_bytes  # printed as the bytes it is
    with SessionReader(out) as reader:
        assert reader.info.session.endswith("\\xff\\xfe")
        assert "\\xff\\xfe" in reader.info.metadata["source_images"]
        assert len(reader.frames().utime) == 3
    assert snapshot(folder) == before
    gone = tmp_path / non_utf8("gone")
    r = cli("convert", gone, "--format", "vpr", "-o", tmp_path / "g.mcap")
    sole_error_line(r, "VPR image folder not found")
    assert os.fsencode(gone) in r.stderr_bytes


@pytest.mark.parametrize("target", ["an-image", "a-new-file-inside", "the-grid-from-session"])
def test_vpr_output_aliasing_an_input_is_refused(tmp_path: Path, target: str) -> None:
    """--out on one of the folder's images, inside the folder, or on the --grid-from session."""
    db_folder, q_folder = tmp_path / "database", tmp_path / "queries"
    images = vpr_folder(db_folder)
    vpr_folder(q_folder)
    db = tmp_path / "db.mcap"
    assert vpr_cli(db_folder, db).exit_code == 0
    before = snapshot(db_folder, q_folder, db)
    if target == "an-image":
        r, out, needle = (
            vpr_cli(db_folder, images[1], "--force"),
            images[1],
            "lies inside the VPR image folder",
        )
    elif target == "a-new-file-inside":
        out = db_folder / "db.mcap"
        r, needle = vpr_cli(db_folder, out, "--force"), "lies inside the VPR image folder"
    else:
        out, needle = db, "is the --grid-from session"
        r = vpr_cli(q_folder, out, "--grid-from", db, "--force")
    sole_error_line(r, str(out), needle, "input")
    assert snapshot(db_folder, q_folder, db) == before
    assert not list(out.parent.glob(f".{out.name}.partial-*"))
    if target == "a-new-file-inside":
        assert not out.exists()


@pytest.mark.parametrize("how", ["undecodable", "over-64-MB"])
def test_vpr_folder_of_no_usable_image_is_an_error(tmp_path: Path, how: str) -> None:
    """Every image unreadable, or every image too large to be read: an error, never an empty MCAP."""
    folder = tmp_path / "f"
    images = vpr_folder(folder, n=2)
    for k, p in enumerate(images):
        if how == "undecodable":
            p.write_bytes([b"", b"\x89PNG\r\n\x1a\n broken"][k])
        else:
            with p.open("r+b") as fh:
                fh.truncate(65 * 1024 * 1024)
    before = snapshot(folder)
    out = tmp_path / "e.mcap"
    needle = "none of the 2 frames could be read" if how == "undecodable" else "none of the 2 images"
    line = sole_error_line(vpr_cli(folder, out), str(folder), needle)
    assert images[0].name in line if how == "undecodable" else "larger than a frame can be" in line
    no_output(out)
    assert snapshot(folder) == before


def test_vpr_oversized_image_is_skipped_unread(tmp_path: Path) -> None:
    folder = tmp_path / "f"
    images = vpr_folder(folder)
    with images[0].open("r+b") as fh:
        fh.truncate(65 * 1024 * 1024)
    out = tmp_path / "o.mcap"
    r = vpr_cli(folder, out)
    assert r.exit_code == 0, r.output
    assert "skipped, file larger than a frame can be (64 MB), not read: 1" in r.stdout
    assert len(frames_of(out)[0]) == 2


@pytest.mark.parametrize("case", ["timestamp-1900", "timestamp-9999", "east-1e300", "one-image-4000-km-away"])
def test_vpr_name_out_of_range_is_an_error_naming_the_file(tmp_path: Path, case: str) -> None:
    """Numbers from a VPR name are checked where they enter (a time past 2262 gave struct.error)."""
    from relattr_viz.sources.vpr.names import format_name

    folder = tmp_path / "f"
    images = vpr_folder(folder, n=3)
    data = images[1].read_bytes()
    images[1].unlink()
    if case.startswith("timestamp"):
        name = format_name(500_100.0, 5_700_000.0, 31, "U", None, None, timestamp=case[-4:] + "0101")
        needle = "outside the times a frame can be stored at"
    elif case == "east-1e300":
        name = "@1e300@5700000@31@U@@@p1@@@@@@@@.png"
        needle = "UTM_east '1e300' is outside"
    else:
        name = format_name(4_500_000.0, 5_700_000.0, None, None, None, None)
        needle = "lies 4000 km from the median position"
    bad = folder / name
    bad.write_bytes(data)
    before = snapshot(folder)
    out = tmp_path / "e.mcap"
    sole_error_line(vpr_cli(folder, out), name, needle)
    no_output(out)
    assert snapshot(folder) == before
