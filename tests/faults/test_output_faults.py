"""Faults at the outputs (relattr_viz/atomic.py): unwritable paths, existing outputs, outputs that
are inputs, non-regular files, full disks; outputs are whole or absent and inputs unchanged."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import stat
from collections.abc import Callable
from pathlib import Path

import pytest

from relattr_viz.attributes.model import default_model_path
from tests.conftest import ConvertedSample
from tests.helpers.cli import cli, sole_error_line
from tests.helpers.faults import (
    GIST,
    MakeSession,
    convert_cli,
    no_output,
    non_utf8,
    osr_folder,
    snapshot,
    train_cli,
    u2d_text,
)

pytestmark = pytest.mark.faults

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
    sole_error_line(convert_cli(sess, out), str(out))
    assert snapshot(sess.root, blocker) == before
    if where != "a-folder":
        assert not out.exists()
    res = blocker / "r.json" if where == "under-a-file" else out.with_suffix(".json")
    if where == "a-folder":
        res = tmp_path
    r = cli("localize", "nothing.mcap", "nothing.mcap", "--out", res)
    sole_error_line(r, str(res))  # refused before any input is read


def test_write_to_proc_file_fails_cleanly(make_session: MakeSession, tmp_path: Path) -> None:
    """/proc passes the early check (as root it is 'writable'); the temporary file cannot be made."""
    sess = make_session(n_frames=2)
    out = Path("/proc/relattr-viz-faults.mcap")
    sole_error_line(convert_cli(sess, out), str(out))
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
    sole_error_line(convert_cli(sess, out), str(out), "already exists", "--force")
    r = cli("localize", converted_sample.database, converted_sample.queries, "--trials", 1, "--out", res)
    sole_error_line(r, str(res), "already exists")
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


def fill(disk: Path) -> None:
    """Leave no free byte on ``disk``."""
    with contextlib.suppress(OSError), (disk / "filler").open("wb") as fh:
        while True:
            fh.write(b"\x00" * 4096)
            fh.flush()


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
    umap.write_text(u2d_text(160, 120))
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
    sole_error_line(r, str(out), needle, "never", "input")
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
    sole_error_line(
        r, "give each output its own path" if case == "results-is-the-recording" else "never replaced"
    )
    assert "wrote" not in r.stdout
    assert snapshot(db, q, model) == before
    assert not res.exists() and not (tmp_path / "x.rrd").exists()


def test_train_output_inside_the_osr_folder_is_refused(tmp_path: Path) -> None:
    osr = osr_folder(tmp_path / "osr")
    before = snapshot(osr)
    for out in (osr / "m.safetensors", osr / "coast_0.jpg"):
        sole_error_line(train_cli(osr, out, "--force"), str(out), "OSR folder")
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
    sole_error_line(convert_cli(sess, target, "--force"), str(target))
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
    sole_error_line(r, str(target))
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
    sole_error_line(convert_cli(sess, out, "--scale", 1), str(out), "disk is full")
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
    sole_error_line(r, str(res), "disk is full")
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
    umap.write_text(u2d_text(160, 120))
    out = tmp_path / "o.mcap"
    r = convert_cli(sess, out, "--undistort-map", umap)
    assert r.exit_code == 0, r.output
    assert not list(disk.rglob("*.partial-*"))
