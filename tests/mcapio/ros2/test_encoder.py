"""Camera info in both profiles (relattr_viz/mcapio/ros2/encoder.py, mcapio/protobuf.py) where the
intrinsics are known."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.helpers.ros2 import typestore


@pytest.mark.parametrize("profile", ["foxglove", "ros2"])
def test_camera_info_where_the_intrinsics_are_known(tmp_path: Path, profile: str) -> None:
    """A source that knows its camera gets /camera/camera_info beside every image (none does yet:
    NCLT's calibration is not read); rosbags decodes the ROS 2 one."""
    import io

    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory as PbDecoders
    from mcap_ros2.decoder import DecoderFactory as Ros2Decoders

    from relattr_viz.grid import GridSpec
    from relattr_viz.mcapio.encoding import CameraIntrinsics
    from relattr_viz.mcapio.protobuf import ProtobufEncoder
    from relattr_viz.mcapio.ros2.encoder import Ros2Encoder
    from relattr_viz.mcapio.writer import FrameRecord, SessionWriter

    cam = CameraIntrinsics(width=308, height=404, fx=213.5, fy=213.5, cx=154.0, cy=202.0)
    enc = Ros2Encoder(5) if profile == "ros2" else ProtobufEncoder()
    buf = io.BytesIO()
    grid = GridSpec().resolve((-800.0, 200.0, -400.0, 200.0))
    w = SessionWriter(buf, grid, 5, {"session": "s"}, encoder=enc, intrinsics=cam)
    for i in range(3):
        w.add(
            FrameRecord(
                10**15 + i * 200_000, b"\xff\xd8", np.array([0.0, 1.0 * i, 0.0]), np.array([0, 0, 0, 1.0]), 0
            )
        )
    w.finish()
    buf.seek(0)
    reader = make_reader(buf, decoder_factories=[PbDecoders(), Ros2Decoders()])
    infos = [m for _, _ch, _, m in reader.iter_decoded_messages(topics=["/camera/camera_info"])]
    assert len(infos) == 3
    k = infos[0].k if profile == "ros2" else infos[0].K
    assert list(k) == [213.5, 0.0, 154.0, 0.0, 213.5, 202.0, 0.0, 0.0, 1.0]
    assert (infos[0].width, infos[0].height) == (308, 404)
    if profile == "ros2":
        store = typestore()
        buf.seek(0)
        for _, _ch, msg in make_reader(buf).iter_messages(topics=["/camera/camera_info"]):
            decoded = store.deserialize_cdr(msg.data, "sensor_msgs/msg/CameraInfo")  # type: ignore[attr-defined]
            assert decoded.header.frame_id == "lb3_cam5" and decoded.distortion_model == "plumb_bob"
            assert list(decoded.p)[:3] == [213.5, 0.0, 154.0]
