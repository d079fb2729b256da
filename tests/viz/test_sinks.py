"""The one publish path of every recording: a .rrd is whole at its path or absent, never half."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import rerun as rr
from rerun.chunk import RrdReader

from relattr_viz.atomic import atomic_path, partial_path
from relattr_viz.errors import ConfigError, OutputError
from relattr_viz.viz.sinks import check_rrd_path, check_sinks, new_recording, publish


def _names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_a_recording_is_renamed_into_place_only_when_complete(tmp_path: Path) -> None:
    out = tmp_path / "a.rrd"
    rec = new_recording("relattr-viz-test")
    with publish(rec, None, out):
        rec.log("note", rr.TextDocument("hello"), static=True)
        assert not out.exists() and partial_path(out).exists()  # written beside it first
    assert _names(tmp_path) == ["a.rrd"]
    assert "/note" in set(RrdReader(out).store().schema().entity_paths())  # closed and readable


def test_an_error_while_logging_leaves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "a.rrd"
    rec = new_recording("relattr-viz-test")
    with pytest.raises(RuntimeError, match="boom"), publish(rec, None, out):
        rec.log("note", rr.TextDocument("hello"), static=True)
        raise RuntimeError("boom")
    assert _names(tmp_path) == []


def test_an_output_that_appears_meanwhile_is_kept_without_force(tmp_path: Path) -> None:
    out = tmp_path / "a.rrd"
    rec = new_recording("relattr-viz-test")
    with pytest.raises(OutputError, match="appeared while this run was writing it"), publish(rec, None, out):
        out.write_bytes(b"someone else's")
    assert _names(tmp_path) == ["a.rrd"] and out.read_bytes() == b"someone else's"
    rec = new_recording("relattr-viz-test")
    with publish(rec, None, out, force=True):
        rec.log("note", rr.TextDocument("hello"), static=True)
        out.write_bytes(b"an older output")
    assert "/note" in set(RrdReader(out).store().schema().entity_paths())


def test_atomic_path_renames_or_removes(tmp_path: Path) -> None:
    out = tmp_path / "x.bin"
    with atomic_path(out) as tmp:
        assert tmp == partial_path(out) and tmp.name == f".x.bin.partial-{os.getpid()}"
        tmp.write_bytes(b"whole")
    assert out.read_bytes() == b"whole"
    with pytest.raises(KeyboardInterrupt), atomic_path(out, force=True) as tmp:
        tmp.write_bytes(b"half")
        raise KeyboardInterrupt
    assert _names(tmp_path) == ["x.bin"] and out.read_bytes() == b"whole"


def test_the_request_is_refused_before_any_work(tmp_path: Path) -> None:
    with pytest.raises(OutputError, match=r"must end in \.rrd"):
        check_rrd_path(tmp_path / "a.mcap")
    (tmp_path / "b.rrd").write_bytes(b"")
    with pytest.raises(OutputError, match="already exists"):
        check_rrd_path(tmp_path / "b.rrd")
    assert check_rrd_path(tmp_path / "b.rrd", force=True) == tmp_path / "b.rrd"
    with pytest.raises(ConfigError, match="give an output path"):
        check_sinks(None, False, None)
    with pytest.raises(ConfigError, match="not both"):
        check_sinks(tmp_path / "c.rrd", True, "rerun+http://127.0.0.1:9/proxy")
    with pytest.raises(OutputError, match="no Rerun viewer answers there"):
        check_sinks(None, False, "rerun+http://127.0.0.1:9/proxy")  # the discard port: nothing listens
    assert _names(tmp_path) == ["b.rrd"]
