"""The ``ros2`` profile's messages: ROS 2 types in CDR, on the same topics as the default profile,
plus ``/tf_static``.

=========================== =================================== ==============================
topic                       type                                frame
=========================== =================================== ==============================
``/camera/image/compressed`` ``sensor_msgs/msg/CompressedImage`` the camera (``lb3_cam<k>``)
``/camera/camera_info``     ``sensor_msgs/msg/CameraInfo``      the camera (where known)
``/pose``                   ``geometry_msgs/msg/PoseStamped``   ``map`` (ENU)
``/tf``                     ``tf2_msgs/msg/TFMessage``          ``map`` -> ``base_link``
``/tf_static``              ``tf2_msgs/msg/TFMessage``          ``base_link`` -> the camera
``/gps/fix``                ``sensor_msgs/msg/NavSatFix``       ``base_link``
``/place_class``            ``relattr_viz_msgs/msg/PlaceClass`` ``base_link``
``/positives``              ``relattr_viz_msgs/msg/PlacePositives`` ``base_link`` (place positives)
``/descriptors``            ``relattr_viz_msgs/msg/FrameDescriptor`` the camera
=========================== =================================== ==============================

Every header stamp is the image's time. Channels carry rosbag2's ``offered_qos_profiles`` (reliable,
volatile; ``/tf_static`` transient local, as a static transform broadcaster offers it), so that
``ros2 bag play`` publishes them as they were meant. Axes: :mod:`relattr_viz.mcapio.ros2.frames`.
"""

from __future__ import annotations

from relattr_viz.mcapio import schemas as S
from relattr_viz.mcapio.encoding import IDENTITY_R, ChannelSpec, FrameFacts
from relattr_viz.mcapio.ros2.cdr import CdrWriter
from relattr_viz.mcapio.ros2.frames import camera_transform, ned_to_enu
from relattr_viz.mcapio.ros2.msgdefs import OWN_PACKAGE, schema_text

__all__ = ["MAP_FRAME", "MESSAGE_TYPES", "PROFILE", "TF_STATIC_TOPIC", "Ros2Encoder", "qos_profiles"]

PROFILE = "ros2"
MAP_FRAME = "map"
TF_STATIC_TOPIC = "/tf_static"

#: topic -> ROS 2 type
MESSAGE_TYPES: dict[str, str] = {
    S.IMAGE_TOPIC: "sensor_msgs/msg/CompressedImage",
    S.CAMERA_INFO_TOPIC: "sensor_msgs/msg/CameraInfo",
    S.POSE_TOPIC: "geometry_msgs/msg/PoseStamped",
    S.TF_TOPIC: "tf2_msgs/msg/TFMessage",
    TF_STATIC_TOPIC: "tf2_msgs/msg/TFMessage",
    S.GPS_TOPIC: "sensor_msgs/msg/NavSatFix",
    S.PLACE_CLASS_TOPIC: f"{OWN_PACKAGE}/msg/PlaceClass",
    S.POSITIVES_TOPIC: f"{OWN_PACKAGE}/msg/PlacePositives",
    S.DESCRIPTOR_TOPIC: f"{OWN_PACKAGE}/msg/FrameDescriptor",
}

_STATUS_FIX, _SERVICE_GPS, _COVARIANCE_UNKNOWN = 0, 1, 0
_NO_LIMIT = "\n    sec: 9223372036\n    nsec: 854775807"


def qos_profiles(topic: str) -> str:
    """rosbag2's ``offered_qos_profiles`` of ``topic`` (its version 8 form: numbers for the enums):
    keep all, reliable, and volatile or, for ``/tf_static``, transient local."""
    durability = 1 if topic == TF_STATIC_TOPIC else 2
    return (
        f"- history: 3\n  depth: 0\n  reliability: 1\n  durability: {durability}\n"
        f"  deadline:{_NO_LIMIT}\n  lifespan:{_NO_LIMIT}\n  liveliness: 1\n"
        f"  liveliness_lease_duration:{_NO_LIMIT}\n  avoid_ros_namespace_conventions: false"
    )


def _header(c: CdrWriter, frame: FrameFacts, frame_id: str) -> CdrWriter:
    sec, nsec = frame.stamp
    return c.int32(sec).uint32(nsec).string(frame_id)


def _transform(
    c: CdrWriter,
    frame: FrameFacts,
    parent: str,
    child: str,
    xyz: tuple[float, float, float],
    q: tuple[float, float, float, float],
) -> CdrWriter:
    _header(c, frame, parent).string(child)
    for v in (*xyz, *q):
        c.float64(v)
    return c


class Ros2Encoder:
    """Messages of the ``ros2`` profile (MCAP profile "ros2", CDR channels, ``ros2msg`` schemas)."""

    mcap_profile = PROFILE

    def __init__(self, camera: int | None) -> None:
        self.camera = camera

    def channels(self, topics: list[str], metadata: dict[str, dict[str, str]]) -> list[ChannelSpec]:
        wanted = list(topics)
        if S.TF_TOPIC in wanted:
            wanted.insert(wanted.index(S.TF_TOPIC) + 1, TF_STATIC_TOPIC)
        return [
            ChannelSpec(
                topic=topic,
                schema_name=MESSAGE_TYPES[topic],
                schema_encoding="ros2msg",
                schema_data=schema_text(MESSAGE_TYPES[topic]).encode("utf-8"),
                message_encoding="cdr",
                metadata={**metadata.get(topic, {}), "offered_qos_profiles": qos_profiles(topic)},
            )
            for topic in wanted
        ]

    def image(self, frame: FrameFacts) -> bytes:
        c = _header(CdrWriter(), frame, frame.frame_id).string("jpeg")
        return c.uint8_sequence(frame.jpeg).data()

    def held(self, frame: FrameFacts, first: bool) -> list[tuple[str, bytes]]:
        xyz, q = ned_to_enu(frame.xyz, frame.quat_xyzw)
        pose = _header(CdrWriter(), frame, MAP_FRAME)
        for v in (*xyz, *q):
            pose.float64(v)
        tf = _transform(CdrWriter().sequence_length(1), frame, MAP_FRAME, S.BODY_FRAME, xyz, q)
        out = [(S.POSE_TOPIC, pose.data()), (S.TF_TOPIC, tf.data())]
        cam = frame.intrinsics
        if cam is not None:
            info = _header(CdrWriter(), frame, frame.frame_id).uint32(cam.height).uint32(cam.width)
            info.string("plumb_bob").float64_sequence(cam.d).float64_array(cam.k).float64_array(IDENTITY_R)
            info.float64_array(cam.p).uint32(0).uint32(0)  # binning
            info.uint32(0).uint32(0).uint32(0).uint32(0).uint8(0)  # roi: the full image, not rectified
            out.insert(0, (S.CAMERA_INFO_TOPIC, info.data()))
        if first:
            cam_xyz, cam_q = camera_transform(self.camera)
            static = CdrWriter().sequence_length(1)
            out.append(
                (
                    TF_STATIC_TOPIC,
                    _transform(static, frame, S.BODY_FRAME, frame.frame_id, cam_xyz, cam_q).data(),
                )
            )
        if frame.fix is not None:
            lat, lon, alt = frame.fix
            fix = _header(CdrWriter(), frame, S.BODY_FRAME).int8(_STATUS_FIX).uint16(_SERVICE_GPS)
            fix.float64(lat).float64(lon).float64(alt).float64_array([0.0] * 9).uint8(_COVARIANCE_UNKNOWN)
            out.append((S.GPS_TOPIC, fix.data()))
        pc = _header(CdrWriter(), frame, S.BODY_FRAME).int32(frame.class_id).int32(frame.row).int32(frame.col)
        pc.string(frame.label).float64(frame.xyz[0]).float64(frame.xyz[1]).string(frame.source)
        out.append((S.PLACE_CLASS_TOPIC, pc.data()))
        if frame.places is not None:
            ids = _header(CdrWriter(), frame, S.BODY_FRAME).sequence_length(len(frame.places))
            for p in frame.places:
                ids.int32(p)
            out.append((S.POSITIVES_TOPIC, ids.data()))
        d = frame.descriptor
        if d is not None:
            c = _header(CdrWriter(), frame, frame.frame_id)
            c.float32_sequence(d.scores).float32_sequence(d.absolute)
            c.uint8_sequence(d.feature_f16).uint32(d.feature_dim)
            out.append((S.DESCRIPTOR_TOPIC, c.data()))
        return out
