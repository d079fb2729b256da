"""The project's MCAP files (relattr_viz/mcapio): what the writer stores, the reader gives back, and
a damaged file is refused with McapFormatError."""

from __future__ import annotations

import io
from pathlib import Path

import cv2
import numpy as np
import pytest

from relattr_viz.errors import McapFormatError
from relattr_viz.geo import NCLT_GEO, GeoReference, UtmFrame
from relattr_viz.grid import NO_CLASS, PlaceGrid
from relattr_viz.mcapio import schemas as S
from relattr_viz.mcapio.channels import DescriptorChannelInfo
from relattr_viz.mcapio.reader import SessionReader
from relattr_viz.mcapio.writer import FrameRecord, SessionWriter

GRID = PlaceGrid(-50.0, 70.0, -30.0, 30.0, 4, 3)
INFO = DescriptorChannelInfo("tiny", "cd" * 32, "gist", 6, ("open", "natural", "busy"), ("street", "forest"))
N = 7


def _frames(seed: int = 0) -> list[FrameRecord]:
    """Frames out of time order, some outside the grid, some with a GPS fix of their own."""
    rng = np.random.default_rng(seed)
    out = []
    for k, utime in enumerate(rng.permutation(N) * 200_000 + 1_700_000_000_000_000):
        img = rng.integers(0, 255, (6, 10, 3), dtype=np.uint8)
        yaw = float(rng.uniform(-np.pi, np.pi))
        xyz = np.array([rng.uniform(-40, 40), rng.uniform(-60, 90), rng.uniform(-1, 1)])
        out.append(
            FrameRecord(
                utime=int(utime),
                jpeg=cv2.imencode(".jpg", img)[1].tobytes() + bytes([k]),  # every image differs
                xyz=xyz,
                quat_xyzw=np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)]),
                class_id=int(GRID.classify(xyz[0], xyz[1])),
                scores=rng.normal(size=3).astype(np.float32),
                absolute=rng.dirichlet([1.0, 1.0]).astype(np.float32),
                feature=rng.normal(size=6).astype(np.float16),
                latlon=(42.0 + k / 1000, -83.0 - k / 1000) if k % 3 == 0 else None,
            )
        )
    return out


def _write(
    frames: list[FrameRecord],
    *,
    descriptors: DescriptorChannelInfo | None = INFO,
    camera: int | None = 3,
    geo: GeoReference = NCLT_GEO,
) -> bytes:
    buf = io.BytesIO()
    writer = SessionWriter(
        stream=buf,
        grid=GRID,
        camera=camera,
        metadata={"session": "2026-01-02", "tool_version": "test", "format": "nclt", "note": {"k": [1, 2]}},
        descriptors=descriptors,
        geo=geo,
    )
    for f in frames:
        writer.add(f)
    assert writer.frames_written == len(frames)
    writer.finish()
    return buf.getvalue()


def _read_path(tmp_path: Path, data: bytes, name: str = "s.mcap") -> Path:
    path = tmp_path / name
    path.write_bytes(data)
    return path


def test_frames_poses_classes_descriptors_and_metadata_round_trip(tmp_path: Path) -> None:
    frames = _frames()
    order = np.argsort([f.utime for f in frames])
    path = _read_path(tmp_path, _write(frames))
    with SessionReader(path) as r:
        info = r.info
        assert (info.session, info.camera, info.grid, info.format) == ("2026-01-02", 3, GRID, "nclt")
        assert info.geo == NCLT_GEO and info.metadata["note"] == {"k": [1, 2]}
        assert info.metadata["frames"] == N and info.metadata["descriptors"] == INFO.to_metadata()
        assert {S.IMAGE_TOPIC, S.POSE_TOPIC, S.PLACE_CLASS_TOPIC, S.DESCRIPTOR_TOPIC} <= r.topics
        assert r.message_count(S.IMAGE_TOPIC) == N and r.message_count(S.DESCRIPTOR_TOPIC) == N
        table = r.frames()
        assert len(table) == N
        np.testing.assert_array_equal(table.utime, [frames[i].utime for i in order])
        np.testing.assert_array_equal(table.xyz, [frames[i].xyz for i in order])
        np.testing.assert_array_equal(table.quat_xyzw, [frames[i].quat_xyzw for i in order])
        np.testing.assert_array_equal(table.class_id, [frames[i].class_id for i in order])
        assert NO_CLASS in table.class_id  # some frames lie outside the grid, and keep that class
        d = r.descriptors()
        assert d.info == INFO == r.descriptor_info()
        np.testing.assert_array_equal(d.utime, table.utime)
        np.testing.assert_array_equal(d.scores, [frames[i].scores for i in order])
        np.testing.assert_array_equal(d.absolute, [frames[i].absolute for i in order])
        np.testing.assert_array_equal(d.features, [frames[i].feature for i in order])
        assert d.features.dtype == np.float16
        images = dict(r.images())
        assert images == {f.utime: f.jpeg for f in frames}
        some = [frames[2].utime, frames[5].utime]
        assert list(r.images(some)) == sorted((u, images[u]) for u in some)
        with pytest.raises(McapFormatError, match="no image at utime"):
            list(r.images([12345]))


def test_gps_fixes_from_the_frames_and_from_the_local_frame(tmp_path: Path) -> None:
    frames = _frames(1)
    own = {f.utime: f.latlon for f in frames if f.latlon is not None}
    # NCLT's frame is georeferenced: every frame gets a fix, its own where it has one
    with SessionReader(_read_path(tmp_path, _write(frames), "nclt.mcap")) as r:
        gps = r.gps()
        assert len(gps.utime) == N and list(gps.utime) == sorted(gps.utime)
        for u, lat, lon in zip(gps.utime, gps.latitude, gps.longitude, strict=True):
            if int(u) in own:
                assert (lat, lon) == pytest.approx(own[int(u)])
            else:
                x, y, z = next(f.xyz for f in frames if f.utime == u)
                assert (lat, lon) == pytest.approx(NCLT_GEO.to_latlon(x, y, z)[:2])
    # a UTM frame without a zone is not on the Earth: only the frames' own fixes are written
    local = UtmFrame(500_000.0, 4_600_000.0, zone=None)
    with SessionReader(_read_path(tmp_path, _write(frames, geo=local), "local.mcap")) as r:
        assert r.info.geo == local
        gps = r.gps()
        assert sorted(int(u) for u in gps.utime) == sorted(own)


def test_a_session_without_descriptors_or_camera(tmp_path: Path) -> None:
    path = _read_path(tmp_path, _write(_frames(2), descriptors=None, camera=None))
    with SessionReader(path) as r:
        assert r.info.camera is None and r.descriptor_info() is None
        assert S.DESCRIPTOR_TOPIC not in r.topics and r.message_count(S.DESCRIPTOR_TOPIC) == 0
        with pytest.raises(McapFormatError, match="descriptor"):
            r.descriptors()
        assert len(r.frames()) == N


def test_descriptor_channel_info_round_trips_through_its_metadata() -> None:
    assert DescriptorChannelInfo.from_metadata(INFO.to_metadata()) == INFO
    bare = DescriptorChannelInfo("m", "00" * 32, "gist", 4, ("a",), ())
    assert DescriptorChannelInfo.from_metadata(bare.to_metadata()) == bare


def _read_everything(path: Path) -> None:
    with SessionReader(path) as r:
        r.frames()
        r.gps()
        r.descriptors()
        for _ in r.images():
            pass


@pytest.mark.parametrize("keep", [0, 7, 8, 100, 0.25, 0.5, 0.75, 0.95, -1])
def test_a_truncated_file_is_refused(tmp_path: Path, keep: float) -> None:
    data = _write(_frames(3))
    cut = int(keep * len(data)) if isinstance(keep, float) else (len(data) + keep if keep < 0 else keep)
    assert 0 <= cut < len(data)
    path = _read_path(tmp_path, data[:cut])
    with pytest.raises(McapFormatError) as err:
        _read_everything(path)
    assert err.value.path == path


def test_a_missing_file_and_a_file_that_is_not_mcap(tmp_path: Path) -> None:
    with pytest.raises(McapFormatError, match="not found"):
        SessionReader(tmp_path / "absent.mcap")
    with pytest.raises(McapFormatError):
        _read_everything(_read_path(tmp_path, b"\x89MCAP0\r\n" + b"garbage" * 100, "g.mcap"))
    with pytest.raises(McapFormatError):
        _read_everything(_read_path(tmp_path, cv2.imencode(".png", np.zeros((4, 4), np.uint8))[1].tobytes()))
