"""Fault injection into every stage: bad tarballs, images, ground truth, MCAPs, models, outputs, kills.

Each case checks the outcome the README promises: a one-line error naming the file and the problem
(via the CLI: exit status 2, one ``error: ...`` line on stderr, no traceback), or a correct result
with the bad part skipped and counted; never a file at the output path that looks whole but is not,
and never a modified input. Run alone with ``pytest -m faults``; docs/reliability.md has the tally.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import pickle
import signal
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

from relattr_viz.attributes.model import default_model_path, load_model, tensors_digest
from relattr_viz.cli import app
from relattr_viz.convert import SKIP_UNREADABLE, ConvertOptions, convert_session
from relattr_viz.errors import DatasetError, McapFormatError, ModelError
from relattr_viz.mcapio import SessionReader
from relattr_viz.mcapio import schemas as S
from relattr_viz.nclt.session import locate_session

from .conftest import ConvertedSample, FakeSession, stored_frame

pytestmark = pytest.mark.faults

runner = CliRunner()
MakeSession = Callable[..., FakeSession]
OPTS = ConvertOptions(scale=1.0, workers=1)
GIST = default_model_path().with_name("gist.safetensors")


# -- helpers -------------------------------------------------------------------------------------


def snapshot(*roots: Path) -> dict[str, tuple[int, int, str]]:
    """Size, mtime and sha256 of every file under ``roots`` (files or folders)."""
    out: dict[str, tuple[int, int, str]] = {}
    for root in roots:
        files: Iterable[Path] = [root] if root.is_file() else sorted(root.rglob("*"))
        for p in files:
            if p.is_file():
                st = p.stat()
                out[str(p)] = (st.st_size, st.st_mtime_ns, hashlib.sha256(p.read_bytes()).hexdigest())
    return out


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
    r = convert_cli(sess, out, "--undistort", umap)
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
    one_line_error(convert_cli(sess, out, "--undistort", umap), str(umap), needle)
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
        "undistort": [sess.root, "--undistort", gone],
        "root": [gone],
    }
    one_line_error(cli(*base, *args[what]), str(gone))
    no_output(out)


# -- a converter killed mid-run ---------------------------------------------------------------


def _start_convert(sess: FakeSession, out: Path) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "relattr_viz.cli", "convert", str(sess.root), "-s", sess.date,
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
    assert not out.exists()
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
    one_line_error(cli("localize", bad, converted_sample.queries, "--trials", 1, "--results", res), str(bad))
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
            "--model", p, "--results", res)  # fmt: skip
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
    r = cli("localize", "nothing.mcap", "nothing.mcap", "--results", res)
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
    r = cli("localize", converted_sample.database, converted_sample.queries, "--trials", 1, "--results", res)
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
