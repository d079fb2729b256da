"""VPR folders and image files: outputs never written into any input, names held to ASCII numbers,
decoded pixels bounded before decoding, entries that are no file named as such, FIFOs refused,
and control characters in names escaped on the terminal (issue 21 #4, #8, #9 and smaller items)."""

from __future__ import annotations

import os
import struct
import time
import zlib
from pathlib import Path

import pytest

from relattr_viz import limits
from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.conversion.pipeline import convert_session
from relattr_viz.errors import DatasetError
from relattr_viz.mcapio.reader import SessionReader
from relattr_viz.sources.vpr import open_vpr_folder, parse_name
from tests.helpers.cli import cli, one_line_error, run_cli
from tests.helpers.faults import no_partials, snapshot, vpr_folder, vpr_name
from tests.helpers.vpr import E0, N0

pytestmark = [pytest.mark.faults, pytest.mark.usefixtures("no_ray_env")]
OPTS = ConvertOptions(workers=1)


# -- outputs against every input of a many-session run (#4) ------------------------------------------


@pytest.mark.parametrize("where", ["A", "A/sub", "B", "A/x.mcap-folder"])
def test_convert_many_output_inside_any_input_is_refused_before_ray(tmp_path: Path, where: str) -> None:
    """issue 21 #4: ``convert-many A B -o A`` refused A's output but wrote B's into A."""
    a, b = tmp_path / "A", tmp_path / "B"
    vpr_folder(a, 3)
    vpr_folder(b, 3)
    before = snapshot(a, b)
    t0 = time.monotonic()
    r = cli("convert-many", a, b, "-o", tmp_path / where, "--no-descriptors")
    one_line_error(r, "lies inside the VPR image folder")
    assert time.monotonic() - t0 < 5  # before Ray starts
    assert snapshot(a, b) == before
    assert not list(a.rglob("*.mcap")) and not list(b.rglob("*.mcap"))


def test_convert_many_output_inside_the_grid_from_folder_is_refused(tmp_path: Path) -> None:
    a = tmp_path / "A"
    vpr_folder(a, 3)
    ref_dir = tmp_path / "ref"
    ref_dir.mkdir()
    ref = ref_dir / "db.mcap"
    convert_session(open_vpr_folder(a), ref, OPTS)
    r = cli("convert-many", a, "-o", ref, "--no-descriptors", "--grid-from", ref)
    one_line_error(r, "is not a folder")


# -- numbers in names (smaller) ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("east", "field"),
    [
        ("٥٠٠١٠٠", "UTM_east"),  # Arabic-Indic digits
        ("５００１００", "UTM_east"),  # full-width digits
        ("500_100.5", "UTM_east"),
        (" 500100", "UTM_east"),
        ("500100 ", "UTM_east"),
        ("0x7A120", "UTM_east"),
    ],
)
def test_utm_fields_take_ascii_numbers_only(east: str, field: str) -> None:
    """issue 21 (smaller): Python's float() took these; the downloader writes none of them."""
    name = f"@{east}@{N0:.2f}@31@U@@@@@@@@@@@.png"
    with pytest.raises(DatasetError, match=rf"{field} .* is not a number"):
        parse_name(name, Path(name))


@pytest.mark.parametrize("zone", ["³", "٣١", "３１", "+31", " 31"])
def test_zone_takes_ascii_digits_and_names_the_field(zone: str) -> None:
    """issue 21 (smaller): zone ``³`` failed with Python's ``invalid literal for int()``."""
    name = f"@{E0:.2f}@{N0:.2f}@{zone}@U@@@@@@@@@@@.png"
    with pytest.raises(DatasetError, match=r"UTM_zone_number .* is not a zone 1\.\.60"):
        parse_name(name, Path(name))


def test_timestamps_take_ascii_digits_only() -> None:
    name = f"@{E0:.2f}@{N0:.2f}@31@U@@@@@@@@@٢٠١٩@@.png"
    with pytest.raises(DatasetError, match=r"timestamp|not YYYYMMDD"):
        parse_name(name, Path(name))


# -- decoded pixels bounded before decoding (#8) -----------------------------------------------------


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def big_png(width: int, height: int) -> bytes:
    """A valid gray PNG of ``width x height`` zeros: a few hundred KB that decode to W*H bytes."""
    comp = zlib.compressobj(9)
    row = b"\x00" * (width + 1)
    parts = [comp.compress(row) for _ in range(height)]
    parts.append(comp.flush())
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + _png_chunk(b"IHDR", ihdr)
        + _png_chunk(b"IDAT", b"".join(parts))
        + _png_chunk(b"IEND", b"")
    )


def test_a_small_png_that_decodes_huge_is_a_counted_skip(tmp_path: Path) -> None:
    """issue 21 #8: a small PNG of 24,000 x 24,000 converted at 3.45 GB peak; here 12,000 x 9,000
    (108 Mpx, over the bound) is skipped from its header, never decoded."""
    folder = tmp_path / "db"
    vpr_folder(folder, 4)
    data = big_png(12_000, 9_000)
    assert len(data) < 1_000_000 and getattr(limits, "MAX_FRAME_PIXELS", 0) < 12_000 * 9_000
    (folder / vpr_name(9)).write_bytes(data)
    out = tmp_path / "db.mcap"
    summary = convert_session(open_vpr_folder(folder), out, OPTS)
    assert summary.frames_written == 4
    assert any("header claims 12000 x 9000 pixels" in e for e in summary.unreadable_examples), summary
    with SessionReader(out) as r:
        assert r.info.metadata["frames"] == 4


@pytest.mark.parametrize("kind", ["png-header", "jpeg-header", "bmp-header", "gif-header"])
def test_headers_claiming_too_many_pixels_are_skipped_unread(tmp_path: Path, kind: str) -> None:
    """Headers of other formats that claim 60,000 x 60,000 pixels (cut short after the header)."""
    w = h = 60_000
    if kind == "png-header":
        data = b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
    elif kind == "jpeg-header":
        data = b"\xff\xd8\xff\xe0" + struct.pack(">H", 16) + b"JFIF\x00" + b"\x00" * 9
        data += b"\xff\xc0" + struct.pack(">HBHHB", 17, 8, h, w, 3) + b"\x01\x22\x00" * 3
    elif kind == "bmp-header":
        data = b"BM" + b"\x00" * 12 + struct.pack("<Iii", 40, w, h) + b"\x00" * 28
    else:
        data = b"GIF89a" + struct.pack("<HH", w, h) + b"\x00" * 16
    folder = tmp_path / "db"
    vpr_folder(folder, 3)
    (folder / vpr_name(9)).write_bytes(data)
    summary = convert_session(open_vpr_folder(folder), tmp_path / "db.mcap", OPTS)
    assert summary.frames_written == 3
    assert any("header claims 60000 x 60000" in e for e in summary.unreadable_examples), summary


# -- entries that are no file (smaller) --------------------------------------------------------------


def test_a_subfolder_and_a_dangling_link_with_vpr_names_are_named_as_such(tmp_path: Path) -> None:
    """issue 21 (smaller): both were reported as "not VPR image names"."""
    folder = tmp_path / "db"
    vpr_folder(folder, 3)
    (folder / vpr_name(7)).mkdir()
    (folder / vpr_name(8)).symlink_to(tmp_path / "gone.png")
    (folder / "notes.txt").write_text("x")
    summary = convert_session(open_vpr_folder(folder), tmp_path / "db.mcap", OPTS)
    assert summary.frames_written == 3
    text = "\n".join(summary.notes)
    assert "ignored 2 entries with a VPR image name that are no readable file" in text, text
    assert "ignored 1 entries that are not VPR image names" in text, text


# -- FIFOs (smaller) ---------------------------------------------------------------------------------


def test_a_fifo_as_grid_from_is_refused_without_blocking(tmp_path: Path) -> None:
    """issue 21 (smaller): a FIFO as --grid-from blocked for ever (run in its own process)."""
    folder = tmp_path / "q"
    vpr_folder(folder, 2)
    fifo = tmp_path / "db.mcap"
    os.mkfifo(fifo)
    p = run_cli(
        [
            "convert",
            str(folder),
            "-o",
            str(tmp_path / "q.mcap"),
            "--no-descriptors",
            "--grid-from",
            str(fifo),
        ],
        timeout=60,
    )
    assert p.returncode == 2, p.stderr
    assert "not a regular file" in p.stderr and str(fifo) in p.stderr
    assert not (tmp_path / "q.mcap").exists()


def test_a_fifo_as_localize_database_is_refused_without_blocking(tmp_path: Path) -> None:
    folder = tmp_path / "q"
    vpr_folder(folder, 2)
    fifo = tmp_path / "db.mcap"
    os.mkfifo(fifo)
    p = run_cli(["localize", str(fifo), str(fifo), "-o", str(tmp_path / "r.json")], timeout=60)
    assert p.returncode == 2, p.stderr
    assert "not a regular file" in p.stderr
    assert not (tmp_path / "r.json").exists()


# -- control characters in names (#9) ----------------------------------------------------------------


@pytest.mark.parametrize("bad", ["a\nerror: forged", "clear\x1b[2J", "bell\x07\r", "c1\x85x"])
def test_control_characters_in_a_path_print_escaped_on_one_line(tmp_path: Path, bad: str) -> None:
    """issue 21 #9: a name holding a line feed printed a second ``error:`` line, ``ESC[2J`` cleared
    the screen. Now the path part of the message spells them ``\\xNN``."""
    folder = tmp_path / bad
    r = cli("convert", folder, "--format", "vpr", "-o", tmp_path / "o.mcap", "--no-descriptors")
    line = one_line_error(r, "not found")
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not any(c in line for c in "\x1b\x07\r\x85"), repr(line)
    assert "\\x" in line


def test_control_characters_in_a_vpr_session_name_print_escaped(tmp_path: Path) -> None:
    """convert-many's per-session lines name the folder: escaped as well (usage error here, so
    that no Ray starts: the output lies inside the oddly named input)."""
    a = tmp_path / "x\x1b[2J\ny"
    vpr_folder(a, 2)
    r = cli("convert-many", a, "-o", a / "out", "--no-descriptors")
    line = one_line_error(r, "lies inside")
    assert "\x1b" not in r.stderr and "\\x1b" in line
    assert not no_partials(tmp_path)
