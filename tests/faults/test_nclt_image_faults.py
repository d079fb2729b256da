"""Faults in NCLT images (relattr_viz/sources/nclt/images.py, frames.py): truncated and corrupted
tarballs, corrupt, mixed-size, duplicate, oversized and misnamed frames, U2D maps, paths that are
not UTF-8. Each is a one-line error naming the file, or a counted skip with the rest written."""

from __future__ import annotations

import io
import shutil
import subprocess
import sys
import tarfile
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest

from relattr_viz.conversion.pipeline import convert_session
from relattr_viz.errors import DatasetError
from relattr_viz.mcapio.reader import SessionReader
from relattr_viz.sources.nclt.session import locate_session
from relattr_viz.sources.types import SKIP_UNREADABLE
from tests.helpers.cli import cli, sole_error_line
from tests.helpers.faults import (
    OPTS,
    MakeSession,
    convert_cli,
    frames_of,
    move_session,
    no_output,
    non_utf8,
    snapshot,
    tar_session,
    tiff_header,
    u2d_text,
)
from tests.helpers.nclt import stored_frame

pytestmark = pytest.mark.faults

# -- tarballs ------------------------------------------------------------------------------------

CUTS = ["zero-bytes", "10-bytes", "0.25", "0.5", "0.75", "0.99", "minus-1-byte", "minus-8-bytes"]


def _cut(data: bytes, how: str) -> bytes:
    if how == "zero-bytes":
        return b""
    if how == "10-bytes":
        return data[:10]
    if how.startswith("minus-"):
        return data[: -int(how.split("-")[1])]
    return data[: int(len(data) * float(how))]


@pytest.mark.parametrize("how", CUTS)
def test_truncated_tarball(make_session: MakeSession, tmp_path: Path, how: str) -> None:
    sess = make_session(n_frames=8, tarball=True)
    assert sess.tarball is not None
    cut = tmp_path / "cut_lb3.tar.gz"
    cut.write_bytes(_cut(sess.tarball.read_bytes(), how))
    before = snapshot(sess.root, cut)
    out = tmp_path / "t.mcap"
    r = cli("convert", "--tarball", cut, "--groundtruth", sess.gt_path, "-s", sess.date, "-o", out,
            "--workers", 1, "--no-descriptors")  # fmt: skip
    sole_error_line(r, str(cut), "truncated or corrupt archive")
    no_output(out)
    assert snapshot(sess.root, cut) == before


@pytest.mark.parametrize("where", [0.1, 0.3, 0.5, 0.7, 0.9, 0.98])
def test_corrupted_gzip_stream_is_an_error(make_session: MakeSession, tmp_path: Path, where: float) -> None:
    """A flipped byte inside the deflate data: caught by a tar checksum, zlib or the gzip CRC."""
    sess = make_session(n_frames=8, tarball=True)
    assert sess.tarball is not None
    data = bytearray(sess.tarball.read_bytes())
    pos = 10 + int((len(data) - 18) * where)  # inside the stream, past the header, before the trailer
    data[pos] ^= 0xFF
    bad = tmp_path / "bad_lb3.tar.gz"
    bad.write_bytes(bytes(data))
    out = tmp_path / "b.mcap"
    src = locate_session(None, sess.date, tarball=bad, groundtruth=sess.gt_path)
    with pytest.raises(DatasetError, match="truncated or corrupt archive") as ei:
        convert_session(src, out, OPTS)
    assert str(bad) in str(ei.value)
    no_output(out)


# -- images --------------------------------------------------------------------------------------

BAD_TIFFS: dict[str, Callable[[bytes], bytes]] = {
    "zero-byte": lambda b: b"",
    "header-only": lambda b: b[:8],
    "first-quarter": lambda b: b[: len(b) // 4],
    "tiff-magic-then-garbage": lambda b: b"II*\x00" + bytes(range(256)) * 4,
    "not-an-image": lambda b: b"this is a text file\n" * 20,
}


@pytest.mark.parametrize("source", ["folder", "tarball"])
@pytest.mark.parametrize("kind", sorted(BAD_TIFFS))
def test_corrupt_tiff_is_skipped_and_counted(
    make_session: MakeSession, tmp_path: Path, kind: str, source: str
) -> None:
    sess = make_session(n_frames=6, extra=False)
    bad_u = sess.utimes[2]
    p = sess.images_dir / "Cam5" / f"{bad_u}.tiff"
    p.write_bytes(BAD_TIFFS[kind](p.read_bytes()))
    if source == "tarball":
        src = locate_session(
            None, sess.date, tarball=tar_session(sess, tmp_path / "x_lb3.tar.gz"), groundtruth=sess.gt_path
        )
    else:
        src = locate_session(sess.root, sess.date)
    before = snapshot(sess.root)
    out = tmp_path / "c.mcap"
    summary = convert_session(src, out, OPTS)
    assert summary.frames_written == 5
    assert summary.skipped[SKIP_UNREADABLE] == 1
    assert any(str(bad_u) in e for e in summary.unreadable_examples)
    ut, _, _ = frames_of(out)
    assert list(ut) == [u for u in sess.utimes if u != bad_u]
    assert snapshot(sess.root) == before


def test_mixed_image_sizes_are_all_converted(make_session: MakeSession, tmp_path: Path) -> None:
    sess = make_session(n_frames=6, extra=False)
    big = {u for i, u in enumerate(sess.utimes) if i % 2}
    for i, u in enumerate(sess.utimes):
        if u in big:
            ok, buf = cv2.imencode(".tiff", stored_frame(i, 200, 150))
            assert ok
            (sess.images_dir / "Cam5" / f"{u}.tiff").write_bytes(buf.tobytes())
    out = tmp_path / "m.mcap"
    summary = convert_session(locate_session(sess.root, sess.date), out, OPTS)
    assert summary.frames_written == 6 and not summary.skipped.get(SKIP_UNREADABLE)
    with SessionReader(out) as r:
        for u, jpeg in r.images():
            img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
            assert img.shape[:2] == ((200, 150) if u in big else (160, 120))  # upright: w x h swapped


def test_u2d_map_of_the_wrong_size_is_an_error(
    make_session: MakeSession, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    sess = make_session(n_frames=4)
    umap = tmp_path / "U2D_Cam5_8X6.txt"
    umap.write_text(u2d_text(8, 6))
    before = snapshot(sess.root, umap)
    out = tmp_path / "u.mcap"
    r = convert_cli(sess, out, "--undistort-map", umap)
    sole_error_line(r, "none of the 4 frames", "image is 160x120 but the undistortion map is 8x6")
    no_output(out)
    assert snapshot(sess.root, umap) == before


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("2,2\n0 0 1 1\n0 1 1 1\n1 0 1 x\n1 1 1 1\n", "non-number"),
        ("2,2\n0 0 1 1\n0 0 1 1\n1 0 1 1\n1 1 1 1\n", "given 2 times"),
        ("2,2\n0 0 1 1\n0 1 1 1\n1 0 nan 1\n1 1 1 1\n", "non-finite"),
        ("", "first line"),
    ],
)
def test_bad_u2d_map_via_cli(
    make_session: MakeSession, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, text: str, needle: str
) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    sess = make_session(n_frames=2)
    umap = tmp_path / "U2D_Cam5_2X2.txt"
    umap.write_text(text)
    out = tmp_path / "u.mcap"
    sole_error_line(convert_cli(sess, out, "--undistort-map", umap), str(umap), needle)
    no_output(out)


def test_non_utf8_images_folder_converts(make_session: MakeSession, tmp_path: Path) -> None:
    """issue 14 #1: the metadata record could not hold the path (UnicodeEncodeError at the end)."""
    sess = move_session(make_session(n_frames=4), tmp_path / non_utf8("root"))
    before = snapshot(sess.root)
    out = tmp_path / "o.mcap"
    r = cli(
        "convert",
        "--images",
        sess.images_dir,
        "--groundtruth",
        sess.gt_path,
        "-s",
        sess.date,
        "-o",
        out,
        "--workers",
        1,
        "--no-descriptors",
    )
    assert r.exit_code == 0, r.output
    with SessionReader(out) as reader:
        assert "\\xff" in reader.info.metadata["source_images"]
    assert len(frames_of(out)[0]) == 4
    assert snapshot(sess.root) == before


def test_non_utf8_tarball_and_groundtruth_paths(make_session: MakeSession, tmp_path: Path) -> None:
    sess = move_session(make_session(n_frames=4, tarball=True), tmp_path / non_utf8("root"))
    assert sess.tarball is not None
    tar = sess.tarball.rename(sess.tarball.with_name(non_utf8("x") + "_lb3.tar.gz"))
    gt = sess.gt_path.rename(sess.gt_path.with_name(non_utf8("gt") + ".csv"))
    before = snapshot(sess.root)
    out = tmp_path / "t.mcap"
    r = cli(
        "convert",
        "--tarball",
        tar,
        "--groundtruth",
        gt,
        "-s",
        sess.date,
        "-o",
        out,
        "--workers",
        1,
        "--no-descriptors",
    )
    assert r.exit_code == 0, r.output
    assert len(frames_of(out)[0]) == 4
    assert snapshot(sess.root) == before


def test_non_utf8_undistort_map_path(
    make_session: MakeSession, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The map's cache key hashed its path as UTF-8 text: UnicodeEncodeError."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    sess = make_session(n_frames=3, extra=False)
    umap = tmp_path / (non_utf8("U2D_Cam5") + ".txt")
    umap.write_text(u2d_text(160, 120))
    before = snapshot(umap)
    out = tmp_path / "u.mcap"
    r = convert_cli(sess, out, "--undistort-map", umap)
    assert r.exit_code == 0, r.output
    assert len(frames_of(out)[0]) == 3
    assert snapshot(umap) == before


# -- 5. duplicate frames ---------------------------------------------------------------------------


@pytest.mark.parametrize("layout", ["leading-zero", "tif-beside-tiff", "tarball-member-twice"])
def test_duplicate_frames_keep_the_first_and_count_the_rest(
    make_session: MakeSession, tmp_path: Path, layout: str
) -> None:
    """issue 14 #6: two files of one utime were both written; localize --rrd then failed."""
    sess = make_session(n_frames=5, extra=False)
    cam = sess.images_dir / "Cam5"
    u = sess.utimes[2]
    src: list[object] = [sess.root]
    if layout == "leading-zero":
        shutil.copy(cam / f"{u}.tiff", cam / f"0{u}.tiff")
    elif layout == "tif-beside-tiff":
        shutil.copy(cam / f"{u}.tiff", cam / f"{u}.TIF")
    else:
        tar = tar_session(sess, tmp_path / "d_lb3.tar.gz")
        with tarfile.open(tar, "r:gz") as tf:
            members = [(m, tf.extractfile(m).read()) for m in tf.getmembers()]  # type: ignore[union-attr]
        with tarfile.open(tar, "w:gz") as tf:
            for m, data in [*members, members[-1]]:
                tf.addfile(m, io.BytesIO(data))
        src = ["--tarball", tar, "--groundtruth", sess.gt_path]
    before = snapshot(sess.root)
    out = tmp_path / "d.mcap"
    r = cli("convert", *src, "-s", sess.date, "-o", out, "--workers", 1, "--no-descriptors")
    assert r.exit_code == 0, r.output
    assert "skipped, duplicate utime" in r.stdout and "duplicate: " in r.stdout
    ut = frames_of(out)[0]
    assert list(ut) == sess.utimes
    assert snapshot(sess.root) == before


# -- 6. one bad frame never aborts the run ---------------------------------------------------------


@pytest.mark.parametrize(("source", "size"), [("folder", (2**20 + 1, 1)), ("tarball", (40_000, 40_000))])
def test_frame_whose_header_claims_too_many_pixels_is_skipped(
    make_session: MakeSession, tmp_path: Path, source: str, size: tuple[int, int]
) -> None:
    """issue 14 #7: cv2.error escaped the worker and killed the whole convert."""
    sess = make_session(n_frames=4, extra=False)
    (sess.images_dir / "Cam5" / f"{sess.utimes[1]}.tiff").write_bytes(tiff_header(*size))
    src: list[object] = [sess.root]
    if source == "tarball":
        src = ["--tarball", tar_session(sess, tmp_path / "h_lb3.tar.gz"), "--groundtruth", sess.gt_path]
    out = tmp_path / "h.mcap"
    r = cli(
        "convert",
        *src,
        "-s",
        sess.date,
        "-o",
        out,
        "--workers",
        2 if source == "tarball" else 1,
        "--no-descriptors",
    )
    assert r.exit_code == 0, r.output
    assert f"skipped, {SKIP_UNREADABLE}: 1" in r.stdout
    assert list(frames_of(out)[0]) == [u for u in sess.utimes if u != sess.utimes[1]]


def test_oversized_frame_file_is_skipped_unread(make_session: MakeSession, tmp_path: Path) -> None:
    """A 65 MB 'frame' (sparse here) cannot be a Ladybug3 image: a counted skip, never read."""
    sess = make_session(n_frames=3, extra=False)
    big = sess.images_dir / "Cam5" / f"{sess.utimes[0]}.tiff"
    with big.open("r+b") as fh:
        fh.truncate(65 * 1024 * 1024)
    out = tmp_path / "o.mcap"
    r = convert_cli(sess, out)
    assert r.exit_code == 0, r.output
    assert "skipped, file larger than a frame can be (64 MB), not read: 1" in r.stdout
    assert list(frames_of(out)[0]) == sess.utimes[1:]


def test_gzip_bomb_member_is_skipped_unread(make_session: MakeSession, tmp_path: Path) -> None:
    """issue 14 #10: a 65 MB member of zeros (small on disk) was read whole."""
    sess = make_session(n_frames=3, extra=False)
    tar = tmp_path / "bomb_lb3.tar.gz"
    with tarfile.open(tar, "w:gz", compresslevel=1) as tf:
        info = tarfile.TarInfo(f"{sess.date}/lb3/Cam5/{sess.utimes[0]}.tiff")
        info.size = 65 * 1024 * 1024
        tf.addfile(info, io.BytesIO(bytes(info.size)))
        for u in sess.utimes[1:]:
            tf.add(sess.images_dir / "Cam5" / f"{u}.tiff", arcname=f"{sess.date}/lb3/Cam5/{u}.tiff")
    assert tar.stat().st_size < 2 * 1024 * 1024
    code = (
        "import sys; from relattr_viz.cli import main; sys.argv = sys.argv[1:]; rc = 0\n"
        "try:\n    main()\nexcept SystemExit as e:\n    rc = e.code\n"
        "hwm = [ln for ln in open('/proc/self/status') if ln.startswith('VmHWM')][0].split()[1]\n"
        "print('maxrss', hwm); sys.exit(rc)"
    )
    out = tmp_path / "b.mcap"
    cmd = [
        sys.executable,
        "-c",
        code,
        "relattr-viz",
        "convert",
        "--tarball",
        str(tar),
        "--groundtruth",
        str(sess.gt_path),
        "-s",
        sess.date,
        "-o",
        str(out),
        "--workers",
        "1",
        "--no-descriptors",
    ]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=False)
    assert p.returncode == 0, p.stderr
    assert "skipped, file larger than a frame can be (64 MB), not read: 1" in p.stdout
    peak_mb = int(p.stdout.split("maxrss")[-1]) / 1024
    assert peak_mb < 110, peak_mb  # the member is never held (the run alone peaks at about 65 MB)
    assert list(frames_of(out)[0]) == sess.utimes[1:]


# -- 7. extreme numbers ----------------------------------------------------------------------------


@pytest.mark.parametrize("source", ["folder", "tarball"])
def test_frame_name_out_of_range_is_skipped(make_session: MakeSession, tmp_path: Path, source: str) -> None:
    """issue 14 #8: 99999999999999999999.tiff gave an OverflowError."""
    sess = make_session(n_frames=3, extra=False)
    cam = sess.images_dir / "Cam5"
    shutil.copy(cam / f"{sess.utimes[0]}.tiff", cam / "99999999999999999999.tiff")
    src: list[object] = [sess.root]
    if source == "tarball":
        tar = tmp_path / "n_lb3.tar.gz"
        with tarfile.open(tar, "w:gz") as tf:
            for p in sorted(cam.iterdir()):
                tf.add(p, arcname=f"{sess.date}/lb3/Cam5/{p.name}")
        src = ["--tarball", tar, "--groundtruth", sess.gt_path]
    out = tmp_path / "n.mcap"
    r = cli("convert", *src, "-s", sess.date, "-o", out, "--workers", 1, "--no-descriptors")
    assert r.exit_code == 0, r.output
    assert "skipped, file name is not a utime in range (microseconds since 1970): 1" in r.stdout
    assert list(frames_of(out)[0]) == sess.utimes
