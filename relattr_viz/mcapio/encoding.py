"""The writer interface that both profiles satisfy.

:class:`~relattr_viz.mcapio.writer.SessionWriter` runs one writer loop for every profile: it works
out what is written of a frame (:class:`FrameFacts`: times, pose, GPS fix, place class,
descriptor), holds the small channels back, numbers the messages and writes the metadata record.
A :class:`MessageEncoder` only says which channels there are and turns the facts into message
bytes: :class:`~relattr_viz.mcapio.protobuf.ProtobufEncoder` (the default ``foxglove`` profile:
Foxglove's protobuf schemas) and :class:`~relattr_viz.mcapio.ros2.encoder.Ros2Encoder` (the
``ros2`` profile: ROS 2 messages in CDR, inside a rosbag2 folder).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from relattr_viz.errors import ConfigError

__all__ = [
    "FOXGLOVE",
    "IDENTITY_R",
    "PROFILES",
    "ROS2",
    "CameraIntrinsics",
    "ChannelSpec",
    "DescriptorFacts",
    "FrameFacts",
    "MessageEncoder",
    "check_profile",
]

FOXGLOVE = "foxglove"
ROS2 = "ros2"
#: the output profiles of convert: one MCAP file of Foxglove protobuf messages, or a rosbag2 folder
PROFILES = (FOXGLOVE, ROS2)


def check_profile(profile: str) -> None:
    """ConfigError unless ``profile`` is one of :data:`PROFILES`."""
    if profile not in PROFILES:
        raise ConfigError(f"must be one of {', '.join(PROFILES)}, got {profile!r}", option="profile")


@dataclass(frozen=True)
class ChannelSpec:
    """One channel and its schema, as registered in the MCAP file."""

    topic: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_encoding: str
    metadata: dict[str, str]


@dataclass(frozen=True)
class CameraIntrinsics:
    """The pinhole model of the written (upright, scaled) images, where a source knows it:
    written as ``sensor_msgs/msg/CameraInfo`` (ros2) or ``foxglove.CameraCalibration`` on
    ``/camera/camera_info`` beside every image. ``distortion`` holds the ``plumb_bob``
    coefficients (k1, k2, t1, t2, k3); empty for undistorted images."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...] = ()

    @property
    def k(self) -> tuple[float, ...]:
        return (self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)

    @property
    def p(self) -> tuple[float, ...]:
        return (self.fx, 0.0, self.cx, 0.0, 0.0, self.fy, self.cy, 0.0, 0.0, 0.0, 1.0, 0.0)

    @property
    def d(self) -> tuple[float, ...]:
        return tuple(self.distortion) or (0.0,) * 5


#: the identity rectification of a monocular camera
IDENTITY_R = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class DescriptorFacts:
    scores: tuple[float, ...]
    absolute: tuple[float, ...]
    feature_f16: bytes  # little-endian float16
    feature_dim: int


@dataclass(frozen=True)
class FrameFacts:
    """What is written of one frame, in NCLT's local frame (x north, y east, z down) and its body
    frame; an encoder converts to its own conventions."""

    ns: int  # the image's time, nanoseconds since the Unix epoch
    frame_id: str  # the camera's frame
    jpeg: bytes
    xyz: tuple[float, float, float]
    quat_xyzw: tuple[float, float, float, float]
    fix: tuple[float, float, float] | None  # latitude, longitude (degrees), altitude (m)
    class_id: int
    row: int
    col: int
    label: str
    descriptor: DescriptorFacts | None
    source: str = ""  # where the image came from (a VPR file name, an NCLT Cam<k>/<utime>.tiff)
    intrinsics: CameraIntrinsics | None = None
    places: tuple[int, ...] | None = None  # place ids defining positives (``/positives``), where written

    @property
    def stamp(self) -> tuple[int, int]:
        """(seconds, nanoseconds) of :attr:`ns`."""
        sec, nsec = divmod(self.ns, 1_000_000_000)
        return sec, nsec


class MessageEncoder(Protocol):
    """What a profile contributes to :class:`~relattr_viz.mcapio.writer.SessionWriter`."""

    @property
    def mcap_profile(self) -> str:
        """The MCAP header's profile ("" for protobuf, "ros2")."""
        ...

    def channels(self, topics: list[str], metadata: dict[str, dict[str, str]]) -> list[ChannelSpec]:
        """The channels of ``topics`` (the writer's own ``metadata`` per topic included)."""
        ...

    def image(self, frame: FrameFacts) -> bytes:
        """The image message of ``frame``."""
        ...

    def held(self, frame: FrameFacts, first: bool) -> list[tuple[str, bytes]]:
        """(topic, message) of everything else of ``frame``, written after the images;
        ``first``: the session's first frame (a profile's static messages go with it)."""
        ...
