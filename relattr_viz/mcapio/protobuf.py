"""The default ``foxglove`` profile: Foxglove's well-known protobuf schemas, and the project's own
protobuf messages for the place class and the descriptor (see :mod:`relattr_viz.mcapio.schemas`)."""

from __future__ import annotations

from typing import Any

from relattr_viz.mcapio import schemas as S
from relattr_viz.mcapio.encoding import IDENTITY_R, ChannelSpec, FrameFacts

__all__ = ["ProtobufEncoder"]


def _stamp(msg: Any, frame: FrameFacts) -> Any:
    msg.timestamp.seconds, msg.timestamp.nanos = frame.stamp
    return msg


class ProtobufEncoder:
    """Messages of the ``foxglove`` profile (MCAP profile "", protobuf channels)."""

    mcap_profile = S.PROFILE

    def channels(self, topics: list[str], metadata: dict[str, dict[str, str]]) -> list[ChannelSpec]:
        out = []
        for topic in topics:
            cls = S.MESSAGE_TYPES.get(topic) or S.OPTIONAL_TYPES[topic]
            out.append(
                ChannelSpec(
                    topic=topic,
                    schema_name=cls.DESCRIPTOR.full_name,
                    schema_encoding="protobuf",
                    schema_data=S.schema_data(cls),
                    message_encoding="protobuf",
                    metadata=metadata.get(topic, {}),
                )
            )
        return out

    def image(self, frame: FrameFacts) -> bytes:
        img = _stamp(S.CompressedImage(frame_id=frame.frame_id, format="jpeg", data=frame.jpeg), frame)
        return bytes(img.SerializeToString())

    def held(self, frame: FrameFacts, first: bool) -> list[tuple[str, bytes]]:
        x, y, z = frame.xyz
        qx, qy, qz, qw = frame.quat_xyzw
        pose = _stamp(S.PoseInFrame(frame_id=S.WORLD_FRAME), frame)
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = x, y, z
        o = pose.pose.orientation
        o.x, o.y, o.z, o.w = qx, qy, qz, qw
        tf = _stamp(S.FrameTransform(parent_frame_id=S.WORLD_FRAME, child_frame_id=S.BODY_FRAME), frame)
        tf.translation.x, tf.translation.y, tf.translation.z = x, y, z
        tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = qx, qy, qz, qw
        out: list[tuple[str, Any]] = [(S.POSE_TOPIC, pose), (S.TF_TOPIC, tf)]
        cam = frame.intrinsics
        if cam is not None:
            info = S.CameraCalibration(
                frame_id=frame.frame_id,
                width=cam.width,
                height=cam.height,
                distortion_model="plumb_bob",
                D=cam.d,
                K=cam.k,
                R=IDENTITY_R,
                P=cam.p,
            )
            out.insert(0, (S.CAMERA_INFO_TOPIC, _stamp(info, frame)))
        if frame.fix is not None:
            lat, lon, alt = frame.fix
            fix = _stamp(
                S.LocationFix(frame_id=S.BODY_FRAME, latitude=lat, longitude=lon, altitude=alt), frame
            )
            fix.position_covariance_type = S.LocationFix.PositionCovarianceType.UNKNOWN
            out.append((S.GPS_TOPIC, fix))
        pc = S.PlaceClass(
            class_id=frame.class_id,
            row=frame.row,
            col=frame.col,
            label=frame.label,
            x_north=x,
            y_east=y,
            source=frame.source,
        )
        out.append((S.PLACE_CLASS_TOPIC, _stamp(pc, frame)))
        if frame.places is not None:
            ids = S.PlacePositives(place_ids=frame.places)
            out.append((S.POSITIVES_TOPIC, _stamp(ids, frame)))
        d = frame.descriptor
        if d is not None:
            msg = S.FrameDescriptor(
                attribute_scores=d.scores,
                absolute_attributes=d.absolute,
                feature_f16=d.feature_f16,
                feature_dim=d.feature_dim,
            )
            out.append((S.DESCRIPTOR_TOPIC, _stamp(msg, frame)))
        return [(topic, bytes(m.SerializeToString())) for topic, m in out]
