"""Fault injection into every stage: bad tarballs, images, ground truth, MCAPs, models, outputs, kills.

Each case checks the outcome the README promises: a one-line error naming the file and the problem
(via the CLI: exit status 2, one ``error: ...`` line on stderr, no traceback), or a correct result
with the bad part skipped and counted; never a file at the output path that looks whole but is not,
and never a modified input. Run alone with ``pytest -m faults``; docs/reliability.md has the tally.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import json
import os
import pickle
import shutil
import signal
import stat
import struct
import subprocess
import sys
import tarfile
import time
import zipfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import torch
from typer.testing import CliRunner, Result

from relattr_viz.attributes.model import default_model_path, load_model
from relattr_viz.attributes.model_file import tensors_digest
from relattr_viz.attributes.osr import OSR_CATEGORIES
from relattr_viz.cli import app
from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.conversion.pipeline import convert_session
from relattr_viz.errors import DatasetError, McapFormatError, ModelError
from relattr_viz.mcapio import schemas as S
from relattr_viz.mcapio.reader import SessionReader
from relattr_viz.sources.nclt.session import locate_session
from relattr_viz.sources.types import SKIP_UNREADABLE
from tests.faults.conftest import snapshot

from .conftest import ConvertedSample, FakeSession, stored_frame

pytestmark = pytest.mark.faults

runner = CliRunner()
MakeSession = Callable[..., FakeSession]
OPTS = ConvertOptions(scale=1.0, workers=1)
GIST = default_model_path().with_name("gist.safetensors")


# -- helpers -------------------------------------------------------------------------------------


def cli(*args: object) -> Result:
    return runner.invoke(app, [str(a) for a in args])


def one_line_error(result: Result, *needles: str) -> str:
    assert result.exit_code == 2, (result.exit_code, result.output)
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: "), lines[0]
    for n in needles:
        assert n in lines[0], (n, lines[0])
    assert "Traceback" not in result.output
    return lines[0]


def no_output(out: Path) -> None:
    """Nothing at ``out`` and no temporary sibling left beside it."""
    assert not out.exists()
    assert not list(out.parent.glob(f".{out.name}.partial-*"))


def tar_session(sess: FakeSession, dest: Path) -> Path:
    """(Re)pack the session's current Cam1 and Cam5 files as an lb3 tarball."""
    with tarfile.open(dest, "w:gz") as tf:
        for cam in ("Cam1", "Cam5"):
            for u in sess.utimes:
                tf.add(sess.images_dir / cam / f"{u}.tiff", arcname=f"{sess.date}/lb3/{cam}/{u}.tiff")
    return dest


def convert_cli(sess: FakeSession, out: Path, *extra: object) -> Result:
    return cli("convert", sess.root, "-s", sess.date, "-o", out, "--workers", 1, "--no-descriptors", *extra)


def frames_of(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    with SessionReader(path) as r:
        f = r.frames()
        return f.utime, f.xyz, f.class_id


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
    one_line_error(r, str(cut), "truncated or corrupt archive")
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


def _u2d_text(width: int, height: int) -> str:
    lines = [f"{width},{height}"]
    lines += [f"{r} {c} {r + 0.25} {c + 0.25}" for r in range(height) for c in range(width)]
    return "\n".join(lines) + "\n"


def test_u2d_map_of_the_wrong_size_is_an_error(
    make_session: MakeSession, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    sess = make_session(n_frames=4)
    umap = tmp_path / "U2D_Cam5_8X6.txt"
    umap.write_text(_u2d_text(8, 6))
    before = snapshot(sess.root, umap)
    out = tmp_path / "u.mcap"
    r = convert_cli(sess, out, "--undistort-map", umap)
    one_line_error(r, "none of the 4 frames", "image is 160x120 but the undistortion map is 8x6")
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
    one_line_error(convert_cli(sess, out, "--undistort-map", umap), str(umap), needle)
    no_output(out)


# -- ground truth --------------------------------------------------------------------------------


def _gt_lines(sess: FakeSession) -> list[str]:
    return sess.gt_path.read_text().splitlines()


def _edit_nan_rows(lines: list[str]) -> tuple[list[str], str]:
    out: list[str] = []
    for i, ln in enumerate(lines):
        out.append(ln)
        if i % 10 == 5:  # a NaN row 1 us later: dropped, and the poses around it are unchanged
            out.append(f"{int(ln.split(',')[0]) + 1},nan,nan,nan,nan,nan,nan")
    return out, "non-finite rows dropped"


def _edit_duplicates(lines: list[str]) -> tuple[list[str], str]:
    out: list[str] = []
    for i, ln in enumerate(lines):
        out.append(ln)
        if i % 7 == 3:
            out.append(ln)
    return out, "duplicate times dropped"


def _edit_unsorted(lines: list[str]) -> tuple[list[str], str]:
    body = lines[1:]
    order = np.random.default_rng(0).permutation(300)
    body[100:400] = [body[100 + int(k)] for k in order]  # a shuffled block
    return [lines[0], *body[-50:], *body[:-50]], "rows put back in time order"  # the tail first


GT_CLEANED = {"nan-rows": _edit_nan_rows, "duplicates": _edit_duplicates, "unsorted": _edit_unsorted}


@pytest.mark.parametrize("case", sorted(GT_CLEANED))
def test_ground_truth_is_cleaned_with_counts_and_same_poses(
    make_session: MakeSession, tmp_path: Path, case: str
) -> None:
    sess = make_session(n_frames=6)
    clean = tmp_path / "clean.mcap"
    assert convert_cli(sess, clean).exit_code == 0
    lines, what = GT_CLEANED[case](_gt_lines(sess))
    sess.gt_path.write_text("\n".join(lines) + "\n")
    before = snapshot(sess.root)
    out = tmp_path / "dirty.mcap"
    r = convert_cli(sess, out)
    assert r.exit_code == 0, r.output
    assert f"ground truth, {what}:" in r.stdout
    (u0, x0, c0), (u1, x1, c1) = frames_of(clean), frames_of(out)
    np.testing.assert_array_equal(u0, u1)
    np.testing.assert_allclose(x0, x1, atol=1e-9)
    np.testing.assert_array_equal(c0, c1)
    assert snapshot(sess.root) == before


def test_ground_truth_gap_skips_the_frames_inside_it(make_session: MakeSession, tmp_path: Path) -> None:
    sess = make_session(n_frames=10, extra=False)
    lo, hi = sess.utimes[3] - 100_000, sess.utimes[8] + 100_000  # frames 3..8 fall in a 1.2 s gap
    kept = [ln for ln in _gt_lines(sess) if not lo < int(ln.split(",")[0]) < hi]
    sess.gt_path.write_text("\n".join(kept) + "\n")
    out = tmp_path / "g.mcap"
    r = convert_cli(sess, out)
    assert r.exit_code == 0, r.output
    assert "skipped, no pose: ground-truth gap longer than the tolerance: 6" in r.stdout
    assert list(frames_of(out)[0]) == sess.utimes[:3] + sess.utimes[9:]


def _bad_gt(kind: str, lines: list[str]) -> tuple[bytes, str]:
    if kind == "text-in-y":
        f = lines[56].split(",")
        f[2] = "abc"
        lines[56] = ",".join(f)
        return ("\n".join(lines) + "\n").encode(), "line 57: y is not a number"
    if kind == "short-row":
        lines[99] = ",".join(lines[99].split(",")[:6])
        return ("\n".join(lines) + "\n").encode(), "line 100: expected 7"
    if kind == "long-and-short-rows":  # 8 + 6 fields: the same total as two good rows
        a, b = lines[20].split(","), lines[21].split(",")
        lines[20], lines[21] = ",".join([*a, b[0]]), ",".join(b[1:])
        return ("\n".join(lines) + "\n").encode(), "line 21: expected 7"
    if kind == "header-row":
        return ("utime,x,y,z,roll,pitch,yaw\n" + "\n".join(lines)).encode(), "line 1: utime is not a number"
    if kind == "empty":
        return b"", "empty"
    if kind == "blank-lines":
        return b"\n\n  \n", "empty"
    if kind == "all-nan":
        return b"1,nan,nan,nan,nan,nan,nan\n2,nan,1,1,1,1,1\n", "needs at least 2 finite poses"
    if kind == "binary":
        return bytes(range(256)) * 8, "non-ASCII"
    if kind == "negative-utime":
        f = lines[30].split(",")
        f[0] = "-" + f[0]
        lines[30] = ",".join(f)
        return ("\n".join(lines) + "\n").encode(), "line 31: utime is out of range"
    raise AssertionError(kind)


GT_BAD = ["text-in-y", "short-row", "long-and-short-rows", "header-row", "empty", "blank-lines", "all-nan",
          "binary", "negative-utime"]  # fmt: skip


@pytest.mark.parametrize("kind", GT_BAD)
def test_malformed_ground_truth_is_a_one_line_error(
    make_session: MakeSession, tmp_path: Path, kind: str
) -> None:
    sess = make_session(n_frames=3)
    raw, needle = _bad_gt(kind, _gt_lines(sess))
    sess.gt_path.write_bytes(raw)
    before = snapshot(sess.root)
    out = tmp_path / "x.mcap"
    one_line_error(convert_cli(sess, out), str(sess.gt_path), needle)
    no_output(out)
    assert snapshot(sess.root) == before


@pytest.mark.parametrize("what", ["groundtruth", "images", "tarball", "undistort", "root"])
def test_missing_input_files(make_session: MakeSession, tmp_path: Path, what: str) -> None:
    sess = make_session(n_frames=2)
    gone = tmp_path / "does-not-exist"
    out = tmp_path / "x.mcap"
    base: list[object] = ["convert", "-s", sess.date, "-o", out, "--no-descriptors", "--workers", 1]
    args: dict[str, list[object]] = {
        "groundtruth": [sess.root, "--groundtruth", gone],
        "images": ["--images", gone, "--groundtruth", sess.gt_path],
        "tarball": ["--tarball", gone, "--groundtruth", sess.gt_path],
        "undistort": [sess.root, "--undistort-map", gone],
        "root": [gone],
    }
    one_line_error(cli(*base, *args[what]), str(gone))
    no_output(out)


# -- a converter killed mid-run ---------------------------------------------------------------


#: runs the CLI with Python's own Ctrl-C handler even when this test runs as a background job,
#: whose shell starts it (and so the converter) with SIGINT ignored
_WITH_CTRL_C = (
    "import runpy, signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
    "sys.argv[0] = 'relattr-viz'; runpy.run_module('relattr_viz.cli', run_name='__main__')"
)


def _start_convert(sess: FakeSession, out: Path) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-c", _WITH_CTRL_C, "convert", str(sess.root), "-s", sess.date,
           "-o", str(out), "--workers", "1", "--scale", "1"]  # fmt: skip
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)


def _wait_for_partial(proc: subprocess.Popen[bytes], out: Path, timeout: float = 90.0) -> Path:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = list(out.parent.glob(f".{out.name}.partial-{proc.pid}"))
        if found:
            return found[0]
        if proc.poll() is not None:
            _, err = proc.communicate()
            raise AssertionError(f"convert ended (rc {proc.returncode}) before writing: {err.decode()}")
        time.sleep(0.02)
    raise AssertionError("no partial file appeared")


def _reap(proc: subprocess.Popen[bytes]) -> None:
    """Stop what this test started: the converter's process group (its pool workers)."""
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)


@pytest.mark.parametrize("sig", ["SIGINT", "SIGKILL"])
def test_killed_converter_leaves_nothing_and_the_rerun_succeeds(
    make_session: MakeSession, tmp_path: Path, sig: str
) -> None:
    sess = make_session(n_frames=160, extra=False)
    before = snapshot(sess.root)
    out = tmp_path / "k.mcap"
    proc = _start_convert(sess, out)
    try:
        partial = _wait_for_partial(proc, out)
        time.sleep(0.3)  # into the frame loop (model loaded, first batches described)
        os.kill(proc.pid, getattr(signal, sig))
        _, err = proc.communicate(timeout=60)
    finally:
        _reap(proc)
    # the exit status and stderr say how the run ended if it wrote its output after all
    assert not out.exists(), (proc.returncode, err.decode()[-2000:])
    if sig == "SIGINT":
        assert proc.returncode == 130, err.decode()
        lines = [ln for ln in err.decode().splitlines() if ln.strip()]
        assert lines == [f"error: interrupted; nothing was written at {out}"], lines
        assert not partial.exists()
    else:
        assert proc.returncode == -signal.SIGKILL
        assert partial.exists()  # what a SIGKILL leaves: only the marked temporary sibling
    r = convert_cli(sess, out, "--scale", 1)
    assert r.exit_code == 0, r.output
    assert not partial.exists()  # the stale partial of the dead run is gone
    no_partials = not list(out.parent.glob(f".{out.name}.partial-*"))
    assert no_partials
    assert len(frames_of(out)[0]) == 160
    assert snapshot(sess.root) == before


# -- MCAP files ----------------------------------------------------------------------------------

MCAP_CUTS = [0.0, 0.001, 0.05, 0.2, 0.4, 0.5, 0.6, 0.8, 0.9, 0.97, 0.995, -1, -8, -30, -200]


@pytest.mark.parametrize("cut", MCAP_CUTS)
def test_truncated_mcap(converted_sample: ConvertedSample, tmp_path: Path, cut: float) -> None:
    data = converted_sample.database.read_bytes()
    n = int(cut) if cut < 0 else int(len(data) * cut)
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(data[:n])
    with pytest.raises(McapFormatError) as ei, SessionReader(bad) as r:
        r.frames()
        r.descriptors()
    assert str(bad) in str(ei.value)
    res = tmp_path / "res.json"
    one_line_error(cli("localize", bad, converted_sample.queries, "--trials", 1, "--out", res), str(bad))
    assert not res.exists()


def _chunks(path: Path) -> list[tuple[int, int]]:
    from mcap.reader import make_reader

    with path.open("rb") as fh:
        summary = make_reader(fh).get_summary()
        assert summary is not None
        return [(c.chunk_start_offset, c.chunk_length) for c in summary.chunk_indexes]


@pytest.mark.parametrize("which", ["first", "middle", "last"])
def test_flipped_bytes_inside_a_chunk_are_detected(
    converted_sample: ConvertedSample, tmp_path: Path, which: str
) -> None:
    """Chunks are uncompressed; the reader validates their CRCs, so a flip is McapFormatError."""
    src = converted_sample.database
    chunks = _chunks(src)
    start, length = chunks[{"first": 0, "middle": len(chunks) // 2, "last": -1}[which]]
    data = bytearray(src.read_bytes())
    for k in (0.3, 0.5, 0.7):
        data[start + int(length * k)] ^= 0x5A
    bad = tmp_path / "flip.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(McapFormatError, match="unreadable MCAP") as ei, SessionReader(bad) as r:
        r.frames()
        r.descriptors()
        for _ in r.images():
            pass
    assert str(bad) in str(ei.value) and "CRC" in str(ei.value).upper()


def _other_mcap(path: Path, metadata_json: str | None, required: bool) -> Path:
    from mcap.writer import Writer

    with path.open("wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        topics = [S.IMAGE_TOPIC, S.POSE_TOPIC, S.PLACE_CLASS_TOPIC] if required else ["/chatter"]
        for t in topics:
            cid = w.register_channel(t, "json", sid)
            w.add_message(cid, 1, b"{}", 1)
        if metadata_json is not None:
            w.add_metadata(S.METADATA_NAME, {"json": metadata_json})
        w.finish()
    return path


@pytest.mark.parametrize(
    ("case", "needle"),
    [
        ("json-channel-only", "lacks channels"),
        ("metadata-not-an-object", "metadata record"),
        ("metadata-not-json", "unreadable MCAP"),
        ("grid-incomplete", "malformed 'relattr_viz' metadata"),
        ("channels-of-another-schema", "expected foxglove.PoseInFrame"),
        ("zero-bytes", "not a complete MCAP"),
        ("png-file", "not a complete MCAP"),
        ("a-folder", "cannot open"),
    ],
)
def test_mcap_files_from_other_tools(
    converted_sample: ConvertedSample, tmp_path: Path, case: str, needle: str
) -> None:
    p = tmp_path / "other.mcap"
    if case == "json-channel-only":
        _other_mcap(p, None, required=False)
    elif case == "metadata-not-an-object":
        _other_mcap(p, "[1, 2]", required=True)
    elif case == "metadata-not-json":
        _other_mcap(p, "{nope", required=True)
    elif case == "grid-incomplete":
        _other_mcap(p, json.dumps({"grid": {"rows": 10}}), required=True)
    elif case == "channels-of-another-schema":
        with SessionReader(converted_sample.database) as r:
            md = r.info.metadata
        _other_mcap(p, json.dumps(md), required=True)
    elif case == "zero-bytes":
        p.write_bytes(b"")
    elif case == "png-file":
        p.write_bytes(cv2.imencode(".png", np.zeros((4, 4), np.uint8))[1].tobytes())
    else:
        p.mkdir()
    with pytest.raises(McapFormatError, match=needle.replace("(", r"\(")) as ei, SessionReader(p) as r:
        r.frames()
    assert str(p) in str(ei.value)
    one_line_error(cli("localize", p, converted_sample.queries, "--trials", 1), str(p))


def test_converted_file_without_descriptors_given_to_localize(
    converted_sample: ConvertedSample, tmp_path: Path
) -> None:
    out = tmp_path / "nodesc.mcap"
    r = cli("convert", converted_sample.root, "-s", converted_sample.dates[0], "-o", out, "--workers", 1,
            "--scale", 1, "--no-descriptors")  # fmt: skip
    assert r.exit_code == 0, r.output
    before = snapshot(out)
    one_line_error(cli("localize", out, converted_sample.queries, "--trials", 1), str(out), "/descriptors")
    one_line_error(cli("localize", converted_sample.database, out, "--trials", 1), str(out), "/descriptors")
    assert snapshot(out) == before


# -- model files ---------------------------------------------------------------------------------


class _Evil:
    """Pickles to a call that creates a marker file when unpickled."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[Any, ...]:
        return (Path.write_text, (self.marker, "pwned"))


def _header(data: bytes) -> tuple[dict[str, Any], int]:
    (n,) = struct.unpack("<Q", data[:8])
    return json.loads(data[8 : 8 + n]), 8 + n


def _resave(dest: Path, edit: Callable[[dict[str, torch.Tensor]], None], redigest: bool) -> Path:
    from safetensors.torch import load_file, save_file

    header, _ = _header(GIST.read_bytes())
    meta = dict(header["__metadata__"])
    tensors = load_file(str(GIST))
    edit(tensors)
    if redigest:
        meta["tensors_sha256"] = tensors_digest(tensors)
    save_file(tensors, str(dest), metadata=meta)
    return dest


def _model_case(case: str, tmp_path: Path, marker: Path) -> tuple[Path, str]:
    data = GIST.read_bytes()
    header, start = _header(data)
    p = tmp_path / f"{case}.safetensors"

    def widen(t: dict[str, torch.Tensor]) -> None:
        t["linear.fc.weight"] = torch.zeros((7, 512), dtype=torch.float16)

    if case.startswith("truncated-"):
        frac = float(case.split("-")[1])
        p.write_bytes(data[: int(len(data) * frac)] if frac < 1 else data[:-1])
        return p, "truncated"
    if case == "header-only":
        p.write_bytes(data[:start])
        return p, "corrupt or truncated"
    if case == "wrong-shape-same-metadata":
        return _resave(p, widen, redigest=False), "does not match its recorded sha256"
    if case == "wrong-shape-redigested":
        return _resave(p, widen, redigest=True), "'linear.fc.weight' has shape (7, 512), expected (6, 512)"
    if case == "tensor-bytes-edited":
        off = header["linear.fc.weight"]["data_offsets"][0]
        b = bytearray(data)
        b[start + off + 3] ^= 0x01
        p.write_bytes(bytes(b))
        return p, "does not match its recorded sha256"
    if case == "nan-tensor-redigested":

        def nan(t: dict[str, torch.Tensor]) -> None:
            t["linear.fc.bias"] = torch.full((6,), float("nan"), dtype=torch.float16)

        return _resave(p, nan, redigest=True), "non-finite"
    if case == "pickle-as-safetensors":
        p.write_bytes(pickle.dumps(_Evil(marker)))
        return p, "not a safetensors file"
    if case == "torch-pth-zip":
        p = tmp_path / "evil.pth"
        torch.save({"w": _Evil(marker)}, p)
        assert zipfile.is_zipfile(p)
        return p, "safetensors"
    if case == "torch-zip-renamed":
        torch.save({"w": _Evil(marker)}, p)
        return p, "safetensors"
    if case == "empty-file":
        p.write_bytes(b"")
        return p, "shorter than its 8-byte header"
    if case == "a-folder":
        p.mkdir()
        return p, "cannot read the model file"
    if case == "missing":
        return tmp_path / "nope.safetensors", "cannot read the model file"
    raise AssertionError(case)


MODEL_CASES = ["truncated-0.0", "truncated-0.5", "truncated-0.9", "truncated-1", "header-only",
               "wrong-shape-same-metadata", "wrong-shape-redigested", "tensor-bytes-edited",
               "nan-tensor-redigested", "pickle-as-safetensors", "torch-pth-zip", "torch-zip-renamed",
               "empty-file", "a-folder", "missing"]  # fmt: skip


@pytest.mark.parametrize("case", MODEL_CASES)
def test_bad_model_file_is_a_model_error_and_runs_nothing(tmp_path: Path, case: str) -> None:
    marker = tmp_path / "MARKER"
    p, needle = _model_case(case, tmp_path, marker)
    before = snapshot(p) if p.is_file() else {}
    with pytest.raises(ModelError, match=needle.replace("(", r"\(").replace(")", r"\)")) as ei:
        load_model(p)
    assert str(p) in str(ei.value)
    assert not marker.exists()
    if before:
        assert snapshot(p) == before


@pytest.mark.parametrize("case", ["pickle-as-safetensors", "torch-pth-zip", "wrong-shape-redigested"])
def test_bad_model_via_cli_convert_and_localize(
    make_session: MakeSession, converted_sample: ConvertedSample, tmp_path: Path, case: str
) -> None:
    marker = tmp_path / "MARKER"
    p, _ = _model_case(case, tmp_path, marker)
    sess = make_session(n_frames=2)
    out = tmp_path / "x.mcap"
    r = cli("convert", sess.root, "-s", sess.date, "-o", out, "--workers", 1, "--model", p)
    one_line_error(r, str(p))
    no_output(out)
    res = tmp_path / "r.json"
    r = cli("localize", converted_sample.database, converted_sample.queries, "--trials", 1,
            "--model", p, "--out", res)  # fmt: skip
    one_line_error(r, str(p))
    assert not res.exists()
    assert not marker.exists()


# -- output paths --------------------------------------------------------------------------------


@pytest.mark.parametrize("where", ["under-a-file", "proc", "a-folder"])
def test_unwritable_output_path(make_session: MakeSession, tmp_path: Path, where: str) -> None:
    sess = make_session(n_frames=2)
    blocker = tmp_path / "plain-file"
    blocker.write_bytes(b"x")
    out = {
        "under-a-file": blocker / "sub" / "o.mcap",
        "proc": Path("/proc/relattr-viz-faults/o.mcap"),
        "a-folder": tmp_path,
    }[where]
    before = snapshot(sess.root, blocker)
    one_line_error(convert_cli(sess, out), str(out))
    assert snapshot(sess.root, blocker) == before
    if where != "a-folder":
        assert not out.exists()
    res = blocker / "r.json" if where == "under-a-file" else out.with_suffix(".json")
    if where == "a-folder":
        res = tmp_path
    r = cli("localize", "nothing.mcap", "nothing.mcap", "--out", res)
    one_line_error(r, str(res))  # refused before any input is read


def test_write_to_proc_file_fails_cleanly(make_session: MakeSession, tmp_path: Path) -> None:
    """/proc passes the early check (as root it is 'writable'); the temporary file cannot be made."""
    sess = make_session(n_frames=2)
    out = Path("/proc/relattr-viz-faults.mcap")
    one_line_error(convert_cli(sess, out), str(out))
    assert not out.exists()


def test_existing_outputs_are_refused_and_unchanged(
    make_session: MakeSession, converted_sample: ConvertedSample, tmp_path: Path
) -> None:
    sess = make_session(n_frames=2)
    out = tmp_path / "o.mcap"
    out.write_bytes(b"precious")
    res = tmp_path / "r.json"
    res.write_text('{"precious": true}')
    os.utime(out, ns=(1_000_000_000, 1_000_000_000))
    before = snapshot(out, res)
    one_line_error(convert_cli(sess, out), str(out), "already exists", "--force")
    r = cli("localize", converted_sample.database, converted_sample.queries, "--trials", 1, "--out", res)
    one_line_error(r, str(res), "already exists")
    assert snapshot(out, res) == before
    r = convert_cli(sess, out, "--force")
    assert r.exit_code == 0, r.output
    assert out.read_bytes()[:5] == b"\x89MCAP"


def test_helpers_snapshot_sees_a_one_byte_edit(tmp_path: Path) -> None:
    p = tmp_path / "f"
    p.write_bytes(b"abc")
    before = snapshot(p)
    st = p.stat()
    p.write_bytes(b"abd")
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns))  # same size and mtime: only the hash differs
    assert snapshot(p) != before


def test_flipped_byte_in_the_summary_section_is_detected(
    converted_sample: ConvertedSample, tmp_path: Path
) -> None:
    """The descriptor channel's model sha256 sits in the summary: its CRC is checked on open."""
    data = bytearray(converted_sample.database.read_bytes())
    with SessionReader(converted_sample.database) as r:
        info = r.descriptor_info()
    assert info is not None
    at = bytes(data).rfind(info.model_sha256.encode())  # the copy in the summary's channel record
    assert at > 0
    data[at + 5] ^= 0x01  # still a hex digit: without the CRC check it would read as another model
    bad = tmp_path / "summary.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(McapFormatError, match="summary section fails its CRC check") as ei:
        SessionReader(bad)
    assert str(bad) in str(ei.value)


# == hostile inputs (issue 14): paths, aliases, full disks, empty results, bad numbers, limits ==


def non_utf8(stem: str) -> str:
    """A file name holding bytes that are not UTF-8 (as Python sees such a name: surrogates)."""
    return stem + os.fsdecode(b"-\xff\xfe")


def move_session(sess: FakeSession, root: Path) -> FakeSession:
    """The same session under another root folder (e.g. one whose name is not UTF-8)."""
    shutil.copytree(sess.root, root)
    rel = sess.images_dir.relative_to(sess.root)
    tar = root / sess.tarball.relative_to(sess.root) if sess.tarball is not None else None
    return dataclasses.replace(
        sess,
        root=root,
        gt_path=root / sess.gt_path.relative_to(sess.root),
        images_dir=root / rel,
        tarball=tar,
    )


def osr_folder(root: Path, counts: dict[str, int] | None = None) -> Path:
    """A tiny OSR folder of coast_0.jpg-style files (written through Python: any file name)."""
    root.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for k, (cat, n) in enumerate((counts or dict.fromkeys(OSR_CATEGORIES, 3)).items()):
        for i in range(n):
            img = np.clip(rng.normal(20 * k + 40, 20, (48, 48)), 0, 255).astype(np.uint8)
            (root / f"{cat}_{i}.jpg").write_bytes(cv2.imencode(".jpg", img)[1].tobytes())
    return root


def train_cli(osr: Path, out: Path, *extra: object) -> Result:
    return cli(
        "train-attributes",
        "--osr",
        osr,
        "--out",
        out,
        "--features",
        "gist",
        "--ranker",
        "linear",
        "--train-per-category",
        2,
        *extra,
    )


def tiff_header(width: int, height: int) -> bytes:
    """A TIFF whose header claims ``width`` x ``height`` 8-bit pixels, with almost no data."""
    entries = [
        (256, 4, 1, width),
        (257, 4, 1, height),
        (258, 3, 1, 8),
        (259, 3, 1, 1),
        (262, 3, 1, 1),
        (273, 4, 1, 8 + 2 + 12 * 9 + 4),
        (277, 3, 1, 1),
        (278, 4, 1, height),
        (279, 4, 1, min(width * height, 2**32 - 1)),
    ]
    ifd = struct.pack("<H", len(entries)) + b"".join(struct.pack("<HHII", *e) for e in entries)
    return b"II*\x00" + struct.pack("<I", 8) + ifd + b"\x00\x00\x00\x00" + b"\x00" * 64


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterable[Callable[[int], Path]]:
    """``small_disk(kib)``: a fresh tmpfs of that size (skips where mounting is not allowed)."""
    mounts: list[Path] = []

    def make(kib: int) -> Path:
        where = tmp_path / f"disk{len(mounts)}"
        where.mkdir()
        r = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={kib}k", "tmpfs", str(where)],
            capture_output=True,
            text=True,
            check=False,
        )
        if r.returncode != 0:
            pytest.skip(f"cannot mount a small tmpfs here to fill a disk: {r.stderr.strip()}")
        mounts.append(where)
        return where

    yield make
    for m in mounts:
        subprocess.run(["umount", str(m)], capture_output=True, check=False)


def fill(disk: Path) -> None:
    """Leave no free byte on ``disk``."""
    with contextlib.suppress(OSError), (disk / "filler").open("wb") as fh:
        while True:
            fh.write(b"\x00" * 4096)
            fh.flush()


# -- 1. paths that are not UTF-8 ------------------------------------------------------------------


def test_non_utf8_osr_folder_trains(tmp_path: Path) -> None:
    """issue 14 #1: cv2.imread on such a path crashed the interpreter (exit 139)."""
    osr = osr_folder(tmp_path / non_utf8("osr"))
    (osr / non_utf8("coast_9")).with_suffix(".jpg").write_bytes((osr / "coast_0.jpg").read_bytes())
    before = snapshot(osr)
    out = tmp_path / non_utf8("model") / "m.safetensors"
    r = train_cli(osr, out)
    assert r.exit_code == 0, r.output
    assert out.is_file() and (out.parent / "m.card.json").is_file()
    assert os.fsencode(out) in r.stdout_bytes  # printed as the bytes it is
    assert load_model(out).attribute_names
    assert snapshot(osr) == before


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
    umap.write_text(_u2d_text(160, 120))
    before = snapshot(umap)
    out = tmp_path / "u.mcap"
    r = convert_cli(sess, out, "--undistort-map", umap)
    assert r.exit_code == 0, r.output
    assert len(frames_of(out)[0]) == 3
    assert snapshot(umap) == before


def test_non_utf8_model_path(make_session: MakeSession, tmp_path: Path) -> None:
    """The model's file name goes into the descriptor channel's metadata (UTF-8 only)."""
    sess = make_session(n_frames=3, extra=False)
    model = tmp_path / (non_utf8("gist") + ".safetensors")
    shutil.copy(GIST, model)
    out = tmp_path / "d.mcap"
    r = cli("convert", sess.root, "-s", sess.date, "-o", out, "--workers", 1, "--scale", 1, "--model", model)
    assert r.exit_code == 0, r.output
    with SessionReader(out) as reader:
        info = reader.descriptor_info()
    assert info is not None and info.model_sha256 == hashlib.sha256(GIST.read_bytes()).hexdigest()


def test_non_utf8_output_paths(converted_sample: ConvertedSample, tmp_path: Path) -> None:
    """localize with inputs and both outputs named in bytes that are not UTF-8."""
    folder = tmp_path / non_utf8("runs")
    folder.mkdir()
    db = folder / (non_utf8("db") + ".mcap")
    shutil.copy(converted_sample.database, db)
    res, rrd = folder / (non_utf8("r") + ".json"), folder / (non_utf8("r") + ".rrd")
    r = cli(
        "localize",
        db,
        converted_sample.queries,
        "--trials",
        2,
        "--out",
        res,
        "--rrd",
        rrd,
        "--methods",
        "brs,rrs",
    )
    assert r.exit_code == 0, r.output
    assert json.loads(res.read_text())["inputs"]["database"]["path"]
    assert rrd.stat().st_size > 0
    assert os.fsencode(res) in r.stdout_bytes


def test_non_utf8_path_in_an_error_message(tmp_path: Path) -> None:
    gone = tmp_path / (non_utf8("nope") + ".mcap")
    r = cli("localize", gone, gone, "--trials", 1)
    assert r.exit_code == 2 and "Traceback" not in r.output
    assert r.stderr_bytes.startswith(b"error: ") and os.fsencode(gone) in r.stderr_bytes
    assert r.stderr_bytes.count(b"\n") == 1


# -- 2. outputs that are inputs --------------------------------------------------------------------


@pytest.mark.parametrize("target", ["groundtruth", "tiff", "model", "tarball-via-symlink", "u2d-via-dotdot"])
def test_convert_output_aliasing_an_input_is_refused(
    make_session: MakeSession, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, target: str
) -> None:
    """issue 14 #2 (groundtruth, tiff) and more: --force never lets an output replace an input."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    sess = make_session(n_frames=3, tarball=True)
    assert sess.tarball is not None
    model = tmp_path / "gist.safetensors"
    shutil.copy(GIST, model)
    umap = tmp_path / "maps" / "U2D_Cam5_160X120.txt"
    umap.parent.mkdir()
    umap.write_text(_u2d_text(160, 120))
    link = tmp_path / "link.mcap"
    link.symlink_to(sess.tarball)
    out, extra, needle = {
        "groundtruth": (sess.gt_path, ["--no-descriptors"], "ground-truth file"),
        "tiff": (sess.images_dir / "Cam5" / f"{sess.utimes[1]}.tiff", ["--no-descriptors"], "images folder"),
        "model": (model, ["--model", model], "model file"),
        "tarball-via-symlink": (link, ["--no-descriptors"], "tarball"),
        "u2d-via-dotdot": (
            tmp_path / "maps" / ".." / "maps" / umap.name,
            ["--undistort-map", umap, "--no-descriptors"],
            "undistortion map",
        ),
    }[target]
    src: list[object] = ["--groundtruth", sess.gt_path]
    src += ["--tarball", sess.tarball] if target == "tarball-via-symlink" else ["--images", sess.images_dir]
    before = snapshot(sess.root, model, umap)
    r = cli("convert", *src, "-s", sess.date, "-o", out, "--workers", 1, "--force", *extra)
    one_line_error(r, str(out), needle, "never", "input")
    assert snapshot(sess.root, model, umap) == before
    assert not list(out.parent.glob(f".{out.name}.partial-*"))


@pytest.mark.parametrize(
    "case", ["results-is-the-query", "results-is-the-recording", "rrd-links-to-db", "results-is-the-model"]
)
def test_localize_output_aliasing_an_input_is_refused(
    converted_sample: ConvertedSample, tmp_path: Path, case: str
) -> None:
    """issue 14 #2 (query, results = rrd) and more, refused before any work whatever --force says."""
    db, q = tmp_path / "db.mcap", tmp_path / "q.mcap"
    shutil.copy(converted_sample.database, db)
    shutil.copy(converted_sample.queries, q)
    model = tmp_path / "m.safetensors"
    shutil.copy(default_model_path(), model)
    link = tmp_path / "run.rrd"
    link.symlink_to(db)
    res = tmp_path / "r.json"
    args: list[object] = {
        "results-is-the-query": ["--out", q],
        "results-is-the-recording": ["--out", tmp_path / "x.rrd", "--rrd", tmp_path / "x.rrd"],
        "rrd-links-to-db": ["--out", res, "--rrd", link],
        "results-is-the-model": ["--out", model, "--model", model],
    }[case]
    before = snapshot(db, q, model)
    r = cli("localize", db, q, "--trials", 1, "--force", *args)
    one_line_error(
        r, "give each output its own path" if case == "results-is-the-recording" else "never replaced"
    )
    assert "wrote" not in r.stdout
    assert snapshot(db, q, model) == before
    assert not res.exists() and not (tmp_path / "x.rrd").exists()


def test_train_output_inside_the_osr_folder_is_refused(tmp_path: Path) -> None:
    osr = osr_folder(tmp_path / "osr")
    before = snapshot(osr)
    for out in (osr / "m.safetensors", osr / "coast_0.jpg"):
        one_line_error(train_cli(osr, out, "--force"), str(out), "OSR folder")
    assert snapshot(osr) == before


@pytest.mark.parametrize("kind", ["dev-null", "fifo", "folder"])
def test_force_never_replaces_a_non_regular_file(
    make_session: MakeSession, converted_sample: ConvertedSample, tmp_path: Path, kind: str
) -> None:
    """issue 14 #2: convert --out and (my case) localize --results on a device, a FIFO, a folder."""
    sess = make_session(n_frames=2)
    target = {"dev-null": Path("/dev/null"), "fifo": tmp_path / "pipe", "folder": tmp_path / "dir"}[kind]
    if kind == "fifo":
        os.mkfifo(target)
    if kind == "folder":
        target.mkdir()
    one_line_error(convert_cli(sess, target, "--force"), str(target))
    r = cli(
        "localize",
        converted_sample.database,
        converted_sample.queries,
        "--trials",
        1,
        "--out",
        target,
        "--force",
    )
    one_line_error(r, str(target))
    assert target.is_char_device() if kind == "dev-null" else target.exists()
    if kind == "fifo":
        assert stat.S_ISFIFO(target.stat().st_mode)


# -- 3. full disks ---------------------------------------------------------------------------------


def test_full_disk_during_convert(make_session: MakeSession, small_disk: Callable[[int], Path]) -> None:
    """issue 14 #3: ENOSPC was an OSError traceback."""
    sess = make_session(n_frames=12)
    disk = small_disk(64)
    fill(disk)
    filler = disk / "filler"
    with filler.open("r+b") as fh:  # room for the first 8 kB of the MCAP, then the disk is full
        fh.truncate(filler.stat().st_size - 8192)
    out = disk / "o.mcap"
    before = snapshot(sess.root)
    one_line_error(convert_cli(sess, out, "--scale", 1), str(out), "disk is full")
    no_output(out)
    assert snapshot(sess.root) == before


def test_full_disk_for_localize_results(
    converted_sample: ConvertedSample, small_disk: Callable[[int], Path]
) -> None:
    """issue 14 #3: localize --results on a full disk."""
    disk = small_disk(64)
    fill(disk)
    res = disk / "r.json"
    r = cli("localize", converted_sample.database, converted_sample.queries, "--trials", 1, "--out", res)
    one_line_error(r, str(res), "disk is full")
    no_output(res)


def test_full_disk_for_the_u2d_cache_still_converts(
    make_session: MakeSession,
    tmp_path: Path,
    small_disk: Callable[[int], Path],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The parsed-map cache on a full disk only costs time: convert succeeds, no partial cache."""
    disk = small_disk(64)
    fill(disk)
    monkeypatch.setenv("XDG_CACHE_HOME", str(disk))
    sess = make_session(n_frames=2, extra=False)
    umap = tmp_path / "U2D_Cam5_160X120.txt"
    umap.write_text(_u2d_text(160, 120))
    out = tmp_path / "o.mcap"
    r = convert_cli(sess, out, "--undistort-map", umap)
    assert r.exit_code == 0, r.output
    assert not list(disk.rglob("*.partial-*"))


# -- 4. no frame: an error, never an empty MCAP ----------------------------------------------------


def _shift_names(folder: Path, by: int) -> None:
    for p in sorted(folder.iterdir()):
        p.rename(p.with_name(f"{int(p.stem) + by}.tiff"))


@pytest.mark.parametrize(
    "case",
    [
        "empty-cam-folder",
        "camera-not-in-tarball",
        "tarball-of-another-date",
        "gt-in-seconds",
        "gt-in-nanoseconds",
        "every-frame-in-a-gap",
    ],
)
def test_no_frame_written_is_an_error_naming_the_cause(
    make_session: MakeSession, tmp_path: Path, case: str
) -> None:
    """issue 14 #4 (and my case: every frame in a gap longer than --max-gap)."""
    sess = make_session(n_frames=4, tarball=True)
    assert sess.tarball is not None
    src: list[object] = [sess.root]
    extra: list[object] = []
    needle = ""
    if case == "empty-cam-folder":
        for p in (sess.images_dir / "Cam5").iterdir():
            p.unlink()
        needle = "holds no Cam5 frames"
    elif case == "camera-not-in-tarball":
        src, extra, needle = (
            ["--tarball", sess.tarball, "--groundtruth", sess.gt_path],
            ["--camera", 3],
            "no Cam3",
        )
    elif case == "tarball-of-another-date":
        _shift_names(sess.images_dir / "Cam5", -200 * 86_400_000_000)
        _shift_names(sess.images_dir / "Cam1", -200 * 86_400_000_000)
        other = tmp_path / "2012-01-16_lb3.tar.gz"
        with tarfile.open(other, "w:gz") as tf:
            for p in sorted((sess.images_dir / "Cam5").iterdir()):
                tf.add(p, arcname=f"2012-01-16/lb3/Cam5/{p.name}")
        src, needle = ["--tarball", other, "--groundtruth", sess.gt_path], "same session"
    elif case == "gt-in-seconds":
        rows = [ln.split(",") for ln in _gt_lines(sess)]
        sess.gt_path.write_text("\n".join(",".join([f"{int(r[0]) / 1e6:.6f}", *r[1:]]) for r in rows) + "\n")
        needle = "in seconds?"
    elif case == "gt-in-nanoseconds":
        rows = [ln.split(",") for ln in _gt_lines(sess)]
        sess.gt_path.write_text("\n".join(",".join([f"{int(r[0]) * 1000}", *r[1:]]) for r in rows) + "\n")
        needle = "nanoseconds?"
    else:  # frames off the ground-truth rows, which are 6.7 ms apart
        _shift_names(sess.images_dir / "Cam5", 1234)
        extra, needle = ["--max-gap-s", 0.001], "gap longer than --max-gap-s 0.001 s"
    before = snapshot(sess.root)
    out = tmp_path / "e.mcap"
    r = cli("convert", *src, "-s", sess.date, "-o", out, "--workers", 1, "--no-descriptors", *extra)
    one_line_error(r, needle)
    no_output(out)
    assert snapshot(sess.root) == before


def test_images_folder_of_sessions_uses_the_session(make_session: MakeSession, tmp_path: Path) -> None:
    """issue 14 #5: --images ROOT/images took the first date in sort order and wrote 0 frames."""
    sess = make_session(n_frames=3, extra=False)
    shutil.copytree(sess.images_dir.parent, sess.root / "images" / "2012-01-08")  # sorts first
    out = tmp_path / "s.mcap"
    base = [
        "convert",
        "--images",
        sess.root / "images",
        "--groundtruth",
        sess.gt_path,
        "-o",
        out,
        "--workers",
        1,
        "--no-descriptors",
    ]
    r = cli(*base, "-s", sess.date)
    assert r.exit_code == 0, r.output
    assert list(frames_of(out)[0]) == sess.utimes
    one_line_error(cli(*base, "-s", "2012-05-05", "--force"), "holds sessions 2012-01-08, 2012-08-04")


def test_mcap_without_frames_given_to_localize(converted_sample: ConvertedSample, tmp_path: Path) -> None:
    """An MCAP with the right channels and no frame (made by another tool): one line, no results."""
    from relattr_viz.grid import PlaceGrid
    from relattr_viz.mcapio.writer import SessionWriter

    with SessionReader(converted_sample.database) as r:
        info = r.descriptor_info()
    empty = tmp_path / "empty.mcap"
    with empty.open("wb") as fh:
        SessionWriter(
            stream=fh, grid=PlaceGrid(), camera=5, metadata={"session": "x"}, descriptors=info
        ).finish()
    res = tmp_path / "r.json"
    one_line_error(cli("localize", empty, converted_sample.queries, "--trials", 1, "--out", res))
    assert not res.exists()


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


def test_mcap_with_duplicate_times_is_refused_before_results(
    converted_sample: ConvertedSample, tmp_path: Path
) -> None:
    """A crafted MCAP with two frames at one time: refused on load, not after writing results."""
    from relattr_viz.grid import PlaceGrid
    from relattr_viz.mcapio.writer import FrameRecord, SessionWriter

    with SessionReader(converted_sample.database) as r:
        info = r.descriptor_info()
        jpeg = next(r.images())[1]
    assert info is not None
    dup = tmp_path / "dup.mcap"
    with dup.open("wb") as fh:
        w = SessionWriter(stream=fh, grid=PlaceGrid(), camera=5, metadata={"session": "x"}, descriptors=info)
        for u in (10, 10, 20):
            w.add(
                FrameRecord(
                    utime=u,
                    jpeg=jpeg,
                    xyz=np.array([20.0, -700, 0]),
                    quat_xyzw=np.array([0, 0, 0, 1.0]),
                    class_id=0,
                    scores=np.zeros(6, np.float32),
                    absolute=np.zeros(8, np.float32),
                    feature=np.zeros(info.feature_dim, np.float16),
                )
            )
        w.finish()
    res, rrd = tmp_path / "r.json", tmp_path / "r.rrd"
    r = cli("localize", dup, converted_sample.queries, "--trials", 1, "--out", res, "--rrd", rrd)
    one_line_error(r, str(dup), "share their time")
    assert not res.exists() and not rrd.exists()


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


def test_osr_image_whose_header_claims_too_many_pixels_is_skipped(tmp_path: Path) -> None:
    """issue 14 #7: the same in train-attributes."""
    osr = osr_folder(tmp_path / "osr")
    (osr / "coast_1.jpg").write_bytes(tiff_header(40_000, 40_000))
    out = tmp_path / "m.safetensors"
    r = train_cli(osr, out)
    assert r.exit_code == 0, r.output
    card = json.loads((tmp_path / "m.card.json").read_text())
    assert card["data"]["skipped_unreadable"] == 1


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


def test_utimes_beyond_the_nanosecond_range(make_session: MakeSession, tmp_path: Path) -> None:
    """issue 14 #8: utimes of ~2.1e16 µs passed the check but overflowed the MCAP's ns (struct.error)."""
    sess = make_session(n_frames=2, extra=False)
    shift = 21_000_000_000_000_000 - sess.utimes[0]
    rows = [ln.split(",") for ln in _gt_lines(sess)]
    sess.gt_path.write_text("\n".join(",".join([str(int(r[0]) + shift), *r[1:]]) for r in rows) + "\n")
    _shift_names(sess.images_dir / "Cam5", shift)
    out = tmp_path / "x.mcap"
    one_line_error(convert_cli(sess, out), str(sess.gt_path), "line 2: utime is out of range")
    no_output(out)


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("--max-gap-s", "inf"),
        ("--max-gap-s", "nan"),
        ("--max-gap-s", "1e300"),
        ("--min-distance", "nan"),
        ("--min-distance", "inf"),
    ],
)
def test_option_values_out_of_range(
    make_session: MakeSession, tmp_path: Path, option: str, value: str
) -> None:
    """issue 14 #8 (--max-gap inf/nan) and mine (1e300: an int overflow; --min-distance nan: off)."""
    sess = make_session(n_frames=2)
    out = tmp_path / "x.mcap"
    one_line_error(convert_cli(sess, out, option, value), option, "must be in")
    no_output(out)


@pytest.mark.parametrize(
    ("column", "value", "needle"),
    [(2, "1e308", "x = 1e+308"), (3, "-1e308", "y = -1e+308"), (7, "1e5", "yaw = 100000")],
)
def test_groundtruth_values_out_of_range(
    make_session: MakeSession, tmp_path: Path, column: int, value: str, needle: str
) -> None:
    """issue 14 #8 (±1e308 positions wrote -inf into /pose, /tf, /gps/fix) and mine (a yaw of 1e5 rad)."""
    sess = make_session(n_frames=3)
    lines = _gt_lines(sess)
    f = lines[40].split(",")
    f[column - 1] = value
    lines[40] = ",".join(f)
    sess.gt_path.write_text("\n".join(lines) + "\n")
    out = tmp_path / "x.mcap"
    one_line_error(convert_cli(sess, out), str(sess.gt_path), "line 41", needle, "out of range")
    no_output(out)


# -- 8. crafted files ------------------------------------------------------------------------------


def _crafted_model(dest: Path, **meta_changes: str) -> Path:
    """The shipped gist model with some metadata values replaced (tensors and digest untouched)."""
    from safetensors.torch import load_file, save_file

    header, _ = _header(GIST.read_bytes())
    meta = {**header["__metadata__"], **meta_changes}
    save_file(load_file(str(GIST)), str(dest), metadata=meta)
    return dest


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"linear_hidden": "100000000000"}, "'linear_hidden' = 100000000000 is outside 0..65536"),
        ({"context_config": json.dumps({"hidden": 128, "layers": 10**9, "heads": 4})}, "layers"),
        ({"context_config": json.dumps({"hidden": 128, "layers": 2, "heads": 0})}, "heads"),
        ({"context_config": json.dumps({"hidden": 60000, "layers": 2, "heads": 4})}, "do not fit"),
        ({"attribute_names": json.dumps([f"a{i}" for i in range(100_000)])}, "more than the 64 allowed"),
    ],
)
def test_crafted_model_metadata_is_refused_before_allocating(
    tmp_path: Path, change: dict[str, str], needle: str
) -> None:
    """issue 14 #9 (linear_hidden = 1e11: a torch allocation traceback) and mine (context sizes, names)."""
    import resource

    p = _crafted_model(tmp_path / "crafted.safetensors", **change)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.monotonic()
    with pytest.raises(ModelError, match=needle) as ei:
        load_model(p, device="cpu")
    assert str(p) in str(ei.value)
    assert time.monotonic() - t0 < 10
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0 < 200 * 1024  # under 200 MB more


def _mcap_with_grid(src: Path, dest: Path, grid: dict[str, Any], session: str | None = None) -> Path:
    """A copy of a converted session whose metadata record says ``grid`` (and ``session``)."""
    from relattr_viz.grid import PlaceGrid
    from relattr_viz.mcapio.writer import FrameRecord, SessionWriter

    with SessionReader(src) as r:
        info, frames, desc = r.descriptor_info(), r.frames(), r.descriptors()
        jpegs = dict(r.images())
        md = dict(r.info.metadata)
    if session is not None:
        md["session"] = session
    with dest.open("wb") as fh:
        w = SessionWriter(stream=fh, grid=PlaceGrid(), camera=5, metadata=md, descriptors=info)
        for i, u in enumerate(frames.utime):
            w.add(
                FrameRecord(
                    utime=int(u),
                    jpeg=jpegs[int(u)],
                    xyz=frames.xyz[i],
                    quat_xyzw=frames.quat_xyzw[i],
                    class_id=int(frames.class_id[i]),
                    scores=desc.scores[i],
                    absolute=desc.absolute[i],
                    feature=desc.features[i],
                )
            )
        w.grid = _RawGrid(grid)  # type: ignore[assignment]
        w.finish()
    return dest


class _RawGrid:
    """Stands in for a PlaceGrid when writing a crafted metadata record."""

    def __init__(self, d: dict[str, Any]) -> None:
        self.d = d

    def to_dict(self) -> dict[str, Any]:
        return self.d


@pytest.mark.parametrize(
    ("grid", "needle"),
    [
        ({"cols": 100_000, "rows": 100_000}, "too large"),
        ({"cols": 10_000, "rows": 1_000}, "too large"),
        ({"east_max": float("inf")}, "finite"),
        ({"cols": 1e30}, "malformed"),
    ],
)
def test_crafted_mcap_grid_is_refused_before_allocating(
    converted_sample: ConvertedSample, tmp_path: Path, grid: dict[str, Any], needle: str
) -> None:
    """issue 14 #9 (1e5 x 1e5 cells: a 37 GiB MemoryError during --rrd) and mine (1e7 cells, inf, 1e30)."""
    full = {
        "east_min": -740.0,
        "east_max": 130.0,
        "north_min": -330.0,
        "north_max": 120.0,
        "cols": 10,
        "rows": 10,
        **grid,
    }
    bad = _mcap_with_grid(converted_sample.database, tmp_path / "g.mcap", full)
    res, rrd = tmp_path / "r.json", tmp_path / "r.rrd"
    r = cli("localize", bad, bad, "--trials", 1, "--out", res, "--rrd", rrd)
    one_line_error(r, str(bad), needle)
    assert not res.exists() and not rrd.exists()


def test_session_name_with_a_lone_surrogate_prints(converted_sample: ConvertedSample, tmp_path: Path) -> None:
    """A session name of "\\udcff..." (valid JSON in the metadata record) broke printing the table."""
    with SessionReader(converted_sample.database) as r:
        grid = r.info.grid.to_dict()
    bad = _mcap_with_grid(converted_sample.database, tmp_path / "s.mcap", grid, session="\udcff-2026")
    r = cli("localize", bad, converted_sample.queries, "--trials", 1, "--methods", "brs")
    assert r.exit_code == 0, r.output
    assert "\\xff-2026 (database)" in r.stdout


# -- 9. resource limits ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--trials", 10**9], "--trials must be in 1..100000"),
        (["--top-k", 10**6], "--top-k must be in 1..100"),
        (["--workers", 1000], "--workers must be between 1 and"),
    ],
)
def test_resource_options_are_capped(
    converted_sample: ConvertedSample, args: list[object], needle: str
) -> None:
    """issue 14 #10 (--trials 1e9 ran for hours; --workers had no cap) and mine (--top-k 1e6)."""
    r = cli("localize", converted_sample.database, converted_sample.queries, *args)
    one_line_error(r, needle)


def test_workers_cap_is_one_rule_for_every_command(make_session: MakeSession, tmp_path: Path) -> None:
    sess = make_session(n_frames=2)
    from relattr_viz.limits import available_cores

    n = available_cores() + 1
    wording = f"--workers must be between 1 and {n - 1}"
    r = cli("convert", sess.root, "-s", sess.date, "-o", tmp_path / "x.mcap", "--workers", n)
    one_line_error(r, wording)
    one_line_error(
        cli("convert", sess.root, "-s", sess.date, "-o", tmp_path / "x.mcap", "--workers", 0), wording
    )
    one_line_error(cli("demo", "--out", tmp_path / "demo", "--workers", n), wording)
    assert not (tmp_path / "demo").exists()


def test_long_localize_prints_plain_progress_when_not_a_terminal(
    converted_sample: ConvertedSample, monkeypatch: pytest.MonkeyPatch
) -> None:
    """issue 14 #10: with stderr not a terminal, nothing showed how far a long run had got."""
    monkeypatch.setenv("RELATTR_VIZ_PROGRESS_SECONDS", "0")
    r = cli(
        "localize", converted_sample.database, converted_sample.queries, "--trials", 4, "--methods", "brs"
    )
    assert r.exit_code == 0, r.output
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("localize: ")]
    assert lines[0].startswith("localize: 1/4 (25 %), ") and "elapsed, ETA " in lines[0], lines
    assert lines[-1].startswith("localize: 4/4 (100 %)"), lines


def test_plain_progress_spacing() -> None:
    from relattr_viz.cli.progress import _PlainProgress

    now = [0.0]
    p = _PlainProgress(10.0, clock=lambda: now[0])
    got = []
    for done in range(1, 101):
        now[0] = done * 0.5
        got.append(p.line("localize", done, 100))
    shown = [(i + 1, t) for i, t in enumerate(got) if t is not None]
    assert [d for d, _ in shown] == [21, 41, 61, 81, 100]  # every 10 s of the 50, and the end
    assert shown[0][1] == "localize: 21/100 (21 %), 0:00:10 elapsed, ETA 0:00:37"


# -- 10. training data that orders nothing ---------------------------------------------------------


@pytest.mark.parametrize(
    ("counts", "needle"),
    [
        ({"coast": 4}, "the training images come from 1 OSR category (coast)"),
        ({"coast": 4, "forest": 2}, "the held-out images come from 1 OSR category (coast)"),
    ],
    ids=["one-category", "held-out-of-one-category"],
)
def test_training_data_that_orders_no_attribute_is_refused(
    tmp_path: Path, counts: dict[str, int], needle: str
) -> None:
    """issue 14 #11: one category wrote a model and card with accuracy 0.0000 and exit 0; and mine:
    held-out images of one category, whose accuracy (over no pair) would read 0 as well."""
    osr = osr_folder(tmp_path / "osr", counts)
    out = tmp_path / "m.safetensors"
    one_line_error(train_cli(osr, out), str(osr), needle, "nothing can be ordered")
    no_output(out)
    assert not (tmp_path / "m.card.json").exists()


# -- 11. SIGTERM and SIGHUP ------------------------------------------------------------------------


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGHUP"])
def test_terminated_converter_cleans_up_like_ctrl_c(
    make_session: MakeSession, tmp_path: Path, sig: str
) -> None:
    """issue 14 #12 (SIGTERM left the partial behind with no message) and mine (SIGHUP)."""
    sess = make_session(n_frames=160, extra=False)
    out = tmp_path / "k.mcap"
    proc = _start_convert(sess, out)
    try:
        partial = _wait_for_partial(proc, out)
        time.sleep(0.3)
        os.kill(proc.pid, getattr(signal, sig))
        _, err = proc.communicate(timeout=60)
    finally:
        _reap(proc)
    signum = int(getattr(signal, sig))
    assert proc.returncode == 128 + signum, err.decode()
    lines = [ln for ln in err.decode().splitlines() if ln.strip()]
    assert lines == [f"error: terminated by {sig}; nothing was written at {out}"], lines
    assert not partial.exists()
    no_output(out)


def test_terminated_localize_writes_no_results(converted_sample: ConvertedSample, tmp_path: Path) -> None:
    """SIGTERM during a long localize: one line, status 143, no results file."""
    res = tmp_path / "r.json"
    cmd = [
        sys.executable,
        "-m",
        "relattr_viz.cli",
        "localize",
        str(converted_sample.database),
        str(converted_sample.queries),
        "--trials",
        "100000",
        "--out",
        str(res),
        "--workers",
        "1",
    ]
    env = {**os.environ, "RELATTR_VIZ_PROGRESS_SECONDS": "0"}
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True, env=env
    )
    try:
        assert proc.stderr is not None
        for raw in proc.stderr:  # wait until trials are being scored
            if raw.startswith(b"localize: "):
                break
        os.kill(proc.pid, signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        _reap(proc)
    assert proc.returncode == 143, err.decode()
    assert (
        err.decode().strip().splitlines()[-1] == f"error: terminated by SIGTERM; nothing was written at {res}"
    )
    no_output(res)


# == VPR image folders (the reader merged from main): the same rules as for NCLT ==================


def vpr_folder(folder: Path, n: int = 3, **kw: Any) -> list[Path]:
    """``n`` small images in a row 100 m apart, named as the VPR datasets downloader names them."""
    from .test_vpr import grid_places, write_folder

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
    one_line_error(r, "VPR image folder not found")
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
    one_line_error(r, str(out), needle, "input")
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
    line = one_line_error(vpr_cli(folder, out), str(folder), needle)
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
    one_line_error(vpr_cli(folder, out), name, needle)
    no_output(out)
    assert snapshot(folder) == before
