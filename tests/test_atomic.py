from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from relattr_viz.atomic import atomic_write, check_output_path
from relattr_viz.errors import OutputError


def test_whole_or_nothing(tmp_path: Path) -> None:
    out = tmp_path / "sub" / "f.bin"
    with atomic_write(out) as fh:
        fh.write(b"abc")
        assert not out.exists()  # nothing at the final path until it is complete
    assert out.read_bytes() == b"abc"
    with pytest.raises(RuntimeError), atomic_write(out, force=True) as fh:
        fh.write(b"half")
        raise RuntimeError("boom")
    assert out.read_bytes() == b"abc"
    assert [p.name for p in out.parent.iterdir()] == ["f.bin"]


def test_existing_output_needs_force(tmp_path: Path) -> None:
    out = tmp_path / "f.bin"
    out.write_bytes(b"keep")
    with pytest.raises(OutputError, match="already exists"):
        check_output_path(out)
    with pytest.raises(OutputError, match="is a directory"):
        check_output_path(tmp_path)


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write to read-only folders")
def test_unwritable_folder(tmp_path: Path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(OutputError, match="not writable"):
            check_output_path(ro / "x")
    finally:
        ro.chmod(0o700)


def test_output_under_a_file_is_refused(tmp_path: Path) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(OutputError, match="cannot create the output folder"):
        check_output_path(f / "out.mcap")


def test_stale_partial_of_a_dead_process_is_removed(tmp_path: Path) -> None:
    out = tmp_path / "f.bin"
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    )
    pid = int(dead.stdout)
    stale = tmp_path / f".f.bin.partial-{pid}"
    stale.write_bytes(b"left by a killed run")
    with atomic_write(out) as fh:
        fh.write(b"new")
    assert out.read_bytes() == b"new"
    assert not stale.exists()
