"""Faults in MCAP files (relattr_viz/mcapio/): truncated, flipped bytes in chunks and summary, other
tools' files, no descriptors or frames, duplicate times, crafted grids and session names;
McapFormatError, and one line from localize with no results written."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from relattr_viz.errors import McapFormatError
from relattr_viz.mcapio import schemas as S
from relattr_viz.mcapio.reader import SessionReader
from tests.conftest import ConvertedSample
from tests.helpers.cli import cli, sole_error_line
from tests.helpers.faults import mcap_with_grid, snapshot

pytestmark = pytest.mark.faults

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
    sole_error_line(cli("localize", bad, converted_sample.queries, "--trials", 1, "--out", res), str(bad))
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
    sole_error_line(cli("localize", p, converted_sample.queries, "--trials", 1), str(p))


def test_converted_file_without_descriptors_given_to_localize(
    converted_sample: ConvertedSample, tmp_path: Path
) -> None:
    out = tmp_path / "nodesc.mcap"
    r = cli("convert", converted_sample.root, "-s", converted_sample.dates[0], "-o", out, "--workers", 1,
            "--scale", 1, "--no-descriptors")  # fmt: skip
    assert r.exit_code == 0, r.output
    before = snapshot(out)
    sole_error_line(cli("localize", out, converted_sample.queries, "--trials", 1), str(out), "/descriptors")
    sole_error_line(cli("localize", converted_sample.database, out, "--trials", 1), str(out), "/descriptors")
    assert snapshot(out) == before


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
    sole_error_line(cli("localize", empty, converted_sample.queries, "--trials", 1, "--out", res))
    assert not res.exists()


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
    sole_error_line(r, str(dup), "share their time")
    assert not res.exists() and not rrd.exists()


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
    bad = mcap_with_grid(converted_sample.database, tmp_path / "g.mcap", full)
    res, rrd = tmp_path / "r.json", tmp_path / "r.rrd"
    r = cli("localize", bad, bad, "--trials", 1, "--out", res, "--rrd", rrd)
    sole_error_line(r, str(bad), needle)
    assert not res.exists() and not rrd.exists()


def test_session_name_with_a_lone_surrogate_prints(converted_sample: ConvertedSample, tmp_path: Path) -> None:
    """A session name of "\\udcff..." (valid JSON in the metadata record) broke printing the table."""
    with SessionReader(converted_sample.database) as r:
        grid = r.info.grid.to_dict()
    bad = mcap_with_grid(converted_sample.database, tmp_path / "s.mcap", grid, session="\udcff-2026")
    r = cli("localize", bad, converted_sample.queries, "--trials", 1, "--methods", "brs")
    assert r.exit_code == 0, r.output
    assert "\\xff-2026 (database)" in r.stdout
