""".npy and other arrays read whole (issue 28 #7 and its smaller items; relattr_viz/infiles.py): a
VPR-Bench ground truth's header is read and checked before its data (dtype, shape, declared size
against the file's, a size limit, a regular file only), an NCLT undistortion map and its cache are
read within bounds; every refusal is one line naming the file, and nothing is written."""

from __future__ import annotations

import io
import os
import struct
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest
from numpy.lib import format as npy

from relattr_viz.sources.nclt.frames import load_u2d
from tests.helpers.cli import bounded_cli, cli, run_cli, sole_error, sole_error_line
from tests.helpers.faults import MakeSession, convert_cli, no_output, snapshot, u2d_text
from tests.helpers.vpr import place_image

pytestmark = [pytest.mark.faults, pytest.mark.usefixtures("no_ray_env")]

GT = "ground_truth_new.npy"


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A VPR-Bench root (4 references, 3 queries) and its ref/ converted (the queries' grid)."""
    root = tmp_path_factory.mktemp("bench") / "bench"
    for side, count, first in (("ref", 4, 0), ("query", 3, 20)):
        (root / side).mkdir(parents=True)
        for k in range(count):
            ok, buf = cv2.imencode(".jpg", place_image(k + first))
            assert ok
            (root / side / f"{k:04d}.jpg").write_bytes(buf.tobytes())
    np.save(root / GT, np.array([3, 0, 1]))
    ref = root.parent / "ref.mcap"
    r = cli("convert", root / "ref", "-o", ref, "--workers", 1, "--no-descriptors")
    assert r.exit_code == 0, r.output
    return root, ref


def _header(shape: tuple[int, ...], descr: str = "<i8") -> bytes:
    buf = io.BytesIO()
    npy.write_array_header_1_0(buf, {"descr": descr, "fortran_order": False, "shape": shape})
    return buf.getvalue()


def _ground_truth(gt: Path, case: str) -> None:
    """Put the broken ground truth of ``case`` at ``gt``."""
    gt.unlink()
    if case == "declares-2**40":
        gt.write_bytes(_header((2**40,)) + b"\0" * 112)  # 240 bytes in all
    elif case == "empty":
        gt.write_bytes(b"")
    elif case == "text":
        gt.write_text("0 3\n1 0\n2 1\n")
    elif case == "header-50MB":
        text = b"{'descr': '<i8', 'fortran_order': False, 'shape': (3,), }" + b" " * 50_000_000 + b"\n"
        gt.write_bytes(b"\x93NUMPY\x02\x00" + struct.pack("<I", len(text)) + text + np.arange(3).tobytes())
    elif case == "uint64-max":
        np.save(gt, np.array([[0, 2**64 - 1]], dtype=np.uint64))
    elif case == "fifo":
        os.mkfifo(gt)
    elif case == "folder":
        gt.mkdir()
    elif case == "dev-zero":
        gt.symlink_to("/dev/zero")
    else:
        raise AssertionError(case)


def _convert_queries(bench: tuple[Path, Path], out: Path) -> list[str]:
    root, ref = bench
    return ["convert", str(root / "query"), "--grid-from", str(ref), "-o", str(out), "--workers", "1"]


@pytest.fixture
def broken(bench: tuple[Path, Path]) -> object:
    """Put back the good ground truth after a case."""
    gt = bench[0] / GT
    good = gt.read_bytes()
    yield
    if gt.is_dir() and not gt.is_symlink():
        gt.rmdir()
    else:
        gt.unlink()
    gt.write_bytes(good)


@pytest.mark.usefixtures("broken")
def test_a_ground_truth_declaring_8_tib_is_refused_from_its_header(
    bench: tuple[Path, Path], tmp_path: Path
) -> None:
    """issue 28 #7: a 240-byte file whose header declares (2**40,) gave "Unable to allocate 8.00 TiB"."""
    gt = bench[0] / GT
    _ground_truth(gt, "declares-2**40")
    assert gt.stat().st_size == 240
    out = tmp_path / "q.mcap"
    p = bounded_cli(_convert_queries(bench, out), memory_gib=3, timeout=120)
    sole_error(
        p, str(gt), "declares a .npy array of shape (1099511627776,) of int64 (8.0 TiB)", "holds 112 bytes"
    )
    no_output(out)


@pytest.mark.usefixtures("broken")
@pytest.mark.parametrize(
    ("case", "needle"),
    [
        ("empty", "is empty (0 bytes), not a .npy array"),  # issue 28 #7: only "Aborted!"
        ("text", "does not start with the .npy magic"),  # issue 28 (smaller): "a pickled object array"
        ("header-50MB", "has a .npy header of 47.7 MiB, more than the 10,000 bytes"),  # the same
        ("uint64-max", "row 0 (0, 18446744073709551615) is out of range"),  # was shown as -1
        ("fifo", "it is a FIFO, not a regular file"),  # mine: ignored, another layout used
        ("folder", "it is a folder, not a regular file"),  # mine: the same
        ("dev-zero", "it is a device, not a regular file"),  # mine: the same
    ],
)
def test_a_broken_ground_truth_is_one_line_naming_it(
    bench: tuple[Path, Path], tmp_path: Path, case: str, needle: str
) -> None:
    root, ref = bench
    gt = root / GT
    _ground_truth(gt, case)
    before = snapshot(root / "query", ref)
    out = tmp_path / "q.mcap"
    p = run_cli(_convert_queries(bench, out), timeout=120)
    sole_error(p, str(gt), needle)
    no_output(out)
    assert snapshot(root / "query", ref) == before


# -- the NCLT undistortion map and its cache (mine) -------------------------------------------------


def test_a_fifo_as_the_undistortion_map_is_refused_without_blocking(
    make_session: MakeSession, tmp_path: Path
) -> None:
    """mine: ``--undistort-map FIFO`` blocked for ever (run in its own process)."""
    sess = make_session(n_frames=2)
    fifo = tmp_path / "U2D_Cam5_160X120.txt"
    os.mkfifo(fifo)
    out = tmp_path / "u.mcap"
    args = ["convert", str(sess.root), "-s", sess.date, "-o", str(out), "--workers", "1", "--no-descriptors"]
    p = run_cli(
        [*args, "--undistort-map", str(fifo)], env={"XDG_CACHE_HOME": str(tmp_path / "c")}, timeout=60
    )
    sole_error(p, str(fifo), "cannot read the undistortion map: it is a FIFO, not a regular file")
    no_output(out)


def test_an_undistortion_map_header_of_5000_digits_is_one_line(
    make_session: MakeSession, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """mine: int() of the header's 5,000 digits raised a ValueError traceback."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    sess = make_session(n_frames=2)
    umap = tmp_path / "U2D_Cam5_2X2.txt"
    umap.write_text("9" * 5000 + ",2\n0 0 1 1\n0 1 1 1\n1 0 1 1\n1 1 1 1\n")
    out = tmp_path / "u.mcap"
    sole_error_line(
        convert_cli(sess, out, "--undistort-map", umap), str(umap), "line 1: first line must give"
    )
    no_output(out)


def test_a_crafted_undistortion_cache_entry_is_parsed_again(tmp_path: Path) -> None:
    """mine: a cache entry whose map1 declares 2**40 values gave a MemoryError traceback."""
    umap = tmp_path / "U2D_Cam5_8X6.txt"
    umap.write_text(u2d_text(8, 6))
    cache = tmp_path / "cache"
    good = load_u2d(umap, cache_dir=cache)
    (entry,) = cache.glob("*.npz")

    with zipfile.ZipFile(entry, "w") as zf:
        zf.writestr("width.npy", _header((), "<i8") + np.int64(8).tobytes())
        zf.writestr("height.npy", _header((), "<i8") + np.int64(6).tobytes())
        zf.writestr("map1.npy", _header((2**40,), "<i2") + b"\0" * 64)
        zf.writestr("map2.npy", _header((6, 8), "<u2") + np.zeros((6, 8), np.uint16).tobytes())
    again = load_u2d(umap, cache_dir=cache)
    assert np.array_equal(again.map1, good.map1) and np.array_equal(again.map2, good.map2)
