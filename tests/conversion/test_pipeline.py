"""Round trips of generated sessions through convert and the project's MCAP reader."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.conversion.pipeline import convert_session
from relattr_viz.errors import DatasetError, McapFormatError, OutputError
from relattr_viz.grid import PlaceGrid
from relattr_viz.mcapio import schemas as S
from relattr_viz.mcapio.reader import SessionReader
from relattr_viz.sources.nclt.frames import FrameOptions, process_image
from relattr_viz.sources.nclt.session import locate_session
from relattr_viz.sources.types import SKIP_GAP, SKIP_OUTSIDE, SKIP_UNREADABLE
from tests.helpers.paths import REPO, shared_path

OPTS = ConvertOptions(scale=1.0, workers=1)


def _convert(sess, out: Path, tarball: bool = False, options: ConvertOptions = OPTS, **kw):  # type: ignore[no-untyped-def]
    src = locate_session(
        None if tarball else sess.root,
        sess.date,
        tarball=sess.tarball if tarball else None,
        groundtruth=sess.gt_path,
    )
    return convert_session(src, out, options, **kw)


def _messages(path: Path) -> list[tuple[int, str, bytes]]:
    from mcap.reader import make_reader

    with path.open("rb") as fh:
        return [
            (m.log_time, c.topic, m.data) for _s, c, m in make_reader(fh).iter_messages(log_time_order=True)
        ]


def test_folder_round_trip_times_poses_classes_orientation(make_session, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    sess = make_session(n_frames=10)
    out = tmp_path / "a.mcap"
    summary = _convert(sess, out)
    assert summary.frames_seen == 12
    assert summary.frames_written == 10
    assert summary.skipped[SKIP_OUTSIDE] == 1 and summary.skipped[SKIP_GAP] == 1
    with SessionReader(out) as r:
        frames = r.frames()
        kept = sess.utimes[1:-1]
        assert list(frames.utime) == kept
        t0 = 1_344_081_600_000_000
        expected_y = -700.0 + (np.asarray(kept) - t0) / 1e6
        np.testing.assert_allclose(frames.xyz[:, 1], expected_y, atol=1e-6)
        np.testing.assert_allclose(frames.xyz[:, 0], 20.0)
        np.testing.assert_array_equal(
            frames.class_id, PlaceGrid().classify(frames.xyz[:, 0], frames.xyz[:, 1])
        )
        # yaw pi/2 about z: quaternion (0, 0, sin(pi/4), cos(pi/4)) up to the small roll/pitch
        assert np.all(np.abs(frames.quat_xyzw[:, 2] - np.sin(np.pi / 4)) < 0.02)
        assert r.info.session == sess.date and r.info.camera == 5
        assert r.info.grid == PlaceGrid()
        assert r.info.metadata["options"]["scale"] == 1.0
        for i, (u, jpeg) in enumerate(r.images()):
            assert u == kept[i]
            img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
            w, h = sess.stored_size
            assert img.shape[:2] == (w, h)  # upright: stored width becomes height
            # the stored top-left block is at the upright top-right after a clockwise turn
            assert img[: w // 8, -h // 8 :].mean() > 200
            assert img[: w // 8, : h // 8].mean() < 100
            # frame order kept: the index is coded in the (upright bottom-left) block
            assert abs(int(img[-w // 8 :, : h // 8].mean()) - ((i + 1) * 7 % 200 + 20)) <= 3


def test_tarball_and_folder_write_the_same_messages(make_session, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    sess = make_session(n_frames=8, tarball=True)
    a, b = tmp_path / "folder.mcap", tmp_path / "tar.mcap"
    _convert(sess, a)
    _convert(sess, b, tarball=True)
    ma, mb = _messages(a), _messages(b)
    assert len(ma) == len(mb) > 0
    assert ma == mb


def test_two_workers_keep_frame_order(make_session, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    sess = make_session(n_frames=16)
    a, b = tmp_path / "w1.mcap", tmp_path / "w2.mcap"
    _convert(sess, a)
    _convert(sess, b, options=ConvertOptions(scale=1.0, workers=2))
    assert _messages(a) == _messages(b)


def test_subsampling_by_distance_and_every_k(make_session, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    sess = make_session(n_frames=20, extra=False)  # 0.2 s apart at 1 m/s: 0.2 m steps
    s1 = _convert(sess, tmp_path / "d.mcap", options=ConvertOptions(scale=1.0, workers=1, min_distance=0.9))
    assert s1.frames_written == 4  # kept at 0, 1.0, 2.0, 3.0 m
    s2 = _convert(sess, tmp_path / "k.mcap", options=ConvertOptions(scale=1.0, workers=1, every=3))
    assert s2.frames_written == 7
    with SessionReader(tmp_path / "k.mcap") as r:
        assert list(r.frames().utime) == sess.utimes[::3]


def test_corrupt_and_empty_images_are_skipped_and_counted(make_session, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    sess = make_session(n_frames=6, extra=False)
    cam = sess.images_dir / "Cam5"
    (cam / f"{sess.utimes[1]}.tiff").write_bytes(b"")
    (cam / f"{sess.utimes[3]}.tiff").write_bytes(b"II*\x00garbage" * 10)
    summary = _convert(sess, tmp_path / "c.mcap")
    assert summary.frames_written == 4
    assert summary.skipped[SKIP_UNREADABLE] == 2
    assert any(str(sess.utimes[1]) in e for e in summary.unreadable_examples)


def test_existing_output_is_refused_unless_forced(make_session, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    sess = make_session(n_frames=3)
    out = tmp_path / "o.mcap"
    out.write_bytes(b"precious")
    with pytest.raises(OutputError, match="already exists"):
        _convert(sess, out)
    assert out.read_bytes() == b"precious"
    _convert(sess, out, force=True)
    assert out.read_bytes()[:8] != b"precious"


def test_truncated_tarball_is_an_error_and_leaves_no_output(make_session, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    sess = make_session(n_frames=8, tarball=True)
    assert sess.tarball is not None
    data = sess.tarball.read_bytes()
    cut = tmp_path / "cut.tar.gz"
    cut.write_bytes(data[: len(data) * 2 // 3])
    out = tmp_path / "t.mcap"
    src = locate_session(None, sess.date, tarball=cut, groundtruth=sess.gt_path)
    with pytest.raises(DatasetError, match="truncated or corrupt archive") as ei:
        convert_session(src, out, OPTS)
    assert str(cut) in str(ei.value)
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".t.mcap")]


def test_inputs_are_not_modified(make_session, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    sess = make_session(n_frames=4, tarball=True)

    def snapshot() -> dict[str, tuple[int, int]]:
        return {str(p): (p.stat().st_size, p.stat().st_mtime_ns) for p in sess.root.rglob("*") if p.is_file()}

    before = snapshot()
    _convert(sess, tmp_path / "x.mcap")
    _convert(sess, tmp_path / "y.mcap", tarball=True)
    assert snapshot() == before


def test_missing_files_name_where_they_were_looked_for(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="no images for session"):
        locate_session(tmp_path, "2012-08-04")
    with pytest.raises(DatasetError, match="session must be a date"):
        locate_session(tmp_path, "yesterday")


def test_reader_rejects_files_without_the_project_channels(tmp_path: Path) -> None:
    from mcap.writer import Writer

    p = tmp_path / "other.mcap"
    with p.open("wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/chatter", "json", sid)
        w.add_message(cid, 1, b"{}", 1)
        w.finish()
    with pytest.raises(McapFormatError, match="lacks channels") as ei:
        SessionReader(p)
    assert "relattr-viz convert" in str(ei.value)


def test_reader_rejects_a_truncated_file(make_session, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    sess = make_session(n_frames=4)
    out = tmp_path / "full.mcap"
    _convert(sess, out)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(out.read_bytes()[:-300])
    with pytest.raises(McapFormatError, match=str(cut)):
        SessionReader(cut)


def test_schemas_in_the_file_are_the_declared_ones(make_session, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from mcap.reader import make_reader

    sess = make_session(n_frames=2)
    out = tmp_path / "s.mcap"
    _convert(sess, out)
    with out.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    by_topic = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
    for topic, cls in S.MESSAGE_TYPES.items():
        if topic == S.DESCRIPTOR_TOPIC:
            continue
        assert by_topic[topic].name == cls.DESCRIPTOR.full_name
        assert by_topic[topic].data == S.schema_data(cls)
    assert by_topic[S.IMAGE_TOPIC].name == "foxglove.CompressedImage"
    assert by_topic[S.PLACE_CLASS_TOPIC].name == "relattr_viz.PlaceClass"


def test_generated_protobuf_modules_match_schemas_folder(tmp_path: Path) -> None:
    pytest.importorskip("grpc_tools", reason="needs the dev extra (grpcio-tools) to compile .proto files")
    root = REPO
    subprocess.run([sys.executable, str(root / "scripts" / "gen_proto.py"), str(tmp_path)], check=True)
    for gen in sorted((root / "relattr_viz" / "mcapio" / "_pb" / "relattr_viz").glob("*_pb2.py")):
        fresh = (tmp_path / "relattr_viz" / gen.name).read_text()
        assert _serialized(fresh) == _serialized(gen.read_text()), gen.name


def _serialized(src: str) -> str:
    line = next(ln for ln in src.splitlines() if "AddSerializedFile" in ln)
    return line


def test_real_ladybug_frame_is_upright_after_rotation() -> None:
    jpg = shared_path("data", "nclt-sample", "images_2012-04-29_half_res", "cam5_sample.jpg")
    frame = process_image(jpg.read_bytes(), FrameOptions(scale=1.0))
    img = cv2.imdecode(np.frombuffer(frame.jpeg, np.uint8), cv2.IMREAD_GRAYSCALE).astype(float)
    stored = cv2.imread(str(jpg), cv2.IMREAD_GRAYSCALE)
    assert img.shape == (stored.shape[1], stored.shape[0])  # portrait now
    h = img.shape[0]
    # the sky is at the top of an upright forward view
    assert img[: h // 4].mean() > img[-h // 4 :].mean() + 30


def _rerun_bin() -> str | None:
    exe = Path(sys.executable).with_name("rerun")
    return str(exe) if exe.exists() else shutil.which("rerun")


@pytest.mark.skipif(_rerun_bin() is None, reason="needs the rerun CLI from the rerun-sdk wheel")
def test_rerun_opens_the_mcap_with_images_and_poses(make_session, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """A real client nobody here wrote: Rerun's own MCAP importer decodes our channels."""
    import rerun as rr

    sess = make_session(n_frames=5, extra=False)
    out = tmp_path / "r.mcap"
    _convert(sess, out)
    rrd = tmp_path / "r.rrd"
    env = dict(os.environ, CI="true")
    cmd = [str(_rerun_bin()), "mcap", "convert", str(out), "-o", str(rrd)]
    subprocess.run(cmd, check=True, env=env, timeout=120, capture_output=True)
    schema = rr.chunk.RrdReader(str(rrd)).store().schema()
    columns = {c.name for c in schema.component_columns()}
    # images decode as Rerun images, poses and transforms as 3D poses, the fix as map points,
    # and the project's own place-class message through its embedded protobuf schema
    for needed in (
        "/camera/image/compressed:EncodedImage:blob",
        "/pose:InstancePoses3D:translations",
        "/tf:Transform3D:translation",
        "/gps/fix:GeoPoints:positions",
        "/place_class:relattr_viz.PlaceClass:message",
    ):
        assert needed in columns, sorted(columns)
